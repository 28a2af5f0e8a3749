// chmmtalkinghead, the player bin: its pads and children, the proxied properties (they reach the
// children, and the queues follow max-segment-duration), a real GRID sentence through it with a
// small bundle trained in the suite's set-up (every background frame out, of its size, the pixels
// away from the mouth bit for bit the decoded input's, the mouth changed), the single-demuxer and
// the playback forms of the docs, and the errors (naming the element, never hanging).
//
// The pipelines decode GRID files, so this test runs with the system's plugins as well as the
// build's (tests/meson.build); the chmm plugin must still come from the build.
#include <gst/gst.h>
#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <string>
#include <vector>

#include "chmm/corpus.h"
#include "gsttest.h"
#include "testutil.h"

namespace {

namespace fs = std::filesystem;
using chmm::test::GstPtr;
using chmm::test::Quote;

constexpr GstClockTime kBusTimeout = 60 * GST_SECOND;

// One decoded output frame, tightly packed RGB, with mouthtrack's pose when it has one.
struct Frame {
  GstClockTime pts = GST_CLOCK_TIME_NONE;
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;
  bool found = false;
  double cx = 0.0, cy = 0.0, scale = 0.0;
};

// The frames reaching a sink pad, collected by a buffer probe (the streaming thread's).
struct Collector {
  std::mutex mutex;
  std::vector<Frame> frames;
  std::string problem;  // first unexpected thing, checked by the test thread
};

bool ReadPose(GstBuffer* buffer, Frame* f) {
  gpointer iter = nullptr;
  GstMeta* meta;
  while ((meta = gst_buffer_iterate_meta_filtered(buffer, &iter,
                                                  GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE))) {
    auto* roi = reinterpret_cast<GstVideoRegionOfInterestMeta*>(meta);
    if (roi->roi_type != g_quark_from_static_string("mouth")) continue;
    GstStructure* s = gst_video_region_of_interest_meta_get_param(roi, "chmm/mouth");
    gboolean found = FALSE;
    if (!s || !gst_structure_get_boolean(s, "found", &found) || !found) return false;
    return gst_structure_get_double(s, "centre-x", &f->cx) &&
           gst_structure_get_double(s, "centre-y", &f->cy) &&
           gst_structure_get_double(s, "scale", &f->scale);
  }
  return false;
}

GstPadProbeReturn CollectProbe(GstPad* pad, GstPadProbeInfo* info, gpointer data) {
  auto* c = static_cast<Collector*>(data);
  GstBuffer* buffer = GST_PAD_PROBE_INFO_BUFFER(info);
  GstCaps* caps = gst_pad_get_current_caps(pad);
  GstVideoInfo vinfo;
  const bool ok = caps && gst_video_info_from_caps(&vinfo, caps) &&
                  GST_VIDEO_INFO_FORMAT(&vinfo) == GST_VIDEO_FORMAT_RGB;
  if (caps) gst_caps_unref(caps);
  std::lock_guard<std::mutex> lock(c->mutex);
  if (!ok) {
    if (c->problem.empty()) c->problem = "a buffer without RGB video caps";
    return GST_PAD_PROBE_OK;
  }
  GstVideoFrame vf;
  if (!gst_video_frame_map(&vf, &vinfo, buffer, GST_MAP_READ)) {
    if (c->problem.empty()) c->problem = "a frame that does not map";
    return GST_PAD_PROBE_OK;
  }
  Frame f;
  f.pts = GST_BUFFER_PTS(buffer);
  f.width = GST_VIDEO_FRAME_WIDTH(&vf);
  f.height = GST_VIDEO_FRAME_HEIGHT(&vf);
  f.rgb.resize(static_cast<size_t>(f.width) * f.height * 3);
  const auto* data8 = static_cast<const uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&vf, 0));
  const int stride = GST_VIDEO_FRAME_PLANE_STRIDE(&vf, 0);
  for (int y = 0; y < f.height; y++) {
    std::memcpy(&f.rgb[static_cast<size_t>(y) * f.width * 3],
                data8 + static_cast<size_t>(y) * stride, static_cast<size_t>(f.width) * 3);
  }
  gst_video_frame_unmap(&vf);
  f.found = ReadPose(buffer, &f);
  c->frames.push_back(std::move(f));
  return GST_PAD_PROBE_OK;
}

