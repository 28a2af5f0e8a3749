// chmm-train on real GRID sentences: a bundle that loads with all six systems, a training.json whose
// every log-likelihood sequence is non-decreasing, and one-line errors for bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <regex>
#include <sstream>

#include "chmm/bundle.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/units.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using test::Quote;

test::ToolRun Exec(const std::string& args) { return test::RunTool(CHMM_TRAIN_EXE, args); }

// The per-iteration list of every "log_likelihood": [...] in the JSON.
std::vector<std::vector<double>> Sequences(const std::string& js) {
  std::vector<std::vector<double>> out;
  const std::regex list("\"log_likelihood\": \\[([^\\]]*)\\]");
  for (auto it = std::sregex_iterator(js.begin(), js.end(), list); it != std::sregex_iterator();
       ++it) {
    std::vector<double> v;
    std::stringstream ss((*it)[1].str());
    std::string item;
    while (std::getline(ss, item, ',')) v.push_back(std::stod(item));
    out.push_back(v);
  }
  return out;
}

TEST(ChmmTrain, TrainsEverySystemOnGrid) {
  CHMM_REQUIRE_GRID(grid);
  const std::string d = test::TempDir() + "/train";
  const test::ToolRun r =
      Exec("--data " + Quote(grid) + " --list train.txt --limit 16 --val val.txt --val-limit 4" +
           " --max-components 2 --max-iterations 3 --per-sentence 2 --out " + Quote(d + "/bundle") +
           " --cache " + Quote(d + "/cache"));
  ASSERT_EQ(r.status, 0) << r.err;
  const Bundle b = LoadBundle(d + "/bundle");
  ASSERT_EQ(b.systems.size(), 6u);
  for (const char* n : {"ph-hmm", "ph-mshmm", "ph-fhmm", "ph-vi-fhmm", "ph-chmm", "ph-vi-chmm"}) {
    EXPECT_NO_THROW(b.System(n)) << n;
  }
  EXPECT_EQ(b.System("ph-vi-chmm").chains[1].units, UnitSet::kViseme);
  EXPECT_EQ(b.appearance.FeatureDim(), 90);
  EXPECT_NE(b.attribution.find("CC BY 4.0"), std::string::npos);
  EXPECT_NE(b.dictionary.find("bin B IH N"), std::string::npos);
  const std::string& js = b.training_json;
  for (const char* n : {"ph-hmm", "ph-mshmm", "ph-fhmm", "ph-vi-fhmm", "ph-chmm", "ph-vi-chmm"}) {
    EXPECT_NE(js.find(std::string("\"") + n + "\": {"), std::string::npos) << n;
  }
  const auto seqs = Sequences(js);
  EXPECT_GE(seqs.size(), 6u);
  for (const auto& s : seqs) {
    ASSERT_FALSE(s.empty());
    for (size_t i = 1; i < s.size(); ++i) EXPECT_GE(s[i], s[i - 1]) << js;
  }
  // A second run takes the front ends from the cache and trains the same models; with the second
  // stage, the audio densities are then re-trained on more audio and the 3-D tables kept.
  const std::string extra = d + "/extra.txt";
  WriteFileAtomic(extra, "bbaf2n\nbbaf3s\nbbaf4p\n");
  const test::ToolRun again =
      Exec("--data " + Quote(grid) + " --list train.txt --limit 16 --val val.txt --val-limit 4" +
           " --max-components 2 --max-iterations 3 --per-sentence 2 --systems ph-chmm --out " +
           Quote(d + "/bundle2") + " --cache " + Quote(d + "/cache") + " --audio-data " +
           Quote(grid) + " --audio-list " + Quote(extra));
  ASSERT_EQ(again.status, 0) << again.err;
  const Bundle b2 = LoadBundle(d + "/bundle2");
  ASSERT_EQ(b2.systems.size(), 1u);
  const AvModel& c1 = b.System("ph-chmm");
  const AvModel& c2 = b2.System("ph-chmm");
  EXPECT_EQ(c2.chains[0].stay, c1.chains[0].stay);
  EXPECT_EQ(c2.chains[1].stay, c1.chains[1].stay);
  const int b_state = PhonemeIndex("B") * 3;
  EXPECT_EQ(c2.chains[1].streams[0].gmms[b_state].means(),
            c1.chains[1].streams[0].gmms[b_state].means());
  EXPECT_NE(c2.chains[0].streams[0].gmms[b_state].means(),
            c1.chains[0].streams[0].gmms[b_state].means());
  EXPECT_NE(b2.training_json.find("\"second_stage\""), std::string::npos);
}

TEST(ChmmTrain, BadInputsAreOneLineErrors) {
  EXPECT_EQ(Exec("--help").status, 0);
  EXPECT_EQ(Exec("").status, 2);
  const test::ToolRun sys = Exec("--data x --list y --val z --out w --systems ph-hmm,ph-rnn");
  EXPECT_EQ(sys.status, 2);
  EXPECT_NE(sys.err.find("ph-rnn"), std::string::npos) << sys.err;
  EXPECT_EQ(Exec("--data x --list y --val z --out w --states 0").status, 2);
  EXPECT_EQ(Exec("--data x --list y --val z --out w --audio-data q").status, 2);
  const std::string out = test::TempDir() + "/nothing";
  const test::ToolRun r =
      Exec("--data /nonexistent --list train.txt --val val.txt --out " + Quote(out));
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(r.err.rfind("chmm-train: /nonexistent", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST(ChmmTrain, UnknownSentenceInTheListIsNamed) {
  CHMM_REQUIRE_GRID(grid);
  const std::string list = test::TempDir() + "/bad-list.txt";
  WriteFileAtomic(list, "bbaf2n\nnosuchid\n");
  const test::ToolRun r = Exec("--data " + Quote(grid) + " --list " + Quote(list) +
                               " --val val.txt --out " + Quote(test::TempDir() + "/b"));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("nosuchid"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace chmm
