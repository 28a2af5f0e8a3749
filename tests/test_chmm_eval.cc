// chmm-eval and chmm-convert on real GRID sentences with a small bundle trained here: the JSON's
// fields and their ranges, the plots, the exports, and one-line errors for bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <regex>
#include <string>

#include "chmm/bundle.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/htk.h"
#include "chmm/stream_converter.h"
#include "chmm/units.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using test::Quote;

// One bundle for the whole suite (training it takes most of the suite's time).
class ChmmEval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    grid_ = test::GridDirOrEmpty();
    if (grid_.empty()) return;
    dir_ = test::TempDir() + "/eval";
    fs::remove_all(dir_);
    const test::ToolRun r = test::RunTool(
        CHMM_TRAIN_EXE, "--data " + Quote(grid_) + " --list train.txt --limit 24 --val val.txt" +
                            " --val-limit 4 --max-components 2 --max-iterations 3 --per-sentence 2"
                            " --out " +
                            Quote(dir_ + "/bundle") + " --cache " + Quote(dir_ + "/cache"));
    trained_ = r.status == 0;
    if (!trained_) train_err_ = r.err;
  }
  void SetUp() override {
    if (grid_.empty()) {
      if (test::InCi()) FAIL() << "GRID is required under CI=true";
      GTEST_SKIP() << "GRID not found (set CHMM_GRID_DIR)";
    }
    ASSERT_TRUE(trained_) << train_err_;
  }
  static std::string grid_, dir_, train_err_;
  static bool trained_;
};
std::string ChmmEval::grid_, ChmmEval::dir_, ChmmEval::train_err_;
bool ChmmEval::trained_ = false;

double Field(const std::string& js, const std::string& pattern) {
  std::smatch m;
  const std::regex re(pattern + "\\s*:\\s*(-?[0-9.eE+-]+)");
  if (!std::regex_search(js, m, re)) {
    ADD_FAILURE() << "no " << pattern << " in " << js;
    return 0.0;
  }
  return std::stod(m[1].str());
}

TEST_F(ChmmEval, JsonHasEveryFieldOfTheIssue) {
  const std::string out = dir_ + "/eval.json", plots = dir_ + "/plots";
  const test::ToolRun r = test::RunTool(
      CHMM_EVAL_EXE, "--data " + Quote(grid_) + " --list test.txt --limit 4 --bundle " +
                         Quote(dir_ + "/bundle") + " --json " + Quote(out) + " --plots " +
                         Quote(plots) + " --cache " + Quote(dir_ + "/cache"));
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string js = ReadFileBytes(out);
  for (const char* n : {"ph-hmm", "ph-mshmm", "ph-fhmm", "ph-vi-fhmm", "ph-chmm", "ph-vi-chmm"}) {
    const std::string sys = "\"" + std::string(n) + "\": \\{\"amse\"";
    EXPECT_TRUE(std::regex_search(js, std::regex(sys))) << n << "\n" << js;
  }
  for (const char* key : {"\"systems\"", "\"oracle\"", "\"phone_error_rate\"", "\"audio_seconds\"",
                          "\"conversion_seconds\"", "\"frames\"", "\"appearance\"",
                          "\"variance_preserved\"", "\"psnr_db\""}) {
    EXPECT_NE(js.find(key), std::string::npos) << key;
  }
  const double per = Field(js, "\"phone_error_rate\"");
  EXPECT_GE(per, 0.0);
  EXPECT_LT(per, 1.0);
  const double acc = Field(js, "\"ph-vi-chmm\": \\{\"amse\": [0-9.]+, \"acc\"");
  EXPECT_GT(acc, -1.0);
  EXPECT_LT(acc, 1.0);
  EXPECT_GT(Field(js, "\"oracle\": \\{\"amse\""), 0.0);
  // 4 GRID sentences of 3 s: 75 video frames each.
  EXPECT_NEAR(Field(js, "\"frames\""), 300, 8);
  EXPECT_NEAR(Field(js, "\"audio_seconds\""), 12.0, 0.5);
  EXPECT_GT(Field(js, "\"conversion_seconds\""), 0.0);
  EXPECT_GT(Field(js, "\"recognition_seconds\""), 0.0);
  EXPECT_GT(Field(js, "\"ph-hmm\": \\{[^}]*\"cpu_seconds\""), 0.0);
  for (const char* png : {"first-coefficient.png", "convergence.png", "systems.png"}) {
    EXPECT_GT(fs::file_size(plots + "/" + png), 1000u) << png;
  }
}

