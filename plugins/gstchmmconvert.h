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
#pragma once

#include <gst/gst.h>

G_BEGIN_DECLS

/**
 * GstChmmConvertGrammar:
 * @GST_CHMM_CONVERT_GRAMMAR_PHONE_LOOP: any phoneme may follow any phoneme, weighted by the
 *   bundle's phone bigram (uniform without one)
 * @GST_CHMM_CONVERT_GRAMMAR_GRID_WORDS: GRID's sentence grammar over the bundle's dictionary
 *
 * The recognition network of the recognition pass (chmm::RecognizerOptions::Grammar).
 */
typedef enum {
  GST_CHMM_CONVERT_GRAMMAR_PHONE_LOOP,
  GST_CHMM_CONVERT_GRAMMAR_GRID_WORDS,
} GstChmmConvertGrammar;

#define GST_TYPE_CHMM_CONVERT_GRAMMAR (gst_chmm_convert_grammar_get_type())
GType gst_chmm_convert_grammar_get_type(void);

#define GST_TYPE_CHMM_CONVERT (gst_chmm_convert_get_type())
G_DECLARE_FINAL_TYPE(GstChmmConvert, gst_chmm_convert, GST, CHMM_CONVERT, GstElement)

GST_ELEMENT_REGISTER_DECLARE(chmmconvert);

G_END_DECLS
