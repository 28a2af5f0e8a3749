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
 * SECTION:element-pcamouth
 * @title: pcamouth
 * @short_description: mouth images from visual parameters (the facial animation unit's synthesis)
 *
 * pcamouth is the mouth synthesis of the paper's facial animation unit (Xie & Liu 2007, Sec. 6
 * and 6.1): from the visual parameters chmmconvert predicts (`application/x-chmm-visual`, the
 * bundle's eigenmouth coefficients) it renders one RGB mouth image a video frame. It wraps
 * chmm::MouthRenderer: a 3-frame moving average over the parameters (#GstPcaMouth:smooth), the
 * performance refinement with the bundle's typical mouths (#GstPcaMouth:refine, Eq. 14-16), the
 * PCA expansion (Eq. 12 or 16) and Gaussian sensor noise estimated from the appearance model
 * (#GstPcaMouth:noise).
 *
 * The output is always 25/1 video of the appearance model's size: at 100/1 input only every
 * fourth frame is rendered (video frame k is audio frame 4k, chmm/resample.h). Each output frame
 * has the PTS of the input frame it was rendered from; smoothing needs the next frame, so it holds
 * one frame back (40 ms of latency) and the last frame of a run goes out at its end (EOS, GAP,
 * SEGMENT, a DISCONT buffer).
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 filesrc location=sentence.mkv ! decodebin3 ! audioconvert ! audioresample ! mfccextract ! chmmconvert bundle=grid-s1.bundle ! pcamouth bundle=grid-s1.bundle ! videoconvert ! x264enc ! mp4mux ! filesink location=mouth.mp4
 * ]| Animates the mouth for the sound track of sentence.mkv and encodes it to mouth.mp4.
 */
// clang-format on

#include "gstpcamouth.h"

#include "gstchmmmeta.h"

#include <gst/video/video.h>

#include <chmm/appearance.h>
#include <chmm/bundle.h>
#include <chmm/jaw.h>
#include <chmm/mouth_renderer.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <deque>
#include <exception>
#include <limits>
#include <memory>
#include <string>
#include <vector>

GST_DEBUG_CATEGORY_STATIC(gst_pca_mouth_debug);
#define GST_CAT_DEFAULT gst_pca_mouth_debug

// The property defaults are MouthRenderOptions' own, so that they live in one place.
static const chmm::MouthRenderOptions kDefaults;

// The output is video; 100/1 input (the audio frame rate) is sampled at every kVideoStep-th frame.
static constexpr int kVideoRate = 25;
static constexpr int kAudioRate = 100;
static constexpr int kVideoStep = kAudioRate / kVideoRate;
static constexpr GstClockTime kVideoFrame = GST_SECOND / kVideoRate;

enum {
  PROP_0,
  PROP_BUNDLE,
  PROP_SMOOTH,
  PROP_REFINE,
  PROP_NOISE,
  PROP_SEED,
  PROP_JAW,
};

static GstStaticPadTemplate sink_template = GST_STATIC_PAD_TEMPLATE(
    "sink", GST_PAD_SINK, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("application/x-chmm-visual, format = (string) F32LE, "
                    "dimension = (int) [ 1, MAX ], framerate = (fraction) { 25/1, 100/1 }"));

static GstStaticPadTemplate src_template = GST_STATIC_PAD_TEMPLATE(
    "src", GST_PAD_SRC, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("video/x-raw, format = (string) { RGB, RGBA }, width = (int) [ 1, MAX ], "
                    "height = (int) [ 1, MAX ], framerate = (fraction) 25/1, "
                    "pixel-aspect-ratio = (fraction) 1/1"));

struct GstPcaMouthSettings {
  std::string bundle;
  bool smooth = kDefaults.smooth;
  bool refine = kDefaults.refine;
  bool noise = kDefaults.noise;
  guint seed = kDefaults.seed;
  bool jaw = true;
};

// What the element keeps of a bundle: the eigenmouths, the typical mouths (possibly none) and the
// output frame they give.
struct GstPcaMouthModel {
  chmm::AppearanceModel appearance;
  chmm::TypicalMouths typical;
  chmm::JawCandidates jaw;  // possibly none
  GstVideoInfo info;        // the mouth alone: RGB, the crop's size
  GstVideoInfo jaw_info;    // the mouth-and-jaw patch: RGBA, the patch's size (when jaw is set)
};

// Everything C++ the element owns, behind the one pointer made in init and deleted in finalize.
struct GstPcaMouthState {
  // Property values; GST_OBJECT_LOCK guards them.
  GstPcaMouthSettings props;

  // From NULL->READY (reloaded at READY->PAUSED if the property changed meanwhile) to
  // READY->NULL. Caps queries read it from other threads: it is replaced only in state changes.
  std::unique_ptr<GstPcaMouthModel> model;
  std::string bundle_path;
  bool warned_no_typical = false;  // for this model

  // Made at READY->PAUSED from a snapshot of the properties; refers to the model.
  std::unique_ptr<chmm::MouthRenderer> renderer;
  // Jaw selection (Sec. 6.2), when the property asks for it and the bundle has candidates.
  bool jaw_on = false;
  std::unique_ptr<chmm::JawSelector> jaw_selector;
  std::unique_ptr<chmm::JawCompositor> jaw_compositor;
  bool warned_no_energy = false;
  std::atomic<int> delay_frames{-1};  // the renderer's, once made; read by latency queries

  // Streaming state: the streaming thread's, and the state changes' while the pads are inactive.
  bool have_caps = false;           // input caps accepted
  bool caps_refused = false;        // input caps refused (the error is posted already)
  bool caps_sent = false;           // our caps pushed downstream
  bool downstream_refused = false;  // downstream refused them (the error is posted already)
  int in_rate = 0;                  // 25 or 100
  // A run is the frames since the start, a flush, SEGMENT, GAP or DISCONT buffer: the renderer
  // smooths within a run, and the 100/1 sampling and the output offsets count from its start.
  int64_t run_in = 0;            // input frames of this run
  guint64 run_out = 0;           // output frames of this run
  bool discont = true;           // the next output buffer carries DISCONT
  std::deque<GstClockTime> pts;  // PTS of the frames given to the renderer whose crops are due
  std::deque<float> energy;      // their audio energy (NaN: none), for jaw selection
  GstClockTime next_pts = 0;     // where an input frame without PTS is put
  std::vector<float> frame;      // one input frame
  std::vector<uint8_t> crops;    // the renderer's output, tightly packed

  void Restart() {
    run_in = 0;
    run_out = 0;
    discont = true;
    pts.clear();
    energy.clear();
  }
};

struct _GstPcaMouth {
  GstElement parent;

  GstPad* sinkpad;
  GstPad* srcpad;

  GstPcaMouthState* state;
};

#define gst_pca_mouth_parent_class parent_class
G_DEFINE_TYPE(GstPcaMouth, gst_pca_mouth, GST_TYPE_ELEMENT);
GST_ELEMENT_REGISTER_DEFINE(pcamouth, "pcamouth", GST_RANK_NONE, GST_TYPE_PCA_MOUTH);

static void gst_pca_mouth_finalize(GObject* object);
static void gst_pca_mouth_set_property(GObject* object, guint prop_id, const GValue* value,
                                       GParamSpec* pspec);
static void gst_pca_mouth_get_property(GObject* object, guint prop_id, GValue* value,
                                       GParamSpec* pspec);
static GstStateChangeReturn gst_pca_mouth_change_state(GstElement* element,
                                                       GstStateChange transition);
static GstFlowReturn gst_pca_mouth_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer);
static gboolean gst_pca_mouth_sink_event(GstPad* pad, GstObject* parent, GstEvent* event);
static gboolean gst_pca_mouth_sink_query(GstPad* pad, GstObject* parent, GstQuery* query);
static gboolean gst_pca_mouth_src_query(GstPad* pad, GstObject* parent, GstQuery* query);

static void gst_pca_mouth_class_init(GstPcaMouthClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  const GParamFlags flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                     GST_PARAM_MUTABLE_READY);
  const GstPcaMouthSettings defaults;

  GST_DEBUG_CATEGORY_INIT(gst_pca_mouth_debug, "pcamouth", 0, "Mouth synthesis");

  gobject_class->set_property = gst_pca_mouth_set_property;
  gobject_class->get_property = gst_pca_mouth_get_property;
  gobject_class->finalize = gst_pca_mouth_finalize;

  /**
   * GstPcaMouth:bundle:
   *
   * Path of the model bundle folder (chmm-train's output); pcamouth uses its appearance model
   * and, when it has them, its typical mouths. Loaded and checked at NULL->READY; a bundle that
   * does not load fails the state change.
   */
  g_object_class_install_property(
      gobject_class, PROP_BUNDLE,
      g_param_spec_string("bundle", "Model bundle", "Path of the model bundle folder", nullptr,
                          flags));
  /**
   * GstPcaMouth:smooth:
   *
   * Average each video frame's visual parameters with its neighbours' (3 frames, centred) before
   * rendering, to remove jitter (Sec. 6). Holds one frame back.
   */
  g_object_class_install_property(
      gobject_class, PROP_SMOOTH,
      g_param_spec_boolean("smooth", "Smooth",
                           "3-frame moving average over the visual parameters (one frame of delay)",
                           defaults.smooth, flags));
  /**
   * GstPcaMouth:refine:
   *
   * The performance refinement (Sec. 6.1, Eq. 14-16): expand with the detail coefficients of the
   * bundle's typical mouth nearest the frame's visual parameters. Without typical mouths in the
   * bundle it is off, with a warning.
   */
  g_object_class_install_property(
      gobject_class, PROP_REFINE,
      g_param_spec_boolean("refine", "Refine",
                           "Add the detail coefficients of the nearest typical mouth (Eq. 14-16)",
                           defaults.refine, flags));
  /**
   * GstPcaMouth:noise:
   *
   * Add Gaussian sensor noise to every pixel, one standard deviation a channel, estimated from the
   * appearance model's eigenvalues.
   */
  g_object_class_install_property(
      gobject_class, PROP_NOISE,
      g_param_spec_boolean("noise", "Noise", "Add Gaussian sensor noise estimated from the model",
                           defaults.noise, flags));
  /**
   * GstPcaMouth:seed:
   *
   * Seed of the noise: the same seed gives the same frames for the same input (again after a
   * flush).
   */
  g_object_class_install_property(gobject_class, PROP_SEED,
                                  g_param_spec_uint("seed", "Seed", "Seed of the sensor noise", 0,
                                                    G_MAXUINT32, defaults.seed, flags));

  /**
   * GstPcaMouth:jaw:
   *
   * Jaw selection (Sec. 6.2): each mouth is cloned into the lower face of the bundle's jaw
   * candidate whose opening the frame's audio energy gives (the energy chmmconvert puts in each
   * buffer's GstChmmVisemeMeta), and the output is that mouth-and-jaw patch as RGBA, alpha the
   * blending mask, with a "mouth" GstVideoRegionOfInterestMeta giving the mouth crop's rectangle
   * in it (what poissonblend reads). Off, or with a bundle without jaw candidates, the output is
   * the mouth alone as RGB.
   */
  g_object_class_install_property(
      gobject_class, PROP_JAW,
      g_param_spec_boolean("jaw", "Jaw selection",
                           "Clone each mouth into the jaw candidate its audio energy selects "
                           "(RGBA output); needs jaw candidates in the bundle",
                           defaults.jaw, flags));

  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "PCA mouth synthesis", "Filter/Converter/Video",
      "Renders mouth images from visual parameters: smoothing, performance refinement, PCA "
      "expansion and sensor noise (Xie & Liu 2007)",
      "The chmm authors");

  element_class->change_state = GST_DEBUG_FUNCPTR(gst_pca_mouth_change_state);
}

