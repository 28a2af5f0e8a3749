// mouthtrack through GstHarness: the ROI meta and its parameters equal chmm::MouthTracker's own
// result on the same pixels, in every format and at odd widths with padded strides; the pixels
// pass untouched; messages on a private bus; frames without a face; the model error.
//
// GRID frames are decoded in this process (chmm-media, before any harness), so this test runs with
// the system's plugins as well as the build's (tests/meson.build: gst_media_env); the chmm plugin
// must still come from the build.
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "chmm-media.h"
#include "chmm/corpus.h"
#include "chmm/mouth_tracker.h"
#include "gsttest.h"
#include "testutil.h"

namespace {

using chmm::media::VideoFrame;
using chmm::test::GstPtr;

constexpr GstClockTime kFrame = 40 * GST_MSECOND;  // GRID's 25 fps

const std::vector<VideoFrame>& GridFrames(const std::string& grid, const std::string& id) {
  static std::map<std::string, std::vector<VideoFrame>> cache;
  auto it = cache.find(id);
  if (it != cache.end()) return it->second;
  std::vector<VideoFrame> frames;
  chmm::media::ForEachVideoFrame(chmm::Corpus(grid).MediaPath(id), [&](const VideoFrame& f) {
    frames.push_back(f);
    return true;
  });
  return cache[id] = std::move(frames);
}

VideoFrame Uniform(int width, int height, uint8_t value) {
  VideoFrame f;
  f.width = width;
  f.height = height;
  f.rgb.assign(static_cast<size_t>(width) * height * 3, value);
  return f;
}

// The left `width` columns of a frame, packed.
VideoFrame CropWidth(const VideoFrame& f, int width) {
  VideoFrame g = f;
  g.width = width;
  g.rgb.resize(static_cast<size_t>(width) * f.height * 3);
  for (int y = 0; y < f.height; y++) {
    std::memcpy(&g.rgb[static_cast<size_t>(y) * width * 3],
                &f.rgb[static_cast<size_t>(y) * f.width * 3], static_cast<size_t>(width) * 3);
  }
  return g;
}

// BT.601 limited-range luma, as videoconvert computes it for I420 from RGB.
std::vector<uint8_t> Luma(const VideoFrame& f) {
  std::vector<uint8_t> y(static_cast<size_t>(f.width) * f.height);
  for (size_t i = 0; i < y.size(); i++) {
    const uint8_t* p = &f.rgb[i * 3];
    y[i] = static_cast<uint8_t>((66 * p[0] + 129 * p[1] + 25 * p[2] + 128) / 256 + 16);
  }
  return y;
}

// A buffer in `format` holding frame f, laid out as GstVideoInfo says (rows padded to 4 bytes);
// the padding holds junk so that reading it would show. YUV formats get Luma(f) and flat chroma.
GstBuffer* MakeBuffer(const VideoFrame& f, GstVideoFormat format, GstClockTime pts) {
  GstVideoInfo info;
  gst_video_info_set_format(&info, format, static_cast<guint>(f.width),
                            static_cast<guint>(f.height));
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
  gst_buffer_memset(buf, 0, 0xA5, GST_VIDEO_INFO_SIZE(&info));
  GstVideoFrame vf;
  EXPECT_TRUE(gst_video_frame_map(&vf, &info, buf, GST_MAP_WRITE));
  const std::vector<uint8_t> luma = Luma(f);
  for (guint c = 0; c < GST_VIDEO_FRAME_N_COMPONENTS(&vf); c++) {
    auto* data = static_cast<uint8_t*>(GST_VIDEO_FRAME_COMP_DATA(&vf, c));
    const int stride = GST_VIDEO_FRAME_COMP_STRIDE(&vf, c);
    const int pstride = GST_VIDEO_FRAME_COMP_PSTRIDE(&vf, c);
    const int w = GST_VIDEO_FRAME_COMP_WIDTH(&vf, c), h = GST_VIDEO_FRAME_COMP_HEIGHT(&vf, c);
    for (int y = 0; y < h; y++) {
      for (int x = 0; x < w; x++) {
        uint8_t v;
        const size_t i = static_cast<size_t>(y) * f.width + x;
        if (GST_VIDEO_FORMAT_INFO_IS_RGB(vf.info.finfo)) {
          v = c < 3 ? f.rgb[i * 3 + c] : 255;  // R, G, B, then alpha or padding
        } else {
          v = c == 0 ? luma[i] : 128;
        }
        data[static_cast<size_t>(y) * stride + static_cast<size_t>(x) * pstride] = v;
      }
    }
  }
  gst_video_frame_unmap(&vf);
  GST_BUFFER_PTS(buf) = pts;
  GST_BUFFER_DURATION(buf) = kFrame;
  return buf;
}

std::string Caps(GstVideoFormat format, int width, int height) {
  return std::string("video/x-raw, format=") + gst_video_format_to_string(format) +
         ", width=" + std::to_string(width) + ", height=" + std::to_string(height) +
         ", framerate=25/1";
}

bool IsRgb(GstVideoFormat format) {
  return GST_VIDEO_FORMAT_INFO_IS_RGB(gst_video_format_get_info(format));
}

// What the element must find: the library on the same pixels (RGB, or the Y plane).
std::vector<chmm::MouthObservation> Expected(const std::vector<VideoFrame>& frames, bool rgb,
                                             const chmm::MouthTrackerOptions& opts = {}) {
  chmm::MouthTracker t(opts);
  std::vector<chmm::MouthObservation> out;
  for (size_t i = 0; i < frames.size(); i++) {
    const VideoFrame& f = frames[i];
    const auto pts = static_cast<int64_t>(i * kFrame);
    if (rgb) {
      out.push_back(
          t.Track(chmm::ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), pts));
    } else {
      const std::vector<uint8_t> y = Luma(f);
      out.push_back(t.Track(chmm::ImageView::Grey(y.data(), f.width, f.height, f.width), pts));
    }
  }
  return out;
}

