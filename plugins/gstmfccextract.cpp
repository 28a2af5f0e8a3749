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
 * SECTION:element-mfccextract
 * @title: mfccextract
 * @short_description: HTK-compatible MFCC feature frames from 16 kHz mono audio
 *
 * mfccextract computes the audio chain's features: HTK-compatible mel-frequency cepstral
 * coefficients, by default MFCC_E_D_A (12 cepstra and the log energy, with their deltas and
 * accelerations: 39 values a frame) over a 25 ms Hamming window every 10 ms, so 100 frames a
 * second. It streams: a frame goes out as soon as its deltas and accelerations are known, and the
 * frames are the same, bit for bit, whatever the sizes of the input buffers.
 *
 * The input must be 16000 Hz mono S16LE or F32LE audio (F32LE is scaled by 32768 to HTK's 16-bit
 * sample scale). The output is `application/x-chmm-features`: each buffer holds whole frames of
 * `dimension` 32-bit floats (format `F32LE`), `framerate` frames a second, and `kind` names the
 * HTK parameter kind (`MFCC_E_D_A`). A buffer's PTS is its first frame's, frame i's window starting
 * at sample i * 160 of the run (the samples since the last segment, flush, discontinuity or gap);
 * its OFFSET and OFFSET_END are frame numbers in that run.
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 filesrc location=sentence.mkv ! decodebin3 ! audioconvert ! audioresample ! mfccextract ! fakesink
 * ]| Computes the features of the sound track of sentence.mkv and throws them away.
 */
// clang-format on

#include "gstmfccextract.h"

#include <gst/audio/audio.h>

#include <chmm/mfcc.h>

#include <algorithm>
#include <exception>
#include <memory>
#include <string>
#include <vector>

GST_DEBUG_CATEGORY_STATIC(gst_mfcc_extract_debug);
#define GST_CAT_DEFAULT gst_mfcc_extract_debug

// The property defaults are MfccOptions' own, so that they live in one place.
static const chmm::MfccOptions kDefaults;

// The rate of the sink template; MfccOptions::sample_rate is set to it, never from a property.
static constexpr int kSampleRate = 16000;

enum {
  PROP_0,
  PROP_PREEMPH,
  PROP_NUM_CHANS,
  PROP_NUM_CEPS,
  PROP_CEPLIFTER,
  PROP_LO_FREQ,
  PROP_HI_FREQ,
  PROP_ENERGY,
  PROP_DELTA_WINDOW,
  PROP_ACCEL_WINDOW,
  PROP_ENERGY_FLOOR,
};

static GstStaticPadTemplate sink_template =
    GST_STATIC_PAD_TEMPLATE("sink", GST_PAD_SINK, GST_PAD_ALWAYS,
                            GST_STATIC_CAPS("audio/x-raw, format = (string) { F32LE, S16LE }, "
                                            "rate = (int) 16000, channels = (int) 1, "
                                            "layout = (string) interleaved"));

static GstStaticPadTemplate src_template = GST_STATIC_PAD_TEMPLATE(
    "src", GST_PAD_SRC, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("application/x-chmm-features, format = (string) F32LE, "
                    "dimension = (int) [ 1, MAX ], framerate = (fraction) [ 0/1, MAX ]"));

// Everything C++ the element owns, behind the one pointer made in init and deleted in finalize.
struct GstMfccExtractState {
  // Property values; GST_OBJECT_LOCK guards them.
  chmm::MfccOptions props;

  // Streaming state: touched by the streaming thread, and by state changes while the pads are
  // inactive. The front end is made at READY->PAUSED from a snapshot of the properties.
  std::unique_ptr<chmm::OnlineMfcc> mfcc;
  gint bpf = 0;  // bytes per sample of the negotiated input; 0 before caps
  bool is_float = false;
  GstSegment segment;
  // A run is the samples since the last segment, flush, discontinuity or gap: its frame i starts at
  // base + i * shift samples. need_base: the next buffer's PTS (else fallback_base) becomes base.
  bool need_base = true;
  GstClockTime base = 0;
  GstClockTime fallback_base = 0;
  bool discont = true;  // the next output buffer carries DISCONT
  std::vector<float> samples;
  std::vector<float> frames;