// Noise at given SNRs: one entry a kind and SNR, the same figures when rerun (seeded noise), and
// speech drowned at -10 dB recognised far worse than clean speech.
TEST_F(ChmmEval, NoiseConditionsAreScoredAndRepeatable) {
  std::string js[2];
  for (int run = 0; run < 2; ++run) {
    const std::string out = dir_ + "/noise" + std::to_string(run) + ".json";
    const std::string plots = dir_ + "/noise-plots";
    const test::ToolRun r = test::RunTool(
        CHMM_EVAL_EXE, "--data " + Quote(grid_) + " --list test.txt --limit 3 --bundle " +
                           Quote(dir_ + "/bundle") + " --json " + Quote(out) + " --cache " +
                           Quote(dir_ + "/cache") +
                           " --systems ph-hmm,ph-vi-chmm --noise white,babble --snr 30,-10"
                           " --babble-talkers 2 --threads " +
                           std::to_string(run + 1) + (run == 0 ? " --plots " + Quote(plots) : ""));
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.out.find("ACC in noise"), std::string::npos) << r.out;
    js[run] = ReadFileBytes(out);
    if (run == 0) {
      EXPECT_GT(fs::file_size(plots + "/noise.png"), 1000u);
    }
  }
  const auto noise_part = [](const std::string& s) {
    const size_t from = s.find("\"noise\": ["), to = s.find("\"conversion_system\"");
    return from == std::string::npos ? std::string() : s.substr(from, to - from);
  };
  ASSERT_FALSE(noise_part(js[0]).empty()) << js[0];
  EXPECT_EQ(noise_part(js[0]), noise_part(js[1]));  // seeded, and independent of the threads
  const std::regex entry(
      "\\{\"noise\": \"(white|babble)\", \"snr_db\": (-?[0-9.]+), "
      "\"phone_error_rate\": ([0-9.]+), \"systems\": \\{\"ph-hmm\"");
  std::vector<std::string> seen;
  double per_drowned = 0.0;
  for (std::sregex_iterator it(js[0].begin(), js[0].end(), entry), end; it != end; ++it) {
    seen.push_back((*it)[1].str() + "@" + std::to_string(std::stoi((*it)[2].str())));
    if ((*it)[1].str() == "white" && std::stod((*it)[2].str()) < 0) {
      per_drowned = std::stod((*it)[3].str());
    }
  }
  EXPECT_EQ(seen, (std::vector<std::string>{"white@30", "white@-10", "babble@30", "babble@-10"}));
  EXPECT_GT(per_drowned, Field(js[0], "\"phone_error_rate\"") + 0.2);
  EXPECT_NE(js[0].find("\"babble_talkers\": [\""), std::string::npos);
}

// GRID's official layout (s1/<id>.mpg, alignments/s1/<id>.align, no phone alignments): the
// reference phonemes come from the words and the dictionary, their timing (for the oracle) from
// the recognition model's forced alignment.
TEST_F(ChmmEval, WorksOnTheOfficialLayout) {
  const std::string root = dir_ + "/official";
  fs::create_directories(root + "/s1");
  fs::create_directories(root + "/alignments/s1");
  const Corpus shared(grid_);
  std::string list;
  for (const char* name : {"bbaf2n", "bbaf3s"}) {
    const std::string id = name;
    fs::copy_file(shared.MediaPath(id), root + "/s1/" + id + ".mpg",
                  fs::copy_options::overwrite_existing);
    fs::copy_file(shared.WordAlignmentPath(id), root + "/alignments/s1/" + id + ".align",
                  fs::copy_options::overwrite_existing);
    list += id + "\n";
  }
  WriteFileAtomic(root + "/list.txt", list);
  const std::string out = dir_ + "/official.json";
  const test::ToolRun r = test::RunTool(
      CHMM_EVAL_EXE, "--data " + Quote(root) + " --list " + Quote(root + "/list.txt") +
                         " --bundle " + Quote(dir_ + "/bundle") + " --json " + Quote(out) +
                         " --systems ph-hmm,ph-vi-chmm");
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string js = ReadFileBytes(out);
  EXPECT_NEAR(Field(js, "\"frames\""), 150, 4);
  EXPECT_GT(Field(js, "\"oracle\": \\{\"amse\""), 0.0);
  EXPECT_LT(Field(js, "\"phone_error_rate\""), 0.5);
}

