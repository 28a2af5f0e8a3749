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
 * SECTION:element-poissonblend
 * @title: poissonblend
 * @short_description: seamless cloning of the synthesized mouth into the background face video
 *
 * poissonblend is the last step of the paper's facial animation unit (Xie & Liu 2007, Sec. 6):
 * the synthesized mouth (pcamouth's output on the `mouth` pad) is pasted into the background
 * face video (the `background` pad) by Poisson image editing (chmm::PoissonSolver, exact
 * seamless cloning). An RGB mouth is cloned inside an ellipse inscribed in the mouth frame and
 * shrunk by #GstPoissonBlend:margin pixels so that the seam lies on skin; an RGBA one inside its
 * alpha channel (alpha >= 128), margin unused. By default (#GstPoissonBlend:solve-in `patch`) the
 * equation is solved in the mouth frame's own pixels, the background warped into them and the blend
 * warped back, so that one solver serves a moving face; `frame` solves on the frame's pixels,
 * exact, with a solver for each warped mask.
 *
 * The output has the background's caps and timestamps: one output frame a background frame,
 * blended with the mouth frame whose running time is the latest not after the background's
 * (held between mouth frames). Before the first mouth frame the background passes unchanged.
 *
 * With #GstPoissonBlend:placement `auto` the crop goes back where mouthtrack cut it: the
 * similarity transform of the background buffer's `mouth` #GstVideoRegionOfInterestMeta
 * (`chmm/mouth`: centre, angle, scale), the one chmm::ExtractMouthCrop uses. A buffer without
 * the meta, or with found=false, reuses the last placement (none yet: pass through). The crop is
 * the whole mouth frame, or the rectangle of the mouth frame's own `mouth` ROI meta (a lower-face
 * patch with the mouth inside it). When the meta has a `face-outline` (mouthtrack's background face
 * below the nose), the mask is clipped to that face, moved in by #GstPoissonBlend:face-inset at the
 * sides and the top and out by #GstPoissonBlend:chin-margin below the chin, so that the seam lies
 * on the background's face (#GstPoissonBlend:clip-to-face). With `fixed` the whole mouth frame, scaled by
 * #GstPoissonBlend:scale, goes at (#GstPoissonBlend:x, #GstPoissonBlend:y), unrotated.
 *
 * With #GstPoissonBlend:end-with `background` (the default) the output ends with the background;
 * a mouth stream that ends first has its last frame held. With `mouth` it lasts as long as the
 * mouth stream: background frames from the mouth's end on are dropped, and a background that
 * ends first is extended as #GstPoissonBlend:background-loop says (its last frame repeated,
 * looped, or played back and forth), with timestamps running on at its frame rate.
 *
 * The file is read twice (a demuxer for each chain): with one decodebin3 for both, the pipeline
 * stalled in preroll (docs/elements/poissonblend.md).
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 filesrc location=bbaf2n.mkv ! matroskademux name=a a.audio_0 ! queue ! decodebin ! audioconvert ! audioresample ! mfccextract ! chmmconvert bundle=grid-s1.bundle ! pcamouth bundle=grid-s1.bundle ! queue ! pb.mouth filesrc location=bbaf2n.mkv ! matroskademux name=v v.video_0 ! queue ! decodebin ! videoconvert ! video/x-raw,format=RGB ! mouthtrack ! pb.background poissonblend name=pb ! videoconvert ! x264enc ! mp4mux ! filesink location=blend.mp4
 * ]| Replaces the speaker's mouth in bbaf2n.mkv by the one animated from its sound track.
 */
// clang-format on

#include "gstpoissonblend.h"

#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>

#include <chmm/jaw.h>
#include <chmm/mouth_tracker.h>
#include <chmm/poisson.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <memory>
#include <optional>
#include <string>
#include <vector>

GST_DEBUG_CATEGORY_STATIC(gst_poisson_blend_debug);
#define GST_CAT_DEFAULT gst_poisson_blend_debug

typedef enum {
  GST_POISSON_BLEND_PLACEMENT_AUTO,
  GST_POISSON_BLEND_PLACEMENT_FIXED,
} GstPoissonBlendPlacement;

typedef enum {
  GST_POISSON_BLEND_SOLVE_IN_PATCH,
  GST_POISSON_BLEND_SOLVE_IN_FRAME,
} GstPoissonBlendSolveIn;

typedef enum {
  GST_POISSON_BLEND_END_WITH_BACKGROUND,
  GST_POISSON_BLEND_END_WITH_MOUTH,
} GstPoissonBlendEndWith;

typedef enum {
  GST_POISSON_BLEND_LOOP_NONE,
  GST_POISSON_BLEND_LOOP_LOOP,
  GST_POISSON_BLEND_LOOP_PING_PONG,
} GstPoissonBlendLoop;

#define DEFAULT_PLACEMENT GST_POISSON_BLEND_PLACEMENT_AUTO
#define DEFAULT_X 0
#define DEFAULT_Y 0
#define DEFAULT_SCALE 1.0
#define DEFAULT_MARGIN 2
#define DEFAULT_SOLVE_IN GST_POISSON_BLEND_SOLVE_IN_PATCH
#define DEFAULT_END_WITH GST_POISSON_BLEND_END_WITH_BACKGROUND
#define DEFAULT_BACKGROUND_LOOP GST_POISSON_BLEND_LOOP_NONE
#define DEFAULT_LOOP_MAX_BYTES (G_GUINT64_CONSTANT(256) << 20)
#define DEFAULT_CLIP_TO_FACE TRUE
#define DEFAULT_FACE_INSET 0.06
#define DEFAULT_CHIN_MARGIN 0.4

// Solvers kept for the masks seen last (solve-in=patch with a face that clips the mask: a few
// masks recur as the face moves).
constexpr size_t kSolverCacheSize = 8;
// The face outline in mouth-frame pixels is rounded to whole pixels, and a vertex moves to its new
// rounding only when it is more than this far from where it was (pixels): landmark jitter of a
// pixel does not change the mask, so does not build a solver (on GRID onto GRID, 27 solvers in 74
// frames where plain rounding built 36).
constexpr double kOutlineHysteresis = 1.0;

enum {
  PROP_0,
  PROP_PLACEMENT,
  PROP_X,
  PROP_Y,
  PROP_SCALE,
  PROP_MARGIN,
  PROP_END_WITH,
  PROP_BACKGROUND_LOOP,
  PROP_LOOP_MAX_BYTES,
  PROP_SOLVE_IN,
  PROP_SOLVER_BUILDS,
  PROP_CLIP_TO_FACE,
  PROP_FACE_INSET,
  PROP_CHIN_MARGIN,
};

