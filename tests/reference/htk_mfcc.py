"""Independent numpy reference implementation of HTK's MFCC_E_D_A front end.

Written from the HTK Book (chapter 5, "Speech Input/Output") and the
definitions in HTK's HSigP.c / HParm.c (PreEmphasise, GenHamWindow,
InitFBank, Wave2FBank, FBank2MFCC, WeightCepstrum, Regress), *not* from
the project's C++ code, so that the two can be checked against each other.

Configuration implemented (HTK config terms)::

    SOURCERATE   = 625       # 16 kHz input, samples on the 16-bit integer scale
    TARGETKIND   = MFCC_E_D_A
    TARGETRATE   = 100000    # 10 ms  = 160 samples
    WINDOWSIZE   = 250000    # 25 ms  = 400 samples
    USEHAMMING   = T
    PREEMCOEF    = 0.97
    NUMCHANS     = 26        # 0 .. 8000 Hz (no LOFREQ / HIFREQ)
    USEPOWER     = F         # magnitude spectrum
    NUMCEPS      = 12
    CEPLIFTER    = 22
    RAWENERGY    = T
    ENORMALISE   = F
    DELTAWINDOW  = 2
    ACCWINDOW    = 2

Two deliberate deviations from stock HTK (agreed for the project):

* energy: HTK returns LZERO (-1e10) for an all-zero frame; here the energy
  (not its log) is floored at 1.0, i.e. E = log(max(sum s^2, 1.0));
* the arithmetic is float64 throughout (HTK uses float32).

Frames: only complete windows, T = (N - 400) // 160 + 1 (0 if N < 400).
Frame t covers samples [160 t, 160 t + 400).

Output layout per frame (39 values, HTK order)::

    c1..c12 E | d(c1..c12) dE | a(c1..c12) aE

All step functions use 0-based numpy arrays; comments give the HTK 1-based
index where it helps.
"""

from __future__ import annotations

import struct

import numpy as np

# ---------------------------------------------------------------- constants
SAMPLE_RATE = 16000
WINDOW = 400          # samples (25 ms)
SHIFT = 160           # samples (10 ms)
FFT_N = 512
PREEMPH = 0.97
NUM_CHANS = 26
NUM_CEPS = 12
CEP_LIFTER = 22
DELTA_WIN = 2
ACC_WIN = 2
MEL_FLOOR = 1.0
ENERGY_FLOOR = 1.0
DIM = 3 * (NUM_CEPS + 1)  # 39

# HTK parameter kinds
PK_MFCC = 6
PK_E = 0o100        # _E  = 64
PK_D = 0o400        # _D  = 256
PK_A = 0o1000       # _A  = 512
PK_MFCC_E_D_A = PK_MFCC | PK_E | PK_D | PK_A   # 838


# ---------------------------------------------------------------- framing
def num_frames(nsamples: int) -> int:
    """Number of complete 400-sample windows at a 160-sample shift."""
    if nsamples < WINDOW:
        return 0
    return (nsamples - WINDOW) // SHIFT + 1


def frame_signal(samples: np.ndarray) -> np.ndarray:
    """Split a 1-D signal into a (T, 400) float64 array of raw frames."""
    x = np.asarray(samples, dtype=np.float64).ravel()
    t = num_frames(x.size)
    if t == 0:
        return np.zeros((0, WINDOW))
    idx = np.arange(WINDOW)[None, :] + SHIFT * np.arange(t)[:, None]
    return x[idx]


# ---------------------------------------------------------------- per-frame steps
def raw_log_energy(frames: np.ndarray) -> np.ndarray:
    """RAWENERGY=T: log of the sum of squares of the raw frame (before
    pre-emphasis and windowing), energy floored at 1.0 (project deviation
    from HTK's LZERO)."""
    e = np.sum(frames * frames, axis=1)
    return np.log(np.maximum(e, ENERGY_FLOOR))


def pre_emphasise(frames: np.ndarray, k: float = PREEMPH) -> np.ndarray:
    """HSigP PreEmphasise, applied per frame (1-based s[1..N])::

        for i = N downto 2:  s[i] -= k * s[i-1]
        s[1] *= 1 - k
    """
    out = np.empty_like(frames)
    out[:, 1:] = frames[:, 1:] - k * frames[:, :-1]
    out[:, 0] = frames[:, 0] * (1.0 - k)
    return out