static void gst_pca_mouth_init(GstPcaMouth* self) {
  self->state = new GstPcaMouthState();

  self->sinkpad = gst_pad_new_from_static_template(&sink_template, "sink");
  gst_pad_set_chain_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_pca_mouth_chain));
  gst_pad_set_event_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_pca_mouth_sink_event));
  gst_pad_set_query_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_pca_mouth_sink_query));
  gst_element_add_pad(GST_ELEMENT(self), self->sinkpad);

  self->srcpad = gst_pad_new_from_static_template(&src_template, "src");
  gst_pad_set_query_function(self->srcpad, GST_DEBUG_FUNCPTR(gst_pca_mouth_src_query));
  gst_element_add_pad(GST_ELEMENT(self), self->srcpad);
}

static void gst_pca_mouth_finalize(GObject* object) {
  GstPcaMouth* self = GST_PCA_MOUTH(object);

  delete self->state;
  self->state = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_pca_mouth_set_property(GObject* object, guint prop_id, const GValue* value,
                                       GParamSpec* pspec) {
  GstPcaMouth* self = GST_PCA_MOUTH(object);
  GstPcaMouthSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  if (GST_STATE(self) > GST_STATE_READY) {
    GST_WARNING_OBJECT(self, "%s changed in %s: it takes effect at the next READY->PAUSED",
                       pspec->name, gst_element_state_get_name(GST_STATE(self)));
  }
  switch (prop_id) {
    case PROP_BUNDLE: {
      const gchar* s = g_value_get_string(value);
      p.bundle = s ? s : "";
      break;
    }
    case PROP_SMOOTH:
      p.smooth = g_value_get_boolean(value);
      break;
    case PROP_REFINE:
      p.refine = g_value_get_boolean(value);
      break;
    case PROP_NOISE:
      p.noise = g_value_get_boolean(value);
      break;
    case PROP_SEED:
      p.seed = g_value_get_uint(value);
      break;
    case PROP_JAW:
      p.jaw = g_value_get_boolean(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_pca_mouth_get_property(GObject* object, guint prop_id, GValue* value,
                                       GParamSpec* pspec) {
  GstPcaMouth* self = GST_PCA_MOUTH(object);
  const GstPcaMouthSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_BUNDLE:
      g_value_set_string(value, p.bundle.empty() ? nullptr : p.bundle.c_str());
      break;
    case PROP_SMOOTH:
      g_value_set_boolean(value, p.smooth);
      break;
    case PROP_REFINE:
      g_value_set_boolean(value, p.refine);
      break;
    case PROP_NOISE:
      g_value_set_boolean(value, p.noise);
      break;
    case PROP_SEED:
      g_value_set_uint(value, p.seed);
      break;
    case PROP_JAW:
      g_value_set_boolean(value, p.jaw);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static GstPcaMouthSettings gst_pca_mouth_get_settings(GstPcaMouth* self) {
  GST_OBJECT_LOCK(self);
  GstPcaMouthSettings s = self->state->props;
  GST_OBJECT_UNLOCK(self);
  return s;
}

// Runs f, turning any C++ exception into an element error: none may unwind into GStreamer's C.
template <typename F>
static bool gst_pca_mouth_guarded(GstPcaMouth* self, F&& f) {
  std::string what;
  try {
    f();
    return true;
  } catch (const std::exception& e) {
    what = e.what();
  } catch (...) {
    what = "unknown exception";
  }
  GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Mouth rendering failed: %s", what.c_str()), (nullptr));
  return false;
}

// NULL->READY (and READY->PAUSED when the property changed in READY): the appearance model and
// the typical mouths. On failure (error posted) the element keeps no model.
static bool gst_pca_mouth_load_bundle(GstPcaMouth* self, const std::string& path) {
  GstPcaMouthState* st = self->state;

  st->renderer.reset();  // it refers to the model
  st->delay_frames = -1;
  st->model.reset();
  st->bundle_path.clear();
  st->warned_no_typical = false;
  if (path.empty()) {
    GST_ELEMENT_ERROR(self, RESOURCE, NOT_FOUND,
                      ("No bundle: set the bundle property to a model bundle folder"), (nullptr));
    return false;
  }
  auto model = std::make_unique<GstPcaMouthModel>();
  try {
    // Only the eigenmouths, the typical mouths and the jaw candidates are needed: the AV models
    // are not read.
    chmm::BundleLoadOptions parts;
    parts.recognition = false;
    parts.all_systems = false;
    chmm::Bundle bundle = chmm::LoadBundle(path, parts);
    model->appearance = std::move(bundle.appearance);
    if (!bundle.typical_mouths.empty()) {
      model->typical =
          chmm::TypicalMouths::Parse(bundle.typical_mouths, path + "/typical-mouths.bin");
    }
    if (!bundle.jaw_candidates.empty()) {
      model->jaw = chmm::JawCandidates::Parse(bundle.jaw_candidates, path + "/jaw-candidates.bin");
    }
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ,
                      ("Failed to load bundle %s: %s", path.c_str(), e.what()), (nullptr));
    return false;
  }
  const chmm::AppearanceModel& app = model->appearance;
  if (app.IsEmpty() ||
      !gst_video_info_set_format(&model->info, GST_VIDEO_FORMAT_RGB, app.Width(), app.Height())) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ,
                      ("Failed to load bundle %s: its appearance model has no usable frame size "
                       "(%d x %d)",
                       path.c_str(), app.Width(), app.Height()),
                      (nullptr));
    return false;
  }
  if (!model->jaw.empty() &&
      (model->jaw.CropWidth() != app.Width() || model->jaw.CropHeight() != app.Height() ||
       !gst_video_info_set_format(&model->jaw_info, GST_VIDEO_FORMAT_RGBA,
                                  model->jaw.spec().width, model->jaw.spec().height))) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ,
                      ("Failed to load bundle %s: its jaw candidates hold %d x %d mouths, its "
                       "appearance model %d x %d",
                       path.c_str(), model->jaw.CropWidth(), model->jaw.CropHeight(), app.Width(),
                       app.Height()),
                      (nullptr));
    return false;
  }
  for (GstVideoInfo* info : {&model->info, &model->jaw_info}) {
    GST_VIDEO_INFO_FPS_N(info) = kVideoRate;
    GST_VIDEO_INFO_FPS_D(info) = 1;
    GST_VIDEO_INFO_PAR_N(info) = 1;
    GST_VIDEO_INFO_PAR_D(info) = 1;
  }
  GST_DEBUG_OBJECT(self, "bundle %s: %d x %d mouths, %d visual values, %d typical mouths",
                   path.c_str(), app.Width(), app.Height(), app.FeatureDim(),
                   model->typical.size());
  st->model = std::move(model);
  st->bundle_path = path;
  return true;
}

