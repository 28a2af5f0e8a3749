// chmm-phones on real GRID sentences: hand-written hypotheses scored against the corpus's
// reference phones (exact, one phone changed, fillers and stress digits), our recogniser with a
// small bundle trained here (its own hypotheses scored again as a file give the same counts; WAVs
// in --audio-dir give what the video gives), and one-line errors for bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <map>
#include <regex>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/binio.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/units.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using test::Quote;

double Field(const std::string& js, const std::string& key) {
  std::smatch m;
  const std::regex re("\"" + key + "\"\\s*:\\s*(-?[0-9.eE+-]+)");
  if (!std::regex_search(js, m, re)) {
    ADD_FAILURE() << "no " << key << " in " << js;
    return -1.0;
  }
  return std::stod(m[1].str());
}

// The phone error counts of a JSON: reference, substitutions, deletions, insertions.
std::vector<int> Counts(const std::string& js) {
  return {static_cast<int>(Field(js, "reference")), static_cast<int>(Field(js, "substitutions")),
          static_cast<int>(Field(js, "deletions")), static_cast<int>(Field(js, "insertions"))};
}

// The hypotheses of a JSON's per_sentence list, by sentence.
std::map<std::string, std::string> Hypotheses(const std::string& js) {
  std::map<std::string, std::string> out;
  const std::regex re("\\{\"id\": \"([a-z0-9]+)\"[^}]*\"hypothesis\": \"([A-Z ]*)\"\\}");
  for (auto it = std::sregex_iterator(js.begin(), js.end(), re); it != std::sregex_iterator();
       ++it) {
    out[(*it)[1].str()] = (*it)[2].str();
  }
  return out;
}

int Lines(const std::string& s) { return static_cast<int>(std::count(s.begin(), s.end(), '\n')); }

class ChmmPhones : public ::testing::Test {
 protected:
  void SetUp() override {
    grid_ = test::GridDirOrEmpty();
    if (grid_.empty()) {
      if (test::InCi()) FAIL() << "GRID is required under CI=true";
      GTEST_SKIP() << "GRID not found (set CHMM_GRID_DIR)";
    }
    const Corpus corpus(grid_);
    ids_ = corpus.ReadList("test.txt");
    ids_.resize(2);
    dir_ = test::TempDir() + "/phones";
    fs::create_directories(dir_);
    list_ = dir_ + "/list.txt";
    WriteFileAtomic(list_, ids_[0] + "\n" + ids_[1] + "\n");
    for (const std::string& id : ids_) {
      std::vector<std::string> phones;
      for (const PhoneSegment& p : corpus.Phones(id)) {
        if (PhonemeIndex(p.phone) != SilPhoneme()) phones.push_back(p.phone);
      }
      reference_.push_back(phones);
    }
  }
  // The sentence's reference phones as one hypothesis line's phones.
  std::string Spelled(size_t k) const {
    std::string s;
    for (const std::string& p : reference_[k]) s += (s.empty() ? "" : " ") + p;
    return s;
  }
  test::ToolRun Score(const std::string& hypotheses, const std::string& json = "") const {
    const std::string path = dir_ + "/hyp.txt";
    WriteFileAtomic(path, hypotheses);
    return test::RunTool(CHMM_PHONES_EXE, "--data " + Quote(grid_) + " --list " + Quote(list_) +
                                              " --hypotheses " + Quote(path) +
                                              (json.empty() ? "" : " --json " + Quote(json)));
  }
  int ReferenceLength() const {
    return static_cast<int>(reference_[0].size() + reference_[1].size());
  }
  std::string grid_, dir_, list_;
  std::vector<std::string> ids_;
  std::vector<std::vector<std::string>> reference_;  // without silence
};

