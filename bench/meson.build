# Benchmarks are commands, never timed tests: `bench/run.sh` runs them and prints the ratios.
benchmark_dep = dependency('benchmark', required : get_option('benchmarks'))
if benchmark_dep.found()
  bench_mfcc = executable('bench-mfcc', files('bench_mfcc.cc'),
    dependencies : [libchmm_dep, chmm_media_dep, benchmark_dep],
    cpp_args : ['-DCHMM_DEFAULT_GRID_DIR="' + default_grid_dir + '"'])
  # Seamless cloning against cv::seamlessClone (opencv_dep from libchmm/meson.build).
  bench_poisson = executable('bench-poisson', files('bench_poisson.cc'),
    dependencies : [libchmm_dep, opencv_dep, benchmark_dep])
endif
