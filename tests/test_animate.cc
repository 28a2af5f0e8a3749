// pipelines/animate.sh end to end on real GRID sentences, with a small bundle trained here: the
// MP4's duration, size, audio and attribution; the pixels far from the mouth as a plain H.264
// encode of the background leaves them, the mouth box changed and moving; a background shorter than
// the audio under each background-loop mode; one-line errors for bad input, with no file left
// behind.
#include <gst/app/gstappsink.h>
#include <gst/audio/audio.h>
#include <gst/gst.h>
#include <gst/pbutils/pbutils.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "chmm/corpus.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using test::Quote;

constexpr double kFrame = 0.040;  // one video frame at 25/1, the duration tolerance

struct Box {
  int x = 0, y = 0, w = 0, h = 0;
  bool valid = false;
};

// A video decoded to packed RGB (width * 3 bytes a row), with mouthtrack's box per frame when
// asked.
struct Video {
  int width = 0, height = 0;
  std::vector<std::vector<uint8_t>> frames;
  std::vector<Box> mouths;
  std::vector<double> times;  // each frame's running time, seconds (qtdemux's segment applied)
  std::string error;
};

// Runs a launch line ending in "appsink name=sink" to EOS and hands each sample to `take`.
template <typename Take>
std::string PullAll(const std::string& launch, Take take) {
  GError* err = nullptr;
  GstElement* pipeline = gst_parse_launch(launch.c_str(), &err);
  if (!pipeline) {
    std::string msg = err ? err->message : "parse failed";
    g_clear_error(&err);
    return msg;
  }
  GstElement* sink = gst_bin_get_by_name(GST_BIN(pipeline), "sink");
  std::string error;
  if (gst_element_set_state(pipeline, GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) {
    error = "cannot play " + launch;
  }
  while (error.empty()) {
    GstSample* s = gst_app_sink_try_pull_sample(GST_APP_SINK(sink), 60 * GST_SECOND);
    if (!s) break;
    take(s);
    gst_sample_unref(s);
  }
  GstBus* bus = gst_element_get_bus(pipeline);
  if (GstMessage* m = gst_bus_pop_filtered(bus, GST_MESSAGE_ERROR)) {
    GError* e = nullptr;
    gst_message_parse_error(m, &e, nullptr);
    error = e->message;
    g_error_free(e);
    gst_message_unref(m);
  } else if (error.empty() && !gst_app_sink_is_eos(GST_APP_SINK(sink))) {
    error = "no EOS within 60 s: " + launch;
  }
  gst_object_unref(bus);
  gst_element_set_state(pipeline, GST_STATE_NULL);
  gst_object_unref(sink);
  gst_object_unref(pipeline);
  return error;
}

std::string Location(const std::string& path) {
  // gst_parse_launch's own quoting: a double-quoted value.
  return "filesrc location=\"" + path + "\"";
}

Video DecodeVideo(const std::string& path, bool track) {
  Video v;
  const GQuark mouth = g_quark_from_static_string("mouth");
  const std::string launch = Location(path) +
                             " ! decodebin3 ! videoconvert ! video/x-raw,format=RGB ! " +
                             (track ? "mouthtrack ! " : "") + "appsink name=sink sync=false";
  v.error = PullAll(launch, [&](GstSample* s) {
    GstVideoInfo info;
    if (!gst_video_info_from_caps(&info, gst_sample_get_caps(s))) return;
    GstBuffer* buf = gst_sample_get_buffer(s);
    v.times.push_back(double(gst_segment_to_running_time(gst_sample_get_segment(s), GST_FORMAT_TIME,
                                                         GST_BUFFER_PTS(buf))) /
                      GST_SECOND);
    GstVideoFrame frame;
    if (!gst_video_frame_map(&frame, &info, buf, GST_MAP_READ)) return;
    v.width = GST_VIDEO_INFO_WIDTH(&info);
    v.height = GST_VIDEO_INFO_HEIGHT(&info);
    const int stride = GST_VIDEO_FRAME_PLANE_STRIDE(&frame, 0);
    const auto* data = static_cast<const uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&frame, 0));
    std::vector<uint8_t> packed(static_cast<size_t>(v.width) * v.height * 3);
    for (int y = 0; y < v.height; ++y) {
      std::copy_n(data + static_cast<size_t>(y) * stride, v.width * 3,
                  packed.begin() + static_cast<size_t>(y) * v.width * 3);
    }
    gst_video_frame_unmap(&frame);
    v.frames.push_back(std::move(packed));
    Box box;
    gpointer state = nullptr;
    while (GstMeta* m = gst_buffer_iterate_meta_filtered(
               buf, &state, GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE)) {
      auto* roi = reinterpret_cast<GstVideoRegionOfInterestMeta*>(m);
      if (roi->roi_type == mouth) box = {int(roi->x), int(roi->y), int(roi->w), int(roi->h), true};
    }
    v.mouths.push_back(box);
  });
  return v;
}

