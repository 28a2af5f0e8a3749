// pcamouth through GstHarness, on a small synthetic bundle (15 x 10 mouths: an RGB row of 45 bytes,
// padded to 48): negotiation, the wrong-dimension message, one frame per video frame at either
// input rate, timestamps passed through from the input, strides and the video meta, the output
// against the library's own expansion (plain, smoothed, refined), reproducible noise, the smoothing
// delay and the drain at EOS, GAP, DISCONT, flushes, latency and every error path.
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "chmm/appearance.h"
#include "chmm/av_model.h"
#include "chmm/bundle.h"
#include "chmm/jaw.h"
#include "chmm/mouth_renderer.h"
#include "gstchmmmeta.h"
#include "gsttest.h"
#include "testutil.h"

namespace {

using chmm::test::GstPtr;

constexpr int kW = 15, kH = 10;  // a row of 45 bytes: GstVideoInfo pads it to 48
constexpr int kStride = 48;
constexpr int kCoeffs = 3;
constexpr int kDim = 3 * kCoeffs;  // the visual parameters: 3 channels x 3 coefficients
constexpr int kCropSize = kW * kH * 3;
constexpr GstClockTime kVideoFrame = 40 * GST_MSECOND;

// --- The synthetic bundle -----------------------------------------------------------------------

// Crops of a few smooth patterns with random amplitudes plus Gaussian pixel noise (so the sensor
// noise estimate is not zero), tightly packed.
std::vector<uint8_t> Crops(int n, uint32_t seed, int width = kW) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<uint8_t> out(static_cast<size_t>(n) * width * kH * 3);
  for (int i = 0; i < n; ++i) {
    double a[5];
    for (double& v : a) v = 30.0 * z(rng);
    for (int y = 0; y < kH; ++y) {
      for (int x = 0; x < width; ++x) {
        for (int c = 0; c < 3; ++c) {
          const double s = 128.0 + a[0] * std::sin(0.4 * x + c) + a[1] * std::cos(0.5 * y) +
                           a[2] * std::sin(0.3 * (x + y)) + a[3] * std::cos(0.7 * x - 0.2 * y) +
                           a[4] * (x > width / 2 ? 0.5 : -0.5) + 3.0 * z(rng);
          out[(static_cast<size_t>(i) * kH * width + y * width + x) * 3 + c] =
              static_cast<uint8_t>(std::clamp(std::lround(s), 0L, 255L));
        }
      }
    }
  }
  return out;
}

constexpr int kTrainCrops = 60;

chmm::AppearanceModel TrainModel(const std::vector<uint8_t>& crops, int num_coeffs,
                                 int width = kW) {
  chmm::AppearanceTrainer trainer(width, kH);
  const int64_t n = static_cast<int64_t>(crops.size()) / trainer.CropSize();
  for (int64_t i = 0; i < n; ++i) trainer.AcceptCrop(crops.data() + i * trainer.CropSize());
  chmm::AppearanceTrainerOptions opts;
  opts.num_coeffs = num_coeffs;
  return trainer.Train(opts);
}

enum class Typical { kNone, kSelected, kGarbage, kOtherDimension };

// A bundle with the appearance model pcamouth reads, and the recognition model and dictionary
// every bundle must have.
chmm::Bundle MakeBundle(Typical typical, int width = kW) {
  const std::vector<uint8_t> crops = Crops(kTrainCrops, 1, width);
  chmm::Bundle b;
  b.appearance = TrainModel(crops, kCoeffs, width);
  b.attribution = "test attribution";
  b.appearance.set_attribution(b.attribution);
  b.recognition =
      chmm::AvModel::Create("recognition", chmm::Structure::kHmm, chmm::UnitSet::kPhoneme, 3, 39,
                            kDim, chmm::Feature::kAudio);
  b.dictionary = "bin B IH N\n";
  switch (typical) {
    case Typical::kNone:
      break;
    case Typical::kSelected:
      b.typical_mouths =
          chmm::TypicalMouths::Select(b.appearance, crops.data(), kTrainCrops, 12, 20).Serialize();
      break;
    case Typical::kGarbage:
      b.typical_mouths = "not typical mouths at all";
      break;
    case Typical::kOtherDimension: {
      const chmm::AppearanceModel other = TrainModel(crops, kCoeffs + 1, width);
      b.typical_mouths =
          chmm::TypicalMouths::Select(other, crops.data(), kTrainCrops, 12, 20).Serialize();
      break;
    }
  }
  return b;
}

std::string WriteBundle(const std::string& name, Typical typical, int width = kW) {
  const std::string dir = chmm::test::TempDir() + "/" + name;
  chmm::SaveBundle(MakeBundle(typical, width), dir);
  return dir;
}

// The bundle with typical mouths, and one without, written once per test process.
const std::string& BundleDir() {
  static const std::string dir = WriteBundle("typical.bundle", Typical::kSelected);
  return dir;
}
const std::string& PlainBundleDir() {
  static const std::string dir = WriteBundle("plain.bundle", Typical::kNone);
  return dir;
}

// What the element loads, loaded the same way, to compute the expected frames.
struct Models {
  chmm::AppearanceModel appearance;
  chmm::TypicalMouths typical;
};

const Models& TestModels() {
  static const Models m = [] {
    chmm::Bundle b = chmm::LoadBundle(BundleDir());
    Models r;
    r.appearance = std::move(b.appearance);
    r.typical = chmm::TypicalMouths::Parse(b.typical_mouths, "typical-mouths.bin");
    return r;
  }();
  return m;
}

// --- Input --------------------------------------------------------------------------------------

using Frame = std::vector<float>;

// Visual parameters of n unseen mouths: the model's projections of other crops of the same kind.
std::vector<Frame> Frames(int n, uint32_t seed = 5) {
  const std::vector<uint8_t> crops = Crops(n, seed);
  std::vector<Frame> out;
  for (int i = 0; i < n; ++i) {
    const Eigen::VectorXf f = TestModels().appearance.Project(crops.data() + i * kCropSize);
    out.emplace_back(f.data(), f.data() + f.size());
  }
  return out;
}