// READY->PAUSED: the renderer, from a snapshot of the properties.
static bool gst_pca_mouth_start(GstPcaMouth* self) {
  GstPcaMouthState* st = self->state;
  const GstPcaMouthSettings s = gst_pca_mouth_get_settings(self);

  if (!st->model || st->bundle_path != s.bundle) {
    if (!gst_pca_mouth_load_bundle(self, s.bundle)) return false;
  }
  const GstPcaMouthModel& model = *st->model;
  chmm::MouthRenderOptions opts;
  opts.smooth = s.smooth;
  opts.refine = s.refine && !model.typical.empty();
  opts.noise = s.noise;
  opts.seed = s.seed;
  if (s.refine && model.typical.empty() && !st->warned_no_typical) {
    st->warned_no_typical = true;
    GST_WARNING_OBJECT(self, "bundle %s has no typical mouths: refinement off",
                       st->bundle_path.c_str());
    GST_ELEMENT_WARNING(self, LIBRARY, SETTINGS,
                        ("Bundle %s has no typical mouths (typical-mouths.bin): rendering without "
                         "the performance refinement",
                         st->bundle_path.c_str()),
                        (nullptr));
  }
  try {
    st->renderer = std::make_unique<chmm::MouthRenderer>(model.appearance, model.typical, opts);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(
        self, LIBRARY, SETTINGS,
        ("Could not set up mouth rendering with bundle %s: %s", st->bundle_path.c_str(), e.what()),
        (nullptr));
    return false;
  }
  st->jaw_on = s.jaw && !model.jaw.empty();
  st->jaw_selector.reset();
  st->jaw_compositor.reset();
  st->warned_no_energy = false;
  if (st->jaw_on) {
    try {
      st->jaw_selector = std::make_unique<chmm::JawSelector>(model.jaw);
      st->jaw_compositor = std::make_unique<chmm::JawCompositor>(model.jaw);
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS,
                        ("Could not set up jaw selection with bundle %s: %s",
                         st->bundle_path.c_str(), e.what()),
                        (nullptr));
      return false;
    }
  }
  st->delay_frames = st->renderer->Delay();
  st->have_caps = false;
  st->caps_refused = false;
  st->caps_sent = false;
  st->downstream_refused = false;
  st->in_rate = 0;
  st->next_pts = 0;
  st->frame.assign(static_cast<size_t>(model.appearance.FeatureDim()), 0.0f);
  st->Restart();
  return true;
}

