// poissonblend through two GstHarnesses on one element (the background harness pulls the output):
// caps on every pad, fixed placement where asked with the far pixels untouched bit for bit,
// output size and timestamps from the background, the mouth held between its frames and after
// its EOS, pass-through before the first mouth frame, auto placement following a moving
// `mouth` ROI meta (mouthtrack's `chmm/mouth` structure), EOS from the background, and a
// 361 x 287 background (rows of 1083 bytes padded to 1084) with a 15 x 10 mouth (45 to 48).
// Then an RGBA mouth's alpha as the mask, the mouth frame's own `mouth` ROI meta as the crop
// rectangle, and end-with=mouth: the output cut at the mouth's end, or a shorter background
// extended (last frame, loop, ping-pong; the kept frames limited by loop-max-bytes, cleared by a
// flush). Those runs push each input from a thread of its own: an aggregator pad holds one buffer,
// so a push waits until the element takes the one before.
// Last, solve-in: patch (one solver for a moving mouth, the background bit for bit outside the
// written pixels) against frame (a solver a placement), close inside the mask on smooth content.
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <string>
#include <thread>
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
  void Start(std::vector<std::pair<const char*, const char*>> props = {},
             const char* mouth_caps = kMouthCaps) {
    GstElement* el = gst_element_factory_make("poissonblend", nullptr);
    ASSERT_TRUE(el);
    for (auto& [k, v] : props) gst_util_set_object_arg(G_OBJECT(el), k, v);
    WatchBus(el);
    bg_.reset(gst_harness_new_with_element(el, "background", "src"));
    mouth_.reset(gst_harness_new_with_element(el, "mouth", nullptr));
    gst_object_unref(el);
    gst_harness_set_src_caps_str(bg_.get(), kBgCaps);
    gst_harness_set_src_caps_str(mouth_.get(), mouth_caps);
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

  // Pushes make(0) .. make(n - 1) into `h` from a thread of its own, then EOS if `eos`; stops at
  // the first push that is not OK (the output has ended). *pushed gets the count pushed OK.
  static std::thread Feed(GstHarness* h, int n, std::function<GstBuffer*(int)> make, int* pushed,
                          bool eos = true) {
    return std::thread([h, n, make, pushed, eos] {
      int i = 0;
      while (i < n && gst_harness_push(h, make(i)) == GST_FLOW_OK) ++i;
      if (i == n && eos) gst_harness_push_event(h, gst_event_new_eos());
      *pushed = i;
    });
  }
  // Waits for the output's EOS, skipping other events (false if none came within the harness's
  // 60 s), then takes every buffer, all of which came before it.
  bool PullUntilEos(std::vector<GstPtr<GstBuffer>>* out) {
    bool eos = false;
    while (GstPtr<GstEvent> ev{gst_harness_pull_event(bg_.get())}) {
      if (GST_EVENT_TYPE(ev.get()) == GST_EVENT_EOS) {
        eos = true;
        break;
      }
    }
    while (GstBuffer* b = gst_harness_try_pull(bg_.get())) out->emplace_back(b);
    return eos;
  }
  // The WARNING messages on the bus so far, their texts.
  std::vector<std::string> Warnings() {
    std::vector<std::string> texts;
    while (GstPtr<GstMessage> m{gst_bus_pop_filtered(bus(), GST_MESSAGE_WARNING)}) {
      GError* error = nullptr;
      gst_message_parse_warning(m.get(), &error, nullptr);
      texts.push_back(error ? error->message : "");
      g_clear_error(&error);
    }
    return texts;
  }

  GstPtr<GstHarness> mouth_;  // torn down first
  GstPtr<GstHarness> bg_;
  ~PoissonBlendTest() override {
    mouth_.reset();
    bg_.reset();
  }
};

// The nick of enum property `name`'s value.
std::string Nick(GstElement* el, const char* name) {
  GParamSpec* spec = g_object_class_find_property(G_OBJECT_GET_CLASS(el), name);
  if (!spec || !G_IS_PARAM_SPEC_ENUM(spec)) return "(no enum property " + std::string(name) + ")";
  gint v = -1;
  g_object_get(el, name, &v, nullptr);
  const GEnumValue* ev = g_enum_get_value(G_PARAM_SPEC_ENUM(spec)->enum_class, v);
  return ev ? ev->value_nick : "(bad value)";
}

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
  EXPECT_EQ(Nick(el.get(), "end-with"), "background");
  EXPECT_EQ(Nick(el.get(), "background-loop"), "none");
  EXPECT_EQ(Nick(el.get(), "solve-in"), "patch");
  guint64 builds = 1;
  g_object_get(el.get(), "solver-builds", &builds, nullptr);
  EXPECT_EQ(builds, 0u);
  GParamSpec* builds_spec =
      g_object_class_find_property(G_OBJECT_GET_CLASS(el.get()), "solver-builds");
  ASSERT_TRUE(builds_spec);
  EXPECT_FALSE(builds_spec->flags & G_PARAM_WRITABLE);
  guint64 max_bytes = 0;
  g_object_get(el.get(), "loop-max-bytes", &max_bytes, nullptr);
  EXPECT_EQ(max_bytes, guint64{256} << 20);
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
  // RGBA on the mouth pad only: its alpha is the mask.
  GstPtr<GstCaps> rgba(gst_caps_from_string("video/x-raw, format=RGBA, framerate=25/1"));
  EXPECT_TRUE(gst_caps_can_intersect(caps.get(), rgba.get()));
  GstPtr<GstPad> background(gst_element_get_static_pad(el.get(), "background"));
  GstPtr<GstCaps> bg_caps(gst_pad_query_caps(background.get(), nullptr));
  EXPECT_FALSE(gst_caps_can_intersect(bg_caps.get(), rgba.get()));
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