std::string VisualCaps(int rate = 25, int dim = kDim) {
  // chmmconvert's caps, with its `system` field.
  return "application/x-chmm-visual, format=(string)F32LE, dimension=(int)" + std::to_string(dim) +
         ", framerate=(fraction)" + std::to_string(rate) + "/1, system=(string)ph-vi-chmm";
}

GstBuffer* MakeBuffer(const float* x, size_t values) {
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, values * sizeof(float), nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  for (size_t i = 0; i < values; i++) GST_WRITE_FLOAT_LE(map.data + 4 * i, x[i]);
  gst_buffer_unmap(buf, &map);
  return buf;
}

// Frame i is pushed at pts[i], one buffer a frame; the first one with DISCONT if asked.
void Push(GstHarness* h, const std::vector<Frame>& frames, const std::vector<GstClockTime>& pts,
          bool discont = false) {
  ASSERT_EQ(frames.size(), pts.size());
  for (size_t i = 0; i < frames.size(); i++) {
    GstBuffer* buf = MakeBuffer(frames[i].data(), frames[i].size());
    GST_BUFFER_PTS(buf) = pts[i];
    if (discont && i == 0) GST_BUFFER_FLAG_SET(buf, GST_BUFFER_FLAG_DISCONT);
    ASSERT_EQ(gst_harness_push(h, buf), GST_FLOW_OK) << "at frame " << i;
  }
}

// n times from `base` at `rate` frames a second.
std::vector<GstClockTime> Times(size_t n, GstClockTime base, int rate = 25) {
  std::vector<GstClockTime> t;
  for (size_t i = 0; i < n; i++) t.push_back(base + i * (GST_SECOND / rate));
  return t;
}

bool PushEvent(GstHarness* h, GstEvent* event) { return gst_harness_push_event(h, event) != 0; }

void PushSegment(GstHarness* h, GstClockTime start) {
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  segment.start = start;
  segment.time = start;
  ASSERT_TRUE(PushEvent(h, gst_event_new_segment(&segment)));
}

// --- Output -------------------------------------------------------------------------------------

struct OutFrame {
  GstClockTime pts, duration;
  guint64 offset, offset_end;
  bool discont;
  gsize size = 0;  // bytes in the buffer
  bool has_video_meta = false;
  GstVideoFormat format = GST_VIDEO_FORMAT_UNKNOWN;
  guint width = 0, height = 0;
  gint stride = 0;
  bool padding_zero = true;  // the bytes between a row's end and the stride
  std::vector<uint8_t> rgb;  // tightly packed, as the library's crops (RGBA for the jaw patch)
  bool has_mouth_roi = false;  // a "mouth" GstVideoRegionOfInterestMeta
  guint roi_x = 0, roi_y = 0, roi_w = 0, roi_h = 0;
};

std::vector<OutFrame> PullAll(GstHarness* h) {
  std::vector<OutFrame> out;
  while (GstBuffer* raw = gst_harness_try_pull(h)) {
    GstPtr<GstBuffer> buf(raw);
    OutFrame f;
    f.pts = GST_BUFFER_PTS(raw);
    f.duration = GST_BUFFER_DURATION(raw);
    f.offset = GST_BUFFER_OFFSET(raw);
    f.offset_end = GST_BUFFER_OFFSET_END(raw);
    f.discont = GST_BUFFER_IS_DISCONT(raw);
    const GstVideoMeta* vm = gst_buffer_get_video_meta(raw);
    f.has_video_meta = vm != nullptr;
    if (GstVideoRegionOfInterestMeta* roi =
            gst_buffer_get_video_region_of_interest_meta_id(raw, 0)) {
      f.has_mouth_roi = roi->roi_type == g_quark_from_string("mouth");
      f.roi_x = roi->x;
      f.roi_y = roi->y;
      f.roi_w = roi->w;
      f.roi_h = roi->h;
    }
    GstMapInfo map;
    EXPECT_TRUE(gst_buffer_map(raw, &map, GST_MAP_READ));
    f.size = map.size;
    if (vm) {
      f.format = vm->format;
      f.width = vm->width;
      f.height = vm->height;
      f.stride = vm->stride[0];
      const size_t row = static_cast<size_t>(vm->width) * (vm->format == GST_VIDEO_FORMAT_RGBA ? 4 : 3);
      EXPECT_LE(vm->offset[0] + (vm->height - 1) * static_cast<size_t>(vm->stride[0]) + row,
                map.size);
      for (guint y = 0; y < vm->height; y++) {
        const guint8* line = map.data + vm->offset[0] + y * static_cast<size_t>(vm->stride[0]);
        f.rgb.insert(f.rgb.end(), line, line + row);
        for (size_t p = row; p < static_cast<size_t>(vm->stride[0]); p++) {
          f.padding_zero &= line[p] == 0;
        }
      }
    }
    gst_buffer_unmap(raw, &map);
    out.push_back(std::move(f));
  }
  return out;
}

// Expand's uint8 crop for parameters `f`, with the detail of the nearest typical mouth if asked.
std::vector<uint8_t> Expand(const Frame& f, bool refine = false) {
  const Models& m = TestModels();
  const Eigen::VectorXf v = Eigen::Map<const Eigen::VectorXf>(f.data(), kDim);
  std::vector<uint8_t> rgb(kCropSize);
  if (refine) {
    const chmm::ChannelCoeffs detail = m.typical.DetailFor(m.typical.Nearest(v), m.appearance);
    m.appearance.Expand(v, &detail, rgb.data());
  } else {
    m.appearance.Expand(v, nullptr, rgb.data());
  }
  return rgb;
}

int MaxDiff(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
  EXPECT_EQ(a.size(), b.size());
  int d = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); i++) d = std::max(d, std::abs(a[i] - b[i]));
  return d;
}

class PcaMouthTest : public chmm::test::GstTest {
 protected:
  static void SetUpTestSuite() {
    BundleDir();
    PlainBundleDir();
  }