#define GST_TYPE_POISSON_BLEND_PLACEMENT (gst_poisson_blend_placement_get_type())
static GType gst_poisson_blend_placement_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_POISSON_BLEND_PLACEMENT_AUTO, "From the background's mouth ROI meta (mouthtrack)",
       "auto"},
      {GST_POISSON_BLEND_PLACEMENT_FIXED, "At x, y, scaled by scale, unrotated", "fixed"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstPoissonBlendPlacement", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

#define GST_TYPE_POISSON_BLEND_SOLVE_IN (gst_poisson_blend_solve_in_get_type())
static GType gst_poisson_blend_solve_in_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_POISSON_BLEND_SOLVE_IN_PATCH,
       "In the mouth frame's pixels: one solver for a mask, the blend warped into the frame",
       "patch"},
      {GST_POISSON_BLEND_SOLVE_IN_FRAME,
       "In the frame's pixels: exact, one solver for each warped mask", "frame"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstPoissonBlendSolveIn", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

#define GST_TYPE_POISSON_BLEND_END_WITH (gst_poisson_blend_end_with_get_type())
static GType gst_poisson_blend_end_with_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_POISSON_BLEND_END_WITH_BACKGROUND, "When the background ends", "background"},
      {GST_POISSON_BLEND_END_WITH_MOUTH, "When the mouth ends (the background extended or cut)",
       "mouth"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstPoissonBlendEndWith", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

#define GST_TYPE_POISSON_BLEND_LOOP (gst_poisson_blend_loop_get_type())
static GType gst_poisson_blend_loop_get_type(void) {
  static GType type = 0;
  static const GEnumValue values[] = {
      {GST_POISSON_BLEND_LOOP_NONE, "Repeat the last background frame", "none"},
      {GST_POISSON_BLEND_LOOP_LOOP, "Replay the background from its first frame", "loop"},
      {GST_POISSON_BLEND_LOOP_PING_PONG, "Play the background backwards, then forwards again",
       "ping-pong"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstPoissonBlendLoop", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

static GstStaticPadTemplate background_template = GST_STATIC_PAD_TEMPLATE(
    "background", GST_PAD_SINK, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("video/x-raw, format = (string) RGB, width = (int) [ 1, MAX ], "
                    "height = (int) [ 1, MAX ], framerate = (fraction) [ 0/1, MAX ]"));

static GstStaticPadTemplate mouth_template = GST_STATIC_PAD_TEMPLATE(
    "mouth", GST_PAD_SINK, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("video/x-raw, format = (string) { RGB, RGBA }, width = (int) [ 1, MAX ], "
                    "height = (int) [ 1, MAX ], framerate = (fraction) 25/1"));

static GstStaticPadTemplate src_template = GST_STATIC_PAD_TEMPLATE(
    "src", GST_PAD_SRC, GST_PAD_ALWAYS,
    GST_STATIC_CAPS("video/x-raw, format = (string) RGB, width = (int) [ 1, MAX ], "
                    "height = (int) [ 1, MAX ], framerate = (fraction) [ 0/1, MAX ]"));

struct GstPoissonBlendSettings {
  GstPoissonBlendPlacement placement = DEFAULT_PLACEMENT;
  int x = DEFAULT_X;
  int y = DEFAULT_Y;
  double scale = DEFAULT_SCALE;
  int margin = DEFAULT_MARGIN;
  GstPoissonBlendSolveIn solve_in = DEFAULT_SOLVE_IN;
  GstPoissonBlendEndWith end_with = DEFAULT_END_WITH;
  GstPoissonBlendLoop background_loop = DEFAULT_BACKGROUND_LOOP;
  guint64 loop_max_bytes = DEFAULT_LOOP_MAX_BYTES;
  bool clip_to_face = DEFAULT_CLIP_TO_FACE;
  double face_inset = DEFAULT_FACE_INSET;
  double chin_margin = DEFAULT_CHIN_MARGIN;
};

// Where the crop goes: mouth-frame pixel (u, v) -> frame point m * (u, v, 1); and the background
// face below the nose (the meta's face-outline, frame pixels; empty without one) at `scale` frame
// pixels per face unit.
struct GstPoissonBlendPlace {
  cv::Matx23d m;
  std::vector<cv::Point2d> outline;
  double scale = 0.0;
};

// A solver and the mask it was built for (w x h bytes), with the mask's hash.
struct GstPoissonBlendSolverEntry {
  int w = 0, h = 0;
  uint64_t hash = 0;
  std::vector<uint8_t> mask;
  std::unique_ptr<chmm::PoissonSolver> solver;
};

// Everything C++ the element owns, behind the one pointer made in init and deleted in finalize.
struct GstPoissonBlendState {
  // Property values; GST_OBJECT_LOCK guards them.
  GstPoissonBlendSettings props;

  // Streaming state: the aggregator's source pad thread's (caps from the sink pads' threads, under
  // GST_OBJECT_LOCK).
  GstVideoInfo bg_info;
  GstVideoInfo mouth_info;
  bool have_bg_info = false;
  bool have_mouth_info = false;
  GstBuffer* mouth = nullptr;  // the held mouth frame
  std::optional<GstPoissonBlendPlace> last_place;
  // The solvers of the last kSolverCacheSize distinct masks, the latest used first. Solving in
  // the frame a mask is the one warped into the frame box; in the patch, the mouth frame's own
  // (clipped by the face, if any).
  std::vector<GstPoissonBlendSolverEntry> solvers;
  // The face outline in mouth-frame pixels as last rounded (kOutlineHysteresis).
  std::vector<cv::Point2d> outline_q;
  // Solvers built since READY->PAUSED (read by the solver-builds property, from any thread).
  std::atomic<guint64> solver_builds{0};
  std::vector<uint8_t> patch, mask, crop_mask;
  cv::Mat mouth_rgb;  // an RGBA mouth's colour channels
  // Solving in the patch: the mask with a pixel of border, the background under the patch, the
  // warped-back blend and where it is written (float and bytes, reused from frame to frame).
  cv::Mat canvas_mask, bg_roi, canvas, box, box_mask;
  std::vector<chmm::Plane> dst_planes, src_planes;

  // How the output ends: end-with, background-loop and loop-max-bytes as they were at
  // READY->PAUSED (the frames kept depend on them from the first one on).
  GstPoissonBlendEndWith end_with = DEFAULT_END_WITH;
  GstPoissonBlendLoop background_loop = DEFAULT_BACKGROUND_LOOP;
  guint64 loop_max_bytes = DEFAULT_LOOP_MAX_BYTES;
  // Running time of the end of the latest mouth frame taken (PTS + duration).
  GstClockTime mouth_end = GST_CLOCK_TIME_NONE;
  // With end-with=mouth: the last background frame as it came, its PTS and duration, and the
  // frames made after the background's end from it or from `stored`.
  GstBuffer* last_bg = nullptr;
  GstClockTime last_bg_pts = GST_CLOCK_TIME_NONE;
  GstClockTime last_bg_duration = GST_CLOCK_TIME_NONE;
  guint64 tail_frames = 0;
  // With a background-loop too: the background's frames from the first on, as they came, up to
  // loop_max_bytes; `truncated` once one did not fit (the later ones are not kept).
  std::vector<GstBuffer*> stored;
  guint64 stored_bytes = 0;
  bool truncated = false;

  void ClearTail() {
    for (GstBuffer* b : stored) gst_buffer_unref(b);
    stored.clear();
    stored_bytes = 0;
    truncated = false;
    gst_clear_buffer(&last_bg);
    last_bg_pts = last_bg_duration = GST_CLOCK_TIME_NONE;
    tail_frames = 0;
    mouth_end = GST_CLOCK_TIME_NONE;
  }

  void Reset() {
    gst_clear_buffer(&mouth);
    last_place.reset();
    solvers.clear();
    outline_q.clear();
    have_bg_info = have_mouth_info = false;
    ClearTail();
  }
};

struct _GstPoissonBlend {
  GstAggregator parent;

  GstAggregatorPad* background;
  GstAggregatorPad* mouthpad;

  GstPoissonBlendState* state;
};

#define gst_poisson_blend_parent_class parent_class
G_DEFINE_TYPE(GstPoissonBlend, gst_poisson_blend, GST_TYPE_AGGREGATOR);
GST_ELEMENT_REGISTER_DEFINE(poissonblend, "poissonblend", GST_RANK_NONE, GST_TYPE_POISSON_BLEND);

static void gst_poisson_blend_finalize(GObject* object);
static void gst_poisson_blend_set_property(GObject* object, guint prop_id, const GValue* value,
                                           GParamSpec* pspec);
static void gst_poisson_blend_get_property(GObject* object, guint prop_id, GValue* value,
                                           GParamSpec* pspec);
static GstFlowReturn gst_poisson_blend_aggregate(GstAggregator* agg, gboolean timeout);
static gboolean gst_poisson_blend_sink_event(GstAggregator* agg, GstAggregatorPad* pad,
                                             GstEvent* event);
static GstFlowReturn gst_poisson_blend_update_src_caps(GstAggregator* agg, GstCaps* caps,
                                                       GstCaps** ret);
static gboolean gst_poisson_blend_start(GstAggregator* agg);
static gboolean gst_poisson_blend_stop(GstAggregator* agg);
static GstFlowReturn gst_poisson_blend_flush(GstAggregator* agg);

static void gst_poisson_blend_class_init(GstPoissonBlendClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstAggregatorClass* agg_class = GST_AGGREGATOR_CLASS(klass);
  const GParamFlags flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                     GST_PARAM_MUTABLE_PLAYING);
  const GParamFlags ready_flags = static_cast<GParamFlags>(
      G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_READY);

  GST_DEBUG_CATEGORY_INIT(gst_poisson_blend_debug, "poissonblend", 0, "Poisson mouth blending");

  gobject_class->set_property = gst_poisson_blend_set_property;
  gobject_class->get_property = gst_poisson_blend_get_property;
  gobject_class->finalize = gst_poisson_blend_finalize;

  /**
   * GstPoissonBlend:placement:
   *
   * Where the mouth goes: `auto` from the background's `mouth` ROI meta (mouthtrack's pose,
   * the crop mapped back with rotation and scale), `fixed` at #GstPoissonBlend:x,
   * #GstPoissonBlend:y scaled by #GstPoissonBlend:scale.
   */
  g_object_class_install_property(
      gobject_class, PROP_PLACEMENT,
      g_param_spec_enum("placement", "Placement", "Where the mouth goes",
                        GST_TYPE_POISSON_BLEND_PLACEMENT, DEFAULT_PLACEMENT, flags));
  /**
   * GstPoissonBlend:x:
   *
   * With fixed placement, the background column of the scaled crop's left edge.
   */
  g_object_class_install_property(
      gobject_class, PROP_X,
      g_param_spec_int("x", "X", "Fixed placement: left edge of the mouth in the background",
                       G_MININT, G_MAXINT, DEFAULT_X, flags));
  /**
   * GstPoissonBlend:y:
   *
   * With fixed placement, the background row of the scaled crop's top edge.
   */
  g_object_class_install_property(
      gobject_class, PROP_Y,
      g_param_spec_int("y", "Y", "Fixed placement: top edge of the mouth in the background",
                       G_MININT, G_MAXINT, DEFAULT_Y, flags));
  /**
   * GstPoissonBlend:scale:
   *
   * With fixed placement, background pixels per mouth pixel.
   */
  g_object_class_install_property(
      gobject_class, PROP_SCALE,
      g_param_spec_double("scale", "Scale", "Fixed placement: background pixels per mouth pixel",
                          0.01, 100.0, DEFAULT_SCALE, flags));
  /**
   * GstPoissonBlend:margin:
   *
   * Mouth pixels between the crop's edge and the blending ellipse, so that the seam lies on skin
   * rather than on the crop's border. Not used for an RGBA mouth, whose alpha is the mask.
   */
  g_object_class_install_property(
      gobject_class, PROP_MARGIN,
      g_param_spec_int("margin", "Margin",
                       "Mouth pixels between the crop's edge and the blending ellipse (RGB mouth)",
                       0, 1000, DEFAULT_MARGIN, flags));
  /**
   * GstPoissonBlend:solve-in:
   *
   * Where the Poisson equation is solved. `patch`: in the mouth frame's pixels, the background
   * under it warped there (bilinear), the blend warped back (bilinear) and written where the
   * warped mask is at least one half; one solver serves every placement, but the seam's
   * background values are resampled twice. `frame`: the mouth and its mask warped into the frame
   * and solved there, exact, but a moving placement changes the warped mask and builds a solver
   * for nearly every frame (set-up grows as the cube of the boundary's length). Outside the mask
   * the background stays bit for bit either way.
   */
  g_object_class_install_property(
      gobject_class, PROP_SOLVE_IN,
      g_param_spec_enum("solve-in", "Solve in",
                        "Solve in the mouth frame's pixels (one solver) or the frame's (exact)",
                        GST_TYPE_POISSON_BLEND_SOLVE_IN, DEFAULT_SOLVE_IN, flags));
  /**
   * GstPoissonBlend:solver-builds:
   *
   * How many Poisson solvers (capacitance matrix set-ups) the element has built since it last
   * went READY->PAUSED: one for each distinct mask.
   */
  g_object_class_install_property(
      gobject_class, PROP_SOLVER_BUILDS,
      g_param_spec_uint64("solver-builds", "Solver builds",
                          "Poisson solvers built since READY->PAUSED (one a distinct mask)", 0,
                          G_MAXUINT64, 0,
                          static_cast<GParamFlags>(G_PARAM_READABLE | G_PARAM_STATIC_STRINGS)));
  /**
   * GstPoissonBlend:clip-to-face:
   *
   * With auto placement, when the background's `chmm/mouth` structure has a `face-outline`
   * (mouthtrack's: the background face below the nose), clone only inside that face: the mask is
   * intersected with the outline moved in by #GstPoissonBlend:face-inset at the sides and the
   * top and out by #GstPoissonBlend:chin-margin below the chin, so that the seam lies on the
   * background's face, not on what is beside it. Without the field nothing is clipped.
   */
  g_object_class_install_property(
      gobject_class, PROP_CLIP_TO_FACE,
      g_param_spec_boolean("clip-to-face", "Clip to face",
                           "Clone only inside the background's face outline (auto placement, "
                           "when the meta has face-outline)",
                           DEFAULT_CLIP_TO_FACE, flags));
  /**
   * GstPoissonBlend:face-inset:
   *
   * With #GstPoissonBlend:clip-to-face, face units (the meta's `scale` is frame pixels per face
   * unit) by which the face outline is moved in at the sides and the top: the seam stays on skin.
   */
  g_object_class_install_property(
      gobject_class, PROP_FACE_INSET,
      g_param_spec_double("face-inset", "Face inset",
                          "Face units the face outline is moved in at the sides and the top", 0.0,
                          1.0, DEFAULT_FACE_INSET, flags));
  /**
   * GstPoissonBlend:chin-margin:
   *
   * With #GstPoissonBlend:clip-to-face, face units by which the face outline is moved out below
   * the chin, so that a jaw lower than the background's still fits.
   */
  g_object_class_install_property(
      gobject_class, PROP_CHIN_MARGIN,
      g_param_spec_double("chin-margin", "Chin margin",
                          "Face units the face outline is moved out below the chin", 0.0, 2.0,
                          DEFAULT_CHIN_MARGIN, flags));
  /**
   * GstPoissonBlend:end-with:
   *
   * Which input's end ends the output: `background` (the mouth's last frame is held until the
   * background ends), or `mouth` (the output lasts until the end of the last mouth frame: later
   * background frames are dropped, a background that ends first is extended as
   * #GstPoissonBlend:background-loop says). Read at READY->PAUSED.
   */
  g_object_class_install_property(
      gobject_class, PROP_END_WITH,
      g_param_spec_enum("end-with", "End with", "Which input's end ends the output",
                        GST_TYPE_POISSON_BLEND_END_WITH, DEFAULT_END_WITH, ready_flags));
  /**
   * GstPoissonBlend:background-loop:
   *
   * With end-with=mouth, what follows a background that ends before the mouth: `none` repeats its
   * last frame, `loop` replays it from its first frame, `ping-pong` plays it backwards, then
   * forwards again, and so on. Unused with end-with=background. Read at READY->PAUSED.
   */
  g_object_class_install_property(
      gobject_class, PROP_BACKGROUND_LOOP,
      g_param_spec_enum("background-loop", "Background loop",
                        "How a background shorter than the mouth is extended (end-with=mouth)",
                        GST_TYPE_POISSON_BLEND_LOOP, DEFAULT_BACKGROUND_LOOP, ready_flags));
  /**
   * GstPoissonBlend:loop-max-bytes:
   *
   * With a background-loop, the most bytes of background frames kept for replaying. Frames past
   * it are not kept (a warning says so, once): the loop then replays the kept first part only.
   * Read at READY->PAUSED.
   */
  g_object_class_install_property(
      gobject_class, PROP_LOOP_MAX_BYTES,
      g_param_spec_uint64("loop-max-bytes", "Loop max bytes",
                          "Most bytes of background frames kept for a background-loop", 0,
                          G_MAXUINT64, DEFAULT_LOOP_MAX_BYTES, ready_flags));

  gst_element_class_add_static_pad_template_with_gtype(element_class, &background_template,
                                                       GST_TYPE_AGGREGATOR_PAD);
  gst_element_class_add_static_pad_template_with_gtype(element_class, &mouth_template,
                                                       GST_TYPE_AGGREGATOR_PAD);
  gst_element_class_add_static_pad_template_with_gtype(element_class, &src_template,
                                                       GST_TYPE_AGGREGATOR_PAD);
  gst_element_class_set_static_metadata(
      element_class, "Poisson mouth blending", "Filter/Editor/Video/Compositor",
      "Blends the synthesized mouth into the background face video by Poisson image editing "
      "(Xie & Liu 2007)",
      "The chmm authors");

  agg_class->aggregate = GST_DEBUG_FUNCPTR(gst_poisson_blend_aggregate);
  agg_class->sink_event = GST_DEBUG_FUNCPTR(gst_poisson_blend_sink_event);
  agg_class->update_src_caps = GST_DEBUG_FUNCPTR(gst_poisson_blend_update_src_caps);
  agg_class->start = GST_DEBUG_FUNCPTR(gst_poisson_blend_start);
  agg_class->stop = GST_DEBUG_FUNCPTR(gst_poisson_blend_stop);
  agg_class->flush = GST_DEBUG_FUNCPTR(gst_poisson_blend_flush);

  gst_type_mark_as_plugin_api(GST_TYPE_POISSON_BLEND_PLACEMENT, static_cast<GstPluginAPIFlags>(0));
  gst_type_mark_as_plugin_api(GST_TYPE_POISSON_BLEND_SOLVE_IN, static_cast<GstPluginAPIFlags>(0));
  gst_type_mark_as_plugin_api(GST_TYPE_POISSON_BLEND_END_WITH, static_cast<GstPluginAPIFlags>(0));
  gst_type_mark_as_plugin_api(GST_TYPE_POISSON_BLEND_LOOP, static_cast<GstPluginAPIFlags>(0));
}

static GstAggregatorPad* gst_poisson_blend_add_pad(GstPoissonBlend* self,
                                                   GstStaticPadTemplate* templ) {
  GstPadTemplate* pad_templ =
      gst_element_class_get_pad_template(GST_ELEMENT_GET_CLASS(self), templ->name_template);
  GstAggregatorPad* pad =
      GST_AGGREGATOR_PAD(g_object_new(GST_TYPE_AGGREGATOR_PAD, "name", templ->name_template,
                                      "direction", GST_PAD_SINK, "template", pad_templ, nullptr));
  gst_element_add_pad(GST_ELEMENT(self), GST_PAD(pad));
  return pad;
}

static void gst_poisson_blend_init(GstPoissonBlend* self) {
  self->state = new GstPoissonBlendState();
  self->background = gst_poisson_blend_add_pad(self, &background_template);
  self->mouthpad = gst_poisson_blend_add_pad(self, &mouth_template);
}

static void gst_poisson_blend_finalize(GObject* object) {
  GstPoissonBlend* self = GST_POISSON_BLEND(object);

  if (self->state) self->state->Reset();
  delete self->state;
  self->state = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_poisson_blend_set_property(GObject* object, guint prop_id, const GValue* value,
                                           GParamSpec* pspec) {
  GstPoissonBlend* self = GST_POISSON_BLEND(object);
  GstPoissonBlendSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  if ((prop_id == PROP_END_WITH || prop_id == PROP_BACKGROUND_LOOP ||
       prop_id == PROP_LOOP_MAX_BYTES) &&
      GST_STATE(self) > GST_STATE_READY) {
    GST_WARNING_OBJECT(self, "%s changed in %s: it takes effect at the next READY->PAUSED",
                       pspec->name, gst_element_state_get_name(GST_STATE(self)));
  }
  switch (prop_id) {
    case PROP_PLACEMENT:
      p.placement = static_cast<GstPoissonBlendPlacement>(g_value_get_enum(value));
      break;
    case PROP_X:
      p.x = g_value_get_int(value);
      break;
    case PROP_Y:
      p.y = g_value_get_int(value);
      break;
    case PROP_SCALE:
      p.scale = g_value_get_double(value);
      break;
    case PROP_MARGIN:
      p.margin = g_value_get_int(value);
      break;
    case PROP_SOLVE_IN:
      p.solve_in = static_cast<GstPoissonBlendSolveIn>(g_value_get_enum(value));
      break;
    case PROP_END_WITH:
      p.end_with = static_cast<GstPoissonBlendEndWith>(g_value_get_enum(value));
      break;
    case PROP_BACKGROUND_LOOP:
      p.background_loop = static_cast<GstPoissonBlendLoop>(g_value_get_enum(value));
      break;
    case PROP_LOOP_MAX_BYTES:
      p.loop_max_bytes = g_value_get_uint64(value);
      break;
    case PROP_CLIP_TO_FACE:
      p.clip_to_face = g_value_get_boolean(value);
      break;
    case PROP_FACE_INSET:
      p.face_inset = g_value_get_double(value);
      break;
    case PROP_CHIN_MARGIN:
      p.chin_margin = g_value_get_double(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_poisson_blend_get_property(GObject* object, guint prop_id, GValue* value,
                                           GParamSpec* pspec) {
  GstPoissonBlend* self = GST_POISSON_BLEND(object);
  const GstPoissonBlendSettings& p = self->state->props;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_PLACEMENT:
      g_value_set_enum(value, p.placement);
      break;
    case PROP_X:
      g_value_set_int(value, p.x);
      break;
    case PROP_Y:
      g_value_set_int(value, p.y);
      break;
    case PROP_SCALE:
      g_value_set_double(value, p.scale);
      break;
    case PROP_MARGIN:
      g_value_set_int(value, p.margin);
      break;
    case PROP_SOLVE_IN:
      g_value_set_enum(value, p.solve_in);
      break;
    case PROP_SOLVER_BUILDS:
      g_value_set_uint64(value, self->state->solver_builds.load());
      break;
    case PROP_END_WITH:
      g_value_set_enum(value, p.end_with);
      break;
    case PROP_BACKGROUND_LOOP:
      g_value_set_enum(value, p.background_loop);
      break;
    case PROP_LOOP_MAX_BYTES:
      g_value_set_uint64(value, p.loop_max_bytes);
      break;
    case PROP_CLIP_TO_FACE:
      g_value_set_boolean(value, p.clip_to_face);
      break;
    case PROP_FACE_INSET:
      g_value_set_double(value, p.face_inset);
      break;
    case PROP_CHIN_MARGIN:
      g_value_set_double(value, p.chin_margin);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static GstPoissonBlendSettings gst_poisson_blend_get_settings(GstPoissonBlend* self) {
  GST_OBJECT_LOCK(self);
  GstPoissonBlendSettings s = self->state->props;
  GST_OBJECT_UNLOCK(self);
  return s;
}

static gboolean gst_poisson_blend_start(GstAggregator* agg) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  GstPoissonBlendState* st = self->state;
  GST_OBJECT_LOCK(self);
  st->Reset();
  st->solver_builds = 0;
  st->end_with = st->props.end_with;
  st->background_loop = st->props.background_loop;
  st->loop_max_bytes = st->props.loop_max_bytes;
  GST_OBJECT_UNLOCK(self);
  return TRUE;
}

static gboolean gst_poisson_blend_stop(GstAggregator* agg) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  GST_OBJECT_LOCK(self);
  self->state->Reset();
  GST_OBJECT_UNLOCK(self);
  return TRUE;
}

static GstFlowReturn gst_poisson_blend_flush(GstAggregator* agg) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  gst_clear_buffer(&self->state->mouth);
  self->state->last_place.reset();
  self->state->outline_q.clear();
  // After a seek the background starts again elsewhere: what was kept is no longer its start.
  self->state->ClearTail();
  return GST_FLOW_OK;
}

static std::string gst_poisson_blend_describe_caps(GstCaps* caps) {
  gchar* s = gst_caps_to_string(caps);
  std::string out = s ? s : "(null)";
  g_free(s);
  return out;
}

static gboolean gst_poisson_blend_sink_event(GstAggregator* agg, GstAggregatorPad* pad,
                                             GstEvent* event) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  GstPoissonBlendState* st = self->state;
  const bool is_bg = pad == self->background;

  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      GstVideoInfo info;
      gst_event_parse_caps(event, &caps);
      const bool parsed = gst_video_info_from_caps(&info, caps);
      const GstVideoFormat format =
          parsed ? GST_VIDEO_INFO_FORMAT(&info) : GST_VIDEO_FORMAT_UNKNOWN;
      if (!parsed ||
          !(format == GST_VIDEO_FORMAT_RGB || (!is_bg && format == GST_VIDEO_FORMAT_RGBA))) {
        GST_ELEMENT_ERROR(
            self, STREAM, FORMAT,
            ("poissonblend %s pad needs %s video, got %s", is_bg ? "background" : "mouth",
             is_bg ? "RGB" : "RGB or RGBA", gst_poisson_blend_describe_caps(caps).c_str()),
            (nullptr));
        gst_event_unref(event);
        return FALSE;
      }
      GST_OBJECT_LOCK(self);
      if (is_bg) {
        st->bg_info = info;
        st->have_bg_info = true;
      } else {
        st->mouth_info = info;
        st->have_mouth_info = true;
      }
      GST_OBJECT_UNLOCK(self);
      if (is_bg) gst_aggregator_set_src_caps(agg, caps);
      gst_event_unref(event);
      return TRUE;
    }
    case GST_EVENT_SEGMENT:
      // The output's segment is the background's: its timestamps pass through. Ending with the
      // mouth, the output may run past the background's stop: it has none.
      if (is_bg) {
        const GstSegment* segment;
        gst_event_parse_segment(event, &segment);
        GstSegment out = *segment;
        if (st->end_with == GST_POISSON_BLEND_END_WITH_MOUTH) out.stop = GST_CLOCK_TIME_NONE;
        gst_aggregator_update_segment(agg, &out);
      }
      break;
    default:
      break;
  }
  return GST_AGGREGATOR_CLASS(parent_class)->sink_event(agg, pad, event);
}

static GstFlowReturn gst_poisson_blend_update_src_caps(GstAggregator* agg, GstCaps* caps,
                                                       GstCaps** ret) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  GstCaps* bg = gst_pad_get_current_caps(GST_PAD(self->background));
  if (!bg) return GST_AGGREGATOR_FLOW_NEED_DATA;
  if (!gst_caps_can_intersect(bg, caps)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION,
                      ("Downstream of poissonblend does not accept the background's caps %s",
                       gst_poisson_blend_describe_caps(bg).c_str()),
                      (nullptr));
    gst_caps_unref(bg);
    return GST_FLOW_NOT_NEGOTIATED;
  }
  *ret = bg;
  return GST_FLOW_OK;
}