// Seconds of audio in the file's audio stream, from the decoded samples.
double AudioSeconds(const std::string& path, std::string* error) {
  double seconds = 0.0;
  *error = PullAll(Location(path) + " ! decodebin3 ! audioconvert ! audio/x-raw,format=S16LE ! " +
                       "appsink name=sink sync=false",
                   [&](GstSample* s) {
                     GstAudioInfo info;
                     if (!gst_audio_info_from_caps(&info, gst_sample_get_caps(s))) return;
                     seconds += double(gst_buffer_get_size(gst_sample_get_buffer(s))) /
                                (GST_AUDIO_INFO_BPF(&info) * double(GST_AUDIO_INFO_RATE(&info)));
                   });
  return seconds;
}

// What gst-discoverer-1.0 reports.
struct Discovered {
  double duration = 0.0;
  int width = 0, height = 0, audio_streams = 0, video_streams = 0;
  std::string copyright, error;
};

Discovered Discover(const std::string& path) {
  Discovered d;
  GError* err = nullptr;
  GstDiscoverer* disc = gst_discoverer_new(30 * GST_SECOND, &err);
  gchar* uri = gst_filename_to_uri(path.c_str(), nullptr);
  GstDiscovererInfo* info = disc ? gst_discoverer_discover_uri(disc, uri, &err) : nullptr;
  if (!info || gst_discoverer_info_get_result(info) != GST_DISCOVERER_OK) {
    d.error = err ? err->message : "discovery failed";
  } else {
    d.duration = double(gst_discoverer_info_get_duration(info)) / GST_SECOND;
    GList* videos = gst_discoverer_info_get_video_streams(info);
    GList* audios = gst_discoverer_info_get_audio_streams(info);
    d.video_streams = int(g_list_length(videos));
    d.audio_streams = int(g_list_length(audios));
    if (videos) {
      auto* vi = GST_DISCOVERER_VIDEO_INFO(videos->data);
      d.width = int(gst_discoverer_video_info_get_width(vi));
      d.height = int(gst_discoverer_video_info_get_height(vi));
    }
    gst_discoverer_stream_info_list_free(videos);
    gst_discoverer_stream_info_list_free(audios);
    gchar* c = nullptr;
    const GstTagList* tags = gst_discoverer_info_get_tags(info);
    if (tags && gst_tag_list_get_string(tags, GST_TAG_COPYRIGHT, &c)) d.copyright = c;
    g_free(c);
  }
  g_clear_error(&err);
  if (info) gst_discoverer_info_unref(info);
  g_free(uri);
  if (disc) g_object_unref(disc);
  return d;
}

// The frames follow each other at one frame's spacing from running time 0: no gap, no repeat.
void ExpectContinuous(const Video& v, double frame) {
  ASSERT_FALSE(v.times.empty());
  EXPECT_NEAR(v.times.front(), 0.0, 1e-3);
  for (size_t i = 1; i < v.times.size(); ++i) {
    EXPECT_NEAR(v.times[i] - v.times[i - 1], frame, 1e-3) << "frames " << i - 1 << " and " << i;
  }
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) out.push_back(line);
  }
  return out;
}

