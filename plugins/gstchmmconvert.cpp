/* GStreamer
 * Copyright (C) 2026 The chmm authors
 *
 * This library is free software; you can redistribute it and/or
 * modify it under the terms of the GNU Library General Public
 * License as published by the Free Software Foundation; either
 * version 2 of the License, or (at your option) any later version.
 *
 * This library is distributed in the hope that it will be useful,
 * but WITHOUT ANY WARRANTY; without even the implied warranty of
 * MERCHANTABILITY or FITNESS FOR A PARTICULAR PURPOSE.  See the GNU
 * Library General Public License for more details.
 *
 * You should have received a copy of the GNU Library General Public
 * License along with this library; if not, write to the
 * Free Software Foundation, Inc., 51 Franklin St, Fifth Floor,
 * Boston, MA 02110-1301, USA.
 */

// The launch line stays on one line, to be copied as it is.
// clang-format off
/**
 * SECTION:element-chmmconvert
 * @title: chmmconvert
 * @short_description: A/V conversion: visual parameters and visemes from audio features
 *
 * chmmconvert is the paper's A/V converter (Xie & Liu 2007, Sec. 4, Fig. 6): from the audio
 * chain's features (mfccextract's `application/x-chmm-features`, 100 frames a second) it
 * recognises the phonemes with the bundle's recognition model, then finds the visual parameters
 * (eigenmouth coefficients) that maximise the likelihood of the audio and themselves under one of
 * the bundle's trained systems (#GstChmmConvert:system, the coupled HMM with viseme states by
 * default), by EM. It wraps chmm::StreamConverter: frames are converted in segments of at most
 * #GstChmmConvert:max-segment-duration, cut inside pauses.
 *
 * The output is `application/x-chmm-visual`: one buffer per frame of `dimension` 32-bit floats
 * (the bundle's eigenmouth coefficients), at 100/1 or, when downstream asks for it, 25/1 (every
 * fourth frame: video frame k is audio frame 4k). Every buffer carries a #GstChmmVisemeMeta with
 * the frame's viseme posteriors. Every segment posts an element message `chmmconvert-segment`
 * with its recognised phonemes and visemes, their times, and the conversion's figures.
 *
 * With #GstChmmConvert:text set, the phonemes are not recognised but aligned to the given
 * transcript, and the whole stream is converted at once at EOS.
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 -m filesrc location=sentence.mkv ! decodebin3 ! audioconvert ! audioresample ! mfccextract ! chmmconvert bundle=grid-s1.bundle ! fakesink
 * ]| Converts the sound track of sentence.mkv and prints the recognised phonemes and visemes.
 */
// clang-format on

#include "gstchmmconvert.h"

#include <chmm/bundle.h>
#include <chmm/recognizer.h>
#include <chmm/stream_converter.h>
#include <chmm/units.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <deque>
#include <exception>
#include <memory>
#include <string>
#include <vector>

#include "gstchmmmeta.h"

GST_DEBUG_CATEGORY_STATIC(gst_chmm_convert_debug);
#define GST_CAT_DEFAULT gst_chmm_convert_debug

// The property defaults are StreamConverterOptions' own, so that they live in one place.
static const chmm::StreamConverterOptions kDefaults;

// Input and conversion run at the audio frame rate (MfccOptions' 10 ms shift); 25/1 output
// samples every kVideoStep-th frame (chmm/resample.h).
static constexpr int kFrameRate = 100;
static constexpr int kVideoRate = 25;
static constexpr int kVideoStep = kFrameRate / kVideoRate;
// The energy term E in an MFCC_E_D_A frame: after c1..c12 (chmm::MfccOptions' static part).
static constexpr int kEnergyColumn = 12;

#define DEFAULT_SYSTEM "ph-vi-chmm"
#define DEFAULT_GRAMMAR GST_CHMM_CONVERT_GRAMMAR_PHONE_LOOP
#define DEFAULT_POST_MESSAGES TRUE
// The segment bounds: at most an hour, as the recogniser decodes a whole segment at once.
#define MIN_SEGMENT_DURATION (GST_SECOND)
#define MAX_SEGMENT_DURATION (3600 * GST_SECOND)

enum {
  PROP_0,
  PROP_BUNDLE,
  PROP_SYSTEM,
  PROP_MAX_ITERATIONS,
  PROP_TOLERANCE,
  PROP_MAX_SEGMENT_DURATION,
  PROP_GRAMMAR,
  PROP_VITERBI_ONLY,
  PROP_MERGE_VISUAL_MIXTURES,
  PROP_TEXT,
  PROP_POST_MESSAGES,
};

static GstStaticPadTemplate sink_template = GST_STATIC_PAD_TEMPLATE(
    "sink", GST_PAD_SINK, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("application/x-chmm-features, format = (string) F32LE, "
                    "dimension = (int) [ 1, MAX ], framerate = (fraction) 100/1"));

static GstStaticPadTemplate src_template = GST_STATIC_PAD_TEMPLATE(
    "src", GST_PAD_SRC, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("application/x-chmm-visual, format = (string) F32LE, "
                    "dimension = (int) [ 1, MAX ], framerate = (fraction) { 100/1, 25/1 }"));

GType gst_chmm_convert_grammar_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_CHMM_CONVERT_GRAMMAR_PHONE_LOOP, "Phone loop weighted by the bundle's phone bigram",
       "phone-loop"},
      {GST_CHMM_CONVERT_GRAMMAR_GRID_WORDS, "GRID's sentence grammar over the bundle's dictionary",
       "grid-words"},
      {0, nullptr, nullptr},
  };

  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstChmmConvertGrammar", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

struct GstChmmConvertSettings {
  std::string bundle;
  std::string system = DEFAULT_SYSTEM;
  int max_iterations = kDefaults.conversion.max_iterations;
  double tolerance = kDefaults.conversion.tolerance;
  guint64 max_segment_duration =
      gst_util_uint64_scale_int(kDefaults.max_segment, GST_SECOND, kFrameRate);
  GstChmmConvertGrammar grammar = DEFAULT_GRAMMAR;
  bool viterbi_only = kDefaults.viterbi_only;
  bool merge_visual_mixtures = false;
  bool has_text = false;  // text is NULL
  std::string text;
  bool post_messages = DEFAULT_POST_MESSAGES;
};

// Everything C++ the element owns, behind the one pointer made in init and deleted in finalize.
struct GstChmmConvertState {
  // Property values; GST_OBJECT_LOCK guards them.
  GstChmmConvertSettings props;

  // The bundle, from NULL->READY (reloaded at READY->PAUSED if the property changed meanwhile)
  // to READY->NULL. Caps queries read it from other threads: it is replaced only in state changes.
  std::unique_ptr<chmm::Bundle> bundle;
  std::string bundle_path;
  chmm::PhoneBigram bigram;
  chmm::Dictionary dictionary;

