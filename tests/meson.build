# `meson test` runs everything. GRID tests read $CHMM_GRID_DIR or ../shared/data/grid-s1 beside the
# checkout; without it they skip with a message, except under CI=true where its absence fails.
gtest_dep = dependency('gtest', main : false, required : get_option('tests'))
gstcheck_dep = dependency('gstreamer-check-1.0', version : gst_req, required : get_option('tests'))
gstapp_check_dep = gstapp_dep

test_util = static_library('chmm-testutil', files('testutil.cc'),
  dependencies : [gtest_dep, libchmm_dep])
test_util_dep = declare_dependency(link_with : test_util,
  include_directories : include_directories('.'),
  dependencies : [gtest_dep, libchmm_dep])

base_env = environment()
base_env.set('CHMM_SOURCE_DIR', meson.project_source_root())
base_env.set('CHMM_BUILD_DIR', meson.project_build_root())
base_env.set('CHMM_DEFAULT_GRID_DIR', default_grid_dir)
base_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-system.bin')

# Element tests see only the plugin built here: no system plugins, a private registry.
gst_env = environment()
gst_env.set('CHMM_SOURCE_DIR', meson.project_source_root())
gst_env.set('CHMM_DEFAULT_GRID_DIR', default_grid_dir)
gst_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', '')
gst_env.set('GST_PLUGIN_PATH_1_0', plugin_build_dir)
gst_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-build.bin')

# Pure libchmm tests.
foreach t : ['mfcc', 'htk', 'alignment', 'appearance', 'units', 'gmm', 'inference', 'av_model', 'bundle', 'conversion', 'recognizer', 'mouth_renderer', 'poisson', 'jaw', 'noise']
  exe = executable('test-' + t, files('test_' + t + '.cc'),
    dependencies : [test_util_dep, dependency('gtest', main : true)])
  test(t, exe, env : base_env, protocol : 'gtest', timeout : 120)
endforeach

# Tests that decode real files (GRID, generated media) through the system's GStreamer plugins.
foreach t : ['corpus', 'chmm_features']
  exe = executable('test-' + t, files('test_' + t + '.cc'),
    dependencies : [test_util_dep, chmm_media_dep, dependency('gtest', main : true)],
    cpp_args : ['-DCHMM_FEATURES_EXE="' + chmm_features.full_path() + '"'])
  test(t, exe, env : base_env, protocol : 'gtest', timeout : 300, depends : [chmm_features])
endforeach

# Element tests: GstHarness inside GoogleTest, with gst_test_main.cc's main (gst_init, and a GLib
# CRITICAL or WARNING fails the test) and only this build's plugin (gst_env).
gst_test_lib = static_library('chmm-gsttest', files('gst_test_main.cc'),
  dependencies : [gtest_dep, gst_dep, gstcheck_dep])
gst_test_dep = declare_dependency(link_with : gst_test_lib,
  include_directories : include_directories('.'),
  dependencies : [gtest_dep, gst_dep, gstcheck_dep])

exe = executable('test-mfccextract', files('test_mfccextract.cc'),
  dependencies : [gst_test_dep, gstaudio_dep, libchmm_dep],
  cpp_args : ['-DCHMM_PLUGIN_BUILD_DIR="' + plugin_build_dir + '"'])
test('mfccextract', exe, env : gst_env, protocol : 'gtest', timeout : 120, depends : [chmm_plugin])

# chmmconvert on a synthetic bundle the test writes; the viseme meta's code is compiled in too, to
# read the metas through its public functions.
exe = executable('test-chmmconvert', files('test_chmmconvert.cc', '../plugins/gstchmmmeta.cpp'),
  include_directories : include_directories('../plugins'),
  dependencies : [gst_test_dep, libchmm_dep, test_util_dep],
  cpp_args : ['-DCHMM_PLUGIN_BUILD_DIR="' + plugin_build_dir + '"'])
test('chmmconvert', exe, env : gst_env, protocol : 'gtest', timeout : 300, depends : [chmm_plugin])

# pcamouth on synthetic bundles the test writes (15 x 10 mouths, rows padded to the stride).
exe = executable('test-pcamouth', files('test_pcamouth.cc', '../plugins/gstchmmmeta.cpp'),
  include_directories : include_directories('../plugins'),
  dependencies : [gst_test_dep, gstvideo_dep, libchmm_dep, test_util_dep],
  cpp_args : ['-DCHMM_PLUGIN_BUILD_DIR="' + plugin_build_dir + '"'])