  // The element with a bundle and smooth, refine and noise as given, on the fixture's bus.
  GstPtr<GstElement> Element(bool smooth = true, bool refine = true, bool noise = true,
                             const std::string& bundle = BundleDir()) {
    GstPtr<GstElement> el(gst_element_factory_make("pcamouth", nullptr));
    EXPECT_TRUE(el);
    if (el) {
      g_object_set(el.get(), "bundle", bundle.c_str(), "smooth", smooth, "refine", refine, "noise",
                   noise, nullptr);
      WatchBus(el.get());
    }
    return el;
  }

  // The element started in a harness whose upstream gives `caps` and whose downstream accepts
  // `sink_caps` (nullptr: anything).
  GstPtr<GstHarness> Harness(GstElement* el, const std::string& caps = VisualCaps(),
                             const char* sink_caps = nullptr) {
    GstPtr<GstHarness> h(gst_harness_new_with_element(el, "sink", "src"));
    if (sink_caps) gst_harness_set_sink_caps_str(h.get(), sink_caps);
    gst_harness_set_src_caps_str(h.get(), caps.c_str());
    return h;
  }

  // The frames out of a fresh element with these settings, for `frames` at 25/1 then EOS.
  std::vector<OutFrame> Render(const std::vector<Frame>& frames, bool smooth, bool refine,
                               bool noise, guint seed = 1) {
    GstPtr<GstElement> el = Element(smooth, refine, noise);
    g_object_set(el.get(), "seed", seed, nullptr);
    GstPtr<GstHarness> h = Harness(el.get());
    Push(h.get(), frames, Times(frames.size(), 0));
    EXPECT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
    return PullAll(h.get());
  }

  // The first error: its domain and code and text; source_ gets its element's name.
  bool PopErrorCode(GQuark* domain, gint* code, std::string* text) {
    GstPtr<GstMessage> msg(gst_bus_pop_filtered(bus(), GST_MESSAGE_ERROR));
    if (!msg) return false;
    GError* error = nullptr;
    gst_message_parse_error(msg.get(), &error, nullptr);
    *domain = error->domain;
    *code = error->code;
    *text = error->message;
    source_ = GST_MESSAGE_SRC_NAME(msg.get());
    g_clear_error(&error);
    return true;
  }

  // The texts of the WARNING messages on the bus.
  std::vector<std::string> Warnings() {
    std::vector<std::string> out;
    while (GstMessage* raw = gst_bus_pop_filtered(bus(), GST_MESSAGE_WARNING)) {
      GstPtr<GstMessage> msg(raw);
      GError* error = nullptr;
      gst_message_parse_warning(raw, &error, nullptr);
      out.push_back(error->message);
      g_clear_error(&error);
    }
    return out;
  }

  std::string source_;
};

// --- Plugin and properties ----------------------------------------------------------------------

TEST(PcaMouthPlugin, ComesFromTheBuildDirWithItsDefaults) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("pcamouth"));
  ASSERT_TRUE(factory);
  chmm::test::ExpectFromBuildPlugin(factory.get(), CHMM_PLUGIN_BUILD_DIR);

  GstPtr<GstElement> el(gst_element_factory_create(factory.get(), nullptr));
  ASSERT_TRUE(el);
  gchar* bundle = nullptr;
  gboolean smooth = FALSE, refine = FALSE, noise = FALSE;
  guint seed = 0;
  g_object_get(el.get(), "bundle", &bundle, "smooth", &smooth, "refine", &refine, "noise", &noise,
               "seed", &seed, nullptr);
  EXPECT_EQ(bundle, nullptr);
  EXPECT_TRUE(smooth);
  EXPECT_TRUE(refine);
  EXPECT_TRUE(noise);
  EXPECT_EQ(seed, 1u);
  g_free(bundle);

  guint n = 0;
  GParamSpec** specs = g_object_class_list_properties(G_OBJECT_GET_CLASS(el.get()), &n);
  int ours = 0;
  for (guint i = 0; i < n; i++) {
    if (specs[i]->owner_type != G_OBJECT_TYPE(el.get())) continue;
    ours++;
    EXPECT_TRUE(specs[i]->flags & GST_PARAM_MUTABLE_READY) << specs[i]->name;
    EXPECT_TRUE((specs[i]->flags & G_PARAM_STATIC_STRINGS) == G_PARAM_STATIC_STRINGS)
        << specs[i]->name;
  }
  g_free(specs);
  EXPECT_EQ(ours, 6);
  gboolean jaw = FALSE;
  g_object_get(el.get(), "jaw", &jaw, nullptr);
  EXPECT_TRUE(jaw);
}

// --- Negotiation --------------------------------------------------------------------------------

class PcaMouthRate : public PcaMouthTest, public ::testing::WithParamInterface<int> {};

TEST_P(PcaMouthRate, OutputIsVideoOfTheModelsSizeAt25) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(GetParam()));

  GstPtr<GstCaps> caps(gst_pad_get_current_caps(h->sinkpad));
  ASSERT_TRUE(caps);
  ASSERT_TRUE(gst_caps_is_fixed(caps.get()));
  const GstStructure* s = gst_caps_get_structure(caps.get(), 0);
  EXPECT_TRUE(gst_structure_has_name(s, "video/x-raw"));
  EXPECT_STREQ(gst_structure_get_string(s, "format"), "RGB");
  gint width = 0, height = 0, n = 0, d = 0;
  EXPECT_TRUE(gst_structure_get_int(s, "width", &width));
  EXPECT_TRUE(gst_structure_get_int(s, "height", &height));
  EXPECT_EQ(width, kW);
  EXPECT_EQ(height, kH);
  EXPECT_TRUE(gst_structure_get_fraction(s, "framerate", &n, &d));
  EXPECT_EQ(n, 25);
  EXPECT_EQ(d, 1);
  EXPECT_TRUE(gst_structure_get_fraction(s, "pixel-aspect-ratio", &n, &d));
  EXPECT_EQ(n, 1);
  EXPECT_EQ(d, 1);
  GstVideoInfo info;
  ASSERT_TRUE(gst_video_info_from_caps(&info, caps.get()));
  EXPECT_EQ(GST_VIDEO_INFO_PLANE_STRIDE(&info, 0), kStride);
}