  // Made at READY->PAUSED from a snapshot of the properties; they refer to the bundle.
  GstChmmConvertSettings run;  // the snapshot
  const chmm::AvModel* system = nullptr;
  std::unique_ptr<chmm::AvModel> merged;  // the system with one Gaussian a visual state, if asked
  std::unique_ptr<chmm::Recognizer> recognizer;
  std::unique_ptr<chmm::StreamConverter> converter;
  chmm::StreamConverterOptions opts;
  std::vector<chmm::PhonemeId> labels;  // known-transcript mode (run.has_text)
  std::atomic<int> latency_frames{-1};  // the converter's, once made; read by latency queries

  // Streaming state: the streaming thread's, and the state changes' while the pads are inactive.
  bool have_caps = false;  // input caps checked
  gint fps_n = 0;          // negotiated output rate; 0 before
  gint fps_d = 1;
  GstSegment segment;
  // A run is the frames since the last start, segment, flush, discontinuity or gap: its frame i
  // is at base + i * 10 ms. need_base: the next buffer's PTS (else fallback_base) becomes base.
  bool need_base = true;
  GstClockTime base = 0;
  GstClockTime fallback_base = 0;
  bool discont = true;         // the next output buffer carries DISCONT
  int64_t run_frames = 0;      // input frames in this run
  std::vector<float> frames;   // one input buffer's frames
  std::vector<float> pending;  // known-transcript mode: every frame of the run, until EOS
  // The energy term of the run's frames from energy_start on, for the metas' energy (jaw
  // selection); frames before the last segment's end less two are let go.
  std::deque<float> energy;
  int64_t energy_start = 0;

  // The meta's energy of run frame i: the mean of the five frames centred on it that are held.
  bool EnergyAt(int64_t i, float* e) const {
    const int64_t lo = std::max(i - 2, energy_start),
                  hi = std::min<int64_t>(i + 2, energy_start + static_cast<int64_t>(energy.size()) - 1);
    if (lo > hi) return false;
    double sum = 0;
    for (int64_t t = lo; t <= hi; ++t) sum += energy[static_cast<size_t>(t - energy_start)];
    *e = static_cast<float>(sum / static_cast<double>(hi - lo + 1));
    return true;
  }

  GstClockTime FrameTime(int64_t frame) const {
    return base + gst_util_uint64_scale(static_cast<guint64>(frame), GST_SECOND, kFrameRate);
  }
  // A new run: the converter forgets its frames, the next buffer sets the base.
  void Restart(GstClockTime fallback) {
    if (converter) converter->Reset();
    pending.clear();
    energy.clear();
    energy_start = 0;
    run_frames = 0;
    need_base = true;
    fallback_base = fallback;
    discont = true;
  }
};

struct _GstChmmConvert {
  GstElement parent;

  GstPad* sinkpad;
  GstPad* srcpad;

  GstChmmConvertState* state;
};

#define gst_chmm_convert_parent_class parent_class
G_DEFINE_TYPE(GstChmmConvert, gst_chmm_convert, GST_TYPE_ELEMENT);
GST_ELEMENT_REGISTER_DEFINE(chmmconvert, "chmmconvert", GST_RANK_NONE, GST_TYPE_CHMM_CONVERT);

static void gst_chmm_convert_finalize(GObject* object);
static void gst_chmm_convert_set_property(GObject* object, guint prop_id, const GValue* value,
                                          GParamSpec* pspec);
static void gst_chmm_convert_get_property(GObject* object, guint prop_id, GValue* value,
                                          GParamSpec* pspec);
static GstStateChangeReturn gst_chmm_convert_change_state(GstElement* element,
                                                          GstStateChange transition);
static GstFlowReturn gst_chmm_convert_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer);
static gboolean gst_chmm_convert_sink_event(GstPad* pad, GstObject* parent, GstEvent* event);
static gboolean gst_chmm_convert_sink_query(GstPad* pad, GstObject* parent, GstQuery* query);
static gboolean gst_chmm_convert_src_query(GstPad* pad, GstObject* parent, GstQuery* query);