// An RGBA mouth of w x h: Frame's stripes in colour, alpha(u, v) in alpha.
GstBuffer* RgbaMouth(int w, int h, GstClockTime pts,
                     const std::function<uint8_t(int, int)>& alpha) {
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_RGBA, w, h);
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  memset(map.data, 0, map.size);
  for (int y = 0; y < h; ++y) {
    uint8_t* row = map.data + static_cast<size_t>(y) * GST_VIDEO_INFO_PLANE_STRIDE(&info, 0);
    for (int x = 0; x < w; ++x) {
      for (int c = 0; c < 3; ++c) row[4 * x + c] = ((x / 2 + c) % 2) ? 230 : 20;
      row[4 * x + 3] = alpha(x, y);
    }
  }
  gst_buffer_unmap(buf, &map);
  GST_BUFFER_PTS(buf) = pts;
  GST_BUFFER_DURATION(buf) = 40 * kMs;
  return buf;
}

const char* kRgbaMouthCaps = "video/x-raw, format=RGBA, width=15, height=10, framerate=25/1";

TEST_F(PoissonBlendTest, AnRgbaMouthsAlphaIsTheMask) {
  // margin would shrink an ellipse to nothing: with RGBA it is not used.
  Start({{"placement", "fixed"}, {"x", "100"}, {"y", "80"}, {"margin", "5"}}, kRgbaMouthCaps);
  // Inside: the rectangle 1 <= u <= 12, 1 <= v <= 8 (alpha 128 on its left column, 127 just right
  // of it); the second frame keeps its left half.
  auto rect = [](int u, int v) -> uint8_t {
    if (v < 1 || v > 8) return 0;
    return u == 1 ? 128 : u == 13 ? 127 : (u >= 2 && u <= 12) ? 255 : 0;
  };
  auto half = [&](int u, int v) -> uint8_t { return u <= 6 ? rect(u, v) : 0; };
  PushMouth(RgbaMouth(kMw, kMh, 0, rect));
  std::vector<std::vector<uint8_t>> before;
  GstBuffer* in = Bg(0);
  before.push_back(Bytes(in));
  PushBg(in);
  PushMouth(RgbaMouth(kMw, kMh, 40 * kMs, half));
  GstPtr<GstBuffer> out0 = Pull();
  ASSERT_TRUE(out0);
  in = Bg(40 * kMs);
  before.push_back(Bytes(in));
  PushBg(in);
  ASSERT_TRUE(gst_harness_push_event(mouth_.get(), gst_event_new_eos()));
  GstPtr<GstBuffer> out1 = Pull();
  ASSERT_TRUE(out1);

  for (int f = 0; f < 2; ++f) {
    const Changed c = Diff(before[f], Bytes(f == 0 ? out0.get() : out1.get()));
    const int x_last = f == 0 ? 112 : 106;
    const int inside = (x_last - 101 + 1) * 8;
    // Nothing outside the alpha changes, bit for bit; nearly everything inside does.
    for (auto [x, y] : c.pixels) {
      EXPECT_TRUE(x >= 101 && x <= x_last && y >= 81 && y <= 88)
          << "frame " << f << " pixel " << x << "," << y;
    }
    EXPECT_GE(c.count, inside * 9 / 10) << "frame " << f;
    // The corners are in: no ellipse.
    auto changed = [&](int x, int y) {
      return std::find(c.pixels.begin(), c.pixels.end(), std::make_pair(x, y)) != c.pixels.end();
    };
    EXPECT_TRUE(changed(101, 81)) << "frame " << f;
    EXPECT_TRUE(changed(101, 88)) << "frame " << f;
    EXPECT_TRUE(changed(x_last, 81)) << "frame " << f;
    EXPECT_TRUE(changed(x_last, 88)) << "frame " << f;
  }
}

// A mouth frame of 31 x 21 whose mouth crop is the 15 x 10 rectangle at (4, 9): off-centre.
constexpr int kPatchW = 31, kPatchH = 21;
constexpr int kRectX = 4, kRectY = 9;

