#!/usr/bin/env bash
# pipelines/animate.sh end to end: the CPU time (user + sys of the whole process tree) of animating a
# GRID sentence's speech onto another sentence's video, against a plain decode + H.264 encode of the
# same background with the same x264enc settings, interleaved in one run, medians over REPEATS.
# Then one 34 s 1280x720 clip with its own audio, and each chain of the pipeline alone, to show
# where the time goes (docs/benchmarks.md).
# Usage: bench/animate-bench.sh [BUNDLE] [BUILD_DIR] [REPEATS]   (default: out/grid-s1.bundle, build, 5)
# GRID is read from $CHMM_GRID_DIR or ../shared/data/grid-s1; the long clip is
# weekly_address_34s.mp4 in $CHMM_CLIPS_DIR or ../shared/data/clips-dev (skipped when absent, or with
# CHMM_BENCH_LONG_REPS=0; default 3 repeats, about 90 s of CPU each, and one profile run, about
# 3 minutes).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BUNDLE="${1:-out/grid-s1.bundle}"
BUILD="${2:-build}"
REPS="${3:-5}"
LONG_REPS="${CHMM_BENCH_LONG_REPS:-3}"
GRID="${CHMM_GRID_DIR:-../shared/data/grid-s1}"
CLIPS="${CHMM_CLIPS_DIR:-../shared/data/clips-dev}"
me=bench/animate-bench.sh
[ -d "$BUNDLE" ] || { echo "$me: no bundle at $BUNDLE (./quickstart.sh demo trains out/grid-s1.bundle)" >&2; exit 1; }
[ -f "$BUILD/plugins/libgstchmm.so" ] || { echo "$me: $BUILD/plugins/libgstchmm.so not built" >&2; exit 1; }
[ -f "$GRID/splits/test.txt" ] || { echo "$me: no GRID test split at $GRID/splits/test.txt" >&2; exit 1; }
export GST_PLUGIN_PATH="$PWD/$BUILD/plugins"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# CPU seconds (user + sys) of a command and every process it waited for; its output goes to a log,
# shown if it fails.
cpu() {
  python3 - "$tmp/run.log" "$@" <<'PY'
import os, resource, subprocess, sys
log = open(sys.argv[1], "w")
status = subprocess.call(sys.argv[2:], stdout=log, stderr=subprocess.STDOUT)
r = resource.getrusage(resource.RUSAGE_CHILDREN)
if status != 0:
    log.close()
    sys.stderr.write(open(sys.argv[1]).read())
    sys.exit(f"exit status {status}: {' '.join(sys.argv[2:])}")
print(f"{r.ru_utime + r.ru_stime:.3f}")
PY
}
median() { python3 -c 'import statistics, sys; print(f"{statistics.median(float(x) for x in sys.argv[1:]):.2f}")' "$@"; }

a=$(grep -m1 -E '^[a-z0-9]+$' "$GRID/splits/test.txt")
b=$(grep -E '^[a-z0-9]+$' "$GRID/splits/test.txt" | sed -n 2p)
speech="$GRID/video/$a.mkv" face="$GRID/video/$b.mkv"
aac=voaacenc
gst-inspect-1.0 --exists voaacenc || aac=avenc_aac
# Interleaved, animate.sh then the plain encode of its background, REPS times; prints the row.
compare() {
  local name=$1 audio=$2 background=$3 reps=$4 seconds ma mp
  local -a an=() pl=()
  for _ in $(seq "$reps"); do
    an+=("$(cpu pipelines/animate.sh --audio "$audio" --background "$background" --bundle "$BUNDLE" \
      --out "$tmp/animated.mp4")")
    pl+=("$(cpu gst-launch-1.0 -q filesrc location="$background" ! decodebin3 ! videoconvert ! \
      video/x-raw,format=I420 ! x264enc ! mp4mux ! filesink location="$tmp/plain.mp4")")
  done
  seconds=$(gst-discoverer-1.0 "$tmp/animated.mp4" | sed -n 's/^ *Duration: //p' |
    awk -F: '{printf "%.2f", $1 * 3600 + $2 * 60 + $3}')
  ma=$(median "${an[@]}") mp=$(median "${pl[@]}")
  echo "| $name | $seconds | $ma | $mp | $(python3 -c "print(f'{$ma / $mp:.2f}')") | <= 1.3 |"
  echo "$name: animate.sh ${an[*]}; plain ${pl[*]}" >>"$tmp/raw.txt"
}

