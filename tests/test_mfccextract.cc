// mfccextract through GstHarness: negotiation, frames equal to the batch front end whatever the
// buffer sizes, exact timestamps, and the drain/reset behaviour of EOS, DISCONT, flush and GAP.
#include <gst/audio/audio.h>
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <ostream>
#include <string>
#include <tuple>
#include <vector>

#include "chmm/mfcc.h"
#include "gsttest.h"

namespace {

using chmm::test::GstPtr;

constexpr int kRate = 16000;
constexpr int kShift = 160;
constexpr int kWindow = 400;

enum class Format { kS16, kF32 };

const char* FormatName(Format f) { return f == Format::kS16 ? "S16LE" : "F32LE"; }

std::string AudioCaps(Format f) {
  return std::string("audio/x-raw, format=") + FormatName(f) +
         ", rate=16000, channels=1, layout=interleaved";
}

// A voiced-sounding test signal on the 16-bit scale: whole numbers for S16LE, with fractions for
// F32LE (x / 32768 is exact in float, so the element gets back exactly x).
std::vector<float> Signal(size_t n, Format f, uint32_t seed = 1) {
  constexpr double kPi = 3.14159265358979323846;
  std::vector<float> s(n);
  uint32_t x = seed;
  for (size_t i = 0; i < n; i++) {
    x = 1664525u * x + 1013904223u;
    const double t = static_cast<double>(i) / kRate;
    const double v = 6000.0 * std::sin(2 * kPi * (180.0 + 40.0 * seed) * t) *
                         (0.6 + 0.4 * std::sin(2 * kPi * 3.0 * t)) +
                     2000.0 * std::sin(2 * kPi * 1830.0 * t) +
                     800.0 * (static_cast<double>(x >> 8) / (1 << 24) - 0.5);
    s[i] = f == Format::kS16 ? static_cast<float>(std::nearbyint(v)) : static_cast<float>(v);
  }
  return s;
}

GstClockTime SampleTime(int64_t sample) {
  return gst_util_uint64_scale_int(static_cast<guint64>(sample), GST_SECOND, kRate);
}
GstClockTime FrameTime(GstClockTime base, int64_t frame) {
  return base + SampleTime(frame * kShift);
}
int64_t HtkFrames(size_t samples) {
  return samples < static_cast<size_t>(kWindow) ? 0 : (samples - kWindow) / kShift + 1;
}

std::vector<float> Batch(const chmm::MfccOptions& opts, const std::vector<float>& s,
                         int64_t* frames = nullptr) {
  int64_t n = 0;
  std::vector<float> out = chmm::ComputeMfcc(opts, s.data(), s.size(), &n);
  if (frames) *frames = n;
  return out;
}

GstBuffer* MakeBuffer(const float* x, size_t n, Format f) {
  const size_t bps = f == Format::kS16 ? 2 : 4;
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, n * bps, nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  for (size_t i = 0; i < n; i++) {
    if (f == Format::kS16) {
      GST_WRITE_UINT16_LE(map.data + 2 * i, static_cast<guint16>(static_cast<gint16>(x[i])));
    } else {
      GST_WRITE_FLOAT_LE(map.data + 4 * i, x[i] / 32768.0f);
    }
  }
  gst_buffer_unmap(buf, &map);
  return buf;
}

struct PushOptions {
  size_t chunk = 1600;
  // PTS of the first sample; GST_CLOCK_TIME_NONE = buffers without timestamps.
  GstClockTime base = 0;
  bool first_discont = false;
};

// Pushes s in buffers of opts.chunk samples (the last one shorter), timestamped from opts.base.
void Push(GstHarness* h, const std::vector<float>& s, Format f, const PushOptions& opts) {
  for (size_t begin = 0; begin < s.size(); begin += opts.chunk) {
    const size_t n = std::min(opts.chunk, s.size() - begin);
    GstBuffer* buf = MakeBuffer(s.data() + begin, n, f);
    if (GST_CLOCK_TIME_IS_VALID(opts.base)) {
      GST_BUFFER_PTS(buf) = opts.base + SampleTime(static_cast<int64_t>(begin));
      GST_BUFFER_DURATION(buf) =
          opts.base + SampleTime(static_cast<int64_t>(begin + n)) - GST_BUFFER_PTS(buf);
    }
    if (begin == 0 && opts.first_discont) GST_BUFFER_FLAG_SET(buf, GST_BUFFER_FLAG_DISCONT);
    ASSERT_EQ(gst_harness_push(h, buf), GST_FLOW_OK) << "at sample " << begin;
  }
}

struct OutBuffer {
  GstClockTime pts;
  GstClockTime duration;
  guint64 offset;
  guint64 offset_end;
  bool discont;
  size_t frames;
};

struct Output {
  std::vector<float> values;
  std::vector<OutBuffer> buffers;
  int64_t frames() const {
    int64_t n = 0;
    for (const auto& b : buffers) n += static_cast<int64_t>(b.frames);
    return n;
  }
};

// Everything the element has pushed so far (it pushes from the chain, so nothing is in flight).
Output PullAll(GstHarness* h, int dim) {
  Output out;
  while (GstBuffer* raw = gst_harness_try_pull(h)) {
    GstPtr<GstBuffer> buf(raw);
    GstMapInfo map;
    EXPECT_TRUE(gst_buffer_map(buf.get(), &map, GST_MAP_READ));
    EXPECT_EQ(map.size % (dim * sizeof(float)), 0u) << "a buffer holds whole frames";
    const size_t n = map.size / sizeof(float);
    const size_t at = out.values.size();
    out.values.resize(at + n);
    for (size_t i = 0; i < n; i++) out.values[at + i] = GST_READ_FLOAT_LE(map.data + 4 * i);
    gst_buffer_unmap(buf.get(), &map);
    out.buffers.push_back({GST_BUFFER_PTS(buf.get()), GST_BUFFER_DURATION(buf.get()),
                           GST_BUFFER_OFFSET(buf.get()), GST_BUFFER_OFFSET_END(buf.get()),
                           GST_BUFFER_IS_DISCONT(buf.get()) != 0, n / dim});
  }
  return out;
}

// memcmp, so that -0.0 vs 0.0 or a NaN would count as different.
void ExpectBitIdentical(const std::vector<float>& got, const std::vector<float>& want, int dim) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); i++) {
    if (std::memcmp(&got[i], &want[i], sizeof(float)) != 0) {
      FAIL() << "frame " << i / dim << " value " << i % dim << ": " << got[i] << " vs batch "
             << want[i];
    }
  }
}