TEST_F(PoissonBlendTest, TheMouthFramesRoiMetaIsTheCropThatAutoPlacementMaps) {
  Start({}, "video/x-raw, format=RGBA, width=31, height=21, framerate=25/1");
  // Alpha covers the rectangle only, so the changed pixels show where it went.
  auto alpha = [](int u, int v) -> uint8_t {
    return u >= kRectX && u < kRectX + kMw && v >= kRectY && v < kRectY + kMh ? 255 : 0;
  };
  auto patch = [&](GstClockTime pts) {
    GstBuffer* b = RgbaMouth(kPatchW, kPatchH, pts, alpha);
    gst_buffer_add_video_region_of_interest_meta(b, "mouth", kRectX, kRectY, kMw, kMh);
    return b;
  };
  const double cx = 180, cy = 140, angle = 0.3, k = 2.0;
  PushMouth(patch(0));
  GstBuffer* in = Bg(0);
  const std::vector<uint8_t> before = Bytes(in);
  AddMouthMeta(in, cx, cy, angle, ScaleFor(k));  // k = scale * 1.4 / w, w the rectangle's
  PushBg(in);
  PushMouth(patch(1000 * kMs));
  GstPtr<GstBuffer> out = Pull();
  ASSERT_TRUE(out);
  const Changed c = Diff(before, Bytes(out.get()));
  ASSERT_GT(c.count, 0);
  // The rectangle's centre goes to the tracked centre (the whole frame's would put it
  // k * |(4, -3.5)| = 10.6 pixels away).
  EXPECT_NEAR(c.cx, cx, 1.0);
  EXPECT_NEAR(c.cy, cy, 1.0);
  // Each changed pixel maps back into the rectangle: (u, v) = R(-angle) (p - centre) / k +
  // the rectangle's centre (a pixel of slack for the nearest-neighbour warp).
  const double cs = std::cos(angle), sn = std::sin(angle);
  const double u0 = kRectX + (kMw - 1) / 2.0, v0 = kRectY + (kMh - 1) / 2.0;
  for (auto [x, y] : c.pixels) {
    const double dx = x - cx, dy = y - cy;
    const double u = (cs * dx + sn * dy) / k + u0, v = (-sn * dx + cs * dy) / k + v0;
    EXPECT_GE(u, kRectX - 0.5 - 1.0 / k) << x << "," << y;
    EXPECT_LE(u, kRectX + kMw - 0.5 + 1.0 / k) << x << "," << y;
    EXPECT_GE(v, kRectY - 0.5 - 1.0 / k) << x << "," << y;
    EXPECT_LE(v, kRectY + kMh - 0.5 + 1.0 / k) << x << "," << y;
  }
}

TEST_F(PoissonBlendTest, AnRgbMouthWithTheMetaKeepsItsEllipseAroundTheWholeFrame) {
  Start({}, "video/x-raw, format=RGB, width=31, height=21, framerate=25/1");
  auto patch = [&](GstClockTime pts) {
    GstBuffer* b = Frame(kPatchW, kPatchH, pts, 40 * kMs, true);
    gst_buffer_add_video_region_of_interest_meta(b, "mouth", kRectX, kRectY, kMw, kMh);
    return b;
  };
  PushMouth(patch(0));
  GstBuffer* in = Bg(0);
  const std::vector<uint8_t> before = Bytes(in);
  AddMouthMeta(in, 180, 140, 0.0, ScaleFor(1.0));
  PushBg(in);
  PushMouth(patch(1000 * kMs));
  GstPtr<GstBuffer> out = Pull();
  ASSERT_TRUE(out);
  const Changed c = Diff(before, Bytes(out.get()));
  ASSERT_GT(c.count, 0);
  // The ellipse is the whole frame's, centred at (15, 10): (15 - 11, 10 - 13.5) from the
  // rectangle's centre, which goes to (180, 140).
  EXPECT_NEAR(c.cx, 184.0, 1.0);
  EXPECT_NEAR(c.cy, 136.5, 1.0);
}

// solve-in: a smooth 24 x 16 RGBA mouth (colour ramps and a soft dark blob, what a mouth-and-jaw
// patch mostly is) whose alpha, the ellipse below, stays from frame to frame, placed on 12
// background frames by a `mouth` meta that moves, turns and scales by fractions of a pixel.
constexpr int kSmoothW = 24, kSmoothH = 16;
bool InSmoothMask(double u, double v) {
  const double du = (u + 0.5 - 12.0) / 10.0, dv = (v + 0.5 - 8.0) / 6.0;
  return du * du + dv * dv <= 1.0;
}
GstBuffer* SmoothMouth(GstClockTime pts) {
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_RGBA, kSmoothW, kSmoothH);
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  for (int v = 0; v < kSmoothH; ++v) {
    uint8_t* row = map.data + static_cast<size_t>(v) * GST_VIDEO_INFO_PLANE_STRIDE(&info, 0);
    for (int u = 0; u < kSmoothW; ++u) {
      const double blob =
          50.0 * std::exp(-((u - 12.0) * (u - 12.0) + (v - 8.0) * (v - 8.0)) / 18.0);
      row[4 * u + 0] = static_cast<uint8_t>(150 + 3 * u - blob);
      row[4 * u + 1] = static_cast<uint8_t>(90 + 2 * v - blob);
      row[4 * u + 2] = static_cast<uint8_t>(70 + u + v - 0.5 * blob);
      row[4 * u + 3] = InSmoothMask(u, v) ? 255 : 0;
    }
  }
  gst_buffer_unmap(buf, &map);
  GST_BUFFER_PTS(buf) = pts;
  GST_BUFFER_DURATION(buf) = 40 * kMs;
  return buf;
}

struct SmoothPose {
  double cx, cy, angle, k;
};
SmoothPose SmoothPoseOf(int i) {
  return {180.0 + 0.37 * i, 140.0 - 0.23 * i, 0.2 + 0.013 * i, 2.0 * (1.0 + 0.004 * i)};
}
constexpr int kSmoothFrames = 12;

struct SolveRun {
  std::vector<std::vector<uint8_t>> in, out;
  guint64 builds = 0;
};

