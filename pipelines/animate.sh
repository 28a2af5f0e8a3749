#!/usr/bin/env bash
# Speech to a talking face, end to end (Xie & Liu 2007, Sec. 6): the mouth animated from AUDIO's
# speech is Poisson-cloned into BACKGROUND's face, and the result written as an H.264 + AAC MP4
# with AUDIO's sound, as long as the audio. See pipelines/README.md.
#
#   pipelines/animate.sh --audio FILE --background VIDEO --bundle BUNDLE --out OUT.mp4
#                        [--system S] [--loop none|loop|ping-pong] [--preview] [--print]
#
# Any file decodebin3 reads will do for either input; the audio may come from a video file, even
# the background's own (it is then read twice, by two filesrc: one decodebin3 feeding both chains
# stalls in preroll, docs/elements/poissonblend.md). The plugin comes from GST_PLUGIN_PATH, else
# from build/plugins of the checkout this script is in.
set -euo pipefail

prog=animate.sh
die() {
  echo "$prog: $*" >&2
  exit 1
}
usage() {
  cat <<'EOF'
usage: pipelines/animate.sh --audio FILE --background VIDEO --bundle BUNDLE --out OUT.mp4
                            [--system S] [--loop none|loop|ping-pong] [--preview] [--print]
  --audio FILE        the speech (any file decodebin3 reads: wav, flac, mp3, mkv, mp4 ...)
  --background VIDEO  the face video the mouth is blended into (its size and frame rate are kept)
  --bundle BUNDLE     a model bundle (chmm-train --out)
  --out OUT.mp4       the H.264 + AAC MP4 to write (written to a temporary name beside it, then renamed)
  --system S          the bundle's system doing the A/V conversion (default ph-vi-chmm)
  --loop MODE         a background shorter than the audio: none (hold its last frame, default),
                      loop (replay it from the start) or ping-pong (backwards, then forwards again)
  --preview           play to a window and the sound card instead of writing a file (--out not needed)
  --print             print the gst-launch-1.0 line instead of running it
EOF
}

audio="" background="" bundle="" out="" system=ph-vi-chmm loop=none preview=0 print=0
while [ $# -gt 0 ]; do
  case "$1" in
    --audio | --background | --bundle | --out | --system | --loop)
      [ $# -ge 2 ] || die "$1 needs a value (--help for usage)"
      case "$1" in
        --audio) audio="$2" ;;
        --background) background="$2" ;;
        --bundle) bundle="$2" ;;
        --out) out="$2" ;;
        --system) system="$2" ;;
        --loop) loop="$2" ;;
      esac
      shift 2
      ;;
    --preview) preview=1; shift ;;
    --print) print=1; shift ;;
    -h | --help) usage; exit 0 ;;
    *) die "unknown argument '$1' (--help for usage)" ;;
  esac
done

[ -n "$audio" ] || die "--audio FILE is required (--help for usage)"
[ -n "$background" ] || die "--background VIDEO is required (--help for usage)"
[ -n "$bundle" ] || die "--bundle BUNDLE is required (--help for usage)"
[ "$preview" = 1 ] || [ -n "$out" ] || die "--out OUT.mp4 is required (or --preview)"
case "$loop" in none | loop | ping-pong) ;; *) die "--loop must be none, loop or ping-pong, not '$loop'" ;; esac
case "$system" in *[!a-z0-9-]* | "") die "--system '$system' is not a system name (ph-vi-chmm, ph-chmm, ...)" ;; esac
[ -f "$audio" ] && [ -r "$audio" ] || die "audio file '$audio' not found or not readable"
[ -f "$background" ] && [ -r "$background" ] || die "background video '$background' not found or not readable"
[ -d "$bundle" ] || die "bundle '$bundle' not found (a folder made by chmm-train --out)"
[ -f "$bundle/MANIFEST" ] || die "'$bundle' is not a model bundle: it has no MANIFEST (make one with chmm-train --out)"
if [ "$preview" = 0 ]; then
  outdir=$(dirname -- "$out")
  [ -d "$outdir" ] && [ -w "$outdir" ] || die "output folder '$outdir' does not exist or is not writable"
  [ ! -d "$out" ] || die "--out '$out' is a folder"
fi

# The plugin: GST_PLUGIN_PATH as given, else the checkout's build.
if [ -z "${GST_PLUGIN_PATH:-}" ]; then
  GST_PLUGIN_PATH="$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)/build/plugins"
  export GST_PLUGIN_PATH
fi
inspect=$(gst-inspect-1.0 poissonblend 2>/dev/null) ||
  die "the chmm plugin was not found in GST_PLUGIN_PATH=$GST_PLUGIN_PATH (build it with ninja -C build)"

# Until poissonblend has end-with and background-loop, run without them: the output then ends with
# the background, whichever is shorter.
blend=(poissonblend name=pb)
if grep -q 'end-with' <<<"$inspect" && grep -q 'background-loop' <<<"$inspect"; then
  blend+=(end-with=mouth background-loop="$loop")
else
  echo "$prog: this poissonblend has no end-with/background-loop: the video ends with the background, --loop is ignored" >&2
