#!/usr/bin/env bash
# Benchmarks, as commands (never timed tests). Prints tables of ratios measured in this run, medians
# over repeats, with the machine described. Usage: bench/run.sh [BUILD_DIR]   (default: build)
# GRID is read from $CHMM_GRID_DIR or ../shared/data/grid-s1.
#
# Always: MFCC, mouth tracking, Poisson blending; with a bundle, the conversion speed of every
# system and (when pocketsphinx_batch exists) the recognition pass against PocketSphinx.
# Opt-in (long): CHMM_BENCH_TRAIN=1 training (~30 min), CHMM_BENCH_NOISE=1 ACC in noise (~4 min),
# CHMM_BENCH_HOUR=1 an hour of speech through pcamouth (~5 min, plus ~10 min once to decode the
# audio), CHMM_BENCH_ANIMATE=1 animate.sh end to end (~10 min); CHMM_BENCH_ALL=1 turns all on.
# The bundle: $CHMM_BENCH_BUNDLE, else out/grid-s1.bundle (./quickstart.sh demo trains it), else
# the one the training benchmark trains in this run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BUILD="${1:-build}"
REPS="${CHMM_BENCH_REPS:-7}"
if [ "${CHMM_BENCH_ALL:-0}" = 1 ]; then
  CHMM_BENCH_TRAIN=1 CHMM_BENCH_NOISE=1 CHMM_BENCH_HOUR=1 CHMM_BENCH_ANIMATE=1
fi
GRID="${CHMM_GRID_DIR:-../shared/data/grid-s1}"
bundle="${CHMM_BENCH_BUNDLE:-out/grid-s1.bundle}"
# The front ends of the test split, computed once in this run (or kept in $CHMM_BENCH_FRONTEND_CACHE).
cache="${CHMM_BENCH_FRONTEND_CACHE:-}"
[ -x "$BUILD/bench/bench-mfcc" ] || { echo "bench/run.sh: $BUILD/bench/bench-mfcc not built (run ./quickstart.sh test first)" >&2; exit 1; }

echo "# Machine"
echo "- CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //') ($(nproc) cores)"
echo "- Kernel: $(uname -sr); compiler: $(c++ --version | head -n1)"
echo "- Date: $(date -u +%Y-%m-%dT%H:%MZ); commit: $(git rev-parse --short HEAD 2>/dev/null || echo none)"
echo

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
[ -n "$cache" ] || cache="$tmp/cache"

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
  echo
  echo "# Poisson blending (one core): time against cv::seamlessClone, difference from an exact solve"
  echo
  echo '```'
  "${pin[@]}" "$BUILD/bench/bench-poisson" --benchmark_repetitions="$REPS" \
    --benchmark_out="$tmp/poisson.json" --benchmark_out_format=json 2>/dev/null |
    awk '/^Mask|^Against|^  chmm|^  cv|^Median|^  mask/'
  echo '```'
  echo
fi

# Training (opt-in: about 30 minutes): chmm-train on the 800 training sentences with validation on
# val.txt, twice in this run: cold (a fresh front-end cache, so every sentence is decoded and
# tracked) and warm (the cache reused), both cores. Reported against the 10-minute budget of the
# models issue.
if [ "${CHMM_BENCH_TRAIN:-0}" = 1 ] && [ -x "$BUILD/tools/chmm-train" ]; then
  for run in cold warm; do
    # Wall time and peak memory of the child, without depending on GNU time being installed.
    python3 - "$tmp/train-$run.time" "$BUILD/tools/chmm-train" --data "$GRID" --list train.txt \
      --val val.txt --out "$tmp/bundle-$run" --cache "$tmp/train-cache" 2> "$tmp/train-$run.log" <<'PY'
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
  [ -d "$bundle" ] || bundle="$tmp/bundle-warm"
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

# The bundle's rows.
if [ ! -d "$bundle" ]; then
  echo
  echo "bench/run.sh: no bundle at $bundle: conversion, PocketSphinx, noise, hour and animate rows skipped" \
    "(set CHMM_BENCH_BUNDLE, run ./quickstart.sh demo, or CHMM_BENCH_TRAIN=1)" >&2
  exit 0
fi

# Conversion speed of every system: chmm-eval on the test split (the front ends cached in this run),
# the thread CPU time of the recognition pass and of each system's conversion, as x real time.
if [ -x "$BUILD/tools/chmm-eval" ]; then
  EVAL_REPS="${CHMM_BENCH_EVAL_REPS:-3}"
  for i in $(seq "$EVAL_REPS"); do
    "$BUILD/tools/chmm-eval" --data "$GRID" --list test.txt --bundle "$bundle" \
      --json "$tmp/eval-$i.json" --cache "$cache" > /dev/null 2> "$tmp/eval.log" ||
      { cat "$tmp/eval.log" >&2; exit 1; }
  done
  python3 - "$tmp" "$EVAL_REPS" <<'PY'