// The `face-outline` field of a `chmm/mouth` structure (doubles x0, y0, x1, y1, ..., at least
// three points): the points, or none when the field is absent or not such an array.
static std::vector<cv::Point2d> gst_poisson_blend_read_outline(const GstStructure* s) {
  std::vector<cv::Point2d> out;
  const GValue* array = gst_structure_get_value(s, "face-outline");
  if (!array || !GST_VALUE_HOLDS_ARRAY(array)) return out;
  const guint n = gst_value_array_get_size(array);
  if (n < 6 || n % 2 != 0) return out;
  for (guint i = 0; i < n; i += 2) {
    const GValue* x = gst_value_array_get_value(array, i);
    const GValue* y = gst_value_array_get_value(array, i + 1);
    if (!G_VALUE_HOLDS_DOUBLE(x) || !G_VALUE_HOLDS_DOUBLE(y) ||
        !std::isfinite(g_value_get_double(x)) || !std::isfinite(g_value_get_double(y))) {
      out.clear();
      return out;
    }
    out.emplace_back(g_value_get_double(x), g_value_get_double(y));
  }
  return out;
}

// The pose in a `mouth` ROI meta's `chmm/mouth` structure, if found, and its face outline (empty
// if it has none).
static bool gst_poisson_blend_read_meta(GstBuffer* buffer, chmm::MouthObservation* obs,
                                        std::vector<cv::Point2d>* outline) {
  gpointer iter = nullptr;
  GstMeta* meta;
  const GQuark mouth = g_quark_from_static_string("mouth");
  while ((meta = gst_buffer_iterate_meta_filtered(buffer, &iter,
                                                  GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE))) {
    auto* roi = reinterpret_cast<GstVideoRegionOfInterestMeta*>(meta);
    if (roi->roi_type != mouth) continue;
    GstStructure* s = gst_video_region_of_interest_meta_get_param(roi, "chmm/mouth");
    gboolean found = FALSE;
    if (!s || !gst_structure_get_boolean(s, "found", &found) || !found) return false;
    if (!gst_structure_get_double(s, "centre-x", &obs->centre.x) ||
        !gst_structure_get_double(s, "centre-y", &obs->centre.y) ||
        !gst_structure_get_double(s, "angle", &obs->angle_rad) ||
        !gst_structure_get_double(s, "scale", &obs->scale) || !(obs->scale > 0.0)) {
      return false;
    }
    *outline = gst_poisson_blend_read_outline(s);
    return true;
  }
  return false;
}