struct Roi {
  bool present = false;
  guint x = 0, y = 0, w = 0, h = 0;
  double cx = 0, cy = 0, angle = 0, scale = 0, width = 0, opening = 0;
  gboolean held = FALSE, found = FALSE;
  std::vector<double> outline;  // face-outline: x0, y0, x1, y1, ...
};

Roi ReadRoi(GstBuffer* buf) {
  Roi r;
  GstVideoRegionOfInterestMeta* meta = gst_buffer_get_video_region_of_interest_meta(buf);
  if (!meta) return r;
  r.present = true;
  EXPECT_EQ(meta->roi_type, g_quark_from_string("mouth"));
  r.x = meta->x, r.y = meta->y, r.w = meta->w, r.h = meta->h;
  const GstStructure* s = gst_video_region_of_interest_meta_get_param(meta, "chmm/mouth");
  EXPECT_TRUE(s) << "no chmm/mouth parameter";
  if (!s) return r;
  EXPECT_TRUE(gst_structure_get(s, "centre-x", G_TYPE_DOUBLE, &r.cx, "centre-y", G_TYPE_DOUBLE,
                                &r.cy, "angle", G_TYPE_DOUBLE, &r.angle, "scale", G_TYPE_DOUBLE,
                                &r.scale, "width", G_TYPE_DOUBLE, &r.width, "opening",
                                G_TYPE_DOUBLE, &r.opening, "held", G_TYPE_BOOLEAN, &r.held, "found",
                                G_TYPE_BOOLEAN, &r.found, nullptr))
      << gst_structure_to_string(s);
  const GValue* outline = gst_structure_get_value(s, "face-outline");
  EXPECT_TRUE(outline && GST_VALUE_HOLDS_ARRAY(outline)) << gst_structure_to_string(s);
  if (outline && GST_VALUE_HOLDS_ARRAY(outline)) {
    for (guint i = 0; i < gst_value_array_get_size(outline); i++) {
      const GValue* v = gst_value_array_get_value(outline, i);
      EXPECT_TRUE(G_VALUE_HOLDS_DOUBLE(v)) << "face-outline value " << i;
      if (G_VALUE_HOLDS_DOUBLE(v)) r.outline.push_back(g_value_get_double(v));
    }
  }
  // Only one mouth a frame.
  int n = 0;
  gpointer state = nullptr;
  while (gst_buffer_iterate_meta_filtered(buf, &state, GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE))
    n++;
  EXPECT_EQ(n, 1);
  return r;
}