// Checks one run's buffers: offsets are contiguous frame numbers from 0, each PTS and DURATION is
// exactly that of its frames from base, and only the first buffer is DISCONT.
void ExpectRunTiming(const std::vector<OutBuffer>& bufs, GstClockTime base, int64_t frames) {
  guint64 next = 0;
  for (size_t i = 0; i < bufs.size(); i++) {
    const OutBuffer& b = bufs[i];
    SCOPED_TRACE("buffer " + std::to_string(i));
    EXPECT_EQ(b.offset, next);
    EXPECT_EQ(b.offset_end, b.offset + b.frames);
    EXPECT_EQ(b.pts, FrameTime(base, static_cast<int64_t>(b.offset)));
    EXPECT_EQ(b.duration, FrameTime(base, static_cast<int64_t>(b.offset_end)) - b.pts);
    EXPECT_EQ(b.discont, i == 0);
    next = b.offset_end;
  }
  EXPECT_EQ(static_cast<int64_t>(next), frames);
}

// Splits the output at its DISCONT buffers into runs.
std::vector<std::vector<OutBuffer>> Runs(const Output& out) {
  std::vector<std::vector<OutBuffer>> runs;
  for (const auto& b : out.buffers) {
    if (b.discont || runs.empty()) runs.emplace_back();
    runs.back().push_back(b);
  }
  return runs;
}

GstPtr<GstHarness> NewHarness(Format f) {
  GstPtr<GstHarness> h(gst_harness_new("mfccextract"));
  gst_harness_set_src_caps_str(h.get(), AudioCaps(f).c_str());
  return h;
}

