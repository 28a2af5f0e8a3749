# chmm-media: GStreamer decoding for the tools and tests (libchmm itself has no GStreamer).
chmm_media = static_library('chmm-media', files('chmm-media.cc'),
  dependencies : [gst_dep, gstapp_dep, gstaudio_dep, gstvideo_dep],
  pic : true)
chmm_media_dep = declare_dependency(
  link_with : chmm_media,
  include_directories : include_directories('.'),
  dependencies : [gst_dep, gstapp_dep])
