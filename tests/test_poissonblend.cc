// poissonblend through two GstHarnesses on one element (the background harness pulls the output):
// caps on every pad, fixed placement where asked with the far pixels untouched bit for bit,
// output size and timestamps from the background, the mouth held between its frames and after
// its EOS, pass-through before the first mouth frame, auto placement following a moving
// `mouth` ROI meta (mouthtrack's `chmm/mouth` structure), EOS from the background, and a
// 361 x 287 background (rows of 1083 bytes padded to 1084) with a 15 x 10 mouth (45 to 48).
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "gsttest.h"

namespace {

using chmm::test::GstPtr;

constexpr int kBgW = 361, kBgH = 287;
constexpr int kMw = 15, kMh = 10;
constexpr GstClockTime kMs = GST_MSECOND;

const char* kBgCaps = "video/x-raw, format=RGB, width=361, height=287, framerate=50/1";
const char* kMouthCaps = "video/x-raw, format=RGB, width=15, height=10, framerate=25/1";

GstVideoInfo Info(int w, int h) {
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_RGB, w, h);
  return info;
}

// A smooth background (a slow gradient) and high-contrast mouths (stripes whose phase is `seed`).
GstBuffer* Frame(int w, int h, GstClockTime pts, GstClockTime dur, bool mouth, int seed = 0) {
  const GstVideoInfo info = Info(w, h);
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  memset(map.data, 0, map.size);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < 3; ++c) {
        const int v = mouth ? (((x + seed) / 2 + c) % 2 ? 230 : 20)
                            : 60 + (x * 100) / w + (y * 50) / h + 10 * c;
        map.data[static_cast<size_t>(y) * GST_VIDEO_INFO_PLANE_STRIDE(&info, 0) + 3 * x + c] =
            static_cast<uint8_t>(v);
      }
    }
  }
  gst_buffer_unmap(buf, &map);
  GST_BUFFER_PTS(buf) = pts;
  GST_BUFFER_DURATION(buf) = dur;
  return buf;
}

GstBuffer* Bg(GstClockTime pts) { return Frame(kBgW, kBgH, pts, 20 * kMs, false); }
GstBuffer* Mouth(GstClockTime pts, int seed = 0) {
  return Frame(kMw, kMh, pts, 40 * kMs, true, seed);
}

void AddMouthMeta(GstBuffer* buf, double cx, double cy, double angle, double scale,
                  bool found = true) {
  GstVideoRegionOfInterestMeta* meta = gst_buffer_add_video_region_of_interest_meta(
      buf, "mouth", static_cast<guint>(cx - 20), static_cast<guint>(cy - 12), 40, 24);
  GstStructure* s =
      gst_structure_new("chmm/mouth", "centre-x", G_TYPE_DOUBLE, cx, "centre-y", G_TYPE_DOUBLE, cy,
                        "angle", G_TYPE_DOUBLE, angle, "scale", G_TYPE_DOUBLE, scale, "width",
                        G_TYPE_DOUBLE, 20.0, "opening", G_TYPE_DOUBLE, 0.1, nullptr);
  gst_structure_set(s, "held", G_TYPE_BOOLEAN, !found, "found", G_TYPE_BOOLEAN, found, nullptr);
  gst_video_region_of_interest_meta_add_param(meta, s);
}

std::vector<uint8_t> Bytes(GstBuffer* buf) {
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_READ);
  std::vector<uint8_t> out(map.data, map.data + map.size);
  gst_buffer_unmap(buf, &map);
  return out;
}

// The pixels (x, y) of the background frame where `out` differs from `in` (padding excluded).
struct Changed {
  int count = 0;
  int x0 = kBgW, y0 = kBgH, x1 = -1, y1 = -1;
  double cx = 0.0, cy = 0.0;
  std::vector<std::pair<int, int>> pixels;
};
Changed Diff(const std::vector<uint8_t>& in, const std::vector<uint8_t>& out) {
  const GstVideoInfo info = Info(kBgW, kBgH);
  const int stride = GST_VIDEO_INFO_PLANE_STRIDE(&info, 0);
  Changed c;
  for (int y = 0; y < kBgH; ++y) {
    for (int x = 0; x < kBgW; ++x) {
      const size_t i = static_cast<size_t>(y) * stride + 3 * x;
      if (memcmp(&in[i], &out[i], 3) == 0) continue;
      ++c.count;
      c.x0 = std::min(c.x0, x), c.y0 = std::min(c.y0, y);
      c.x1 = std::max(c.x1, x), c.y1 = std::max(c.y1, y);
      c.cx += x, c.cy += y;
      c.pixels.emplace_back(x, y);
    }
  }
  if (c.count) c.cx /= c.count, c.cy /= c.count;
  return c;
}