// The element in a harness, given options first (properties are GST_PARAM_MUTABLE_READY and the
// harness starts the element at once).
GstPtr<GstHarness> NewHarness(GstElement* element, Format f) {
  GstPtr<GstHarness> h(gst_harness_new_with_element(element, "sink", "src"));
  gst_harness_set_src_caps_str(h.get(), AudioCaps(f).c_str());
  return h;
}

const GstStructure* OutputStructure(GstHarness* h, GstPtr<GstCaps>* holder) {
  holder->reset(gst_pad_get_current_caps(h->sinkpad));
  return *holder ? gst_caps_get_structure(holder->get(), 0) : nullptr;
}

bool PushEvent(GstHarness* h, GstEvent* event) { return gst_harness_push_event(h, event) != 0; }

class MfccExtractTest : public chmm::test::GstTest {};

// --- The plugin under test ----------------------------------------------------------------------

TEST(MfccExtractPlugin, ComesFromTheBuildDir) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("mfccextract"));
  ASSERT_TRUE(factory) << "mfccextract not found; GST_PLUGIN_PATH_1_0="
                       << (g_getenv("GST_PLUGIN_PATH_1_0") ? g_getenv("GST_PLUGIN_PATH_1_0") : "");
  GstPtr<GstPlugin> plugin(gst_plugin_feature_get_plugin(GST_PLUGIN_FEATURE(factory.get())));
  ASSERT_TRUE(plugin);
  EXPECT_STREQ(gst_plugin_get_name(plugin.get()), "chmm");
  EXPECT_STREQ(gst_plugin_get_license(plugin.get()), "LGPL");
  EXPECT_STREQ(gst_plugin_get_package(plugin.get()), "chmm");

  gchar* file = g_canonicalize_filename(gst_plugin_get_filename(plugin.get()), nullptr);
  gchar* dir = g_canonicalize_filename(CHMM_PLUGIN_BUILD_DIR, nullptr);
  const std::string prefix = std::string(dir) + G_DIR_SEPARATOR_S;
  EXPECT_EQ(std::string(file).rfind(prefix, 0), 0u)
      << file << " is not in the build's plugin dir " << dir;
  g_free(file);
  g_free(dir);
}

TEST(MfccExtractPlugin, MetadataAndDefaults) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("mfccextract"));
  ASSERT_TRUE(factory);
  EXPECT_STREQ(gst_element_factory_get_metadata(factory.get(), GST_ELEMENT_METADATA_KLASS),
               "Filter/Analyzer/Audio");
  EXPECT_TRUE(gst_element_factory_get_metadata(factory.get(), GST_ELEMENT_METADATA_AUTHOR));

  GstPtr<GstElement> el(gst_element_factory_create(factory.get(), nullptr));
  ASSERT_TRUE(el);
  const chmm::MfccOptions d;
  gdouble preemph, lo, hi, floor;
  gint chans, ceps, lifter, dwin, awin;
  gboolean energy;
  g_object_get(el.get(), "preemph", &preemph, "num-chans", &chans, "num-ceps", &ceps, "ceplifter",
               &lifter, "lo-freq", &lo, "hi-freq", &hi, "energy", &energy, "delta-window", &dwin,
               "accel-window", &awin, "energy-floor", &floor, nullptr);
  EXPECT_DOUBLE_EQ(preemph, 0.97);
  EXPECT_EQ(chans, 26);
  EXPECT_EQ(ceps, 12);
  EXPECT_EQ(lifter, 22);
  EXPECT_DOUBLE_EQ(lo, -1.0);
  EXPECT_DOUBLE_EQ(hi, -1.0);
  EXPECT_TRUE(energy);
  EXPECT_EQ(dwin, 2);
  EXPECT_EQ(awin, 2);
  EXPECT_DOUBLE_EQ(floor, 1.0);
  EXPECT_DOUBLE_EQ(preemph, d.preemph);
  EXPECT_EQ(ceps, d.num_ceps);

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
  EXPECT_EQ(ours, 10);
}

