// chmmconvert through GstHarness, on a small synthetic bundle whose phonemes are far apart in the
// audio space: negotiation of both output rates, exact timestamps, one buffer per frame with its
// viseme meta, the segment messages, the drain at EOS, flushes, latency and every error path.
#include <gst/check/gstharness.h>
#include <gst/gst.h>
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "chmm/appearance.h"
#include "chmm/av_model.h"
#include "chmm/bundle.h"
#include "chmm/fileutil.h"
#include "chmm/jaw.h"
#include "chmm/recognizer.h"
#include "chmm/stream_converter.h"
#include "chmm/units.h"
#include "gstchmmmeta.h"
#include "gsttest.h"
#include "testutil.h"

namespace {

namespace fs = std::filesystem;
using chmm::test::GstPtr;

constexpr int kAudioDim = 39;
constexpr int kVisualDim = 9;  // the appearance model: 3 channels x 3 coefficients
constexpr int kStates = 3;
constexpr GstClockTime kFrame = 10 * GST_MSECOND;

// --- The synthetic bundle -----------------------------------------------------------------------

// Every phoneme state has its own audio mean, far from the others (a spread of 3 per dimension,
// variance 1); every viseme its own visual mean. From a fixed seed, so the bundle and the test
// signals agree.
struct ModelMeans {
  std::vector<Eigen::VectorXd> audio;   // per phoneme state class p * kStates + k
  std::vector<Eigen::VectorXd> visual;  // per viseme
};

const ModelMeans& Means() {
  static const ModelMeans m = [] {
    ModelMeans r;
    std::mt19937 rng(7);
    std::normal_distribution<double> n(0.0, 1.0);
    for (int c = 0; c < chmm::NumPhonemes() * kStates; ++c) {
      Eigen::VectorXd v(kAudioDim);
      for (int i = 0; i < kAudioDim; ++i) v(i) = 3.0 * n(rng);
      r.audio.push_back(v);
    }
    for (int v = 0; v < chmm::NumVisemes(); ++v) {
      Eigen::VectorXd x(kVisualDim);
      for (int i = 0; i < kVisualDim; ++i) x(i) = n(rng);
      r.visual.push_back(x);
    }
    return r;
  }();
  return m;
}

chmm::DiagGmm Gaussian(const Eigen::VectorXd& mean) {
  return chmm::DiagGmm(Eigen::VectorXd::Ones(1), mean.transpose(),
                       Eigen::MatrixXd::Ones(1, mean.size()));
}

// Every class of every stream of `model` gets the mean of its unit and state.
void SetMeans(chmm::AvModel* model) {
  const ModelMeans& m = Means();
  for (chmm::ChainParams& chain : model->chains) {
    for (chmm::StreamParams& stream : chain.streams) {
      for (int c = 0; c < chain.NumClasses(); ++c) {
        const int unit = c / chain.states_per_unit;
        const bool phoneme = chain.units == chmm::UnitSet::kPhoneme;
        const Eigen::VectorXd visual = m.visual[phoneme ? chmm::VisemeOf(unit) : unit];
        Eigen::VectorXd mean;
        if (stream.feature == chmm::Feature::kVisual) {
          mean = visual;
        } else {
          ASSERT_TRUE(phoneme) << "an audio stream of viseme states";
          const Eigen::VectorXd& audio = m.audio[c];
          if (stream.feature == chmm::Feature::kAudio) {
            mean = audio;
          } else {
            mean.resize(kAudioDim + kVisualDim);
            mean << audio, visual;
          }
        }
        stream.gmms[c] = Gaussian(mean);
      }
    }
  }
}

const char kDictionary[] =
    "bin B IH N\n"
    "blue B L UW\n"
    "set S EH T\n"
    "now N AW\n";

std::vector<chmm::PhonemeId> Phones(const std::vector<std::string>& names) {
  std::vector<chmm::PhonemeId> out;
  for (const std::string& n : names) out.push_back(chmm::PhonemeIndex(n));
  return out;
}

chmm::Bundle MakeBundle() {
  std::mt19937 rng(1);
  std::uniform_int_distribution<int> px(0, 255);
  chmm::AppearanceTrainer trainer(8, 5);
  std::vector<uint8_t> crop(trainer.CropSize());
  for (int n = 0; n < 30; ++n) {
    for (uint8_t& v : crop) v = static_cast<uint8_t>(px(rng));
    trainer.AcceptCrop(crop.data());
  }
  chmm::AppearanceTrainerOptions ao;
  ao.num_coeffs = 3;
  chmm::Bundle b;
  b.appearance = trainer.Train(ao);
  b.attribution = "test attribution";
  b.appearance.set_attribution(b.attribution);
  b.recognition =
      chmm::AvModel::Create("recognition", chmm::Structure::kHmm, chmm::UnitSet::kPhoneme, kStates,
                            kAudioDim, kVisualDim, chmm::Feature::kAudio);
  SetMeans(&b.recognition);
  for (const chmm::SystemSpec& s : chmm::TableSystems()) {
    b.systems.push_back(chmm::AvModel::CreateSystem(s, kStates, kAudioDim, kVisualDim));
    SetMeans(&b.systems.back());
  }
  chmm::PhoneBigram bigram;
  for (const auto& seq : {Phones({"sil", "b", "ih", "n", "sil", "b", "l", "uw", "sil"}),
                          Phones({"sil", "s", "eh", "t", "sil", "n", "aw", "sil"}),
                          Phones({"sil", "b", "l", "uw", "n", "aw", "sil"})}) {
    bigram.Add(seq);
  }
  b.phone_bigram = bigram.ToText();
  b.dictionary = kDictionary;
  b.training_json = "{\"systems\": {}}\n";
  return b;
}

// The bundle on disk, written once per test process.
const std::string& BundleDir() {
  static const std::string dir = [] {
    const std::string d = chmm::test::TempDir() + "/test.bundle";
    chmm::SaveBundle(MakeBundle(), d);
    return d;
  }();
  return dir;
}

// --- Input --------------------------------------------------------------------------------------

struct Phone {
  const char* name;
  int frames;
};

// An utterance of "bin blue" between pauses, and a longer one of several such phrases.
const std::vector<Phone> kBinBlue = {{"sil", 30}, {"b", 9}, {"ih", 12}, {"n", 9},   {"sil", 24},
                                     {"b", 9},    {"l", 9}, {"uw", 15}, {"sil", 30}};
const std::vector<Phone> kSetNow = {{"s", 12}, {"eh", 12}, {"t", 9},   {"sil", 20},
                                    {"n", 9},  {"aw", 18}, {"sil", 30}};

// Frames near the means of the phones' states (each phone's frames split evenly among its
// states), row-major, T x kAudioDim.
std::vector<float> Features(const std::vector<Phone>& phones, uint32_t seed = 3) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.3);
  std::vector<float> out;
  for (const Phone& p : phones) {
    const int id = chmm::PhonemeIndex(p.name);
    for (int t = 0; t < p.frames; ++t) {
      const int k = t * kStates / p.frames;
      const Eigen::VectorXd& mean = Means().audio[id * kStates + k];
      for (int i = 0; i < kAudioDim; ++i) out.push_back(static_cast<float>(mean(i) + noise(rng)));
    }
  }
  return out;
}

