#!/usr/bin/env bash
# Quick start for a fresh Debian 12 machine. Two commands (see README.md):
#   ./quickstart.sh demo [GRID_DIR]   set up, build, run the main job
#   ./quickstart.sh test              set up, build, run the whole test suite
# Both install the Debian packages they need (apt-get, as root or through sudo), configure and build
# incrementally, so a second run only does what changed.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

PACKAGES=(
  g++ pkg-config meson ninja-build python3 python3-numpy pocketsphinx-en-us
  libeigen3-dev libgtest-dev libbenchmark-dev libopencv-dev opencv-data libdlib-dev libdlib-data
  libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev gstreamer1.0-tools
  gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-plugins-bad
  gstreamer1.0-plugins-ugly gstreamer1.0-libav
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
  local id media out
  if [ -f "$grid/splits/test.txt" ]; then
    id=$(grep -m1 -E '^[a-z0-9]+$' "$grid/splits/test.txt")
  else
    id=$(ls "$grid/s1" | sed -n 's/\.mpg$//p' | head -n1)
  fi
  if [ -f "$grid/video/$id.mkv" ]; then media="$grid/video/$id.mkv"; else media="$grid/s1/$id.mpg"; fi
  mkdir -p out
  out="out/$id.htk"
  say "MFCC_E_D_A features of GRID sentence $id"
  "$BUILD/tools/chmm-features" "$media" "$out"
  say "the same sentence through the mfccextract element"
  GST_PLUGIN_PATH="$PWD/$BUILD/plugins" gst-launch-1.0 -q filesrc location="$media" ! decodebin3 ! \
    audioconvert ! audioresample ! mfccextract ! filesink location="out/$id.f32"
  echo "out/$id.f32: $(( $(stat -c %s "out/$id.f32") / (39 * 4) )) frames of 39 floats from mfccextract"
  echo "Features made from the GRID corpus (Cooke et al. 2006, CC BY 4.0, doi:10.5281/zenodo.3625687)."
  echo "$PWD/$out"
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
