#!/usr/bin/env bash
# An hour of speech through mfccextract ! chmmconvert ! fakesink: CPU time as x real time and the
# peak resident memory, to show that the segmenting keeps memory bounded (docs/conversion.md).
# Usage: bench/stream-hour.sh BUNDLE [BUILD_DIR] [SECONDS]   (default: build, 3600)
# The audio is GRID sentences ($CHMM_GRID_DIR or ../shared/data/grid-s1) decoded once and repeated
# until SECONDS; the WAV is kept in $CHMM_BENCH_CACHE (default /tmp/chmm-bench) for the next run.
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
wav="$CACHE/speech-$SECONDS_WANTED.wav"
if [ ! -f "$wav" ]; then
  parts=$(mktemp -d)
  trap 'rm -rf "$parts"' EXIT
  n=0
  for f in $(ls "$GRID"/video/*.mkv | head -400); do
    gst-launch-1.0 -q filesrc location="$f" ! decodebin3 ! audioconvert ! audioresample ! \
      audio/x-raw,format=S16LE,rate=16000,channels=1 ! filesink location="$parts/$(printf %05d $n).raw" >/dev/null
    n=$((n + 1))
  done
  python3 - "$parts" "$wav.tmp" "$SECONDS_WANTED" <<'PY'
import glob, sys, wave
parts, out_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
data = b"".join(open(p, "rb").read() for p in sorted(glob.glob(parts + "/*.raw")))
want = int(seconds * 16000) * 2
out = (data * (want // len(data) + 1))[:want]
with wave.open(out_path, "wb") as w:
    w.setnchannels(1); w.setsampwidth(2); w.setframerate(16000); w.writeframes(out)
PY
  mv "$wav.tmp" "$wav"
fi
log=$(mktemp)
GST_PLUGIN_PATH="$PWD/$BUILD/plugins" /usr/bin/time -v gst-launch-1.0 -q filesrc location="$wav" ! \
  wavparse ! audioconvert ! audioresample ! mfccextract ! chmmconvert bundle="$BUNDLE" ! fakesink \
  2> "$log" >/dev/null || { cat "$log" >&2; exit 1; }
python3 - "$log" "$SECONDS_WANTED" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
audio = float(sys.argv[2])
user = float(re.search(r"User time \(seconds\): ([0-9.]+)", text).group(1))
system = float(re.search(r"System time \(seconds\): ([0-9.]+)", text).group(1))
rss = int(re.search(r"Maximum resident set size \(kbytes\): ([0-9]+)", text).group(1))
print("| audio (s) | CPU (s) | x real time (CPU) | peak RSS (MB) | goal (#7) |")
print("|---|---|---|---|---|")
print(f"| {audio:.0f} | {user + system:.1f} | {audio / (user + system):.1f} | {rss / 1024:.0f} | <= 300 MB |")
PY
rm -f "$log"