std::vector<float> Repeat(int times) {
  std::vector<Phone> phones;
  for (int i = 0; i < times; ++i) {
    phones.insert(phones.end(), kBinBlue.begin(), kBinBlue.end());
    phones.insert(phones.end(), kSetNow.begin(), kSetNow.end());
  }
  return Features(phones);
}

int64_t NumFrames(const std::vector<float>& f) {
  return static_cast<int64_t>(f.size()) / kAudioDim;
}

std::string FeatureCaps(int dim = kAudioDim) {
  return "application/x-chmm-features, format=(string)F32LE, dimension=(int)" +
         std::to_string(dim) + ", framerate=(fraction)100/1, kind=(string)MFCC_E_D_A";
}

GstBuffer* MakeBuffer(const float* x, size_t values) {
  GstBuffer* buf = gst_buffer_new_allocate(nullptr, values * sizeof(float), nullptr);
  GstMapInfo map;
  gst_buffer_map(buf, &map, GST_MAP_WRITE);
  for (size_t i = 0; i < values; i++) GST_WRITE_FLOAT_LE(map.data + 4 * i, x[i]);
  gst_buffer_unmap(buf, &map);
  return buf;
}

// Pushes the frames in buffers of `chunk` frames, timestamped from `base` (GST_CLOCK_TIME_NONE:
// no timestamps).
void Push(GstHarness* h, const std::vector<float>& f, GstClockTime base = 0, int chunk = 37) {
  const int64_t n = NumFrames(f);
  for (int64_t begin = 0; begin < n; begin += chunk) {
    const int64_t len = std::min<int64_t>(chunk, n - begin);
    GstBuffer* buf = MakeBuffer(f.data() + begin * kAudioDim, static_cast<size_t>(len) * kAudioDim);
    if (GST_CLOCK_TIME_IS_VALID(base)) {
      GST_BUFFER_PTS(buf) = base + static_cast<GstClockTime>(begin) * kFrame;
      GST_BUFFER_DURATION(buf) = static_cast<GstClockTime>(len) * kFrame;
    }
    ASSERT_EQ(gst_harness_push(h, buf), GST_FLOW_OK) << "at frame " << begin;
  }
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
  std::vector<float> values;
  bool has_meta;
  guint n_visemes = 0;
  std::vector<float> posteriors;
  guint viseme = 0;
  float confidence = 0;
  bool has_energy = false;
  float energy = 0;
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
    GstMapInfo map;
    EXPECT_TRUE(gst_buffer_map(raw, &map, GST_MAP_READ));
    for (gsize i = 0; i + 4 <= map.size; i += 4)
      f.values.push_back(GST_READ_FLOAT_LE(map.data + i));
    EXPECT_EQ(map.size, kVisualDim * sizeof(float)) << "one frame a buffer";
    gst_buffer_unmap(raw, &map);
    const GstChmmVisemeMeta* meta = gst_buffer_get_chmm_viseme_meta(raw);
    f.has_meta = meta != nullptr;
    if (meta) {
      f.n_visemes = meta->n_visemes;
      f.posteriors.assign(meta->posteriors, meta->posteriors + meta->n_visemes);
      f.viseme = meta->viseme;
      f.confidence = meta->confidence;
      f.has_energy = meta->has_energy;
      f.energy = meta->energy;
    }
    out.push_back(std::move(f));
  }
  return out;
}

struct Unit {
  std::string label;
  guint64 start, end;
};

struct SegmentMessage {
  guint64 start = 0, end = 0, running_time = 0, stream_time = 0;
  std::string system;
  double log_likelihood = 0;
  int iterations = -1;
  gboolean converged = FALSE;
  std::vector<Unit> phones, visemes;
  std::string json;
};