  GstClockTime SampleTime(int64_t sample) const {
    return base + gst_util_uint64_scale_int(static_cast<guint64>(sample), GST_SECOND, kSampleRate);
  }
  GstClockTime FrameTime(int64_t frame) const {
    return SampleTime(frame * mfcc->options().FrameShift());
  }
  // A new run: the front end forgets its samples, the next buffer sets the base.
  void Restart(GstClockTime fallback) {
    if (mfcc) mfcc->Reset();
    need_base = true;
    fallback_base = fallback;
    discont = true;
  }
};

struct _GstMfccExtract {
  GstElement parent;

  GstPad* sinkpad;
  GstPad* srcpad;

  GstMfccExtractState* state;
};

#define gst_mfcc_extract_parent_class parent_class
G_DEFINE_TYPE(GstMfccExtract, gst_mfcc_extract, GST_TYPE_ELEMENT);
GST_ELEMENT_REGISTER_DEFINE(mfccextract, "mfccextract", GST_RANK_NONE, GST_TYPE_MFCC_EXTRACT);

static void gst_mfcc_extract_finalize(GObject* object);
static void gst_mfcc_extract_set_property(GObject* object, guint prop_id, const GValue* value,
                                          GParamSpec* pspec);
static void gst_mfcc_extract_get_property(GObject* object, guint prop_id, GValue* value,
                                          GParamSpec* pspec);
static GstStateChangeReturn gst_mfcc_extract_change_state(GstElement* element,
                                                          GstStateChange transition);
static GstFlowReturn gst_mfcc_extract_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer);
static gboolean gst_mfcc_extract_sink_event(GstPad* pad, GstObject* parent, GstEvent* event);
static gboolean gst_mfcc_extract_sink_query(GstPad* pad, GstObject* parent, GstQuery* query);
static gboolean gst_mfcc_extract_src_query(GstPad* pad, GstObject* parent, GstQuery* query);