// How a pipeline run ended.
struct Outcome {
  bool eos = false;
  bool timed_out = false;
  std::string error;         // the first ERROR's text
  std::string error_source;  // its element's name
  std::string error_path;    // its element's path
  bool state_change_failed = false;
};

// Runs the launch line to EOS or ERROR, at most kBusTimeout, collecting the frames that reach
// the sink named `out` (if any).
Outcome RunPipeline(const std::string& launch, Collector* collector) {
  Outcome o;
  GError* err = nullptr;
  GstPtr<GstElement> pipeline(gst_parse_launch(launch.c_str(), &err));
  if (err) {
    o.error = std::string("parse error: ") + err->message;
    g_clear_error(&err);
    return o;
  }
  if (collector) {
    GstPtr<GstElement> sink(gst_bin_get_by_name(GST_BIN(pipeline.get()), "out"));
    EXPECT_TRUE(sink) << "no element named out in " << launch;
    if (sink) {
      GstPtr<GstPad> pad(gst_element_get_static_pad(sink.get(), "sink"));
      gst_pad_add_probe(pad.get(), GST_PAD_PROBE_TYPE_BUFFER, CollectProbe, collector, nullptr);
    }
  }
  GstPtr<GstBus> bus(gst_element_get_bus(pipeline.get()));
  if (gst_element_set_state(pipeline.get(), GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) {
    o.state_change_failed = true;
  }
  GstPtr<GstMessage> msg(gst_bus_timed_pop_filtered(
      bus.get(), kBusTimeout, static_cast<GstMessageType>(GST_MESSAGE_EOS | GST_MESSAGE_ERROR)));
  if (!msg) {
    o.timed_out = true;
  } else if (GST_MESSAGE_TYPE(msg.get()) == GST_MESSAGE_EOS) {
    o.eos = true;
  } else {
    GError* e = nullptr;
    gst_message_parse_error(msg.get(), &e, nullptr);
    o.error = e ? e->message : "";
    g_clear_error(&e);
    o.error_source = GST_MESSAGE_SRC_NAME(msg.get()) ? GST_MESSAGE_SRC_NAME(msg.get()) : "";
    gchar* path = gst_object_get_path_string(GST_MESSAGE_SRC(msg.get()));
    o.error_path = path ? path : "";
    g_free(path);
  }
  gst_element_set_state(pipeline.get(), GST_STATE_NULL);
  return o;
}

GParamSpec* Spec(gpointer object, const char* name) {
  return g_object_class_find_property(G_OBJECT_GET_CLASS(object), name);
}

// --- Without GRID: the element itself ------------------------------------------------------------

TEST(ChmmTalkingHeadElement, ComesFromTheBuildsPlugin) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("chmmtalkinghead"));
  ASSERT_TRUE(factory);
  chmm::test::ExpectFromBuildPlugin(factory.get(), CHMM_PLUGIN_BUILD_DIR);
  EXPECT_NE(std::string(gst_element_factory_get_metadata(factory.get(), GST_ELEMENT_METADATA_KLASS))
                .find("Bin"),
            std::string::npos);
}

TEST(ChmmTalkingHeadElement, HasThreeAlwaysGhostPads) {
  GstPtr<GstElement> th(gst_element_factory_make("chmmtalkinghead", "th"));
  ASSERT_TRUE(th);
  ASSERT_TRUE(GST_IS_BIN(th.get()));
  struct {
    const char* name;
    GstPadDirection direction;
    const char* caps;
  } const pads[] = {{"audio_sink", GST_PAD_SINK, "audio/x-raw"},
                    {"video_sink", GST_PAD_SINK, "video/x-raw"},
                    {"src", GST_PAD_SRC, "video/x-raw"}};
  for (const auto& p : pads) {
    GstPtr<GstPad> pad(gst_element_get_static_pad(th.get(), p.name));
    ASSERT_TRUE(pad) << p.name;
    EXPECT_TRUE(GST_IS_GHOST_PAD(pad.get())) << p.name;
    EXPECT_EQ(GST_PAD_DIRECTION(pad.get()), p.direction) << p.name;
    GstPadTemplate* templ = GST_PAD_PAD_TEMPLATE(pad.get());
    ASSERT_TRUE(templ) << p.name;
    EXPECT_EQ(GST_PAD_TEMPLATE_PRESENCE(templ), GST_PAD_ALWAYS) << p.name;
    GstPtr<GstCaps> want(gst_caps_from_string(p.caps));
    EXPECT_TRUE(gst_caps_is_equal(GST_PAD_TEMPLATE_CAPS(templ), want.get())) << p.name;
    GstPtr<GstPad> target(gst_ghost_pad_get_target(GST_GHOST_PAD(pad.get())));
    EXPECT_TRUE(target) << p.name << " has no target";
  }
  for (const char* child :
       {"audioconvert", "audioresample", "mfccextract", "chmmconvert", "pcamouth", "mouthqueue",
        "videoqueue", "videoconvert", "rgbfilter", "mouthtrack", "poissonblend", "outconvert"}) {
    GstPtr<GstElement> e(gst_bin_get_by_name(GST_BIN(th.get()), child));
    EXPECT_TRUE(e) << "no child " << child;
  }
}