std::vector<Unit> ReadUnits(const GstStructure* s, const char* field) {
  std::vector<Unit> out;
  const GValue* array = gst_structure_get_value(s, field);
  EXPECT_TRUE(array && GST_VALUE_HOLDS_ARRAY(array)) << field;
  if (!array || !GST_VALUE_HOLDS_ARRAY(array)) return out;
  for (guint i = 0; i < gst_value_array_get_size(array); i++) {
    const GValue* v = gst_value_array_get_value(array, i);
    EXPECT_TRUE(GST_VALUE_HOLDS_STRUCTURE(v));
    const GstStructure* u = gst_value_get_structure(v);
    EXPECT_TRUE(gst_structure_has_name(u, "unit"));
    Unit unit;
    const gchar* label = gst_structure_get_string(u, "label");
    unit.label = label ? label : "";
    EXPECT_TRUE(gst_structure_get_uint64(u, "start", &unit.start));
    EXPECT_TRUE(gst_structure_get_uint64(u, "end", &unit.end));
    out.push_back(unit);
  }
  return out;
}

class ChmmConvertTest : public chmm::test::GstTest {
 protected:
  static void SetUpTestSuite() { BundleDir(); }

  // The element with the test bundle, on the fixture's bus.
  GstPtr<GstElement> Element() {
    GstPtr<GstElement> el(gst_element_factory_make("chmmconvert", nullptr));
    EXPECT_TRUE(el);
    if (el) {
      g_object_set(el.get(), "bundle", BundleDir().c_str(), nullptr);
      WatchBus(el.get());
    }
    return el;
  }

  // The element started in a harness whose downstream accepts `sink_caps` (nullptr: anything),
  // fed features of `dim` values.
  GstPtr<GstHarness> Harness(GstElement* el, const char* sink_caps = nullptr, int dim = kAudioDim) {
    GstPtr<GstHarness> h(gst_harness_new_with_element(el, "sink", "src"));
    if (sink_caps) gst_harness_set_sink_caps_str(h.get(), sink_caps);
    gst_harness_set_src_caps_str(h.get(), FeatureCaps(dim).c_str());
    return h;
  }

  std::vector<SegmentMessage> Messages() {
    std::vector<SegmentMessage> out;
    while (GstMessage* raw = gst_bus_pop_filtered(bus(), GST_MESSAGE_ELEMENT)) {
      GstPtr<GstMessage> msg(raw);
      const GstStructure* s = gst_message_get_structure(raw);
      if (!gst_structure_has_name(s, "chmmconvert-segment")) continue;
      SegmentMessage m;
      EXPECT_TRUE(gst_structure_get_uint64(s, "start", &m.start));
      EXPECT_TRUE(gst_structure_get_uint64(s, "end", &m.end));
      EXPECT_TRUE(gst_structure_get_uint64(s, "running-time", &m.running_time));
      EXPECT_TRUE(gst_structure_get_uint64(s, "stream-time", &m.stream_time));
      const gchar* system = gst_structure_get_string(s, "system");
      m.system = system ? system : "";
      EXPECT_TRUE(gst_structure_get_double(s, "log-likelihood", &m.log_likelihood));
      EXPECT_TRUE(gst_structure_get_int(s, "iterations", &m.iterations));
      EXPECT_TRUE(gst_structure_get_boolean(s, "converged", &m.converged));
      m.phones = ReadUnits(s, "phones");
      m.visemes = ReadUnits(s, "visemes");
      const gchar* json = gst_structure_get_string(s, "timings-json");
      m.json = json ? json : "";
      out.push_back(std::move(m));
    }
    return out;
  }

  // The first error: its domain and code, text and debug string.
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
  std::string source_;
};

// Checks one run at `fps` (100 or 25) from `base`: offsets 0.., PTS and DURATION exact, DISCONT
// on the first buffer only, the meta on every buffer with posteriors summing to 1.
void ExpectRun(const std::vector<OutFrame>& frames, GstClockTime base, int fps) {
  const GstClockTime step = GST_SECOND / fps;
  for (size_t j = 0; j < frames.size(); j++) {
    const OutFrame& f = frames[j];
    SCOPED_TRACE("output frame " + std::to_string(j));
    EXPECT_EQ(f.offset, j);
    EXPECT_EQ(f.offset_end, j + 1);
    EXPECT_EQ(f.pts, base + j * step);
    EXPECT_EQ(f.duration, step);
    EXPECT_EQ(f.discont, j == 0);
    ASSERT_TRUE(f.has_meta);
    ASSERT_EQ(f.n_visemes, static_cast<guint>(chmm::NumVisemes()));
    double sum = 0;
    float best = -1;
    for (float p : f.posteriors) {
      EXPECT_GE(p, 0.0f);
      EXPECT_LE(p, 1.0f + 1e-5f);
      sum += p;
      best = std::max(best, p);
    }
    EXPECT_NEAR(sum, 1.0, 1e-4);
    ASSERT_LT(f.viseme, f.n_visemes);
    EXPECT_EQ(f.posteriors[f.viseme], best);
    EXPECT_EQ(f.confidence, best);
    for (float v : f.values) EXPECT_TRUE(std::isfinite(v));
  }
}

std::vector<std::string> NonSilence(const std::vector<Unit>& units) {
  std::vector<std::string> out;
  for (const Unit& u : units) {
    if (u.label != "SIL") out.push_back(u.label);
  }
  return out;
}

// --- Plugin and properties ----------------------------------------------------------------------