static void gst_mfcc_extract_class_init(GstMfccExtractClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  const GParamFlags flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                     GST_PARAM_MUTABLE_READY);

  GST_DEBUG_CATEGORY_INIT(gst_mfcc_extract_debug, "mfccextract", 0, "MFCC feature extractor");

  gobject_class->set_property = gst_mfcc_extract_set_property;
  gobject_class->get_property = gst_mfcc_extract_get_property;
  gobject_class->finalize = gst_mfcc_extract_finalize;

  /**
   * GstMfccExtract:preemph:
   *
   * Pre-emphasis coefficient k of s[n] - k * s[n-1], applied to each window (HTK PREEMCOEF).
   */
  g_object_class_install_property(
      gobject_class, PROP_PREEMPH,
      g_param_spec_double("preemph", "Pre-emphasis", "Pre-emphasis coefficient (HTK PREEMCOEF)",
                          0.0, 1.0, kDefaults.preemph, flags));
  /**
   * GstMfccExtract:num-chans:
   *
   * Number of triangular mel filterbank channels (HTK NUMCHANS).
   */
  g_object_class_install_property(
      gobject_class, PROP_NUM_CHANS,
      g_param_spec_int("num-chans", "Filterbank channels",
                       "Number of mel filterbank channels (HTK NUMCHANS)", 1, G_MAXINT,
                       kDefaults.num_chans, flags));
  /**
   * GstMfccExtract:num-ceps:
   *
   * Number of cepstral coefficients c1..cN (HTK NUMCEPS); c0 is not produced.
   */
  g_object_class_install_property(
      gobject_class, PROP_NUM_CEPS,
      g_param_spec_int("num-ceps", "Cepstra",
                       "Number of cepstral coefficients c1..cN (HTK NUMCEPS)", 1, G_MAXINT,
                       kDefaults.num_ceps, flags));
  /**
   * GstMfccExtract:ceplifter:
   *
   * Cepstral liftering coefficient L (HTK CEPLIFTER); 0 = no liftering.
   */
  g_object_class_install_property(
      gobject_class, PROP_CEPLIFTER,
      g_param_spec_int("ceplifter", "Cepstral lifter",
                       "Cepstral liftering coefficient (HTK CEPLIFTER), 0 = none", 0, G_MAXINT,
                       kDefaults.cep_lifter, flags));
  /**
   * GstMfccExtract:lo-freq:
   *
   * Lower edge of the filterbank in Hz (HTK LOFREQ); -1 = 0 Hz.
   */
  g_object_class_install_property(
      gobject_class, PROP_LO_FREQ,
      g_param_spec_double("lo-freq", "Low frequency",
                          "Lower edge of the filterbank in Hz (HTK LOFREQ), -1 = 0 Hz", -1.0,
                          G_MAXDOUBLE, kDefaults.lo_freq, flags));
  /**
   * GstMfccExtract:hi-freq:
   *
   * Upper edge of the filterbank in Hz (HTK HIFREQ); -1 = the Nyquist frequency.
   */
  g_object_class_install_property(
      gobject_class, PROP_HI_FREQ,
      g_param_spec_double("hi-freq", "High frequency",
                          "Upper edge of the filterbank in Hz (HTK HIFREQ), -1 = Nyquist", -1.0,
                          G_MAXDOUBLE, kDefaults.hi_freq, flags));
  /**
   * GstMfccExtract:energy:
   *
   * Append the log raw energy to the cepstra (HTK's _E qualifier, with RAWENERGY = T).
   */
  g_object_class_install_property(
      gobject_class, PROP_ENERGY,
      g_param_spec_boolean("energy", "Energy", "Append the log energy (HTK _E qualifier)",
                           kDefaults.add_energy, flags));
  /**
   * GstMfccExtract:delta-window:
   *
   * Half-width in frames of the delta regression (HTK DELTAWINDOW); 0 = no deltas and no
   * accelerations (no _D, no _A).
   */
  g_object_class_install_property(
      gobject_class, PROP_DELTA_WINDOW,
      g_param_spec_int("delta-window", "Delta window",
                       "Delta regression half-width in frames (HTK DELTAWINDOW), 0 = none", 0,
                       G_MAXINT, kDefaults.delta_window, flags));
  /**
   * GstMfccExtract:accel-window:
   *
   * Half-width in frames of the acceleration regression (HTK ACCWINDOW); 0 = no accelerations
   * (no _A).
   */
  g_object_class_install_property(
      gobject_class, PROP_ACCEL_WINDOW,
      g_param_spec_int("accel-window", "Acceleration window",
                       "Acceleration regression half-width in frames (HTK ACCWINDOW), 0 = none", 0,
                       G_MAXINT, kDefaults.accel_window, flags));
  /**
   * GstMfccExtract:energy-floor:
   *
   * Floor on the frame energy before its log, on the 16-bit sample scale. HTK writes LZERO
   * (-1e10) for digital silence; a floor keeps silence finite so that its deltas stay
   * meaningful. 1.0 keeps the log energy >= 0.
   */
  g_object_class_install_property(
      gobject_class, PROP_ENERGY_FLOOR,
      g_param_spec_double("energy-floor", "Energy floor",
                          "Floor on the frame energy before the log (16-bit sample scale)", 0.0,
                          G_MAXDOUBLE, kDefaults.energy_floor, flags));

  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "MFCC feature extractor", "Filter/Analyzer/Audio",
      "Computes HTK-compatible MFCC_E_D_A feature frames from 16 kHz mono audio",
      "The chmm authors");

  element_class->change_state = GST_DEBUG_FUNCPTR(gst_mfcc_extract_change_state);
}

static void gst_mfcc_extract_init(GstMfccExtract* self) {
  self->state = new GstMfccExtractState();
  self->state->props.sample_rate = kSampleRate;
  gst_segment_init(&self->state->segment, GST_FORMAT_TIME);

  self->sinkpad = gst_pad_new_from_static_template(&sink_template, "sink");
  gst_pad_set_chain_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_mfcc_extract_chain));
  gst_pad_set_event_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_mfcc_extract_sink_event));
  gst_pad_set_query_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_mfcc_extract_sink_query));
  gst_element_add_pad(GST_ELEMENT(self), self->sinkpad);

  self->srcpad = gst_pad_new_from_static_template(&src_template, "src");
  gst_pad_set_query_function(self->srcpad, GST_DEBUG_FUNCPTR(gst_mfcc_extract_src_query));
  gst_element_add_pad(GST_ELEMENT(self), self->srcpad);
}