TEST(MfccExtractPlugin, UnknownPropertyIsAGLibWarningTheTestDeclares) {
  // Shows the log check at work: without the ExpectLog, this message would fail the test.
  GstPtr<GstElement> el(gst_element_factory_make("mfccextract", nullptr));
  chmm::test::ExpectLog expect(
      static_cast<GLogLevelFlags>(G_LOG_LEVEL_WARNING | G_LOG_LEVEL_CRITICAL), "GLib-GObject",
      "no-such-property");
  g_object_set(el.get(), "no-such-property", 1, nullptr);
  EXPECT_EQ(expect.count(), 1);
}

// --- Negotiation --------------------------------------------------------------------------------

class MfccExtractFormat : public MfccExtractTest, public ::testing::WithParamInterface<Format> {};

TEST_P(MfccExtractFormat, NegotiatesAndDescribesItsOutput) {
  const Format f = GetParam();
  GstPtr<GstHarness> h = NewHarness(f);
  Push(h.get(), Signal(8000, f), f, {});

  GstPtr<GstCaps> caps;
  const GstStructure* s = OutputStructure(h.get(), &caps);
  ASSERT_TRUE(s);
  EXPECT_TRUE(gst_structure_has_name(s, "application/x-chmm-features"));
  EXPECT_STREQ(gst_structure_get_string(s, "format"), "F32LE");
  EXPECT_STREQ(gst_structure_get_string(s, "kind"), "MFCC_E_D_A");
  gint dim = 0, fps_n = 0, fps_d = 0;
  EXPECT_TRUE(gst_structure_get_int(s, "dimension", &dim));
  EXPECT_EQ(dim, 39);
  EXPECT_TRUE(gst_structure_get_fraction(s, "framerate", &fps_n, &fps_d));
  EXPECT_EQ(fps_n, 100);
  EXPECT_EQ(fps_d, 1);
  EXPECT_GT(PullAll(h.get(), 39).frames(), 0);
}

INSTANTIATE_TEST_SUITE_P(Formats, MfccExtractFormat, ::testing::Values(Format::kS16, Format::kF32),
                         [](const auto& info) { return std::string(FormatName(info.param)); });

struct RefusedCase {
  const char* name;
  const char* caps;
  const char* described;  // how the error message names what it got
};

void PrintTo(const RefusedCase& c, std::ostream* os) { *os << c.caps; }

class MfccExtractRefuses : public MfccExtractTest,
                           public ::testing::WithParamInterface<RefusedCase> {};

TEST_P(MfccExtractRefuses, OtherAudioWithAClearError) {
  const RefusedCase& c = GetParam();
  GstPtr<GstCaps> wrong(gst_caps_from_string(c.caps));
  GstPtr<GstElement> el(gst_element_factory_make("mfccextract", nullptr));
  ASSERT_TRUE(el);
  GstPtr<GstPad> sink(gst_element_get_static_pad(el.get(), "sink"));

  // Negotiation offers nothing that intersects.
  GstPtr<GstCaps> offered(gst_pad_query_caps(sink.get(), wrong.get()));
  EXPECT_TRUE(gst_caps_is_empty(offered.get())) << c.caps;

  // Forced on the element anyway, the caps are refused with a message naming the element.
  WatchBus(el.get());
  GstPtr<GstHarness> h(gst_harness_new_with_element(el.get(), "sink", "src"));
  // (A sticky event counts as pushed once stored on the harness pad, so the result says nothing.)
  PushEvent(h.get(), gst_event_new_caps(wrong.get()));
  std::string source, text, debug;
  ASSERT_TRUE(PopError(&source, &text, &debug)) << "no error on the bus for " << c.caps;
  EXPECT_EQ(source, GST_ELEMENT_NAME(el.get()));
  EXPECT_NE(text.find("mfccextract needs 16000 Hz mono S16LE or F32LE audio, got "),
            std::string::npos)
      << text;
  EXPECT_NE(text.find(c.described), std::string::npos) << text;
  EXPECT_NE(text.find("audioconvert ! audioresample"), std::string::npos) << text;
  EXPECT_NE(debug.find(GST_ELEMENT_NAME(el.get())), std::string::npos) << debug;

  // And data after them is not processed.
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  PushEvent(h.get(), gst_event_new_segment(&segment));
  std::vector<float> s(1600, 0.0f);
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(s.data(), s.size(), Format::kS16)),
            GST_FLOW_NOT_NEGOTIATED);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u);
}