// The mouth crop inside a mouth frame of w x h: the rectangle of its `mouth` ROI meta (a lower-face
// patch with the mouth in it), else the whole frame.
static cv::Rect gst_poisson_blend_mouth_rect(GstBuffer* buffer, int w, int h) {
  gpointer iter = nullptr;
  GstMeta* meta;
  const GQuark mouth = g_quark_from_static_string("mouth");
  while ((meta = gst_buffer_iterate_meta_filtered(buffer, &iter,
                                                  GST_VIDEO_REGION_OF_INTEREST_META_API_TYPE))) {
    auto* roi = reinterpret_cast<GstVideoRegionOfInterestMeta*>(meta);
    if (roi->roi_type != mouth || roi->w == 0 || roi->h == 0) continue;
    return cv::Rect(static_cast<int>(roi->x), static_cast<int>(roi->y), static_cast<int>(roi->w),
                    static_cast<int>(roi->h));
  }
  return cv::Rect(0, 0, w, h);
}

// The mouth frame -> background map for the tracked pose: the inverse of the map
// chmm::ExtractMouthCrop cuts a crop with, the crop being `rect` of the mouth frame (spanning the
// tracker's crop extent across its width).
static cv::Matx23d gst_poisson_blend_pose_map(const chmm::MouthObservation& obs,
                                              const cv::Rect& rect) {
  const chmm::CropSpec spec;
  const double k = obs.scale * spec.extent / rect.width;
  const double c = std::cos(obs.angle_rad) * k, s = std::sin(obs.angle_rad) * k;
  const double u0 = rect.x + (rect.width - 1) / 2.0, v0 = rect.y + (rect.height - 1) / 2.0;
  return cv::Matx23d(c, -s, obs.centre.x - c * u0 + s * v0,  //
                     s, c, obs.centre.y - s * u0 - c * v0);
}

