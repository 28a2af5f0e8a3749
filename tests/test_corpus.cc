// GRID reader on the real corpus: both layouts, lists, alignments, decoded audio and video frames.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "chmm-media.h"
#include "chmm/corpus.h"
#include "chmm/mfcc.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;

TEST(Corpus, SharedLayoutListsAndAlignments) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  EXPECT_EQ(c.layout(), CorpusLayout::kShared);
  EXPECT_TRUE(c.HasPhoneAlignments());
  const auto ids = c.Ids();
  EXPECT_EQ(ids.size(), 900u);
  const auto train = c.ReadList("train.txt");
  const auto val = c.ReadList("val.txt");
  const auto test = c.ReadList("test.txt");
  EXPECT_EQ(train.size(), 800u);
  EXPECT_EQ(val.size(), 50u);
  EXPECT_EQ(test.size(), 50u);
  // Every sentence's alignments parse, nest, and span the same 3 s.
  for (const std::string& id : ids) {
    const auto words = c.Words(id);
    const auto phones = c.Phones(id);
    ASSERT_GE(words.size(), 7u) << id;  // sil + six words (+ sp) + sil
    EXPECT_EQ(words.front().word, "sil") << id;
    EXPECT_EQ(words.front().start, 0) << id;
    EXPECT_NEAR(words.back().end / double(kGridUnitsPerSecond), phones.back().end, 0.05) << id;
    for (const PhoneSegment& p : phones) {
      ASSERT_LT(p.start, p.end + 1e-9) << id;
      ASSERT_FALSE(p.phone.empty());
    }
  }
}

TEST(Corpus, ListErrorsNameTheFileAndId) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  const std::string list = test::TempDir() + "/list.txt";
  std::ofstream(list) << "bbaf2n\nzzzz9z\n";
  try {
    c.ReadList(list);
    FAIL() << "accepted an id without media";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("zzzz9z"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(list), std::string::npos) << e.what();
  }
  EXPECT_THROW(c.ReadList("no-such-list.txt"), std::runtime_error);
  EXPECT_THROW(c.Words("zzzz9z"), std::runtime_error);
}

TEST(Corpus, NotAGridFolderIsRefused) {
  EXPECT_THROW(Corpus("/nonexistent/grid"), std::runtime_error);
  try {
    Corpus c(test::TempDir());
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("not a GRID folder"), std::string::npos) << e.what();
  }
}

// GRID's official layout: s1/<id>.mpg with alignments/s1/<id>.align, no phones.
TEST(Corpus, OfficialLayoutIsDetectedAndRead) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus shared(dir);
  const std::string root = test::TempDir() + "/official";
  fs::create_directories(root + "/s1");
  fs::create_directories(root + "/alignments/s1");
  for (const std::string id : {"bbaf2n", "bbaf3s"}) {
    fs::copy_file(shared.MediaPath(id), root + "/s1/" + id + ".mpg", fs::copy_options::overwrite_existing);
    fs::copy_file(shared.WordAlignmentPath(id), root + "/alignments/s1/" + id + ".align",
                  fs::copy_options::overwrite_existing);
  }
  const Corpus c(root);
  EXPECT_EQ(c.layout(), CorpusLayout::kOfficial);
  EXPECT_FALSE(c.HasPhoneAlignments());
  EXPECT_EQ(c.Ids(), (std::vector<std::string>{"bbaf2n", "bbaf3s"}));
  EXPECT_EQ(c.Words("bbaf2n").size(), shared.Words("bbaf2n").size());
  EXPECT_THROW(c.Phones("bbaf2n"), std::runtime_error);
  EXPECT_EQ(c.MediaPath("bbaf2n"), root + "/s1/bbaf2n.mpg");
  EXPECT_EQ(media::DecodeAudio(c.MediaPath("bbaf2n")).size(), media::DecodeAudio(shared.MediaPath("bbaf2n")).size());
}

TEST(Media, GridAudioIs16kMonoOnThe16BitScale) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  const std::vector<float> s = media::DecodeAudio(c.MediaPath("bbaf2n"));
  EXPECT_NEAR(s.size() / 16000.0, 3.0, 0.03);
  float peak = 0.0f;
  double sum_sq = 0.0;
  for (float v : s) {
    peak = std::max(peak, std::fabs(v));
    sum_sq += double(v) * v;
    ASSERT_EQ(v, std::nearbyint(v)) << "FLAC 16-bit samples must stay integers";
  }
  EXPECT_GT(peak, 1000.0f);
  EXPECT_LE(peak, 32768.0f);
  EXPECT_GT(std::sqrt(sum_sq / s.size()), 100.0);
  // Speech is where the alignment says: more energy inside the words than in the leading silence.
  const auto words = c.Words("bbaf2n");
  auto rms = [&](double a, double b) {
    double e = 0;
    const size_t i0 = size_t(a * 16000), i1 = std::min(s.size(), size_t(b * 16000));
    for (size_t i = i0; i < i1; ++i) e += double(s[i]) * s[i];
    return std::sqrt(e / std::max<size_t>(1, i1 - i0));
  };
  const double speech = rms(words[1].start / 25000.0, words[words.size() - 2].end / 25000.0);
  const double lead = rms(0.05, words[0].end / 25000.0 - 0.05);
  EXPECT_GT(speech, 4 * lead);
}