static void gst_mfcc_extract_finalize(GObject* object) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(object);

  delete self->state;
  self->state = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_mfcc_extract_set_property(GObject* object, guint prop_id, const GValue* value,
                                          GParamSpec* pspec) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(object);
  chmm::MfccOptions& p = self->state->props;

  GST_OBJECT_LOCK(self);
  if (GST_STATE(self) > GST_STATE_READY) {
    GST_WARNING_OBJECT(self, "%s changed in %s: it takes effect at the next READY->PAUSED",
                       pspec->name, gst_element_state_get_name(GST_STATE(self)));
  }
  switch (prop_id) {
    case PROP_PREEMPH:
      p.preemph = g_value_get_double(value);
      break;
    case PROP_NUM_CHANS:
      p.num_chans = g_value_get_int(value);
      break;
    case PROP_NUM_CEPS:
      p.num_ceps = g_value_get_int(value);
      break;
    case PROP_CEPLIFTER:
      p.cep_lifter = g_value_get_int(value);
      break;
    case PROP_LO_FREQ:
      p.lo_freq = g_value_get_double(value);
      break;
    case PROP_HI_FREQ:
      p.hi_freq = g_value_get_double(value);
      break;
    case PROP_ENERGY:
      p.add_energy = g_value_get_boolean(value);
      break;
    case PROP_DELTA_WINDOW:
      p.delta_window = g_value_get_int(value);
      break;
    case PROP_ACCEL_WINDOW:
      p.accel_window = g_value_get_int(value);
      break;
    case PROP_ENERGY_FLOOR:
      p.energy_floor = g_value_get_double(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_mfcc_extract_get_property(GObject* object, guint prop_id, GValue* value,
                                          GParamSpec* pspec) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(object);
  const chmm::MfccOptions& p = self->state->props;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_PREEMPH:
      g_value_set_double(value, p.preemph);
      break;
    case PROP_NUM_CHANS:
      g_value_set_int(value, p.num_chans);
      break;
    case PROP_NUM_CEPS:
      g_value_set_int(value, p.num_ceps);
      break;
    case PROP_CEPLIFTER:
      g_value_set_int(value, p.cep_lifter);
      break;
    case PROP_LO_FREQ:
      g_value_set_double(value, p.lo_freq);
      break;
    case PROP_HI_FREQ:
      g_value_set_double(value, p.hi_freq);
      break;
    case PROP_ENERGY:
      g_value_set_boolean(value, p.add_energy);
      break;
    case PROP_DELTA_WINDOW:
      g_value_set_int(value, p.delta_window);
      break;
    case PROP_ACCEL_WINDOW:
      g_value_set_int(value, p.accel_window);
      break;
    case PROP_ENERGY_FLOOR:
      g_value_set_double(value, p.energy_floor);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static chmm::MfccOptions gst_mfcc_extract_get_options(GstMfccExtract* self) {
  GST_OBJECT_LOCK(self);
  chmm::MfccOptions opts = self->state->props;
  GST_OBJECT_UNLOCK(self);
  return opts;
}

// Runs f, turning any C++ exception into an element error: none may unwind into GStreamer's C.
template <typename F>
static bool gst_mfcc_extract_guarded(GstMfccExtract* self, F&& f) {
  std::string what;
  try {
    f();
    return true;
  } catch (const std::exception& e) {
    what = e.what();
  } catch (...) {
    what = "unknown exception";
  }
  GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("MFCC computation failed: %s", what.c_str()),
                    (nullptr));
  return false;
}

static GstCaps* gst_mfcc_extract_src_caps(const chmm::MfccOptions& opts) {
  gint fps_n, fps_d;

  gst_util_double_to_fraction(opts.FrameRate(), &fps_n, &fps_d);
  return gst_caps_new_simple("application/x-chmm-features", "format", G_TYPE_STRING, "F32LE",
                             "dimension", G_TYPE_INT, opts.Dim(), "framerate", GST_TYPE_FRACTION,
                             fps_n, fps_d, "kind", G_TYPE_STRING, opts.ParmKindName().c_str(),
                             nullptr);
}

// Snapshot of the properties, validated, made into the front end; false (error posted) if bad.
static bool gst_mfcc_extract_create_front_end(GstMfccExtract* self) {
  const chmm::MfccOptions opts = gst_mfcc_extract_get_options(self);
  const std::string problem = opts.Validate();

  if (!problem.empty()) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                      ("Invalid mfccextract settings: %s", problem.c_str()), (nullptr));
    return false;
  }
  return gst_mfcc_extract_guarded(self, [&] {
    self->state->mfcc = std::make_unique<chmm::OnlineMfcc>(opts);
    self->state->Restart(self->state->segment.start);
  });
}