TEST_F(ChmmPhones, TheReferencePhonesScoreZero) {
  const std::string js = dir_ + "/exact.json";
  const test::ToolRun r =
      Score(ids_[0] + " SIL " + Spelled(0) + " SIL\n" + ids_[1] + " " + Spelled(1) + "\n", js);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("PER 0.00%"), std::string::npos) << r.out;
  const std::string j = ReadFileBytes(js);
  EXPECT_EQ(Field(j, "phone_error_rate"), 0.0);
  EXPECT_EQ(Counts(j), (std::vector<int>{ReferenceLength(), 0, 0, 0}));
  EXPECT_EQ(Field(j, "sentences"), 2.0);
  // Nothing timed without a recogniser.
  EXPECT_EQ(j.find("audio_seconds"), std::string::npos);
}

TEST_F(ChmmPhones, OneChangedPhoneIsOneSubstitution) {
  std::vector<std::string> changed = reference_[1];
  const size_t k = changed.size() / 2;
  changed[k] = changed[k] == "AA" ? "AE" : "AA";
  std::string line = ids_[1];
  for (const std::string& p : changed) line += " " + p;
  const std::string js = dir_ + "/one.json";
  const test::ToolRun r = Score(ids_[0] + " " + Spelled(0) + "\n" + line + "\n", js);
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string j = ReadFileBytes(js);
  EXPECT_EQ(Counts(j), (std::vector<int>{ReferenceLength(), 1, 0, 0}));
  EXPECT_NEAR(Field(j, "phone_error_rate"), 1.0 / ReferenceLength(), 1e-4);
  // And one phone left out is one deletion, one more is one insertion.
  changed = reference_[1];
  changed.erase(changed.begin() + static_cast<long>(k));
  line = ids_[1];
  for (const std::string& p : changed) line += " " + p;
  const test::ToolRun d = Score(ids_[0] + " " + Spelled(0) + " T\n" + line + "\n", js);
  ASSERT_EQ(d.status, 0) << d.err;
  EXPECT_EQ(Counts(ReadFileBytes(js)), (std::vector<int>{ReferenceLength(), 0, 1, 1}));
}

TEST_F(ChmmPhones, FillersStressDigitsAndCaseAreIgnored) {
  // Lower case with stress digits, every kind of silence between the phones, a comment, a blank
  // line, CRLF, and lines of sentences that are not in the list.
  std::string line = ids_[0] + " +NSN+ sil";
  for (size_t i = 0; i < reference_[0].size(); ++i) {
    std::string p = reference_[0][i];
    std::transform(p.begin(), p.end(), p.begin(), [](char c) { return std::tolower(c); });
    const bool vowel = std::string("aeiou").find(p[0]) != std::string::npos;
    line += " " + p + (vowel ? std::to_string(i % 3) : "");
    if (i % 4 == 1) line += " +SPN+ sp +BREATH+ SP +UH+";
  }
  const std::string hyps = "# pocketsphinx allphone, converted\n\nsomeid B IH N\n" + line +
                           " SIL\r\n" + ids_[1] + " " + Spelled(1) + " +NOISE+\n";
  const std::string js = dir_ + "/fillers.json";
  const test::ToolRun r = Score(hyps, js);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(Counts(ReadFileBytes(js)), (std::vector<int>{ReferenceLength(), 0, 0, 0}));
}

TEST_F(ChmmPhones, BadHypothesisFilesAreOneLineErrors) {
  const std::string good0 = ids_[0] + " " + Spelled(0) + "\n";
  const std::string good1 = ids_[1] + " " + Spelled(1) + "\n";
  struct Case {
    std::string file, message;
  } cases[] = {
      {good0, "no hypothesis for sentence " + ids_[1]},
      {good0 + "B IH N (" + ids_[1] + " -9621)\n", "hyp.txt:2: not '<id> PHONE ...'"},
      {good0 + good1 + ids_[1] + " B\n", "hyp.txt:3: sentence " + ids_[1] + " again"},
      {good0 + ids_[1] + " B IH XX N\n", "hyp.txt:2: unknown phone 'XX' (" + ids_[1] + ")"},
      {good0 + ids_[1] + " B IH N (" + ids_[1] + ")\n", "unknown phone '(" + ids_[1] + ")'"},
      {good0 + ids_[1] + " B 1 N\n", "unknown phone '1'"},
  };
  for (const Case& c : cases) {
    const test::ToolRun r = Score(c.file);
    EXPECT_EQ(r.status, 1) << c.file;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.file << "\n" << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
  }
}