INSTANTIATE_TEST_SUITE_P(Rates, PcaMouthRate, ::testing::Values(25, 100),
                         [](const auto& info) { return "At" + std::to_string(info.param); });

TEST_F(PcaMouthTest, CapsQueriesOfferTheBundlesSizes) {
  GstPtr<GstElement> el = Element();
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  GstPtr<GstPad> sink(gst_element_get_static_pad(el.get(), "sink"));
  GstPtr<GstCaps> caps(gst_pad_query_caps(sink.get(), nullptr));
  for (int rate : {25, 100}) {
    GstPtr<GstCaps> want(gst_caps_from_string(VisualCaps(rate).c_str()));
    EXPECT_TRUE(gst_caps_can_intersect(caps.get(), want.get())) << rate;
  }
  GstPtr<GstCaps> other(gst_caps_from_string(VisualCaps(25, 90).c_str()));
  EXPECT_FALSE(gst_caps_can_intersect(caps.get(), other.get()));
  GstPtr<GstCaps> rate30(
      gst_caps_from_string("application/x-chmm-visual, format=(string)F32LE, dimension=(int)9, "
                           "framerate=(fraction)30/1"));
  EXPECT_FALSE(gst_caps_can_intersect(caps.get(), rate30.get()));

  GstPtr<GstPad> src(gst_element_get_static_pad(el.get(), "src"));
  GstPtr<GstCaps> out(gst_pad_query_caps(src.get(), nullptr));
  ASSERT_TRUE(gst_caps_is_fixed(out.get()));
  GstPtr<GstCaps> video(gst_caps_from_string(
      "video/x-raw, format=(string)RGB, width=(int)15, height=(int)10, framerate=(fraction)25/1, "
      "pixel-aspect-ratio=(fraction)1/1"));
  EXPECT_TRUE(gst_caps_is_equal(out.get(), video.get()));
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

TEST_F(PcaMouthTest, WrongDimensionIsRefusedNamingBoth) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(100, 90));
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_STREAM_ERROR);
  EXPECT_EQ(code, GST_STREAM_ERROR_FORMAT);
  EXPECT_EQ(text,
            "pcamouth needs 9-value F32LE visual parameters at 25/1 or 100/1 (the bundle's "
            "appearance model), got 90-value F32LE frames at 100/1");
  EXPECT_EQ(text.find('\n'), std::string::npos);

  // And data after them is not processed.
  std::vector<float> f(90, 0.0f);
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(f.data(), f.size())), GST_FLOW_NOT_NEGOTIATED);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u);
}

TEST_F(PcaMouthTest, DownstreamRefusingTheMouthSizeIsAnError) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(), "video/x-raw, width=(int)32");
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_CORE_ERROR);
  EXPECT_EQ(code, GST_CORE_ERROR_NEGOTIATION);
  EXPECT_EQ(text,
            "Downstream does not accept pcamouth's 15 x 10 RGB video at 25/1 (the bundle's mouth "
            "size)");
  const std::vector<Frame> frames = Frames(1);
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(frames[0].data(), kDim)), GST_FLOW_NOT_NEGOTIATED);
  EXPECT_FALSE(PopErrorCode(&domain, &code, &text)) << "said once: " << text;
}

// --- Frames and timestamps ----------------------------------------------------------------------

// Every video frame is rendered from the input frame at its time: at 25/1 every frame, at 100/1
// frames 0, 4, 8, ... of the run. Each output frame has its input frame's PTS (not one computed
// from the rate: the input times here are uneven), 40 ms, its index as offset, DISCONT first.
TEST_P(PcaMouthRate, OneFramePerVideoFrameWithTheInputsTimestamps) {
  const int rate = GetParam();
  const int step = rate / 25;
  GstPtr<GstElement> el = Element(true, false, false);
  GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(rate));
  const size_t n = 4 * 9 + 2;  // not a multiple of 4: the last video frame is a partial one
  const std::vector<Frame> frames = Frames(static_cast<int>(n));
  const GstClockTime base = 12 * GST_SECOND + 345 * GST_MSECOND;
  std::vector<GstClockTime> pts = Times(n, base, rate);
  for (size_t i = 0; i < n; i++) pts[i] += (i % 3) * GST_MSECOND;

  Push(h.get(), frames, pts);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), (n + step - 1) / step);
  for (size_t j = 0; j < out.size(); j++) {
    SCOPED_TRACE("output frame " + std::to_string(j));
    EXPECT_EQ(out[j].pts, pts[j * step]);
    EXPECT_EQ(out[j].duration, kVideoFrame);
    EXPECT_EQ(out[j].offset, j);
    EXPECT_EQ(out[j].offset_end, j + 1);
    EXPECT_EQ(out[j].discont, j == 0);
  }
  // The frames rendered are the sampled ones: the first is the (smoothed) average of input frames
  // 0 and `step`.
  Frame first(kDim);
  for (int i = 0; i < kDim; i++) first[i] = (frames[0][i] + frames[step][i]) / 2;
  EXPECT_LE(MaxDiff(out[0].rgb, Expand(first)), 1);
}

TEST_F(PcaMouthTest, InputWithoutTimestampsIsPlacedFromTheSegmentStart) {
  GstPtr<GstElement> el = Element(false, false, false);
  GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(100));
  PushSegment(h.get(), 5 * GST_SECOND);
  const std::vector<Frame> frames = Frames(9);
  Push(h.get(), frames, std::vector<GstClockTime>(frames.size(), GST_CLOCK_TIME_NONE));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), 3u);
  for (size_t j = 0; j < out.size(); j++) EXPECT_EQ(out[j].pts, 5 * GST_SECOND + j * kVideoFrame);
}

