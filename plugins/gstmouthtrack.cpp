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
 * SECTION:element-mouthtrack
 * @title: mouthtrack
 * @short_description: tracks the mouth of a frontal face and tags each frame with it
 *
 * mouthtrack is the visual chain's front end: it finds the speaker's face (dlib's HOG frontal
 * face detector, every #GstMouthTrack:detect-interval frames and whenever the track is lost) and
 * its 68 landmarks (dlib's shape predictor, on every frame, in the box propagated from the last
 * one), and derives a smoothed mouth pose: centre, eye-line angle and scale (the inter-ocular
 * distance in pixels), with the mouth width and inner-lip opening of the frame. The pixels pass
 * through untouched.
 *
 * Each buffer where the mouth is known (found, or held through a short dropout) gets a
 * #GstVideoRegionOfInterestMeta of type `mouth`: the frame rectangle around the normalised mouth
 * crop (1.4 x 0.875 inter-ocular distances, rotated with the head), with a `chmm/mouth` parameter
 * structure holding `centre-x`, `centre-y`, `angle` (radians, clockwise in the image), `scale`
 * (pixels per inter-ocular distance), `width` (mouth width, pixels), `opening` (inner-lip gap over
 * mouth width), `held`, `found` and `face-outline` (the face below the nose, a closed polygon in
 * frame pixels: an array of doubles x0, y0, x1, y1, ... over jaw landmarks 2 to 14 then nostrils
 * 35 to 31; poissonblend keeps its seam inside it). A frame without a mouth gets no meta.
 *
 * With #GstMouthTrack:post-messages, every frame also posts an element message named `mouthtrack`
 * with `timestamp`, `stream-time`, `running-time` and `duration` (as level does), `found`,
 * `held`, `reason` (why the mouth was not found, empty when it was), `frames-since-detection`,
 * and, when the mouth is known, the pose fields of the meta and the rectangle (`x`, `y`, `w`,
 * `h`).
 *
 * The frames must be raw video in one of the formats of the template; grey is taken from the Y
 * plane, or computed from the R, G and B of packed formats.
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 -m filesrc location=../shared/data/grid-s1/video/bbaf2n.mkv ! decodebin3 ! videoconvert ! mouthtrack post-messages=true ! fakesink
 * ]| Tracks the mouth through a GRID sentence and prints a `mouthtrack` message per frame.
 */
// clang-format on

#include "gstmouthtrack.h"

#include <gst/video/gstvideometa.h>
#include <gst/video/video.h>

#include <chmm/mouth_tracker.h>

#include <exception>
#include <memory>
#include <string>

GST_DEBUG_CATEGORY_STATIC(gst_mouth_track_debug);
#define GST_CAT_DEFAULT gst_mouth_track_debug

// The property defaults are MouthTrackerOptions' own, so that they live in one place.
static const chmm::MouthTrackerOptions kDefaults;
#define DEFAULT_POST_MESSAGES FALSE

enum {
  PROP_0,
  PROP_DETECT_INTERVAL,
  PROP_HOLD_FRAMES,
  PROP_MODEL,
  PROP_POST_MESSAGES,
};

#define MOUTH_TRACK_CAPS                                                         \
  GST_VIDEO_CAPS_MAKE(                                                           \
      "{ RGB, BGR, RGBx, BGRx, xRGB, xBGR, RGBA, BGRA, ARGB, ABGR, I420, NV12, " \
      "GRAY8 }")

static GstStaticPadTemplate sink_template = GST_STATIC_PAD_TEMPLATE(
    "sink", GST_PAD_SINK, GST_PAD_ALWAYS, GST_STATIC_CAPS(MOUTH_TRACK_CAPS));

static GstStaticPadTemplate src_template =
    GST_STATIC_PAD_TEMPLATE("src", GST_PAD_SRC, GST_PAD_ALWAYS, GST_STATIC_CAPS(MOUTH_TRACK_CAPS));

// Everything C++ the element owns, behind the one pointer made in init and deleted in finalize.
struct GstMouthTrackState {
  // Property values; GST_OBJECT_LOCK guards them.
  chmm::MouthTrackerOptions props;
  bool post_messages = DEFAULT_POST_MESSAGES;

  // Streaming state: made in start (READY->PAUSED) from a snapshot of the properties, used by the
  // streaming thread, dropped in stop.
  std::unique_ptr<chmm::MouthTracker> tracker;
};

struct _GstMouthTrack {
  GstVideoFilter parent;

