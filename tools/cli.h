// Small pieces the command-line tools share.
#pragma once

#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/recognizer.h"

namespace chmm::tools {

// The calling thread's CPU time in seconds (CLOCK_THREAD_CPUTIME_ID), for timing one step of a
// tool apart from its start-up and from other threads.
inline double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// A number for the tools' JSON: 4 decimals, or null when it is not finite (JSON has no NaN).
inline std::string JsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4f", v);
  return buf;
}

// A whole number from lo to hi written in full (no sign of other text after it, not empty).
inline bool ParseInt(const char* s, int lo, int hi, int* out) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s, &end, 10);
  if (errno != 0 || end == s || *end != '\0' || v < lo || v > hi) return false;
  *out = static_cast<int>(v);
  return true;
}

// A finite number from lo to hi written in full.
inline bool ParseDouble(const char* s, double lo, double hi, double* out) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s, &end);
  if (errno != 0 || end == s || *end != '\0' || !(v >= lo && v <= hi)) return false;
  *out = v;
  return true;
}

// The value of option `name`, or std::invalid_argument saying what the option wants.
inline int IntOption(const std::string& name, const char* v, int lo, int hi) {
  int out = 0;
  if (!ParseInt(v, lo, hi, &out)) {
    throw std::invalid_argument(name + " wants a whole number from " + std::to_string(lo) + " to " +
                                std::to_string(hi) + ", not '" + v + "'");
  }
  return out;
}
inline double DoubleOption(const std::string& name, const char* v, double lo, double hi) {
  double out = 0.0;
  if (!ParseDouble(v, lo, hi, &out)) {
    throw std::invalid_argument(name + " wants a number from " + std::to_string(lo) + " to " +
                                std::to_string(hi) + ", not '" + v + "'");
  }
  return out;
}
// --systems: comma-separated names of Table 2's systems; throws naming the valid ones.
inline std::vector<std::string> SystemsOption(const std::string& v) {
  std::vector<std::string> out;
  std::stringstream ss(v);
  std::string name;
  while (std::getline(ss, name, ',')) {
    FindSystem(name);  // throws std::out_of_range naming the valid ones
    out.push_back(name);
  }
  if (out.empty()) throw std::invalid_argument("--systems is empty");
  return out;
}
inline RecognizerOptions::Grammar GrammarOption(const std::string& v) {
  if (v == "phone-loop") return RecognizerOptions::Grammar::kPhoneLoop;
  if (v == "grid-words") return RecognizerOptions::Grammar::kGridWords;
  throw std::invalid_argument("--grammar is phone-loop or grid-words, not '" + v + "'");
}

}  // namespace chmm::tools
