// chmm-appearance on real GRID sentences: a model that loads, figures in range, Fig. 8 images.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "chmm/appearance.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using test::Quote;

test::ToolRun Exec(const std::string& args) { return test::RunTool(CHMM_APPEARANCE_EXE, args); }

double JsonNumber(const std::string& js, const std::string& key) {
  const size_t at = js.find("\"" + key + "\": ");
  if (at == std::string::npos) return -1e9;
  return std::stod(js.substr(at + key.size() + 4));
}

TEST(ChmmAppearance, TrainsOnGridAndReports) {
  CHMM_REQUIRE_GRID(grid);
  const std::string d = test::TempDir() + "/appearance";
  fs::create_directories(d);
  const test::ToolRun r =
      Exec("--data " + Quote(grid) + " --list train.txt --limit 8 --per-sentence 5 --out " + Quote(d + "/m.app") +
           " --eval val.txt --eval-limit 1 --images " + Quote(d + "/img") + " --json " + Quote(d + "/m.json"));
  ASSERT_EQ(r.status, 0) << r.err;
  const AppearanceModel m = AppearanceModel::Load(d + "/m.app");
  EXPECT_EQ(m.NumTrainCrops(), 40);
  EXPECT_EQ(m.FeatureDim(), 90);
  EXPECT_EQ(m.attribution(), std::string(kGridAttribution));
  const std::string js = ReadFileBytes(d + "/m.json");
  const double vp = JsonNumber(js, "variance_preserved"), psnr = JsonNumber(js, "psnr_db");
  EXPECT_GT(vp, 0.5) << js;
  EXPECT_LE(vp, 1.0) << js;
  EXPECT_GT(psnr, 25.0) << js;
  EXPECT_LT(psnr, 80.0) << js;
  for (const char* png : {"mean.png", "eigenmouths-r.png", "eigenmouths-g.png", "eigenmouths-b.png", "reconstructions.png"}) {
    EXPECT_GT(fs::file_size(d + "/img/" + png), 1000u) << png;
  }
}

TEST(ChmmAppearance, BadInputsAreOneLineErrors) {
  EXPECT_EQ(Exec("--help").status, 0);
  EXPECT_EQ(Exec("").status, 2);
  EXPECT_EQ(Exec("--data x --list y --out z --per-sentence 0").status, 2);
  const test::ToolRun r = Exec("--data /nonexistent --list train.txt --out " + Quote(test::TempDir() + "/x.app"));
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(r.err.rfind("chmm-appearance: /nonexistent", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(test::TempDir() + "/x.app"));
}

}  // namespace
}  // namespace chmm