// The mouth frame's mask into st->crop_mask (mouth-frame pixels: an RGBA mouth's alpha, else the
// ellipse inscribed in the frame, `margin` pixels in from its edge) and its colour, returned.
static cv::Mat gst_poisson_blend_mouth_and_mask(GstPoissonBlendState* st, GstVideoFrame* mouth,
                                                int margin) {
  const int mw = GST_VIDEO_FRAME_WIDTH(mouth), mh = GST_VIDEO_FRAME_HEIGHT(mouth);
  st->crop_mask.assign(static_cast<size_t>(mw) * mh, 0);
  const uint8_t* mouth_data = static_cast<const uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(mouth, 0));
  const int mouth_stride = GST_VIDEO_FRAME_PLANE_STRIDE(mouth, 0);
  if (GST_VIDEO_FRAME_FORMAT(mouth) == GST_VIDEO_FORMAT_RGBA) {
    for (int v = 0; v < mh; ++v) {
      const uint8_t* row = mouth_data + static_cast<size_t>(v) * mouth_stride;
      for (int u = 0; u < mw; ++u) {
        if (row[4 * u + 3] >= 128) st->crop_mask[static_cast<size_t>(v) * mw + u] = 255;
      }
    }
    const cv::Mat src4(mh, mw, CV_8UC4, const_cast<uint8_t*>(mouth_data),
                       static_cast<size_t>(mouth_stride));
    cv::cvtColor(src4, st->mouth_rgb, cv::COLOR_RGBA2RGB);
    return st->mouth_rgb;
  }
  const double a = mw / 2.0 - margin, b = mh / 2.0 - margin;
  if (a > 0.0 && b > 0.0) {
    for (int v = 0; v < mh; ++v) {
      for (int u = 0; u < mw; ++u) {
        const double dx = (u + 0.5 - mw / 2.0) / a, dy = (v + 0.5 - mh / 2.0) / b;
        if (dx * dx + dy * dy <= 1.0) st->crop_mask[static_cast<size_t>(v) * mw + u] = 255;
      }
    }
  }
  return cv::Mat(mh, mw, CV_8UC3, const_cast<uint8_t*>(mouth_data),
                 static_cast<size_t>(mouth_stride));
}

// FNV-1a over a mask's bytes and size.
static uint64_t gst_poisson_blend_mask_hash(const std::vector<uint8_t>& mask, int w, int h) {
  uint64_t hash = 14695981039346656037ull;
  auto add = [&](uint8_t b) { hash = (hash ^ b) * 1099511628211ull; };
  for (int v : {w, h}) {
    for (int i = 0; i < 4; ++i) add(static_cast<uint8_t>(static_cast<uint32_t>(v) >> (8 * i)));
  }
  for (uint8_t b : mask) add(b);
  return hash;
}

// The solver for `mask` (w x h bytes): a kept one if it was built for the same mask (hash, then
// the bytes), else a new one, which replaces the one used longest ago when kSolverCacheSize are
// kept.
static chmm::PoissonSolver& gst_poisson_blend_solver(GstPoissonBlend* self,
                                                     const std::vector<uint8_t>& mask, int w,
                                                     int h) {
  GstPoissonBlendState* st = self->state;
  const uint64_t hash = gst_poisson_blend_mask_hash(mask, w, h);
  auto& cache = st->solvers;
  for (size_t i = 0; i < cache.size(); ++i) {
    GstPoissonBlendSolverEntry& e = cache[i];
    if (e.hash != hash || e.w != w || e.h != h || e.mask != mask) continue;
    // The latest used first.
    std::rotate(cache.begin(), cache.begin() + static_cast<std::ptrdiff_t>(i),
                cache.begin() + static_cast<std::ptrdiff_t>(i) + 1);
    return *cache.front().solver;
  }
  const auto t0 = std::chrono::steady_clock::now();
  GstPoissonBlendSolverEntry e;
  e.solver = std::make_unique<chmm::PoissonSolver>(mask.data(), w, h, w);
  e.w = w;
  e.h = h;
  e.hash = hash;
  e.mask = mask;
  ++st->solver_builds;
  GST_LOG_OBJECT(
      self, "solver for a %dx%d mask, %d boundary pixels: %.2f ms", w, h, e.solver->BoundaryCount(),
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  if (cache.size() >= kSolverCacheSize) cache.pop_back();
  cache.insert(cache.begin(), std::move(e));
  return *cache.front().solver;
}

// The background face region for placement `place` under `m` (mouth-frame pixel -> frame point),
// as a polygon in mouth-frame pixels (*patch, whole pixels) and the same polygon in the frame
// (*frame): the outline moved along the rays from its centroid, in by `inset` face units at the
// sides and the top and out by `chin` face units straight down (the face's down: mouth-frame
// pixels are upright), blended by the ray's direction: chmm::ReshapeOutline, which shapes
// chmm::JawCandidates' mask too. Each vertex is rounded to whole mouth-frame pixels, and keeps its
// last rounding (st->outline_q) while within kOutlineHysteresis of it.
static void gst_poisson_blend_face_region(GstPoissonBlendState* st,
                                          const GstPoissonBlendPlace& place, const cv::Matx23d& m,
                                          double inset, double chin,
                                          std::vector<cv::Point2d>* patch,
                                          std::vector<cv::Point2d>* frame) {
  cv::Matx23d inv;
  cv::invertAffineTransform(m, inv);
  const size_t n = place.outline.size();
  std::vector<double> xy(2 * n);
  for (size_t i = 0; i < n; ++i) {
    const cv::Point2d& q = place.outline[i];
    xy[2 * i] = inv(0, 0) * q.x + inv(0, 1) * q.y + inv(0, 2);
    xy[2 * i + 1] = inv(1, 0) * q.x + inv(1, 1) * q.y + inv(1, 2);
  }
  // Mouth-frame pixels per face unit.
  const double units = place.scale / std::hypot(m(0, 0), m(1, 0));
  const std::vector<double> moved = chmm::ReshapeOutline(xy, chin * units, inset * units);
  if (st->outline_q.size() != n) st->outline_q.assign(n, cv::Point2d(1e300, 1e300));
  patch->resize(n);
  frame->resize(n);
  for (size_t i = 0; i < n; ++i) {
    cv::Point2d& q = st->outline_q[i];
    if (std::abs(moved[2 * i] - q.x) > kOutlineHysteresis) q.x = std::round(moved[2 * i]);
    if (std::abs(moved[2 * i + 1] - q.y) > kOutlineHysteresis) q.y = std::round(moved[2 * i + 1]);
    (*patch)[i] = q;
    (*frame)[i] = {m(0, 0) * q.x + m(0, 1) * q.y + m(0, 2),
                   m(1, 0) * q.x + m(1, 1) * q.y + m(1, 2)};
  }
}

// Clears the pixels of `mask` (w x h, at (x0, y0) in the polygon's coordinates) outside `poly`.
static void gst_poisson_blend_clip(uint8_t* mask, int w, int h, size_t stride, int x0, int y0,
                                   const std::vector<cv::Point2d>& poly) {
  std::vector<double> xy;
  for (const cv::Point2d& p : poly) xy.insert(xy.end(), {p.x, p.y});
  for (int y = 0; y < h; ++y) {
    uint8_t* row = mask + static_cast<size_t>(y) * stride;
    for (int x = 0; x < w; ++x) {
      if (row[x] && !chmm::InsideOutline(xy, x0 + x, y0 + y)) row[x] = 0;
    }
  }
}

// The box of frame pixels around the image of the w x h rectangle of pixels under `m` (pixel
// centres at integers), one pixel more on each side; false when it is empty or absurdly large.
static bool gst_poisson_blend_box(const cv::Matx23d& m, int w, int h, int fw, int fh,
                                  cv::Rect* box) {
  double xmin = 1e300, xmax = -1e300, ymin = 1e300, ymax = -1e300;
  for (double u : {-0.5, w - 0.5}) {
    for (double v : {-0.5, h - 0.5}) {
      const double x = m(0, 0) * u + m(0, 1) * v + m(0, 2);
      const double y = m(1, 0) * u + m(1, 1) * v + m(1, 2);
      xmin = std::min(xmin, x), xmax = std::max(xmax, x);
      ymin = std::min(ymin, y), ymax = std::max(ymax, y);
    }
  }
  if (!(xmax - xmin < 4.0 * fw + 16) || !(ymax - ymin < 4.0 * fh + 16)) return false;
  box->x = static_cast<int>(std::floor(xmin)) - 1;
  box->y = static_cast<int>(std::floor(ymin)) - 1;
  box->width = static_cast<int>(std::ceil(xmax)) + 1 - box->x + 1;
  box->height = static_cast<int>(std::ceil(ymax)) + 1 - box->y + 1;
  return box->width >= 3 && box->height >= 3;
}

// solve-in=frame: the mouth and its mask warped into a box of the frame and cloned there, exact
// (Eq. 7 on the frame's pixels), one solver for each distinct warped mask.
static bool gst_poisson_blend_blend_in_frame(GstPoissonBlend* self, GstVideoFrame* frame,
                                             const cv::Mat& src, const cv::Matx23d& m,
                                             const std::vector<cv::Point2d>& face) {
  GstPoissonBlendState* st = self->state;
  const int mw = src.cols, mh = src.rows;
  const int fw = GST_VIDEO_FRAME_WIDTH(frame), fh = GST_VIDEO_FRAME_HEIGHT(frame);
  cv::Rect box;
  if (!gst_poisson_blend_box(m, mw, mh, fw, fh, &box)) return false;
  const int px = box.x, py = box.y, pw = box.width, ph = box.height;
  cv::Matx23d mp = m;
  mp(0, 2) -= px;
  mp(1, 2) -= py;
  st->patch.assign(static_cast<size_t>(pw) * ph * 3, 0);
  st->mask.assign(static_cast<size_t>(pw) * ph, 0);
  cv::Mat patch(ph, pw, CV_8UC3, st->patch.data());
  cv::warpAffine(src, patch, mp, patch.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  const cv::Mat crop_mask(mh, mw, CV_8UC1, st->crop_mask.data());
  cv::Mat mask(ph, pw, CV_8UC1, st->mask.data());
  cv::warpAffine(crop_mask, mask, mp, mask.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT);
  if (!face.empty()) gst_poisson_blend_clip(st->mask.data(), pw, ph, pw, px, py, face);

  chmm::PoissonSolver& solver = gst_poisson_blend_solver(self, st->mask, pw, ph);
  if (solver.InsideCount() == 0) return true;
  if (!solver.Fits(fw, fh, px, py)) {
    GST_DEBUG_OBJECT(self, "mouth at (%d, %d) %dx%d does not fit in %dx%d: frame passed", px, py,
                     pw, ph, fw, fh);
    return false;
  }
  uint8_t* data = static_cast<uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(frame, 0));
  const int stride = GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0);
  solver.Clone(data, fw, fh, stride, patch.data, pw * 3, 3, px, py, data, stride);
  return true;
}