void ExpectRoiIs(const Roi& r, const chmm::MouthObservation& o) {
  ASSERT_TRUE(r.present);
  EXPECT_EQ(r.x, static_cast<guint>(o.bbox.x));
  EXPECT_EQ(r.y, static_cast<guint>(o.bbox.y));
  EXPECT_EQ(r.w, static_cast<guint>(o.bbox.width));
  EXPECT_EQ(r.h, static_cast<guint>(o.bbox.height));
  EXPECT_EQ(r.cx, o.centre.x);
  EXPECT_EQ(r.cy, o.centre.y);
  EXPECT_EQ(r.angle, o.angle_rad);
  EXPECT_EQ(r.scale, o.scale);
  EXPECT_EQ(r.width, o.mouth_width);
  EXPECT_EQ(r.opening, o.opening);
  EXPECT_EQ(r.held != 0, o.held);
  EXPECT_EQ(r.found != 0, o.found);
  // The face below the nose: jaw landmarks 2..14, then nostrils 35..31 (ExtractJawPatch's order).
  std::vector<double> outline;
  for (int i = 2; i <= 14; i++) outline.insert(outline.end(), {o.jaw[i].x, o.jaw[i].y});
  for (int i = 4; i >= 0; i--) outline.insert(outline.end(), {o.nostrils[i].x, o.nostrils[i].y});
  EXPECT_EQ(r.outline, outline);
}

class MouthTrackTest : public chmm::test::GstTest {
 protected:
  // The model is 95 MB: a tracker alive for the whole suite keeps it loaded for every element.
  static void SetUpTestSuite() { keep_ = std::make_unique<chmm::MouthTracker>(); }
  static void TearDownTestSuite() { keep_.reset(); }

  GstPtr<GstHarness> NewHarness(GstElement* el, GstVideoFormat format, int width, int height) {
    GstPtr<GstHarness> h(gst_harness_new_with_element(el, "sink", "src"));
    gst_harness_set_src_caps_str(h.get(), Caps(format, width, height).c_str());
    return h;
  }
  GstPtr<GstHarness> NewHarness(GstVideoFormat format, int width, int height) {
    GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
    EXPECT_TRUE(el);
    GstPtr<GstHarness> h = NewHarness(el, format, width, height);
    gst_object_unref(el);
    return h;
  }
  // Pushes the frames (PTS i * 40 ms) and pulls each back with its ROI; checks the pixels.
  std::vector<Roi> Run(GstHarness* h, const std::vector<VideoFrame>& frames, GstVideoFormat format,
                       size_t first = 0) {
    std::vector<Roi> out;
    for (size_t i = 0; i < frames.size(); i++) {
      GstBuffer* in = MakeBuffer(frames[i], format, (first + i) * kFrame);
      GstPtr<GstBuffer> copy(gst_buffer_copy_deep(in));
      EXPECT_EQ(gst_harness_push(h, in), GST_FLOW_OK);
      GstPtr<GstBuffer> outbuf(gst_harness_pull(h));
      EXPECT_TRUE(outbuf);
      if (!outbuf) break;
      EXPECT_EQ(GST_BUFFER_PTS(outbuf.get()), (first + i) * kFrame);
      GstMapInfo a, b;
      gst_buffer_map(outbuf.get(), &a, GST_MAP_READ);
      gst_buffer_map(copy.get(), &b, GST_MAP_READ);
      EXPECT_TRUE(a.size == b.size && std::memcmp(a.data, b.data, a.size) == 0)
          << "frame " << i << ": the pixels changed";
      gst_buffer_unmap(copy.get(), &b);
      gst_buffer_unmap(outbuf.get(), &a);
      out.push_back(ReadRoi(outbuf.get()));
    }
    return out;
  }
  // Every mouthtrack element message on the bus, in order.
  std::vector<GstPtr<GstMessage>> Messages() {
    std::vector<GstPtr<GstMessage>> out;
    while (GstMessage* m = gst_bus_pop_filtered(bus(), GST_MESSAGE_ELEMENT)) {
      if (gst_structure_has_name(gst_message_get_structure(m), "mouthtrack")) {
        out.emplace_back(m);
      } else {
        gst_message_unref(m);
      }
    }
    return out;
  }

  static std::unique_ptr<chmm::MouthTracker> keep_;
};
std::unique_ptr<chmm::MouthTracker> MouthTrackTest::keep_;