// Each property is the child's: same type, default and flags; and a value set on the bin is the
// child's value.
TEST(ChmmTalkingHeadElement, PropertiesAreTheChildrens) {
  GstPtr<GstElement> th(gst_element_factory_make("chmmtalkinghead", nullptr));
  ASSERT_TRUE(th);
  struct {
    const char* property;
    const char* child;
    const char* value;  // as gst_util_set_object_arg takes it
  } const proxies[] = {
      {"bundle", "chmmconvert", "/some/where.bundle"},
      {"bundle", "pcamouth", "/some/where.bundle"},
      {"system", "chmmconvert", "ph-chmm"},
      {"max-segment-duration", "chmmconvert", "3000000000"},
      {"post-messages", "chmmconvert", "false"},
      {"refine", "pcamouth", "false"},
      {"noise", "pcamouth", "false"},
      {"placement", "poissonblend", "fixed"},
      {"x", "poissonblend", "10"},
      {"y", "poissonblend", "-20"},
      {"scale", "poissonblend", "2.5"},
      {"margin", "poissonblend", "3"},
      {"jaw", "pcamouth", "false"},
      {"end-with", "poissonblend", "mouth"},
      {"background-loop", "poissonblend", "ping-pong"},
  };
  // Defaults and flags first, before anything is set.
  for (const auto& p : proxies) {
    GstPtr<GstElement> child(gst_bin_get_by_name(GST_BIN(th.get()), p.child));
    ASSERT_TRUE(child) << p.child;
    GParamSpec* mine = Spec(th.get(), p.property);
    GParamSpec* theirs = Spec(child.get(), p.property);
    ASSERT_TRUE(mine) << p.property;
    ASSERT_TRUE(theirs) << p.property;
    EXPECT_EQ(G_PARAM_SPEC_VALUE_TYPE(mine), G_PARAM_SPEC_VALUE_TYPE(theirs)) << p.property;
    const GParamFlags mask = static_cast<GParamFlags>(G_PARAM_READWRITE | GST_PARAM_MUTABLE_READY |
                                                      GST_PARAM_MUTABLE_PLAYING);
    EXPECT_EQ(mine->flags & mask, theirs->flags & mask) << p.property;
    EXPECT_EQ(g_param_values_cmp(mine, g_param_spec_get_default_value(mine),
                                 g_param_spec_get_default_value(theirs)),
              0)
        << p.property;
    GValue a = G_VALUE_INIT, b = G_VALUE_INIT;
    g_value_init(&a, G_PARAM_SPEC_VALUE_TYPE(mine));
    g_value_init(&b, G_PARAM_SPEC_VALUE_TYPE(mine));
    g_object_get_property(G_OBJECT(th.get()), p.property, &a);
    g_object_get_property(G_OBJECT(child.get()), p.property, &b);
    EXPECT_EQ(g_param_values_cmp(mine, &a, &b), 0) << p.property << " before setting";
    g_value_unset(&a);
    g_value_unset(&b);
  }
  for (const auto& p : proxies) gst_util_set_object_arg(G_OBJECT(th.get()), p.property, p.value);
  for (const auto& p : proxies) {
    GstPtr<GstElement> child(gst_bin_get_by_name(GST_BIN(th.get()), p.child));
    GstPtr<GstElement> fresh(
        gst_element_factory_make(GST_OBJECT_NAME(gst_element_get_factory(child.get())), nullptr));
    ASSERT_TRUE(fresh);
    gst_util_set_object_arg(G_OBJECT(fresh.get()), p.property, p.value);
    GParamSpec* spec = Spec(child.get(), p.property);
    GValue got = G_VALUE_INIT, want = G_VALUE_INIT, mine = G_VALUE_INIT;
    g_value_init(&got, G_PARAM_SPEC_VALUE_TYPE(spec));
    g_value_init(&want, G_PARAM_SPEC_VALUE_TYPE(spec));
    g_value_init(&mine, G_PARAM_SPEC_VALUE_TYPE(spec));
    g_object_get_property(G_OBJECT(child.get()), p.property, &got);
    g_object_get_property(G_OBJECT(fresh.get()), p.property, &want);
    g_object_get_property(G_OBJECT(th.get()), p.property, &mine);
    EXPECT_EQ(g_param_values_cmp(spec, &got, &want), 0) << p.property << " on " << p.child;
    EXPECT_EQ(g_param_values_cmp(spec, &mine, &want), 0) << p.property << " read from the bin";
    EXPECT_NE(g_param_values_cmp(spec, &want, g_param_spec_get_default_value(spec)), 0)
        << p.property << ": the test value is the default, it shows nothing";
    g_value_unset(&got);
    g_value_unset(&want);
    g_value_unset(&mine);
  }
}

