# libchmm: the science. Eigen and the standard library only; no GStreamer.
libchmm_inc = include_directories('include')

libchmm_sources = files(
  'src/mfcc.cc',
  'src/htk.cc',
  'src/corpus.cc',
  'src/fileutil.cc',
  'src/units.cc',
  'src/appearance.cc',
  'src/resample.cc',
  'src/poisson.cc',
  'src/gmm.cc',
  'src/inference.cc',
  'src/av_model.cc',
  'src/training.cc',
  'src/bundle.cc',
  'src/conversion.cc',
  'src/recognizer.cc',
  'src/stream_converter.cc',
  'src/evaluation.cc',
  'src/mouth_renderer.cc',
  'src/jaw.cc',
  'src/noise.cc',
)

libchmm = library('chmm', libchmm_sources,
  include_directories : libchmm_inc,
  dependencies : [eigen_dep, thread_dep],
  version : meson.project_version(),
  install : true)

libchmm_dep = declare_dependency(
  link_with : libchmm,
  include_directories : libchmm_inc,
  dependencies : [eigen_dep])

install_subdir('include/chmm', install_dir : get_option('includedir'))

pkg = import('pkgconfig')
pkg.generate(libchmm,
  name : 'chmm',
  description : 'Coupled-HMM speech animation: front ends, models, A/V conversion',
  requires : ['eigen3'])

# chmm-vision: the part whose subject is images (the mouth tracker and its crops), with OpenCV and
# dlib; libchmm itself stays free of them. Their headers are system headers here (-Werror), and
# neither appears in chmm/mouth_tracker.h.
opencv_dep = dependency('opencv4', include_type : 'system')
dlib_dep = dependency('dlib-1', include_type : 'system')

libchmm_vision = library('chmm-vision', files('src/mouth_tracker.cc'),
  include_directories : libchmm_inc,
  link_with : libchmm,
  dependencies : [opencv_dep, dlib_dep, thread_dep],
  version : meson.project_version(),
  install : true)

libchmm_vision_dep = declare_dependency(
  link_with : libchmm_vision,
  include_directories : libchmm_inc)