test('pcamouth', exe, env : gst_env, protocol : 'gtest', timeout : 300, depends : [chmm_plugin])

# poissonblend through two harnesses on one element: synthetic 361 x 287 backgrounds (rows padded
# to the stride) and 15 x 10 mouths, mouthtrack's ROI meta attached by the test.
exe = executable('test-poissonblend', files('test_poissonblend.cc'),
  dependencies : [gst_test_dep, gstvideo_dep])
test('poissonblend', exe, env : gst_env, protocol : 'gtest', timeout : 120, depends : [chmm_plugin])

# chmmtalkinghead, the player bin, on GRID sentences with a small bundle trained in the suite's
# set-up. Its pipelines decode files and use the bin's system elements (audioconvert, queue,
# videoconvert), so besides the build's plugin it needs the system's: its own env and registry,
# the build dir first. The test checks that the chmm plugin still comes from the build.
talkinghead_env = environment()
talkinghead_env.set('CHMM_SOURCE_DIR', meson.project_source_root())
talkinghead_env.set('CHMM_DEFAULT_GRID_DIR', default_grid_dir)
talkinghead_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', '')
talkinghead_env.set('GST_PLUGIN_PATH_1_0',
  plugin_build_dir + ':' + gst_dep.get_variable(pkgconfig : 'pluginsdir'))
talkinghead_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-talkinghead.bin')
exe = executable('test-chmmtalkinghead', files('test_chmmtalkinghead.cc'),
  dependencies : [gst_test_dep, gstvideo_dep, test_util_dep],
  cpp_args : ['-DCHMM_PLUGIN_BUILD_DIR="' + plugin_build_dir + '"',
              '-DCHMM_TRAIN_EXE="' + chmm_train.full_path() + '"'])
test('chmmtalkinghead', exe, env : talkinghead_env, protocol : 'gtest', timeout : 600,
  depends : [chmm_plugin, chmm_train])

# chmm-features against the independent numpy implementation of the HTK definitions, on GRID's test
# split (the issue's acceptance figures: correlation > 0.995, MAE < 5 % of std, frames within 2).
python3_prog = find_program('/usr/bin/python3', 'python3')
test('mfcc_reference', python3_prog,
  args : [files('reference/compare_mfcc.py'), '--data', 'auto', '--list', 'test.txt', '--limit', '20',
          '--features-exe', chmm_features.full_path()],
  env : base_env, depends : [chmm_features], timeout : 600)

# The mouth tracker (chmm-vision) on GRID and on other people's clips (test use only, never in the
# tree: ../shared/data/clips-dev or $CHMM_CLIPS_DIR), frames decoded through the system's plugins.
default_clips_dir = meson.project_source_root() / '..' / 'shared' / 'data' / 'clips-dev'
exe = executable('test-mouth-tracker', files('test_mouth_tracker.cc'),
  dependencies : [test_util_dep, libchmm_vision_dep, chmm_media_dep, opencv_dep,
                  dependency('gtest', main : true)],
  cpp_args : ['-DCHMM_DEFAULT_CLIPS_DIR="' + default_clips_dir + '"'])
test('mouth_tracker', exe, env : base_env, protocol : 'gtest', timeout : 300)

# mouthtrack through GstHarness. The test decodes GRID frames itself (chmm-media, before any
# harness), so besides the build's plugin it needs the system's decoders: its own env and registry,
# the build dir first. The test checks that the chmm plugin still comes from the build.
gst_media_env = environment()
gst_media_env.set('CHMM_SOURCE_DIR', meson.project_source_root())
gst_media_env.set('CHMM_DEFAULT_GRID_DIR', default_grid_dir)
gst_media_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', '')
gst_media_env.set('GST_PLUGIN_PATH_1_0',
  plugin_build_dir + ':' + gst_dep.get_variable(pkgconfig : 'pluginsdir'))
gst_media_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-media.bin')
exe = executable('test-mouthtrack', files('test_mouthtrack.cc'),
  dependencies : [gst_test_dep, gstvideo_dep, libchmm_dep, libchmm_vision_dep, chmm_media_dep,
                  test_util_dep],
  cpp_args : ['-DCHMM_PLUGIN_BUILD_DIR="' + plugin_build_dir + '"'])