INSTANTIATE_TEST_SUITE_P(
    Caps, MfccExtractRefuses,
    ::testing::Values(
        RefusedCase{"Rate44100",
                    "audio/x-raw, format=S16LE, rate=44100, channels=1, layout=interleaved",
                    "44100 Hz mono S16LE"},
        RefusedCase{"Stereo",
                    "audio/x-raw, format=S16LE, rate=16000, channels=2, layout=interleaved",
                    "16000 Hz stereo S16LE"},
        RefusedCase{"S32LE",
                    "audio/x-raw, format=S32LE, rate=16000, channels=1, layout=interleaved",
                    "16000 Hz mono S32LE"},
        RefusedCase{"NonInterleaved",
                    "audio/x-raw, format=F32LE, rate=16000, channels=1, layout=non-interleaved",
                    "non-interleaved"}),
    [](const auto& info) { return std::string(info.param.name); });

// --- Frames -------------------------------------------------------------------------------------

class MfccExtractChunks : public MfccExtractTest,
                          public ::testing::WithParamInterface<std::tuple<Format, size_t>> {};

TEST_P(MfccExtractChunks, SameFramesAsTheBatchWhateverTheBufferSizes) {
  const Format f = std::get<0>(GetParam());
  const size_t chunk = std::get<1>(GetParam());
  const std::vector<float> s = Signal(24000, f);  // 1.5 s
  int64_t frames = 0;
  const std::vector<float> want = Batch(chmm::MfccOptions(), s, &frames);
  ASSERT_EQ(frames, HtkFrames(s.size()));

  GstPtr<GstHarness> h = NewHarness(f);
  PushOptions opts;
  opts.chunk = chunk;
  Push(h.get(), s, f, opts);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  const Output out = PullAll(h.get(), 39);
  EXPECT_EQ(out.frames(), frames);
  ExpectBitIdentical(out.values, want, 39);
  ExpectRunTiming(out.buffers, 0, frames);
}

INSTANTIATE_TEST_SUITE_P(Sizes, MfccExtractChunks,
                         ::testing::Combine(::testing::Values(Format::kS16, Format::kF32),
                                            ::testing::Values<size_t>(1, 7, 160, 401, 1600, 16000)),
                         [](const auto& info) {
                           return std::string(FormatName(std::get<0>(info.param))) + "_" +
                                  std::to_string(std::get<1>(info.param));
                         });

// --- Timestamps ---------------------------------------------------------------------------------

TEST_F(MfccExtractTest, TimestampsFollowTheFirstBuffersPts) {
  const GstClockTime base = 5 * GST_SECOND;
  const std::vector<float> s = Signal(24000, Format::kS16);
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  PushOptions opts;
  opts.chunk = 401;  // not a multiple of the shift
  opts.base = base;
  Push(h.get(), s, Format::kS16, opts);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  const Output out = PullAll(h.get(), 39);
  ASSERT_GT(out.buffers.size(), 1u);
  ExpectRunTiming(out.buffers, base, HtkFrames(s.size()));
  // Frame by frame: frame i at 5 s + i * 10 ms, exactly.
  int64_t frame = 0;
  for (const auto& b : out.buffers) {
    for (size_t i = 0; i < b.frames; i++, frame++) {
      EXPECT_EQ(FrameTime(base, frame), base + static_cast<GstClockTime>(frame) * 10 * GST_MSECOND);
    }
  }
  EXPECT_EQ(out.buffers.front().pts, base);
}

TEST_F(MfccExtractTest, TimestampsFollowTheSegmentWithoutPts) {
  const GstClockTime start = 5 * GST_SECOND;
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  segment.start = segment.time = segment.position = start;
  const std::vector<float> s = Signal(16000, Format::kF32);

  GstPtr<GstHarness> h = NewHarness(Format::kF32);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_segment(&segment)));
  PushOptions opts;
  opts.chunk = 777;
  opts.base = GST_CLOCK_TIME_NONE;
  Push(h.get(), s, Format::kF32, opts);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  const Output out = PullAll(h.get(), 39);
  ExpectRunTiming(out.buffers, start, HtkFrames(s.size()));
}