class PoissonBlendSolveInTest : public PoissonBlendTest {
 protected:
  SolveRun Run(const char* solve_in) {
    mouth_.reset();
    bg_.reset();
    Start({{"solve-in", solve_in}},
          "video/x-raw, format=RGBA, width=24, height=16, framerate=25/1");
    SolveRun r;
    PushMouth(SmoothMouth(0));
    for (int i = 0; i < kSmoothFrames; ++i) {
      const SmoothPose p = SmoothPoseOf(i);
      GstBuffer* b = Bg(i * 20 * kMs);
      r.in.push_back(Bytes(b));
      // k = scale * 1.4 / 24 frame pixels a mouth pixel.
      AddMouthMeta(b, p.cx, p.cy, p.angle, p.k * kSmoothW / 1.4);
      PushBg(b);
      if (i == 0) PushMouth(SmoothMouth(1000 * kMs));  // mouth 0 is held throughout
      GstPtr<GstBuffer> out = Pull();
      EXPECT_TRUE(out);
      if (!out) return r;
      r.out.push_back(Bytes(out.get()));
    }
    g_object_get(bg_->element, "solver-builds", &r.builds, nullptr);
    return r;
  }
};

// Mouth-frame coordinates of frame pixel (x, y) under pose p (the pose map's inverse; the whole
// mouth frame is the crop).
std::pair<double, double> SmoothBack(const SmoothPose& p, int x, int y) {
  const double cs = std::cos(p.angle), sn = std::sin(p.angle), dx = x - p.cx, dy = y - p.cy;
  return {(cs * dx + sn * dy) / p.k + (kSmoothW - 1) / 2.0,
          (-sn * dx + cs * dy) / p.k + (kSmoothH - 1) / 2.0};
}

TEST_F(PoissonBlendSolveInTest, SolvingInThePatchBuildsOneSolverForAMovingMouth) {
  const SolveRun patch = Run("patch");
  const SolveRun frame = Run("frame");
  ASSERT_EQ(patch.out.size(), static_cast<size_t>(kSmoothFrames));
  ASSERT_EQ(frame.out.size(), static_cast<size_t>(kSmoothFrames));
  EXPECT_EQ(patch.builds, 1u);
  // In the frame the warped mask changes with the placement: a solver nearly every frame.
  EXPECT_GE(frame.builds, static_cast<guint64>(kSmoothFrames / 2));
}

TEST_F(PoissonBlendSolveInTest, SolvingInThePatchChangesOnlyTheMaskAndNearlyAllOfIt) {
  const SolveRun r = Run("patch");
  ASSERT_EQ(r.out.size(), static_cast<size_t>(kSmoothFrames));
  for (int i = 0; i < kSmoothFrames; ++i) {
    const SmoothPose p = SmoothPoseOf(i);
    const Changed c = Diff(r.in[i], r.out[i]);
    ASSERT_GT(c.count, 0) << "frame " << i;
    // A pixel is written where the bilinear-warped mask is at least one half, so within a mouth
    // pixel of an inside one; everything else is the background, bit for bit.
    for (auto [x, y] : c.pixels) {
      const auto [u, v] = SmoothBack(p, x, y);
      bool near = false;
      for (int du = -1; du <= 1 && !near; ++du) {
        for (int dv = -1; dv <= 1 && !near; ++dv) {
          near = InSmoothMask(std::round(u) + du, std::round(v) + dv);
        }
      }
      EXPECT_TRUE(near) << "frame " << i << " pixel " << x << "," << y;
    }
    // Every pixel whose centre maps well inside the mask (its 3 x 3 mouth pixels inside) changed.
    int inside = 0, inside_changed = 0;
    for (int y = 100; y < 180; ++y) {
      for (int x = 140; x < 220; ++x) {
        const auto [u, v] = SmoothBack(p, x, y);
        bool deep = true;
        for (int du = -1; du <= 1; ++du) {
          for (int dv = -1; dv <= 1; ++dv) deep = deep && InSmoothMask(u + du, v + dv);
        }
        if (!deep) continue;
        ++inside;
        inside_changed +=
            std::find(c.pixels.begin(), c.pixels.end(), std::make_pair(x, y)) != c.pixels.end();
      }
    }
    ASSERT_GT(inside, 300) << "frame " << i;
    EXPECT_GE(inside_changed, inside * 95 / 100) << "frame " << i;
  }
}

TEST_F(PoissonBlendSolveInTest, SolvingInThePatchIsCloseToSolvingInTheFrame) {
  const SolveRun patch = Run("patch");
  const SolveRun frame = Run("frame");
  ASSERT_EQ(patch.out.size(), static_cast<size_t>(kSmoothFrames));
  ASSERT_EQ(frame.out.size(), static_cast<size_t>(kSmoothFrames));
  const GstVideoInfo info = Info(kBgW, kBgH);
  const int stride = GST_VIDEO_INFO_PLANE_STRIDE(&info, 0);
  double sum = 0.0, max = 0.0;
  int64_t n = 0;
  for (int i = 0; i < kSmoothFrames; ++i) {
    EXPECT_EQ(patch.in[i], frame.in[i]);
    const Changed a = Diff(patch.in[i], patch.out[i]), b = Diff(frame.in[i], frame.out[i]);
    // The two masks (bilinear at one half, nearest) agree but for a few pixels on the edge.
    EXPECT_NEAR(a.count, b.count, 0.1 * b.count) << "frame " << i;
    for (auto [x, y] : a.pixels) {
      if (std::find(b.pixels.begin(), b.pixels.end(), std::make_pair(x, y)) == b.pixels.end()) {
        continue;
      }
      for (int c = 0; c < 3; ++c) {
        const size_t k = static_cast<size_t>(y) * stride + 3 * x + c;
        const double d = std::abs(static_cast<double>(patch.out[i][k]) - frame.out[i][k]);
        sum += d, max = std::max(max, d), ++n;
      }
    }
  }
  ASSERT_GT(n, 0);
  EXPECT_LT(sum / n, 2.0) << "max " << max;
  EXPECT_LE(max, 16.0);
}

