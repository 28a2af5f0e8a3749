#!/usr/bin/env bash
# An hour of speech through mfccextract ! chmmconvert ! pcamouth ! fakesink: CPU time as x real
# time and the peak resident memory, to show that the segmenting keeps memory bounded
# (docs/conversion.md). pcamouth renders every frame with the bundle's defaults (jaw selection on
# when the bundle has candidates).
# Usage: bench/stream-hour.sh BUNDLE [BUILD_DIR] [SECONDS]   (default: build, 3600)
# The audio is 400 GRID sentences ($CHMM_GRID_DIR or ../shared/data/grid-s1) decoded once and
# repeated until SECONDS; the decoded audio is kept in $CHMM_BENCH_CACHE (default /tmp/chmm-bench).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BUNDLE="${1:?usage: bench/stream-hour.sh BUNDLE [BUILD_DIR] [SECONDS]}"
BUILD="${2:-build}"
SECONDS_WANTED="${3:-3600}"
GRID="${CHMM_GRID_DIR:-../shared/data/grid-s1}"
CACHE="${CHMM_BENCH_CACHE:-/tmp/chmm-bench}"
[ -d "$BUNDLE" ] || { echo "bench/stream-hour.sh: no bundle at $BUNDLE (make one with chmm-train)" >&2; exit 1; }
[ -f "$BUILD/plugins/libgstchmm.so" ] || { echo "bench/stream-hour.sh: $BUILD/plugins/libgstchmm.so not built" >&2; exit 1; }
mkdir -p "$CACHE"
# The 400 sentences are decoded once into one raw file, which every length reuses.
base="$CACHE/grid-400.raw"
if [ ! -f "$base" ]; then
  parts=$(mktemp -d)
  trap 'rm -rf "$parts"' EXIT
  n=0
  for f in $(ls "$GRID"/video/*.mkv | head -400); do
    gst-launch-1.0 -q filesrc location="$f" ! decodebin3 ! audioconvert ! audioresample ! \
      audio/x-raw,format=S16LE,rate=16000,channels=1 ! filesink location="$parts/$(printf %05d $n).raw" >/dev/null
    n=$((n + 1))
  done
  [ "$n" -gt 0 ] || { echo "bench/stream-hour.sh: no video in $GRID/video" >&2; exit 1; }
  cat "$parts"/*.raw > "$base.tmp"
  mv "$base.tmp" "$base"
fi
wav="$CACHE/speech-$SECONDS_WANTED.wav"
if [ ! -f "$wav" ]; then
  python3 - "$base" "$wav.tmp" "$SECONDS_WANTED" <<'PY'
import sys, wave
base, out_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
data = open(base, "rb").read()
want = int(seconds * 16000) * 2
out = (data * (want // len(data) + 1))[:want]
with wave.open(out_path, "wb") as w:
    w.setnchannels(1); w.setsampwidth(2); w.setframerate(16000); w.writeframes(out)
PY
  mv "$wav.tmp" "$wav"
fi
# CPU and peak memory of the child without depending on GNU time being installed.
python3 - "$SECONDS_WANTED" "$PWD/$BUILD/plugins" "$wav" "$BUNDLE" <<'PY'
import os, resource, subprocess, sys
audio, plugins, wav, bundle = float(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
env = dict(os.environ, GST_PLUGIN_PATH=plugins)
cmd = ["gst-launch-1.0", "-q", "filesrc", f"location={wav}", "!", "wavparse", "!", "audioconvert", "!",
       "audioresample", "!", "mfccextract", "!", "chmmconvert", f"bundle={bundle}", "!", "pcamouth",
       f"bundle={bundle}", "!", "fakesink"]
run = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
if run.returncode != 0:
    sys.exit(f"bench/stream-hour.sh: the pipeline failed: {run.stderr.strip()}")
use = resource.getrusage(resource.RUSAGE_CHILDREN)
cpu = use.ru_utime + use.ru_stime
print("| audio (s) | CPU (s) | x real time (CPU) | peak RSS (MB) | goal (#7) |")
print("|---|---|---|---|---|")
print(f"| {audio:.0f} | {cpu:.1f} | {audio / cpu:.1f} | {use.ru_maxrss / 1024:.0f} | <= 300 MB |")
PY