static void gst_chmm_convert_class_init(GstChmmConvertClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  const GParamFlags flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                     GST_PARAM_MUTABLE_READY);
  const GstChmmConvertSettings defaults;

  GST_DEBUG_CATEGORY_INIT(gst_chmm_convert_debug, "chmmconvert", 0, "A/V conversion");

  gobject_class->set_property = gst_chmm_convert_set_property;
  gobject_class->get_property = gst_chmm_convert_get_property;
  gobject_class->finalize = gst_chmm_convert_finalize;

  /**
   * GstChmmConvert:bundle:
   *
   * Path of the model bundle folder (chmm-train's output: appearance model, recognition model,
   * trained systems, dictionary, phone bigram). Loaded and checked at NULL->READY; a bundle that
   * does not load fails the state change.
   */
  g_object_class_install_property(
      gobject_class, PROP_BUNDLE,
      g_param_spec_string("bundle", "Model bundle", "Path of the model bundle folder", nullptr,
                          flags));
  /**
   * GstChmmConvert:system:
   *
   * The bundle's system that does the A/V conversion, one of the paper's Table 2 (ph-hmm,
   * ph-mshmm, ph-fhmm, ph-vi-fhmm, ph-chmm, ph-vi-chmm) that the bundle holds.
   */
  g_object_class_install_property(
      gobject_class, PROP_SYSTEM,
      g_param_spec_string("system", "System", "The bundle's system for the A/V conversion",
                          DEFAULT_SYSTEM, flags));
  /**
   * GstChmmConvert:max-iterations:
   *
   * Most EM iterations of the conversion per segment; 0 keeps the initial estimate (the mixture
   * centres of the recognised visual states).
   */
  g_object_class_install_property(
      gobject_class, PROP_MAX_ITERATIONS,
      g_param_spec_int("max-iterations", "Maximum iterations",
                       "Most EM iterations of the conversion per segment", 0, 1000,
                       defaults.max_iterations, flags));
  /**
   * GstChmmConvert:tolerance:
   *
   * The EM iteration stops when the RMS change of the estimate falls below tolerance times the
   * RMS of the estimate.
   */
  g_object_class_install_property(
      gobject_class, PROP_TOLERANCE,
      g_param_spec_double("tolerance", "Tolerance",
                          "Relative RMS change of the estimate that stops the EM iteration", 0.0,
                          G_MAXDOUBLE, defaults.tolerance, flags));
  /**
   * GstChmmConvert:max-segment-duration:
   *
   * Longest segment, in nanoseconds: frames wait until this much audio is buffered, then the
   * buffer is cut in a pause and converted. Bounds the memory and the latency.
   */
  g_object_class_install_property(
      gobject_class, PROP_MAX_SEGMENT_DURATION,
      g_param_spec_uint64("max-segment-duration", "Maximum segment duration",
                          "Longest segment converted at once (ns); sets the latency",
                          MIN_SEGMENT_DURATION, MAX_SEGMENT_DURATION, defaults.max_segment_duration,
                          flags));
  /**
   * GstChmmConvert:grammar:
   *
   * The recognition network: a phone loop (any language's speech) or GRID's sentence grammar
   * (GRID-style commands only).
   */
  g_object_class_install_property(
      gobject_class, PROP_GRAMMAR,
      g_param_spec_enum("grammar", "Grammar", "The recognition network",
                        GST_TYPE_CHMM_CONVERT_GRAMMAR, defaults.grammar, flags));
  /**
   * GstChmmConvert:viterbi-only:
   *
   * No EM: each frame takes the mixture centre of its visual state on the recognised path (the
   * Viterbi single-state baseline of the paper's Sec. 4).
   */
  g_object_class_install_property(
      gobject_class, PROP_VITERBI_ONLY,
      g_param_spec_boolean("viterbi-only", "Viterbi only",
                           "Mixture centres of the recognised states, no EM (Sec. 4 baseline)",
                           defaults.viterbi_only, flags));
  /**
   * GstChmmConvert:merge-visual-mixtures:
   *
   * Convert with each visual state's mixture replaced by one Gaussian of the same mean and
   * variance. The EM iteration then stops seeking the nearest mixture component, and the visual
   * chain follows the audio more; on GRID's validation split this raised the ACC of every system
   * with a visual stream (docs/results.md).
   */
  g_object_class_install_property(
      gobject_class, PROP_MERGE_VISUAL_MIXTURES,
      g_param_spec_boolean("merge-visual-mixtures", "Merge visual mixtures",
                           "Convert with one Gaussian a visual state (moment-matched)", FALSE,
                           flags));
  /**
   * GstChmmConvert:text:
   *
   * The transcript of the whole stream (words as the bundle's dictionary spells them). When set,
   * the phonemes are aligned to it instead of recognised, and the element holds every frame
   * until EOS, then converts the stream in one piece: memory grows with the stream's length.
   */
  g_object_class_install_property(
      gobject_class, PROP_TEXT,
      g_param_spec_string("text", "Transcript",
                          "Known transcript of the whole stream (buffers it until EOS)", nullptr,
                          flags));
  /**
   * GstChmmConvert:post-messages:
   *
   * Post a `chmmconvert-segment` element message for every converted segment.
   */
  g_object_class_install_property(
      gobject_class, PROP_POST_MESSAGES,
      g_param_spec_boolean("post-messages", "Post messages",
                           "Post an element message for every converted segment",
                           DEFAULT_POST_MESSAGES,
                           static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                    GST_PARAM_MUTABLE_PLAYING)));

  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "Coupled-HMM A/V converter", "Filter/Converter/Audio",
      "Converts audio features into visual parameters and visemes with a trained AV model "
      "(Xie & Liu 2007)",
      "The chmm authors");

  element_class->change_state = GST_DEBUG_FUNCPTR(gst_chmm_convert_change_state);

  gst_type_mark_as_plugin_api(GST_TYPE_CHMM_CONVERT_GRAMMAR, static_cast<GstPluginAPIFlags>(0));
  // So that an application can look the meta up by name as soon as the element exists.
  gst_chmm_viseme_meta_get_info();
}

static void gst_chmm_convert_init(GstChmmConvert* self) {
  self->state = new GstChmmConvertState();
  gst_segment_init(&self->state->segment, GST_FORMAT_TIME);

  self->sinkpad = gst_pad_new_from_static_template(&sink_template, "sink");
  gst_pad_set_chain_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_chmm_convert_chain));
  gst_pad_set_event_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_chmm_convert_sink_event));
  gst_pad_set_query_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_chmm_convert_sink_query));
  gst_element_add_pad(GST_ELEMENT(self), self->sinkpad);

  self->srcpad = gst_pad_new_from_static_template(&src_template, "src");
  gst_pad_set_query_function(self->srcpad, GST_DEBUG_FUNCPTR(gst_chmm_convert_src_query));
  gst_element_add_pad(GST_ELEMENT(self), self->srcpad);
}