// clip-to-face: the background meta's `face-outline` (frame points) cuts the smooth mouth's mask.
// Sets it on b's `mouth` meta.
void SetFaceOutline(GstBuffer* b, const std::vector<double>& xy) {
  GstVideoRegionOfInterestMeta* meta = gst_buffer_get_video_region_of_interest_meta(b);
  ASSERT_TRUE(meta);
  GstStructure* s = gst_video_region_of_interest_meta_get_param(meta, "chmm/mouth");
  ASSERT_TRUE(s);
  GValue array = G_VALUE_INIT, v = G_VALUE_INIT;
  gst_value_array_init(&array, static_cast<guint>(xy.size()));
  g_value_init(&v, G_TYPE_DOUBLE);
  for (double d : xy) {
    g_value_set_double(&v, d);
    gst_value_array_append_value(&array, &v);
  }
  g_value_unset(&v);
  gst_structure_take_value(s, "face-outline", &array);
}

// Frame point of mouth-frame pixel (u, v) under pose p (the pose map).
std::pair<double, double> SmoothForward(const SmoothPose& p, double u, double v) {
  const double cs = std::cos(p.angle), sn = std::sin(p.angle);
  const double du = u - (kSmoothW - 1) / 2.0, dv = v - (kSmoothH - 1) / 2.0;
  return {p.cx + p.k * (cs * du - sn * dv), p.cy + p.k * (sn * du + cs * dv)};
}

// The rectangle u0 <= u <= u1, v0 <= v <= v1 of mouth-frame pixels as a face outline in the frame.
std::vector<double> PatchRect(const SmoothPose& p, double u0, double v0, double u1, double v1) {
  std::vector<double> xy;
  for (auto [u, v] : {std::make_pair(u0, v0), {u1, v0}, {u1, v1}, {u0, v1}}) {
    const auto [x, y] = SmoothForward(p, u, v);
    xy.insert(xy.end(), {x, y});
  }
  return xy;
}

// The pose of these tests: one frame pixel a mouth pixel, mouth-frame pixel (u, v) on frame pixel
// (u + 169, v + 133), so that whole mouth-frame pixels are whole frame pixels.
constexpr SmoothPose kSquarePose = {180.5, 140.5, 0.0, 1.0};
// The cut: face region x <= 181 (u <= 12), through the middle of the mask (u 2 .. 21).
constexpr int kCutX = 181;

TEST(PoissonBlendPlugin, ClipsToTheFaceByDefault) {
  GstPtr<GstElement> el(gst_element_factory_make("poissonblend", nullptr));
  ASSERT_TRUE(el);
  gboolean clip = FALSE;
  gdouble inset = 0.0, chin = 0.0;
  g_object_get(el.get(), "clip-to-face", &clip, "face-inset", &inset, "chin-margin", &chin,
               nullptr);
  EXPECT_TRUE(clip);
  EXPECT_DOUBLE_EQ(inset, 0.06);
  EXPECT_DOUBLE_EQ(chin, 0.4);
}

class PoissonBlendFaceTest : public PoissonBlendSolveInTest {
 protected:
  // n frames of the smooth mouth at pose(i) with face outline(i) (none if empty).
  SolveRun RunFace(std::vector<std::pair<const char*, const char*>> props, int n,
                   const std::function<SmoothPose(int)>& pose,
                   const std::function<std::vector<double>(int)>& outline) {
    mouth_.reset();
    bg_.reset();
    Start(props, "video/x-raw, format=RGBA, width=24, height=16, framerate=25/1");
    SolveRun r;
    PushMouth(SmoothMouth(0));
    for (int i = 0; i < n; ++i) {
      const SmoothPose p = pose(i);
      GstBuffer* b = Bg(i * 20 * kMs);
      r.in.push_back(Bytes(b));
      AddMouthMeta(b, p.cx, p.cy, p.angle, p.k * kSmoothW / 1.4);
      const std::vector<double> xy = outline(i);
      if (!xy.empty()) SetFaceOutline(b, xy);
      PushBg(b);
      if (i == 0) PushMouth(SmoothMouth(1000 * kMs));
      GstPtr<GstBuffer> out = Pull();
      EXPECT_TRUE(out);
      if (!out) return r;
      r.out.push_back(Bytes(out.get()));
    }
    g_object_get(bg_->element, "solver-builds", &r.builds, nullptr);
    return r;
  }
};

