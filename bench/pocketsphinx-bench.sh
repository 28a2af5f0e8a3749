#!/usr/bin/env bash
# The recognition pass against PocketSphinx's allphone decoder (Debian's pocketsphinx 5prealpha and
# pocketsphinx-en-us) on the very same WAV files: whole-process CPU time of each, x real time, their
# ratio, and the phone error rate of both, scored alike by chmm-phones against GRID's reference
# phones. PocketSphinx runs with its defaults and with two faster settings (the speed/accuracy
# trade-off); a run on the first sentence alone separates each recogniser's start-up from its
# per-sentence cost. About an hour: PocketSphinx's default beams take ~20 s of CPU a 3 s
# sentence.
# Usage: bench/pocketsphinx-bench.sh BUNDLE [BUILD_DIR] [LIST]
#   BUILD_DIR default: build; LIST default: GRID's test split ($CHMM_GRID_DIR or
#   ../shared/data/grid-s1); CHMM_BENCH_REPS repetitions, interleaved (default 3).
set -euo pipefail
me=bench/pocketsphinx-bench.sh
[ $# -ge 1 ] && [ $# -le 3 ] || { echo "usage: $me BUNDLE [BUILD_DIR] [LIST]" >&2; exit 2; }
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# Paths the caller gives are relative to where they are; the defaults to the checkout.
BUNDLE="$(realpath -m "$1")"
BUILD="$(realpath -m "${2:-$root/build}")"
GRID="$(realpath -m "${CHMM_GRID_DIR:-$root/../shared/data/grid-s1}")"
LIST="${3:-$GRID/splits/test.txt}"
[ -f "$LIST" ] || [ ! -f "$GRID/splits/$LIST" ] || LIST="$GRID/splits/$LIST"
LIST="$(realpath -m "$LIST")"
REPS="${CHMM_BENCH_REPS:-3}"
MODEL=/usr/share/pocketsphinx/model/en-us

command -v pocketsphinx_batch >/dev/null ||
  { echo "$me: pocketsphinx_batch not found (apt-get install pocketsphinx pocketsphinx-en-us)" >&2; exit 1; }
[ -d "$MODEL/en-us" ] && [ -f "$MODEL/en-us-phone.lm.bin" ] ||
  { echo "$me: no en-us model in $MODEL (apt-get install pocketsphinx-en-us)" >&2; exit 1; }
[ -x "$BUILD/tools/chmm-phones" ] || { echo "$me: $BUILD/tools/chmm-phones not built" >&2; exit 1; }
[ -d "$BUNDLE" ] || { echo "$me: no bundle at $BUNDLE (make one with chmm-train)" >&2; exit 1; }
[ -d "$GRID" ] || { echo "$me: no GRID folder at $GRID (set CHMM_GRID_DIR)" >&2; exit 1; }
[ -f "$LIST" ] || { echo "$me: no list $LIST" >&2; exit 1; }
[[ "$REPS" =~ ^[1-9][0-9]*$ ]] || { echo "$me: CHMM_BENCH_REPS is a whole number >= 1, not '$REPS'" >&2; exit 1; }

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir "$tmp/wav"
grep -v -e '^[[:space:]]*#' -e '^[[:space:]]*$' "$LIST" | tr -d '[:blank:]\r' > "$tmp/list.txt" || true
[ -s "$tmp/list.txt" ] || { echo "$me: $LIST lists no sentences" >&2; exit 1; }
head -n 1 "$tmp/list.txt" > "$tmp/one.txt"
: > "$tmp/none.txt"

# Each sentence's audio once, as 16 kHz mono S16 (the decoders and resampler chmm-media uses), into
# a WAV with the plain 44-byte header that pocketsphinx_batch skips (-adchdr 44).
while read -r id; do
  src="$GRID/video/$id.mkv"
  [ -f "$src" ] || src=$(ls "$GRID"/*/"$id".mpg 2>/dev/null | head -n 1 || true)
  [ -n "$src" ] && [ -f "$src" ] || { echo "$me: no media for sentence $id in $GRID" >&2; exit 1; }
  gst-launch-1.0 -q filesrc location="$src" ! decodebin3 ! audioconvert ! audioresample ! \
    audio/x-raw,format=S16LE,rate=16000,channels=1 ! filesink location="$tmp/wav/$id.raw" >/dev/null
done < "$tmp/list.txt"
python3 - "$tmp/wav" <<'PY'
import glob, os, sys, wave
for raw in glob.glob(sys.argv[1] + "/*.raw"):
    with wave.open(raw[:-4] + ".wav", "wb") as w:
        w.setnchannels(1); w.setsampwidth(2); w.setframerate(16000)
        w.writeframes(open(raw, "rb").read())
    os.remove(raw)
PY

pin=()
command -v taskset >/dev/null && pin=(taskset -c 0)

echo "# Phone recognition: chmm-phones against PocketSphinx allphone (one core)"
echo
echo "- CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //') ($(nproc) cores);" \
  "pocketsphinx $(dpkg-query -W -f='${Version}' pocketsphinx 2>/dev/null || echo '?');" \
  "commit $(git -C "$root" rev-parse --short HEAD 2>/dev/null || echo none)"
echo "- $(wc -l < "$tmp/list.txt") sentences of $LIST; bundle $BUNDLE; $REPS repetitions"
echo

python3 - "$tmp" "$REPS" "$BUILD/tools/chmm-phones" "$GRID" "$BUNDLE" "$MODEL" "${pin[@]}" <<'PY'
import json, re, resource, statistics, subprocess, sys, wave

tmp, reps, phones, grid, bundle, model = sys.argv[1:7]
reps = int(reps)
pin = sys.argv[7:]
wavs = tmp + "/wav"
ids = open(tmp + "/list.txt").read().split()

def audio_seconds(sentences):
    total = 0.0
    for i in sentences:
        with wave.open(f"{wavs}/{i}.wav") as w:
            total += w.getnframes() / w.getframerate()
    return total

def cpu(cmd):
    """Whole-process CPU (user + sys) of one run of cmd."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(pin + cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"bench/pocketsphinx-bench.sh: {cmd[0]} failed ({done.returncode}): "
                 + (done.stderr.strip().splitlines() or [""])[-1])
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)

def ours(lst, out):
    return [phones, "--data", grid, "--list", lst, "--bundle", bundle, "--audio-dir", wavs,
            "--json", out]

# PocketSphinx: its defaults; beams narrowed from 1e-48 to 1e-20 (the widest setting that was much
# faster and still as accurate on 10 validation sentences: 1e-30 was as slow as 1/3 of the
# defaults, 1e-15 and narrower lost the path); context-independent phones only, with the language
# weight lowered from 6.5 to 3 (better than 6.5 or 10 for CI phones on the same sentences).
settings = [
    ("defaults", []),
    ("-beam 1e-20 -pbeam 1e-20", ["-beam", "1e-20", "-pbeam", "1e-20"]),
    ("-allphone_ci yes -lw 3", ["-allphone_ci", "yes", "-lw", "3"]),
]

def sphinx(lst, hyp, log, flags):
    return ["pocketsphinx_batch", "-adcin", "yes", "-adchdr", "44", "-cepdir", wavs,
            "-cepext", ".wav", "-ctl", lst, "-hyp", hyp, "-hmm", model + "/en-us",
            "-allphone", model + "/en-us-phone.lm.bin", "-logfn", log] + flags

def sphinx_decoder_cpu(log):
    """The CPU pocketsphinx_batch counts in its decoder (front end and search), from its log."""
    m = re.findall(r"TOTAL [0-9.]+ seconds speech, ([0-9.]+) seconds CPU", open(log).read())
    return float(m[-1]) if m else 0.0

def to_phones_format(hyp, out):
    """pocketsphinx's 'PH PH ... (id score)' lines as chmm-phones' '<id> PH PH ...'."""
    lines = []
    for n, line in enumerate(open(hyp), 1):
        m = re.match(r"^(.*?)\s*\(([a-z0-9]+)(?:\s+-?[0-9]+)?\)\s*$", line)
        if not m:
            sys.exit(f"bench/pocketsphinx-bench.sh: {hyp}:{n}: not 'PHONES (id score)': {line!r}")
        lines.append(f"{m.group(2)} {m.group(1)}\n")
    open(out, "w").writelines(lines)

def score(hypotheses, out):
    subprocess.run([phones, "--data", grid, "--list", tmp + "/list.txt", "--hypotheses",
                    hypotheses, "--json", out], check=True, stdout=subprocess.DEVNULL)
    return json.load(open(out))

# Per recogniser and list (the whole list, its first sentence, none): whole-process CPU and the
# part inside the decoder (ours: MFCC and recognition, thread CPU from its JSON; pocketsphinx: its
# log's total, front end and search), one value a repetition.
names = ["ours"] + [s[0] for s in settings]
lists = {"full": tmp + "/list.txt", "one": tmp + "/one.txt", "none": tmp + "/none.txt"}
whole = {(n, l): [] for n in names for l in lists}
inside = {(n, l): [] for n in names for l in lists}
for rep in range(reps):
    for l in ("full", "one"):  # chmm-phones refuses an empty list
        out = f"{tmp}/ours-{l}.json"
        whole["ours", l].append(cpu(ours(lists[l], out)))
        j = json.load(open(out))
        inside["ours", l].append(j["mfcc_cpu_seconds"] + j["recognition_cpu_seconds"])
    for k, (name, flags) in enumerate(settings):
        for l, path in lists.items():
            log = f"{tmp}/ps{k}-{l}-{rep}.log"  # -logfn appends to a file
            whole[name, l].append(cpu(sphinx(path, f"{tmp}/ps{k}-{l}.hyp", log, flags)))
            inside[name, l].append(sphinx_decoder_cpu(log))
    print(f"repetition {rep + 1}/{reps} done", file=sys.stderr, flush=True)

scores = {"ours": json.load(open(tmp + "/ours-full.json"))}
for k, (name, _) in enumerate(settings):
    to_phones_format(f"{tmp}/ps{k}-full.hyp", f"{tmp}/ps{k}.txt")
    scores[name] = score(f"{tmp}/ps{k}.txt", f"{tmp}/ps{k}.json")

audio = audio_seconds(ids)
med = lambda d, key: statistics.median(d[key]) if d[key] else None
label = {"ours": "chmm-phones (ours)"}
label.update({name: f"pocketsphinx allphone, {name}" for name, _ in settings})

def per(n):
    e = scores[n]["phone_errors"]
    return (f"{100 * scores[n]['phone_error_rate']:.1f} % "
            f"({e['substitutions']} / {e['deletions']} / {e['insertions']})")

print("| recogniser | audio (s) | CPU (s), median | x real time | PER (sub / del / ins) "
      "| CPU / ours |")
print("|---|---|---|---|---|---|")
for n in names:
    c = med(whole, (n, "full"))
    print(f"| {label[n]} | {audio:.1f} | {c:.2f} | {audio / c:.1f} x | {per(n)} | "
          f"{c / med(whole, ('ours', 'full')):.1f} |")
print()
print(f"{scores['ours']['phone_errors']['reference']} reference phonemes (silence not scored); "
      f"CPU is the whole process, user + sys, median of {reps}; a repetition each: "
      + "; ".join(f"{n} " + " ".join(f"{c:.2f}" for c in whole[n, "full"]) for n in names) + ".")
print()
print("Start-up and per-sentence cost. Start-up: the CPU outside the decoder in a run on the "
      f"list's first sentence ({audio_seconds(ids[:1]):.2f} s of audio): process start, model "
      "loading, reading the WAV. Inside the decoder: the front end and the search (ours: MFCC and "
      "recognition, thread CPU; pocketsphinx: its log's TOTAL). Differences are taken within a "
      "run, medians over the repetitions.")
print()
print("| recogniser | start-up (s) | empty list, whole process (s) | inside the decoder, whole "
      "list (s) | x real time, whole list without start-up | x real time, decoder alone |")
print("|---|---|---|---|---|---|")
for n in names:
    starts = [w - i for w, i in zip(whole[n, "one"], inside[n, "one"])]
    start = statistics.median(starts)
    rest = statistics.median(w - s for w, s in zip(whole[n, "full"], starts))
    empty = med(whole, (n, "none"))
    empty = "n/a" if empty is None else f"{empty:.2f}"
    dec = med(inside, (n, "full"))
    print(f"| {label[n]} | {start:.2f} | {empty} | {dec:.2f} | "
          f"{audio / max(1e-9, rest):.1f} x | {audio / max(1e-9, dec):.1f} x |")
PY