test('mouthtrack', exe, env : gst_media_env, protocol : 'gtest', timeout : 300,
  depends : [chmm_plugin])

exe = executable('test-chmm-appearance', files('test_chmm_appearance.cc'),
  dependencies : [test_util_dep, dependency('gtest', main : true)],
  cpp_args : ['-DCHMM_APPEARANCE_EXE="' + chmm_appearance.full_path() + '"'])
test('chmm_appearance', exe, env : base_env, protocol : 'gtest', timeout : 300, depends : [chmm_appearance])

# The tools' line plots (tools/plot.h): layout, colours, ticks, broken lines, write errors.
exe = executable('test-plot', files('test_plot.cc'),
  dependencies : [chmm_plot_dep, dependency('gtest', main : true)])
test('plot', exe, env : base_env, protocol : 'gtest', timeout : 60)

# chmm-train on a few GRID sentences: the bundle, training.json, the cache, errors.
exe = executable('test-chmm-train', files('test_chmm_train.cc'),
  dependencies : [test_util_dep, dependency('gtest', main : true)],
  cpp_args : ['-DCHMM_TRAIN_EXE="' + chmm_train.full_path() + '"'])
test('chmm_train', exe, env : base_env, protocol : 'gtest', timeout : 600, depends : [chmm_train])

# chmm-eval and chmm-convert on a small bundle trained from GRID in the suite's set-up.
exe = executable('test-chmm-eval', files('test_chmm_eval.cc'),
  dependencies : [test_util_dep, dependency('gtest', main : true)],
  cpp_args : ['-DCHMM_TRAIN_EXE="' + chmm_train.full_path() + '"',
              '-DCHMM_EVAL_EXE="' + chmm_eval.full_path() + '"',
              '-DCHMM_CONVERT_EXE="' + chmm_convert.full_path() + '"',
              '-DCHMM_FEATURES_EXE="' + chmm_features.full_path() + '"'])
test('chmm_eval', exe, env : base_env, protocol : 'gtest', timeout : 600,
  depends : [chmm_train, chmm_eval, chmm_convert, chmm_features])

# chmm-phones: hand-written hypotheses scored against GRID's phones, and the recogniser on a small
# bundle (recognition model and ph-hmm) trained from GRID in the suite's set-up.
exe = executable('test-chmm-phones', files('test_chmm_phones.cc'),
  dependencies : [test_util_dep, chmm_media_dep, dependency('gtest', main : true)],
  cpp_args : ['-DCHMM_TRAIN_EXE="' + chmm_train.full_path() + '"',
              '-DCHMM_PHONES_EXE="' + chmm_phones.full_path() + '"'])
test('chmm_phones', exe, env : base_env, protocol : 'gtest', timeout : 600,
  depends : [chmm_train, chmm_phones])

# pipelines/animate.sh end to end on a small bundle trained from GRID in the suite's set-up: the
# script runs gst-launch-1.0 with the system's plugins and this build's (GST_PLUGIN_PATH), and the
# test reads the MP4s back through the same registry (a private one).
gstpbutils_dep = dependency('gstreamer-pbutils-1.0', version : gst_req, required : get_option('tests'))
animate_env = environment()
animate_env.set('CHMM_SOURCE_DIR', meson.project_source_root())
animate_env.set('CHMM_DEFAULT_GRID_DIR', default_grid_dir)
animate_env.set('GST_PLUGIN_PATH', plugin_build_dir)
animate_env.set('GST_PLUGIN_PATH_1_0', plugin_build_dir)
animate_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-animate.bin')
exe = executable('test-animate', files('test_animate.cc'),
  dependencies : [gst_test_dep, gstapp_dep, gstaudio_dep, gstvideo_dep, gstpbutils_dep, test_util_dep],
  cpp_args : ['-DCHMM_TRAIN_EXE="' + chmm_train.full_path() + '"',
              '-DCHMM_ANIMATE_SH="' + meson.project_source_root() / 'pipelines' / 'animate.sh' + '"'])
test('animate', exe, env : animate_env, protocol : 'gtest', timeout : 900,
  depends : [chmm_train, chmm_plugin])