TEST_F(PcaMouthTest, RowsArePaddedToTheVideoInfosStride) {
  GstPtr<GstElement> el = Element(false, false, false);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(3);
  Push(h.get(), frames, Times(3, 0));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), 3u);
  GstVideoInfo info;
  gst_video_info_set_format(&info, GST_VIDEO_FORMAT_RGB, kW, kH);
  for (const OutFrame& f : out) {
    ASSERT_TRUE(f.has_video_meta);
    EXPECT_EQ(f.format, GST_VIDEO_FORMAT_RGB);
    EXPECT_EQ(f.width, static_cast<guint>(kW));
    EXPECT_EQ(f.height, static_cast<guint>(kH));
    EXPECT_EQ(f.stride, kStride);
    EXPECT_EQ(f.size, GST_VIDEO_INFO_SIZE(&info));
    EXPECT_EQ(f.size, static_cast<gsize>(kStride * kH));
    EXPECT_TRUE(f.padding_zero);
  }
}

// With smooth, refine and noise off, each frame is AppearanceModel::Expand of its parameters, bit
// for bit, and goes out as soon as it comes in.
TEST_F(PcaMouthTest, WithEverythingOffTheOutputIsTheExpansion) {
  GstPtr<GstElement> el = Element(false, false, false);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(12);
  const std::vector<GstClockTime> pts = Times(frames.size(), GST_SECOND);
  for (size_t i = 0; i < frames.size(); i++) {
    Push(h.get(), {frames[i]}, {pts[i]});
    EXPECT_EQ(gst_harness_buffers_received(h.get()), i + 1) << "no delay";
  }
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size());
  int changed = 0;
  for (size_t i = 0; i < out.size(); i++) {
    EXPECT_EQ(out[i].rgb, Expand(frames[i])) << i;
    EXPECT_EQ(out[i].pts, pts[i]);
    if (i > 0) changed += out[i].rgb != out[i - 1].rgb;
  }
  EXPECT_GT(changed, 0) << "the test frames should differ";
}

// The 3-frame average: frame k from k-1, k, k+1; the first and last from the two they have.
TEST_F(PcaMouthTest, SmoothingAveragesThreeFrames) {
  const std::vector<Frame> frames = Frames(8);
  const std::vector<OutFrame> out = Render(frames, true, false, false);
  ASSERT_EQ(out.size(), frames.size());
  const int n = static_cast<int>(frames.size());
  for (int k = 0; k < n; k++) {
    const int lo = std::max(0, k - 1), hi = std::min(n - 1, k + 1);
    Frame avg(kDim, 0.0f);
    for (int t = lo; t <= hi; t++) {
      for (int i = 0; i < kDim; i++) avg[i] += frames[t][i];
    }
    for (float& v : avg) v /= static_cast<float>(hi - lo + 1);
    // Within one level: the sum's float rounding may differ from the library's by an ulp.
    EXPECT_LE(MaxDiff(out[k].rgb, Expand(avg)), 1) << k;
    EXPECT_GT(MaxDiff(out[k].rgb, Expand(frames[k])), 1) << "smoothed frame " << k;
  }
}

TEST_F(PcaMouthTest, SmoothingDelaysOneFrameAndEosDrainsTheLast) {
  GstPtr<GstElement> el = Element(true, true, true);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(5);
  const std::vector<GstClockTime> pts = Times(frames.size(), 3 * GST_SECOND);

  Push(h.get(), {frames[0]}, {pts[0]});
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u) << "frame 0 waits for frame 1";
  for (size_t i = 1; i < frames.size(); i++) {
    Push(h.get(), {frames[i]}, {pts[i]});
    EXPECT_EQ(gst_harness_buffers_received(h.get()), i);
  }
  std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size() - 1);
  for (size_t j = 0; j < out.size(); j++) EXPECT_EQ(out[j].pts, pts[j]);

  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  out = PullAll(h.get());
  ASSERT_EQ(out.size(), 1u) << "the held frame";
  EXPECT_EQ(out[0].pts, pts.back());
  EXPECT_EQ(out[0].offset, frames.size() - 1);
  // The EOS event itself follows the frame.
  bool eos = false;
  while (GstEvent* e = gst_harness_try_pull_event(h.get())) {
    eos |= GST_EVENT_TYPE(e) == GST_EVENT_EOS;
    gst_event_unref(e);
  }
  EXPECT_TRUE(eos);
}

// Refinement: the detail coefficients of the typical mouth nearest each frame's parameters.
TEST_F(PcaMouthTest, RefineAddsTheNearestTypicalMouthsDetail) {
  const std::vector<Frame> frames = Frames(10);
  const std::vector<OutFrame> out = Render(frames, false, true, false);
  ASSERT_EQ(out.size(), frames.size());
  int differ = 0;
  for (size_t i = 0; i < out.size(); i++) {
    EXPECT_EQ(out[i].rgb, Expand(frames[i], true)) << i;
    differ += out[i].rgb != Expand(frames[i]);
  }
  EXPECT_EQ(differ, static_cast<int>(frames.size())) << "refinement changes every frame";
}