class Animate : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    grid_ = test::GridDirOrEmpty();
    if (grid_.empty()) return;
    dir_ = test::TempDir() + "/animate";
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const test::ToolRun r = test::RunTool(
        CHMM_TRAIN_EXE,
        "--data " + Quote(grid_) + " --list train.txt --limit 16 --val val.txt" +
            " --val-limit 2 --max-components 2 --max-iterations 2 --per-sentence 3" + " --out " +
            Quote(dir_ + "/bundle") + " --cache " + Quote(dir_ + "/cache"));
    trained_ = r.status == 0;
    if (!trained_) train_err_ = r.err;
    // Two test sentences: the speech of the first, the face of the second.
    const Corpus corpus(grid_);
    const std::vector<std::string> ids =
        fs::exists(grid_ + "/splits/test.txt") ? corpus.ReadList("test.txt") : corpus.Ids();
    speech_ = corpus.MediaPath(ids.at(0));
    face_ = corpus.MediaPath(ids.at(1));
    const test::ToolRun inspect = test::RunTool("gst-inspect-1.0", "poissonblend");
    has_end_with_ = inspect.out.find("end-with") != std::string::npos &&
                    inspect.out.find("background-loop") != std::string::npos;
  }
  void SetUp() override {
    if (grid_.empty()) {
      if (test::InCi()) FAIL() << "GRID is required under CI=true";
      GTEST_SKIP() << "GRID not found (set CHMM_GRID_DIR)";
    }
    ASSERT_TRUE(trained_) << train_err_;
  }
  static test::ToolRun Run(const std::string& args) {
    return test::RunTool(Quote(CHMM_ANIMATE_SH), args);
  }
  static std::string Args(const std::string& audio, const std::string& background,
                          const std::string& out) {
    return "--audio " + Quote(audio) + " --background " + Quote(background) + " --bundle " +
           Quote(dir_ + "/bundle") + " --out " + Quote(out);
  }
  // animate.sh's notice for a poissonblend without end-with, the one line allowed besides an error.
  static std::vector<std::string> ErrorLines(const std::string& err) {
    std::vector<std::string> out;
    for (const std::string& l : Lines(err)) {
      if (l.find("has no end-with") == std::string::npos) out.push_back(l);
    }
    return out;
  }
  static std::string grid_, dir_, train_err_, speech_, face_;
  static bool trained_, has_end_with_;
};
std::string Animate::grid_, Animate::dir_, Animate::train_err_, Animate::speech_, Animate::face_;
bool Animate::trained_ = false, Animate::has_end_with_ = false;