TEST_F(MfccExtractTest, EosDrainsTheLastFrames) {
  const std::vector<float> s = Signal(24077, Format::kS16);
  int64_t frames = 0;
  const std::vector<float> want = Batch(chmm::MfccOptions(), s, &frames);
  ASSERT_EQ(frames, (24077 - 400) / 160 + 1);

  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  Push(h.get(), s, Format::kS16, {});
  Output before = PullAll(h.get(), 39);
  EXPECT_GT(before.frames(), 0);
  EXPECT_LT(before.frames(), frames) << "frames whose look-ahead passes the end wait for EOS";

  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const Output after = PullAll(h.get(), 39);
  EXPECT_EQ(before.frames() + after.frames(), frames);
  before.values.insert(before.values.end(), after.values.begin(), after.values.end());
  ExpectBitIdentical(before.values, want, 39);
  ASSERT_FALSE(after.buffers.empty());
  EXPECT_EQ(after.buffers.back().offset_end, static_cast<guint64>(frames));

  bool eos = false;
  while (GstEvent* e = gst_harness_try_pull_event(h.get())) {
    eos |= GST_EVENT_TYPE(e) == GST_EVENT_EOS;
    gst_event_unref(e);
  }
  EXPECT_TRUE(eos) << "EOS forwarded after the last frames";
}

// --- Discontinuities, flushes, gaps -------------------------------------------------------------

// Two runs back to back: a (1 s from PTS 0) then b (0.5 s from `b_pts`), b marked as requested.
struct TwoRuns {
  std::vector<float> a = Signal(16000, Format::kS16, 1);
  std::vector<float> b = Signal(8000, Format::kS16, 2);
};

void ExpectTwoRuns(const TwoRuns& r, const Output& out, GstClockTime b_base) {
  int64_t fa = 0, fb = 0;
  std::vector<float> want = Batch(chmm::MfccOptions(), r.a, &fa);
  const std::vector<float> wb = Batch(chmm::MfccOptions(), r.b, &fb);
  want.insert(want.end(), wb.begin(), wb.end());
  ExpectBitIdentical(out.values, want, 39);
  const auto runs = Runs(out);
  ASSERT_EQ(runs.size(), 2u);
  ExpectRunTiming(runs[0], 0, fa);
  ExpectRunTiming(runs[1], b_base, fb);
}

TEST_F(MfccExtractTest, DiscontBufferStartsANewRun) {
  const TwoRuns r;
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  Push(h.get(), r.a, Format::kS16, {});
  PushOptions b;
  b.base = 3 * GST_SECOND;
  b.first_discont = true;
  Push(h.get(), r.b, Format::kS16, b);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  ExpectTwoRuns(r, PullAll(h.get(), 39), 3 * GST_SECOND);
}

TEST_F(MfccExtractTest, TimestampJumpStartsANewRun) {
  const TwoRuns r;
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  Push(h.get(), r.a, Format::kS16, {});
  // 1 s of input ends at 1 s; a buffer at 1.013 s is more than half a window (12.5 ms) late.
  PushOptions b;
  b.base = GST_SECOND + 13 * GST_MSECOND;
  Push(h.get(), r.b, Format::kS16, b);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  ExpectTwoRuns(r, PullAll(h.get(), 39), b.base);
}

TEST_F(MfccExtractTest, SmallTimestampJitterIsNotADiscont) {
  const TwoRuns r;
  std::vector<float> whole = r.a;
  whole.insert(whole.end(), r.b.begin(), r.b.end());
  int64_t frames = 0;
  const std::vector<float> want = Batch(chmm::MfccOptions(), whole, &frames);

  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  Push(h.get(), r.a, Format::kS16, {});
  PushOptions b;
  b.base = GST_SECOND + 12 * GST_MSECOND;  // within half a window: the same run
  Push(h.get(), r.b, Format::kS16, b);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  const Output out = PullAll(h.get(), 39);
  ExpectBitIdentical(out.values, want, 39);
  ExpectRunTiming(out.buffers, 0, frames);
}