static void gst_chmm_convert_finalize(GObject* object) {
  GstChmmConvert* self = GST_CHMM_CONVERT(object);

  delete self->state;
  self->state = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_chmm_convert_set_property(GObject* object, guint prop_id, const GValue* value,
                                          GParamSpec* pspec) {
  GstChmmConvert* self = GST_CHMM_CONVERT(object);
  GstChmmConvertSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  if (prop_id != PROP_POST_MESSAGES && GST_STATE(self) > GST_STATE_READY) {
    GST_WARNING_OBJECT(self, "%s changed in %s: it takes effect at the next READY->PAUSED",
                       pspec->name, gst_element_state_get_name(GST_STATE(self)));
  }
  switch (prop_id) {
    case PROP_BUNDLE: {
      const gchar* s = g_value_get_string(value);
      p.bundle = s ? s : "";
      break;
    }
    case PROP_SYSTEM: {
      const gchar* s = g_value_get_string(value);
      p.system = s ? s : DEFAULT_SYSTEM;
      break;
    }
    case PROP_MAX_ITERATIONS:
      p.max_iterations = g_value_get_int(value);
      break;
    case PROP_TOLERANCE:
      p.tolerance = g_value_get_double(value);
      break;
    case PROP_MAX_SEGMENT_DURATION:
      p.max_segment_duration = g_value_get_uint64(value);
      break;
    case PROP_GRAMMAR:
      p.grammar = static_cast<GstChmmConvertGrammar>(g_value_get_enum(value));
      break;
    case PROP_VITERBI_ONLY:
      p.viterbi_only = g_value_get_boolean(value);
      break;
    case PROP_MERGE_VISUAL_MIXTURES:
      p.merge_visual_mixtures = g_value_get_boolean(value);
      break;
    case PROP_TEXT: {
      const gchar* s = g_value_get_string(value);
      p.has_text = s != nullptr;
      p.text = s ? s : "";
      break;
    }
    case PROP_POST_MESSAGES:
      p.post_messages = g_value_get_boolean(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_chmm_convert_get_property(GObject* object, guint prop_id, GValue* value,
                                          GParamSpec* pspec) {
  GstChmmConvert* self = GST_CHMM_CONVERT(object);
  const GstChmmConvertSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_BUNDLE:
      g_value_set_string(value, p.bundle.empty() ? nullptr : p.bundle.c_str());
      break;
    case PROP_SYSTEM:
      g_value_set_string(value, p.system.c_str());
      break;
    case PROP_MAX_ITERATIONS:
      g_value_set_int(value, p.max_iterations);
      break;
    case PROP_TOLERANCE:
      g_value_set_double(value, p.tolerance);
      break;
    case PROP_MAX_SEGMENT_DURATION:
      g_value_set_uint64(value, p.max_segment_duration);
      break;
    case PROP_GRAMMAR:
      g_value_set_enum(value, p.grammar);
      break;
    case PROP_VITERBI_ONLY:
      g_value_set_boolean(value, p.viterbi_only);
      break;
    case PROP_MERGE_VISUAL_MIXTURES:
      g_value_set_boolean(value, p.merge_visual_mixtures);
      break;
    case PROP_TEXT:
      g_value_set_string(value, p.has_text ? p.text.c_str() : nullptr);
      break;
    case PROP_POST_MESSAGES:
      g_value_set_boolean(value, p.post_messages);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static GstChmmConvertSettings gst_chmm_convert_get_settings(GstChmmConvert* self) {
  GST_OBJECT_LOCK(self);
  GstChmmConvertSettings s = self->state->props;
  GST_OBJECT_UNLOCK(self);
  return s;
}

// Runs f, turning any C++ exception into an element error: none may unwind into GStreamer's C.
template <typename F>
static bool gst_chmm_convert_guarded(GstChmmConvert* self, F&& f) {
  std::string what;
  try {
    f();
    return true;
  } catch (const std::exception& e) {
    what = e.what();
  } catch (...) {
    what = "unknown exception";
  }
  GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("A/V conversion failed: %s", what.c_str()), (nullptr));
  return false;
}

static int gst_chmm_convert_max_segment_frames(const GstChmmConvertSettings& s) {
  return static_cast<int>(gst_util_uint64_scale(s.max_segment_duration, kFrameRate, GST_SECOND));
}

// NULL->READY (and READY->PAUSED when the property changed in READY): the bundle and the parts of
// it the recogniser parses. On failure (error posted) the element keeps no bundle.
static bool gst_chmm_convert_load_bundle(GstChmmConvert* self, const std::string& path,
                                         const std::string& system) {
  GstChmmConvertState* st = self->state;

  st->bundle.reset();
  st->bundle_path.clear();
  if (path.empty()) {
    GST_ELEMENT_ERROR(self, RESOURCE, NOT_FOUND,
                      ("No bundle: set the bundle property to a model bundle folder"), (nullptr));
    return false;
  }
  try {
    // Only the system the element converts with is read (most of a bundle's bytes are the
    // other systems).
    chmm::BundleLoadOptions parts;
    parts.all_systems = false;
    parts.systems = {system};
    parts.appearance = false;
    auto bundle = std::make_unique<chmm::Bundle>(chmm::LoadBundle(path, parts));
    st->bigram = bundle->Bigram();
    st->dictionary = bundle->Pronunciations();
    st->bundle = std::move(bundle);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ,
                      ("Failed to load bundle %s: %s", path.c_str(), e.what()), (nullptr));
    return false;
  }
  st->bundle_path = path;
  GST_DEBUG_OBJECT(self, "bundle %s: %zu systems, audio_dim %d", path.c_str(),
                   st->bundle->systems.size(), st->bundle->recognition.audio_dim);
  return true;
}

// The bundle's system of that name, or nullptr.
static const chmm::AvModel* gst_chmm_convert_find_system(const chmm::Bundle& bundle,
                                                         const std::string& name) {
  for (const chmm::AvModel& m : bundle.systems) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

// READY->PAUSED: the recogniser and the converter, from a snapshot of the properties.
static bool gst_chmm_convert_start(GstChmmConvert* self) {
  GstChmmConvertState* st = self->state;
  const GstChmmConvertSettings s = gst_chmm_convert_get_settings(self);

  // Reloaded when the bundle changed, or the system did (READY) to one not loaded yet.
  const bool has = st->bundle && std::find(st->bundle->system_names.begin(),
                                           st->bundle->system_names.end(),
                                           s.system) != st->bundle->system_names.end();
  if (!st->bundle || st->bundle_path != s.bundle ||
      (has && !gst_chmm_convert_find_system(*st->bundle, s.system))) {
    if (!gst_chmm_convert_load_bundle(self, s.bundle, s.system)) return false;
  }
  const chmm::Bundle& bundle = *st->bundle;
  const chmm::AvModel* system = gst_chmm_convert_find_system(bundle, s.system);
  if (!system) {
    std::string names;
    for (const std::string& m : bundle.system_names) names += (names.empty() ? "" : ", ") + m;
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                      ("Unknown system \"%s\": the bundle %s has %s", s.system.c_str(),
                       st->bundle_path.c_str(), names.empty() ? "none" : names.c_str()),
                      (nullptr));
    return false;
  }
  if (system->visual_dim != bundle.visual_dim) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                      ("Bundle %s: system %s predicts %d visual values, the appearance model "
                       "has %d",
                       st->bundle_path.c_str(), s.system.c_str(), system->visual_dim,
                       bundle.visual_dim),
                      (nullptr));
    return false;
  }

  chmm::StreamConverterOptions opts;
  opts.conversion.max_iterations = s.max_iterations;
  opts.conversion.tolerance = s.tolerance;
  opts.recognizer.grammar = s.grammar == GST_CHMM_CONVERT_GRAMMAR_GRID_WORDS
                                ? chmm::RecognizerOptions::Grammar::kGridWords
                                : chmm::RecognizerOptions::Grammar::kPhoneLoop;
  opts.viterbi_only = s.viterbi_only;
  opts.max_segment = gst_chmm_convert_max_segment_frames(s);
  // A cut must leave a segment of min_segment frames on its left, so a short maximum (under
  // twice the default, 2 s) lowers the minimum to half of it rather than being refused.
  opts.min_segment = std::min(kDefaults.min_segment, opts.max_segment / 2);

  GST_DEBUG_OBJECT(self, "segments of %d..%d frames, pauses of %d", opts.min_segment,
                   opts.max_segment, opts.min_pause);
  std::string problem;
  try {
    problem = opts.Validate();
  } catch (const std::exception& e) {
    problem = e.what();
  }
  if (!problem.empty()) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                      ("Invalid chmmconvert settings: %s", problem.c_str()), (nullptr));
    return false;
  }
  try {
    st->recognizer = std::make_unique<chmm::Recognizer>(bundle.recognition, st->bigram,
                                                        st->dictionary, opts.recognizer);
    st->converter.reset();  // it may refer to the previous merged model
    st->merged.reset();
    if (s.merge_visual_mixtures) {
      st->merged = std::make_unique<chmm::AvModel>(*system);
      chmm::MergeAvMixtures(st->merged.get(), chmm::Feature::kVisual);
      system = st->merged.get();
    }
    st->converter = std::make_unique<chmm::StreamConverter>(*system, *st->recognizer, opts);
    st->labels.clear();
    if (s.has_text) st->labels = st->recognizer->LabelsFromText(s.text);
  } catch (const std::exception& e) {
    st->converter.reset();
    st->recognizer.reset();
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                      ("Could not set up the A/V conversion with system %s of %s: %s",
                       s.system.c_str(), st->bundle_path.c_str(), e.what()),
                      (nullptr));
    return false;
  }
  st->run = s;
  st->opts = opts;
  st->system = system;
  st->latency_frames = st->converter->latency_frames();
  gst_segment_init(&st->segment, GST_FORMAT_TIME);
  st->have_caps = false;
  st->fps_n = 0;
  st->Restart(0);
  return true;
}

