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
