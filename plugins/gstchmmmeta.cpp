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
#include "gstchmmmeta.h"

#include <cstring>

static constexpr const char kApiName[] = "GstChmmVisemeMetaAPI";
static constexpr const char kImplName[] = "GstChmmVisemeMeta";

// This file is compiled into the plugin and into whatever else reads the meta (the element tests,
// an application): whichever copy comes first registers the types and the others use them, since
// GLib refuses a second type of the same name.
GType gst_chmm_viseme_meta_api_get_type(void) {
  static GType type = 0;

  if (g_once_init_enter(&type)) {
    static const gchar* tags[] = {nullptr};
    GType t = g_type_from_name(kApiName);
    if (!t) t = gst_meta_api_type_register(kApiName, tags);
    g_once_init_leave(&type, t);
  }
  return type;
}

static gboolean gst_chmm_viseme_meta_init(GstMeta* meta, gpointer params, GstBuffer* buffer) {
  GstChmmVisemeMeta* m = reinterpret_cast<GstChmmVisemeMeta*>(meta);

  (void)params;
  (void)buffer;
  m->n_visemes = 0;
  std::memset(m->posteriors, 0, sizeof(m->posteriors));
  m->viseme = 0;
  m->confidence = 0.0f;
  m->has_energy = FALSE;
  m->energy = 0.0f;
  return TRUE;
}

// The posteriors describe the frame's content as a whole, so they hold for any copy of it; with
// no tags, other transforms drop the meta.
static gboolean gst_chmm_viseme_meta_transform(GstBuffer* dest, GstMeta* meta, GstBuffer* buffer,
                                               GQuark type, gpointer data) {
  const GstChmmVisemeMeta* src = reinterpret_cast<const GstChmmVisemeMeta*>(meta);

  (void)buffer;
  (void)data;
  if (!GST_META_TRANSFORM_IS_COPY(type)) return FALSE;
  GstChmmVisemeMeta* d = gst_buffer_add_chmm_viseme_meta(dest, src->posteriors, src->n_visemes);
  if (!d) return FALSE;
  d->has_energy = src->has_energy;
  d->energy = src->energy;
  return TRUE;
}

const GstMetaInfo* gst_chmm_viseme_meta_get_info(void) {
  static const GstMetaInfo* info = nullptr;

  if (g_once_init_enter(&info)) {
    const GstMetaInfo* i = gst_meta_get_info(kImplName);
    if (!i) {
      i = gst_meta_register(GST_CHMM_VISEME_META_API_TYPE, kImplName, sizeof(GstChmmVisemeMeta),
                            gst_chmm_viseme_meta_init, nullptr, gst_chmm_viseme_meta_transform);
    }
    g_once_init_leave(&info, i);
  }
  return info;
}

GstChmmVisemeMeta* gst_buffer_add_chmm_viseme_meta(GstBuffer* buffer, const gfloat* posteriors,
                                                   guint n_visemes) {
  g_return_val_if_fail(GST_IS_BUFFER(buffer), nullptr);
  g_return_val_if_fail(n_visemes <= GST_CHMM_VISEME_META_MAX_VISEMES, nullptr);
  g_return_val_if_fail(posteriors != nullptr || n_visemes == 0, nullptr);

  GstChmmVisemeMeta* m = reinterpret_cast<GstChmmVisemeMeta*>(
      gst_buffer_add_meta(buffer, GST_CHMM_VISEME_META_INFO, nullptr));
  if (!m) return nullptr;
  m->n_visemes = n_visemes;
  for (guint i = 0; i < n_visemes; i++) {
    m->posteriors[i] = posteriors[i];
    if (posteriors[i] > m->posteriors[m->viseme]) m->viseme = i;
  }
  m->confidence = n_visemes > 0 ? m->posteriors[m->viseme] : 0.0f;
  return m;
}
