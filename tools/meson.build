chmm_features = executable('chmm-features', files('chmm-features.cc'),
  dependencies : [libchmm_dep, chmm_media_dep],
  install : true)
