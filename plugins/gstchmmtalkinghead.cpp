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
 * SECTION:element-chmmtalkinghead
 * @title: chmmtalkinghead
 * @short_description: the whole facial animation unit in one bin: a face video whose mouth is animated from the audio
 *
 * chmmtalkinghead is the paper's Fig. 12 use (Xie & Liu 2007, Sec. 6 and 7.3): an animated mouth,
 * made from the sound track alone, overlaid on the speaker of an audio-visual stream, as a
 * lip-reading help while watching it. It is a #GstBin with the project's elements inside:
 *
 *     audio_sink -> audioconvert ! audioresample ! mfccextract ! chmmconvert ! pcamouth ! queue ! poissonblend.mouth
 *     video_sink -> queue ! videoconvert ! video/x-raw,format=RGB ! mouthtrack ! poissonblend.background
 *     poissonblend ! videoconvert -> src
 *
 * The output is the background video (its frames, timestamps and size) with the mouth
 * Poisson-cloned where mouthtrack finds the speaker's. Its properties are the children's, proxied
 * (#GstChmmTalkingHead:bundle goes to both chmmconvert and pcamouth); the other properties of the
 * children are reachable by name through #GstChildProxy (`chmmconvert::grammar=grid-words`).
 *
 * chmmconvert holds up to #GstChmmTalkingHead:max-segment-duration of audio (8 s) before its
 * first frames, and poissonblend holds the background until then: both internal queues hold that
 * much plus 2 s (in time; their byte and buffer limits are off). An application that also plays
 * the audio needs a queue of the same size on its audio sink's branch (docs/elements/chmmtalkinghead.md).
 *
 * ## Example launch line
 * |[
 * gst-launch-1.0 filesrc location=bbaf2n.mkv ! decodebin3 ! audioconvert ! th.audio_sink filesrc location=bbaf2n.mkv ! decodebin3 ! th.video_sink chmmtalkinghead name=th bundle=grid-s1.bundle ! videoconvert ! x264enc ! mp4mux ! filesink location=th.mp4
 * ]| Replaces the speaker's mouth in bbaf2n.mkv by the one animated from its sound track.
 */
// clang-format on

#include "gstchmmtalkinghead.h"

#include <gst/video/video.h>

#include <initializer_list>

#include "gstchmmconvert.h"
#include "gstpcamouth.h"
#include "gstpoissonblend.h"

GST_DEBUG_CATEGORY_STATIC(gst_chmm_talking_head_debug);
#define GST_CAT_DEFAULT gst_chmm_talking_head_debug

// What the internal queues hold beyond one segment: the segment's conversion time, and the
// interleaving of audio and video in the input.
#define QUEUE_MARGIN (2 * GST_SECOND)

enum {
  PROP_0,
  PROP_BUNDLE,
  PROP_SYSTEM,
  PROP_MAX_SEGMENT_DURATION,
  PROP_POST_MESSAGES,
  PROP_REFINE,
  PROP_NOISE,
  PROP_PLACEMENT,
  PROP_X,
  PROP_Y,
  PROP_SCALE,
  PROP_MARGIN,
  PROP_JAW,
  PROP_END_WITH,
  PROP_BACKGROUND_LOOP,
};

static GstStaticPadTemplate audio_sink_template = GST_STATIC_PAD_TEMPLATE(
    "audio_sink", GST_PAD_SINK, GST_PAD_ALWAYS, GST_STATIC_CAPS("audio/x-raw"));

static GstStaticPadTemplate video_sink_template = GST_STATIC_PAD_TEMPLATE(
    "video_sink", GST_PAD_SINK, GST_PAD_ALWAYS, GST_STATIC_CAPS("video/x-raw"));

static GstStaticPadTemplate src_template =
    GST_STATIC_PAD_TEMPLATE("src", GST_PAD_SRC, GST_PAD_ALWAYS, GST_STATIC_CAPS("video/x-raw"));

struct _GstChmmTalkingHead {
  GstBin parent;

  // The children that properties go to (the bin owns them).
  GstElement* convert;
  GstElement* pcamouth;
  GstElement* mouthqueue;
  GstElement* videoqueue;
  GstElement* blend;

  // Why the bin could not be put together (an element not installed), or NULL; reported at
  // NULL->READY, as init cannot fail.
  gchar* broken;
};

#define gst_chmm_talking_head_parent_class parent_class
G_DEFINE_TYPE(GstChmmTalkingHead, gst_chmm_talking_head, GST_TYPE_BIN);
GST_ELEMENT_REGISTER_DEFINE(chmmtalkinghead, "chmmtalkinghead", GST_RANK_NONE,
                            GST_TYPE_CHMM_TALKING_HEAD);

static void gst_chmm_talking_head_finalize(GObject* object);
static void gst_chmm_talking_head_set_property(GObject* object, guint prop_id, const GValue* value,
                                               GParamSpec* pspec);
static void gst_chmm_talking_head_get_property(GObject* object, guint prop_id, GValue* value,
                                               GParamSpec* pspec);
static GstStateChangeReturn gst_chmm_talking_head_change_state(GstElement* element,
                                                               GstStateChange transition);

// A property with the type, range, default and flags of the child class's property `name`, so
// that they are stated once, in the child.
static GParamSpec* gst_chmm_talking_head_proxy_spec(GType child_type, const char* name,
                                                    const char* nick, const char* blurb) {
  auto* klass = static_cast<GObjectClass*>(g_type_class_ref(child_type));
  GParamSpec* c = g_object_class_find_property(klass, name);
  g_assert(c != nullptr);
  const GParamFlags flags =
      static_cast<GParamFlags>((c->flags & (G_PARAM_READWRITE | GST_PARAM_MUTABLE_READY |
                                            GST_PARAM_MUTABLE_PAUSED | GST_PARAM_MUTABLE_PLAYING)) |
                               G_PARAM_STATIC_STRINGS);
  GParamSpec* p = nullptr;
  if (G_IS_PARAM_SPEC_STRING(c)) {
    p = g_param_spec_string(name, nick, blurb, G_PARAM_SPEC_STRING(c)->default_value, flags);
  } else if (G_IS_PARAM_SPEC_BOOLEAN(c)) {
    p = g_param_spec_boolean(name, nick, blurb, G_PARAM_SPEC_BOOLEAN(c)->default_value, flags);
  } else if (G_IS_PARAM_SPEC_INT(c)) {
    const GParamSpecInt* s = G_PARAM_SPEC_INT(c);
    p = g_param_spec_int(name, nick, blurb, s->minimum, s->maximum, s->default_value, flags);
  } else if (G_IS_PARAM_SPEC_UINT64(c)) {
    const GParamSpecUInt64* s = G_PARAM_SPEC_UINT64(c);
    p = g_param_spec_uint64(name, nick, blurb, s->minimum, s->maximum, s->default_value, flags);
  } else if (G_IS_PARAM_SPEC_DOUBLE(c)) {
    const GParamSpecDouble* s = G_PARAM_SPEC_DOUBLE(c);
    p = g_param_spec_double(name, nick, blurb, s->minimum, s->maximum, s->default_value, flags);
  } else if (G_IS_PARAM_SPEC_ENUM(c)) {
    p = g_param_spec_enum(name, nick, blurb, G_PARAM_SPEC_VALUE_TYPE(c),
                          G_PARAM_SPEC_ENUM(c)->default_value, flags);
  }
  g_assert(p != nullptr);
  g_type_class_unref(klass);
  return p;
}

static void gst_chmm_talking_head_class_init(GstChmmTalkingHeadClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);

  GST_DEBUG_CATEGORY_INIT(gst_chmm_talking_head_debug, "chmmtalkinghead", 0,
                          "Talking head player bin");

  gobject_class->set_property = gst_chmm_talking_head_set_property;
  gobject_class->get_property = gst_chmm_talking_head_get_property;
  gobject_class->finalize = gst_chmm_talking_head_finalize;

  /**
   * GstChmmTalkingHead:bundle:
   *
   * Path of the model bundle folder (chmm-train's output), for chmmconvert and pcamouth. Without
   * it NULL->READY fails with an error naming this element.
   */
  g_object_class_install_property(
      gobject_class, PROP_BUNDLE,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_CHMM_CONVERT, "bundle", "Model bundle",
                                       "Path of the model bundle folder (chmmconvert, pcamouth)"));
  /**
   * GstChmmTalkingHead:system:
   *
   * The bundle's system doing the A/V conversion (chmmconvert's #GstChmmConvert:system).
   */
  g_object_class_install_property(
      gobject_class, PROP_SYSTEM,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_CHMM_CONVERT, "system", "System",
                                       "The bundle's system for the A/V conversion (chmmconvert)"));
  /**
   * GstChmmTalkingHead:max-segment-duration:
   *
   * chmmconvert's longest segment, in nanoseconds: the mouth chain's latency. The internal
   * queues are sized from it (this plus 2 s).
   */
  g_object_class_install_property(
      gobject_class, PROP_MAX_SEGMENT_DURATION,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_CHMM_CONVERT, "max-segment-duration", "Maximum segment duration",
          "Longest segment converted at once (ns): the latency; sizes the queues (chmmconvert)"));
  /**
   * GstChmmTalkingHead:post-messages:
   *
   * Post chmmconvert's `chmmconvert-segment` element message for every converted segment.
   */
  g_object_class_install_property(
      gobject_class, PROP_POST_MESSAGES,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_CHMM_CONVERT, "post-messages", "Post messages",
          "Post an element message for every converted segment (chmmconvert)"));
  /**
   * GstChmmTalkingHead:refine:
   *
   * pcamouth's performance refinement with the bundle's typical mouths (Eq. 14-16).
   */
  g_object_class_install_property(
      gobject_class, PROP_REFINE,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_PCA_MOUTH, "refine", "Refine",
          "Add the detail coefficients of the nearest typical mouth (pcamouth)"));
  /**
   * GstChmmTalkingHead:noise:
   *
   * pcamouth's Gaussian sensor noise.
   */
  g_object_class_install_property(
      gobject_class, PROP_NOISE,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_PCA_MOUTH, "noise", "Noise",
                                       "Add Gaussian sensor noise estimated from the model "
                                       "(pcamouth)"));
  /**
   * GstChmmTalkingHead:placement:
   *
   * Where poissonblend puts the mouth: `auto` where mouthtrack finds the speaker's, `fixed` at
   * #GstChmmTalkingHead:x, #GstChmmTalkingHead:y scaled by #GstChmmTalkingHead:scale.
   */
  g_object_class_install_property(
      gobject_class, PROP_PLACEMENT,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_POISSON_BLEND, "placement", "Placement",
                                       "Where the mouth goes (poissonblend)"));
  /**
   * GstChmmTalkingHead:x:
   *
   * With fixed placement, the background column of the scaled mouth's left edge.
   */
  g_object_class_install_property(
      gobject_class, PROP_X,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_POISSON_BLEND, "x", "X",
          "Fixed placement: left edge of the mouth in the background (poissonblend)"));
  /**
   * GstChmmTalkingHead:y:
   *
   * With fixed placement, the background row of the scaled mouth's top edge.
   */
  g_object_class_install_property(
      gobject_class, PROP_Y,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_POISSON_BLEND, "y", "Y",
          "Fixed placement: top edge of the mouth in the background (poissonblend)"));
  /**
   * GstChmmTalkingHead:scale:
   *
   * With fixed placement, background pixels per mouth pixel.
   */
  g_object_class_install_property(
      gobject_class, PROP_SCALE,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_POISSON_BLEND, "scale", "Scale",
          "Fixed placement: background pixels per mouth pixel (poissonblend)"));
  /**
   * GstChmmTalkingHead:margin:
   *
   * Mouth pixels between the mouth crop's edge and poissonblend's blending ellipse.
   */
  g_object_class_install_property(
      gobject_class, PROP_MARGIN,
      gst_chmm_talking_head_proxy_spec(
          GST_TYPE_POISSON_BLEND, "margin", "Margin",
          "Mouth pixels between the crop's edge and the blending ellipse (poissonblend)"));

  /**
   * GstChmmTalkingHead:jaw:
   *
   * pcamouth's jaw selection (Sec. 6.2): the mouth in a lower face whose opening follows the
   * audio energy. Off, only the mouth is blended.
   */
  g_object_class_install_property(
      gobject_class, PROP_JAW,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_PCA_MOUTH, "jaw", "Jaw selection",
                                       "Blend the mouth in the lower face its audio energy selects "
                                       "(pcamouth)"));
  /**
   * GstChmmTalkingHead:end-with:
   *
   * poissonblend's end of the output: with the video (`background`, what a player wants) or with
   * the sound (`mouth`).
   */
  g_object_class_install_property(
      gobject_class, PROP_END_WITH,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_POISSON_BLEND, "end-with", "End with",
                                       "Which input ends the output (poissonblend)"));
  /**
   * GstChmmTalkingHead:background-loop:
   *
   * With #GstChmmTalkingHead:end-with `mouth`, what fills a video shorter than the sound.
   */
  g_object_class_install_property(
      gobject_class, PROP_BACKGROUND_LOOP,
      gst_chmm_talking_head_proxy_spec(GST_TYPE_POISSON_BLEND, "background-loop",
                                       "Background loop",
                                       "A video shorter than the sound: none, loop or ping-pong "
                                       "(poissonblend)"));

  gst_element_class_add_static_pad_template(element_class, &audio_sink_template);
  gst_element_class_add_static_pad_template(element_class, &video_sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "Talking head", "Filter/Effect/Video/Bin",
      "Animates the speaker's mouth in a video from its sound track: A/V conversion, mouth "
      "synthesis and Poisson blending (Xie & Liu 2007)",
      "The chmm authors");

  element_class->change_state = GST_DEBUG_FUNCPTR(gst_chmm_talking_head_change_state);
}