// The first sentence of GRID's test split, 20 frames: three detections and the frames between.
std::vector<VideoFrame> Sentence(const std::string& grid, size_t n = 20) {
  const auto& all = GridFrames(grid, "bbbf8p");
  return std::vector<VideoFrame>(all.begin(),
                                 all.begin() + static_cast<long>(std::min(n, all.size())));
}

// --- The plugin under test ----------------------------------------------------------------------

TEST(MouthTrackPlugin, ComesFromTheBuildDir) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("mouthtrack"));
  ASSERT_TRUE(factory) << "mouthtrack not found; GST_PLUGIN_PATH_1_0="
                       << (g_getenv("GST_PLUGIN_PATH_1_0") ? g_getenv("GST_PLUGIN_PATH_1_0") : "");
  chmm::test::ExpectFromBuildPlugin(factory.get(), CHMM_PLUGIN_BUILD_DIR);
}

TEST(MouthTrackPlugin, MetadataDefaultsAndFlags) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("mouthtrack"));
  ASSERT_TRUE(factory);
  EXPECT_STREQ(gst_element_factory_get_metadata(factory.get(), GST_ELEMENT_METADATA_KLASS),
               "Filter/Analyzer/Video");
  GstPtr<GstElement> el(gst_element_factory_create(factory.get(), nullptr));
  ASSERT_TRUE(el);
  const chmm::MouthTrackerOptions d;
  gint interval = 0, hold = 0;
  gchar* model = nullptr;
  gboolean post = TRUE;
  g_object_get(el.get(), "detect-interval", &interval, "hold-frames", &hold, "model", &model,
               "post-messages", &post, nullptr);
  EXPECT_EQ(interval, d.detect_interval);
  EXPECT_EQ(hold, d.hold_frames);
  EXPECT_STREQ(model, chmm::kDefaultLandmarkModel);
  EXPECT_FALSE(post);
  g_free(model);

  const struct {
    const char* name;
    bool ready_only;
  } props[] = {{"detect-interval", false},
               {"hold-frames", false},
               {"model", true},
               {"post-messages", false}};
  for (const auto& p : props) {
    GParamSpec* spec = g_object_class_find_property(G_OBJECT_GET_CLASS(el.get()), p.name);
    ASSERT_TRUE(spec) << p.name;
    EXPECT_EQ((spec->flags & G_PARAM_STATIC_STRINGS), G_PARAM_STATIC_STRINGS) << p.name;
    EXPECT_EQ((spec->flags & GST_PARAM_MUTABLE_READY) != 0, p.ready_only) << p.name;
    EXPECT_EQ((spec->flags & GST_PARAM_MUTABLE_PLAYING) != 0, !p.ready_only) << p.name;
  }
}