// solve-in=patch: the background under the mouth frame warped into its pixels, the mouth cloned
// into that with the mouth frame's own mask (one solver for as long as the mask stays), the blend
// warped back and written where the warped mask is at least one half. Floats between the warps,
// so that the result is rounded once.
static bool gst_poisson_blend_blend_in_patch(GstPoissonBlend* self, GstVideoFrame* frame,
                                             const cv::Mat& src, const cv::Matx23d& m,
                                             const std::vector<cv::Point2d>& face) {
  GstPoissonBlendState* st = self->state;
  const int mw = src.cols, mh = src.rows;
  const int fw = GST_VIDEO_FRAME_WIDTH(frame), fh = GST_VIDEO_FRAME_HEIGHT(frame);
  // The canvas: the mouth frame with one pixel more on each side, so that a mask reaching the
  // mouth frame's edge lies strictly inside it (the solver's boundary pixels are canvas pixels).
  // Canvas pixel (i, j) is mouth-frame pixel (i - 1, j - 1).
  const int cw = mw + 2, ch = mh + 2;
  cv::Matx23d mc = m;
  mc(0, 2) -= m(0, 0) + m(0, 1);
  mc(1, 2) -= m(1, 0) + m(1, 1);
  cv::Rect box;
  if (!gst_poisson_blend_box(mc, cw, ch, fw, fh, &box)) return false;
  cv::Matx23d mb = mc;  // canvas -> box pixels
  mb(0, 2) -= box.x;
  mb(1, 2) -= box.y;

  // Where the blend goes: the mask warped into the box (bilinear), at least one half.
  st->canvas_mask.create(ch, cw, CV_8UC1);
  st->canvas_mask.setTo(0);
  cv::Mat(mh, mw, CV_8UC1, st->crop_mask.data()).copyTo(st->canvas_mask(cv::Rect(1, 1, mw, mh)));
  cv::warpAffine(st->canvas_mask, st->box_mask, mb, box.size(), cv::INTER_LINEAR,
                 cv::BORDER_CONSTANT);
  // Only inside the face region: the bilinear mask reaches a little past the clipped one.
  if (!face.empty()) {
    gst_poisson_blend_clip(st->box_mask.data, box.width, box.height, st->box_mask.step, box.x,
                           box.y, face);
  }
  int x0 = box.width, y0 = box.height, x1 = -1, y1 = -1;
  for (int y = 0; y < box.height; ++y) {
    const uint8_t* row = st->box_mask.ptr<uint8_t>(y);
    for (int x = 0; x < box.width; ++x) {
      if (row[x] < 128) continue;
      x0 = std::min(x0, x), x1 = std::max(x1, x);
      y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  }
  if (x1 < 0) return true;  // nothing to write
  // As in the frame, the written pixels lie strictly inside it: a face at the edge passes.
  if (box.x + x0 < 1 || box.y + y0 < 1 || box.x + x1 > fw - 2 || box.y + y1 > fh - 2) {
    GST_DEBUG_OBJECT(self, "mouth in (%d, %d) .. (%d, %d) does not fit in %dx%d: frame passed",
                     box.x + x0, box.y + y0, box.x + x1, box.y + y1, fw, fh);
    return false;
  }
  chmm::PoissonSolver& solver = gst_poisson_blend_solver(self, st->crop_mask, mw, mh);
  if (solver.InsideCount() == 0) return true;

  // The background under the canvas, in floats: the box's pixels (clipped to the frame, the
  // frame's edge replicated beyond), warped with the inverse of the placement.
  uint8_t* data = static_cast<uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(frame, 0));
  const size_t stride = GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0);
  const cv::Mat image(fh, fw, CV_8UC3, data, stride);
  const cv::Rect roi = box & cv::Rect(0, 0, fw, fh);
  image(roi).convertTo(st->bg_roi, CV_32FC3);
  cv::Matx23d mr = mc;  // canvas -> roi pixels
  mr(0, 2) -= roi.x;
  mr(1, 2) -= roi.y;
  cv::warpAffine(st->bg_roi, st->canvas, mr, cv::Size(cw, ch),
                 cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);

  st->dst_planes.resize(3);
  st->src_planes.resize(3);
  for (int c = 0; c < 3; ++c) {
    if (st->dst_planes[c].width != cw || st->dst_planes[c].height != ch) {
      st->dst_planes[c] = chmm::Plane(cw, ch);
    }
    if (st->src_planes[c].width != mw || st->src_planes[c].height != mh) {
      st->src_planes[c] = chmm::Plane(mw, mh);
    }
  }
  for (int y = 0; y < ch; ++y) {
    const float* row = st->canvas.ptr<float>(y);
    for (int x = 0; x < cw; ++x) {
      for (int c = 0; c < 3; ++c) st->dst_planes[c].at(x, y) = row[3 * x + c];
    }
  }
  for (int y = 0; y < mh; ++y) {
    const uint8_t* row = src.ptr<uint8_t>(y);
    for (int x = 0; x < mw; ++x) {
      for (int c = 0; c < 3; ++c) st->src_planes[c].at(x, y) = row[3 * x + c];
    }
  }
  const std::vector<chmm::Plane> blend = solver.Clone(st->dst_planes, st->src_planes, 1, 1);
  for (int y = 0; y < ch; ++y) {
    float* row = st->canvas.ptr<float>(y);
    for (int x = 0; x < cw; ++x) {
      for (int c = 0; c < 3; ++c) row[3 * x + c] = blend[c].at(x, y);
    }
  }

  // Back into the box, and into the frame where the mask goes.
  cv::warpAffine(st->canvas, st->box, mb, box.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  for (int y = y0; y <= y1; ++y) {
    const uint8_t* mrow = st->box_mask.ptr<uint8_t>(y);
    const float* brow = st->box.ptr<float>(y);
    uint8_t* out = data + static_cast<size_t>(box.y + y) * stride + 3 * static_cast<size_t>(box.x);
    for (int x = x0; x <= x1; ++x) {
      if (mrow[x] < 128) continue;
      for (int c = 0; c < 3; ++c) out[3 * x + c] = cv::saturate_cast<uint8_t>(brow[3 * x + c]);
    }
  }
  return true;
}

