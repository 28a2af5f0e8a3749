chmm_features = executable('chmm-features', files('chmm-features.cc'),
  dependencies : [libchmm_dep, chmm_media_dep],
  install : true)

chmm_track_stats = executable('chmm-track-stats', files('chmm-track-stats.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep],
  install : true)

chmm_appearance = executable('chmm-appearance', files('chmm-appearance.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep, opencv_dep],
  install : true)

# The front ends over whole files (MFCC + mouth crops, cached), for the training and evaluation tools.
chmm_frontend = static_library('chmm-frontend', files('frontend.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep])
chmm_frontend_dep = declare_dependency(link_with : chmm_frontend,
  include_directories : include_directories('.'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep])

# Line plots as PNG images (OpenCV only), for the tools' figures.
chmm_plot = static_library('chmm-plot', files('plot.cc'),
  dependencies : [opencv_dep])
chmm_plot_dep = declare_dependency(link_with : chmm_plot,
  include_directories : include_directories('.'),
  dependencies : [opencv_dep])

chmm_train = executable('chmm-train', files('chmm-train.cc'),
  dependencies : [chmm_frontend_dep, thread_dep],
  install : true)

chmm_eval = executable('chmm-eval', files('chmm-eval.cc'),
  dependencies : [chmm_frontend_dep, chmm_plot_dep, thread_dep],
  install : true)

chmm_convert = executable('chmm-convert', files('chmm-convert.cc'),
  dependencies : [libchmm_dep, chmm_media_dep],
  install : true)

chmm_mouth_compare = executable('chmm-mouth-compare', files('chmm-mouth-compare.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep],
  install : true)

# Phone recognition scored on a GRID folder, ours or another recogniser's output (bench/pocketsphinx-bench.sh).
chmm_phones = executable('chmm-phones', files('chmm-phones.cc'),
  dependencies : [libchmm_dep, chmm_media_dep],
  install : true)