TEST_F(ChmmEval, ConvertExportsTimingsAndParameters) {
  const std::string wav = grid_ + "/video/bbaf2n.mkv";
  const std::string vis = dir_ + "/v.htk", js = dir_ + "/t.json", tsv = dir_ + "/v.tsv";
  const test::ToolRun r = test::RunTool(
      CHMM_CONVERT_EXE, "--bundle " + Quote(dir_ + "/bundle") + " --audio " + Quote(wav) +
                            " --visual " + Quote(vis) + " --timings " + Quote(js) +
                            " --visemes-tsv " + Quote(tsv) + " --rate 25");
  ASSERT_EQ(r.status, 0) << r.err;
  const HtkFeatures f = ReadHtk(vis);
  EXPECT_EQ(f.dim, 90);
  EXPECT_EQ(f.sample_period, 400000);
  EXPECT_NEAR(static_cast<double>(f.frames), 74, 2);  // 2.96 s at 25 Hz
  const std::string timings = ReadFileBytes(js);
  EXPECT_NE(timings.find("\"phones\": [{\"label\": \"SIL\", \"start\": 0.00"), std::string::npos)
      << timings;
  EXPECT_NE(timings.find("\"visemes\""), std::string::npos);
  const std::string v = ReadFileBytes(tsv);
  EXPECT_TRUE(std::regex_search(v, std::regex("^0\\.00\t[0-9.]+\t[a-z0-9]+\n"))) << v;
  // The known transcript: forced alignment gives GRID's words' phonemes.
  const test::ToolRun t = test::RunTool(
      CHMM_CONVERT_EXE, "--bundle " + Quote(dir_ + "/bundle") + " --audio " + Quote(wav) +
                            " --text 'bin blue at f two now' --phones-tsv " + Quote(tsv));
  ASSERT_EQ(t.status, 0) << t.err;
  EXPECT_NE(t.err.find("B IH N B L UW AE T EH F T UW N AW"), std::string::npos) << t.err;
}