static void gst_pca_mouth_stop(GstPcaMouth* self) {
  GstPcaMouthState* st = self->state;

  st->delay_frames = -1;
  st->renderer.reset();
  st->jaw_selector.reset();
  st->jaw_compositor.reset();
  st->jaw_on = false;
  st->have_caps = false;
  st->caps_sent = false;
  st->frame = std::vector<float>();
  st->crops = std::vector<uint8_t>();
  st->Restart();
}

// The output frame: the mouth-and-jaw patch with jaw selection, else the mouth. Once started the
// renderer's choice holds; before, the property's.
static const GstVideoInfo* gst_pca_mouth_out_info(GstPcaMouth* self) {
  GstPcaMouthState* st = self->state;
  const GstPcaMouthModel* model = st->model.get();
  if (!model) return nullptr;
  bool jaw = st->jaw_on;
  if (!st->renderer) {
    GST_OBJECT_LOCK(self);
    jaw = st->props.jaw && !model->jaw.empty();
    GST_OBJECT_UNLOCK(self);
  }
  return jaw ? &model->jaw_info : &model->info;
}

// Our output caps: fixed by the model once it is loaded, the template before.
static GstCaps* gst_pca_mouth_src_caps(GstPcaMouth* self) {
  const GstVideoInfo* info = gst_pca_mouth_out_info(self);

  if (!info) return gst_static_pad_template_get_caps(&src_template);
  return gst_caps_new_simple(
      "video/x-raw", "format", G_TYPE_STRING,
      gst_video_format_to_string(GST_VIDEO_INFO_FORMAT(info)), "width", G_TYPE_INT,
      GST_VIDEO_INFO_WIDTH(info), "height", G_TYPE_INT, GST_VIDEO_INFO_HEIGHT(info), "framerate",
      GST_TYPE_FRACTION, kVideoRate, 1, "pixel-aspect-ratio", GST_TYPE_FRACTION, 1, 1, nullptr);
}

