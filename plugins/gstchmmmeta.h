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
// GstChmmVisemeMeta: the viseme posteriors of one visual frame, as chmmconvert attaches them to
// every application/x-chmm-visual buffer.
//
// Vocabulary: viseme i is chmm::Visemes()[i] (the 13 classes of the paper's Table 1, in its
// order); its posterior is the visual chain's state occupation summed over the viseme's states
// (chmm::SegmentResult::viseme_posteriors), so posteriors[0..n_visemes) sums to 1.
#pragma once

#include <gst/gst.h>

G_BEGIN_DECLS

// Room for the posteriors; chmm::NumVisemes() is 13.
#define GST_CHMM_VISEME_META_MAX_VISEMES 16

#define GST_CHMM_VISEME_META_API_TYPE (gst_chmm_viseme_meta_api_get_type())
#define GST_CHMM_VISEME_META_INFO (gst_chmm_viseme_meta_get_info())

typedef struct _GstChmmVisemeMeta GstChmmVisemeMeta;

/**
 * GstChmmVisemeMeta:
 * @meta: parent #GstMeta
 * @n_visemes: how many entries of @posteriors are used (chmm::NumVisemes())
 * @posteriors: P(viseme i | the audio and the visual estimate) at this frame
 * @viseme: the most probable viseme (the argmax of @posteriors)
 * @confidence: its posterior
 * @has_energy: whether @energy is set
 * @energy: the audio energy at this frame: the MFCC energy term E (natural log of the frame
 *   energy) averaged over the five audio frames centred on it (chmm::EnergyAtRate), for jaw
 *   selection downstream (pcamouth)
 */
struct _GstChmmVisemeMeta {
  GstMeta meta;

  guint n_visemes;
  gfloat posteriors[GST_CHMM_VISEME_META_MAX_VISEMES];
  guint viseme;
  gfloat confidence;
  gboolean has_energy;
  gfloat energy;
};

GType gst_chmm_viseme_meta_api_get_type(void);
const GstMetaInfo* gst_chmm_viseme_meta_get_info(void);

// Adds a meta with n_visemes posteriors (n_visemes <= GST_CHMM_VISEME_META_MAX_VISEMES); viseme
// and confidence are set from their argmax (the first one on a tie).
GstChmmVisemeMeta* gst_buffer_add_chmm_viseme_meta(GstBuffer* buffer, const gfloat* posteriors,
                                                   guint n_visemes);

#define gst_buffer_get_chmm_viseme_meta(b) \
  ((GstChmmVisemeMeta*)gst_buffer_get_meta((b), GST_CHMM_VISEME_META_API_TYPE))

G_END_DECLS