// Four test sentences end to end (12 s) through the stream converter with 4 s segments: every cut
// falls inside a silence of the sentences' own phone alignment, and the visual parameters do not
// jump there more than they move between ordinary frames (no seam).
TEST_F(ChmmEval, StreamSegmentsMeetInsidePauses) {
  const Corpus corpus(grid_);
  std::vector<std::string> ids = corpus.ReadList("test.txt");
  ids.resize(4);
  Eigen::MatrixXf audio(0, 39);
  std::vector<std::pair<int, int>> silences;  // frames [a, b) of the alignment's SIL
  for (const std::string& id : ids) {
    const std::string htk = dir_ + "/" + id + ".htk";
    const test::ToolRun r =
        test::RunTool(CHMM_FEATURES_EXE, Quote(corpus.MediaPath(id)) + " " + Quote(htk));
    ASSERT_EQ(r.status, 0) << r.err;
    const HtkFeatures f = ReadHtk(htk);
    const int base = static_cast<int>(audio.rows());
    audio.conservativeResize(base + f.frames, Eigen::NoChange);
    audio.bottomRows(f.frames) =
        Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            f.data.data(), f.frames, f.dim);
    for (const PhoneSegment& p : corpus.Phones(id)) {
      if (PhonemeIndex(p.phone) == SilPhoneme()) {
        silences.emplace_back(base + static_cast<int>(p.start * 100),
                              base + static_cast<int>(p.end * 100));
      }
    }
  }
  const Bundle b = LoadBundle(dir_ + "/bundle");
  const Recognizer rec(b.recognition, b.Bigram(), b.Pronunciations());
  StreamConverterOptions o;
  o.max_segment = 400;
  StreamConverter sc(b.System("ph-vi-chmm"), rec, o);
  const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows = audio;
  sc.Push(rows.data(), static_cast<int>(rows.rows()));
  sc.Finish();
  const std::vector<SegmentResult> segs = sc.Take();
  ASSERT_GE(segs.size(), 3u);
  Eigen::MatrixXf visual(audio.rows(), 90);
  for (const SegmentResult& s : segs) visual.middleRows(s.start, s.visual.rows()) = s.visual;
  // Frame-to-frame changes over the whole output, and their 95th percentile.
  std::vector<float> steps;
  for (Eigen::Index t = 1; t < visual.rows(); ++t) {
    steps.push_back((visual.row(t) - visual.row(t - 1)).norm());
  }
  std::vector<float> sorted = steps;
  std::sort(sorted.begin(), sorted.end());
  const float p95 = sorted[sorted.size() * 95 / 100];
  for (size_t i = 0; i + 1 < segs.size(); ++i) {
    const int cut = static_cast<int>(segs[i].end());
    bool in_silence = false;
    for (const auto& [a, e] : silences) in_silence |= a <= cut && cut < e;
    EXPECT_TRUE(in_silence) << "cut at frame " << cut;
    EXPECT_LE(steps[cut - 1], p95) << "a jump at the cut (frame " << cut << ")";
  }
}

TEST_F(ChmmEval, BadInputGivesOneLineErrors) {
  const std::string b = Quote(dir_ + "/bundle");
  struct Case {
    std::string exe, args, message;
  } cases[] = {
      {CHMM_EVAL_EXE, "--data " + Quote(grid_) + " --list test.txt --bundle /nonexistent --json x",
       "/nonexistent"},
      {CHMM_EVAL_EXE, "--data " + Quote(grid_) + " --list nosuch.txt --bundle " + b + " --json x",
       "nosuch.txt"},
      {CHMM_EVAL_EXE,
       "--data " + Quote(grid_) + " --list test.txt --bundle " + b + " --json x --systems ph-xyz",
       "ph-xyz"},
      {CHMM_EVAL_EXE, "--data " + Quote(grid_) + " --list test.txt", "required"},
      {CHMM_EVAL_EXE,
       "--data " + Quote(grid_) + " --list test.txt --bundle " + b + " --json x --grammar words",
       "--grammar"},
      {CHMM_EVAL_EXE,
       "--data " + Quote(grid_) + " --list test.txt --bundle " + b + " --json x --snr 10",
       "--snr needs --noise"},
      {CHMM_EVAL_EXE,
       "--data " + Quote(grid_) + " --list test.txt --bundle " + b + " --json x --noise pink",
       "pink"},
      {CHMM_EVAL_EXE,
       "--data " + Quote(grid_) + " --list test.txt --bundle " + b +
           " --json x --noise white --snr 10,loud",
       "loud"},
      {CHMM_CONVERT_EXE, "--bundle " + b + " --audio /nonexistent.wav --timings x", "nonexistent"},
      {CHMM_CONVERT_EXE,
       "--bundle " + b + " --audio " + Quote(grid_ + "/video/bbaf2n.mkv") +
           " --timings x --text 'bin zebra'",
       "zebra"},
      {CHMM_CONVERT_EXE, "--bundle " + b + " --audio " + Quote(grid_ + "/video/bbaf2n.mkv"),
       "at least one output"},
      {CHMM_CONVERT_EXE,
       "--bundle " + b + " --audio " + Quote(grid_ + "/video/bbaf2n.mkv") +
           " --timings x --system ph-nope",
       "ph-nope"},
  };
  for (const Case& c : cases) {
    const test::ToolRun r = test::RunTool(c.exe, c.args);
    EXPECT_NE(r.status, 0) << c.args;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_LE(std::count(r.err.begin(), r.err.end(), '\n'), 2) << r.err;
  }
}

}  // namespace
}  // namespace chmm