TEST(ChmmTalkingHeadElement, QueuesHoldASegmentAndTwoSeconds) {
  GstPtr<GstElement> th(gst_element_factory_make("chmmtalkinghead", nullptr));
  ASSERT_TRUE(th);
  auto check = [&](guint64 segment) {
    for (const char* name : {"videoqueue", "mouthqueue"}) {
      GstPtr<GstElement> q(gst_bin_get_by_name(GST_BIN(th.get()), name));
      ASSERT_TRUE(q) << name;
      guint64 time = 0;
      guint buffers = 1, bytes = 1;
      g_object_get(q.get(), "max-size-time", &time, "max-size-buffers", &buffers, "max-size-bytes",
                   &bytes, nullptr);
      EXPECT_EQ(time, segment + 2 * GST_SECOND) << name;
      EXPECT_EQ(buffers, 0u) << name;
      EXPECT_EQ(bytes, 0u) << name;
    }
  };
  guint64 segment = 0;
  g_object_get(th.get(), "max-segment-duration", &segment, nullptr);
  EXPECT_EQ(segment, 8 * GST_SECOND);  // chmmconvert's default, as docs/elements says
  check(segment);
  g_object_set(th.get(), "max-segment-duration", static_cast<guint64>(3 * GST_SECOND), nullptr);
  check(3 * GST_SECOND);
}

// The error is the bin's own (its name, one line saying what to set), and nothing hangs.
TEST(ChmmTalkingHeadElement, NoBundleIsAnErrorNamingTheElement) {
  const Outcome o = RunPipeline(
      "audiotestsrc num-buffers=20 ! th.audio_sink videotestsrc num-buffers=20 ! th.video_sink "
      "chmmtalkinghead name=th ! fakesink",
      nullptr);
  EXPECT_FALSE(o.timed_out);
  EXPECT_FALSE(o.eos);
  EXPECT_TRUE(o.state_change_failed);
  EXPECT_EQ(o.error_source, "th");
  EXPECT_NE(o.error.find("chmmtalkinghead has no bundle: set its bundle property"),
            std::string::npos)
      << o.error;
  EXPECT_EQ(o.error.find('\n'), std::string::npos) << o.error;
}

// A child's error comes from the child, inside the bin.
TEST(ChmmTalkingHeadElement, ChildErrorsNameTheChild) {
  const std::string missing = chmm::test::TempDir() + "/no-such.bundle";
  const Outcome o = RunPipeline(
      "audiotestsrc num-buffers=20 ! th.audio_sink videotestsrc num-buffers=20 ! th.video_sink "
      "chmmtalkinghead name=th bundle=" +
          missing + " ! fakesink",
      nullptr);
  EXPECT_FALSE(o.timed_out);
  EXPECT_TRUE(o.state_change_failed);
  EXPECT_TRUE(o.error_source == "pcamouth" || o.error_source == "chmmconvert") << o.error_source;
  EXPECT_NE(o.error_path.find(":th/"), std::string::npos) << o.error_path;
  EXPECT_NE(o.error.find("Failed to load bundle " + missing), std::string::npos) << o.error;
}