class PoissonBlendTest : public chmm::test::GstTest {
 protected:
  // properties: "placement", "x", ... as name=value pairs set with gst_util_set_object_arg.
  void Start(std::vector<std::pair<const char*, const char*>> props = {}) {
    GstElement* el = gst_element_factory_make("poissonblend", nullptr);
    ASSERT_TRUE(el);
    for (auto& [k, v] : props) gst_util_set_object_arg(G_OBJECT(el), k, v);
    WatchBus(el);
    bg_.reset(gst_harness_new_with_element(el, "background", "src"));
    mouth_.reset(gst_harness_new_with_element(el, "mouth", nullptr));
    gst_object_unref(el);
    gst_harness_set_src_caps_str(bg_.get(), kBgCaps);
    gst_harness_set_src_caps_str(mouth_.get(), kMouthCaps);
  }
  void PushBg(GstBuffer* b) { ASSERT_EQ(gst_harness_push(bg_.get(), b), GST_FLOW_OK); }
  void PushMouth(GstBuffer* b) { ASSERT_EQ(gst_harness_push(mouth_.get(), b), GST_FLOW_OK); }
  GstPtr<GstBuffer> Pull() { return GstPtr<GstBuffer>(gst_harness_pull(bg_.get())); }
  // The next event on the output that is not a stream-start, caps or segment.
  GstPtr<GstEvent> PullEvent() {
    for (;;) {
      GstPtr<GstEvent> ev(gst_harness_pull_event(bg_.get()));
      if (!ev) return ev;
      const GstEventType t = GST_EVENT_TYPE(ev.get());
      if (t != GST_EVENT_STREAM_START && t != GST_EVENT_CAPS && t != GST_EVENT_SEGMENT) return ev;
    }
  }

  GstPtr<GstHarness> mouth_;  // torn down first
  GstPtr<GstHarness> bg_;
  ~PoissonBlendTest() override {
    mouth_.reset();
    bg_.reset();
  }
};

TEST(PoissonBlendPlugin, HasItsPadsAndDefaults) {
  GstPtr<GstElement> el(gst_element_factory_make("poissonblend", nullptr));
  ASSERT_TRUE(el);
  gint x = -1, y = -1, margin = -1;
  gdouble scale = 0.0;
  g_object_get(el.get(), "x", &x, "y", &y, "margin", &margin, "scale", &scale, nullptr);
  EXPECT_EQ(x, 0);
  EXPECT_EQ(y, 0);
  EXPECT_EQ(margin, 2);
  EXPECT_DOUBLE_EQ(scale, 1.0);
  GEnumValue* ev = g_enum_get_value(
      G_ENUM_CLASS(g_type_class_peek(G_PARAM_SPEC_VALUE_TYPE(
          g_object_class_find_property(G_OBJECT_GET_CLASS(el.get()), "placement")))),
      [&] {
        gint p = -1;
        g_object_get(el.get(), "placement", &p, nullptr);
        return p;
      }());
  ASSERT_TRUE(ev);
  EXPECT_STREQ(ev->value_nick, "auto");
  for (const char* name : {"background", "mouth", "src"}) {
    GstPtr<GstPad> pad(gst_element_get_static_pad(el.get(), name));
    ASSERT_TRUE(pad) << name;
    GstPtr<GstCaps> caps(gst_pad_query_caps(pad.get(), nullptr));
    GstPtr<GstCaps> rgb(
        gst_caps_from_string("video/x-raw, format=RGB, width=361, height=287, "
                             "framerate=25/1"));
    EXPECT_TRUE(gst_caps_can_intersect(caps.get(), rgb.get())) << name;
    GstPtr<GstCaps> i420(gst_caps_from_string("video/x-raw, format=I420"));
    EXPECT_FALSE(gst_caps_can_intersect(caps.get(), i420.get())) << name;
  }
  // The mouth is pcamouth's: 25/1 only.
  GstPtr<GstPad> mouth(gst_element_get_static_pad(el.get(), "mouth"));
  GstPtr<GstCaps> caps(gst_pad_query_caps(mouth.get(), nullptr));
  GstPtr<GstCaps> other(gst_caps_from_string("video/x-raw, format=RGB, framerate=30/1"));
  EXPECT_FALSE(gst_caps_can_intersect(caps.get(), other.get()));
}