// Our caps are fixed by the bundle: there is nothing to negotiate, but downstream refusing them
// is said here, once, rather than left to a bare not-negotiated (which an upstream element that
// pushes only at EOS, as chmmconvert does, may never report).
static bool gst_pca_mouth_send_caps(GstPcaMouth* self) {
  GstPcaMouthState* st = self->state;

  if (st->caps_sent) return true;
  GstCaps* caps = gst_pca_mouth_src_caps(self);
  GST_DEBUG_OBJECT(self, "output caps %" GST_PTR_FORMAT, caps);
  if (gst_pad_is_linked(self->srcpad) && !gst_pad_peer_query_accept_caps(self->srcpad, caps)) {
    if (!st->downstream_refused) {
      st->downstream_refused = true;
      const GstVideoInfo* info = gst_pca_mouth_out_info(self);
      GST_ELEMENT_ERROR(self, CORE, NEGOTIATION,
                        ("Downstream does not accept pcamouth's %d x %d %s video at 25/1 (the "
                         "bundle's %s size)",
                         GST_VIDEO_INFO_WIDTH(info), GST_VIDEO_INFO_HEIGHT(info),
                         gst_video_format_to_string(GST_VIDEO_INFO_FORMAT(info)),
                         st->jaw_on ? "mouth-and-jaw patch" : "mouth"),
                        ("refused caps %" GST_PTR_FORMAT, caps));
    }
    gst_caps_unref(caps);
    return false;
  }
  st->caps_sent = gst_pad_push_event(self->srcpad, gst_event_new_caps(caps));
  gst_caps_unref(caps);
  return st->caps_sent;
}

