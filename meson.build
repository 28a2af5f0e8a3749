project('chmm', 'cpp',
  version : '0.1.0',
  license : 'LGPL-2.1-or-later',
  meson_version : '>= 1.0',
  default_options : [
    'cpp_std=c++17',
    'warning_level=2',
    'buildtype=debugoptimized',
  ])

cpp = meson.get_compiler('cpp')
add_project_arguments('-DGST_USE_UNSTABLE_API', language : 'cpp')

eigen_dep = dependency('eigen3', version : '>= 3.4', include_type : 'system')
thread_dep = dependency('threads')

gst_req = '>= 1.22'
gst_dep = dependency('gstreamer-1.0', version : gst_req)
gstbase_dep = dependency('gstreamer-base-1.0', version : gst_req)
gstaudio_dep = dependency('gstreamer-audio-1.0', version : gst_req)
gstapp_dep = dependency('gstreamer-app-1.0', version : gst_req)
gstvideo_dep = dependency('gstreamer-video-1.0', version : gst_req)

# Where tests and the demo look for GRID when $CHMM_GRID_DIR is not set: beside the checkout.
default_grid_dir = meson.project_source_root() / '..' / 'shared' / 'data' / 'grid-s1'

subdir('libchmm')
subdir('media')
subdir('plugins')
subdir('tools')
if get_option('tests').allowed()
  subdir('tests')
endif
if get_option('benchmarks').allowed()
  subdir('bench')
endif
