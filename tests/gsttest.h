// GoogleTest support for element tests: GstHarness, a private bus, and g_log checks.
//
// gst_test_main.cc is the main of every element test: it calls gst_init and routes GLib's log
// through a writer that fails the running test on any CRITICAL or WARNING (g_warning, g_critical,
// g_return_if_fail, GObject's property warnings, GStreamer's own) unless the test declared it with
// an ExpectLog. GStreamer's debug log (GST_WARNING and friends) is not GLib's log and is not
// checked.
#pragma once

#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gtest/gtest.h>

#include <memory>
#include <string>

namespace chmm::test {

// Declares that a g_log message of `level` (G_LOG_LEVEL_WARNING or G_LOG_LEVEL_CRITICAL) whose
// domain is `domain` ("" = any) and whose text contains `substring` is expected while this object
// lives. It fails the test if no such message came by the time it is destroyed.
class ExpectLog {
 public:
  ExpectLog(GLogLevelFlags level, std::string domain, std::string substring);
  ~ExpectLog();
  ExpectLog(const ExpectLog&) = delete;
  ExpectLog& operator=(const ExpectLog&) = delete;

  int count() const;  // matching messages seen so far

  struct Entry;  // what gst_test_main.cc's writer matches against

 private:
  std::shared_ptr<Entry> entry_;
};

// Installs the log writer; gst_test_main calls it once, before gst_init.
void InstallLogChecks();
// True if an unexpected message came while no test was running (main then fails).
bool UnexpectedLogOutsideTests();

struct GstDeleter {
  void operator()(GstHarness* h) const { gst_harness_teardown(h); }
  void operator()(GstBuffer* b) const { gst_buffer_unref(b); }
  void operator()(GstCaps* c) const { gst_caps_unref(c); }
  void operator()(GstEvent* e) const { gst_event_unref(e); }
  void operator()(GstMessage* m) const { gst_message_unref(m); }
  void operator()(GstQuery* q) const { gst_query_unref(q); }
  void operator()(GstObject* o) const { gst_object_unref(o); }
  void operator()(GstBus* b) const { gst_object_unref(b); }
  void operator()(GstElement* e) const { gst_object_unref(e); }
  void operator()(GstPad* p) const { gst_object_unref(p); }
  void operator()(GstElementFactory* f) const { gst_object_unref(f); }
  void operator()(GstPlugin* p) const { gst_object_unref(p); }
};
template <typename T>
using GstPtr = std::unique_ptr<T, GstDeleter>;

// The fixture of element tests: a private bus to give elements before they go to PAUSED (a
// harnessed element has none, so its errors would be lost) and helpers to read it.
class GstTest : public ::testing::Test {
 protected:
  GstTest() : bus_(gst_bus_new()) {}
  // Messages left on the bus hold their elements, which hold the bus: drop them.
  ~GstTest() override { gst_bus_set_flushing(bus_.get(), TRUE); }

  GstBus* bus() { return bus_.get(); }
  // Gives `element` the fixture's bus; call before the harness starts it.
  void WatchBus(GstElement* element) { gst_element_set_bus(element, bus_.get()); }
  // The first ERROR on the bus, or nullptr; *source gets its element's name.
  GstPtr<GstMessage> PopError(std::string* source = nullptr, std::string* text = nullptr,
                              std::string* debug = nullptr);

 private:
  GstPtr<GstBus> bus_;
};

// The factory's plugin is the `chmm` plugin of this build (build_dir), not an installed one.
inline void ExpectFromBuildPlugin(GstElementFactory* factory, const char* build_dir) {
  GstPtr<GstPlugin> plugin(gst_plugin_feature_get_plugin(GST_PLUGIN_FEATURE(factory)));
  ASSERT_TRUE(plugin);
  EXPECT_STREQ(gst_plugin_get_name(plugin.get()), "chmm");
  gchar* file = g_canonicalize_filename(gst_plugin_get_filename(plugin.get()), nullptr);
  gchar* dir = g_canonicalize_filename(build_dir, nullptr);
  EXPECT_EQ(std::string(file).rfind(std::string(dir) + G_DIR_SEPARATOR_S, 0), 0u)
      << file << " is not in the build's plugin dir " << dir;
  g_free(file);
  g_free(dir);
}

}  // namespace chmm::test