def hamming_window(n: int = WINDOW) -> np.ndarray:
    """HSigP GenHamWindow: w[i] = 0.54 - 0.46 cos(2 pi (i-1)/(N-1)), i=1..N."""
    i = np.arange(n, dtype=np.float64)
    return 0.54 - 0.46 * np.cos(2.0 * np.pi * i / (n - 1))


def magnitude_spectrum(frames: np.ndarray) -> np.ndarray:
    """Zero-pad to 512 and FFT; returns |X[k]| for FFT bins 0..256
    (USEPOWER=F).  HTK's Realft gives the same magnitudes (unnormalised DFT)."""
    return np.abs(np.fft.rfft(frames, n=FFT_N, axis=1))


def mel(f):
    """HTK Mel scale: 1127 ln(1 + f/700)."""
    return 1127.0 * np.log1p(np.asarray(f, dtype=np.float64) / 700.0)


def fbank_weights() -> np.ndarray:
    """HSigP InitFBank as a dense (NUM_CHANS, 257) matrix W, so that
    fbank = |X| @ W.T, with |X| indexed by FFT bin 0..256.

    HTK (1-based bin index k = FFT bin + 1, Nby2 = 256)::

        fres   = 1e7 / (sampPeriod * fftN * 700) = 16000 / (512 * 700)
        Mel(k) = 1127 ln(1 + (k-1) fres)
        klo = 2, khi = Nby2          (FFT bins 1..255: DC and Nyquist unused)
        mlo = 0, mhi = Mel(Nby2+1)   (= mel(8000 Hz))
        cf[c] = c / (NUM_CHANS+1) * (mhi - mlo) + mlo,  c = 1..NUM_CHANS+1
        loChan[k] = c with cf[c] < Mel(k) <= cf[c+1]  (c = 0 below cf[1])
        loWt[k]   = (cf[c+1] - Mel(k)) / (cf[c+1] - cf[c]),  cf[0] = mlo

    Wave2FBank then accumulates, for k = klo..khi::

        if c > 0:          fbank[c]   += loWt[k] * |X|
        if c < NUM_CHANS:  fbank[c+1] += (1 - loWt[k]) * |X|
    """
    nby2 = FFT_N // 2
    fres = SAMPLE_RATE / (FFT_N * 700.0)
    max_chan = NUM_CHANS + 1
    mlo = 0.0
    mhi = 1127.0 * np.log(1.0 + nby2 * fres)        # Mel(Nby2 + 1)
    cf = np.empty(max_chan + 1)                       # cf[0..27]
    cf[0] = mlo
    cf[1:] = np.arange(1, max_chan + 1) / max_chan * (mhi - mlo) + mlo

    w = np.zeros((NUM_CHANS + 1, nby2 + 1))           # row 0 is a dummy channel
    k = np.arange(2, nby2 + 1)                        # HTK bins klo..khi
    melk = 1127.0 * np.log(1.0 + (k - 1) * fres)
    # number of centre frequencies cf[1..27] strictly below melk == loChan
    lo_chan = np.searchsorted(cf[1:], melk, side="left")
    lo_wt = (cf[lo_chan + 1] - melk) / (cf[lo_chan + 1] - cf[lo_chan])
    fft_bin = k - 1
    for c, wt, b in zip(lo_chan, lo_wt, fft_bin):
        if c > 0:
            w[c, b] += wt
        if c < NUM_CHANS:
            w[c + 1, b] += 1.0 - wt
    return w[1:]                                      # channels 1..26


_FBANK_W = fbank_weights()


def log_fbank(mag: np.ndarray) -> np.ndarray:
    """Mel filterbank (Wave2FBank) then floor at 1.0 and natural log."""
    fb = mag @ _FBANK_W.T
    return np.log(np.maximum(fb, MEL_FLOOR))


def dct_matrix() -> np.ndarray:
    """HSigP FBank2MFCC: c[j] = sqrt(2/N) sum_{k=1..N} fbank[k] cos(pi j/N (k-0.5)),
    j = 1..NUM_CEPS, N = NUM_CHANS.  Returned as (NUM_CEPS, NUM_CHANS)."""
    j = np.arange(1, NUM_CEPS + 1)[:, None]
    k = np.arange(1, NUM_CHANS + 1)[None, :]
    return np.sqrt(2.0 / NUM_CHANS) * np.cos(np.pi * j / NUM_CHANS * (k - 0.5))