// A bundle without typical mouths renders without refinement, and says so once.
TEST_F(PcaMouthTest, RefineWithoutTypicalMouthsWarnsOnce) {
  GstPtr<GstElement> el = Element(false, true, false, PlainBundleDir());
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_SUCCESS);
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_SUCCESS);
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_NULL), GST_STATE_CHANGE_SUCCESS);
  const std::vector<std::string> warnings = Warnings();
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0], "Bundle " + PlainBundleDir() +
                             " has no typical mouths (typical-mouths.bin): rendering without the "
                             "performance refinement");

  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(4);
  Push(h.get(), frames, Times(frames.size(), 0));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size());
  for (size_t i = 0; i < out.size(); i++) EXPECT_EQ(out[i].rgb, Expand(frames[i])) << i;

  // The harness started it from NULL: a new load, told once again.
  EXPECT_EQ(Warnings().size(), 1u);

  // With refine off there is nothing to say.
  GstPtr<GstElement> quiet = Element(false, false, false, PlainBundleDir());
  ASSERT_EQ(gst_element_set_state(quiet.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_SUCCESS);
  gst_element_set_state(quiet.get(), GST_STATE_NULL);
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PcaMouthTest, NoiseIsReproducibleForASeed) {
  const std::vector<Frame> frames = Frames(6);
  const std::vector<OutFrame> a = Render(frames, false, false, true, 7);
  const std::vector<OutFrame> b = Render(frames, false, false, true, 7);
  const std::vector<OutFrame> c = Render(frames, false, false, true, 8);
  ASSERT_EQ(a.size(), frames.size());
  ASSERT_EQ(b.size(), frames.size());
  ASSERT_EQ(c.size(), frames.size());
  const std::array<double, 3> sigmas = chmm::SensorNoiseSigma(TestModels().appearance, kCoeffs);
  const double sigma = *std::max_element(sigmas.begin(), sigmas.end());
  ASSERT_GT(sigma, 0.5);
  for (size_t i = 0; i < frames.size(); i++) {
    SCOPED_TRACE("frame " + std::to_string(i));
    EXPECT_EQ(a[i].rgb, b[i].rgb) << "same seed, same frames";
    EXPECT_NE(a[i].rgb, c[i].rgb) << "another seed, other noise";
    const std::vector<uint8_t> clean = Expand(frames[i]);
    EXPECT_NE(a[i].rgb, clean) << "noise was added";
    // Sensor noise of the model's estimate, not a different picture: a Gaussian's mean absolute
    // value is 0.8 sigma (less where 0..255 clamps it).
    double sum = 0;
    for (size_t p = 0; p < clean.size(); p++) sum += std::abs(a[i].rgb[p] - clean[p]);
    EXPECT_LT(sum / clean.size(), 1.2 * sigma);
  }
}

// --- Runs: GAP, DISCONT, flush ------------------------------------------------------------------

TEST_F(PcaMouthTest, GapAndDiscontEndTheRun) {
  GstPtr<GstElement> el = Element(true, false, false);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(4);
  const std::vector<GstClockTime> first = Times(frames.size(), 0);

  Push(h.get(), frames, first);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), frames.size() - 1);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_gap(first.back() + kVideoFrame, GST_SECOND)));
  std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size()) << "the GAP drains";
  EXPECT_EQ(out.back().pts, first.back());

  // A run after the gap, then one after a DISCONT buffer: each numbered from 0, DISCONT first.
  const std::vector<GstClockTime> second = Times(frames.size(), 5 * GST_SECOND);
  const std::vector<GstClockTime> third = Times(frames.size(), 9 * GST_SECOND);
  Push(h.get(), frames, second);
  Push(h.get(), frames, third, true);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  out = PullAll(h.get());
  ASSERT_EQ(out.size(), 2 * frames.size());
  for (size_t j = 0; j < out.size(); j++) {
    const size_t k = j % frames.size();
    EXPECT_EQ(out[j].pts, (j < frames.size() ? second : third)[k]) << j;
    EXPECT_EQ(out[j].offset, k) << j;
    EXPECT_EQ(out[j].discont, k == 0) << j;
  }
  // Smoothing does not cross the discontinuity: both runs render the same frames.
  for (size_t k = 0; k < frames.size(); k++) {
    EXPECT_EQ(out[k].rgb, out[k + frames.size()].rgb) << k;
  }
}

// A flush drops the held frame, and the renderer starts again as new: the same input then gives
// what a fresh element gives (the noise re-seeded too).
TEST_F(PcaMouthTest, FlushResetsTheRenderer) {
  const std::vector<Frame> frames = Frames(6);
  const std::vector<Frame> other = Frames(5, 11);
  GstPtr<GstElement> el = Element(true, true, true);
  GstPtr<GstHarness> h = Harness(el.get());

  Push(h.get(), other, Times(other.size(), 0));
  EXPECT_EQ(PullAll(h.get()).size(), other.size() - 1);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_start()));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_stop(TRUE)));
  PushSegment(h.get(), 0);
  Push(h.get(), frames, Times(frames.size(), 0));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size()) << "the frame held at the flush is dropped";

  const std::vector<OutFrame> fresh = Render(frames, true, true, true);
  ASSERT_EQ(fresh.size(), frames.size());
  for (size_t j = 0; j < out.size(); j++) {
    EXPECT_EQ(out[j].rgb, fresh[j].rgb) << j;
    EXPECT_EQ(out[j].pts, fresh[j].pts) << j;
    EXPECT_EQ(out[j].offset, j);
    EXPECT_EQ(out[j].discont, j == 0);
  }
}

// --- Latency ------------------------------------------------------------------------------------

TEST_F(PcaMouthTest, SmoothingAddsOneVideoFrameOfLatency) {
  {
    GstPtr<GstElement> el = Element();
    GstPtr<GstHarness> h = Harness(el.get());
    EXPECT_EQ(gst_harness_query_latency(h.get()), kVideoFrame);
    gst_harness_set_upstream_latency(h.get(), 65 * GST_MSECOND);
    GstPtr<GstQuery> q(gst_query_new_latency());
    ASSERT_TRUE(gst_pad_peer_query(h->sinkpad, q.get()));
    gboolean live = FALSE;
    GstClockTime min = 0, max = 0;
    gst_query_parse_latency(q.get(), &live, &min, &max);
    EXPECT_TRUE(live);
    EXPECT_EQ(min, 65 * GST_MSECOND + kVideoFrame);
    EXPECT_FALSE(GST_CLOCK_TIME_IS_VALID(max)) << "no maximum upstream: none here either";
  }
  {
    GstPtr<GstElement> el = Element(false);
    GstPtr<GstHarness> h = Harness(el.get(), VisualCaps(100));
    gst_harness_set_upstream_latency(h.get(), 65 * GST_MSECOND);
    EXPECT_EQ(gst_harness_query_latency(h.get()), 65 * GST_MSECOND);
  }
}

// --- Errors -------------------------------------------------------------------------------------