TEST_F(PoissonBlendFaceTest, AFaceThatCutsTheMaskLeavesThePixelsOutsideItUnchanged) {
  auto pose = [](int) { return kSquarePose; };
  // x 150 .. 181, y 120 .. 170: the mask's right half lies outside.
  auto cut = [](int) { return std::vector<double>{150, 120, kCutX, 120, kCutX, 170, 150, 170}; };
  const std::vector<std::pair<const char*, const char*>> exact = {{"face-inset", "0"},
                                                                  {"chin-margin", "0"}};
  for (const char* solve_in : {"patch", "frame"}) {
    SCOPED_TRACE(solve_in);
    std::vector<std::pair<const char*, const char*>> props = exact;
    props.emplace_back("solve-in", solve_in);
    const SolveRun clipped = RunFace(props, 3, pose, cut);
    props.emplace_back("clip-to-face", "false");
    const SolveRun whole = RunFace(props, 3, pose, cut);
    ASSERT_EQ(clipped.out.size(), 3u);
    ASSERT_EQ(whole.out.size(), 3u);
    for (int i = 0; i < 3; ++i) {
      const Changed c = Diff(clipped.in[i], clipped.out[i]);
      const Changed w = Diff(whole.in[i], whole.out[i]);
      // Outside the face, the background bit for bit; inside it, the mouth.
      EXPECT_GT(c.count, 60) << "frame " << i;
      EXPECT_LE(c.x1, kCutX) << "frame " << i;
      // Without the clip the mask's right half changes too.
      int outside = 0;
      for (auto [x, y] : w.pixels) outside += x > kCutX;
      EXPECT_GT(outside, 60) << "frame " << i;
      EXPECT_GT(w.count, c.count + 60) << "frame " << i;
    }
    // One face, one clipped mask.
    EXPECT_EQ(clipped.builds, 1u);
  }
  // face-inset moves the side in: fewer pixels change. chin-margin moves the bottom out: a face
  // whose chin (a vertex below the outline's centroid) cuts the mask lets more of it through.
  auto count = [&](std::vector<std::pair<const char*, const char*>> props,
                   const std::function<std::vector<double>(int)>& outline) {
    const SolveRun r = RunFace(props, 1, pose, outline);
    EXPECT_EQ(r.out.size(), 1u);
    return r.out.empty() ? 0 : Diff(r.in[0], r.out[0]).count;
  };
  const int plain = count(exact, cut);
  EXPECT_LT(count({{"face-inset", "0.3"}, {"chin-margin", "0"}}, cut), plain - 20);
  auto chin = [](int) {
    return std::vector<double>{140, 100, 220, 100, 220, 140, 180, 140, 140, 140};
  };
  const int high = count(exact, chin);
  EXPECT_GT(high, 0);
  EXPECT_GT(count({{"face-inset", "0"}, {"chin-margin", "0.25"}}, chin), high + 20);
}

TEST_F(PoissonBlendFaceTest, AFaceCoveringTheMaskBuildsOneSolverAndChangesNothing) {
  // The moving, turning, scaling pose of the solve-in tests, under a face far larger than the mask.
  auto cover = [](int i) { return PatchRect(SmoothPoseOf(i), -20, -20, 44, 36); };
  const SolveRun face = RunFace({}, kSmoothFrames, SmoothPoseOf, cover);
  const SolveRun none =
      RunFace({}, kSmoothFrames, SmoothPoseOf, [](int) { return std::vector<double>(); });
  ASSERT_EQ(face.out.size(), static_cast<size_t>(kSmoothFrames));
  ASSERT_EQ(none.out.size(), static_cast<size_t>(kSmoothFrames));
  EXPECT_EQ(face.builds, 1u);
  for (int i = 0; i < kSmoothFrames; ++i) EXPECT_TRUE(face.out[i] == none.out[i]) << "frame " << i;
}

TEST_F(PoissonBlendFaceTest, ACuttingFaceBuildsASolverForEachDistinctCut) {
  const std::vector<std::pair<const char*, const char*>> exact = {{"face-inset", "0"},
                                                                  {"chin-margin", "0"}};
  // A cut at u = 12 that moves with the head: its mask stays, one solver.
  const SolveRun moving = RunFace(exact, kSmoothFrames, SmoothPoseOf, [](int i) {
    return PatchRect(SmoothPoseOf(i), -20, -20, 12, 36);
  });
  ASSERT_EQ(moving.out.size(), static_cast<size_t>(kSmoothFrames));
  EXPECT_EQ(moving.builds, 1u);
  // Cuts at u = 12 and u = 8 in turn: two masks, each solver built once and reused.
  const SolveRun turns = RunFace(exact, kSmoothFrames, SmoothPoseOf, [](int i) {
    return PatchRect(SmoothPoseOf(i), -20, -20, i % 2 ? 8 : 12, 36);
  });
  ASSERT_EQ(turns.out.size(), static_cast<size_t>(kSmoothFrames));
  EXPECT_EQ(turns.builds, 2u);
  for (int i = 0; i < kSmoothFrames; ++i) {
    // The same cut, the same solver, the same output.
    if (i % 2 == 0) {
      EXPECT_TRUE(turns.out[i] == moving.out[i]) << "frame " << i;
    }
    // Nothing right of the cut changes: every changed pixel maps back to its left.
    const Changed c = Diff(turns.in[i], turns.out[i]);
    ASSERT_GT(c.count, 0) << "frame " << i;
    const SmoothPose p = SmoothPoseOf(i);
    for (auto [x, y] : c.pixels) {
      const auto [u, v] = SmoothBack(p, x, y);
      (void)v;
      EXPECT_LE(u, (i % 2 ? 8 : 12) + 1e-6) << "frame " << i << " pixel " << x << "," << y;
    }
  }
}

// Backgrounds of one grey level each, Fill(i), with a `mouth` meta at x = MetaX(i).
uint8_t Fill(int i) { return static_cast<uint8_t>(40 + 20 * i); }
double MetaX(int i) { return 60.0 + 40.0 * i; }
GstBuffer* FlatBg(int i, GstClockTime pts) {
  const GstVideoInfo info = Info(kBgW, kBgH);
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&info), nullptr);
  gst_buffer_memset(buf, 0, Fill(i), GST_VIDEO_INFO_SIZE(&info));
  GST_BUFFER_PTS(buf) = pts;
  GST_BUFFER_DURATION(buf) = 20 * kMs;
  AddMouthMeta(buf, MetaX(i), 120, 0.0, ScaleFor(1.0));
  return buf;
}

