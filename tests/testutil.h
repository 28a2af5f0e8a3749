// Shared helpers for the test suite.
#pragma once

#include <gtest/gtest.h>

#include <string>

namespace chmm::test {

// The GRID folder ($CHMM_GRID_DIR, else ../shared/data/grid-s1 beside the checkout), or "" when it
// is absent. Use through CHMM_REQUIRE_GRID().
std::string GridDirOrEmpty();
bool InCi();
// A scratch directory for this test process (removed at exit).
std::string TempDir();
std::string SourceDir();

// A command-line tool run to completion: exit status (128 + signal when killed), stdout, stderr.
struct ToolRun {
  int status = -1;
  std::string out;
  std::string err;
};
// Runs `exe args` through the shell, stdin from /dev/null; args must be quoted already (Quote()).
ToolRun RunTool(const std::string& exe, const std::string& args);
// The argument in single quotes for the shell.
std::string Quote(const std::string& s);

}  // namespace chmm::test

// Skips the test when GRID is absent, saying so; fails instead under CI=true.
#define CHMM_REQUIRE_GRID(var)                                                                \
  std::string var = ::chmm::test::GridDirOrEmpty();                                           \
  if (var.empty()) {                                                                          \
    if (::chmm::test::InCi()) {                                                               \
      FAIL() << "GRID data not found (set CHMM_GRID_DIR or put it at ../shared/data/grid-s1);" \
                " required under CI=true";                                                    \
    }                                                                                         \
    GTEST_SKIP() << "GRID data not found: set CHMM_GRID_DIR or put it at ../shared/data/grid-s1"; \
  }