// Makes and adds a child; records the first one that cannot be made.
static GstElement* gst_chmm_talking_head_add(GstChmmTalkingHead* self, const char* factory,
                                             const char* name) {
  GstElement* e = gst_element_factory_make(factory, name);
  if (!e) {
    if (!self->broken) {
      self->broken =
          g_strdup_printf("chmmtalkinghead needs the element %s, which is not installed", factory);
    }
    return nullptr;
  }
  gst_bin_add(GST_BIN(self), e);
  return e;
}

// A ghost pad for the template, on `target`'s pad when there is one.
static void gst_chmm_talking_head_add_ghost(GstChmmTalkingHead* self, const char* name,
                                            GstElement* target, const char* target_pad) {
  GstPadTemplate* templ = gst_element_class_get_pad_template(GST_ELEMENT_GET_CLASS(self), name);
  GstPad* pad = target ? gst_element_get_static_pad(target, target_pad) : nullptr;
  GstPad* ghost = pad ? gst_ghost_pad_new_from_template(name, pad, templ)
                      : gst_ghost_pad_new_no_target_from_template(name, templ);
  if (pad) gst_object_unref(pad);
  gst_element_add_pad(GST_ELEMENT(self), ghost);
}

// The video queue answers ALLOCATION queries itself. A queue forwards a serialized query only
// once it has pushed out all it holds, and the background frames it holds wait for the mouth
// chain's first segment. A video decoder that queries again after its first frames (avdec_h264
// does on GRID's files) would wait in the query and stop taking input; with one demuxer for both
// inputs (a single decodebin3) that stops the audio too, which the segment is waiting for. What
// follows the queue is videoconvert, which takes any system-memory frame with a video meta.
static GstPadProbeReturn gst_chmm_talking_head_allocation_probe(GstPad* /*pad*/,
                                                                GstPadProbeInfo* info,
                                                                gpointer /*user_data*/) {
  GstQuery* query = GST_PAD_PROBE_INFO_QUERY(info);
  if (GST_QUERY_TYPE(query) != GST_QUERY_ALLOCATION) return GST_PAD_PROBE_OK;
  gst_query_add_allocation_meta(query, GST_VIDEO_META_API_TYPE, nullptr);
  return GST_PAD_PROBE_HANDLED;
}