TEST_F(MouthTrackTest, MissingModelIsAnErrorAtReadyToPaused) {
  const std::string path = chmm::test::TempDir() + "/no-such-model.dat";
  GstPtr<GstElement> el(gst_element_factory_make("mouthtrack", nullptr));
  ASSERT_TRUE(el);
  g_object_set(el.get(), "model", path.c_str(), nullptr);
  WatchBus(el.get());
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  EXPECT_FALSE(PopError()) << "the model is loaded at READY->PAUSED, not before";
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  std::string source, text, debug;
  ASSERT_TRUE(PopError(&source, &text, &debug));
  EXPECT_EQ(source, GST_ELEMENT_NAME(el.get()));
  EXPECT_NE(text.find(path), std::string::npos) << text;
  EXPECT_NE(debug.find(path), std::string::npos) << debug;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

// --- Meta on GRID frames, in every format, at even and odd widths ------------------------------

class MouthTrackFormat : public MouthTrackTest,
                         public ::testing::WithParamInterface<std::tuple<GstVideoFormat, int>> {};

TEST_P(MouthTrackFormat, MetaIsTheTrackersResultOnTheSamePixels) {
  CHMM_REQUIRE_GRID(grid);
  const GstVideoFormat format = std::get<0>(GetParam());
  const int width = std::get<1>(GetParam());
  std::vector<VideoFrame> frames = Sentence(grid);
  for (auto& f : frames) f = CropWidth(f, width);
  const std::vector<chmm::MouthObservation> want = Expected(frames, IsRgb(format));

  GstPtr<GstHarness> h = NewHarness(format, width, frames[0].height);
  const std::vector<Roi> got = Run(h.get(), frames, format);
  ASSERT_EQ(got.size(), frames.size());
  for (size_t i = 0; i < got.size(); i++) {
    SCOPED_TRACE("frame " + std::to_string(i));
    ASSERT_TRUE(want[i].found) << want[i].reason;
    ExpectRoiIs(got[i], want[i]);
    EXPECT_TRUE(got[i].found);
    EXPECT_FALSE(got[i].held);
  }
}

INSTANTIATE_TEST_SUITE_P(
    Formats, MouthTrackFormat,
    ::testing::Combine(::testing::Values(GST_VIDEO_FORMAT_RGB, GST_VIDEO_FORMAT_BGR,
                                         GST_VIDEO_FORMAT_RGBx, GST_VIDEO_FORMAT_BGRx,
                                         GST_VIDEO_FORMAT_xRGB, GST_VIDEO_FORMAT_xBGR,
                                         GST_VIDEO_FORMAT_RGBA, GST_VIDEO_FORMAT_BGRA,
                                         GST_VIDEO_FORMAT_ARGB, GST_VIDEO_FORMAT_ABGR,
                                         GST_VIDEO_FORMAT_I420, GST_VIDEO_FORMAT_NV12,
                                         GST_VIDEO_FORMAT_GRAY8),
                       ::testing::Values(360, 359)),
    [](const auto& info) {
      return std::string(gst_video_format_to_string(std::get<0>(info.param))) + "_" +
             std::to_string(std::get<1>(info.param));
    });

// RGB and I420 are the same picture to within the luma formulas; 359 columns (RGB rows of 1077
// bytes in a stride of 1080) are the same picture as 360 but for one column at the edge.
TEST_F(MouthTrackTest, RgbI420AndOddWidthAgree) {
  CHMM_REQUIRE_GRID(grid);
  const std::vector<VideoFrame> frames = Sentence(grid);
  std::vector<VideoFrame> narrow = frames;
  for (auto& f : narrow) f = CropWidth(f, 359);
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_RGB, 359, 288);
  ASSERT_EQ(GST_VIDEO_INFO_PLANE_STRIDE(&info, 0), 1080) << "the stride is padded";

  GstPtr<GstHarness> rgb = NewHarness(GST_VIDEO_FORMAT_RGB, 360, 288);
  GstPtr<GstHarness> i420 = NewHarness(GST_VIDEO_FORMAT_I420, 360, 288);
  GstPtr<GstHarness> odd = NewHarness(GST_VIDEO_FORMAT_RGB, 359, 288);
  const auto a = Run(rgb.get(), frames, GST_VIDEO_FORMAT_RGB);
  const auto b = Run(i420.get(), frames, GST_VIDEO_FORMAT_I420);
  const auto c = Run(odd.get(), narrow, GST_VIDEO_FORMAT_RGB);
  for (size_t i = 0; i < frames.size(); i++) {
    SCOPED_TRACE("frame " + std::to_string(i));
    ASSERT_TRUE(a[i].present && b[i].present && c[i].present);
    EXPECT_LT(std::hypot(a[i].cx - b[i].cx, a[i].cy - b[i].cy), 1.5);
    EXPECT_LT(std::hypot(a[i].cx - c[i].cx, a[i].cy - c[i].cy), 1.0);
    EXPECT_NEAR(a[i].scale, c[i].scale, 1.0);
  }
}

// --- Messages ---------------------------------------------------------------------------------