// Checks that output `out` (number i) is background frame `e` with the mouth placed by e's meta.
void ExpectBackground(GstBuffer* out, size_t i, int e) {
  const std::vector<uint8_t> bytes = Bytes(out);
  EXPECT_EQ(bytes[0], Fill(e)) << "output " << i << " is not background frame " << e;
  const Changed c = Diff(Bytes(GstPtr<GstBuffer>(FlatBg(e, 0)).get()), bytes);
  EXPECT_GT(c.count, 0) << "output " << i;
  EXPECT_NEAR(c.cx, MetaX(e), 1.0) << "output " << i;
  gpointer iter = nullptr;
  GstMeta* meta =
      gst_buffer_iterate_meta_filtered(out, &iter, GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE);
  ASSERT_TRUE(meta) << "output " << i;
  GstStructure* s = gst_video_region_of_interest_meta_get_param(
      reinterpret_cast<GstVideoRegionOfInterestMeta*>(meta), "chmm/mouth");
  ASSERT_TRUE(s) << "output " << i;
  double x = 0.0;
  ASSERT_TRUE(gst_structure_get_double(s, "centre-x", &x));
  EXPECT_EQ(x, MetaX(e)) << "output " << i;
}

// end-with=mouth over 4 background frames (0 .. 60 ms at 50/1) and 5 mouth frames (to 200 ms):
// the output is 10 frames, 20 ms apart, and then EOS.
struct TailRun {
  std::vector<GstPtr<GstBuffer>> out;
  bool eos = false;
  int bg_pushed = 0, mouth_pushed = 0;  // buffers the element took
};

class PoissonBlendTailTest : public PoissonBlendTest {
 protected:
  // Every background frame goes in; every mouth frame too unless the background ends the output.
  TailRun Run(int n_bg, int n_mouth, bool mouth_ends = true) {
    TailRun r;
    std::thread mouth = Feed(
        mouth_.get(), n_mouth, [](int i) { return Mouth(i * 40 * kMs); }, &r.mouth_pushed);
    std::thread bg = Feed(
        bg_.get(), n_bg, [](int i) { return FlatBg(i, i * 20 * kMs); }, &r.bg_pushed);
    r.eos = PullUntilEos(&r.out);
    mouth.join();
    bg.join();
    EXPECT_EQ(r.bg_pushed, n_bg);
    if (mouth_ends) {
      EXPECT_EQ(r.mouth_pushed, n_mouth);
    }
    return r;
  }
  void ExpectSequence(const TailRun& r, const std::vector<int>& sequence) {
    EXPECT_TRUE(r.eos);
    ASSERT_EQ(r.out.size(), sequence.size());
    for (size_t i = 0; i < r.out.size(); ++i) {
      EXPECT_EQ(GST_BUFFER_PTS(r.out[i].get()), i * 20 * kMs) << "output " << i;
      EXPECT_EQ(GST_BUFFER_DURATION(r.out[i].get()), 20 * kMs) << "output " << i;
      ExpectBackground(r.out[i].get(), i, sequence[i]);
    }
  }
};

TEST_F(PoissonBlendTailTest, EndingWithTheMouthCutsALongerBackground) {
  Start({{"end-with", "mouth"}, {"placement", "fixed"}, {"x", "100"}, {"y", "80"}});
  TailRun r;
  int bg_pushed = 0, mouth_pushed = 0;
  std::thread mouth = Feed(
      mouth_.get(), 5, [](int i) { return Mouth(i * 40 * kMs, i); }, &mouth_pushed);
  std::thread bg = Feed(
      bg_.get(), 20, [](int i) { return Bg(i * 20 * kMs); }, &bg_pushed);
  r.eos = PullUntilEos(&r.out);
  mouth.join();
  bg.join();
  EXPECT_TRUE(r.eos);
  // The last mouth frame ends at 200 ms: the background frames before it, then EOS; the frames
  // from 200 ms on are refused (the push returns EOS).
  ASSERT_EQ(r.out.size(), 10u);
  for (size_t i = 0; i < r.out.size(); ++i) {
    EXPECT_EQ(GST_BUFFER_PTS(r.out[i].get()), i * 20 * kMs);
  }
  EXPECT_NE(Bytes(r.out[9].get()), Bytes(GstPtr<GstBuffer>(Bg(180 * kMs)).get()));  // mouth held
  EXPECT_EQ(mouth_pushed, 5);
  EXPECT_LT(bg_pushed, 20);
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PoissonBlendTailTest, AShorterBackgroundRepeatsItsLastFrame) {
  // Nothing is kept for a loop: loop-max-bytes=0 is no reason to warn.
  Start({{"end-with", "mouth"}, {"loop-max-bytes", "0"}});
  ExpectSequence(Run(4, 5), {0, 1, 2, 3, 3, 3, 3, 3, 3, 3});
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PoissonBlendTailTest, AShorterBackgroundLoops) {
  Start({{"end-with", "mouth"}, {"background-loop", "loop"}});
  ExpectSequence(Run(4, 5), {0, 1, 2, 3, 0, 1, 2, 3, 0, 1});
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PoissonBlendTailTest, AShorterBackgroundPingPongs) {
  Start({{"end-with", "mouth"}, {"background-loop", "ping-pong"}});
  ExpectSequence(Run(4, 5), {0, 1, 2, 3, 2, 1, 0, 1, 2, 3});
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PoissonBlendTailTest, AOneFrameBackgroundPingPongsOnThatFrame) {
  Start({{"end-with", "mouth"}, {"background-loop", "ping-pong"}});
  ExpectSequence(Run(1, 2), {0, 0, 0, 0});
}