// Pushes the n crops the renderer has just made, each with the PTS of its input frame.
static GstFlowReturn gst_pca_mouth_push_crops(GstPcaMouth* self, int n) {
  GstPcaMouthState* st = self->state;
  GstVideoInfo* info = const_cast<GstVideoInfo*>(gst_pca_mouth_out_info(self));
  const int width = GST_VIDEO_INFO_WIDTH(&st->model->info),
            height = GST_VIDEO_INFO_HEIGHT(&st->model->info);
  const size_t row = static_cast<size_t>(width) * chmm::kNumChannels;
  const size_t crop_size = row * static_cast<size_t>(height);

  if (n < 0 || st->crops.size() != static_cast<size_t>(n) * crop_size ||
      st->pts.size() < static_cast<size_t>(n)) {
    GST_ELEMENT_ERROR(self, LIBRARY, FAILED,
                      ("Mouth rendering failed: %d crops in %zu bytes for %zu pending frames", n,
                       st->crops.size(), st->pts.size()),
                      (nullptr));
    return GST_FLOW_ERROR;
  }
  // The renderer returns crops in input order: the oldest pending frames are theirs.
  std::vector<GstClockTime> times(st->pts.begin(), st->pts.begin() + n);
  st->pts.erase(st->pts.begin(), st->pts.begin() + n);
  std::vector<float> energy(st->energy.begin(), st->energy.begin() + n);
  st->energy.erase(st->energy.begin(), st->energy.begin() + n);

  for (int i = 0; i < n; i++) {
    GstBuffer* out = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(info), nullptr);
    gst_buffer_add_video_meta_full(out, GST_VIDEO_FRAME_FLAG_NONE, GST_VIDEO_INFO_FORMAT(info),
                                   GST_VIDEO_INFO_WIDTH(info), GST_VIDEO_INFO_HEIGHT(info),
                                   GST_VIDEO_INFO_N_PLANES(info), info->offset, info->stride);
    GstVideoFrame frame;
    if (!gst_video_frame_map(&frame, info, out, GST_MAP_WRITE)) {
      gst_buffer_unref(out);
      GST_ELEMENT_ERROR(self, RESOURCE, WRITE, (nullptr), ("could not map an output frame"));
      return GST_FLOW_ERROR;
    }
    guint8* dst = static_cast<guint8*>(GST_VIDEO_FRAME_PLANE_DATA(&frame, 0));
    const size_t stride = static_cast<size_t>(GST_VIDEO_FRAME_PLANE_STRIDE(&frame, 0));
    const uint8_t* src = st->crops.data() + static_cast<size_t>(i) * crop_size;
    if (st->jaw_on) {
      const int candidate = st->jaw_selector->Next(energy[i]);
      st->jaw_compositor->Compose(candidate, src, dst, static_cast<int>(stride));
    } else {
      // RGB rows are padded to 4 bytes: copy row by row, zeroing the padding.
      for (int y = 0; y < height; y++) {
        std::memcpy(dst + y * stride, src + y * row, row);
        std::memset(dst + y * stride + row, 0, stride - row);
      }
    }
    gst_video_frame_unmap(&frame);
    if (st->jaw_on) {
      // Where the mouth crop is in the patch, for poissonblend's placement.
      const chmm::JawPatchSpec& spec = st->model->jaw.spec();
      gst_buffer_add_video_region_of_interest_meta(out, "mouth", spec.mouth_x, spec.mouth_y,
                                                   width, height);
    }

    GST_BUFFER_PTS(out) = times[i];
    GST_BUFFER_DURATION(out) = kVideoFrame;
    GST_BUFFER_OFFSET(out) = st->run_out;
    GST_BUFFER_OFFSET_END(out) = st->run_out + 1;
    st->run_out++;
    if (st->discont) {
      GST_BUFFER_FLAG_SET(out, GST_BUFFER_FLAG_DISCONT);
      st->discont = false;
    }
    const GstFlowReturn ret = gst_pad_push(self->srcpad, out);
    if (ret != GST_FLOW_OK) return ret;
  }
  return GST_FLOW_OK;
}