TEST_F(MfccExtractTest, FlushResetsWithoutPushing) {
  const TwoRuns r;
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  const std::vector<float> part(r.a.begin(), r.a.begin() + 11200);  // 0.7 s, frames still held
  Push(h.get(), part, Format::kS16, {});
  const Output before = PullAll(h.get(), 39);
  EXPECT_LT(before.frames(), HtkFrames(part.size()));

  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_start()));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_stop(TRUE)));
  EXPECT_EQ(PullAll(h.get(), 39).frames(), 0) << "a flush pushes nothing";
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_segment(&segment)));

  PushOptions b;
  b.base = 2 * GST_SECOND;
  Push(h.get(), r.b, Format::kS16, b);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  int64_t fb = 0;
  const std::vector<float> want = Batch(chmm::MfccOptions(), r.b, &fb);
  const Output out = PullAll(h.get(), 39);
  ExpectBitIdentical(out.values, want, 39);
  ExpectRunTiming(out.buffers, 2 * GST_SECOND, fb);
}

TEST_F(MfccExtractTest, GapDrainsIsForwardedAndResyncs) {
  const TwoRuns r;
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  Push(h.get(), r.a, Format::kS16, {});
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_gap(GST_SECOND, GST_SECOND / 2)));

  // All of a's frames are out before the gap.
  int64_t fa = 0;
  const std::vector<float> wa = Batch(chmm::MfccOptions(), r.a, &fa);
  const Output first = PullAll(h.get(), 39);
  ExpectBitIdentical(first.values, wa, 39);
  ExpectRunTiming(first.buffers, 0, fa);

  bool gap = false;
  while (GstEvent* e = gst_harness_try_pull_event(h.get())) {
    if (GST_EVENT_TYPE(e) == GST_EVENT_GAP) {
      GstClockTime ts, dur;
      gst_event_parse_gap(e, &ts, &dur);
      EXPECT_EQ(ts, GST_SECOND);
      EXPECT_EQ(dur, GST_SECOND / 2);
      gap = true;
    }
    gst_event_unref(e);
  }
  EXPECT_TRUE(gap) << "GAP forwarded";

  // Buffers without PTS after the gap start at its end.
  PushOptions b;
  b.base = GST_CLOCK_TIME_NONE;
  Push(h.get(), r.b, Format::kS16, b);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  int64_t fb = 0;
  const std::vector<float> wb = Batch(chmm::MfccOptions(), r.b, &fb);
  const Output second = PullAll(h.get(), 39);
  ExpectBitIdentical(second.values, wb, 39);
  ExpectRunTiming(second.buffers, GST_SECOND + GST_SECOND / 2, fb);
}

TEST_F(MfccExtractTest, GapBeforeAnyAudioGoesOutAfterCapsAndSegment) {
  // A stream that starts silent: no input caps, a segment and a GAP. Downstream still gets its
  // sticky events in order (caps before segment), which the log check would flag otherwise.
  GstPtr<GstHarness> h(gst_harness_new("mfccextract"));
  GstSegment segment;
  gst_segment_init(&segment, GST_FORMAT_TIME);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_segment(&segment)));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_gap(0, GST_SECOND)));

  std::vector<GstEventType> types;
  while (GstEvent* e = gst_harness_try_pull_event(h.get())) {
    types.push_back(GST_EVENT_TYPE(e));
    gst_event_unref(e);
  }
  const std::vector<GstEventType> want = {GST_EVENT_STREAM_START, GST_EVENT_CAPS, GST_EVENT_SEGMENT,
                                          GST_EVENT_GAP};
  EXPECT_EQ(types, want);
  GstPtr<GstCaps> caps;
  EXPECT_TRUE(OutputStructure(h.get(), &caps));
}

// --- Properties ---------------------------------------------------------------------------------

struct OptionCase {
  const char* name;
  const char* property;
  int value;  // int or boolean
  int dim;
  const char* kind;
};