static void gst_chmm_convert_stop(GstChmmConvert* self) {
  GstChmmConvertState* st = self->state;

  st->latency_frames = -1;
  st->converter.reset();
  st->recognizer.reset();
  st->system = nullptr;
  st->labels.clear();
  st->have_caps = false;
  st->fps_n = 0;
  st->frames = std::vector<float>();
  st->pending = std::vector<float>();
}

// What the src pad can produce: the system's visual parameters at either rate, once the bundle and
// the system are known; the template before.
static GstCaps* gst_chmm_convert_allowed_src_caps(GstChmmConvert* self, gint fps_n = 0) {
  GstChmmConvertState* st = self->state;
  const chmm::AvModel* system = st->system;
  std::string name;

  if (!system && st->bundle) {
    name = gst_chmm_convert_get_settings(self).system;
    system = gst_chmm_convert_find_system(*st->bundle, name);
  }
  if (!system) return gst_static_pad_template_get_caps(&src_template);
  name = system->name;

  GstCaps* caps = gst_caps_new_simple("application/x-chmm-visual", "format", G_TYPE_STRING, "F32LE",
                                      "dimension", G_TYPE_INT, system->visual_dim, nullptr);
  GstStructure* s = gst_caps_get_structure(caps, 0);
  if (fps_n > 0) {
    gst_structure_set(s, "framerate", GST_TYPE_FRACTION, fps_n, 1, nullptr);
  } else {
    GValue list = G_VALUE_INIT, rate = G_VALUE_INIT;
    g_value_init(&list, GST_TYPE_LIST);
    g_value_init(&rate, GST_TYPE_FRACTION);
    gst_value_set_fraction(&rate, kFrameRate, 1);
    gst_value_list_append_value(&list, &rate);
    gst_value_set_fraction(&rate, kVideoRate, 1);
    gst_value_list_append_value(&list, &rate);
    g_value_unset(&rate);
    gst_structure_take_value(s, "framerate", &list);
  }
  gst_structure_set(s, "system", G_TYPE_STRING, name.c_str(), nullptr);
  return caps;
}

// The output rate with downstream: 100/1 when it accepts it, else what it takes of 25/1.
static bool gst_chmm_convert_negotiate(GstChmmConvert* self) {
  GstChmmConvertState* st = self->state;

  gst_pad_check_reconfigure(self->srcpad);
  GstCaps* ours = gst_chmm_convert_allowed_src_caps(self);
  GstCaps* peer = gst_pad_peer_query_caps(self->srcpad, ours);
  GstCaps* possible = gst_caps_intersect_full(peer, ours, GST_CAPS_INTERSECT_FIRST);
  gst_caps_unref(peer);
  if (gst_caps_is_empty(possible)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION,
                      ("Downstream accepts neither 100/1 nor 25/1 visual parameters"),
                      ("we offer %" GST_PTR_FORMAT, ours));
    gst_caps_unref(ours);
    gst_caps_unref(possible);
    gst_pad_mark_reconfigure(self->srcpad);
    return false;
  }
  gst_caps_unref(ours);
  GstCaps* at100 = gst_chmm_convert_allowed_src_caps(self, kFrameRate);
  GstCaps* preferred = gst_caps_intersect_full(possible, at100, GST_CAPS_INTERSECT_FIRST);
  gst_caps_unref(at100);
  if (!gst_caps_is_empty(preferred)) {
    gst_caps_unref(possible);
    possible = preferred;
  } else {
    gst_caps_unref(preferred);
  }
  GstCaps* out = gst_caps_fixate(possible);

  gint n = 0, d = 0;
  if (!gst_structure_get_fraction(gst_caps_get_structure(out, 0), "framerate", &n, &d) || d != 1 ||
      (n != kFrameRate && n != kVideoRate)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Downstream fixed an output rate we cannot make"),
                      ("%" GST_PTR_FORMAT, out));
    gst_caps_unref(out);
    return false;
  }
  GstCaps* current = gst_pad_get_current_caps(self->srcpad);
  bool ok = true;
  if (!current || !gst_caps_is_equal(current, out)) {
    GST_DEBUG_OBJECT(self, "output caps %" GST_PTR_FORMAT, out);
    ok = gst_pad_push_event(self->srcpad, gst_event_new_caps(out));
  }
  if (current) gst_caps_unref(current);
  gst_caps_unref(out);
  if (!ok) {
    gst_pad_mark_reconfigure(self->srcpad);
    return false;
  }
  st->fps_n = n;
  st->fps_d = d;
  return true;
}

// The units as a GST_TYPE_ARRAY of `unit` structures with their label and PTS times.
static void gst_chmm_convert_units(const GstChmmConvertState* st, const chmm::SegmentResult& seg,
                                   const std::vector<chmm::TimedUnit>& units,
                                   const std::vector<std::string>& names, GValue* array) {
  g_value_init(array, GST_TYPE_ARRAY);
  for (const chmm::TimedUnit& u : units) {
    const char* label =
        u.unit >= 0 && static_cast<size_t>(u.unit) < names.size() ? names[u.unit].c_str() : "?";
    GstStructure* s = gst_structure_new("unit", "label", G_TYPE_STRING, label, "start",
                                        G_TYPE_UINT64, st->FrameTime(seg.start + u.start), "end",
                                        G_TYPE_UINT64, st->FrameTime(seg.start + u.end), nullptr);
    GValue v = G_VALUE_INIT;
    g_value_init(&v, GST_TYPE_STRUCTURE);
    gst_value_set_structure(&v, s);
    gst_structure_free(s);
    gst_value_array_append_and_take_value(array, &v);
  }
}

// The segment's element message (see the docs for the fields).
static GstMessage* gst_chmm_convert_segment_message(GstChmmConvert* self,
                                                    const chmm::SegmentResult& seg) {
  const GstChmmConvertState* st = self->state;
  const GstClockTime start = st->FrameTime(seg.start);
  const GstClockTime end = st->FrameTime(seg.end());
  const std::string json =
      chmm::TimingsJson(seg.phones, seg.visemes, static_cast<double>(start) / GST_SECOND);

  GstStructure* s = gst_structure_new(
      "chmmconvert-segment", "start", G_TYPE_UINT64, start, "end", G_TYPE_UINT64, end,
      "running-time", G_TYPE_UINT64,
      gst_segment_to_running_time(&st->segment, GST_FORMAT_TIME, start), "stream-time",
      G_TYPE_UINT64, gst_segment_to_stream_time(&st->segment, GST_FORMAT_TIME, start), "system",
      G_TYPE_STRING, st->system->name.c_str(), "log-likelihood", G_TYPE_DOUBLE, seg.log_likelihood,
      "iterations", G_TYPE_INT, seg.iterations, "converged", G_TYPE_BOOLEAN, seg.converged,
      nullptr);
  GValue phones = G_VALUE_INIT, visemes = G_VALUE_INIT;
  gst_chmm_convert_units(st, seg, seg.phones, chmm::Phonemes(), &phones);
  gst_structure_take_value(s, "phones", &phones);
  gst_chmm_convert_units(st, seg, seg.visemes, chmm::Visemes(), &visemes);
  gst_structure_take_value(s, "visemes", &visemes);
  gst_structure_set(s, "timings-json", G_TYPE_STRING, json.c_str(), nullptr);
  return gst_message_new_element(GST_OBJECT(self), s);
}