// Pushes the frames the front end has ready, as one buffer.
static GstFlowReturn gst_mfcc_extract_push_frames(GstMfccExtract* self) {
  GstMfccExtractState* st = self->state;
  const int64_t first = st->mfcc->NumFramesTaken();

  st->frames.clear();
  const int64_t n = st->mfcc->TakeFrames(&st->frames);
  if (n == 0) return GST_FLOW_OK;

  const gsize size = st->frames.size() * sizeof(float);
  GstBuffer* out = gst_buffer_new_allocate(nullptr, size, nullptr);
#if G_BYTE_ORDER == G_LITTLE_ENDIAN
  gst_buffer_fill(out, 0, st->frames.data(), size);
#else
  GstMapInfo map;
  gst_buffer_map(out, &map, GST_MAP_WRITE);
  for (size_t i = 0; i < st->frames.size(); i++)
    GST_WRITE_FLOAT_LE(map.data + 4 * i, st->frames[i]);
  gst_buffer_unmap(out, &map);
#endif
  GST_BUFFER_PTS(out) = st->FrameTime(first);
  GST_BUFFER_DURATION(out) = st->FrameTime(first + n) - GST_BUFFER_PTS(out);
  GST_BUFFER_OFFSET(out) = static_cast<guint64>(first);
  GST_BUFFER_OFFSET_END(out) = static_cast<guint64>(first + n);
  if (st->discont) {
    GST_BUFFER_FLAG_SET(out, GST_BUFFER_FLAG_DISCONT);
    st->discont = false;
  }
  GST_LOG_OBJECT(self, "frames %" G_GINT64_FORMAT "..%" G_GINT64_FORMAT " at %" GST_TIME_FORMAT,
                 first, first + n - 1, GST_TIME_ARGS(GST_BUFFER_PTS(out)));
  return gst_pad_push(self->srcpad, out);
}

// End of a run: the last frames (with replicated edges) go out, and the next buffer starts a new
// run whose base, if it has no PTS, is where this one's input ended.
static GstFlowReturn gst_mfcc_extract_drain(GstMfccExtract* self) {
  GstMfccExtractState* st = self->state;
  GstFlowReturn ret = GST_FLOW_OK;

  if (!st->mfcc || st->need_base) return ret;
  st->mfcc->InputFinished();
  ret = gst_mfcc_extract_push_frames(self);
  st->Restart(st->SampleTime(st->mfcc->NumSamplesAccepted()));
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

static GstFlowReturn gst_mfcc_extract_process(GstMfccExtract* self, GstBuffer* buffer) {
  GstMfccExtractState* st = self->state;
  MappedBuffer in(buffer);
  GstFlowReturn ret = GST_FLOW_OK;

  if (st->bpf == 0 || !st->mfcc) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, (nullptr), ("buffer before caps"));
    return GST_FLOW_NOT_NEGOTIATED;
  }
  if (!in.mapped) {
    GST_ELEMENT_ERROR(self, RESOURCE, READ, (nullptr), ("could not map the input buffer"));
    return GST_FLOW_ERROR;
  }

  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  bool discont = GST_BUFFER_IS_DISCONT(buffer);
  if (!discont && !st->need_base && GST_CLOCK_TIME_IS_VALID(pts)) {
    const GstClockTime expected = st->SampleTime(st->mfcc->NumSamplesAccepted());
    const GstClockTimeDiff diff = GST_CLOCK_DIFF(expected, pts);
    const GstClockTime half_window = gst_util_uint64_scale_int(
        static_cast<guint64>(st->mfcc->options().WindowSize()), GST_SECOND / 2, kSampleRate);
    if (static_cast<GstClockTime>(ABS(diff)) > half_window) {
      GST_INFO_OBJECT(self,
                      "timestamp %" GST_TIME_FORMAT " is %" GST_STIME_FORMAT
                      " off the expected %" GST_TIME_FORMAT ": new run",
                      GST_TIME_ARGS(pts), GST_STIME_ARGS(diff), GST_TIME_ARGS(expected));
      discont = true;
    }
  }
  if (discont) {
    ret = gst_mfcc_extract_drain(self);
    if (ret != GST_FLOW_OK) return ret;
  }
  if (st->need_base) {
    st->base = GST_CLOCK_TIME_IS_VALID(pts) ? pts : st->fallback_base;
    st->need_base = false;
    GST_DEBUG_OBJECT(self, "new run at %" GST_TIME_FORMAT, GST_TIME_ARGS(st->base));
  }

  const gsize n = in.map.size / st->bpf;
  if (in.map.size % st->bpf != 0) {
    GST_WARNING_OBJECT(self, "buffer of %" G_GSIZE_FORMAT " bytes: partial sample dropped",
                       in.map.size);
  }
  st->samples.resize(n);
  const guint8* data = in.map.data;
  if (st->is_float) {
    // To the 16-bit sample scale HTK works in.
    for (gsize i = 0; i < n; i++) st->samples[i] = GST_READ_FLOAT_LE(data + 4 * i) * 32768.0f;
  } else {
    for (gsize i = 0; i < n; i++) {
      st->samples[i] = static_cast<gint16>(GST_READ_UINT16_LE(data + 2 * i));
    }
  }
  st->mfcc->AcceptWaveform(st->samples.data(), n);
  return gst_mfcc_extract_push_frames(self);
}

