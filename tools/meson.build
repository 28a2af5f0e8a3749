chmm_features = executable('chmm-features', files('chmm-features.cc'),
  dependencies : [libchmm_dep, chmm_media_dep],
  install : true)

chmm_track_stats = executable('chmm-track-stats', files('chmm-track-stats.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep],
  install : true)

chmm_appearance = executable('chmm-appearance', files('chmm-appearance.cc'),
  dependencies : [libchmm_dep, libchmm_vision_dep, chmm_media_dep, opencv_dep],
  install : true)