TEST_F(Animate, OneSentenceOntoAnothersFace) {
  const std::string out = dir_ + "/speech-on-face.mp4";
  const test::ToolRun r = Run(Args(speech_, face_, out));
  ASSERT_EQ(r.status, 0) << r.err;
  for (const auto& e : fs::directory_iterator(dir_)) {
    EXPECT_EQ(e.path().filename().string().rfind(".speech-on-face", 0), std::string::npos)
        << "temporary file left: " << e.path();
  }

  std::string err;
  const double audio = AudioSeconds(speech_, &err);
  ASSERT_EQ(err, "");
  ASSERT_GT(audio, 2.0);
  const Discovered d = Discover(out), bg = Discover(face_);
  ASSERT_EQ(d.error, "");
  EXPECT_NEAR(d.duration, audio, kFrame);
  EXPECT_EQ(d.width, bg.width);
  EXPECT_EQ(d.height, bg.height);
  EXPECT_EQ(d.video_streams, 1);
  EXPECT_EQ(d.audio_streams, 1);
  EXPECT_NE(d.copyright.find("GRID"), std::string::npos) << d.copyright;
  EXPECT_NE(d.copyright.find("CC BY 4.0"), std::string::npos) << d.copyright;
  const double mp4_audio = AudioSeconds(out, &err);
  ASSERT_EQ(err, "");
  EXPECT_NEAR(mp4_audio, audio, kFrame);

  // The background through the same conversions and x264 settings, without the blend.
  const std::string plain = dir_ + "/plain.mp4";
  const test::ToolRun p = test::RunTool(
      "gst-launch-1.0", "-q filesrc location=" + Quote(face_) +
                            " ! decodebin3 ! videoconvert ! video/x-raw,format=RGB ! videoconvert !"
                            " video/x-raw,format=I420 ! x264enc ! mp4mux ! filesink location=" +
                            Quote(plain));
  ASSERT_EQ(p.status, 0) << p.err;
  const Video blended = DecodeVideo(out, false), reference = DecodeVideo(plain, false);
  const Video tracked = DecodeVideo(face_, true);
  ASSERT_EQ(blended.error, "");
  ASSERT_EQ(reference.error, "");
  ASSERT_EQ(tracked.error, "");
  ASSERT_EQ(blended.width, tracked.width);
  ASSERT_EQ(blended.height, tracked.height);
  EXPECT_NEAR(blended.frames.size() * kFrame, audio, kFrame);
  ExpectContinuous(blended, kFrame);
  const size_t n =
      std::min({blended.frames.size(), reference.frames.size(), tracked.frames.size()});
  ASSERT_GT(n, 50u);

  // Far: more than 16 px (an H.264 macroblock) outside mouthtrack's box; box: inside it.
  const int w = blended.width, h = blended.height;
  double far_diff = 0, far_n = 0, far_big = 0, box_diff = 0, box_n = 0;
  double far_motion = 0, far_motion_n = 0, box_motion = 0, box_motion_n = 0;
  size_t tracked_frames = 0;
  for (size_t i = 0; i < n; ++i) {
    const Box& b = tracked.mouths[i];
    if (!b.valid) continue;
    ++tracked_frames;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const bool in_box = x >= b.x && x < b.x + b.w && y >= b.y && y < b.y + b.h;
        const bool far = x < b.x - 16 || x >= b.x + b.w + 16 || y < b.y - 16 || y >= b.y + b.h + 16;
        if (!in_box && !far) continue;
        for (int c = 0; c < 3; ++c) {
          const size_t k = (static_cast<size_t>(y) * w + x) * 3 + c;
          const double d_ref = std::abs(int(blended.frames[i][k]) - int(reference.frames[i][k]));
          const double d_prev =
              i ? std::abs(int(blended.frames[i][k]) - int(blended.frames[i - 1][k])) : 0.0;
          if (far) {
            far_diff += d_ref, far_n += 1, far_big += d_ref > 24;
            if (i) far_motion += d_prev, far_motion_n += 1;
          } else {
            box_diff += d_ref, box_n += 1;
            if (i) box_motion += d_prev, box_motion_n += 1;
          }
        }
      }
    }
  }
  ASSERT_GT(tracked_frames, n * 9 / 10) << "mouthtrack lost the face of " << face_;
  far_diff /= far_n, far_big /= far_n, box_diff /= box_n;
  far_motion /= far_motion_n, box_motion /= box_motion_n;
  RecordProperty("far_mean_abs_diff", std::to_string(far_diff));
  RecordProperty("box_mean_abs_diff", std::to_string(box_diff));
  RecordProperty("box_motion", std::to_string(box_motion));
  RecordProperty("far_motion", std::to_string(far_motion));
  // Far from the mouth only the encoder's loss differs: well under 2 levels on average.
  EXPECT_LT(far_diff, 2.0) << "far from the mouth, against the plain encode";
  EXPECT_LT(far_big, 0.002) << "far pixels more than 24 levels off";
  // In the box the mouth was replaced by another sentence's: far more than the encoder's loss.
  EXPECT_GT(box_diff, 3.0 * far_diff + 2.0) << "in the mouth box, against the plain encode";
  // And it moves: frame-to-frame differences in the box above those far from it (there, only the
  // head's small motion and the encoder's noise).
  EXPECT_GT(box_motion, 1.5 * far_motion) << "box " << box_motion << " far " << far_motion;
  EXPECT_GT(box_motion, 1.0) << "box " << box_motion;
}

// The same file as both inputs: read twice, no stall.
TEST_F(Animate, ASentenceOntoItself) {
  const std::string out = dir_ + "/self.mp4";
  const test::ToolRun r = Run(Args(face_, face_, out));
  ASSERT_EQ(r.status, 0) << r.err;
  std::string err;
  const double audio = AudioSeconds(face_, &err);
  ASSERT_EQ(err, "");
  const Discovered d = Discover(out);
  ASSERT_EQ(d.error, "");
  EXPECT_NEAR(d.duration, audio, kFrame);
  EXPECT_EQ(d.audio_streams, 1);
  EXPECT_EQ(d.width, 360);
  EXPECT_EQ(d.height, 288);
}

// A background of about 1 s under 3 s of speech: the output lasts as long as the speech whichever
// way the background is extended.
class AnimateShortBackground : public Animate, public ::testing::WithParamInterface<const char*> {};