// End of a run (EOS, GAP, SEGMENT, DISCONT buffer, new input rate): the renderer's held frame goes
// out, and the next frame starts a new run.
static GstFlowReturn gst_pca_mouth_drain(GstPcaMouth* self) {
  GstPcaMouthState* st = self->state;
  GstFlowReturn ret = GST_FLOW_OK;

  if (!st->renderer || st->run_in == 0) return ret;
  st->crops.clear();
  const int n = st->renderer->Finish(&st->crops);
  ret = gst_pca_mouth_push_crops(self, n);
  st->Restart();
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

static GstFlowReturn gst_pca_mouth_process(GstPcaMouth* self, GstBuffer* buffer) {
  GstPcaMouthState* st = self->state;
  MappedBuffer in(buffer);

  if (!st->have_caps || !st->renderer) {
    // A refused CAPS event has posted its error already.
    if (!st->caps_refused) {
      GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, (nullptr), ("buffer before caps"));
    }
    return GST_FLOW_NOT_NEGOTIATED;
  }
  if (!in.mapped) {
    GST_ELEMENT_ERROR(self, RESOURCE, READ, (nullptr), ("could not map the input buffer"));
    return GST_FLOW_ERROR;
  }
  if (!st->caps_sent && !gst_pca_mouth_send_caps(self)) {
    return GST_PAD_IS_FLUSHING(self->srcpad) ? GST_FLOW_FLUSHING : GST_FLOW_NOT_NEGOTIATED;
  }

  const int dim = static_cast<int>(st->frame.size());
  if (in.map.size != static_cast<gsize>(dim) * sizeof(float)) {
    GST_ELEMENT_ERROR(
        self, STREAM, DECODE,
        ("A buffer of %" G_GSIZE_FORMAT " bytes is not one frame of %d floats", in.map.size, dim),
        (nullptr));
    return GST_FLOW_ERROR;
  }
  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  for (int k = 0; k < dim; k++) {
    st->frame[k] = GST_READ_FLOAT_LE(in.map.data + 4 * k);
    if (!std::isfinite(st->frame[k])) {
      GST_ELEMENT_ERROR(
          self, STREAM, DECODE,
          ("The input frame at %" GST_TIME_FORMAT " has a NaN or infinite value (value %d of %d)",
           GST_TIME_ARGS(pts), k, dim),
          (nullptr));
      return GST_FLOW_ERROR;
    }
  }

  if (GST_BUFFER_IS_DISCONT(buffer)) {
    const GstFlowReturn ret = gst_pca_mouth_drain(self);
    if (ret != GST_FLOW_OK) return ret;
  }
  const GstClockTime t = GST_CLOCK_TIME_IS_VALID(pts) ? pts : st->next_pts;
  st->next_pts = t + gst_util_uint64_scale_int(GST_SECOND, 1, st->in_rate);
  const int64_t index = st->run_in++;
  if (st->in_rate == kAudioRate && index % kVideoStep != 0) return GST_FLOW_OK;

  st->pts.push_back(t);
  float energy = std::numeric_limits<float>::quiet_NaN();
  if (st->jaw_on) {
    const GstChmmVisemeMeta* vm = gst_buffer_get_chmm_viseme_meta(buffer);
    if (vm && vm->has_energy && std::isfinite(vm->energy)) {
      energy = vm->energy;
    } else if (!st->warned_no_energy) {
      st->warned_no_energy = true;
      GST_ELEMENT_WARNING(self, STREAM, FORMAT,
                          ("The input has no audio energy (chmmconvert's viseme meta): the jaw "
                           "stays closed"),
                          ("buffer at %" GST_TIME_FORMAT, GST_TIME_ARGS(t)));
    }
  }
  st->energy.push_back(energy);
  st->crops.clear();
  const int n = st->renderer->Push(st->frame.data(), &st->crops);
  return gst_pca_mouth_push_crops(self, n);
}

static GstFlowReturn gst_pca_mouth_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer) {
  GstPcaMouth* self = GST_PCA_MOUTH(parent);
  GstFlowReturn ret = GST_FLOW_ERROR;

  (void)pad;
  gst_pca_mouth_guarded(self, [&] { ret = gst_pca_mouth_process(self, buffer); });
  return ret;
}

static std::string gst_pca_mouth_describe_caps(GstCaps* caps) {
  if (!gst_caps_is_empty(caps) && !gst_caps_is_any(caps)) {
    const GstStructure* s = gst_caps_get_structure(caps, 0);
    gint dim = 0, n = 0, d = 0;
    if (gst_structure_has_name(s, "application/x-chmm-visual") &&
        gst_structure_get_int(s, "dimension", &dim) &&
        gst_structure_get_fraction(s, "framerate", &n, &d) &&
        gst_structure_get_string(s, "format")) {
      return std::to_string(dim) + "-value " + gst_structure_get_string(s, "format") +
             " frames at " + std::to_string(n) + "/" + std::to_string(d);
    }
  }
  gchar* str = gst_caps_to_string(caps);
  std::string r = str;
  g_free(str);
  return r;
}