  GstMouthTrackState* state;
};

#define gst_mouth_track_parent_class parent_class
G_DEFINE_TYPE(GstMouthTrack, gst_mouth_track, GST_TYPE_VIDEO_FILTER);
GST_ELEMENT_REGISTER_DEFINE(mouthtrack, "mouthtrack", GST_RANK_NONE, GST_TYPE_MOUTH_TRACK);

static void gst_mouth_track_finalize(GObject* object);
static void gst_mouth_track_set_property(GObject* object, guint prop_id, const GValue* value,
                                         GParamSpec* pspec);
static void gst_mouth_track_get_property(GObject* object, guint prop_id, GValue* value,
                                         GParamSpec* pspec);
static gboolean gst_mouth_track_start(GstBaseTransform* trans);
static gboolean gst_mouth_track_stop(GstBaseTransform* trans);
static gboolean gst_mouth_track_sink_event(GstBaseTransform* trans, GstEvent* event);
static gboolean gst_mouth_track_set_info(GstVideoFilter* filter, GstCaps* incaps,
                                         GstVideoInfo* in_info, GstCaps* outcaps,
                                         GstVideoInfo* out_info);
static GstFlowReturn gst_mouth_track_transform_frame_ip(GstVideoFilter* filter,
                                                        GstVideoFrame* frame);

static void gst_mouth_track_class_init(GstMouthTrackClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstBaseTransformClass* trans_class = GST_BASE_TRANSFORM_CLASS(klass);
  GstVideoFilterClass* filter_class = GST_VIDEO_FILTER_CLASS(klass);
  const GParamFlags live = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                    GST_PARAM_MUTABLE_PLAYING);
  const GParamFlags ready = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS |
                                                     GST_PARAM_MUTABLE_READY);

  GST_DEBUG_CATEGORY_INIT(gst_mouth_track_debug, "mouthtrack", 0, "Mouth tracker");

  gobject_class->set_property = gst_mouth_track_set_property;
  gobject_class->get_property = gst_mouth_track_get_property;
  gobject_class->finalize = gst_mouth_track_finalize;

  /**
   * GstMouthTrack:detect-interval:
   *
   * Frames between face detections while the track holds; in between, the landmarks are found
   * in the box propagated from the previous frame. Detection also runs at once on a scene
   * change, on a landmark fit that looks wrong, and on every frame while no face is tracked.
   * 1 = detect on every frame. Takes effect at the next frame.
   */
  g_object_class_install_property(
      gobject_class, PROP_DETECT_INTERVAL,
      g_param_spec_int("detect-interval", "Detection interval",
                       "Frames between face detections while tracking (1 = every frame)", 1,
                       G_MAXINT, kDefaults.detect_interval, live));
  /**
   * GstMouthTrack:hold-frames:
   *
   * Frames through which the last good pose is still reported (meta and message with
   * `held` = TRUE, `found` = FALSE) after the face is lost; 0 = none. Takes effect at the next
   * frame.
   */
  g_object_class_install_property(
      gobject_class, PROP_HOLD_FRAMES,
      g_param_spec_int("hold-frames", "Hold frames",
                       "Frames the last pose is held after the face is lost (0 = none)", 0,
                       G_MAXINT, kDefaults.hold_frames, live));
  /**
   * GstMouthTrack:model:
   *
   * Path of dlib's 68-point landmark model (shape_predictor_68_face_landmarks.dat, from Debian's
   * libdlib-data). It is loaded at READY->PAUSED, which fails with an error naming the file if
   * it cannot be read.
   */
  g_object_class_install_property(
      gobject_class, PROP_MODEL,
      g_param_spec_string("model", "Landmark model",
                          "Path of dlib's 68-point shape predictor model",
                          chmm::kDefaultLandmarkModel, ready));
  /**
   * GstMouthTrack:post-messages:
   *
   * Post a `mouthtrack` element message for every frame.
   */
  g_object_class_install_property(
      gobject_class, PROP_POST_MESSAGES,
      g_param_spec_boolean("post-messages", "Post messages",
                           "Post a mouthtrack element message for every frame",
                           DEFAULT_POST_MESSAGES, live));

  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "Mouth tracker", "Filter/Analyzer/Video",
      "Tracks the mouth of a frontal face (dlib landmarks) and attaches its region and pose to "
      "each frame",
      "The chmm authors");

  trans_class->start = GST_DEBUG_FUNCPTR(gst_mouth_track_start);
  trans_class->stop = GST_DEBUG_FUNCPTR(gst_mouth_track_stop);
  trans_class->sink_event = GST_DEBUG_FUNCPTR(gst_mouth_track_sink_event);
  filter_class->set_info = GST_DEBUG_FUNCPTR(gst_mouth_track_set_info);
  filter_class->transform_frame_ip = GST_DEBUG_FUNCPTR(gst_mouth_track_transform_frame_ip);
}