TEST_F(ChmmPhones, BadOptionsAreOneLineErrors) {
  const std::string hyp = dir_ + "/ok.txt";
  WriteFileAtomic(hyp, ids_[0] + " B\n" + ids_[1] + " B\n");
  const std::string data = "--data " + Quote(grid_);
  struct Case {
    std::string args, message;
    int status;
  } cases[] = {
      {"--list " + Quote(list_) + " --hypotheses " + Quote(hyp), "--data and --list", 2},
      {data + " --hypotheses " + Quote(hyp), "--data and --list", 2},
      {data + " --list " + Quote(list_), "one of --bundle", 2},
      {data + " --list " + Quote(list_) + " --hypotheses " + Quote(hyp) + " --bundle b",
       "one of --bundle", 2},
      {data + " --list " + Quote(list_) + " --hypotheses " + Quote(hyp) + " --audio-dir d",
       "--audio-dir goes with --bundle", 2},
      {data + " --list " + Quote(list_) + " --hypotheses " + Quote(hyp) + " --beam 3",
       "unknown option --beam", 2},
      {data + " --list " + Quote(list_) + " --hypotheses", "--hypotheses needs a value", 2},
      {data + " --list " + Quote(list_) + " --bundle b --lm-scale x", "--lm-scale", 2},
      {data + " --list " + Quote(list_) + " --hypotheses /nonexistent/h.txt", "/nonexistent/h.txt",
       1},
      {data + " --list nosuch.txt --hypotheses " + Quote(hyp), "nosuch.txt", 1},
      {"--data /nonexistent --list " + Quote(list_) + " --hypotheses " + Quote(hyp), "/nonexistent",
       1},
      {data + " --list " + Quote(list_) + " --bundle /nonexistent/b", "/nonexistent/b", 1},
  };
  for (const Case& c : cases) {
    const test::ToolRun r = test::RunTool(CHMM_PHONES_EXE, c.args);
    EXPECT_EQ(r.status, c.status) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_EQ(Lines(r.err), 1) << c.args << "\n" << r.err;
  }
  // A list with an id that has no media names both.
  const std::string bad = dir_ + "/bad-list.txt";
  WriteFileAtomic(bad, ids_[0] + "\nzzzz9z\n");
  const test::ToolRun r = test::RunTool(
      CHMM_PHONES_EXE, data + " --list " + Quote(bad) + " --hypotheses " + Quote(hyp));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("zzzz9z"), std::string::npos) << r.err;
}

// Our recogniser, on a bundle of the recognition model and one system trained here.
class ChmmPhonesBundle : public ChmmPhones {
 protected:
  static void SetUpTestSuite() {
    const std::string grid = test::GridDirOrEmpty();
    if (grid.empty()) return;
    bundle_ = test::TempDir() + "/phones-bundle";
    const test::ToolRun r = test::RunTool(
        CHMM_TRAIN_EXE, "--data " + Quote(grid) + " --list train.txt --limit 12 --val val.txt" +
                            " --val-limit 2 --max-components 2 --max-iterations 2" +
                            " --per-sentence 4 --systems ph-hmm --jaw-sentences 0 --out " +
                            Quote(bundle_));
    if (r.status != 0) train_err_ = r.err.empty() ? "chmm-train failed" : r.err;
  }
  void SetUp() override {
    ChmmPhones::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    ASSERT_TRUE(train_err_.empty()) << train_err_;
  }
  test::ToolRun Recognise(const std::string& json, const std::string& extra = "") const {
    return test::RunTool(CHMM_PHONES_EXE, "--data " + Quote(grid_) + " --list " + Quote(list_) +
                                              " --bundle " + Quote(bundle_) + " --json " +
                                              Quote(json) + extra);
  }
  static std::string bundle_, train_err_;
};
std::string ChmmPhonesBundle::bundle_, ChmmPhonesBundle::train_err_;

