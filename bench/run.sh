#!/usr/bin/env bash
# Benchmarks, as commands (never timed tests). Prints tables of ratios measured in this run, medians
# over repeats, with the machine described. Usage: bench/run.sh [BUILD_DIR]   (default: build)
# GRID is read from $CHMM_GRID_DIR or ../shared/data/grid-s1.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BUILD="${1:-build}"
REPS="${CHMM_BENCH_REPS:-7}"
[ -x "$BUILD/bench/bench-mfcc" ] || { echo "bench/run.sh: $BUILD/bench/bench-mfcc not built (run ./quickstart.sh test first)" >&2; exit 1; }

echo "# Machine"
echo "- CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //') ($(nproc) cores)"
echo "- Kernel: $(uname -sr); compiler: $(c++ --version | head -n1)"
echo "- Date: $(date -u +%Y-%m-%dT%H:%MZ); commit: $(git rev-parse --short HEAD 2>/dev/null || echo none)"
echo

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# One core: pin to CPU 0 where taskset exists.
pin=()
command -v taskset >/dev/null && pin=(taskset -c 0)

"${pin[@]}" "$BUILD/bench/bench-mfcc" --benchmark_repetitions="$REPS" \
  --benchmark_format=json --benchmark_out="$tmp/mfcc.json" --benchmark_out_format=json >/dev/null

python3 - "$tmp/mfcc.json" "$REPS" <<'PY'
import json, statistics, sys
data = json.load(open(sys.argv[1]))
rows = {}
for b in data["benchmarks"]:
    if b.get("run_type") != "iteration":
        continue
    rows.setdefault(b["run_name"], []).append(b)
print("# MFCC front end (one core), x real time = seconds of audio per second of wall time")
print()
print("| benchmark | audio per run (s) | median ms per run | median x real time | goal |")
print("|---|---|---|---|---|")
audio = None
for name, runs in rows.items():
    ms = statistics.median(r["real_time"] for r in runs)
    x = statistics.median(r["x_realtime"] for r in runs)
    audio = runs[0].get("audio_s", audio)
    print(f"| {name} | {audio:.1f} | {ms:.1f} | {x:.0f} x | >= 500 x |")
print()
print(f"medians over {sys.argv[2]} repetitions")
PY

# Mouth tracking: CPU per frame of chmm-track-stats on the first 10 test sentences, against the 40 ms
# a 25 fps frame lasts (x real time).
if [ -x "$BUILD/tools/chmm-track-stats" ]; then
  GRID="${CHMM_GRID_DIR:-../shared/data/grid-s1}"
  head -n 10 "$GRID/splits/test.txt" > "$tmp/track.txt"
  for i in 1 2 3; do
    "${pin[@]}" "$BUILD/tools/chmm-track-stats" --data "$GRID" --list "$tmp/track.txt" | awk '/^overall/ {print $NF}'
  done > "$tmp/track.ms"
  python3 - "$tmp/track.ms" <<'PY'
import statistics, sys
ms = [float(x) for x in open(sys.argv[1]).read().split()]
m = statistics.median(ms)
print()
print("# Mouth tracking (chmm-track-stats, one core, 10 GRID test sentences, 750 frames of 360x288)")
print()
print("| median CPU ms per frame | x real time at 25 fps |")
print("|---|---|")
print(f"| {m:.2f} | {40.0 / m:.1f} x |")
print()
print(f"median of {len(ms)} runs")
PY
fi

# Poisson blending (Sec. 6): chmm::PoissonSolver against cv::seamlessClone on the same 360x288 frame,
# 64x48 patch and elliptical masks, one core, and both against an exact sparse solve.
if [ -x "$BUILD/bench/bench-poisson" ]; then
  echo "# Poisson blending (one core): time against cv::seamlessClone, difference from an exact solve"
  echo
  echo '```'
  "${pin[@]}" "$BUILD/bench/bench-poisson" --benchmark_repetitions="$REPS" \
    --benchmark_out="$tmp/poisson.json" --benchmark_out_format=json 2>/dev/null |
    awk '/^Mask|^Against|^  chmm|^  cv|^Median|^  mask/'
  echo '```'
  echo
fi

# Training (opt-in: about 15 minutes): chmm-train on the 800 training sentences with validation on
# val.txt, twice in this run: cold (a fresh front-end cache, so every sentence is decoded and
# tracked) and warm (the cache reused), both cores. Reported against the 10-minute budget of the
# models issue.
if [ "${CHMM_BENCH_TRAIN:-0}" = 1 ] && [ -x "$BUILD/tools/chmm-train" ]; then
  GRID="${CHMM_GRID_DIR:-../shared/data/grid-s1}"
  for run in cold warm; do
    # Wall time and peak memory of the child, without depending on GNU time being installed.
    python3 - "$tmp/train-$run.time" "$BUILD/tools/chmm-train" --data "$GRID" --list train.txt \
      --val val.txt --out "$tmp/bundle-$run" --cache "$tmp/cache" 2> "$tmp/train-$run.log" <<'PY'
import resource, subprocess, sys, time
start = time.time()
status = subprocess.call(sys.argv[2:])
wall = time.time() - start
rss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
open(sys.argv[1], "w").write(f"{wall} {rss_kb}\n")
sys.exit(status)
PY
    cp "$tmp/bundle-$run/training.json" "$tmp/train-$run.json"
  done
  python3 - "$tmp" <<'PY'
import json, sys
d = sys.argv[1]
print()
print("# Training (chmm-train, 800 train sentences, 50 validation, both cores)")
print()
print("| run | front ends (s) | models (s) | wall total (s) | peak RSS (MB) | total / 600 s budget |")
print("|---|---|---|---|---|---|")
for run in ("cold", "warm"):
    j = json.load(open(f"{d}/train-{run}.json"))
    wall, rss = open(f"{d}/train-{run}.time").read().split()
    print(f"| {run} | {j['front_end_seconds']:.0f} | {j['model_seconds']:.0f} | {float(wall):.0f} | "
          f"{int(rss) / 1024:.0f} | {float(wall) / 600:.2f} |")
j = json.load(open(f"{d}/train-warm.json"))
print()
print("| model | seconds (warm run) | components a state (audio / visual) | log-likelihood per frame, first -> last iteration | non-decreasing |")
print("|---|---|---|---|---|")
for group in ("single_modality", "systems"):
    for name, r in j[group].items():
        ll = r["log_likelihood"]
        mono = all(b >= a for a, b in zip(ll, ll[1:]))
        print(f"| {name} | {r['seconds']:.0f} | {r['audio_components']} / {r['visual_components']} | "
              f"{ll[0]:.2f} -> {ll[-1]:.2f} ({len(ll)}) | {'yes' if mono else 'NO'} |")
PY
fi

# animate.sh end to end against a plain decode + x264 of its background (opt-in: about 10 minutes
# with the 34 s clip; CHMM_BENCH_LONG_REPS=0 leaves that out). Needs a bundle: $CHMM_BENCH_BUNDLE,
# else out/grid-s1.bundle (./quickstart.sh demo trains it).
if [ "${CHMM_BENCH_ANIMATE:-0}" = 1 ] && [ -f "$BUILD/plugins/libgstchmm.so" ]; then
  bundle="${CHMM_BENCH_BUNDLE:-out/grid-s1.bundle}"
  if [ -d "$bundle" ]; then
    echo
    bench/animate-bench.sh "$bundle" "$BUILD" "$REPS"
  else
    echo "bench/run.sh: no bundle at $bundle for the animate.sh benchmark (set CHMM_BENCH_BUNDLE)" >&2
  fi
fi