TEST_F(PcaMouthTest, NanOrInfInputIsADecodeError) {
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                    -std::numeric_limits<float>::infinity()}) {
    SCOPED_TRACE(bad);
    GstPtr<GstElement> el = Element();
    GstPtr<GstHarness> h = Harness(el.get());
    std::vector<Frame> frames = Frames(3);
    Push(h.get(), {frames[0], frames[1]}, Times(2, 0));
    frames[2][4] = bad;
    GstBuffer* buf = MakeBuffer(frames[2].data(), frames[2].size());
    GST_BUFFER_PTS(buf) = 2 * kVideoFrame;
    EXPECT_EQ(gst_harness_push(h.get(), buf), GST_FLOW_ERROR);
    GQuark domain;
    gint code;
    std::string text;
    ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
    EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
    EXPECT_EQ(domain, GST_STREAM_ERROR);
    EXPECT_EQ(code, GST_STREAM_ERROR_DECODE);
    EXPECT_EQ(text,
              "The input frame at 0:00:00.080000000 has a NaN or infinite value (value 4 of 9)");
  }
}

TEST_F(PcaMouthTest, ABufferOfOtherThanOneFrameIsADecodeError) {
  for (size_t values : {kDim - 1, kDim + 1, 2 * kDim, 0}) {
    SCOPED_TRACE(values);
    GstPtr<GstElement> el = Element();
    GstPtr<GstHarness> h = Harness(el.get());
    const std::vector<float> f(values, 0.5f);
    EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(f.data(), f.size())), GST_FLOW_ERROR);
    GQuark domain;
    gint code;
    std::string text;
    ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
    EXPECT_EQ(domain, GST_STREAM_ERROR);
    EXPECT_EQ(code, GST_STREAM_ERROR_DECODE);
    EXPECT_EQ(text,
              "A buffer of " + std::to_string(4 * values) + " bytes is not one frame of 9 floats");
  }
}

struct BundleCase {
  const char* name;
  // Makes the bundle folder to load; returns its path ("" = leave the property unset).
  std::string (*make)();
  GstState target;  // the state change that fails
  GQuark (*domain)();
  gint code;
  const char* prefix;  // the message starts with it, <path> replaced by the bundle's
  const char* reason;  // and contains this (libchmm's words)
};

void PrintTo(const BundleCase& c, std::ostream* os) { *os << c.name; }

std::string MissingBundle() { return chmm::test::TempDir() + "/no-such.bundle"; }
std::string NoBundle() { return ""; }
std::string GarbageTypical() { return WriteBundle("garbage.bundle", Typical::kGarbage); }
std::string OtherDimensionTypical() {
  return WriteBundle("other.bundle", Typical::kOtherDimension);
}

class PcaMouthBundle : public PcaMouthTest, public ::testing::WithParamInterface<BundleCase> {};

TEST_P(PcaMouthBundle, ThatCannotBeUsedFailsTheStateChange) {
  const BundleCase& c = GetParam();
  const std::string path = c.make();
  GstPtr<GstElement> el(gst_element_factory_make("pcamouth", nullptr));
  ASSERT_TRUE(el);
  if (!path.empty()) g_object_set(el.get(), "bundle", path.c_str(), nullptr);
  WatchBus(el.get());
  EXPECT_EQ(gst_element_set_state(el.get(), c.target), GST_STATE_CHANGE_FAILURE);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, c.domain());
  EXPECT_EQ(code, c.code);
  std::string prefix = c.prefix;
  const size_t at = prefix.find("<path>");
  if (at != std::string::npos) prefix.replace(at, 6, path);
  EXPECT_EQ(text.rfind(prefix, 0), 0u) << text;
  EXPECT_NE(text.find(c.reason), std::string::npos) << text;
  EXPECT_EQ(text.find('\n'), std::string::npos) << text;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

INSTANTIATE_TEST_SUITE_P(
    Bundles, PcaMouthBundle,
    ::testing::Values(
        BundleCase{"Missing", MissingBundle, GST_STATE_READY, gst_resource_error_quark,
                   GST_RESOURCE_ERROR_OPEN_READ, "Failed to load bundle <path>: ", "not a folder"},
        BundleCase{"Unset", NoBundle, GST_STATE_READY, gst_resource_error_quark,
                   GST_RESOURCE_ERROR_NOT_FOUND,
                   "No bundle: set the bundle property to a model bundle folder", ""},
        BundleCase{"GarbageTypicalMouths", GarbageTypical, GST_STATE_READY,
                   gst_resource_error_quark, GST_RESOURCE_ERROR_OPEN_READ,
                   "Failed to load bundle <path>: ", "typical-mouths.bin: not a chmm typical"},
        BundleCase{"TypicalMouthsOfAnotherModel", OtherDimensionTypical, GST_STATE_PAUSED,
                   gst_library_error_quark, GST_LIBRARY_ERROR_SETTINGS,
                   "Could not set up mouth rendering with bundle <path>: ", "dimension 12"}),
    [](const auto& info) { return std::string(info.param.name); });

// --- Jaw selection ------------------------------------------------------------------------------

// A 23 x 20 patch with the 15 x 10 mouth at (4, 3); candidates whose pixels encode their opening,
// which follows opening = 0.1 + 0.02 x relative energy; the speech peak at 20.
constexpr int kJawW = 23, kJawH = 20, kJawX = 4, kJawY = 3;

chmm::JawCandidates TestJaw() {
  chmm::JawPatchSpec spec;
  spec.width = kJawW;
  spec.height = kJawH;
  spec.mouth_x = kJawX;
  spec.mouth_y = kJawY;
  chmm::JawBuildOptions o;
  o.candidates = 5;
  o.crop_width = kW;
  o.crop_height = kH;
  o.face_units_per_pixel = 1.4 / kW;
  o.ellipse_margin = 1;
  std::vector<chmm::JawSample> samples;
  for (int i = 0; i <= 100; ++i) {
    chmm::JawSample s;
    s.energy_rel = -10.0f + 0.1f * i;
    s.opening = 0.1f + 0.02f * s.energy_rel;
    s.outline_xy = {2, 6, 4, 14, 11, 17, 18, 14, 20, 6, 11, 8};
    s.rgb.assign(size_t(kJawW) * kJawH * 3, static_cast<uint8_t>(std::lround(128 + 500 * s.opening)));
    samples.push_back(std::move(s));
  }
  chmm::JawCandidates j = chmm::JawCandidates::Build(spec, samples, o);
  j.set_typical_peak(20.0);
  return j;
}