// Writes 16 kHz mono S16 samples as a WAV with the plain 44-byte header.
void WriteWav(const std::string& path, const std::vector<float>& samples) {
  std::string s = "RIFF";
  const uint32_t data_bytes = static_cast<uint32_t>(samples.size() * 2);
  binio::PutU32(&s, 36 + data_bytes);
  s += "WAVEfmt ";
  binio::PutU32(&s, 16);
  s += std::string("\x01\x00\x01\x00", 4);  // PCM, one channel
  binio::PutU32(&s, 16000);
  binio::PutU32(&s, 32000);
  s += std::string("\x02\x00\x10\x00", 4);  // 2 bytes a frame, 16 bits
  s += "data";
  binio::PutU32(&s, data_bytes);
  for (const float v : samples) {
    const auto x = static_cast<int16_t>(std::lround(std::clamp(v, -32768.0f, 32767.0f)));
    const auto u = static_cast<uint16_t>(x);
    s += static_cast<char>(u & 0xff);
    s += static_cast<char>(u >> 8);
  }
  WriteFileAtomic(path, s);
}

TEST_F(ChmmPhonesBundle, RecognisesAndScoresItsOwnOutputAlike) {
  const std::string js = dir_ + "/ours.json";
  const test::ToolRun r = Recognise(js);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("x real time"), std::string::npos) << r.out;
  const std::string j = ReadFileBytes(js);
  const double per = Field(j, "phone_error_rate");
  EXPECT_GE(per, 0.0);
  EXPECT_LT(per, 0.8);  // a 12-sentence model on this speaker, with the phone bigram
  const std::vector<int> counts = Counts(j);
  EXPECT_EQ(counts[0], ReferenceLength());
  EXPECT_NEAR(Field(j, "audio_seconds"), 6.0, 0.1);  // two 3 s sentences
  EXPECT_GT(Field(j, "recognition_cpu_seconds"), 0.0);
  EXPECT_GT(Field(j, "x_real_time"), 0.0);
  // Its hypotheses as a file: the same counts.
  const std::map<std::string, std::string> hyps = Hypotheses(j);
  ASSERT_EQ(hyps.size(), 2u) << j;
  std::string file;
  for (const auto& [id, phones] : hyps) file += id + " " + phones + "\n";
  const std::string again = dir_ + "/again.json";
  const test::ToolRun s = Score(file, again);
  ASSERT_EQ(s.status, 0) << s.err;
  EXPECT_EQ(Counts(ReadFileBytes(again)), counts);
}

TEST_F(ChmmPhonesBundle, AudioDirWavsGiveWhatTheVideoGives) {
  const Corpus corpus(grid_);
  const std::string wavs = dir_ + "/wav";
  fs::create_directories(wavs);
  for (const std::string& id : ids_) {
    WriteWav(wavs + "/" + id + ".wav", media::DecodeAudio(corpus.MediaPath(id), 16000));
  }
  const std::string from_video = dir_ + "/video.json", from_wav = dir_ + "/wav.json";
  const test::ToolRun v = Recognise(from_video);
  ASSERT_EQ(v.status, 0) << v.err;
  const test::ToolRun w = Recognise(from_wav, " --audio-dir " + Quote(wavs));
  ASSERT_EQ(w.status, 0) << w.err;
  const std::string jv = ReadFileBytes(from_video), jw = ReadFileBytes(from_wav);
  EXPECT_EQ(Hypotheses(jw), Hypotheses(jv));
  EXPECT_EQ(Counts(jw), Counts(jv));
  EXPECT_NEAR(Field(jw, "audio_seconds"), Field(jv, "audio_seconds"), 1e-3);
  // A sentence without its WAV is named.
  fs::remove(wavs + "/" + ids_[1] + ".wav");
  const test::ToolRun m = Recognise(from_wav, " --audio-dir " + Quote(wavs));
  EXPECT_EQ(m.status, 1);
  EXPECT_NE(m.err.find(ids_[1] + ".wav: missing"), std::string::npos) << m.err;
  EXPECT_EQ(Lines(m.err), 1) << m.err;
}

}  // namespace
}  // namespace chmm
