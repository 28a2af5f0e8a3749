// chmm-features as a user runs it: real media in, HTK file out, clear errors and no stray output.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "chmm-media.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/htk.h"
#include "chmm/mfcc.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;

using test::Quote;
using test::ToolRun;

ToolRun Exec(const std::string& args) { return test::RunTool(CHMM_FEATURES_EXE, args); }

void GstLaunch(const std::string& pipeline) {
  const std::string cmd = "gst-launch-1.0 -q " + pipeline + " >/dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
}

// A folder with nothing in it but what the test puts there.
std::string Fresh(const std::string& name) {
  const std::string d = test::TempDir() + "/" + name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

size_t Entries(const std::string& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), fs::directory_iterator()));
}

TEST(ChmmFeatures, HelpAndUsage) {
  const ToolRun help = Exec("--help");
  EXPECT_EQ(help.status, 0);
  EXPECT_NE(help.out.find("Usage: chmm-features"), std::string::npos);
  const ToolRun none = Exec("");
  EXPECT_EQ(none.status, 2);
  EXPECT_NE(none.err.find("chmm-features:"), std::string::npos);
  EXPECT_EQ(Exec("--bogus a b").status, 2);
  EXPECT_EQ(Exec("--num-ceps 40 a b").status, 2);
}

TEST(ChmmFeatures, GridSentenceMatchesTheLibraryAndHtkLayout) {
  CHMM_REQUIRE_GRID(grid);
  const Corpus c(grid);
  const std::string d = Fresh("grid");
  const std::string out = d + "/bbaf2n.htk";
  const ToolRun r = Exec(Quote(c.MediaPath("bbaf2n")) + " " + Quote(out));
  ASSERT_EQ(r.status, 0) << r.err;
  const HtkFeatures f = ReadHtk(out);
  EXPECT_EQ(f.dim, 39);
  EXPECT_EQ(f.parm_kind, 838);
  EXPECT_EQ(ParmKindName(f.parm_kind), "MFCC_E_D_A");
  EXPECT_EQ(f.sample_period, 100000);
  const std::vector<float> audio = media::DecodeAudio(c.MediaPath("bbaf2n"));
  int64_t frames = 0;
  const std::vector<float> want = ComputeMfcc(MfccOptions(), audio.data(), audio.size(), &frames);
  EXPECT_EQ(f.frames, frames);
  EXPECT_EQ(f.frames, (static_cast<int64_t>(audio.size()) - 400) / 160 + 1);
  EXPECT_EQ(f.data, want);
  EXPECT_EQ(Entries(d), 1u) << "a temporary file was left behind";
}

TEST(ChmmFeatures, DecodesWavFlacMp3AndResamples) {
  const std::string d = Fresh("formats");
  // Two seconds of a 440 Hz tone at 44.1 kHz stereo, in three containers.
  const std::string src = "audiotestsrc num-buffers=86 samplesperbuffer=1024 freq=440 volume=0.3 ! "
                          "audio/x-raw,rate=44100,channels=2 ! audioconvert ! ";
  GstLaunch(src + "wavenc ! filesink location=" + Quote(d + "/a.wav"));
  GstLaunch(src + "flacenc ! filesink location=" + Quote(d + "/a.flac"));
  GstLaunch(src + "lamemp3enc ! filesink location=" + Quote(d + "/a.mp3"));
  for (const std::string ext : {"wav", "flac", "mp3"}) {
    const std::string out = d + "/" + ext + ".htk";
    const ToolRun r = Exec(Quote(d + "/a." + ext) + " " + Quote(out));
    ASSERT_EQ(r.status, 0) << ext << ": " << r.err;
    const HtkFeatures f = ReadHtk(out);
    // 86 * 1024 samples at 44.1 kHz = 1.997 s -> about 197 frames (mp3 adds encoder padding).
    EXPECT_NEAR(f.frames, 197, ext == "mp3" ? 6 : 1) << ext;
    // A steady tone: energy well above silence and nearly constant in the middle.
    const float e = f.data[100 * 39 + 12];
    EXPECT_GT(e, 15.0f) << ext;
    EXPECT_NEAR(f.data[50 * 39 + 12], e, 0.05f) << ext;
  }
}

TEST(ChmmFeatures, SilenceIsValidInput) {
  const std::string d = Fresh("silence");
  GstLaunch("audiotestsrc wave=silence num-buffers=10 samplesperbuffer=1600 ! audio/x-raw,rate=16000,channels=1,format=S16LE ! wavenc ! filesink location=" +
            Quote(d + "/s.wav"));
  const ToolRun r = Exec(Quote(d + "/s.wav") + " " + Quote(d + "/s.htk"));
  ASSERT_EQ(r.status, 0) << r.err;
  const HtkFeatures f = ReadHtk(d + "/s.htk");
  EXPECT_EQ(f.frames, 98);
  for (float v : f.data) ASSERT_TRUE(std::isfinite(v));
}

TEST(ChmmFeatures, BadInputsGiveOneLineErrorsAndNoOutput) {
  const std::string d = Fresh("bad");
  std::ofstream(d + "/empty.wav");
  std::ofstream(d + "/text.mp4") << "not a video, just text pretending to be one\n";
  std::ofstream(d + "/noise.bin") << std::string(4096, '\x5a');
  GstLaunch("videotestsrc num-buffers=10 ! x264enc ! matroskamux ! filesink location=" + Quote(d + "/video-only.mkv"));
  const size_t before = Entries(d);
  for (const std::string name : {"missing.wav", "empty.wav", "text.mp4", "noise.bin", "video-only.mkv"}) {
    const std::string out = d + "/" + name + ".htk";
    const ToolRun r = Exec(Quote(d + "/" + name) + " " + Quote(out));
    EXPECT_EQ(r.status, 1) << name << ": " << r.err;
    EXPECT_EQ(r.err.rfind("chmm-features: " + d + "/" + name + ": ", 0), 0u) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(fs::exists(out)) << name;
  }
  EXPECT_EQ(Entries(d), before) << "output or temporary files were left behind";
}

TEST(ChmmFeatures, UnwritableOutputIsAnError) {
  CHMM_REQUIRE_GRID(grid);
  const Corpus c(grid);
  const ToolRun r = Exec(Quote(c.MediaPath("bbaf2n")) + " /nonexistent-dir/x.htk");
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("/nonexistent-dir/x.htk"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace chmm