TEST(ChmmConvertPlugin, ComesFromTheBuildDirWithItsDefaults) {
  GstPtr<GstElementFactory> factory(gst_element_factory_find("chmmconvert"));
  ASSERT_TRUE(factory);
  chmm::test::ExpectFromBuildPlugin(factory.get(), CHMM_PLUGIN_BUILD_DIR);

  GstPtr<GstElement> el(gst_element_factory_create(factory.get(), nullptr));
  ASSERT_TRUE(el);
  gchar *bundle = nullptr, *system = nullptr, *text = nullptr;
  gint iterations = 0, grammar = -1;
  gdouble tolerance = 0;
  guint64 segment = 0;
  gboolean viterbi = TRUE, post = FALSE;
  g_object_get(el.get(), "bundle", &bundle, "system", &system, "max-iterations", &iterations,
               "tolerance", &tolerance, "max-segment-duration", &segment, "grammar", &grammar,
               "viterbi-only", &viterbi, "text", &text, "post-messages", &post, nullptr);
  EXPECT_EQ(bundle, nullptr);
  EXPECT_STREQ(system, "ph-vi-chmm");
  EXPECT_EQ(iterations, 10);
  EXPECT_DOUBLE_EQ(tolerance, 1e-3);
  EXPECT_EQ(segment, 8 * GST_SECOND);
  EXPECT_EQ(grammar, 0);
  EXPECT_FALSE(viterbi);
  EXPECT_EQ(text, nullptr);
  EXPECT_TRUE(post);
  g_free(bundle);
  g_free(system);
  g_free(text);

  GParamSpec* spec = g_object_class_find_property(G_OBJECT_GET_CLASS(el.get()), "grammar");
  ASSERT_TRUE(spec);
  GEnumClass* grammars = G_ENUM_CLASS(g_type_class_ref(spec->value_type));
  EXPECT_STREQ(g_enum_get_value(grammars, 0)->value_nick, "phone-loop");
  EXPECT_STREQ(g_enum_get_value(grammars, 1)->value_nick, "grid-words");
  g_type_class_unref(grammars);

  guint n = 0;
  GParamSpec** specs = g_object_class_list_properties(G_OBJECT_GET_CLASS(el.get()), &n);
  int ours = 0;
  for (guint i = 0; i < n; i++) {
    if (specs[i]->owner_type != G_OBJECT_TYPE(el.get())) continue;
    ours++;
    const bool ready = (specs[i]->flags & GST_PARAM_MUTABLE_READY) != 0;
    EXPECT_EQ(ready, std::string(specs[i]->name) != "post-messages") << specs[i]->name;
    EXPECT_TRUE((specs[i]->flags & G_PARAM_STATIC_STRINGS) == G_PARAM_STATIC_STRINGS)
        << specs[i]->name;
  }
  g_free(specs);
  EXPECT_EQ(ours, 10);
}

// --- Negotiation --------------------------------------------------------------------------------

struct RateCase {
  const char* name;
  const char* downstream;  // what the harness's sink accepts; nullptr = anything
  int fps;
};

class ChmmConvertRate : public ChmmConvertTest, public ::testing::WithParamInterface<RateCase> {};

TEST_P(ChmmConvertRate, NegotiatesTheOutputRate) {
  const RateCase& c = GetParam();
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), c.downstream);

  GstPtr<GstCaps> caps(gst_pad_get_current_caps(h->sinkpad));
  ASSERT_TRUE(caps);
  ASSERT_TRUE(gst_caps_is_fixed(caps.get()));
  const GstStructure* s = gst_caps_get_structure(caps.get(), 0);
  EXPECT_TRUE(gst_structure_has_name(s, "application/x-chmm-visual"));
  EXPECT_STREQ(gst_structure_get_string(s, "format"), "F32LE");
  EXPECT_STREQ(gst_structure_get_string(s, "system"), "ph-vi-chmm");
  gint dim = 0, n = 0, d = 0;
  EXPECT_TRUE(gst_structure_get_int(s, "dimension", &dim));
  EXPECT_EQ(dim, kVisualDim);
  EXPECT_TRUE(gst_structure_get_fraction(s, "framerate", &n, &d));
  EXPECT_EQ(n, c.fps);
  EXPECT_EQ(d, 1);
}

INSTANTIATE_TEST_SUITE_P(
    Rates, ChmmConvertRate,
    ::testing::Values(
        RateCase{"Anything", nullptr, 100},
        RateCase{"Only25", "application/x-chmm-visual, framerate=(fraction)25/1", 25},
        RateCase{"Only100", "application/x-chmm-visual, framerate=(fraction)100/1", 100},
        RateCase{"BothPrefers100", "application/x-chmm-visual, framerate=(fraction){ 25/1, 100/1 }",
                 100}),
    [](const auto& info) { return std::string(info.param.name); });

TEST_F(ChmmConvertTest, SinkCapsQueryOffersTheBundlesDimension) {
  GstPtr<GstElement> el = Element();
  ASSERT_EQ(gst_element_set_state(el.get(), GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  GstPtr<GstPad> sink(gst_element_get_static_pad(el.get(), "sink"));
  GstPtr<GstCaps> caps(gst_pad_query_caps(sink.get(), nullptr));
  GstPtr<GstCaps> want(gst_caps_from_string(FeatureCaps().c_str()));
  EXPECT_TRUE(gst_caps_can_intersect(caps.get(), want.get()));
  GstPtr<GstCaps> other(gst_caps_from_string(FeatureCaps(13).c_str()));
  EXPECT_FALSE(gst_caps_can_intersect(caps.get(), other.get()));
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

TEST_F(ChmmConvertTest, DownstreamWithoutEitherRateIsAnError) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), "application/x-chmm-visual, framerate=(fraction)30/1");
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(domain, GST_CORE_ERROR);
  EXPECT_EQ(code, GST_CORE_ERROR_NEGOTIATION);
  EXPECT_NE(text.find("neither 100/1 nor 25/1"), std::string::npos) << text;
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
}