static gboolean gst_pca_mouth_set_caps(GstPcaMouth* self, GstCaps* caps) {
  GstPcaMouthState* st = self->state;

  if (!st->model || !st->renderer) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, (nullptr), ("caps before the element started"));
    return FALSE;
  }
  const int dim = st->model->appearance.FeatureDim();
  GstCaps* tmpl = gst_static_pad_template_get_caps(&sink_template);
  GstCaps* want = gst_caps_copy(tmpl);
  gst_caps_unref(tmpl);
  gst_caps_set_simple(want, "dimension", G_TYPE_INT, dim, nullptr);
  const bool ok = gst_caps_is_fixed(caps) && gst_caps_is_subset(caps, want);
  gst_caps_unref(want);
  if (!ok) {
    const std::string got = gst_pca_mouth_describe_caps(caps);
    st->have_caps = false;
    st->caps_refused = true;
    GST_ELEMENT_ERROR(self, STREAM, FORMAT,
                      ("pcamouth needs %d-value F32LE visual parameters at 25/1 or 100/1 (the "
                       "bundle's appearance model), got %s",
                       dim, got.c_str()),
                      ("refused caps %" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  gint n = 0, d = 0;
  gst_structure_get_fraction(gst_caps_get_structure(caps, 0), "framerate", &n, &d);
  // The sampling of 100/1 counts frames from the start of a run: a new rate starts a new one.
  if (st->have_caps && n != st->in_rate) gst_pca_mouth_drain(self);
  st->in_rate = n;
  st->have_caps = true;
  st->caps_refused = false;
  return gst_pca_mouth_send_caps(self);
}

static gboolean gst_pca_mouth_sink_event(GstPad* pad, GstObject* parent, GstEvent* event) {
  GstPcaMouth* self = GST_PCA_MOUTH(parent);
  GstPcaMouthState* st = self->state;
  bool ok = true;

  GST_LOG_OBJECT(self, "%" GST_PTR_FORMAT, event);
  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      gboolean res = FALSE;

      gst_event_parse_caps(event, &caps);
      gst_pca_mouth_guarded(self, [&] { res = gst_pca_mouth_set_caps(self, caps); });
      gst_event_unref(event);
      return res;
    }
    case GST_EVENT_SEGMENT: {
      const GstSegment* segment;

      // The held frame goes out under the old segment; smoothing does not cross into the new one.
      // Caps must precede the segment downstream: ours are known from the bundle.
      ok = gst_pca_mouth_guarded(self, [&] { gst_pca_mouth_drain(self); });
      if (st->model && st->renderer) gst_pca_mouth_send_caps(self);
      gst_event_parse_segment(event, &segment);
      if (segment->format == GST_FORMAT_TIME) {
        st->next_pts = segment->start;
      } else {
        GST_WARNING_OBJECT(self, "%s segment replaced by a TIME segment from 0",
                           gst_format_get_name(segment->format));
        GstSegment time;
        gst_segment_init(&time, GST_FORMAT_TIME);
        const guint32 seqnum = gst_event_get_seqnum(event);
        gst_event_unref(event);
        event = gst_event_new_segment(&time);
        gst_event_set_seqnum(event, seqnum);
        st->next_pts = 0;
      }
      break;
    }
    case GST_EVENT_GAP:
    case GST_EVENT_EOS:
      ok = gst_pca_mouth_guarded(self, [&] { gst_pca_mouth_drain(self); });
      break;
    case GST_EVENT_FLUSH_STOP:
      ok = gst_pca_mouth_guarded(self, [&] {
        if (st->renderer) st->renderer->Reset();
      });
      st->Restart();
      st->next_pts = 0;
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
static gboolean gst_pca_mouth_answer_caps(GstQuery* query, GstCaps* caps) {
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

static gboolean gst_pca_mouth_sink_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstPcaMouth* self = GST_PCA_MOUTH(parent);

  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_CAPS: {
      GstCaps* caps = gst_static_pad_template_get_caps(&sink_template);

      // With the bundle known, only its appearance model's dimension.
      if (self->state->model) {
        caps = gst_caps_make_writable(caps);
        gst_caps_set_simple(caps, "dimension", G_TYPE_INT,
                            self->state->model->appearance.FeatureDim(), nullptr);
      }
      return gst_pca_mouth_answer_caps(query, caps);
    }
    case GST_QUERY_ACCEPT_CAPS: {
      GstCaps* caps;

      // Parameters of another dimension or rate are let through to the CAPS event, which refuses
      // them with a message saying what is needed; refused here, upstream would only report
      // "not-negotiated".
      gst_query_parse_accept_caps(query, &caps);
      gst_query_set_accept_caps_result(
          query,
          !gst_caps_is_empty(caps) && !gst_caps_is_any(caps) &&
              gst_structure_has_name(gst_caps_get_structure(caps, 0), "application/x-chmm-visual"));
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static gboolean gst_pca_mouth_src_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstPcaMouth* self = GST_PCA_MOUTH(parent);

  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_CAPS:
      return gst_pca_mouth_answer_caps(query, gst_pca_mouth_src_caps(self));
    case GST_QUERY_LATENCY: {
      gboolean live;
      GstClockTime min, max;

      if (!gst_pad_peer_query(self->sinkpad, query)) return FALSE;
      gst_query_parse_latency(query, &live, &min, &max);
      // Smoothing holds a frame until the next one has come: one video frame.
      int frames = self->state->delay_frames;
      if (frames < 0) frames = gst_pca_mouth_get_settings(self).smooth ? 1 : 0;
      const GstClockTime ours = static_cast<GstClockTime>(frames) * kVideoFrame;
      GST_DEBUG_OBJECT(self, "adding %" GST_TIME_FORMAT " of latency", GST_TIME_ARGS(ours));
      gst_query_set_latency(query, live, min + ours,
                            GST_CLOCK_TIME_IS_VALID(max) ? max + ours : max);
      return TRUE;
    }
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static GstStateChangeReturn gst_pca_mouth_change_state(GstElement* element,
                                                       GstStateChange transition) {
  GstPcaMouth* self = GST_PCA_MOUTH(element);

  switch (transition) {
    case GST_STATE_CHANGE_NULL_TO_READY:
      if (!gst_pca_mouth_load_bundle(self, gst_pca_mouth_get_settings(self).bundle)) {
        return GST_STATE_CHANGE_FAILURE;
      }
      break;
    case GST_STATE_CHANGE_READY_TO_PAUSED:
      if (!gst_pca_mouth_start(self)) return GST_STATE_CHANGE_FAILURE;
      break;
    default:
      break;
  }

  GstStateChangeReturn ret = GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
  if (ret == GST_STATE_CHANGE_FAILURE) return ret;

  switch (transition) {
    case GST_STATE_CHANGE_PAUSED_TO_READY:
      gst_pca_mouth_stop(self);
      break;
    case GST_STATE_CHANGE_READY_TO_NULL:
      self->state->model.reset();
      self->state->bundle_path.clear();
      break;
    default:
      break;
  }
  return ret;
}