// --- With GRID: a real sentence through the bin --------------------------------------------------

// One small bundle for the suite (GRID speaker 1, a few sentences: its mouths are poor, but they
// are mouths).
class ChmmTalkingHead : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    grid_ = chmm::test::GridDirOrEmpty();
    if (grid_.empty()) return;
    dir_ = chmm::test::TempDir() + "/talkinghead";
    fs::remove_all(dir_);
    // --per-sentence 4: the appearance model needs more crops than its 30 coefficients.
    const chmm::test::ToolRun r = chmm::test::RunTool(
        CHMM_TRAIN_EXE,
        "--data " + Quote(grid_) + " --list train.txt --limit 12 --val val.txt" +
            " --val-limit 2 --max-components 2 --max-iterations 2 --per-sentence 4" + " --out " +
            Quote(dir_ + "/bundle") + " --cache " + Quote(dir_ + "/cache"));
    trained_ = r.status == 0;
    if (!trained_) train_err_ = r.err;
  }
  void SetUp() override {
    if (grid_.empty()) {
      if (chmm::test::InCi()) FAIL() << "GRID is required under CI=true";
      GTEST_SKIP() << "GRID not found (set CHMM_GRID_DIR)";
    }
    ASSERT_TRUE(trained_) << train_err_;
    file_ = chmm::Corpus(grid_).MediaPath("bbaf2n");
    ASSERT_TRUE(fs::exists(file_)) << file_;
  }
  std::string Bundle() const { return dir_ + "/bundle"; }
  // The decoded input frames with mouthtrack's pose, through the same decoder and conversion.
  std::vector<Frame> Reference() const {
    Collector c;
    const Outcome o =
        RunPipeline("filesrc location=" + file_ +
                        " ! decodebin3 ! videoconvert ! video/x-raw,format=RGB ! mouthtrack ! "
                        "fakesink name=out sync=false",
                    &c);
    EXPECT_TRUE(o.eos) << o.error;
    EXPECT_TRUE(c.problem.empty()) << c.problem;
    return c.frames;
  }
  // The bin's output against the input frames: as many, of the same size and time; outside a
  // disc around the mouth bit for bit the same; inside it, changed.
  void ExpectMouthReplaced(const std::vector<Frame>& ref, const std::vector<Frame>& out) const {
    ASSERT_EQ(out.size(), ref.size());
    ASSERT_GE(ref.size(), 70u);  // a 3 s sentence at 25/1
    int found = 0, changed = 0;
    for (size_t i = 0; i < ref.size(); i++) {
      const Frame& r = ref[i];
      const Frame& o = out[i];
      ASSERT_EQ(o.width, r.width) << i;
      ASSERT_EQ(o.height, r.height) << i;
      EXPECT_EQ(o.pts, r.pts) << i;
      if (!r.found) continue;
      found++;
      // The blend lies in the ellipse inscribed in the mouth crop (1.4 face units across, centred
      // on the mouth) or, with pcamouth's jaw selection, in the lower-face patch around it
      // (chmm::JawPatchSpec: 2.1 x 2.3 face units, its corners 1.9 from the mouth's centre). A
      // disc of two face units and 4 pixels more holds either, whatever the angle.
      const double radius = 2.0 * r.scale + 4.0, inner = 0.25 * r.scale;
      long far_diff = 0, far_pixels = 0, near_diff = 0;
      for (int y = 0; y < r.height; y++) {
        for (int x = 0; x < r.width; x++) {
          const size_t k = (static_cast<size_t>(y) * r.width + x) * 3;
          const bool differs = std::memcmp(&r.rgb[k], &o.rgb[k], 3) != 0;
          const double d = std::hypot(x - r.cx, y - r.cy);
          if (d > radius) {
            far_pixels++;
            far_diff += differs;
          }
          if (d < inner) near_diff += differs;
        }
      }
      EXPECT_GT(far_pixels, r.width * r.height / 4) << "frame " << i;
      EXPECT_EQ(far_diff, 0) << "frame " << i << ": pixels changed away from the mouth at (" << r.cx
                             << ", " << r.cy << "), scale " << r.scale;
      const double area = G_PI * inner * inner;
      if (near_diff > 0.5 * area) changed++;
    }
    EXPECT_GE(found, static_cast<int>(ref.size()) - 2);
    EXPECT_GE(changed, found - 2) << "frames whose mouth changed, of " << found;
  }

  static std::string grid_, dir_, train_err_;
  static bool trained_;
  std::string file_;
};
std::string ChmmTalkingHead::grid_, ChmmTalkingHead::dir_, ChmmTalkingHead::train_err_;
bool ChmmTalkingHead::trained_ = false;

