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

// The `chmm` plugin: the project's elements, each a thin GObject wrapper around libchmm.
#include <gst/gst.h>

#include "gstchmmconvert.h"
#include "gstchmmtalkinghead.h"
#include "gstmfccextract.h"
#include "gstmouthtrack.h"
#include "gstpcamouth.h"
#include "gstpoissonblend.h"

#ifndef PACKAGE
#define PACKAGE "chmm"
#endif
#ifndef VERSION
#define VERSION "0.0.0"
#endif
// Not published anywhere yet; gst-inspect shows this as the plugin's origin.
#define CHMM_PACKAGE_ORIGIN "Unknown package origin"

static gboolean plugin_init(GstPlugin* plugin) {
  gboolean ret = FALSE;

  ret |= GST_ELEMENT_REGISTER(mfccextract, plugin);
  ret |= GST_ELEMENT_REGISTER(chmmconvert, plugin);
  ret |= GST_ELEMENT_REGISTER(mouthtrack, plugin);
  ret |= GST_ELEMENT_REGISTER(pcamouth, plugin);
  ret |= GST_ELEMENT_REGISTER(poissonblend, plugin);
  ret |= GST_ELEMENT_REGISTER(chmmtalkinghead, plugin);

  return ret;
}

GST_PLUGIN_DEFINE(
    GST_VERSION_MAJOR, GST_VERSION_MINOR, chmm,
    "Coupled-HMM speech animation: audio and visual front ends, A/V conversion, mouth synthesis and blending",
    plugin_init, VERSION, "LGPL", PACKAGE, CHMM_PACKAGE_ORIGIN)