// Both queues hold one segment and the margin, whatever its number of buffers or bytes.
static void gst_chmm_talking_head_size_queues(GstChmmTalkingHead* self, guint64 segment) {
  for (GstElement* q : {self->mouthqueue, self->videoqueue}) {
    if (!q) continue;
    g_object_set(q, "max-size-time", static_cast<guint64>(segment + QUEUE_MARGIN),
                 "max-size-buffers", 0u, "max-size-bytes", 0u, nullptr);
  }
}

static void gst_chmm_talking_head_init(GstChmmTalkingHead* self) {
  GstElement* audioconvert = gst_chmm_talking_head_add(self, "audioconvert", "audioconvert");
  GstElement* audioresample = gst_chmm_talking_head_add(self, "audioresample", "audioresample");
  GstElement* mfcc = gst_chmm_talking_head_add(self, "mfccextract", "mfccextract");
  self->convert = gst_chmm_talking_head_add(self, "chmmconvert", "chmmconvert");
  self->pcamouth = gst_chmm_talking_head_add(self, "pcamouth", "pcamouth");
  self->mouthqueue = gst_chmm_talking_head_add(self, "queue", "mouthqueue");
  self->videoqueue = gst_chmm_talking_head_add(self, "queue", "videoqueue");
  GstElement* videoconvert = gst_chmm_talking_head_add(self, "videoconvert", "videoconvert");
  GstElement* rgb = gst_chmm_talking_head_add(self, "capsfilter", "rgbfilter");
  GstElement* track = gst_chmm_talking_head_add(self, "mouthtrack", "mouthtrack");
  self->blend = gst_chmm_talking_head_add(self, "poissonblend", "poissonblend");
  GstElement* outconvert = gst_chmm_talking_head_add(self, "videoconvert", "outconvert");

  if (!self->broken) {
    GstCaps* caps = gst_caps_new_simple("video/x-raw", "format", G_TYPE_STRING, "RGB", nullptr);
    g_object_set(rgb, "caps", caps, nullptr);
    gst_caps_unref(caps);

    guint64 segment = 0;
    g_object_get(self->convert, "max-segment-duration", &segment, nullptr);
    gst_chmm_talking_head_size_queues(self, segment);

    GstPad* pad = gst_element_get_static_pad(self->videoqueue, "sink");
    gst_pad_add_probe(pad, GST_PAD_PROBE_TYPE_QUERY_DOWNSTREAM,
                      gst_chmm_talking_head_allocation_probe, nullptr, nullptr);
    gst_object_unref(pad);

    const bool linked =
        gst_element_link_many(audioconvert, audioresample, mfcc, self->convert, self->pcamouth,
                              self->mouthqueue, nullptr) &&
        gst_element_link_pads(self->mouthqueue, "src", self->blend, "mouth") &&
        gst_element_link_many(self->videoqueue, videoconvert, rgb, track, nullptr) &&
        gst_element_link_pads(track, "src", self->blend, "background") &&
        gst_element_link(self->blend, outconvert);
    if (!linked) self->broken = g_strdup("chmmtalkinghead could not link its elements");
  }

  gst_chmm_talking_head_add_ghost(self, "audio_sink", self->broken ? nullptr : audioconvert,
                                  "sink");
  gst_chmm_talking_head_add_ghost(self, "video_sink", self->broken ? nullptr : self->videoqueue,
                                  "sink");
  gst_chmm_talking_head_add_ghost(self, "src", self->broken ? nullptr : outconvert, "src");
}