// One buffer per output frame of each segment, after the segment's message.
static GstFlowReturn gst_chmm_convert_push_segments(GstChmmConvert* self,
                                                    const std::vector<chmm::SegmentResult>& segs) {
  GstChmmConvertState* st = self->state;
  const int dim = st->system->visual_dim;
  const int nv = chmm::NumVisemes();

  for (const chmm::SegmentResult& seg : segs) {
    const int64_t rows = seg.visual.rows();
    if (seg.visual.cols() != dim || seg.viseme_posteriors.rows() != rows ||
        seg.viseme_posteriors.cols() != nv || nv > GST_CHMM_VISEME_META_MAX_VISEMES) {
      GST_ELEMENT_ERROR(self, LIBRARY, FAILED,
                        ("A/V conversion failed: a segment of %" G_GINT64_FORMAT
                         " frames has %d visual values and %d x %d posteriors, expected %d "
                         "and %d per frame",
                         rows, static_cast<int>(seg.visual.cols()),
                         static_cast<int>(seg.viseme_posteriors.rows()),
                         static_cast<int>(seg.viseme_posteriors.cols()), dim, nv),
                        (nullptr));
      return GST_FLOW_ERROR;
    }
    GST_DEBUG_OBJECT(self,
                     "segment frames %" G_GINT64_FORMAT "..%" G_GINT64_FORMAT
                     ": %zu phonemes, %d iterations",
                     seg.start, seg.end() - 1, seg.phones.size(), seg.iterations);
    GST_OBJECT_LOCK(self);
    const bool post = self->state->props.post_messages;
    GST_OBJECT_UNLOCK(self);
    if (post)
      gst_element_post_message(GST_ELEMENT(self), gst_chmm_convert_segment_message(self, seg));

    const int step = st->fps_n == kVideoRate ? kVideoStep : 1;
    float posteriors[GST_CHMM_VISEME_META_MAX_VISEMES];
    for (int64_t r = 0; r < rows; r++) {
      const int64_t i = seg.start + r;
      if (i % step != 0) continue;
      const guint64 j = static_cast<guint64>(i / step);

      GstBuffer* out = gst_buffer_new_allocate(nullptr, dim * sizeof(float), nullptr);
      GstMapInfo map;
      gst_buffer_map(out, &map, GST_MAP_WRITE);
      for (int c = 0; c < dim; c++) GST_WRITE_FLOAT_LE(map.data + 4 * c, seg.visual(r, c));
      gst_buffer_unmap(out, &map);
      GST_BUFFER_PTS(out) = st->base + gst_util_uint64_scale(j, GST_SECOND * st->fps_d, st->fps_n);
      GST_BUFFER_DURATION(out) = st->base +
                                 gst_util_uint64_scale(j + 1, GST_SECOND * st->fps_d, st->fps_n) -
                                 GST_BUFFER_PTS(out);
      GST_BUFFER_OFFSET(out) = j;
      GST_BUFFER_OFFSET_END(out) = j + 1;
      if (st->discont) {
        GST_BUFFER_FLAG_SET(out, GST_BUFFER_FLAG_DISCONT);
        st->discont = false;
      }
      for (int v = 0; v < nv; v++) posteriors[v] = seg.viseme_posteriors(r, v);
      GstChmmVisemeMeta* meta = gst_buffer_add_chmm_viseme_meta(out, posteriors, static_cast<guint>(nv));
      float e = 0.0f;
      if (meta && st->EnergyAt(i, &e)) {
        meta->has_energy = TRUE;
        meta->energy = e;
      }

      const GstFlowReturn ret = gst_pad_push(self->srcpad, out);
      if (ret != GST_FLOW_OK) return ret;
    }
    // The next segment's first frames still average the last two of this one.
    while (!st->energy.empty() && st->energy_start < seg.end() - 2) {
      st->energy.pop_front();
      st->energy_start++;
    }
  }
  return GST_FLOW_OK;
}

// End of a run (EOS, GAP, SEGMENT, discontinuity): every buffered frame is converted and goes
// out; the next buffer starts a new run whose base, if it has no PTS, is `next_base`.
static GstFlowReturn gst_chmm_convert_drain(GstChmmConvert* self, GstClockTime next_base) {
  GstChmmConvertState* st = self->state;
  GstFlowReturn ret = GST_FLOW_OK;

  if (!st->converter || st->need_base) return ret;
  const GstClockTime end = st->FrameTime(st->run_frames);
  if (st->run.has_text) {
    if (st->run_frames > 0) {
      const int dim = st->bundle->recognition.audio_dim;
      const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
          audio(st->pending.data(), st->run_frames, dim);
      std::vector<chmm::SegmentResult> segs;
      segs.push_back(
          chmm::ConvertUtterance(*st->system, *st->recognizer, audio, st->opts, &st->labels));
      ret = gst_chmm_convert_push_segments(self, segs);
    }
  } else {
    st->converter->Finish();
    ret = gst_chmm_convert_push_segments(self, st->converter->Take());
  }
  st->Restart(GST_CLOCK_TIME_IS_VALID(next_base) ? next_base : end);
  return ret;
}

// The buffer's owner through the chain function, so that an exception cannot leak it.
struct MappedBuffer {
  explicit MappedBuffer(GstBuffer* b) : buffer(b) {
    mapped = gst_buffer_map(buffer, &map, GST_MAP_READ);
  }
  ~MappedBuffer() {
    if (mapped) gst_buffer_unmap(buffer, &map);
    gst_buffer_unref(buffer);
  }
  MappedBuffer(const MappedBuffer&) = delete;
  MappedBuffer& operator=(const MappedBuffer&) = delete;

  GstBuffer* buffer;
  GstMapInfo map;
  bool mapped;
};

