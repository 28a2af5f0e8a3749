#!/usr/bin/env bash
# Quick start for a fresh Debian 12 machine. Two commands (see README.md):
#   ./quickstart.sh demo [GRID_DIR]   set up, build, run the main job
#   ./quickstart.sh test              set up, build, run the whole test suite
# Both install the Debian packages they need (apt-get, as root or through sudo), configure and build
# incrementally, so a second run only does what changed.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

PACKAGES=(
  g++ pkg-config meson ninja-build python3 python3-numpy pocketsphinx pocketsphinx-en-us
  libeigen3-dev libgtest-dev libbenchmark-dev libopencv-dev opencv-data libdlib-dev libdlib-data
  libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev gstreamer1.0-tools
  gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-plugins-bad
  gstreamer1.0-plugins-ugly gstreamer1.0-libav gstreamer1.0-plugins-base-apps
)
BUILD=build

say() { printf '== %s\n' "$*"; }

ensure_packages() {
  local missing=()
  for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}\n' "$p" 2>/dev/null | grep -q '^install ok installed$' || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  say "installing Debian packages: ${missing[*]}"
  local sudo=()
  [ "$(id -u)" -eq 0 ] || sudo=(sudo)
  "${sudo[@]}" apt-get update -q
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
}

build() {
  local werror=false
  [ "${CI:-}" = true ] && werror=true
  if [ ! -f "$BUILD/build.ninja" ]; then
    say "configuring $BUILD/"
    meson setup "$BUILD" -Dwerror=$werror
  elif [ "$(meson introspect "$BUILD" --buildoptions | python3 -c 'import json,sys; print(str([o["value"] for o in json.load(sys.stdin) if o["name"]=="werror"][0]).lower())')" != "$werror" ]; then
    meson configure "$BUILD" -Dwerror=$werror
  fi
  say "building"
  ninja -C "$BUILD"
}

demo() {
  local grid="${1:-${CHMM_GRID_DIR:-../shared/data/grid-s1}}"
  if [ ! -d "$grid" ]; then
    echo "quickstart: GRID folder '$grid' not found: give it as ./quickstart.sh demo DIR or set CHMM_GRID_DIR" >&2
    exit 1
  fi
  mkdir -p out
  # The sentence lists: the shared layout's splits/. GRID's official layout (s1/<id>.mpg) has
  # none, and chmm-train's --list is then only a file name, so the demo makes a split of the sorted
  # ids: every 20th for test, the ones 10 after them for validation, the rest for training.
  local train val test
  if [ -f "$grid/splits/test.txt" ]; then
    train="$grid/splits/train.txt" val="$grid/splits/val.txt" test="$grid/splits/test.txt"
  elif [ -d "$grid/s1" ]; then
    ls "$grid/s1" | sed -n 's/\.mpg$//p' | sort >out/grid-s1-ids.txt
    awk 'NR % 20 == 1' out/grid-s1-ids.txt >out/grid-s1-test.txt
    awk 'NR % 20 == 11' out/grid-s1-ids.txt >out/grid-s1-val.txt
    awk 'NR % 20 != 1 && NR % 20 != 11' out/grid-s1-ids.txt >out/grid-s1-train.txt
    train="$PWD/out/grid-s1-train.txt" val="$PWD/out/grid-s1-val.txt" test="$PWD/out/grid-s1-test.txt"
  else
    echo "quickstart: '$grid' is not a GRID folder (neither splits/test.txt nor s1/)" >&2
    exit 1
  fi
  # The model bundle: $CHMM_BUNDLE if set, else out/grid-s1.bundle, trained once.
  local bundle="${CHMM_BUNDLE:-out/grid-s1.bundle}"
  if [ -n "${CHMM_BUNDLE:-}" ]; then
    [ -d "$bundle" ] || { echo "quickstart: CHMM_BUNDLE='$bundle' is not a bundle folder" >&2; exit 1; }
  elif [ ! -d "$bundle" ]; then
    say "training $bundle on GRID's training split: about 10 minutes on 2 cores the first time (CHMM_BUNDLE=DIR uses a bundle you have)"
    "$BUILD/tools/chmm-train" --data "$grid" --list "$train" --val "$val" --out "$bundle" \
      --cache out/grid-s1.cache
  fi
  # The speech of the first test sentence onto the face of the second.
  local ids a b media_a media_b mp4
  mapfile -t ids < <(grep -m2 -E '^[a-z0-9]+$' "$test")
  a=${ids[0]} b=${ids[1]}
  if [ -f "$grid/video/$a.mkv" ]; then
    media_a="$grid/video/$a.mkv" media_b="$grid/video/$b.mkv"
  else
    media_a="$grid/s1/$a.mpg" media_b="$grid/s1/$b.mpg"
  fi
  mp4="out/$a-on-$b.mp4"
  say "the speech of GRID sentence $a animated onto the face of sentence $b"
  GST_PLUGIN_PATH="$PWD/$BUILD/plugins" pipelines/animate.sh --audio "$media_a" \
    --background "$media_b" --bundle "$bundle" --out "$mp4"
  echo "$mp4: $b's video with its mouth animated from $a's speech by $bundle, with $a's sound"
  echo "Attribution (the MP4's copyright tag): $(head -n1 "$bundle/ATTRIBUTION.txt")"
  echo "$PWD/$mp4"
}

run_tests() {
  say "running the test suite"
  local rc=0
  meson test -C "$BUILD" --print-errorlogs --num-processes 2 || rc=$?
  # One closing line counting the individual GoogleTest cases (meson counts only executables).
  python3 tests/summarize_junit.py "$BUILD/meson-logs/testlog.junit.xml" || rc=1
  return $rc
}

case "${1:-}" in
  demo) ensure_packages; build; shift; demo "$@" ;;
  test) ensure_packages; build; run_tests ;;
  *) echo "usage: ./quickstart.sh demo [GRID_DIR] | ./quickstart.sh test" >&2; exit 2 ;;
esac