// Blends the held mouth into `frame` (writable, mapped) at `m` (mouth-frame pixel -> frame point),
// solving where s.solve_in says, inside the face of `place` when it has one and s.clip_to_face.
// Returns false (frame untouched) when the warped mask does not lie strictly inside the frame.
static bool gst_poisson_blend_blend(GstPoissonBlend* self, GstVideoFrame* frame,
                                    GstVideoFrame* mouth, const cv::Matx23d& m,
                                    const GstPoissonBlendSettings& s,
                                    const GstPoissonBlendPlace* place) {
  GstPoissonBlendState* st = self->state;
  const auto t0 = std::chrono::steady_clock::now();
  const cv::Mat src = gst_poisson_blend_mouth_and_mask(st, mouth, s.margin);
  std::vector<cv::Point2d> face_patch, face_frame;
  if (s.clip_to_face && place && !place->outline.empty()) {
    gst_poisson_blend_face_region(st, *place, m, s.face_inset, s.chin_margin, &face_patch,
                                  &face_frame);
    const auto before = std::count(st->crop_mask.begin(), st->crop_mask.end(), 255);
    gst_poisson_blend_clip(st->crop_mask.data(), src.cols, src.rows, src.cols, 0, 0, face_patch);
    GST_LOG_OBJECT(
        self, "the face clips %d of the mask's %d pixels",
        static_cast<int>(before - std::count(st->crop_mask.begin(), st->crop_mask.end(), 255)),
        static_cast<int>(before));
  }
  const bool in_patch = s.solve_in == GST_POISSON_BLEND_SOLVE_IN_PATCH;
  const bool placed = in_patch ? gst_poisson_blend_blend_in_patch(self, frame, src, m, face_frame)
                               : gst_poisson_blend_blend_in_frame(self, frame, src, m, face_frame);
  GST_LOG_OBJECT(
      self, "blend in the %s: %.3f ms", in_patch ? "patch" : "frame",
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  return placed;
}

static GstClockTime gst_poisson_blend_running_time(GstAggregatorPad* pad, GstBuffer* buffer) {
  if (!GST_BUFFER_PTS_IS_VALID(buffer)) return GST_CLOCK_TIME_NONE;
  return gst_segment_to_running_time(&pad->segment, GST_FORMAT_TIME, GST_BUFFER_PTS(buffer));
}

// Takes the mouth frames due at running time `time`: the latest not after it is held. False while
// the mouth stream goes on with no later frame queued: whether one is due is not known yet.
static bool gst_poisson_blend_take_mouth(GstPoissonBlend* self, GstClockTime time) {
  GstPoissonBlendState* st = self->state;
  while (GstBuffer* next = gst_aggregator_pad_peek_buffer(self->mouthpad)) {
    const GstClockTime t = gst_poisson_blend_running_time(self->mouthpad, next);
    gst_buffer_unref(next);
    if (GST_CLOCK_TIME_IS_VALID(time) && GST_CLOCK_TIME_IS_VALID(t) && t > time) return true;
    gst_buffer_replace(&st->mouth, nullptr);
    st->mouth = gst_aggregator_pad_pop_buffer(self->mouthpad);
    if (GST_CLOCK_TIME_IS_VALID(t)) {
      GstClockTime duration = GST_BUFFER_DURATION(st->mouth);
      if (!GST_CLOCK_TIME_IS_VALID(duration)) {
        GST_OBJECT_LOCK(self);
        const int n = GST_VIDEO_INFO_FPS_N(&st->mouth_info),
                  d = GST_VIDEO_INFO_FPS_D(&st->mouth_info);
        GST_OBJECT_UNLOCK(self);
        duration = n > 0 && d > 0 ? gst_util_uint64_scale_int(GST_SECOND, d, n) : 0;
      }
      const GstClockTime end = t + duration;
      if (!GST_CLOCK_TIME_IS_VALID(st->mouth_end) || end > st->mouth_end) st->mouth_end = end;
    }
  }
  return gst_aggregator_pad_is_eos(self->mouthpad);
}

// With end-with=mouth, once the mouth stream is over: true when a frame at running time `time`
// (NONE: unknown) lies at or after the end of the last mouth frame, so that the output ends.
static bool gst_poisson_blend_past_mouth(GstPoissonBlend* self, GstClockTime time) {
  GstPoissonBlendState* st = self->state;
  if (gst_aggregator_pad_has_buffer(self->mouthpad)) return false;  // a later mouth frame waits
  if (!GST_CLOCK_TIME_IS_VALID(st->mouth_end)) return true;         // no mouth frame at all
  return GST_CLOCK_TIME_IS_VALID(time) && time >= st->mouth_end;
}

// A background frame kept beyond its output (end-with=mouth). A buffer from upstream's pool is
// copied, so that holding it does not starve the pool.
static GstBuffer* gst_poisson_blend_keepable(GstBuffer* bg) {
  return bg->pool ? gst_buffer_copy_deep(bg) : gst_buffer_ref(bg);
}

// With end-with=mouth: remembers background frame `bg` (as it came) for the output's tail.
static void gst_poisson_blend_keep(GstPoissonBlend* self, GstBuffer* bg) {
  GstPoissonBlendState* st = self->state;
  GstBuffer* kept = gst_poisson_blend_keepable(bg);
  gst_buffer_replace(&st->last_bg, kept);
  st->last_bg_pts = GST_BUFFER_PTS(bg);
  if (GST_BUFFER_DURATION_IS_VALID(bg)) st->last_bg_duration = GST_BUFFER_DURATION(bg);
  if (st->background_loop != GST_POISSON_BLEND_LOOP_NONE && !st->truncated) {
    const guint64 size = gst_buffer_get_size(bg);
    if (st->stored_bytes + size <= st->loop_max_bytes) {
      st->stored.push_back(gst_buffer_ref(kept));
      st->stored_bytes += size;
    } else {
      st->truncated = true;
      GST_ELEMENT_WARNING(
          self, RESOURCE, NO_SPACE_LEFT,
          ("poissonblend keeps only the first %u background frames for its "
           "background-loop (loop-max-bytes=%" G_GUINT64_FORMAT "): a loop replays those",
           static_cast<unsigned>(st->stored.size()), st->loop_max_bytes),
          (nullptr));
    }
  }
  gst_buffer_unref(kept);
}

// The background frame that the `k`-th frame after the background's end (k = 0, 1, ...) repeats.
static GstBuffer* gst_poisson_blend_tail_source(GstPoissonBlendState* st, guint64 k) {
  const guint64 n = st->stored.size();
  if (st->background_loop == GST_POISSON_BLEND_LOOP_NONE || n == 0) return st->last_bg;
  if (st->background_loop == GST_POISSON_BLEND_LOOP_LOOP) return st->stored[k % n];
  if (n == 1) return st->stored[0];
  // Positions q in 0, 1, ..., n-1, n-2, ..., 1, 0, 1, ... (period 2 (n - 1)). The background
  // played q = 0 .. n-1, so the tail starts at q = n (frame n-2), unless frames were not kept:
  // then it jumps back to the last kept one, q = n-1.
  const guint64 period = 2 * (n - 1);
  const guint64 r = ((st->truncated ? n - 1 : n) + k) % period;
  return st->stored[r < n ? r : period - r];
}

// Blends the held mouth into background frame `bg` (transfer full) and pushes it.
static GstFlowReturn gst_poisson_blend_output(GstPoissonBlend* self, GstBuffer* bg) {
  GstAggregator* agg = GST_AGGREGATOR(self);
  GstPoissonBlendState* st = self->state;

  GST_OBJECT_LOCK(self);
  const bool have_info = st->have_bg_info && st->have_mouth_info;
  const GstVideoInfo bg_info = st->bg_info;
  const GstVideoInfo mouth_info = st->mouth_info;
  GST_OBJECT_UNLOCK(self);
  const GstPoissonBlendSettings s = gst_poisson_blend_get_settings(self);

  // The placement for this frame.
  std::optional<cv::Matx23d> m;
  if (st->mouth && have_info) {
    const int mw = GST_VIDEO_INFO_WIDTH(&mouth_info), mh = GST_VIDEO_INFO_HEIGHT(&mouth_info);
    if (s.placement == GST_POISSON_BLEND_PLACEMENT_FIXED) {
      m = cv::Matx23d(s.scale, 0.0, s.x + 0.5 * s.scale - 0.5, 0.0, s.scale,
                      s.y + 0.5 * s.scale - 0.5);
    } else {
      chmm::MouthObservation obs;
      std::vector<cv::Point2d> outline;
      if (gst_poisson_blend_read_meta(bg, &obs, &outline)) {
        const cv::Rect rect = gst_poisson_blend_mouth_rect(st->mouth, mw, mh);
        st->last_place = GstPoissonBlendPlace{gst_poisson_blend_pose_map(obs, rect),
                                              std::move(outline), obs.scale};
      }
      if (st->last_place) m = st->last_place->m;
    }
  }

  if (m) {
    bg = gst_buffer_make_writable(bg);
    GstVideoFrame frame, mouth;
    if (!gst_video_frame_map(&frame, &bg_info, bg, GST_MAP_READWRITE)) {
      GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Could not map a background frame"), (nullptr));
      gst_buffer_unref(bg);
      return GST_FLOW_ERROR;
    }
    if (!gst_video_frame_map(&mouth, &mouth_info, st->mouth, GST_MAP_READ)) {
      gst_video_frame_unmap(&frame);
      GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Could not map a mouth frame"), (nullptr));
      gst_buffer_unref(bg);
      return GST_FLOW_ERROR;
    }
    std::string what;
    bool placed = true;
    try {
      const bool auto_place = s.placement == GST_POISSON_BLEND_PLACEMENT_AUTO;
      placed = gst_poisson_blend_blend(self, &frame, &mouth, *m, s,
                                       auto_place && st->last_place ? &*st->last_place : nullptr);
    } catch (const std::exception& e) {
      what = e.what();
    }
    gst_video_frame_unmap(&mouth);
    gst_video_frame_unmap(&frame);
    if (!what.empty()) {
      GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Poisson blending failed: %s", what.c_str()),
                        (nullptr));
      gst_buffer_unref(bg);
      return GST_FLOW_ERROR;
    }
    if (!placed && s.placement == GST_POISSON_BLEND_PLACEMENT_FIXED) {
      GST_ELEMENT_ERROR(
          self, LIBRARY, SETTINGS,
          ("The %dx%d mouth at x=%d y=%d scale=%g does not lie inside the %dx%d "
           "background",
           GST_VIDEO_INFO_WIDTH(&mouth_info), GST_VIDEO_INFO_HEIGHT(&mouth_info), s.x, s.y, s.scale,
           GST_VIDEO_INFO_WIDTH(&bg_info), GST_VIDEO_INFO_HEIGHT(&bg_info)),
          (nullptr));
      gst_buffer_unref(bg);
      return GST_FLOW_ERROR;
    }
  }

  if (GST_BUFFER_PTS_IS_VALID(bg)) {
    GST_OBJECT_LOCK(self);
    GST_AGGREGATOR_PAD(agg->srcpad)->segment.position =
        GST_BUFFER_PTS(bg) + (GST_BUFFER_DURATION_IS_VALID(bg) ? GST_BUFFER_DURATION(bg) : 0);
    GST_OBJECT_UNLOCK(self);
  }
  GST_LOG_OBJECT(self, "pushing %" GST_PTR_FORMAT, bg);
  return gst_aggregator_finish_buffer(agg, bg);
}