TEST_F(PoissonBlendTest, FixedPlacementPutsTheMouthWhereAskedAndLeavesTheRest) {
  Start({{"placement", "fixed"}, {"x", "100"}, {"y", "80"}});
  PushMouth(Mouth(0));
  GstBuffer* in = Bg(0);
  const std::vector<uint8_t> before = Bytes(in);
  PushBg(in);
  PushMouth(Mouth(40 * kMs));  // the next mouth frame is later: frame 0 can go
  GstPtr<GstBuffer> out = Pull();
  ASSERT_TRUE(out);
  EXPECT_EQ(GST_BUFFER_PTS(out.get()), 0u);
  const std::vector<uint8_t> after = Bytes(out.get());
  const GstVideoInfo bg_info = Info(kBgW, kBgH);
  ASSERT_EQ(after.size(), GST_VIDEO_INFO_SIZE(&bg_info));
  const Changed c = Diff(before, after);
  ASSERT_GT(c.count, 0);
  // Inside the crop's box, nothing beyond (the ellipse is 2 pixels in from its edge).
  EXPECT_GE(c.x0, 100);
  EXPECT_GE(c.y0, 80);
  EXPECT_LT(c.x1, 100 + kMw);
  EXPECT_LT(c.y1, 80 + kMh);
  EXPECT_NEAR(c.cx, 100 + (kMw - 1) / 2.0, 1.0);
  EXPECT_NEAR(c.cy, 80 + (kMh - 1) / 2.0, 1.0);
  // The output's caps are the background's.
  GstPtr<GstCaps> caps(gst_pad_get_current_caps(bg_->sinkpad));
  ASSERT_TRUE(caps);
  GstVideoInfo info;
  ASSERT_TRUE(gst_video_info_from_caps(&info, caps.get()));
  EXPECT_EQ(GST_VIDEO_INFO_WIDTH(&info), kBgW);
  EXPECT_EQ(GST_VIDEO_INFO_HEIGHT(&info), kBgH);
  EXPECT_EQ(GST_VIDEO_INFO_FPS_N(&info), 50);
}

TEST_F(PoissonBlendTest, FixedPlacementScalesTheMouth) {
  Start({{"placement", "fixed"}, {"x", "50"}, {"y", "60"}, {"scale", "3"}});
  PushMouth(Mouth(0));
  GstBuffer* in = Bg(0);
  const std::vector<uint8_t> before = Bytes(in);
  PushBg(in);
  PushMouth(Mouth(40 * kMs));
  GstPtr<GstBuffer> out = Pull();
  const Changed c = Diff(before, Bytes(out.get()));
  ASSERT_GT(c.count, 0);
  EXPECT_GE(c.x0, 50);
  EXPECT_GE(c.y0, 60);
  EXPECT_LT(c.x1, 50 + 3 * kMw);
  EXPECT_LT(c.y1, 60 + 3 * kMh);
  EXPECT_GT(c.x1 - c.x0, 2 * kMw);
  EXPECT_NEAR(c.cx, 50 + (3 * kMw - 1) / 2.0, 1.5);
  EXPECT_NEAR(c.cy, 60 + (3 * kMh - 1) / 2.0, 1.5);
}

TEST_F(PoissonBlendTest, FixedPlacementOutsideTheFrameIsAnError) {
  Start({{"placement", "fixed"}, {"x", "350"}, {"y", "80"}});
  PushMouth(Mouth(0));
  PushBg(Bg(0));
  PushMouth(Mouth(40 * kMs));
  for (int i = 0; i < 200; ++i) {
    std::string text;
    if (GstPtr<GstMessage> m = PopError(nullptr, &text); m) {
      EXPECT_NE(text.find("does not lie inside"), std::string::npos) << text;
      EXPECT_EQ(text.find('\n'), std::string::npos) << text;
      return;
    }
    g_usleep(10000);
  }
  ADD_FAILURE() << "no error posted";
}