static GstFlowReturn gst_mfcc_extract_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(parent);
  GstFlowReturn ret = GST_FLOW_ERROR;

  (void)pad;
  gst_mfcc_extract_guarded(self, [&] { ret = gst_mfcc_extract_process(self, buffer); });
  return ret;
}

static std::string gst_mfcc_extract_describe_caps(GstCaps* caps) {
  GstAudioInfo info;

  if (gst_audio_info_from_caps(&info, caps)) {
    std::string s = std::to_string(GST_AUDIO_INFO_RATE(&info)) + " Hz ";
    const gint channels = GST_AUDIO_INFO_CHANNELS(&info);
    s += channels == 1 ? "mono" : channels == 2 ? "stereo" : std::to_string(channels) + "-channel";
    s += std::string(" ") + GST_AUDIO_INFO_NAME(&info);
    if (GST_AUDIO_INFO_LAYOUT(&info) != GST_AUDIO_LAYOUT_INTERLEAVED) s += " non-interleaved";
    return s;
  }
  gchar* str = gst_caps_to_string(caps);
  std::string s = str;
  g_free(str);
  return s;
}

// The output caps depend on the options only, so they can go out before the input's.
static gboolean gst_mfcc_extract_push_src_caps(GstMfccExtract* self) {
  GstCaps* out = gst_mfcc_extract_src_caps(self->state->mfcc->options());
  GstCaps* current = gst_pad_get_current_caps(self->srcpad);
  gboolean res = TRUE;

  if (!current || !gst_caps_is_equal(current, out)) {
    GST_DEBUG_OBJECT(self, "output caps %" GST_PTR_FORMAT, out);
    res = gst_pad_push_event(self->srcpad, gst_event_new_caps(out));
  }
  if (current) gst_caps_unref(current);
  gst_caps_unref(out);
  return res;
}