echo "# animate.sh end to end (CPU = user + sys of all processes, both cores free to use)"
echo
echo "- CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //') ($(nproc) cores), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "- Date: $(date -u +%Y-%m-%dT%H:%MZ); commit: $(git rev-parse --short HEAD 2>/dev/null || echo none); AAC: $aac; bundle: $BUNDLE"
echo
echo "| case | output (s) | animate.sh CPU (s) | plain decode + x264 CPU (s) | ratio | goal |"
echo "|---|---|---|---|---|---|"
compare "GRID $a speech onto $b (360x288, 25 fps)" "$speech" "$face" "$REPS"
long="$CLIPS/weekly_address_34s.mp4"
if [ "$LONG_REPS" -gt 0 ] && [ -f "$long" ]; then
  compare "weekly_address_34s with its own audio (1280x720, 30 fps)" "$long" "$long" "$LONG_REPS"
fi
echo
echo "medians over $REPS runs (the long clip: $LONG_REPS), interleaved; every run:"
sed 's/^/    /' "$tmp/raw.txt"
echo

# Each chain alone, medians of `reps` runs of each: where animate.sh's time goes. Differences of
# whole gst-launch-1.0 runs, so each part carries its own start-up only once.
profile() {
  local label=$1 speech=$2 face=$3 reps=$4 B="$BUNDLE" demux=qtdemux
  case "$speech" in *.mkv | *.webm) demux=matroskademux ;; esac
  : >"$tmp/stages.txt"
  stage() {
    local name=$1
    shift
    local -a t=()
    for _ in $(seq "$reps"); do t+=("$(cpu "$@")"); done
    echo "$name $(median "${t[@]}")" >>"$tmp/stages.txt"
  }
  local rgb=(filesrc location="$face" ! decodebin3 ! videoconvert ! video/x-raw,format=RGB)
  local mouth=(filesrc location="$speech" ! decodebin3 ! audioconvert ! audioresample ! mfccextract !
    chmmconvert bundle="$B" ! pcamouth bundle="$B")
  stage start gst-launch-1.0 -q fakesrc num-buffers=1 ! fakesink
  stage i420dec gst-launch-1.0 -q filesrc location="$face" ! decodebin3 ! fakesink
  stage decode gst-launch-1.0 -q "${rgb[@]}" ! fakesink
  stage track gst-launch-1.0 -q "${rgb[@]}" ! mouthtrack ! fakesink
  stage trackload gst-launch-1.0 -q videotestsrc num-buffers=1 ! video/x-raw,format=RGB ! mouthtrack ! fakesink
  stage audio gst-launch-1.0 -q "${mouth[@]}" ! fakesink
  stage audioload gst-launch-1.0 -q audiotestsrc num-buffers=1 ! audioconvert ! audioresample ! mfccextract ! \
    chmmconvert bundle="$B" ! pcamouth bundle="$B" ! fakesink
  stage features gst-launch-1.0 -q filesrc location="$speech" ! decodebin3 ! audioconvert ! audioresample ! \
    mfccextract ! fakesink
  stage aac gst-launch-1.0 -q filesrc location="$speech" ! decodebin3 ! audioconvert ! audioresample ! "$aac" ! fakesink
  stage audiodecode gst-launch-1.0 -q filesrc location="$speech" ! decodebin3 ! audioconvert ! fakesink
  stage audioonly gst-launch-1.0 -q filesrc location="$speech" ! "$demux" name=d d.audio_0 ! decodebin3 ! \
    audioconvert ! fakesink
  stage encode gst-launch-1.0 -q "${rgb[@]}" ! videoconvert ! video/x-raw,format=I420 ! x264enc ! mp4mux ! fakesink
  stage plain gst-launch-1.0 -q filesrc location="$face" ! decodebin3 ! videoconvert ! video/x-raw,format=I420 ! \
    x264enc ! mp4mux ! fakesink
  local blend=("${mouth[@]}" ! queue ! pb.mouth "${rgb[@]}" ! mouthtrack !
    queue max-size-time=0 max-size-buffers=0 max-size-bytes=268435456 ! pb.background
    poissonblend name=pb end-with=mouth ! fakesink)
  stage blend gst-launch-1.0 -q "${blend[@]}"
  stage inspect gst-inspect-1.0 poissonblend
  stage whole pipelines/animate.sh --audio "$speech" --background "$face" --bundle "$B" --out "$tmp/animated.mp4"
  # poissonblend's own log of each solver set-up (docs/elements/poissonblend.md, Solvers).
  GST_DEBUG=poissonblend:6 GST_DEBUG_NO_COLOR=1 gst-launch-1.0 -q "${blend[@]}" 2>&1 >/dev/null |
    sed -n 's/.*solver for a .*: \([0-9.]*\) ms$/\1/p' >"$tmp/setups.txt"

  python3 - "$tmp/stages.txt" "$tmp/setups.txt" "$reps" "$label" <<'PY'