TEST_F(ChmmConvertTest, WrongDimensionIsRefusedNamingBoth) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), nullptr, 13);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_STREAM_ERROR);
  EXPECT_EQ(code, GST_STREAM_ERROR_FORMAT);
  EXPECT_EQ(text,
            "chmmconvert needs 39-value F32LE feature frames at 100/1 (the bundle's recognition "
            "model), got 13-value F32LE frames at 100/1 (MFCC_E_D_A)");
  EXPECT_EQ(text.find('\n'), std::string::npos);

  // And data after them is not processed.
  std::vector<float> f(13 * 10, 0.0f);
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(f.data(), f.size())), GST_FLOW_NOT_NEGOTIATED);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u);
}

// --- Frames, timestamps, metas ------------------------------------------------------------------

struct TimingCase {
  const char* name;
  const char* downstream;
  int fps;
};

// Both output rates, for the parameterised suites.
auto BothRates() {
  return ::testing::Values(
      TimingCase{"At100", nullptr, 100},
      TimingCase{"At25", "application/x-chmm-visual, framerate=(fraction)25/1", 25});
}
std::string RateName(const ::testing::TestParamInfo<TimingCase>& info) { return info.param.name; }

// What the library gives for the frames `f` in one piece, with the test bundle's recogniser and
// ph-vi-chmm (its visual mixtures merged when asked): what the element must reproduce.
chmm::SegmentResult LibraryConversion(const std::vector<float>& f, bool merge_visual = false) {
  const chmm::Bundle bundle = chmm::LoadBundle(BundleDir());
  const chmm::Recognizer recognizer(bundle.recognition, bundle.Bigram(), bundle.Pronunciations());
  chmm::AvModel system = bundle.System("ph-vi-chmm");
  if (merge_visual) chmm::MergeAvMixtures(&system, chmm::Feature::kVisual);
  const Eigen::MatrixXf audio =
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
          f.data(), NumFrames(f), kAudioDim);
  return chmm::ConvertUtterance(system, recognizer, audio, chmm::StreamConverterOptions());
}

class ChmmConvertTiming : public ChmmConvertTest,
                          public ::testing::WithParamInterface<TimingCase> {};

// One segment (shorter than max-segment-duration): what the element gives is ConvertUtterance on
// the whole input, every frame at 100/1, every fourth at 25/1, from the first buffer's PTS.
TEST_P(ChmmConvertTiming, OneBufferPerFrameFromANonZeroBase) {
  const TimingCase& c = GetParam();
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get(), c.downstream);
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);
  const GstClockTime base = 12 * GST_SECOND + 345 * GST_MSECOND;

  Push(h.get(), f, base);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u) << "a segment waits for its end";
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  const int step = 100 / c.fps;
  ASSERT_EQ(static_cast<int64_t>(out.size()), (n + step - 1) / step);
  ExpectRun(out, base, c.fps);

  // The library on the same frames.
  const chmm::SegmentResult want = LibraryConversion(f);
  for (size_t j = 0; j < out.size(); j++) {
    const int64_t t = static_cast<int64_t>(j) * step;
    for (int i = 0; i < kVisualDim; i++) ASSERT_EQ(out[j].values[i], want.visual(t, i)) << j;
    for (int v = 0; v < chmm::NumVisemes(); v++) {
      ASSERT_EQ(out[j].posteriors[v], want.viseme_posteriors(t, v)) << j;
    }
  }
  // The energy term for jaw selection: E (column 12) over the five frames centred on each.
  std::vector<float> e100;
  for (int64_t t = 0; t < n; t++) e100.push_back(f[static_cast<size_t>(t) * kAudioDim + 12]);
  const std::vector<float> energy =
      chmm::EnergyAtRate(e100, static_cast<int64_t>(out.size()), step);
  for (size_t j = 0; j < out.size(); j++) {
    ASSERT_TRUE(out[j].has_energy) << j;
    EXPECT_NEAR(out[j].energy, energy[j], 1e-4) << j;
  }

  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(msgs[0].start, base);
  EXPECT_EQ(msgs[0].end, base + n * kFrame);
}

INSTANTIATE_TEST_SUITE_P(Rates, ChmmConvertTiming, BothRates(), RateName);

TEST_F(ChmmConvertTest, WithoutTimestampsTheRunStartsAtTheSegmentStart) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  PushSegment(h.get(), 5 * GST_SECOND);
  const std::vector<float> f = Features(kBinBlue);
  Push(h.get(), f, GST_CLOCK_TIME_NONE);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), NumFrames(f));
  ExpectRun(out, 5 * GST_SECOND, 100);
}

// --- Segments and their messages ----------------------------------------------------------------