fi

# AAC: voaacenc (gstreamer1.0-plugins-bad), else avenc_aac (gstreamer1.0-libav).
aac=""
for e in voaacenc avenc_aac; do
  if gst-inspect-1.0 --exists "$e" 2>/dev/null; then aac=$e; break; fi
done
[ -n "$aac" ] || [ "$preview" = 1 ] || die "no AAC encoder: install gstreamer1.0-plugins-bad (voaacenc) or gstreamer1.0-libav (avenc_aac)"

# The GRID attribution (the bundle's ATTRIBUTION.txt) goes into the MP4 as copyright and comment
# tags. Inside the tag string straight double quotes would need two levels of escaping; they
# become typographic ones.
tags=()
if [ -f "$bundle/ATTRIBUTION.txt" ]; then
  plain() { tr '\n' ' ' | sed -e 's/  */ /g' -e 's/ $//' -e 's/"\([^"]*\)"/“\1”/g' -e 's/["\\]//g'; }
  copyright=$(head -n1 "$bundle/ATTRIBUTION.txt" | plain)
  comment="Mouth animated from the speech by chmm (Xie & Liu 2007; pipelines/animate.sh, system $system). $(tail -n +2 "$bundle/ATTRIBUTION.txt" | plain)"
  tags=(taginject "tags=\"copyright=\\\"$copyright\\\",comment=\\\"$comment\\\"\"" !)
else
  echo "$prog: $bundle has no ATTRIBUTION.txt: the MP4 carries no attribution tag" >&2
fi

unbounded=(max-size-time=0 max-size-buffers=0 max-size-bytes=0)
# The background waits in its queue for the mouth (chmmconvert's segments, up to 8 s): 256 MB holds
# a whole segment of 360x288 RGB (62 MB) and about 3 s of 1280x720; past that mouthtrack waits.
bgqueue=(queue max-size-time=0 max-size-buffers=0 max-size-bytes=268435456)

log="" run_out="$out" partial=""
cleanup() {
  [ -z "$log" ] || rm -f "$log"
  [ -z "$partial" ] || rm -f "$partial"
}
trap cleanup EXIT
trap 'exit 130' INT TERM
if [ "$preview" = 0 ] && [ "$print" = 0 ]; then
  run_out=$(mktemp "$outdir/.$(basename -- "$out").XXXXXX") || die "cannot create a temporary file in '$outdir'"
  partial="$run_out"
fi

pipeline=(
  filesrc location="$audio" ! decodebin3 name=audio-decode ! audioconvert ! tee name=t
  t. ! queue ! audioconvert ! audioresample ! mfccextract ! chmmconvert bundle="$bundle" system="$system" !
  pcamouth bundle="$bundle" ! queue ! pb.mouth
)
if [ "$preview" = 1 ]; then
  pipeline+=(
    t. ! queue "${unbounded[@]}" ! audioconvert ! audioresample ! autoaudiosink
    filesrc location="$background" ! decodebin3 name=background-decode ! videoconvert ! video/x-raw,format=RGB ! mouthtrack !
    "${bgqueue[@]}" ! pb.background
    "${blend[@]}" ! videoconvert ! autovideosink
  )
else
  pipeline+=(
    t. ! queue "${unbounded[@]}" ! audioconvert ! audioresample ! "$aac" ! m.
    filesrc location="$background" ! decodebin3 name=background-decode ! videoconvert ! video/x-raw,format=RGB ! mouthtrack !
    "${bgqueue[@]}" ! pb.background
    "${blend[@]}" ! videoconvert ! video/x-raw,format=I420 ! x264enc ! "${tags[@]}"
    mp4mux name=m ! filesink location="$run_out"
  )
fi

if [ "$print" = 1 ]; then
  # One argument per word, quoted for the shell where needed, a new line before each chain.
  line="gst-launch-1.0"
  for a in "${pipeline[@]}"; do
    case "$a" in filesrc | t. | poissonblend) line+=" \\"$'\n'" " ;; esac
    if [[ "$a" =~ ^[][A-Za-z0-9_./:=,+%@^!-]+$ ]]; then line+=" $a"; else line+=" '${a//\'/\'\\\'\'}'"; fi
  done
  printf '%s\n' "$line"
  exit 0
fi

log=$(mktemp)
if ! gst-launch-1.0 "${pipeline[@]}" >"$log" 2>&1; then
  err=$(grep -m1 '^ERROR' "$log" || true)
  [ -n "$err" ] || err=$(grep -m1 -v '^\(Setting\|Pipeline\|Redistribute\|Execution\|Freeing\|Got EOS\|New clock\)' "$log" || true)
  die "gst-launch-1.0 failed: ${err:-no message (see GST_DEBUG)}"
fi
if [ "$preview" = 0 ]; then
  [ -s "$run_out" ] || die "gst-launch-1.0 wrote nothing to $out"
  # mktemp made it private; give it the mode a plain redirection would.
  chmod "$(printf '%04o' $((0666 & ~0$(umask))))" "$run_out"
  mv -f "$run_out" "$out"
  partial=""
fi
