// main() for element tests: gst_init, then every GLib CRITICAL or WARNING fails the running test
// unless an ExpectLog declared it.
#include <gst/gst.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "gsttest.h"

namespace chmm::test {

struct ExpectLog::Entry {
  GLogLevelFlags level;
  std::string domain;
  std::string substring;
  int count = 0;
};

namespace {

std::mutex g_mutex;
std::vector<std::shared_ptr<ExpectLog::Entry>> g_expected;  // guarded by g_mutex
std::atomic<bool> g_unexpected_outside{false};

std::string FieldString(const GLogField& field) {
  if (!field.value) return {};
  const char* s = static_cast<const char*>(field.value);
  return field.length < 0 ? std::string(s) : std::string(s, static_cast<size_t>(field.length));
}

// Consumes the message into a matching ExpectLog; false if none matches.
bool Expected(GLogLevelFlags level, const std::string& domain, const std::string& message) {
  std::lock_guard<std::mutex> lock(g_mutex);
  for (auto& e : g_expected) {
    if ((level & e->level) && (e->domain.empty() || e->domain == domain) &&
        message.find(e->substring) != std::string::npos) {
      e->count++;
      return true;
    }
  }
  return false;
}

GLogWriterOutput Writer(GLogLevelFlags level, const GLogField* fields, gsize n_fields,
                        gpointer user_data) {
  if (level & (G_LOG_LEVEL_CRITICAL | G_LOG_LEVEL_WARNING)) {
    std::string domain, message;
    for (gsize i = 0; i < n_fields; i++) {
      if (g_strcmp0(fields[i].key, "GLIB_DOMAIN") == 0) domain = FieldString(fields[i]);
      if (g_strcmp0(fields[i].key, "MESSAGE") == 0) message = FieldString(fields[i]);
    }
    if (Expected(level, domain, message)) return G_LOG_WRITER_HANDLED;  // declared: keep quiet
    const char* what = (level & G_LOG_LEVEL_CRITICAL) ? "CRITICAL" : "WARNING";
    if (::testing::UnitTest::GetInstance()->current_test_info()) {
      ADD_FAILURE() << "unexpected " << what << " from " << (domain.empty() ? "?" : domain) << ": "
                    << message;
    } else {
      g_unexpected_outside = true;
      std::fprintf(stderr, "unexpected %s outside a test from %s: %s\n", what,
                   domain.empty() ? "?" : domain.c_str(), message.c_str());
    }
  }
  return g_log_writer_default(level, fields, n_fields, user_data);
}

}  // namespace

ExpectLog::ExpectLog(GLogLevelFlags level, std::string domain, std::string substring)
    : entry_(std::make_shared<Entry>()) {
  entry_->level = level;
  entry_->domain = std::move(domain);
  entry_->substring = std::move(substring);
  std::lock_guard<std::mutex> lock(g_mutex);
  g_expected.push_back(entry_);
}

ExpectLog::~ExpectLog() {
  {
    std::lock_guard<std::mutex> lock(g_mutex);
    g_expected.erase(std::remove(g_expected.begin(), g_expected.end(), entry_), g_expected.end());
  }
  EXPECT_GT(entry_->count, 0) << "expected a g_log message containing \"" << entry_->substring
                              << "\" from "
                              << (entry_->domain.empty() ? "any domain" : entry_->domain);
}

int ExpectLog::count() const {
  std::lock_guard<std::mutex> lock(g_mutex);
  return entry_->count;
}

void InstallLogChecks() { g_log_set_writer_func(Writer, nullptr, nullptr); }

bool UnexpectedLogOutsideTests() { return g_unexpected_outside; }

GstPtr<GstMessage> GstTest::PopError(std::string* source, std::string* text, std::string* debug) {
  GstPtr<GstMessage> msg(gst_bus_pop_filtered(bus_.get(), GST_MESSAGE_ERROR));
  if (!msg) return msg;
  GError* error = nullptr;
  gchar* dbg = nullptr;
  gst_message_parse_error(msg.get(), &error, &dbg);
  if (source) *source = GST_MESSAGE_SRC_NAME(msg.get()) ? GST_MESSAGE_SRC_NAME(msg.get()) : "";
  if (text) *text = error ? error->message : "";
  if (debug) *debug = dbg ? dbg : "";
  g_clear_error(&error);
  g_free(dbg);
  return msg;
}

}  // namespace chmm::test

int main(int argc, char** argv) {
  chmm::test::InstallLogChecks();
  gst_init(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  int ret = RUN_ALL_TESTS();
  // Lets GST_TRACERS=leaks report what the tests left alive.
  gst_deinit();
  if (chmm::test::UnexpectedLogOutsideTests()) ret = 1;
  return ret;
}
