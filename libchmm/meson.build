# libchmm: the science. Eigen and the standard library only; no GStreamer.
libchmm_inc = include_directories('include')

libchmm_sources = files(
  'src/mfcc.cc',
  'src/htk.cc',
  'src/corpus.cc',
  'src/fileutil.cc',
)

libchmm = library('chmm', libchmm_sources,
  include_directories : libchmm_inc,
  dependencies : [eigen_dep],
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