TEST_F(ChmmConvertTest, SegmentMessageDescribesTheSegment) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);
  const GstClockTime base = 2 * GST_SECOND;
  PushSegment(h.get(), GST_SECOND);
  Push(h.get(), f, base);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));

  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_EQ(msgs.size(), 1u);
  const SegmentMessage& m = msgs[0];
  EXPECT_EQ(m.start, base);
  EXPECT_EQ(m.end, base + n * kFrame);
  EXPECT_EQ(m.running_time, base - GST_SECOND);
  EXPECT_EQ(m.stream_time, base);
  EXPECT_EQ(m.system, "ph-vi-chmm");
  EXPECT_TRUE(std::isfinite(m.log_likelihood));
  EXPECT_GE(m.iterations, 1);
  EXPECT_LE(m.iterations, 10);

  // The recognised phonemes are the spoken ones, tiling the segment.
  EXPECT_EQ(NonSilence(m.phones), (std::vector<std::string>{"B", "IH", "N", "B", "L", "UW"}));
  for (const auto* units : {&m.phones, &m.visemes}) {
    ASSERT_FALSE(units->empty());
    EXPECT_EQ(units->front().start, m.start);
    EXPECT_EQ(units->back().end, m.end);
    for (size_t i = 0; i < units->size(); i++) {
      EXPECT_LT((*units)[i].start, (*units)[i].end);
      EXPECT_EQ(((*units)[i].start - base) % kFrame, 0u);
      if (i > 0) {
        EXPECT_EQ((*units)[i].start, (*units)[i - 1].end);
      }
    }
  }
  for (const Unit& u : m.phones) EXPECT_GE(chmm::PhonemeIndex(u.label), 0) << u.label;
  for (const Unit& u : m.visemes) {
    bool known = false;
    for (const std::string& v : chmm::Visemes()) known |= v == u.label;
    EXPECT_TRUE(known) << u.label;
  }
  // The meta's most probable viseme is the message's viseme at that frame.
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n);
  for (const Unit& u : m.visemes) {
    for (guint64 t = u.start; t < u.end; t += kFrame) {
      EXPECT_EQ(chmm::Visemes()[out[(t - base) / kFrame].viseme], u.label) << t;
    }
  }
  // timings-json: TimingsJson of the units, in seconds from the segment's PTS.
  EXPECT_NE(m.json.find("\"phones\""), std::string::npos) << m.json;
  EXPECT_NE(m.json.find("\"visemes\""), std::string::npos) << m.json;
  EXPECT_NE(m.json.find("\"B\""), std::string::npos) << m.json;
  std::vector<chmm::TimedUnit> phones, visemes;
  for (const Unit& u : m.phones) {
    phones.push_back({chmm::PhonemeIndex(u.label), static_cast<int>((u.start - base) / kFrame),
                      static_cast<int>((u.end - base) / kFrame)});
  }
  for (const Unit& u : m.visemes) {
    int id = 0;
    while (chmm::Visemes()[id] != u.label) id++;
    visemes.push_back({id, static_cast<int>((u.start - base) / kFrame),
                       static_cast<int>((u.end - base) / kFrame)});
  }
  EXPECT_EQ(m.json, chmm::TimingsJson(phones, visemes, 2.0));
}

TEST_F(ChmmConvertTest, ViterbiOnlyRunsNoIteration) {
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "viterbi-only", TRUE, nullptr);
  GstPtr<GstHarness> h = Harness(el.get());
  Push(h.get(), Features(kBinBlue));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(msgs[0].iterations, 0);
  EXPECT_EQ(static_cast<int64_t>(PullAll(h.get()).size()), NumFrames(Features(kBinBlue)));
}

// merge-visual-mixtures: the library's conversion with the system's visual GMMs merged.
TEST_F(ChmmConvertTest, MergeVisualMixturesConvertsWithTheMergedModel) {
  GstPtr<GstElement> el = Element();
  gboolean merge = TRUE;
  g_object_get(el.get(), "merge-visual-mixtures", &merge, nullptr);
  EXPECT_FALSE(merge);
  g_object_set(el.get(), "merge-visual-mixtures", TRUE, nullptr);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);
  Push(h.get(), f);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n);
  const chmm::SegmentResult want = LibraryConversion(f, /*merge_visual=*/true);
  for (size_t t = 0; t < out.size(); t++) {
    for (int i = 0; i < kVisualDim; i++) ASSERT_EQ(out[t].values[i], want.visual(t, i)) << t;
  }
}

TEST_F(ChmmConvertTest, PostMessagesFalsePostsNone) {
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "post-messages", FALSE, nullptr);
  GstPtr<GstHarness> h = Harness(el.get());
  Push(h.get(), Features(kBinBlue));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  EXPECT_TRUE(Messages().empty());
  EXPECT_EQ(static_cast<int64_t>(PullAll(h.get()).size()), NumFrames(Features(kBinBlue)));
}

class ChmmConvertDrain : public ChmmConvertTest,
                         public ::testing::WithParamInterface<TimingCase> {};

// Several segments of at most 2 s: frames go out as segments complete, the rest at EOS; every
// input frame (every fourth at 25/1) comes out once, and the segments tile the run.
TEST_P(ChmmConvertDrain, EosDrainsEveryFrame) {
  const TimingCase& c = GetParam();
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "max-segment-duration", 2 * GST_SECOND, nullptr);
  GstPtr<GstHarness> h = Harness(el.get(), c.downstream);
  const std::vector<float> f = Repeat(3);
  const int64_t n = NumFrames(f);
  ASSERT_GT(n, 600);
  ASSERT_NE(n % 4, 0) << "the test wants a partial video frame at the end";
  const GstClockTime base = 3 * GST_SECOND;

  Push(h.get(), f, base);
  const guint before_eos = gst_harness_buffers_received(h.get());
  EXPECT_GT(before_eos, 0u) << "complete segments go out before EOS";
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  const int step = 100 / c.fps;
  EXPECT_EQ(static_cast<int64_t>(out.size()), (n + step - 1) / step);
  EXPECT_LT(before_eos, out.size());
  ExpectRun(out, base, c.fps);

  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_GE(msgs.size(), 3u);
  EXPECT_EQ(msgs.front().start, base);
  EXPECT_EQ(msgs.back().end, base + n * kFrame);
  for (size_t i = 0; i < msgs.size(); i++) {
    EXPECT_LE(msgs[i].end - msgs[i].start, 2 * GST_SECOND);
    if (i > 0) {
      EXPECT_EQ(msgs[i].start, msgs[i - 1].end);
    }
  }
  // The EOS event itself follows the frames.
  bool eos = false;
  while (GstEvent* e = gst_harness_try_pull_event(h.get())) {
    eos |= GST_EVENT_TYPE(e) == GST_EVENT_EOS;
    gst_event_unref(e);
  }
  EXPECT_TRUE(eos);
}

