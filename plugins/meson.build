# The `chmm` GStreamer plugin: GObject glue around libchmm, one gst<element>.{h,cpp} pair per element.
gst_plugins_install_dir = get_option('libdir') / 'gstreamer-1.0'

chmm_plugin = shared_module('gstchmm',
  files(
    'plugin.cpp',
    'gstmfccextract.cpp',
    'gstmouthtrack.cpp',
    'gstchmmconvert.cpp',
    'gstchmmmeta.cpp',
    'gstpcamouth.cpp',
    'gstpoissonblend.cpp',
    'gstchmmtalkinghead.cpp',
  ),
  cpp_args : ['-DPACKAGE="chmm"', '-DVERSION="' + meson.project_version() + '"'],
  dependencies : [gst_dep, gstbase_dep, gstaudio_dep, gstvideo_dep, libchmm_dep, libchmm_vision_dep, opencv_dep],
  install : true,
  install_dir : gst_plugins_install_dir)

plugin_build_dir = meson.current_build_dir()