import statistics, sys
s = {k: float(v) for k, v in (l.split() for l in open(sys.argv[1]))}
setups = [float(x) for x in open(sys.argv[2]).read().split()]
whole = s["whole"]
rows = [
    ("gst-launch-1.0 start-up (registry, fakesrc ! fakesink)", s["start"], "start"),
    ("background decode (I420)", s["i420dec"] - s["start"], "i420dec - start"),
    ("videoconvert I420 to RGB (mouthtrack, poissonblend)", s["decode"] - s["i420dec"], "decode - i420dec"),
    ("mouthtrack: loading dlib's models", s["trackload"] - s["start"], "trackload - start"),
    ("mouthtrack: tracking", s["track"] - s["decode"] - (s["trackload"] - s["start"]),
     "track - decode - (trackload - start)"),
    ("audio decode", s["audioonly"] - s["start"], "audioonly - start"),
    ("the audio file's video, decoded by its decodebin3 and dropped", s["audiodecode"] - s["audioonly"],
     "audiodecode - audioonly"),
    ("mfccextract", s["features"] - s["audiodecode"], "features - audiodecode"),
    ("chmmconvert + pcamouth: loading the bundle (each element loads it)", s["audioload"] - s["start"],
     "audioload - start"),
    ("chmmconvert + pcamouth: conversion and rendering",
     s["audio"] - s["features"] - (s["audioload"] - s["start"]), "audio - features - (audioload - start)"),
    ("poissonblend", s["blend"] - s["track"] - s["audio"] + s["start"], "blend - track - audio + start"),
    ("AAC encoding", s["aac"] - s["audiodecode"], "aac - audiodecode"),
    ("videoconvert RGB to I420 (x264enc)", (s["encode"] - s["decode"]) - (s["plain"] - s["i420dec"]),
     "(encode - decode) - (plain - i420dec)"),
    ("x264enc + mp4mux", s["plain"] - s["i420dec"], "plain - i420dec"),
    ("animate.sh's two gst-inspect-1.0 checks", 2 * s["inspect"], "2 x inspect"),
]
print(f"# Where animate.sh's CPU goes: {sys.argv[4]} (each chain alone, medians of {sys.argv[3]} runs)")
print()
print("| part | CPU (s) | share of animate.sh | measured as |")
print("|---|---|---|---|")
for name, v, how in rows:
    print(f"| {name} | {v:.2f} | {100 * v / whole:.0f} % | {how} |")
total = sum(v for _, v, _ in rows)
print(f"| sum of the parts | {total:.2f} | {100 * total / whole:.0f} % | |")
print(f"| animate.sh, whole | {whole:.2f} | 100 % | whole |")
print()
if setups:
    print(f"poissonblend's solver set-ups (GST_DEBUG=poissonblend:6): {len(setups)}, "
          f"{sum(setups) / 1000:.2f} s in all, median {statistics.median(setups):.2f} ms")
print("raw medians (s): " + ", ".join(f"{k} {v:.2f}" for k, v in s.items()))
print()
PY
}
profile "GRID $a speech onto $b" "$speech" "$face" "$REPS"
if [ "$LONG_REPS" -gt 0 ] && [ -f "$long" ]; then
  profile "weekly_address_34s with its own audio" "$long" "$long" 1
fi

# The same run sampled by perf where it is installed and allowed: the libraries and the functions.
if command -v perf >/dev/null &&
  perf record -q -F 999 -o "$tmp/perf.data" -- pipelines/animate.sh --audio "$speech" \
    --background "$face" --bundle "$BUNDLE" --out "$tmp/animated.mp4" >/dev/null 2>&1; then
  echo
  echo "# perf record of animate.sh, GRID $a speech onto $b: samples by library (>= 1 %) and function (>= 2 %)"
  echo
  echo '```'
  perf report -i "$tmp/perf.data" --no-children --sort dso --stdio --percent-limit 1 2>/dev/null | grep '%'
  echo
  perf report -i "$tmp/perf.data" --no-children --sort dso,sym --stdio --percent-limit 2 2>/dev/null |
    grep '%' | cut -c1-150
  echo '```'
fi