INSTANTIATE_TEST_SUITE_P(Rates, ChmmConvertDrain, BothRates(), RateName);

TEST_F(ChmmConvertTest, GapAndDiscontEndTheRun) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);

  Push(h.get(), f, 0);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_gap(n * kFrame, GST_SECOND)));
  std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n) << "the GAP drains";
  ExpectRun(out, 0, 100);

  // A timestamp jump starts a new run too: the first one goes out, the second one at EOS.
  const GstClockTime second = 10 * GST_SECOND;
  Push(h.get(), f, second);
  Push(h.get(), f, 20 * GST_SECOND);
  out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n);
  ExpectRun(out, second, 100);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n);
  ExpectRun(out, 20 * GST_SECOND, 100);
  EXPECT_EQ(Messages().size(), 3u);
}

TEST_F(ChmmConvertTest, FlushDropsTheBufferedFrames) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);

  Push(h.get(), f, 0);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_start()));
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_flush_stop(TRUE)));
  PushSegment(h.get(), 0);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u);

  const std::vector<float> g = Features(kSetNow, 9);
  const GstClockTime base = 20 * GST_SECOND;
  Push(h.get(), g, base);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), NumFrames(g)) << "of " << n << " + " << NumFrames(g);
  ExpectRun(out, base, 100);
  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(msgs[0].start, base);
  EXPECT_EQ(NonSilence(msgs[0].phones), (std::vector<std::string>{"S", "EH", "T", "N", "AW"}));
}

// --- Known-transcript mode ----------------------------------------------------------------------

TEST_F(ChmmConvertTest, TextAlignsTheWholeStreamAtEos) {
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "text", "Bin blue", "max-segment-duration", GST_SECOND, nullptr);
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f = Features(kBinBlue);
  const int64_t n = NumFrames(f);
  ASSERT_GT(n, 100) << "longer than a segment: only the text mode holds it whole";

  Push(h.get(), f, GST_SECOND);
  EXPECT_EQ(gst_harness_buffers_received(h.get()), 0u);
  ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
  const std::vector<OutFrame> out = PullAll(h.get());
  ASSERT_EQ(static_cast<int64_t>(out.size()), n);
  ExpectRun(out, GST_SECOND, 100);
  const std::vector<SegmentMessage> msgs = Messages();
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(NonSilence(msgs[0].phones), (std::vector<std::string>{"B", "IH", "N", "B", "L", "UW"}));
  EXPECT_EQ(msgs[0].start, GST_SECOND);
  EXPECT_EQ(msgs[0].end, GST_SECOND + n * kFrame);

  // Its latency is the stream's length: a live upstream gets no answer.
  GstPtr<GstQuery> q(gst_query_new_latency());
  EXPECT_FALSE(gst_pad_peer_query(h->sinkpad, q.get()));
}

TEST_F(ChmmConvertTest, TextWithAnUnknownWordFailsToStart) {
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "text", "bin green", nullptr);
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_NE(text.find("green"), std::string::npos) << text;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

// --- Latency ------------------------------------------------------------------------------------

TEST_F(ChmmConvertTest, ReportsTheSegmentAsLatency) {
  {
    GstPtr<GstElement> el = Element();
    GstPtr<GstHarness> h = Harness(el.get());
    // The harness upstream is live with no latency; a frame may wait for 799 more frames.
    EXPECT_EQ(gst_harness_query_latency(h.get()), 799 * kFrame);
    GstPtr<GstQuery> q(gst_query_new_latency());
    ASSERT_TRUE(gst_pad_peer_query(h->sinkpad, q.get()));
    gboolean live = FALSE;
    GstClockTime min = 0, max = 0;
    gst_query_parse_latency(q.get(), &live, &min, &max);
    EXPECT_TRUE(live);
    EXPECT_EQ(min, 799 * kFrame);
    EXPECT_FALSE(GST_CLOCK_TIME_IS_VALID(max));
  }
  {
    GstPtr<GstElement> el = Element();
    g_object_set(el.get(), "max-segment-duration", 2 * GST_SECOND, nullptr);
    GstPtr<GstHarness> h = Harness(el.get());
    gst_harness_set_upstream_latency(h.get(), 65 * GST_MSECOND);
    EXPECT_EQ(gst_harness_query_latency(h.get()), 65 * GST_MSECOND + 199 * kFrame);
  }
}

// --- Errors -------------------------------------------------------------------------------------

TEST_F(ChmmConvertTest, NanInputIsADecodeError) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  std::vector<float> f = Features(kBinBlue);
  Push(h.get(), std::vector<float>(f.begin(), f.begin() + 20 * kAudioDim), 0);
  f[3 * kAudioDim + 5] = std::numeric_limits<float>::quiet_NaN();
  GstBuffer* buf = MakeBuffer(f.data(), 10 * kAudioDim);
  GST_BUFFER_PTS(buf) = 20 * kFrame;
  EXPECT_EQ(gst_harness_push(h.get(), buf), GST_FLOW_ERROR);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_STREAM_ERROR);
  EXPECT_EQ(code, GST_STREAM_ERROR_DECODE);
  EXPECT_NE(text.find("NaN or infinite"), std::string::npos) << text;
  EXPECT_NE(text.find("frame 3"), std::string::npos) << text;

  f[3 * kAudioDim + 5] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(f.data(), 10 * kAudioDim)), GST_FLOW_ERROR);
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(code, GST_STREAM_ERROR_DECODE);
}

