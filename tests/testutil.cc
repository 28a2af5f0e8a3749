#include "testutil.h"

#include <cstdlib>
#include <filesystem>
#include <mutex>

#include <sys/wait.h>

#include "chmm/corpus.h"
#include "chmm/fileutil.h"

namespace chmm::test {

namespace fs = std::filesystem;

std::string SourceDir() {
  const char* s = std::getenv("CHMM_SOURCE_DIR");
  return s ? s : ".";
}

std::string GridDirOrEmpty() {
  const char* fallback = std::getenv("CHMM_DEFAULT_GRID_DIR");
  std::string dir = DefaultGridDir(fallback ? fallback : "../shared/data/grid-s1");
  std::error_code ec;
  if (dir.empty() || !fs::is_directory(dir, ec)) return "";
  return dir;
}

bool InCi() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

namespace {
struct TempDirHolder {
  std::string path;
  ~TempDirHolder() {
    if (!path.empty()) {
      std::error_code ec;
      fs::remove_all(path, ec);
    }
  }
};
TempDirHolder g_temp;
std::once_flag g_temp_once;
}  // namespace

std::string TempDir() {
  std::call_once(g_temp_once, [] {
    std::string tmpl = (fs::temp_directory_path() / "chmm-test-XXXXXX").string();
    char* made = mkdtemp(tmpl.data());
    g_temp.path = made ? made : "";
  });
  return g_temp.path;
}

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

ToolRun RunTool(const std::string& exe, const std::string& args) {
  const std::string d = TempDir();
  const std::string cmd = exe + " " + args + " >" + d + "/stdout 2>" + d + "/stderr </dev/null";
  ToolRun r;
  const int rc = std::system(cmd.c_str());
  r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + WTERMSIG(rc);
  r.out = ReadFileBytes(d + "/stdout");
  r.err = ReadFileBytes(d + "/stderr");
  return r;
}

}  // namespace chmm::test