static void gst_mouth_track_init(GstMouthTrack* self) {
  self->state = new GstMouthTrackState();
  // An analyser: the frames go out as they came. Not passthrough, because the buffer must be
  // writable for the meta (the base class makes it so, copying only a shared buffer's header).
  gst_base_transform_set_in_place(GST_BASE_TRANSFORM(self), TRUE);
}

static void gst_mouth_track_finalize(GObject* object) {
  GstMouthTrack* self = GST_MOUTH_TRACK(object);

  delete self->state;
  self->state = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_mouth_track_set_property(GObject* object, guint prop_id, const GValue* value,
                                         GParamSpec* pspec) {
  GstMouthTrack* self = GST_MOUTH_TRACK(object);
  GstMouthTrackState* st = self->state;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_DETECT_INTERVAL:
      st->props.detect_interval = g_value_get_int(value);
      break;
    case PROP_HOLD_FRAMES:
      st->props.hold_frames = g_value_get_int(value);
      break;
    case PROP_MODEL: {
      if (GST_STATE(self) > GST_STATE_READY) {
        GST_WARNING_OBJECT(self, "model changed in %s: it takes effect at the next READY->PAUSED",
                           gst_element_state_get_name(GST_STATE(self)));
      }
      const gchar* path = g_value_get_string(value);
      st->props.model_path = path ? path : chmm::kDefaultLandmarkModel;
      break;
    }
    case PROP_POST_MESSAGES:
      st->post_messages = g_value_get_boolean(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_mouth_track_get_property(GObject* object, guint prop_id, GValue* value,
                                         GParamSpec* pspec) {
  GstMouthTrack* self = GST_MOUTH_TRACK(object);
  GstMouthTrackState* st = self->state;

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_DETECT_INTERVAL:
      g_value_set_int(value, st->props.detect_interval);
      break;
    case PROP_HOLD_FRAMES:
      g_value_set_int(value, st->props.hold_frames);
      break;
    case PROP_MODEL:
      g_value_set_string(value, st->props.model_path.c_str());
      break;
    case PROP_POST_MESSAGES:
      g_value_set_boolean(value, st->post_messages);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

// Runs f, turning any C++ exception into an element error: none may unwind into GStreamer's C.
template <typename F>
static bool gst_mouth_track_guarded(GstMouthTrack* self, F&& f) {
  std::string what;
  try {
    f();
    return true;
  } catch (const std::exception& e) {
    what = e.what();
  } catch (...) {
    what = "unknown exception";
  }
  GST_ELEMENT_ERROR(self, LIBRARY, FAILED, ("Mouth tracking failed: %s", what.c_str()), (nullptr));
  return false;
}

// READY->PAUSED: the tracker, from a snapshot of the properties; the model is loaded here.
static gboolean gst_mouth_track_start(GstBaseTransform* trans) {
  GstMouthTrack* self = GST_MOUTH_TRACK(trans);

  GST_OBJECT_LOCK(self);
  const chmm::MouthTrackerOptions opts = self->state->props;
  GST_OBJECT_UNLOCK(self);

  const std::string problem = opts.Validate();
  if (!problem.empty()) {
    GST_ELEMENT_ERROR(self, LIBRARY, SETTINGS, ("Invalid mouthtrack settings: %s", problem.c_str()),
                      (nullptr));
    return FALSE;
  }
  try {
    self->state->tracker = std::make_unique<chmm::MouthTracker>(opts);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ,
                      ("Could not load the landmark model \"%s\"", opts.model_path.c_str()),
                      ("%s", e.what()));
    return FALSE;
  }
  GST_DEBUG_OBJECT(self, "landmark model %s loaded", opts.model_path.c_str());
  return TRUE;
}

static gboolean gst_mouth_track_stop(GstBaseTransform* trans) {
  GstMouthTrack* self = GST_MOUTH_TRACK(trans);

  self->state->tracker.reset();
  return TRUE;
}

static gboolean gst_mouth_track_sink_event(GstBaseTransform* trans, GstEvent* event) {
  GstMouthTrack* self = GST_MOUTH_TRACK(trans);

  switch (GST_EVENT_TYPE(event)) {
    // After a flush (a seek) or in a new stream, the last frame's face says nothing of the next.
    case GST_EVENT_FLUSH_STOP:
    case GST_EVENT_STREAM_START:
      if (self->state->tracker) self->state->tracker->Reset();
      break;
    default:
      break;
  }
  return GST_BASE_TRANSFORM_CLASS(parent_class)->sink_event(trans, event);
}

static gboolean gst_mouth_track_set_info(GstVideoFilter* filter, GstCaps* incaps,
                                         GstVideoInfo* in_info, GstCaps* outcaps,
                                         GstVideoInfo* out_info) {
  GstMouthTrack* self = GST_MOUTH_TRACK(filter);

  (void)incaps;
  (void)outcaps;
  (void)out_info;
  // A new frame size is a new picture: positions from the old one mean nothing.
  if (filter->in_info.finfo && (GST_VIDEO_INFO_WIDTH(&filter->in_info) != in_info->width ||
                                GST_VIDEO_INFO_HEIGHT(&filter->in_info) != in_info->height)) {
    if (self->state->tracker) self->state->tracker->Reset();
  }
  GST_DEBUG_OBJECT(self, "%s %dx%d", GST_VIDEO_INFO_NAME(in_info), GST_VIDEO_INFO_WIDTH(in_info),
                   GST_VIDEO_INFO_HEIGHT(in_info));
  return TRUE;
}

// The frame as the tracker sees it: the Y plane (any stride, any width), or packed R, G, B with
// their offsets and pixel stride from the format.
static chmm::ImageView gst_mouth_track_view(GstVideoFrame* frame) {
  const GstVideoFormatInfo* finfo = frame->info.finfo;
  const auto* data = static_cast<const uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(frame, 0));
  const int width = GST_VIDEO_FRAME_WIDTH(frame);
  const int height = GST_VIDEO_FRAME_HEIGHT(frame);
  const int stride = GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0);

  if (GST_VIDEO_FORMAT_INFO_IS_RGB(finfo)) {
    return chmm::ImageView::Packed(data, width, height, stride,
                                   GST_VIDEO_FRAME_COMP_PSTRIDE(frame, 0),
                                   GST_VIDEO_FRAME_COMP_POFFSET(frame, GST_VIDEO_COMP_R),
                                   GST_VIDEO_FRAME_COMP_POFFSET(frame, GST_VIDEO_COMP_G),
                                   GST_VIDEO_FRAME_COMP_POFFSET(frame, GST_VIDEO_COMP_B));
  }
  // GRAY8, I420, NV12: Y is component 0, one byte a pixel in plane 0.
  return chmm::ImageView::Grey(data + GST_VIDEO_FRAME_COMP_POFFSET(frame, GST_VIDEO_COMP_Y), width,
                               height, stride);
}

static void gst_mouth_track_set_pose(GstStructure* s, const chmm::MouthObservation& obs) {
  gst_structure_set(s, "centre-x", G_TYPE_DOUBLE, obs.centre.x, "centre-y", G_TYPE_DOUBLE,
                    obs.centre.y, "angle", G_TYPE_DOUBLE, obs.angle_rad, "scale", G_TYPE_DOUBLE,
                    obs.scale, "width", G_TYPE_DOUBLE, obs.mouth_width, "opening", G_TYPE_DOUBLE,
                    obs.opening, nullptr);
}

// The face below the nose as a closed polygon, frame pixels: jaw landmarks 2..14, then nostrils
// 35..31 (chmm::ExtractJawPatch's order), as x0, y0, x1, y1, ... (a GstValueArray of doubles).
static void gst_mouth_track_set_outline(GstStructure* s, const chmm::MouthObservation& obs) {
  GValue array = G_VALUE_INIT;
  GValue v = G_VALUE_INIT;
  gst_value_array_init(&array, 2 * (13 + 5));
  g_value_init(&v, G_TYPE_DOUBLE);
  auto append = [&](const chmm::PointF& p) {
    g_value_set_double(&v, p.x);
    gst_value_array_append_value(&array, &v);
    g_value_set_double(&v, p.y);
    gst_value_array_append_value(&array, &v);
  };
  for (int i = 2; i <= 14; ++i) append(obs.jaw[i]);
  for (int i = 4; i >= 0; --i) append(obs.nostrils[i]);
  g_value_unset(&v);
  gst_structure_take_value(s, "face-outline", &array);
}

static void gst_mouth_track_add_meta(GstBuffer* buffer, const chmm::MouthObservation& obs) {
  GstVideoRegionOfInterestMeta* meta = gst_buffer_add_video_region_of_interest_meta(
      buffer, "mouth", static_cast<guint>(obs.bbox.x), static_cast<guint>(obs.bbox.y),
      static_cast<guint>(obs.bbox.width), static_cast<guint>(obs.bbox.height));
  GstStructure* s = gst_structure_new_empty("chmm/mouth");

  gst_mouth_track_set_pose(s, obs);
  gst_structure_set(s, "held", G_TYPE_BOOLEAN, obs.held, "found", G_TYPE_BOOLEAN, obs.found,
                    nullptr);
  // Held: the last good frame's landmarks, which go with its pose (held too).
  gst_mouth_track_set_outline(s, obs);
  gst_video_region_of_interest_meta_add_param(meta, s);
}

// As gst/level's messages: times of the frame in the stream, the segment and the clock.
static GstMessage* gst_mouth_track_message_new(GstMouthTrack* self, GstBuffer* buffer,
                                               const chmm::MouthObservation& obs) {
  const GstSegment* segment = &GST_BASE_TRANSFORM(self)->segment;
  const GstClockTime timestamp = GST_BUFFER_PTS(buffer);
  const GstClockTime running_time =
      gst_segment_to_running_time(segment, GST_FORMAT_TIME, timestamp);
  const GstClockTime stream_time = gst_segment_to_stream_time(segment, GST_FORMAT_TIME, timestamp);
  GstStructure* s = gst_structure_new(
      "mouthtrack", "timestamp", G_TYPE_UINT64, timestamp, "stream-time", G_TYPE_UINT64,
      stream_time, "running-time", G_TYPE_UINT64, running_time, "duration", G_TYPE_UINT64,
      GST_BUFFER_DURATION(buffer), "found", G_TYPE_BOOLEAN, obs.found, "held", G_TYPE_BOOLEAN,
      obs.held, "reason", G_TYPE_STRING, obs.reason.c_str(), "frames-since-detection", G_TYPE_INT,
      obs.frames_since_detection, nullptr);

  if (obs.HasPose()) {
    gst_mouth_track_set_pose(s, obs);
    gst_structure_set(s, "x", G_TYPE_INT, obs.bbox.x, "y", G_TYPE_INT, obs.bbox.y, "w", G_TYPE_INT,
                      obs.bbox.width, "h", G_TYPE_INT, obs.bbox.height, nullptr);
  }
  return gst_message_new_element(GST_OBJECT(self), s);
}

static GstFlowReturn gst_mouth_track_transform_frame_ip(GstVideoFilter* filter,
                                                        GstVideoFrame* frame) {
  GstMouthTrack* self = GST_MOUTH_TRACK(filter);
  GstMouthTrackState* st = self->state;
  GstBuffer* buffer = frame->buffer;

  if (!st->tracker) {
    GST_ELEMENT_ERROR(self, CORE, FAILED, (nullptr), ("frame before start"));
    return GST_FLOW_ERROR;
  }
  GST_OBJECT_LOCK(self);
  const int detect_interval = st->props.detect_interval;
  const int hold_frames = st->props.hold_frames;
  const bool post_messages = st->post_messages;
  GST_OBJECT_UNLOCK(self);

  chmm::MouthObservation obs;
  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  const bool ok = gst_mouth_track_guarded(self, [&] {
    st->tracker->SetSchedule(detect_interval, hold_frames);
    obs = st->tracker->Track(gst_mouth_track_view(frame),
                             GST_CLOCK_TIME_IS_VALID(pts) ? static_cast<int64_t>(pts) : -1);
  });
  if (!ok) return GST_FLOW_ERROR;

  GST_LOG_OBJECT(self, "%" GST_TIME_FORMAT ": found %d held %d centre (%.1f, %.1f) %s",
                 GST_TIME_ARGS(pts), obs.found, obs.held, obs.centre.x, obs.centre.y,
                 obs.reason.c_str());
  if (obs.HasPose() && !obs.bbox.empty()) gst_mouth_track_add_meta(buffer, obs);
  // No lock is held here: the bus handler may call back into the element.
  if (post_messages) {
    gst_element_post_message(GST_ELEMENT(self), gst_mouth_track_message_new(self, buffer, obs));
  }
  return GST_FLOW_OK;
}