static void gst_chmm_talking_head_finalize(GObject* object) {
  GstChmmTalkingHead* self = GST_CHMM_TALKING_HEAD(object);

  g_free(self->broken);
  self->broken = nullptr;

  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_chmm_talking_head_forward(GstElement* child, GParamSpec* pspec,
                                          const GValue* value) {
  if (child) g_object_set_property(G_OBJECT(child), pspec->name, value);
}

static void gst_chmm_talking_head_set_property(GObject* object, guint prop_id, const GValue* value,
                                               GParamSpec* pspec) {
  GstChmmTalkingHead* self = GST_CHMM_TALKING_HEAD(object);

  switch (prop_id) {
    case PROP_BUNDLE:
      gst_chmm_talking_head_forward(self->convert, pspec, value);
      gst_chmm_talking_head_forward(self->pcamouth, pspec, value);
      break;
    case PROP_MAX_SEGMENT_DURATION:
      gst_chmm_talking_head_forward(self->convert, pspec, value);
      gst_chmm_talking_head_size_queues(self, g_value_get_uint64(value));
      break;
    case PROP_SYSTEM:
    case PROP_POST_MESSAGES:
      gst_chmm_talking_head_forward(self->convert, pspec, value);
      break;
    case PROP_REFINE:
    case PROP_NOISE:
    case PROP_JAW:
      gst_chmm_talking_head_forward(self->pcamouth, pspec, value);
      break;
    case PROP_PLACEMENT:
    case PROP_X:
    case PROP_Y:
    case PROP_SCALE:
    case PROP_MARGIN:
    case PROP_END_WITH:
    case PROP_BACKGROUND_LOOP:
      gst_chmm_talking_head_forward(self->blend, pspec, value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
}

static void gst_chmm_talking_head_get_property(GObject* object, guint prop_id, GValue* value,
                                               GParamSpec* pspec) {
  GstChmmTalkingHead* self = GST_CHMM_TALKING_HEAD(object);
  GstElement* child = nullptr;

  switch (prop_id) {
    case PROP_BUNDLE:
    case PROP_MAX_SEGMENT_DURATION:
    case PROP_SYSTEM:
    case PROP_POST_MESSAGES:
      child = self->convert;
      break;
    case PROP_REFINE:
    case PROP_NOISE:
    case PROP_JAW:
      child = self->pcamouth;
      break;
    case PROP_PLACEMENT:
    case PROP_X:
    case PROP_Y:
    case PROP_SCALE:
    case PROP_MARGIN:
    case PROP_END_WITH:
    case PROP_BACKGROUND_LOOP:
      child = self->blend;
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      return;
  }
  if (child) {
    g_object_get_property(G_OBJECT(child), pspec->name, value);
  } else {
    g_param_value_set_default(pspec, value);
  }
}

static GstStateChangeReturn gst_chmm_talking_head_change_state(GstElement* element,
                                                               GstStateChange transition) {
  GstChmmTalkingHead* self = GST_CHMM_TALKING_HEAD(element);

  if (transition == GST_STATE_CHANGE_NULL_TO_READY) {
    if (self->broken) {
      GST_ELEMENT_ERROR(self, CORE, MISSING_PLUGIN, ("%s", self->broken), (nullptr));
      return GST_STATE_CHANGE_FAILURE;
    }
    // Both children would say it too, but naming themselves, not the element the user set up.
    bool have_bundle = true;
    for (GstElement* child : {self->convert, self->pcamouth}) {
      gchar* bundle = nullptr;
      g_object_get(child, "bundle", &bundle, nullptr);
      have_bundle = have_bundle && bundle && *bundle;
      g_free(bundle);
    }
    if (!have_bundle) {
      GST_ELEMENT_ERROR(self, RESOURCE, NOT_FOUND,
                        ("chmmtalkinghead has no bundle: set its bundle property to a model bundle "
                         "folder (chmm-train's output)"),
                        (nullptr));
      return GST_STATE_CHANGE_FAILURE;
    }
  }
  return GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
}
