#!/usr/bin/env bash
# Placement and lip sync on talking-face clips of other people: each clip's own sound animated onto
# its own video with pipelines/animate.sh, then chmm-mouth-compare against the original.
#
#   bench/clips-check.sh BUNDLE [CLIPS_DIR] [BUILD]
#
# CLIPS_DIR defaults to ../shared/data/clips-dev beside the checkout (any folder of .mp4/.mkv will
# do), BUILD to build. Prints one line a clip and the medians. The animated videos go to a temporary
# folder that is removed at the end (the clips' frames must not be kept or published).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

bundle="${1:-}"
clips="${2:-../shared/data/clips-dev}"
build="${3:-build}"
[ -n "$bundle" ] || { echo "usage: bench/clips-check.sh BUNDLE [CLIPS_DIR] [BUILD]" >&2; exit 2; }
[ -d "$bundle" ] || { echo "clips-check: no bundle folder $bundle" >&2; exit 1; }
[ -d "$clips" ] || { echo "clips-check: no clips folder $clips" >&2; exit 1; }
compare="$build/tools/chmm-mouth-compare"
[ -x "$compare" ] || { echo "clips-check: $compare not built (ninja -C $build)" >&2; exit 1; }
export GST_PLUGIN_PATH="$PWD/$build/plugins"

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
shopt -s nullglob
files=("$clips"/*.mp4 "$clips"/*.mkv)
[ ${#files[@]} -gt 0 ] || { echo "clips-check: no .mp4 or .mkv in $clips" >&2; exit 1; }

printf '%-34s %7s %8s %8s %9s %8s %9s\n' clip frames found% place50 place95 lipsync baseline
for f in "${files[@]}"; do
  name=$(basename "$f")
  out="$tmp/${name%.*}.mp4"
  if ! pipelines/animate.sh --audio "$f" --background "$f" --bundle "$bundle" --out "$out" \
      2> "$tmp/err"; then
    printf '%-34s animate.sh failed: %s\n' "$name" "$(tail -n1 "$tmp/err")"
    continue
  fi
  "$compare" --reference "$f" --animated "$out" --json "$tmp/${name%.*}.json" > /dev/null
  python3 - "$tmp/${name%.*}.json" "$name" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
f = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"
print(f"{sys.argv[2]:<34} {r['frames']:7d} {f(100 * (r['found_animated'] or 0), 1):>8} "
      f"{f(r['placement_median']):>8} {f(r['placement_p95']):>9} {f(r['lip_sync']):>8} "
      f"{f(r['energy_baseline']):>9}")
EOF
done
python3 - "$tmp" <<'EOF'
import glob, json, statistics, sys
rs = [json.load(open(p)) for p in sorted(glob.glob(sys.argv[1] + "/*.json"))]
def med(k):
    v = [r[k] for r in rs if r[k] is not None]
    return statistics.median(v) if v else float("nan")
print(f"median over {len(rs)} clips: placement {med('placement_median'):.3f} face units "
      f"(p95 {med('placement_p95'):.3f}), lip sync {med('lip_sync'):.3f}, "
      f"audio-energy baseline {med('energy_baseline'):.3f}")
EOF