TEST_F(MouthTrackTest, MessagesCarryTimesAndThePose) {
  CHMM_REQUIRE_GRID(grid);
  const std::vector<VideoFrame> frames = Sentence(grid, 12);
  GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
  g_object_set(el, "post-messages", TRUE, nullptr);
  WatchBus(el);
  GstPtr<GstHarness> h = NewHarness(el, GST_VIDEO_FORMAT_RGB, 360, 288);
  gst_object_unref(el);
  const auto rois = Run(h.get(), frames, GST_VIDEO_FORMAT_RGB);
  const auto msgs = Messages();
  ASSERT_EQ(msgs.size(), frames.size());
  for (size_t i = 0; i < msgs.size(); i++) {
    SCOPED_TRACE("message " + std::to_string(i));
    const GstStructure* s = gst_message_get_structure(msgs[i].get());
    EXPECT_EQ(GST_MESSAGE_SRC(msgs[i].get()), GST_OBJECT(h->element));
    guint64 timestamp = 0, stream_time = 0, running_time = 0, duration = 0;
    gboolean found = FALSE, held = TRUE;
    gint since = -1, x = 0, y = 0, w = 0, hh = 0;
    double cx = 0, cy = 0, angle = 0, scale = 0, width = 0, opening = 0;
    ASSERT_TRUE(gst_structure_get(
        s, "timestamp", G_TYPE_UINT64, &timestamp, "stream-time", G_TYPE_UINT64, &stream_time,
        "running-time", G_TYPE_UINT64, &running_time, "duration", G_TYPE_UINT64, &duration, "found",
        G_TYPE_BOOLEAN, &found, "held", G_TYPE_BOOLEAN, &held, "frames-since-detection", G_TYPE_INT,
        &since, "centre-x", G_TYPE_DOUBLE, &cx, "centre-y", G_TYPE_DOUBLE, &cy, "angle",
        G_TYPE_DOUBLE, &angle, "scale", G_TYPE_DOUBLE, &scale, "width", G_TYPE_DOUBLE, &width,
        "opening", G_TYPE_DOUBLE, &opening, "x", G_TYPE_INT, &x, "y", G_TYPE_INT, &y, "w",
        G_TYPE_INT, &w, "h", G_TYPE_INT, &hh, nullptr))
        << gst_structure_to_string(s);
    // The harness's segment starts at 0: all three times are the PTS.
    EXPECT_EQ(timestamp, i * kFrame);
    EXPECT_EQ(stream_time, i * kFrame);
    EXPECT_EQ(running_time, i * kFrame);
    EXPECT_EQ(duration, kFrame);
    EXPECT_TRUE(found);
    EXPECT_FALSE(held);
    EXPECT_STREQ(gst_structure_get_string(s, "reason"), "");
    EXPECT_EQ(since, static_cast<gint>(i % 10)) << "a detection every 10 frames";
    EXPECT_EQ(cx, rois[i].cx);
    EXPECT_EQ(cy, rois[i].cy);
    EXPECT_EQ(angle, rois[i].angle);
    EXPECT_EQ(scale, rois[i].scale);
    EXPECT_EQ(width, rois[i].width);
    EXPECT_EQ(opening, rois[i].opening);
    EXPECT_EQ(static_cast<guint>(x), rois[i].x);
    EXPECT_EQ(static_cast<guint>(y), rois[i].y);
    EXPECT_EQ(static_cast<guint>(w), rois[i].w);
    EXPECT_EQ(static_cast<guint>(hh), rois[i].h);
  }
}

TEST_F(MouthTrackTest, NoMessagesByDefault) {
  CHMM_REQUIRE_GRID(grid);
  GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
  WatchBus(el);
  GstPtr<GstHarness> h = NewHarness(el, GST_VIDEO_FORMAT_RGB, 360, 288);
  gst_object_unref(el);
  const auto rois = Run(h.get(), Sentence(grid, 3), GST_VIDEO_FORMAT_RGB);
  EXPECT_TRUE(rois.back().present);
  EXPECT_TRUE(Messages().empty());
}

// --- No face -----------------------------------------------------------------------------------

// A frame without a mouth gets no meta, and its message says why.
TEST_F(MouthTrackTest, NoFaceNoMetaAndAMessageSayingSo) {
  GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
  g_object_set(el, "post-messages", TRUE, nullptr);
  WatchBus(el);
  GstPtr<GstHarness> h = NewHarness(el, GST_VIDEO_FORMAT_I420, 320, 240);
  gst_object_unref(el);
  const std::vector<VideoFrame> frames = {Uniform(320, 240, 128), Uniform(320, 240, 20),
                                          Uniform(320, 240, 230)};
  for (const Roi& r : Run(h.get(), frames, GST_VIDEO_FORMAT_I420)) EXPECT_FALSE(r.present);
  const auto msgs = Messages();
  ASSERT_EQ(msgs.size(), frames.size());
  for (const auto& m : msgs) {
    const GstStructure* s = gst_message_get_structure(m.get());
    gboolean found = TRUE, held = TRUE;
    ASSERT_TRUE(gst_structure_get(s, "found", G_TYPE_BOOLEAN, &found, "held", G_TYPE_BOOLEAN, &held,
                                  nullptr));
    EXPECT_FALSE(found);
    EXPECT_FALSE(held);
    EXPECT_STREQ(gst_structure_get_string(s, "reason"), "no face detected");
    EXPECT_FALSE(gst_structure_has_field(s, "centre-x")) << "no pose without a mouth";
    EXPECT_TRUE(gst_structure_has_field(s, "running-time"));
  }
}