def lifter_weights() -> np.ndarray:
    """HSigP WeightCepstrum: c[j] *= 1 + L/2 sin(pi j / L), L = CEPLIFTER."""
    j = np.arange(1, NUM_CEPS + 1)
    return 1.0 + CEP_LIFTER / 2.0 * np.sin(np.pi * j / CEP_LIFTER)


def cepstra(fbank: np.ndarray) -> np.ndarray:
    """DCT + lifter: (T, 26) log filterbank -> (T, 12) liftered MFCCs."""
    return (fbank @ dct_matrix().T) * lifter_weights()[None, :]


# ---------------------------------------------------------------- dynamics
def regress(x: np.ndarray, win: int) -> np.ndarray:
    """HTK regression (HParm delta/accel):
    d_t = sum_{th=1..W} th (x_{t+th} - x_{t-th}) / (2 sum_{th=1..W} th^2),
    with the first/last frame replicated at the edges (index clamped)."""
    t = x.shape[0]
    if t == 0:
        return np.zeros_like(x)
    idx = np.arange(t)
    num = np.zeros_like(x)
    for th in range(1, win + 1):
        fwd = x[np.minimum(idx + th, t - 1)]
        bwd = x[np.maximum(idx - th, 0)]
        num += th * (fwd - bwd)
    denom = 2.0 * sum(th * th for th in range(1, win + 1))
    return num / denom


# ---------------------------------------------------------------- full pipeline
def statics_and_fbank(samples: np.ndarray):
    """Returns (statics (T,13) = [c1..c12, E], log fbank (T,26))."""
    frames = frame_signal(samples)
    energy = raw_log_energy(frames)
    win = pre_emphasise(frames) * hamming_window(WINDOW)[None, :]
    fb = log_fbank(magnitude_spectrum(win))
    cep = cepstra(fb)
    return np.concatenate([cep, energy[:, None]], axis=1), fb


def mfcc_e_d_a(samples: np.ndarray) -> np.ndarray:
    """HTK MFCC_E_D_A of a 16 kHz signal on the int16 scale -> (T, 39) float64."""
    statics, _ = statics_and_fbank(samples)
    d = regress(statics, DELTA_WIN)
    a = regress(d, ACC_WIN)
    return np.concatenate([statics, d, a], axis=1)


def coef_names() -> list[str]:
    base = [f"c{j}" for j in range(1, NUM_CEPS + 1)] + ["E"]
    return base + ["d" + b for b in base] + ["a" + b for b in base]


# ---------------------------------------------------------------- HTK file I/O
def read_htk(path: str):
    """Read an HTK parameter file (big-endian header: int32 nSamples,
    int32 sampPeriod, int16 sampSize, int16 parmKind; then float32 data).
    Returns (data (nSamples, sampSize/4) float64, sampPeriod, parmKind)."""
    with open(path, "rb") as f:
        hdr = f.read(12)
        if len(hdr) != 12:
            raise ValueError(f"{path}: short HTK header")
        nsamp, period, size, kind = struct.unpack(">iihh", hdr)
        if size <= 0 or size % 4:
            raise ValueError(f"{path}: bad sampSize {size}")
        dim = size // 4
        body = f.read()
    if len(body) < nsamp * size:
        raise ValueError(f"{path}: truncated ({len(body)} bytes, expected {nsamp * size})")
    data = np.frombuffer(body[: nsamp * size], dtype=">f4").reshape(nsamp, dim)
    return data.astype(np.float64), period, kind


def write_htk(path: str, data: np.ndarray, period: int = 100000,
              kind: int = PK_MFCC_E_D_A) -> None:
    """Write an HTK parameter file (big-endian float32)."""
    data = np.asarray(data, dtype=">f4")
    with open(path, "wb") as f:
        f.write(struct.pack(">iihh", data.shape[0], period, data.shape[1] * 4, kind))
        f.write(data.tobytes())


def read_wav_int16(path: str) -> np.ndarray:
    """Read a 16-bit PCM mono WAV as float64 samples on the int16 scale."""
    import wave
    with wave.open(path, "rb") as w:
        if w.getsampwidth() != 2:
            raise ValueError(f"{path}: expected 16-bit PCM, got {8 * w.getsampwidth()}-bit")
        nch = w.getnchannels()
        raw = w.readframes(w.getnframes())
    x = np.frombuffer(raw, dtype="<i2").astype(np.float64)
    if nch > 1:
        x = x.reshape(-1, nch).mean(axis=1)
    return x