static gboolean gst_mfcc_extract_set_caps(GstMfccExtract* self, GstCaps* caps) {
  GstMfccExtractState* st = self->state;
  GstCaps* tmpl = gst_static_pad_template_get_caps(&sink_template);
  const bool ok = gst_caps_is_subset(caps, tmpl);
  GstAudioInfo info;

  gst_caps_unref(tmpl);
  if (!ok || !gst_audio_info_from_caps(&info, caps)) {
    const std::string got = gst_mfcc_extract_describe_caps(caps);
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION,
                      ("mfccextract needs 16000 Hz mono S16LE or F32LE audio, got %s: "
                       "put audioconvert ! audioresample in front",
                       got.c_str()),
                      ("refused caps %" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  if (!st->mfcc && !gst_mfcc_extract_create_front_end(self)) return FALSE;

  st->bpf = GST_AUDIO_INFO_BPF(&info);
  st->is_float = GST_AUDIO_INFO_FORMAT(&info) == GST_AUDIO_FORMAT_F32LE;
  return gst_mfcc_extract_push_src_caps(self);
}

static gboolean gst_mfcc_extract_sink_event(GstPad* pad, GstObject* parent, GstEvent* event) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(parent);
  GstMfccExtractState* st = self->state;
  bool ok = true;

  GST_LOG_OBJECT(self, "%" GST_PTR_FORMAT, event);
  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      gboolean res = FALSE;

      gst_event_parse_caps(event, &caps);
      gst_mfcc_extract_guarded(self, [&] { res = gst_mfcc_extract_set_caps(self, caps); });
      gst_event_unref(event);
      return res;
    }
    case GST_EVENT_SEGMENT: {
      const GstSegment* segment;

      // Frames of the old segment go out under it. Caps must precede the segment downstream; ours
      // are known already, which matters for a stream that starts with a GAP and no input caps.
      ok = gst_mfcc_extract_guarded(self, [&] {
        gst_mfcc_extract_drain(self);
        if (st->mfcc) gst_mfcc_extract_push_src_caps(self);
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
      st->Restart(st->segment.start);
      break;
    }
    case GST_EVENT_GAP: {
      GstClockTime timestamp, duration;

      ok = gst_mfcc_extract_guarded(self, [&] { gst_mfcc_extract_drain(self); });
      gst_event_parse_gap(event, &timestamp, &duration);
      if (GST_CLOCK_TIME_IS_VALID(timestamp)) {
        st->Restart(GST_CLOCK_TIME_IS_VALID(duration) ? timestamp + duration : timestamp);
      }
      break;
    }
    case GST_EVENT_EOS:
      ok = gst_mfcc_extract_guarded(self, [&] { gst_mfcc_extract_drain(self); });
      break;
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

static gboolean gst_mfcc_extract_sink_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_ACCEPT_CAPS: {
      GstCaps* caps;

      // Negotiation itself (the CAPS query) offers the template only. Raw audio forced on us in
      // another shape is let through to the CAPS event, which refuses it with a message that says
      // what to put in front; refused here, upstream would only report "not-negotiated".
      gst_query_parse_accept_caps(query, &caps);
      gst_query_set_accept_caps_result(
          query, !gst_caps_is_empty(caps) && !gst_caps_is_any(caps) &&
                     gst_structure_has_name(gst_caps_get_structure(caps, 0), "audio/x-raw"));
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static gboolean gst_mfcc_extract_src_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(parent);

  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_CAPS: {
      GstCaps* filter;
      GstCaps* caps = gst_pad_get_current_caps(pad);

      if (!caps) {
        bool ok = gst_mfcc_extract_guarded(
            self, [&] { caps = gst_mfcc_extract_src_caps(gst_mfcc_extract_get_options(self)); });
        if (!ok) return FALSE;
      }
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
    case GST_QUERY_LATENCY: {
      gboolean live;
      GstClockTime min, max;

      if (!gst_pad_peer_query(self->sinkpad, query)) return FALSE;
      // Frame i leaves once the window of frame i + look-ahead is complete: the regressions need
      // delta-window (+ accel-window) frames past it.
      const chmm::MfccOptions opts = gst_mfcc_extract_get_options(self);
      const int lookahead =
          opts.delta_window > 0 ? opts.delta_window + std::max(opts.accel_window, 0) : 0;
      const GstClockTime ours = gst_util_uint64_scale_int(
          static_cast<guint64>(opts.WindowSize() + lookahead * opts.FrameShift()), GST_SECOND,
          kSampleRate);
      gst_query_parse_latency(query, &live, &min, &max);
      GST_DEBUG_OBJECT(self, "adding %" GST_TIME_FORMAT " of latency", GST_TIME_ARGS(ours));
      gst_query_set_latency(query, live, min + ours,
                            GST_CLOCK_TIME_IS_VALID(max) ? max + ours : max);
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static GstStateChangeReturn gst_mfcc_extract_change_state(GstElement* element,
                                                          GstStateChange transition) {
  GstMfccExtract* self = GST_MFCC_EXTRACT(element);
  GstMfccExtractState* st = self->state;

  switch (transition) {
    case GST_STATE_CHANGE_READY_TO_PAUSED:
      gst_segment_init(&st->segment, GST_FORMAT_TIME);
      if (!gst_mfcc_extract_create_front_end(self)) return GST_STATE_CHANGE_FAILURE;
      break;
    default:
      break;
  }

  GstStateChangeReturn ret = GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
  if (ret == GST_STATE_CHANGE_FAILURE) return ret;

  switch (transition) {
    case GST_STATE_CHANGE_PAUSED_TO_READY:
      st->mfcc.reset();
      st->bpf = 0;
      st->samples = std::vector<float>();
      st->frames = std::vector<float>();
      break;
    default:
      break;
  }
  return ret;
}