void PrintTo(const OptionCase& c, std::ostream* os) { *os << c.property << "=" << c.value; }

class MfccExtractOptions : public MfccExtractTest,
                           public ::testing::WithParamInterface<OptionCase> {};

TEST_P(MfccExtractOptions, ShapeTheCapsAndTheFrames) {
  const OptionCase& c = GetParam();
  chmm::MfccOptions opts;
  GstPtr<GstElement> el(gst_element_factory_make("mfccextract", nullptr));
  ASSERT_TRUE(el);
  if (std::string(c.property) == "energy") {
    g_object_set(el.get(), c.property, static_cast<gboolean>(c.value), nullptr);
    opts.add_energy = c.value != 0;
  } else {
    g_object_set(el.get(), c.property, c.value, nullptr);
    if (std::string(c.property) == "num-ceps") opts.num_ceps = c.value;
    if (std::string(c.property) == "delta-window") opts.delta_window = c.value;
    if (std::string(c.property) == "accel-window") opts.accel_window = c.value;
  }
  ASSERT_EQ(opts.Dim(), c.dim);

  // Before any data, the src pad's caps query already says what will come.
  GstPtr<GstPad> src(gst_element_get_static_pad(el.get(), "src"));
  GstPtr<GstCaps> queried(gst_pad_query_caps(src.get(), nullptr));
  gint dim = 0;
  ASSERT_TRUE(gst_structure_get_int(gst_caps_get_structure(queried.get(), 0), "dimension", &dim));
  EXPECT_EQ(dim, c.dim);

  const std::vector<float> s = Signal(12000, Format::kS16);
  GstPtr<GstHarness> h = NewHarness(el.get(), Format::kS16);
  Push(h.get(), s, Format::kS16, {});
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  GstPtr<GstCaps> caps;
  const GstStructure* st = OutputStructure(h.get(), &caps);
  ASSERT_TRUE(st);
  ASSERT_TRUE(gst_structure_get_int(st, "dimension", &dim));
  EXPECT_EQ(dim, c.dim);
  EXPECT_STREQ(gst_structure_get_string(st, "kind"), c.kind);
  ExpectBitIdentical(PullAll(h.get(), c.dim).values, Batch(opts, s), c.dim);
}

INSTANTIATE_TEST_SUITE_P(Properties, MfccExtractOptions,
                         ::testing::Values(OptionCase{"NumCeps10", "num-ceps", 10, 33,
                                                      "MFCC_E_D_A"},
                                           OptionCase{"NoEnergy", "energy", 0, 36, "MFCC_D_A"},
                                           OptionCase{"NoAccel", "accel-window", 0, 26, "MFCC_E_D"},
                                           OptionCase{"NoDelta", "delta-window", 0, 13, "MFCC_E"}),
                         [](const auto& info) { return std::string(info.param.name); });

TEST_F(MfccExtractTest, BadOptionsFailGoingToPaused) {
  chmm::MfccOptions opts;
  opts.lo_freq = 4000;
  opts.hi_freq = 2000;
  ASSERT_FALSE(opts.Validate().empty()) << "the test needs options MfccOptions refuses";

  GstPtr<GstElement> el(gst_element_factory_make("mfccextract", nullptr));
  g_object_set(el.get(), "lo-freq", 4000.0, "hi-freq", 2000.0, nullptr);
  WatchBus(el.get());
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  std::string source, text;
  ASSERT_TRUE(PopError(&source, &text));
  EXPECT_EQ(source, GST_ELEMENT_NAME(el.get()));
  EXPECT_NE(text.find("Invalid mfccextract settings: " + opts.Validate()), std::string::npos)
      << text;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

TEST_F(MfccExtractTest, ReportsItsLookAheadAsLatency) {
  GstPtr<GstHarness> h = NewHarness(Format::kS16);
  // The harness upstream is live with no latency; a frame waits for its 25 ms window and four
  // more frames (delta-window + accel-window) of 10 ms.
  EXPECT_EQ(gst_harness_query_latency(h.get()), 65 * GST_MSECOND);
}

}  // namespace