const std::string& JawBundleDir() {
  static const std::string dir = [] {
    chmm::Bundle b = MakeBundle(Typical::kSelected);
    b.jaw_candidates = TestJaw().Serialize();
    const std::string d = chmm::test::TempDir() + "/jaw.bundle";
    chmm::SaveBundle(b, d);
    return d;
  }();
  return dir;
}

// Frames with chmmconvert's viseme meta carrying `energy` (NaN: no energy in the meta).
void PushWithEnergy(GstHarness* h, const std::vector<Frame>& frames,
                    const std::vector<float>& energy) {
  const float posteriors[2] = {0.25f, 0.75f};
  for (size_t i = 0; i < frames.size(); i++) {
    GstBuffer* buf = MakeBuffer(frames[i].data(), frames[i].size());
    GST_BUFFER_PTS(buf) = i * kVideoFrame;
    GstChmmVisemeMeta* m = gst_buffer_add_chmm_viseme_meta(buf, posteriors, 2);
    if (!std::isnan(energy[i])) {
      m->has_energy = TRUE;
      m->energy = energy[i];
    }
    ASSERT_EQ(gst_harness_push(h, buf), GST_FLOW_OK) << "at frame " << i;
  }
}

// The candidate a patch shows, from a pixel on the chin (outside the mouth's ellipse).
double ChinOpening(const OutFrame& f) {
  return (f.rgb[(size_t(kJawH - 4) * kJawW + kJawW / 2) * 4] - 128) / 500.0;
}

TEST_F(PcaMouthTest, JawSelectionGivesTheRgbaPatchWithTheMouthsRectangle) {
  GstPtr<GstElement> el = Element(false, false, false, JawBundleDir());
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(6);
  PushWithEnergy(h.get(), frames, std::vector<float>(frames.size(), 18.0f));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), frames.size());
  GstPtr<GstCaps> caps(gst_pad_get_current_caps(h->sinkpad));
  GstPtr<GstCaps> want(gst_caps_from_string(
      "video/x-raw, format=RGBA, width=23, height=20, framerate=25/1, pixel-aspect-ratio=1/1"));
  EXPECT_TRUE(gst_caps_is_equal(caps.get(), want.get()));
  const chmm::JawCandidates jaw = TestJaw();
  for (const OutFrame& f : out) {
    EXPECT_EQ(f.format, GST_VIDEO_FORMAT_RGBA);
    ASSERT_EQ(f.rgb.size(), size_t(kJawW) * kJawH * 4);
    EXPECT_TRUE(f.has_mouth_roi);
    EXPECT_EQ(f.roi_x, guint(kJawX));
    EXPECT_EQ(f.roi_y, guint(kJawY));
    EXPECT_EQ(f.roi_w, guint(kW));
    EXPECT_EQ(f.roi_h, guint(kH));
    // Alpha is the candidates' mask.
    for (size_t p = 0; p < size_t(kJawW) * kJawH; ++p) EXPECT_EQ(f.rgb[4 * p + 3], jaw.mask()[p]);
  }
  // The mouth is in the patch: the ellipse's centre differs from the candidate's flat colour.
  const size_t centre = (size_t(kJawY + kH / 2) * kJawW + kJawX + kW / 2) * 4;
  int differs = 0;
  for (const OutFrame& f : out) differs += std::abs(f.rgb[centre] - f.rgb[0]) > 2;
  EXPECT_GT(differs, 0);
}

// Loud frames open the jaw wide, silence closes it: the energy picks the candidate by the
// proportion (0.1 + 0.02 x (energy - peak)).
TEST_F(PcaMouthTest, JawFollowsTheEnergy) {
  GstPtr<GstElement> el = Element(false, false, false, JawBundleDir());
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(4);
  PushWithEnergy(h.get(), frames, {20.0f, 5.0f, 15.0f, 20.0f});
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), 4u);
  for (const OutFrame& f : out) {
    ASSERT_EQ(f.format, GST_VIDEO_FORMAT_RGBA);
    ASSERT_EQ(f.rgb.size(), size_t(kJawW) * kJawH * 4);
  }
  const chmm::JawCandidates jaw = TestJaw();
  const double widest = jaw.opening(jaw.size() - 1), closed = jaw.opening(0);
  EXPECT_NEAR(ChinOpening(out[0]), widest, 0.003);
  EXPECT_NEAR(ChinOpening(out[1]), closed, 0.003);
  EXPECT_NEAR(ChinOpening(out[2]), jaw.opening(jaw.Nearest(0.0)), 0.003);
  EXPECT_NEAR(ChinOpening(out[3]), widest, 0.003);
  EXPECT_TRUE(Warnings().empty());
}

TEST_F(PcaMouthTest, JawWithoutEnergyWarnsOnceAndStaysClosed) {
  GstPtr<GstElement> el = Element(false, false, false, JawBundleDir());
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(3);
  Push(h.get(), frames, Times(frames.size(), 0));  // no meta at all
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), 3u);
  for (const OutFrame& f : out) EXPECT_NEAR(ChinOpening(f), TestJaw().opening(0), 0.003);
  const std::vector<std::string> w = Warnings();
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0], "The input has no audio energy (chmmconvert's viseme meta): the jaw stays closed");
}

TEST_F(PcaMouthTest, JawOffGivesTheMouthAlone) {
  GstPtr<GstElement> el = Element(false, false, false, JawBundleDir());
  g_object_set(el.get(), "jaw", FALSE, nullptr);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<Frame> frames = Frames(3);
  PushWithEnergy(h.get(), frames, std::vector<float>(3, 20.0f));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(out.size(), 3u);
  for (size_t i = 0; i < out.size(); ++i) {
    EXPECT_EQ(out[i].format, GST_VIDEO_FORMAT_RGB);
    EXPECT_FALSE(out[i].has_mouth_roi);
    EXPECT_EQ(out[i].rgb, Expand(frames[i]));
  }
  gboolean jaw = TRUE;
  g_object_get(el.get(), "jaw", &jaw, nullptr);
  EXPECT_FALSE(jaw);
}

}  // namespace