TEST_F(PoissonBlendTest, TimestampsFollowTheBackgroundAndTheMouthIsHeld) {
  Start({{"placement", "fixed"}, {"x", "100"}, {"y", "80"}});
  std::vector<std::vector<uint8_t>> in, out;
  std::vector<GstClockTime> pts;
  auto bg = [&](GstClockTime t) {
    GstBuffer* b = Bg(t);
    in.push_back(Bytes(b));
    PushBg(b);
  };
  auto pull = [&] {
    GstPtr<GstBuffer> b = Pull();
    ASSERT_TRUE(b);
    pts.push_back(GST_BUFFER_PTS(b.get()));
    EXPECT_EQ(GST_BUFFER_DURATION(b.get()), 20 * kMs);
    out.push_back(Bytes(b.get()));
  };
  PushMouth(Mouth(40 * kMs, 0));
  bg(0);
  pull();  // before the first mouth frame
  bg(20 * kMs);
  pull();
  bg(40 * kMs);
  PushMouth(Mouth(80 * kMs, 1));
  pull();  // mouth 40
  bg(60 * kMs);
  pull();  // mouth 40, held
  bg(80 * kMs);
  ASSERT_TRUE(gst_harness_push_event(mouth_.get(), gst_event_new_eos()));
  pull();  // mouth 80
  bg(100 * kMs);
  pull();  // mouth 80, held after the mouth's EOS
  ASSERT_TRUE(gst_harness_push_event(bg_.get(), gst_event_new_eos()));
  GstPtr<GstEvent> eos = PullEvent();
  ASSERT_TRUE(eos);
  EXPECT_EQ(GST_EVENT_TYPE(eos.get()), GST_EVENT_EOS);

  ASSERT_EQ(out.size(), 6u);
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(pts[i], i * 20 * kMs);
  EXPECT_EQ(out[0], in[0]);  // pass-through, bit for bit
  EXPECT_EQ(out[1], in[1]);
  EXPECT_NE(out[2], in[2]);
  EXPECT_EQ(out[3], out[2]);  // same background, same mouth
  EXPECT_NE(out[4], out[3]);  // the next mouth
  EXPECT_EQ(out[5], out[4]);
}

TEST_F(PoissonBlendTest, TheBackgroundsEosEndsTheElement) {
  Start({{"placement", "fixed"}, {"x", "100"}, {"y", "80"}});
  PushMouth(Mouth(0));
  PushBg(Bg(0));
  PushMouth(Mouth(40 * kMs));
  ASSERT_TRUE(Pull());
  ASSERT_TRUE(gst_harness_push_event(bg_.get(), gst_event_new_eos()));
  GstPtr<GstEvent> eos = PullEvent();
  ASSERT_TRUE(eos);
  EXPECT_EQ(GST_EVENT_TYPE(eos.get()), GST_EVENT_EOS);
}

// k = scale * 1.4 / 15 frame pixels per mouth pixel (mouthtrack's crop spans 1.4 face units).
double ScaleFor(double k) { return k * kMw / 1.4; }

TEST_F(PoissonBlendTest, AutoPlacementFollowsTheMouthMeta) {
  Start();
  struct Pose {
    double cx, cy, angle, k;
    bool meta, found;
  };
  const Pose poses[] = {
      {0, 0, 0, 1, false, false},        // no meta yet: pass-through
      {100, 100, 0.0, 1.0, true, true},  // placed
      {200, 150, 0.4, 2.0, true, true},  // moved, rotated, scaled
      {0, 0, 0, 1, false, false},        // no meta: the last placement
      {50, 50, 0.0, 1.0, true, false},   // not found: the last placement
      {300, 60, -0.3, 1.5, true, true},  // moved again
  };
  PushMouth(Mouth(0));
  const Pose* last = nullptr;
  for (size_t i = 0; i < std::size(poses); ++i) {
    const Pose& p = poses[i];
    GstBuffer* b = Bg(i * 20 * kMs);
    const std::vector<uint8_t> before = Bytes(b);
    if (p.meta) AddMouthMeta(b, p.cx, p.cy, p.angle, ScaleFor(p.k), p.found);
    PushBg(b);
    if (i == 0) PushMouth(Mouth(1000 * kMs));  // lets frame 0 go; mouth 0 is held throughout
    GstPtr<GstBuffer> out = Pull();
    ASSERT_TRUE(out);
    const Changed c = Diff(before, Bytes(out.get()));
    if (p.meta && p.found) last = &p;
    if (!last) {
      EXPECT_EQ(c.count, 0) << "frame " << i;
      continue;
    }
    ASSERT_GT(c.count, 0) << "frame " << i;
    EXPECT_NEAR(c.cx, last->cx, 1.0) << "frame " << i;
    EXPECT_NEAR(c.cy, last->cy, 1.0) << "frame " << i;
    // Every changed pixel maps back into the crop's ellipse (a pixel of slack for the warp).
    const double cs = std::cos(last->angle), sn = std::sin(last->angle);
    for (auto [x, y] : c.pixels) {
      const double dx = x - last->cx, dy = y - last->cy;
      const double u = (cs * dx + sn * dy) / last->k, v = (-sn * dx + cs * dy) / last->k;
      const double a = kMw / 2.0 - 2 + 1.5 / last->k, bb = kMh / 2.0 - 2 + 1.5 / last->k;
      EXPECT_LE(u * u / (a * a) + v * v / (bb * bb), 1.0)
          << "frame " << i << " pixel " << x << "," << y;
    }
  }
}

}  // namespace