TEST_F(PoissonBlendTailTest, EndingWithTheBackgroundIgnoresTheLoop) {
  Start({{"background-loop", "loop"}});
  ExpectSequence(Run(4, 5, false), {0, 1, 2, 3});
}

// Room for two frames: the loop replays those, with one warning.
std::string TwoFrames() {
  const GstVideoInfo info = Info(kBgW, kBgH);
  return std::to_string(2 * GST_VIDEO_INFO_SIZE(&info) + 1);
}

TEST_F(PoissonBlendTailTest, LoopMaxBytesLimitsTheLoopToTheFirstFrames) {
  const std::string max_bytes = TwoFrames();
  Start(
      {{"end-with", "mouth"}, {"background-loop", "loop"}, {"loop-max-bytes", max_bytes.c_str()}});
  ExpectSequence(Run(4, 5), {0, 1, 2, 3, 0, 1, 0, 1, 0, 1});
  const std::vector<std::string> warnings = Warnings();
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("first 2 background frames"), std::string::npos) << warnings[0];
  EXPECT_NE(warnings[0].find("loop-max-bytes"), std::string::npos) << warnings[0];
}

TEST_F(PoissonBlendTailTest, LoopMaxBytesLimitsThePingPongToTheFirstFrames) {
  const std::string max_bytes = TwoFrames();
  Start({{"end-with", "mouth"},
         {"background-loop", "ping-pong"},
         {"loop-max-bytes", max_bytes.c_str()}});
  // From frame 3 back to the last one kept, 1, then back and forth over 0 and 1.
  ExpectSequence(Run(4, 5), {0, 1, 2, 3, 1, 0, 1, 0, 1, 0});
  EXPECT_EQ(Warnings().size(), 1u);
}

TEST_F(PoissonBlendTailTest, AFlushClearsTheKeptBackground) {
  Start({{"end-with", "mouth"}, {"background-loop", "loop"}});
  // Four frames go through (and are kept) while the mouth's second frame, at 1 s, waits.
  int mouth_pushed = 0;
  std::thread mouth = Feed(
      mouth_.get(), 2, [](int i) { return Mouth(i * 1000 * kMs); }, &mouth_pushed, false);
  for (int i = 0; i < 4; ++i) PushBg(FlatBg(i, i * 20 * kMs));
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(Pull()) << i;
  mouth.join();
  ASSERT_EQ(mouth_pushed, 2);

  // A flushing seek on both inputs, then a new start: backgrounds 4 and 5 under 5 mouth frames.
  const guint32 seqnum = gst_util_seqnum_next();
  for (GstHarness* h : {bg_.get(), mouth_.get()}) {
    GstEvent* e = gst_event_new_flush_start();
    gst_event_set_seqnum(e, seqnum);
    ASSERT_TRUE(gst_harness_push_event(h, e));
  }
  for (GstHarness* h : {bg_.get(), mouth_.get()}) {
    GstEvent* e = gst_event_new_flush_stop(TRUE);
    gst_event_set_seqnum(e, seqnum);
    ASSERT_TRUE(gst_harness_push_event(h, e));
    GstSegment segment;
    gst_segment_init(&segment, GST_FORMAT_TIME);
    ASSERT_TRUE(gst_harness_push_event(h, gst_event_new_segment(&segment)));
  }
  int bg_pushed = 0;
  mouth = Feed(
      mouth_.get(), 5, [](int i) { return Mouth(i * 40 * kMs); }, &mouth_pushed);
  std::thread bg = Feed(
      bg_.get(), 2, [](int i) { return FlatBg(4 + i, i * 20 * kMs); }, &bg_pushed);
  TailRun r;
  r.eos = PullUntilEos(&r.out);
  mouth.join();
  bg.join();
  ExpectSequence(r, {4, 5, 4, 5, 4, 5, 4, 5, 4, 5});
}

TEST_F(PoissonBlendTailTest, AnEmptyMouthStreamGivesNoFrames) {
  Start({{"end-with", "mouth"}});
  ASSERT_TRUE(gst_harness_push_event(mouth_.get(), gst_event_new_eos()));
  PushBg(FlatBg(0, 0));
  std::vector<GstPtr<GstBuffer>> out;
  EXPECT_TRUE(PullUntilEos(&out));
  EXPECT_EQ(out.size(), 0u);
}

TEST_F(PoissonBlendTailTest, ABackgroundWithoutFramesIsAnError) {
  Start({{"end-with", "mouth"}});
  int mouth_pushed = 0;
  std::thread mouth = Feed(
      mouth_.get(), 2, [](int i) { return Mouth(i * 40 * kMs); }, &mouth_pushed);
  ASSERT_TRUE(gst_harness_push_event(bg_.get(), gst_event_new_eos()));
  GstPtr<GstMessage> msg(gst_bus_timed_pop_filtered(bus(), 30 * GST_SECOND, GST_MESSAGE_ERROR));
  mouth.join();
  ASSERT_TRUE(msg);
  GError* error = nullptr;
  gst_message_parse_error(msg.get(), &error, nullptr);
  const std::string text = error ? error->message : "";
  g_clear_error(&error);
  EXPECT_NE(text.find("background ended before its first frame"), std::string::npos) << text;
  EXPECT_EQ(text.find('\n'), std::string::npos) << text;
}

}  // namespace