static GstFlowReturn gst_chmm_convert_process(GstChmmConvert* self, GstBuffer* buffer) {
  GstChmmConvertState* st = self->state;
  MappedBuffer in(buffer);
  GstFlowReturn ret = GST_FLOW_OK;

  if (!st->have_caps || !st->converter) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, (nullptr), ("buffer before caps"));
    return GST_FLOW_NOT_NEGOTIATED;
  }
  if (!in.mapped) {
    GST_ELEMENT_ERROR(self, RESOURCE, READ, (nullptr), ("could not map the input buffer"));
    return GST_FLOW_ERROR;
  }
  if (gst_pad_check_reconfigure(self->srcpad) || st->fps_n == 0) {
    if (!gst_chmm_convert_negotiate(self)) {
      return GST_PAD_IS_FLUSHING(self->srcpad) ? GST_FLOW_FLUSHING : GST_FLOW_NOT_NEGOTIATED;
    }
  }

  const int dim = st->bundle->recognition.audio_dim;
  const gsize frame_bytes = static_cast<gsize>(dim) * sizeof(float);
  if (in.map.size % frame_bytes != 0) {
    GST_ELEMENT_ERROR(self, STREAM, DECODE,
                      ("A buffer of %" G_GSIZE_FORMAT " bytes is not whole frames of %d floats",
                       in.map.size, dim),
                      (nullptr));
    return GST_FLOW_ERROR;
  }
  const int n = static_cast<int>(in.map.size / frame_bytes);
  st->frames.resize(static_cast<size_t>(n) * dim);
  for (size_t k = 0; k < st->frames.size(); k++) {
    st->frames[k] = GST_READ_FLOAT_LE(in.map.data + 4 * k);
    if (!std::isfinite(st->frames[k])) {
      GST_ELEMENT_ERROR(
          self, STREAM, DECODE,
          ("Input frame %zu of the buffer at %" GST_TIME_FORMAT " has a NaN or infinite value",
           k / dim, GST_TIME_ARGS(GST_BUFFER_PTS(buffer))),
          (nullptr));
      return GST_FLOW_ERROR;
    }
  }

  // A new run at a discontinuity: the flag, or a PTS more than half a frame from where the frames
  // so far put it. One transcript is one utterance, so the known-transcript mode never cuts.
  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  if (!st->need_base && !st->run.has_text) {
    bool discont = GST_BUFFER_IS_DISCONT(buffer);
    if (!discont && GST_CLOCK_TIME_IS_VALID(pts)) {
      const GstClockTime expected = st->FrameTime(st->run_frames);
      const GstClockTimeDiff diff = GST_CLOCK_DIFF(expected, pts);
      if (static_cast<GstClockTime>(ABS(diff)) > GST_SECOND / kFrameRate / 2) {
        GST_INFO_OBJECT(self,
                        "timestamp %" GST_TIME_FORMAT " is %" GST_STIME_FORMAT
                        " off the expected %" GST_TIME_FORMAT ": new run",
                        GST_TIME_ARGS(pts), GST_STIME_ARGS(diff), GST_TIME_ARGS(expected));
        discont = true;
      }
    }
    if (discont) {
      ret = gst_chmm_convert_drain(self, GST_CLOCK_TIME_NONE);
      if (ret != GST_FLOW_OK) return ret;
    }
  }
  if (st->need_base) {
    st->base = GST_CLOCK_TIME_IS_VALID(pts) ? pts : st->fallback_base;
    st->need_base = false;
    GST_DEBUG_OBJECT(self, "new run at %" GST_TIME_FORMAT, GST_TIME_ARGS(st->base));
  }

  st->run_frames += n;
  if (dim > kEnergyColumn) {
    for (int f = 0; f < n; f++) st->energy.push_back(st->frames[static_cast<size_t>(f) * dim + kEnergyColumn]);
  }
  if (st->run.has_text) {
    st->pending.insert(st->pending.end(), st->frames.begin(), st->frames.end());
    return GST_FLOW_OK;
  }
  st->converter->Push(st->frames.data(), n);
  return gst_chmm_convert_push_segments(self, st->converter->Take());
}

static GstFlowReturn gst_chmm_convert_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer) {
  GstChmmConvert* self = GST_CHMM_CONVERT(parent);
  GstFlowReturn ret = GST_FLOW_ERROR;

  (void)pad;
  gst_chmm_convert_guarded(self, [&] { ret = gst_chmm_convert_process(self, buffer); });
  return ret;
}

static std::string gst_chmm_convert_describe_caps(GstCaps* caps) {
  if (!gst_caps_is_empty(caps) && !gst_caps_is_any(caps)) {
    const GstStructure* s = gst_caps_get_structure(caps, 0);
    gint dim = 0, n = 0, d = 0;
    if (gst_structure_has_name(s, "application/x-chmm-features") &&
        gst_structure_get_int(s, "dimension", &dim) &&
        gst_structure_get_fraction(s, "framerate", &n, &d) &&
        gst_structure_get_string(s, "format")) {
      std::string r = std::to_string(dim) + "-value " + gst_structure_get_string(s, "format") +
                      " frames at " + std::to_string(n) + "/" + std::to_string(d);
      if (const gchar* kind = gst_structure_get_string(s, "kind"))
        r += std::string(" (") + kind + ")";
      return r;
    }
  }
  gchar* str = gst_caps_to_string(caps);
  std::string r = str;
  g_free(str);
  return r;
}

