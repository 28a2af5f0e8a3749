#!/usr/bin/python3
"""Compare the C++ front end (chmm-features) with the numpy HTK reference.

For every utterance id in the list:
  1. find the media: DIR/video/<id>.mkv (shared layout) or DIR/s1/<id>.mpg
     (official GRID layout);
  2. decode its audio to 16 kHz mono S16LE WAV with gst-launch-1.0 and compute
     the reference MFCC_E_D_A with htk_mfcc.mfcc_e_d_a();
  3. run `<features-exe> MEDIA OUT.htk` and read OUT.htk;
  4. pool frames over all files (each file truncated to the shorter of the two
     frame counts) and report, per coefficient, the Pearson correlation and the
     mean absolute error as a fraction of the reference coefficient's std.

Exit 0 if every coefficient has corr > 0.995 and MAE < 5 % of std and every
file's frame counts differ by at most 2; otherwise exit 1 (2 for usage errors).

Usage:
  /usr/bin/python3 tests/reference/compare_mfcc.py --data DIR --list FILE
        [--features-exe PATH] [--limit N] [--json OUT]
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.normpath(os.path.join(HERE, "..", ".."))
sys.dont_write_bytecode = True  # keep the source tree clean
sys.path.insert(0, HERE)
import htk_mfcc  # noqa: E402

CORR_MIN = 0.995
MAE_FRAC_MAX = 0.05
FRAME_DIFF_MAX = 2


def die(msg: str, code: int = 2) -> None:
    print(f"compare_mfcc: error: {msg}", file=sys.stderr)
    sys.exit(code)


def resolve_list(data: str, lst: str) -> str:
    if os.path.isfile(lst):
        return lst
    if not os.path.isabs(lst):
        alt = os.path.join(data, "splits", lst)
        if os.path.isfile(alt):
            return alt
    die(f"list file not found: {lst} (also tried {os.path.join(data, 'splits', lst)})")
    return ""


def resolve_exe(exe: str) -> str:
    cands = [exe]
    if not os.path.isabs(exe):
        cands.append(os.path.join(REPO, exe))
    for c in cands:
        if os.path.isfile(c) and os.access(c, os.X_OK):
            return os.path.abspath(c)
    die(f"features executable not found or not executable: {exe}")
    return ""


def find_media(data: str, uid: str):
    for p in (os.path.join(data, "video", uid + ".mkv"), os.path.join(data, "s1", uid + ".mpg")):
        if os.path.isfile(p):
            return p
    return None


ATTEMPT_TIMEOUT = 60   # seconds per attempt (a normal 3 s utterance takes < 1 s)
ATTEMPTS = 3
RETRIES = {"decode": 0, "features": 0}


def run_retrying(cmd, out: str, what: str, key: str) -> None:
    """Run cmd, which must create `out`. gst-launch-1.0 with decodebin on a file whose
    video pad is left unlinked occasionally hangs (observed: ~1 run in 15 with
    GStreamer 1.22), so each attempt has a timeout and is retried."""
    last = ""
    for attempt in range(ATTEMPTS):
        if os.path.exists(out):
            os.remove(out)
        # own process group, so a timed-out run is killed with all its children
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            out_b, err_b = proc.communicate(timeout=ATTEMPT_TIMEOUT)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.communicate()
            RETRIES[key] += 1
            last = f"{what} timed out after {ATTEMPT_TIMEOUT} s"
            continue
        r = subprocess.CompletedProcess(cmd, proc.returncode, out_b, err_b)
        if r.returncode == 0 and os.path.isfile(out):
            return
        tail = (r.stderr or r.stdout).decode(errors="replace").strip().splitlines()[-1:] or [""]
        raise RuntimeError(f"{what} failed (rc={r.returncode}): {tail[0]}")
    raise RuntimeError(f"{last} ({ATTEMPTS} attempts)")


def decode_wav(media: str, wav: str) -> None:
    cmd = ["gst-launch-1.0", "-q", "filesrc", f"location={media}", "!", "decodebin3", "!",
           "audioconvert", "!", "audioresample", "!",
           "audio/x-raw,format=S16LE,rate=16000,channels=1", "!", "wavenc", "!",
           "filesink", f"location={wav}"]
    run_retrying(cmd, wav, "gst-launch-1.0", "decode")


def run_features(exe: str, media: str, out: str) -> None:
    run_retrying([exe, media, out], out, os.path.basename(exe), "features")


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    if den == 0.0:
        return float("nan")
    return float((a * b).sum() / den)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True,
                    help="corpus folder (video/*.mkv or s1/*.mpg); 'auto' = $CHMM_GRID_DIR, else "
                         "$CHMM_DEFAULT_GRID_DIR, and a missing folder skips (exit 77) unless CI=true")
    ap.add_argument("--list", required=True, help="id list; relative names also tried in DATA/splits/")
    ap.add_argument("--features-exe", default="build/tools/chmm-features",
                    help="C++ tool: EXE IN OUT.htk (default: %(default)s, relative to cwd or repo)")
    ap.add_argument("--limit", type=int, default=0, help="use only the first N ids")
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args()

    if args.data == "auto":
        args.data = os.environ.get("CHMM_GRID_DIR") or os.environ.get("CHMM_DEFAULT_GRID_DIR", "")
        if not os.path.isdir(args.data):
            if os.environ.get("CI") == "true":
                die(f"GRID data not found at '{args.data}' (required under CI=true)")
            print(f"SKIP: GRID data not found at '{args.data}': set CHMM_GRID_DIR")
            return 77
    if not os.path.isdir(args.data):
        die(f"data folder not found: {args.data}")
    lst = resolve_list(args.data, args.list)
    exe = resolve_exe(args.features_exe)
    if shutil.which("gst-launch-1.0") is None:
        die("gst-launch-1.0 not found on PATH")

    with open(lst) as f:
        ids = [ln.strip() for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    if args.limit > 0:
        ids = ids[: args.limit]
    if not ids:
        die(f"list is empty: {lst}")

    names = htk_mfcc.coef_names()
    refs, cpps, files, errors = [], [], [], []
    tmp = tempfile.mkdtemp(prefix="compare_mfcc_")
    try:
        for i, uid in enumerate(ids):
            media = find_media(args.data, uid)
            if media is None:
                errors.append(f"{uid}: no media (video/{uid}.mkv or s1/{uid}.mpg)")
                print(f"[{i + 1}/{len(ids)}] {uid}: MISSING media", file=sys.stderr)
                continue
            wav = os.path.join(tmp, uid + ".wav")
            htk = os.path.join(tmp, uid + ".htk")
            try:
                decode_wav(media, wav)
                ref = htk_mfcc.mfcc_e_d_a(htk_mfcc.read_wav_int16(wav))
                run_features(exe, media, htk)
                cpp, period, kind = htk_mfcc.read_htk(htk)
            except (RuntimeError, ValueError, OSError) as e:
                errors.append(f"{uid}: {e}")
                print(f"[{i + 1}/{len(ids)}] {uid}: ERROR {e}", file=sys.stderr)
                continue
            finally:
                for p in (wav, htk):
                    if os.path.exists(p):
                        os.remove(p)
            if cpp.shape[1] != htk_mfcc.DIM:
                errors.append(f"{uid}: C++ output has dim {cpp.shape[1]}, expected {htk_mfcc.DIM}")
                continue
            hdr_note = ""
            if period != 100000 or kind != htk_mfcc.PK_MFCC_E_D_A:
                hdr_note = f" (header: sampPeriod={period} parmKind={kind}, expected 100000/838)"
                errors.append(f"{uid}: unexpected HTK header{hdr_note}")
            n = min(ref.shape[0], cpp.shape[0])
            refs.append(ref[:n])
            cpps.append(cpp[:n])
            files.append({"id": uid, "ref_frames": int(ref.shape[0]),
                          "cpp_frames": int(cpp.shape[0]),
                          "frame_diff": int(cpp.shape[0] - ref.shape[0])})
            print(f"[{i + 1}/{len(ids)}] {uid}: ref {ref.shape[0]} frames, "
                  f"C++ {cpp.shape[0]} frames{hdr_note}", file=sys.stderr)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    if not refs:
        print("compare_mfcc: no file could be compared", file=sys.stderr)
        for e in errors:
            print("  " + e, file=sys.stderr)
        return 1

    R = np.concatenate(refs)
    C = np.concatenate(cpps)
    coefs = []
    print(f"{'coef':>5} {'corr':>10} {'MAE':>11} {'ref std':>10} {'MAE/std':>9} {'maxAE':>10}  ok")
    for j, name in enumerate(names):
        r, c = R[:, j], C[:, j]
        corr = pearson(r, c)
        mae = float(np.mean(np.abs(r - c)))
        std = float(r.std())
        frac = mae / std if std > 0 else float("inf") if mae > 0 else 0.0
        ok = (corr > CORR_MIN) and (frac < MAE_FRAC_MAX)
        coefs.append({"name": name, "corr": corr, "mae": mae, "ref_std": std,
                      "mae_frac": frac, "max_abs_err": float(np.max(np.abs(r - c))), "ok": bool(ok)})
        if j in (13, 26):
            print("-" * 66)
        print(f"{name:>5} {corr:10.6f} {mae:11.4g} {std:10.4g} {frac:9.2e} "
              f"{coefs[-1]['max_abs_err']:10.4g}  {'yes' if ok else 'NO'}")

    max_fdiff = max(abs(f["frame_diff"]) for f in files)
    frames_ok = max_fdiff <= FRAME_DIFF_MAX
    coefs_ok = all(c["ok"] for c in coefs)
    ok = coefs_ok and frames_ok and not errors
    min_corr = min(c["corr"] for c in coefs)
    max_frac = max(c["mae_frac"] for c in coefs)
    worst_corr = min(coefs, key=lambda c: c["corr"])["name"]
    worst_frac = max(coefs, key=lambda c: c["mae_frac"])["name"]
    for e in errors:
        print("error: " + e)
    if RETRIES["decode"] or RETRIES["features"]:
        print(f"note: runs that timed out (killed, retried): gst-launch-1.0 {RETRIES['decode']}, "
              f"{os.path.basename(exe)} {RETRIES['features']}")
    print(f"SUMMARY {'PASS' if ok else 'FAIL'}: {len(files)}/{len(ids)} files, {R.shape[0]} frames; "
          f"min corr {min_corr:.6f} ({worst_corr}), max MAE/std {max_frac:.3g} ({worst_frac}); "
          f"max |frame diff| {max_fdiff} (limits: corr > {CORR_MIN}, MAE/std < {MAE_FRAC_MAX:.0%}, "
          f"frames within {FRAME_DIFF_MAX})")

    if args.json:
        with open(args.json, "w") as f:
            json.dump({"pass": ok, "files_compared": len(files), "files_listed": len(ids),
                       "frames": int(R.shape[0]), "min_corr": min_corr, "max_mae_frac": max_frac,
                       "max_abs_frame_diff": max_fdiff,
                       "limits": {"corr_min": CORR_MIN, "mae_frac_max": MAE_FRAC_MAX,
                                  "frame_diff_max": FRAME_DIFF_MAX},
                       "coefficients": coefs, "files": files, "errors": errors,
                       "timeout_retries": dict(RETRIES)}, f, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