import json, statistics, sys
d, reps = sys.argv[1], int(sys.argv[2])
runs = [json.load(open(f"{d}/eval-{i}.json")) for i in range(1, reps + 1)]
audio = runs[0]["audio_seconds"]
rec = statistics.median(r["recognition_seconds"] for r in runs)
print()
print(f"# Conversion speed (chmm-eval, {runs[0]['sentences']} test sentences, {audio:.0f} s of audio,"
      " thread CPU)")
print()
print("| system | conversion CPU (s) | conversion x real time | with the recognition pass, x real time | ACC |")
print("|---|---|---|---|---|")
print(f"| recognition pass alone | {rec:.2f} | {audio / rec:.0f} x | | |")
for name in runs[0]["systems"]:
    cpu = statistics.median(r["systems"][name]["cpu_seconds"] for r in runs)
    print(f"| {name} | {cpu:.2f} | {audio / cpu:.0f} x | {audio / (cpu + rec):.0f} x | "
          f"{runs[0]['systems'][name]['acc']:.4f} |")
print()
print(f"medians over {reps} runs; a live stream needs more than 1 x on one core")
PY
fi

# The recognition pass against PocketSphinx's allphone decoder on the same test audio.
# PocketSphinx's default beams take about 20 s of CPU a sentence: one run by default
# (CHMM_BENCH_SPHINX_REPS), none with CHMM_BENCH_SPHINX=0.
if [ "${CHMM_BENCH_SPHINX:-1}" = 0 ]; then
  :
elif command -v pocketsphinx_batch >/dev/null && [ -x "$BUILD/tools/chmm-phones" ]; then
  echo
  CHMM_BENCH_REPS="${CHMM_BENCH_SPHINX_REPS:-1}" bench/pocketsphinx-bench.sh "$bundle" "$BUILD"
else
  echo "bench/run.sh: pocketsphinx_batch not installed (Debian package pocketsphinx): its row skipped" >&2
fi

# ACC of every system in white and babble noise (opt-in: about 4 minutes).
if [ "${CHMM_BENCH_NOISE:-0}" = 1 ]; then
  plots="${CHMM_BENCH_PLOTS:-$tmp/plots}"
  "$BUILD/tools/chmm-eval" --data "$GRID" --list test.txt --bundle "$bundle" --json "$tmp/noise.json" \
    --cache "$cache" --noise white,babble --snr 20,10,0 --plots "$plots" > /dev/null 2> "$tmp/noise.log" ||
    { cat "$tmp/noise.log" >&2; exit 1; }
  python3 - "$tmp/noise.json" "$plots" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
names = list(j["systems"])
print()
print(f"# ACC in noise (chmm-eval --noise white,babble --snr 20,10,0; {j['sentences']} test sentences;"
      " SNR over each whole sentence)")
print()
print("| noise | SNR (dB) | PER | " + " | ".join(names) + " |")
print("|---|---|---|" + "---|" * len(names))
print("| clean | | %.1f %% | " % (100 * j["phone_error_rate"]) +
      " | ".join("%.4f" % j["systems"][n]["acc"] for n in names) + " |")
for c in j["noise"]:
    print(f"| {c['noise']} | {c['snr_db']:.0f} | {100 * c['phone_error_rate']:.1f} % | " +
          " | ".join("%.4f" % c["systems"][n]["acc"] for n in names) + " |")
print()
goal = "ph-vi-chmm"
if goal in names:
    clean = j["systems"][goal]["acc"]
    for c in j["noise"]:
        if c["snr_db"] == 10:
            kept = c["systems"][goal]["acc"] / clean if clean else float("nan")
            print(f"- {goal} keeps {100 * kept:.0f} % of its clean ACC in {c['noise']} noise at 10 dB"
                  " (goal: at least 90 %)")
print(f"- plot: {sys.argv[2]}/noise.png; babble talkers: {', '.join(j.get('babble_talkers', []))}")
PY
fi

# An hour of speech through mfccextract ! chmmconvert ! pcamouth ! fakesink (opt-in).
if [ "${CHMM_BENCH_HOUR:-0}" = 1 ]; then
  echo
  echo "# An hour of speech through mfccextract ! chmmconvert ! pcamouth ! fakesink (bench/stream-hour.sh)"
  echo
  bench/stream-hour.sh "$bundle" "$BUILD" "${CHMM_BENCH_HOUR_SECONDS:-3600}"
fi

# animate.sh end to end against a plain decode + x264 of its background (opt-in: about 10 minutes
# with the 34 s clip; CHMM_BENCH_LONG_REPS=0 leaves that out).
if [ "${CHMM_BENCH_ANIMATE:-0}" = 1 ] && [ -f "$BUILD/plugins/libgstchmm.so" ]; then
  echo
  bench/animate-bench.sh "$bundle" "$BUILD" "$REPS"
fi