static gboolean gst_chmm_convert_set_caps(GstChmmConvert* self, GstCaps* caps) {
  GstChmmConvertState* st = self->state;

  if (!st->bundle || !st->converter) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, (nullptr), ("caps before the element started"));
    return FALSE;
  }
  const int dim = st->bundle->recognition.audio_dim;
  GstCaps* tmpl = gst_static_pad_template_get_caps(&sink_template);
  GstCaps* want = gst_caps_copy(tmpl);
  gst_caps_unref(tmpl);
  gst_caps_set_simple(want, "dimension", G_TYPE_INT, dim, nullptr);
  const bool ok = gst_caps_is_fixed(caps) && gst_caps_is_subset(caps, want);
  gst_caps_unref(want);
  if (!ok) {
    const std::string got = gst_chmm_convert_describe_caps(caps);
    GST_ELEMENT_ERROR(self, STREAM, FORMAT,
                      ("chmmconvert needs %d-value F32LE feature frames at 100/1 (the bundle's "
                       "recognition model), got %s",
                       dim, got.c_str()),
                      ("refused caps %" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  st->have_caps = true;
  return gst_chmm_convert_negotiate(self);
}

static gboolean gst_chmm_convert_sink_event(GstPad* pad, GstObject* parent, GstEvent* event) {
  GstChmmConvert* self = GST_CHMM_CONVERT(parent);
  GstChmmConvertState* st = self->state;
  bool ok = true;

  GST_LOG_OBJECT(self, "%" GST_PTR_FORMAT, event);
  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      gboolean res = FALSE;

      gst_event_parse_caps(event, &caps);
      gst_chmm_convert_guarded(self, [&] { res = gst_chmm_convert_set_caps(self, caps); });
      gst_event_unref(event);
      return res;
    }
    case GST_EVENT_SEGMENT: {
      const GstSegment* segment;
      // The known-transcript mode converts the whole stream, whatever segments it comes in.
      const bool cut = !(st->run.has_text && !st->need_base);

      // Frames of the old segment go out under it. Caps must precede the segment downstream; ours
      // are known already, which matters for a stream that starts with a GAP and no input caps.
      ok = gst_chmm_convert_guarded(self, [&] {
        if (cut) gst_chmm_convert_drain(self, GST_CLOCK_TIME_NONE);
        if (st->converter && st->fps_n == 0) gst_chmm_convert_negotiate(self);
      });
      gst_event_parse_segment(event, &segment);
      if (segment->format == GST_FORMAT_TIME) {
        gst_segment_copy_into(segment, &st->segment);
      } else {
        GST_WARNING_OBJECT(self, "%s segment replaced by a TIME segment from 0",
                           gst_format_get_name(segment->format));
        const guint32 seqnum = gst_event_get_seqnum(event);
        gst_event_unref(event);
        gst_segment_init(&st->segment, GST_FORMAT_TIME);
        event = gst_event_new_segment(&st->segment);
        gst_event_set_seqnum(event, seqnum);
      }
      if (cut) st->Restart(st->segment.start);
      break;
    }
    case GST_EVENT_GAP: {
      GstClockTime timestamp, duration;

      // The known-transcript mode holds the stream for its one conversion at EOS.
      if (!st->run.has_text) {
        gst_event_parse_gap(event, &timestamp, &duration);
        const GstClockTime next = !GST_CLOCK_TIME_IS_VALID(timestamp) ? GST_CLOCK_TIME_NONE
                                  : GST_CLOCK_TIME_IS_VALID(duration) ? timestamp + duration
                                                                      : timestamp;
        ok = gst_chmm_convert_guarded(self, [&] { gst_chmm_convert_drain(self, next); });
      }
      break;
    }
    case GST_EVENT_EOS: {
      // The last frames' push can fail (downstream not linked or refusing the caps): with no
      // buffer left to return the flow from, that is an error message, or the pipeline would end
      // "successfully" without them.
      GstFlowReturn ret = GST_FLOW_OK;
      ok = gst_chmm_convert_guarded(
          self, [&] { ret = gst_chmm_convert_drain(self, GST_CLOCK_TIME_NONE); });
      if (ok && ret != GST_FLOW_OK && ret != GST_FLOW_FLUSHING && ret != GST_FLOW_EOS) {
        GST_ELEMENT_FLOW_ERROR(self, ret);
      }
      break;
    }
    case GST_EVENT_FLUSH_STOP:
      st->Restart(0);
      gst_segment_init(&st->segment, GST_FORMAT_TIME);
      break;
    default:
      break;
  }
  if (!ok) {
    gst_event_unref(event);
    return FALSE;
  }
  return gst_pad_event_default(pad, parent, event);
}

// Answers a CAPS query with `caps` (taken) intersected with the query's filter.
static gboolean gst_chmm_convert_answer_caps(GstQuery* query, GstCaps* caps) {
  GstCaps* filter;
  gst_query_parse_caps(query, &filter);
  if (filter) {
    GstCaps* both = gst_caps_intersect_full(filter, caps, GST_CAPS_INTERSECT_FIRST);
    gst_caps_unref(caps);
    caps = both;
  }
  gst_query_set_caps_result(query, caps);
  gst_caps_unref(caps);
  return TRUE;
}

static gboolean gst_chmm_convert_sink_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstChmmConvert* self = GST_CHMM_CONVERT(parent);

  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_CAPS: {
      GstCaps* caps = gst_static_pad_template_get_caps(&sink_template);

      // With the bundle known, only its audio dimension.
      if (self->state->bundle) {
        caps = gst_caps_make_writable(caps);
        gst_caps_set_simple(caps, "dimension", G_TYPE_INT,
                            self->state->bundle->recognition.audio_dim, nullptr);
      }
      return gst_chmm_convert_answer_caps(query, caps);
    }
    case GST_QUERY_ACCEPT_CAPS: {
      GstCaps* caps;

      // Features of another dimension or rate are let through to the CAPS event, which refuses
      // them with a message saying what is needed; refused here, upstream would only report
      // "not-negotiated".
      gst_query_parse_accept_caps(query, &caps);
      gst_query_set_accept_caps_result(query,
                                       !gst_caps_is_empty(caps) && !gst_caps_is_any(caps) &&
                                           gst_structure_has_name(gst_caps_get_structure(caps, 0),
                                                                  "application/x-chmm-features"));
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static gboolean gst_chmm_convert_src_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstChmmConvert* self = GST_CHMM_CONVERT(parent);

  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_CAPS: {
      GstCaps* caps = gst_pad_get_current_caps(pad);

      if (!caps) caps = gst_chmm_convert_allowed_src_caps(self);
      return gst_chmm_convert_answer_caps(query, caps);
    }
    case GST_QUERY_LATENCY: {
      gboolean live;
      GstClockTime min, max;

      if (!gst_pad_peer_query(self->sinkpad, query)) return FALSE;
      gst_query_parse_latency(query, &live, &min, &max);
      const GstChmmConvertSettings s = gst_chmm_convert_get_settings(self);
      if (s.has_text) {
        // The whole stream waits for EOS: no latency a live pipeline could allow for.
        if (!live) return TRUE;
        GST_WARNING_OBJECT(self,
                           "the text property holds the stream until EOS: not for live "
                           "sources");
        return FALSE;
      }
      // A frame waits until its segment is complete: up to max_segment - 1 more frames (the
      // conversion's own computing time comes on top and is not known in advance).
      int frames = self->state->latency_frames;
      if (frames < 0) frames = gst_chmm_convert_max_segment_frames(s) - 1;
      const GstClockTime ours =
          gst_util_uint64_scale(static_cast<guint64>(frames), GST_SECOND, kFrameRate);
      GST_DEBUG_OBJECT(self, "adding %" GST_TIME_FORMAT " of latency", GST_TIME_ARGS(ours));
      gst_query_set_latency(query, live, min + ours,
                            GST_CLOCK_TIME_IS_VALID(max) ? max + ours : max);
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static GstStateChangeReturn gst_chmm_convert_change_state(GstElement* element,
                                                          GstStateChange transition) {
  GstChmmConvert* self = GST_CHMM_CONVERT(element);

  switch (transition) {
    case GST_STATE_CHANGE_NULL_TO_READY: {
      const GstChmmConvertSettings now = gst_chmm_convert_get_settings(self);
      if (!gst_chmm_convert_load_bundle(self, now.bundle, now.system)) {
        return GST_STATE_CHANGE_FAILURE;
      }
      break;
    }
    case GST_STATE_CHANGE_READY_TO_PAUSED:
      if (!gst_chmm_convert_start(self)) return GST_STATE_CHANGE_FAILURE;
      break;
    default:
      break;
  }

  GstStateChangeReturn ret = GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
  if (ret == GST_STATE_CHANGE_FAILURE) return ret;

  switch (transition) {
    case GST_STATE_CHANGE_PAUSED_TO_READY:
      gst_chmm_convert_stop(self);
      break;
    case GST_STATE_CHANGE_READY_TO_NULL:
      self->state->bundle.reset();
      self->state->bundle_path.clear();
      break;
    default:
      break;
  }
  return ret;
}