// After a cut to no face: hold-frames frames of meta with held = TRUE (the last pose), then none.
TEST_F(MouthTrackTest, ShortDropoutsAreHeld) {
  CHMM_REQUIRE_GRID(grid);
  const std::vector<VideoFrame> frames = Sentence(grid, 10);
  GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
  g_object_set(el, "post-messages", TRUE, "hold-frames", 3, nullptr);
  WatchBus(el);
  GstPtr<GstHarness> h = NewHarness(el, GST_VIDEO_FORMAT_RGB, 360, 288);
  gst_object_unref(el);
  const auto faces = Run(h.get(), frames, GST_VIDEO_FORMAT_RGB);
  ASSERT_TRUE(faces.back().present);
  const std::vector<VideoFrame> grey(6, Uniform(360, 288, 128));
  const auto dropout = Run(h.get(), grey, GST_VIDEO_FORMAT_RGB, frames.size());
  for (size_t i = 0; i < dropout.size(); i++) {
    SCOPED_TRACE("grey frame " + std::to_string(i));
    if (i < 3) {
      ASSERT_TRUE(dropout[i].present);
      EXPECT_TRUE(dropout[i].held);
      EXPECT_FALSE(dropout[i].found);
      EXPECT_EQ(dropout[i].cx, faces.back().cx);
      EXPECT_EQ(dropout[i].x, faces.back().x);
      // The last face's outline goes with its pose.
      EXPECT_EQ(dropout[i].outline.size(), 36u);
      EXPECT_EQ(dropout[i].outline, faces.back().outline);
    } else {
      EXPECT_FALSE(dropout[i].present);
    }
  }
  const auto msgs = Messages();
  ASSERT_EQ(msgs.size(), frames.size() + grey.size());
  const GstStructure* s = gst_message_get_structure(msgs[frames.size()].get());
  gboolean found = TRUE, held = FALSE;
  ASSERT_TRUE(gst_structure_get(s, "found", G_TYPE_BOOLEAN, &found, "held", G_TYPE_BOOLEAN, &held,
                                nullptr));
  EXPECT_FALSE(found);
  EXPECT_TRUE(held);
  EXPECT_STREQ(gst_structure_get_string(s, "reason"), "no face detected");
  EXPECT_TRUE(gst_structure_has_field(s, "centre-x"));
}

// A flush forgets the track: the next frame is a fresh detection.
TEST_F(MouthTrackTest, FlushRestartsTheTrack) {
  CHMM_REQUIRE_GRID(grid);
  const std::vector<VideoFrame> frames = Sentence(grid, 8);
  GstElement* el = gst_element_factory_make("mouthtrack", nullptr);
  g_object_set(el, "post-messages", TRUE, nullptr);
  WatchBus(el);
  GstPtr<GstHarness> h = NewHarness(el, GST_VIDEO_FORMAT_RGB, 360, 288);
  gst_object_unref(el);
  Run(h.get(), std::vector<VideoFrame>(frames.begin(), frames.begin() + 4), GST_VIDEO_FORMAT_RGB);
  ASSERT_TRUE(gst_harness_push_event(h.get(), gst_event_new_flush_start()));
  ASSERT_TRUE(gst_harness_push_event(h.get(), gst_event_new_flush_stop(TRUE)));
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  ASSERT_TRUE(gst_harness_push_event(h.get(), gst_event_new_segment(&segment)));
  Run(h.get(), std::vector<VideoFrame>(frames.begin() + 4, frames.end()), GST_VIDEO_FORMAT_RGB, 4);
  const auto msgs = Messages();
  ASSERT_EQ(msgs.size(), frames.size());
  std::vector<gint> since;
  for (const auto& m : msgs) {
    gint v = -2;
    gst_structure_get_int(gst_message_get_structure(m.get()), "frames-since-detection", &v);
    since.push_back(v);
  }
  EXPECT_EQ(since, (std::vector<gint>{0, 1, 2, 3, 0, 1, 2, 3}));
}

}  // namespace