// With end-with=mouth after the background's EOS: the next frame of the tail, made from a kept
// background frame, as far as the mouth's queued frames allow; EOS at the mouth's end.
static GstFlowReturn gst_poisson_blend_tail(GstPoissonBlend* self) {
  GstPoissonBlendState* st = self->state;
  if (!st->last_bg) {
    // An empty mouth stream asks for no frame at all: see it end before calling this an error.
    if (!gst_poisson_blend_take_mouth(self, GST_CLOCK_TIME_NONE)) {
      return GST_AGGREGATOR_FLOW_NEED_DATA;
    }
    if (!GST_CLOCK_TIME_IS_VALID(st->mouth_end)) return GST_FLOW_EOS;
    GST_ELEMENT_ERROR(self, STREAM, FAILED,
                      ("poissonblend's background ended before its first frame: nothing to put "
                       "the mouth in (end-with=mouth)"),
                      (nullptr));
    return GST_FLOW_ERROR;
  }
  if (!GST_CLOCK_TIME_IS_VALID(st->last_bg_pts)) {
    GST_DEBUG_OBJECT(self, "the background's frames have no timestamps: it ends the output");
    return GST_FLOW_EOS;
  }

  // The tail's k-th frame (1-based) is k frame durations after the background's last frame.
  GST_OBJECT_LOCK(self);
  const int fps_n = GST_VIDEO_INFO_FPS_N(&st->bg_info), fps_d = GST_VIDEO_INFO_FPS_D(&st->bg_info);
  GST_OBJECT_UNLOCK(self);
  auto offset = [&](guint64 k) -> GstClockTime {
    if (fps_n > 0 && fps_d > 0) {
      return gst_util_uint64_scale(k, static_cast<guint64>(fps_d) * GST_SECOND,
                                   static_cast<guint64>(fps_n));
    }
    const GstClockTime d = GST_CLOCK_TIME_IS_VALID(st->last_bg_duration) && st->last_bg_duration > 0
                               ? st->last_bg_duration
                               : 40 * GST_MSECOND;  // the mouth's frame period
    return k * d;
  };
  const guint64 k = st->tail_frames + 1;
  const GstClockTime pts = st->last_bg_pts + offset(k);
  guint64 time = GST_CLOCK_TIME_NONE;
  if (gst_segment_to_running_time_full(&self->background->segment, GST_FORMAT_TIME, pts, &time) !=
      1) {
    time = GST_CLOCK_TIME_NONE;
  }
  if (!GST_CLOCK_TIME_IS_VALID(time)) {
    GST_DEBUG_OBJECT(self, "no running time for the tail's PTS %" GST_TIME_FORMAT ": output ends",
                     GST_TIME_ARGS(pts));
    return GST_FLOW_EOS;
  }
  if (!gst_poisson_blend_take_mouth(self, time)) return GST_AGGREGATOR_FLOW_NEED_DATA;
  if (gst_poisson_blend_past_mouth(self, time)) {
    GST_DEBUG_OBJECT(self,
                     "the mouth ended at %" GST_TIME_FORMAT " after %" G_GUINT64_FORMAT
                     " frames past the background's end",
                     GST_TIME_ARGS(st->mouth_end), st->tail_frames);
    st->ClearTail();
    return GST_FLOW_EOS;
  }

  GstBuffer* out = gst_buffer_copy(gst_poisson_blend_tail_source(st, st->tail_frames));
  GST_BUFFER_PTS(out) = pts;
  GST_BUFFER_DTS(out) = GST_CLOCK_TIME_NONE;
  GST_BUFFER_DURATION(out) = offset(k + 1) - offset(k);
  GST_BUFFER_OFFSET(out) = GST_BUFFER_OFFSET_NONE;
  GST_BUFFER_OFFSET_END(out) = GST_BUFFER_OFFSET_NONE;
  GST_BUFFER_FLAG_UNSET(out, GST_BUFFER_FLAG_DISCONT);
  GST_BUFFER_FLAG_UNSET(out, GST_BUFFER_FLAG_RESYNC);
  st->tail_frames = k;
  return gst_poisson_blend_output(self, out);
}

static GstFlowReturn gst_poisson_blend_aggregate(GstAggregator* agg, gboolean /*timeout*/) {
  GstPoissonBlend* self = GST_POISSON_BLEND(agg);
  GstPoissonBlendState* st = self->state;
  const bool end_with_mouth = st->end_with == GST_POISSON_BLEND_END_WITH_MOUTH;

  GstBuffer* bg = gst_aggregator_pad_peek_buffer(self->background);
  if (!bg) {
    if (!gst_aggregator_pad_is_eos(self->background)) return GST_AGGREGATOR_FLOW_NEED_DATA;
    return end_with_mouth ? gst_poisson_blend_tail(self) : GST_FLOW_EOS;
  }
  const GstClockTime bg_time = gst_poisson_blend_running_time(self->background, bg);
  gst_buffer_unref(bg);

  // Take every mouth frame not after the background's; with none queued and the mouth stream
  // still going, wait for one to know whether it is due.
  if (!gst_poisson_blend_take_mouth(self, bg_time)) return GST_AGGREGATOR_FLOW_NEED_DATA;
  if (end_with_mouth && gst_poisson_blend_past_mouth(self, bg_time)) {
    GST_DEBUG_OBJECT(self,
                     "background frame at %" GST_TIME_FORMAT
                     " is past the mouth's end %" GST_TIME_FORMAT ": output ends",
                     GST_TIME_ARGS(bg_time), GST_TIME_ARGS(st->mouth_end));
    gst_aggregator_pad_drop_buffer(self->background);
    st->ClearTail();
    return GST_FLOW_EOS;
  }
  bg = gst_aggregator_pad_pop_buffer(self->background);
  if (end_with_mouth) gst_poisson_blend_keep(self, bg);
  return gst_poisson_blend_output(self, bg);
}