// The docs' first form: the file read twice.
TEST_F(ChmmTalkingHead, ReplacesTheMouthOfAGridSentence) {
  const std::vector<Frame> ref = Reference();
  Collector c;
  const Outcome o =
      RunPipeline("filesrc location=" + file_ + " ! decodebin3 ! audioconvert ! th.audio_sink " +
                      "filesrc location=" + file_ + " ! decodebin3 ! th.video_sink " +
                      "chmmtalkinghead name=th bundle=" + Bundle() +
                      " ! video/x-raw,format=RGB ! fakesink name=out sync=false",
                  &c);
  ASSERT_FALSE(o.timed_out) << "no EOS or error in 60 s";
  ASSERT_TRUE(o.eos) << o.error_path << ": " << o.error;
  EXPECT_TRUE(c.problem.empty()) << c.problem;
  ExpectMouthReplaced(ref, c.frames);
}

// One decodebin3 for both inputs: the bin's video queue answers the decoder's ALLOCATION query
// itself, without which this stalls in preroll.
TEST_F(ChmmTalkingHead, RunsWithOneDemuxerForBothInputs) {
  const std::vector<Frame> ref = Reference();
  Collector c;
  const Outcome o =
      RunPipeline("filesrc location=" + file_ +
                      " ! decodebin3 name=d d. ! audioconvert ! th.audio_sink d. ! "
                      "th.video_sink chmmtalkinghead name=th bundle=" +
                      Bundle() + " ! video/x-raw,format=RGB ! fakesink name=out sync=false",
                  &c);
  ASSERT_FALSE(o.timed_out) << "no EOS or error in 60 s";
  ASSERT_TRUE(o.eos) << o.error_path << ": " << o.error;
  ExpectMouthReplaced(ref, c.frames);
}

// The docs' playback form, in real time (both sinks synchronised to the clock), with the queue
// sizes the docs give; the other properties set through the bin.
TEST_F(ChmmTalkingHead, PlaysWithTheAudioTeedToASink) {
  Collector c;
  const Outcome o = RunPipeline(
      "filesrc location=" + file_ +
          " ! decodebin3 name=d d. ! audio/x-raw ! tee name=t ! queue max-size-time=10000000000 "
          "max-size-buffers=0 max-size-bytes=0 ! audioconvert ! audioresample ! fakesink "
          "sync=true t. ! queue ! th.audio_sink d. ! video/x-raw ! th.video_sink "
          "chmmtalkinghead name=th system=ph-chmm refine=false noise=false post-messages=false "
          "bundle=" +
          Bundle() + " ! videoconvert ! video/x-raw,format=RGB ! fakesink name=out sync=true",
      &c);
  ASSERT_FALSE(o.timed_out) << "no EOS or error in 60 s";
  ASSERT_TRUE(o.eos) << o.error_path << ": " << o.error;
  const std::vector<Frame> ref = Reference();
  ExpectMouthReplaced(ref, c.frames);
}

// An error while streaming set up comes from the child and ends the run.
TEST_F(ChmmTalkingHead, UnknownSystemIsChmmconvertsError) {
  const Outcome o =
      RunPipeline("filesrc location=" + file_ + " ! decodebin3 ! audioconvert ! th.audio_sink " +
                      "filesrc location=" + file_ + " ! decodebin3 ! th.video_sink " +
                      "chmmtalkinghead name=th system=ph-nn bundle=" + Bundle() + " ! fakesink",
                  nullptr);
  EXPECT_FALSE(o.timed_out);
  EXPECT_EQ(o.error_source, "chmmconvert");
  EXPECT_NE(o.error_path.find(":th/"), std::string::npos) << o.error_path;
  EXPECT_NE(o.error.find("Unknown system \"ph-nn\""), std::string::npos) << o.error;
}

}  // namespace