TEST_F(ChmmConvertTest, PartialFrameIsADecodeError) {
  GstPtr<GstElement> el = Element();
  GstPtr<GstHarness> h = Harness(el.get());
  const std::vector<float> f(kAudioDim + 3, 0.5f);
  EXPECT_EQ(gst_harness_push(h.get(), MakeBuffer(f.data(), f.size())), GST_FLOW_ERROR);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(code, GST_STREAM_ERROR_DECODE);
  EXPECT_NE(text.find("not whole frames of 39 floats"), std::string::npos) << text;
}

struct BundleCase {
  const char* name;
  // Makes the bundle folder to load; returns its path ("" = leave the property unset).
  std::string (*make)();
  const char* expect;  // in the message
};

void PrintTo(const BundleCase& c, std::ostream* os) { *os << c.name; }

std::string MissingBundle() { return chmm::test::TempDir() + "/no-such.bundle"; }

std::string CorruptBundle() {
  const std::string dir = chmm::test::TempDir() + "/corrupt.bundle";
  fs::remove_all(dir);
  fs::copy(BundleDir(), dir, fs::copy_options::recursive);
  std::string bytes = chmm::ReadFileBytes(dir + "/ph-vi-chmm.avm");
  bytes[bytes.size() / 2] ^= 0x20;
  std::ofstream(dir + "/ph-vi-chmm.avm", std::ios::binary | std::ios::trunc) << bytes;
  return dir;
}

std::string NoBundle() { return ""; }

class ChmmConvertBundle : public ChmmConvertTest,
                          public ::testing::WithParamInterface<BundleCase> {};

TEST_P(ChmmConvertBundle, ThatDoesNotLoadFailsGoingToReady) {
  const BundleCase& c = GetParam();
  const std::string path = c.make();
  GstPtr<GstElement> el(gst_element_factory_make("chmmconvert", nullptr));
  ASSERT_TRUE(el);
  if (!path.empty()) g_object_set(el.get(), "bundle", path.c_str(), nullptr);
  WatchBus(el.get());
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_READY), GST_STATE_CHANGE_FAILURE);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_RESOURCE_ERROR);
  if (!path.empty()) {
    EXPECT_EQ(code, GST_RESOURCE_ERROR_OPEN_READ);
    EXPECT_EQ(text.rfind("Failed to load bundle " + path + ": ", 0), 0u) << text;
  }
  EXPECT_NE(text.find(c.expect), std::string::npos) << text;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

INSTANTIATE_TEST_SUITE_P(
    Bundles, ChmmConvertBundle,
    ::testing::Values(BundleCase{"Missing", MissingBundle, "not a folder"},
                      BundleCase{"Corrupt", CorruptBundle, "ph-vi-chmm.avm: checksum mismatch"},
                      BundleCase{"Unset", NoBundle, "set the bundle property"}),
    [](const auto& info) { return std::string(info.param.name); });

TEST_F(ChmmConvertTest, UnknownSystemListsTheBundlesSystems) {
  GstPtr<GstElement> el = Element();
  g_object_set(el.get(), "system", "ph-nn", nullptr);
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_EQ(domain, GST_LIBRARY_ERROR);
  EXPECT_EQ(code, GST_LIBRARY_ERROR_SETTINGS);
  EXPECT_EQ(text, "Unknown system \"ph-nn\": the bundle " + BundleDir() +
                      " has ph-hmm, ph-mshmm, ph-fhmm, ph-vi-fhmm, ph-chmm, ph-vi-chmm");
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

TEST_F(ChmmConvertTest, EverySystemOfTheBundleConverts) {
  for (const chmm::SystemSpec& spec : chmm::TableSystems()) {
    SCOPED_TRACE(spec.name);
    GstPtr<GstElement> el = Element();
    g_object_set(el.get(), "system", spec.name.c_str(), nullptr);
    GstPtr<GstHarness> h = Harness(el.get());
    GstPtr<GstCaps> caps(gst_pad_get_current_caps(h->sinkpad));
    ASSERT_TRUE(caps);
    EXPECT_STREQ(gst_structure_get_string(gst_caps_get_structure(caps.get(), 0), "system"),
                 spec.name.c_str());
    const std::vector<float> f = Features(kBinBlue);
    Push(h.get(), f);
    ASSERT_TRUE(PushEvent(h.get(), gst_event_new_eos()));
    const std::vector<OutFrame> out = PullAll(h.get());
    ASSERT_EQ(static_cast<int64_t>(out.size()), NumFrames(f));
    ExpectRun(out, 0, 100);
    const std::vector<SegmentMessage> msgs = Messages();
    ASSERT_EQ(msgs.size(), 1u);
    EXPECT_EQ(msgs[0].system, spec.name);
  }
}

TEST_F(ChmmConvertTest, GridGrammarWithoutGridWordsFailsToStart) {
  GstPtr<GstElement> el = Element();
  gst_util_set_object_arg(G_OBJECT(el.get()), "grammar", "grid-words");
  EXPECT_EQ(gst_element_set_state(el.get(), GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
  GQuark domain;
  gint code;
  std::string text;
  ASSERT_TRUE(PopErrorCode(&domain, &code, &text));
  EXPECT_EQ(source_, GST_ELEMENT_NAME(el.get()));
  EXPECT_NE(text.find("Could not set up the A/V conversion"), std::string::npos) << text;
  gst_element_set_state(el.get(), GST_STATE_NULL);
}

}  // namespace