TEST(Media, VideoFramesHaveExactTimestamps) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  int n = 0;
  media::ForEachVideoFrame(c.MediaPath("bbaf2n"), [&](const media::VideoFrame& f) {
    EXPECT_EQ(f.width, 360);
    EXPECT_EQ(f.height, 288);
    EXPECT_EQ(f.rgb.size(), 360u * 288 * 3);
    EXPECT_EQ(f.pts_ns, int64_t(n) * 40000000) << "frame " << n;
    ++n;
    return true;
  });
  EXPECT_GE(n, 74);
  EXPECT_LE(n, 75);
  int seen = 0;
  media::ForEachVideoFrame(c.MediaPath("bbaf2n"), [&](const media::VideoFrame&) { return ++seen < 3; });
  EXPECT_EQ(seen, 3);
}

TEST(Media, BadFilesGiveOneLineErrorsNamingThem) {
  const std::string d = test::TempDir();
  std::ofstream(d + "/empty.wav");
  std::ofstream(d + "/text.wav") << "this is not audio at all, just some words in a file\n";
  std::ofstream(d + "/random.mkv") << std::string("\x1a\x45\xdf\xa3garbage\x01\x02\x03", 16);
  for (const std::string name : {"missing.wav", "empty.wav", "text.wav", "random.mkv"}) {
    const std::string path = d + "/" + name;
    try {
      media::DecodeAudio(path);
      ADD_FAILURE() << name << " was accepted";
    } catch (const std::runtime_error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(msg.rfind(path, 0), 0u) << msg;
      EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    }
  }
}

}  // namespace
}  // namespace chmm

namespace chmm {
namespace {

// GRID's own files are MPEG-1 video with MP2 audio at 44.1 kHz stereo in an MPEG program stream.
// Make one from a shared sentence and check that the reader decodes it to the same speech.
TEST(Media, OfficialMpegProgramStreamDecodes) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  const std::string mpg = test::TempDir() + "/bbaf2n.mpg";
  const std::string cmd =
      "gst-launch-1.0 -q filesrc location='" + c.MediaPath("bbaf2n") +
      "' ! matroskademux name=d d.video_0 ! queue ! h264parse ! avdec_h264 ! videoconvert ! "
      "video/x-raw,format=I420 ! mpeg2enc format=0 ! mpegvideoparse ! avmux_mpeg name=m ! filesink location='" +
      mpg + "' d.audio_0 ! queue ! flacparse ! flacdec ! audioconvert ! audioresample ! "
      "audio/x-raw,rate=44100,channels=2 ! avenc_mp2 ! mpegaudioparse ! m. >/dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;

  const std::vector<float> ref = media::DecodeAudio(c.MediaPath("bbaf2n"));
  const std::vector<float> got = media::DecodeAudio(mpg);
  // The same 3 s of speech, within the MP2 codec's frame padding.
  ASSERT_NEAR(double(got.size()), double(ref.size()), 1600.0);
  int64_t nr = 0, ng = 0;
  const std::vector<float> fr = ComputeMfcc(MfccOptions(), ref.data(), ref.size(), &nr);
  const std::vector<float> fg = ComputeMfcc(MfccOptions(), got.data(), got.size(), &ng);
  // MP2's synthesis filterbank delays the sound by about 12 ms (one frame), which GStreamer's decoder
  // keeps; look for the best lag within two frames.
  for (int d : {0, 1, 12}) {  // c1, c2, E
    double best = -1.0;
    int best_lag = 0;
    for (int lag = -2; lag <= 2; ++lag) {
      double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
      int64_t n = 0;
      for (int64_t t = 2; t + 2 < std::min(nr, ng); ++t, ++n) {
        const double a = fr[t * 39 + d], b = fg[(t + lag) * 39 + d];
        sa += a, sb += b, saa += a * a, sbb += b * b, sab += a * b;
      }
      const double corr = (sab - sa * sb / n) / std::sqrt((saa - sa * sa / n) * (sbb - sb * sb / n));
      if (corr > best) best = corr, best_lag = lag;
    }
    EXPECT_GT(best, 0.95) << "coefficient " << d << " at lag " << best_lag;
    EXPECT_LE(std::abs(best_lag), 1) << "coefficient " << d;
  }
  int frames = 0;
  media::ForEachVideoFrame(mpg, [&](const media::VideoFrame& f) {
    EXPECT_EQ(f.width, 360);
    EXPECT_EQ(f.height, 288);
    // MPEG timestamps are 90 kHz ticks: exact to one tick (11.1 us).
    EXPECT_NEAR(double(f.pts_ns), frames * 40e6, 11200.0) << "frame " << frames;
    ++frames;
    return true;
  });
  EXPECT_GE(frames, 74);
}

}  // namespace
}  // namespace chmm