TEST_P(AnimateShortBackground, LastsAsLongAsTheAudio) {
  if (!has_end_with_) {
    if (test::InCi()) FAIL() << "poissonblend has no end-with/background-loop";
    GTEST_SKIP() << "poissonblend has no end-with/background-loop yet";
  }
  // The first 25 frames of the face video (1 s). The queue keeps the decoder's drain at identity's
  // EOS from slipping past it out of order.
  const std::string shorter = dir_ + "/short.mkv";
  if (!fs::exists(shorter)) {
    const test::ToolRun c = test::RunTool(
        "gst-launch-1.0", "-q filesrc location=" + Quote(face_) +
                              " ! matroskademux name=d d.video_0 ! h264parse ! avdec_h264 ! queue !"
                              " identity eos-after=26 ! videoconvert ! x264enc ! matroskamux !"
                              " filesink location=" +
                              Quote(shorter));
    ASSERT_EQ(c.status, 0) << c.err;
  }
  const Discovered bg = Discover(shorter);
  ASSERT_EQ(bg.error, "");
  const Video cut = DecodeVideo(shorter, false);
  ASSERT_EQ(cut.frames.size(), 25u);
  ExpectContinuous(cut, kFrame);
  const std::string mode = GetParam(), out = dir_ + "/short-" + mode + ".mp4";
  const test::ToolRun r = Run(Args(speech_, shorter, out) + " --loop " + mode);
  ASSERT_EQ(r.status, 0) << r.err;
  std::string err;
  const double audio = AudioSeconds(speech_, &err);
  ASSERT_EQ(err, "");
  const Discovered d = Discover(out);
  ASSERT_EQ(d.error, "");
  EXPECT_NEAR(d.duration, audio, kFrame);
  EXPECT_EQ(d.width, bg.width);
  EXPECT_EQ(d.audio_streams, 1);
  const Video v = DecodeVideo(out, false);
  ASSERT_EQ(v.error, "");
  EXPECT_NEAR(v.frames.size() * kFrame, audio, kFrame);
  ExpectContinuous(v, kFrame);
}

INSTANTIATE_TEST_SUITE_P(Modes, AnimateShortBackground,
                         ::testing::Values("none", "loop", "ping-pong"),
                         [](const ::testing::TestParamInfo<const char*>& i) {
                           return i.param == std::string("ping-pong") ? std::string("pingpong")
                                                                      : std::string(i.param);
                         });

TEST_F(Animate, PrintShowsTheLaunchLine) {
  const test::ToolRun r = Run(Args(speech_, face_, dir_ + "/printed.mp4") + " --print");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.out.rfind("gst-launch-1.0", 0), 0u) << r.out;
  for (const char* e : {"mfccextract", "chmmconvert", "pcamouth", "mouthtrack", "poissonblend",
                        "x264enc", "mp4mux", "taginject", "copyright="}) {
    EXPECT_NE(r.out.find(e), std::string::npos) << e;
  }
  if (has_end_with_) {
    EXPECT_NE(r.out.find("end-with=mouth"), std::string::npos);
  }
  EXPECT_FALSE(fs::exists(dir_ + "/printed.mp4"));
}

// Bad input: non-zero, one line naming the problem, and nothing left in the output folder.
TEST_F(Animate, BadInputIsOneLineAndLeavesNoFile) {
  const std::string text = dir_ + "/not-a-video.txt";
  {
    FILE* f = std::fopen(text.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fputs("this is not a video\n", f);
    std::fclose(f);
  }
  struct Case {
    std::string name, args, expect;
  };
  const std::string outdir = dir_ + "/bad";
  const std::string out = outdir + "/out.mp4";
  const std::string bundle = Quote(dir_ + "/bundle");
  const std::vector<Case> cases = {
      {"missing audio", Args(dir_ + "/nope.wav", face_, out), "nope.wav"},
      {"missing bundle",
       "--audio " + Quote(speech_) + " --background " + Quote(face_) + " --bundle " +
           Quote(dir_ + "/nope.bundle") + " --out " + Quote(out),
       "nope.bundle"},
      {"text background", Args(speech_, text, out), "background-decode"},
      {"text audio", Args(text, face_, out), "audio-decode"},
  };
  for (const Case& c : cases) {
    fs::remove_all(outdir);
    fs::create_directories(outdir);
    const test::ToolRun r = Run(c.args);
    EXPECT_NE(r.status, 0) << c.name;
    const std::vector<std::string> lines = ErrorLines(r.err);
    ASSERT_EQ(lines.size(), 1u) << c.name << ":\n" << r.err;
    EXPECT_EQ(lines[0].rfind("animate.sh: ", 0), 0u) << c.name << ": " << lines[0];
    EXPECT_NE(lines[0].find(c.expect), std::string::npos) << c.name << ": " << lines[0];
    EXPECT_TRUE(fs::is_empty(outdir)) << c.name << ": something left in " << outdir;
  }
}

}  // namespace
}  // namespace chmm
