// HTK-compatible MFCC. The steps and their order follow HTK's HParm.c/HSigP.c (ConvertFrame,
// PreEmphasise, Ham, InitFBank, Wave2FBank, FBank2MFCC, WeightCepstrum, AddRegression); the comments
// name the HTK function each piece reproduces. Arithmetic is in double (HTK uses float), so values
// agree with HTK to float precision rather than bit for bit.
#include "chmm/mfcc.h"

#include <unsupported/Eigen/FFT>

#include <algorithm>
#include <cmath>
#include <complex>
#include <sstream>
#include <stdexcept>

namespace chmm {

namespace {

constexpr double kPi = 3.14159265358979323846;

// HTK's Mel(): 1127 ln(1 + f/700).
double MelOfHz(double hz) { return 1127.0 * std::log(1.0 + hz / 700.0); }

}  // namespace

// ---------------------------------------------------------------------------------------------------
// MfccOptions

int MfccOptions::WindowSize() const {
  return static_cast<int>(std::lround(sample_rate * window_ms / 1000.0));
}

int MfccOptions::FrameShift() const {
  return static_cast<int>(std::lround(sample_rate * shift_ms / 1000.0));
}

int MfccOptions::FftSize() const {
  int n = 2;
  while (n < WindowSize()) n *= 2;
  return n;
}

int MfccOptions::StaticDim() const { return num_ceps + (add_energy ? 1 : 0); }

int MfccOptions::Dim() const {
  int blocks = 1 + (delta_window > 0 ? 1 : 0) + (delta_window > 0 && accel_window > 0 ? 1 : 0);
  return StaticDim() * blocks;
}

uint16_t MfccOptions::ParmKind() const {
  uint16_t kind = 6;  // MFCC
  if (add_energy) kind |= 0100;
  if (delta_window > 0) kind |= 0400;
  if (delta_window > 0 && accel_window > 0) kind |= 01000;
  return kind;
}

std::string MfccOptions::ParmKindName() const {
  std::string name = "MFCC";
  if (add_energy) name += "_E";
  if (delta_window > 0) name += "_D";
  if (delta_window > 0 && accel_window > 0) name += "_A";
  return name;
}

std::string MfccOptions::Validate() const {
  std::ostringstream err;
  const double nyquist = sample_rate / 2.0;
  if (!(sample_rate >= 1000.0 && sample_rate <= 192000.0)) {
    err << "sample rate " << sample_rate << " Hz is outside 1000..192000";
  } else if (!(window_ms > 0.0) || WindowSize() < 16) {
    err << "window of " << window_ms << " ms is shorter than 16 samples";
  } else if (!(shift_ms > 0.0) || FrameShift() < 1) {
    err << "frame shift of " << shift_ms << " ms is shorter than one sample";
  } else if (!(preemph >= 0.0 && preemph < 1.0)) {
    err << "preemph " << preemph << " is outside [0, 1)";
  } else if (num_chans < 2 || num_chans > 256) {
    err << "num-chans " << num_chans << " is outside 2..256";
  } else if (num_ceps < 1 || num_ceps >= num_chans) {
    err << "num-ceps " << num_ceps << " must be in 1.." << num_chans - 1 << " (below num-chans)";
  } else if (cep_lifter < 0) {
    err << "ceplifter " << cep_lifter << " is negative";
  } else if (lo_freq > nyquist || hi_freq > nyquist) {
    err << "lo-freq/hi-freq above the Nyquist frequency " << nyquist << " Hz";
  } else if (lo_freq >= 0.0 && hi_freq >= 0.0 && lo_freq >= hi_freq) {
    err << "lo-freq " << lo_freq << " Hz is not below hi-freq " << hi_freq << " Hz";
  } else if (!(mel_floor > 0.0)) {
    err << "mel floor must be positive";
  } else if (!(energy_floor > 0.0)) {
    err << "energy-floor must be positive";
  } else if (delta_window < 0 || delta_window > 50 || accel_window < 0 || accel_window > 50) {
    err << "delta-window and accel-window must be in 0..50";
  }
  return err.str();
}

// ---------------------------------------------------------------------------------------------------
// MfccComputer

struct MfccComputer::Impl {
  int win = 0;
  int fft_n = 0;
  int klo = 0;  // HTK bin numbers: bin k is FFT bin k-1; klo..khi are used
  int khi = 0;
  std::vector<double> hamming;
  std::vector<int> lo_chan;    // indexed by HTK bin k (1-based; [0] unused)
  std::vector<double> lo_wt;   // weight of |X_k| going to channel lo_chan[k]
  std::vector<double> dct;     // num_ceps x num_chans, with sqrt(2/N) and the lifter folded in
  Eigen::FFT<double> fft;
  std::vector<double> frame;
  std::vector<std::complex<double>> spectrum;
  std::vector<double> fbank;
};

MfccComputer::MfccComputer(const MfccOptions& opts) : opts_(opts), impl_(new Impl) {
  const std::string err = opts.Validate();
  if (!err.empty()) throw std::invalid_argument("MFCC options: " + err);
  Impl& m = *impl_;
  m.win = opts.WindowSize();
  m.fft_n = opts.FftSize();
  const int nby2 = m.fft_n / 2;
  const int nchan = opts.num_chans;

  // Ham(): 0.54 - 0.46 cos(2 pi (i-1) / (N-1)), i = 1..N.
  m.hamming.resize(m.win);
  for (int i = 0; i < m.win; ++i) {
    m.hamming[i] = opts.use_hamming ? 0.54 - 0.46 * std::cos(2.0 * kPi * i / (m.win - 1)) : 1.0;
  }

  // InitFBank(): fres turns an HTK bin number into mel; channel centres are equally spaced in mel
  // between mlo and mhi, with num_chans + 1 edges.
  const double sample_period_100ns = 1.0e7 / opts.sample_rate;
  const double fres = 1.0e7 / (sample_period_100ns * m.fft_n * 700.0);
  auto mel_of_bin = [fres](int k) { return 1127.0 * std::log(1.0 + (k - 1) * fres); };
  m.klo = 2;
  m.khi = nby2;
  double mlo = 0.0;
  double mhi = mel_of_bin(nby2 + 1);
  if (opts.lo_freq >= 0.0) {
    m.klo = std::max(2, static_cast<int>(opts.lo_freq * sample_period_100ns * 1.0e-7 * m.fft_n + 2.5));
    mlo = MelOfHz(opts.lo_freq);
  }
  if (opts.hi_freq >= 0.0) {
    m.khi = std::min(nby2, static_cast<int>(opts.hi_freq * sample_period_100ns * 1.0e-7 * m.fft_n + 0.5));
    mhi = MelOfHz(opts.hi_freq);
  }
  const int max_chan = nchan + 1;
  std::vector<double> cf(max_chan + 1);
  for (int c = 1; c <= max_chan; ++c) cf[c] = static_cast<double>(c) / max_chan * (mhi - mlo) + mlo;
  m.lo_chan.assign(nby2 + 1, -1);
  m.lo_wt.assign(nby2 + 1, 0.0);
  for (int k = 1, chan = 1; k <= nby2; ++k) {
    if (k < m.klo || k > m.khi) continue;
    const double melk = mel_of_bin(k);
    while (chan <= max_chan && cf[chan] < melk) ++chan;
    m.lo_chan[k] = chan - 1;
    const int lc = chan - 1;
    m.lo_wt[k] = lc > 0 ? (cf[lc + 1] - melk) / (cf[lc + 1] - cf[lc]) : (cf[1] - melk) / (cf[1] - mlo);
  }

  // FBank2MFCC() and WeightCepstrum(): c_j = sqrt(2/N) sum_k f_k cos(pi j (k - 0.5) / N), then
  // c_j *= 1 + L/2 sin(pi j / L).
  const double mfnorm = std::sqrt(2.0 / nchan);
  m.dct.resize(static_cast<size_t>(opts.num_ceps) * nchan);
  for (int j = 1; j <= opts.num_ceps; ++j) {
    const double lift =
        opts.cep_lifter > 0 ? 1.0 + opts.cep_lifter / 2.0 * std::sin(kPi * j / opts.cep_lifter) : 1.0;
    for (int k = 1; k <= nchan; ++k) {
      m.dct[(j - 1) * nchan + (k - 1)] = lift * mfnorm * std::cos(kPi * j / nchan * (k - 0.5));
    }
  }

  m.fft.SetFlag(Eigen::FFT<double>::HalfSpectrum);
  m.frame.assign(m.fft_n, 0.0);
  m.fbank.assign(nchan + 1, 0.0);
}

MfccComputer::~MfccComputer() = default;

void MfccComputer::ComputeLogFbank(const float* window, double* out) const {
  Impl& m = *impl_;
  const int n = m.win;
  double* s = m.frame.data();
  for (int i = 0; i < n; ++i) s[i] = window[i];
  // PreEmphasise(): s[i] -= k s[i-1] from the end, and s[1] *= 1 - k (per frame, as HTK).
  const double k = opts_.preemph;
  for (int i = n - 1; i >= 1; --i) s[i] -= k * s[i - 1];
  s[0] *= 1.0 - k;
  for (int i = 0; i < n; ++i) s[i] *= m.hamming[i];
  std::fill(m.frame.begin() + n, m.frame.end(), 0.0);
  m.fft.fwd(m.spectrum, m.frame);

  // Wave2FBank(): each used bin's magnitude is split between its two neighbouring channels.
  std::fill(m.fbank.begin(), m.fbank.end(), 0.0);
  const int nchan = opts_.num_chans;
  for (int kb = m.klo; kb <= m.khi; ++kb) {
    const std::complex<double> x = m.spectrum[kb - 1];
    const double ek = opts_.use_power ? std::norm(x) : std::abs(x);
    const int bin = m.lo_chan[kb];
    const double t1 = m.lo_wt[kb] * ek;
    if (bin > 0) m.fbank[bin] += t1;
    if (bin < nchan) m.fbank[bin + 1] += ek - t1;
  }
  for (int c = 1; c <= nchan; ++c) out[c - 1] = std::log(std::max(m.fbank[c], opts_.mel_floor));
}

void MfccComputer::ComputeStatics(const float* window, float* out) const {
  const Impl& m = *impl_;
  const int nchan = opts_.num_chans;
  double fb[256];
  // RAWENERGY: the energy of the frame as it came, before pre-emphasis and the window.
  double energy = 0.0;
  if (opts_.add_energy) {
    if (opts_.raw_energy) {
      for (int i = 0; i < m.win; ++i) energy += static_cast<double>(window[i]) * window[i];
    }
  }
  ComputeLogFbank(window, fb);
  if (opts_.add_energy && !opts_.raw_energy) {
    for (int i = 0; i < m.win; ++i) energy += m.frame[i] * m.frame[i];
  }
  for (int j = 0; j < opts_.num_ceps; ++j) {
    const double* row = m.dct.data() + static_cast<size_t>(j) * nchan;
    double c = 0.0;
    for (int kc = 0; kc < nchan; ++kc) c += row[kc] * fb[kc];
    out[j] = static_cast<float>(c);
  }
  if (opts_.add_energy) {
    out[opts_.num_ceps] = static_cast<float>(std::log(std::max(energy, opts_.energy_floor)));
  }
}

// ---------------------------------------------------------------------------------------------------
// OnlineMfcc

float* OnlineMfcc::FrameStore::Append() {
  buf_.resize(buf_.size() + dim_);
  return buf_.data() + buf_.size() - dim_;
}

void OnlineMfcc::FrameStore::DropBefore(int64_t t) {
  if (t <= first_) return;
  t = std::min(t, end());
  skip_ += t - first_;
  first_ = t;
  // Erase lazily so dropping costs O(1) amortised per frame.
  if (skip_ >= 256 && static_cast<size_t>(skip_ * dim_) * 2 >= buf_.size()) {
    buf_.erase(buf_.begin(), buf_.begin() + skip_ * dim_);
    skip_ = 0;
  }
}

void OnlineMfcc::FrameStore::Clear() {
  buf_.clear();
  first_ = 0;
  skip_ = 0;
}

OnlineMfcc::OnlineMfcc(const MfccOptions& opts)
    : computer_(opts),
      static_dim_(opts.StaticDim()),
      dim_(opts.Dim()),
      win_(opts.WindowSize()),
      shift_(opts.FrameShift()),
      dwin_(opts.delta_window),
      awin_(opts.delta_window > 0 ? opts.accel_window : 0),
      statics_(opts.StaticDim()),
      deltas_(opts.StaticDim()) {}

OnlineMfcc::~OnlineMfcc() = default;

void OnlineMfcc::Reset() {
  finished_ = false;
  samples_in_ = 0;
  taken_ = 0;
  pending_.clear();
  pending_first_ = 0;
  statics_.Clear();
  deltas_.Clear();
  ready_.clear();
}

void OnlineMfcc::AcceptWaveform(const float* samples, size_t n) {
  if (finished_) throw std::logic_error("OnlineMfcc: AcceptWaveform after InputFinished");
  pending_.insert(pending_.end(), samples, samples + n);
  samples_in_ += static_cast<int64_t>(n);
  Advance();
}

void OnlineMfcc::InputFinished() {
  finished_ = true;
  Advance();
}

int64_t OnlineMfcc::NumFramesReady() const {
  return taken_ + static_cast<int64_t>(ready_.size() / dim_);
}

int64_t OnlineMfcc::TakeFrames(std::vector<float>* out) {
  const int64_t n = static_cast<int64_t>(ready_.size() / dim_);
  out->insert(out->end(), ready_.begin(), ready_.end());
  ready_.clear();
  taken_ += n;
  return n;
}

// AddRegression(): d_t = sum_{i=1..W} i (x_{t+i} - x_{t-i}) / (2 sum i^2), frame numbers clamped to
// 0..n-1 (HTK's replication of the first and last frames).
void OnlineMfcc::Regress(const FrameStore& in, int64_t n, int64_t t, int window, int dim,
                         float* out) const {
  double denom = 0.0;
  for (int i = 1; i <= window; ++i) denom += static_cast<double>(i) * i;
  denom *= 2.0;
  for (int d = 0; d < dim; ++d) {
    double acc = 0.0;
    for (int i = 1; i <= window; ++i) {
      const int64_t fwd = std::min(t + i, n - 1);
      const int64_t back = std::max<int64_t>(t - i, 0);
      acc += i * (static_cast<double>(in.At(fwd)[d]) - in.At(back)[d]);
    }
    out[d] = static_cast<float>(acc / denom);
  }
}

void OnlineMfcc::Advance() {
  // Statics for every complete window.
  int64_t ns = statics_.end();
  while ((ns * shift_ + win_) <= pending_first_ + static_cast<int64_t>(pending_.size())) {
    computer_.ComputeStatics(pending_.data() + (ns * shift_ - pending_first_), statics_.Append());
    ++ns;
  }
  // Samples before the next window's start are no longer needed.
  const int64_t keep_from = ns * shift_;
  if (keep_from > pending_first_) {
    const int64_t drop = std::min<int64_t>(keep_from - pending_first_, pending_.size());
    pending_.erase(pending_.begin(), pending_.begin() + drop);
    pending_first_ += drop;
  }

  // A stage's frame t is known once its input has frame t + window, or the input is complete.
  int64_t nd = ns;
  if (dwin_ > 0) {
    nd = deltas_.end();
    while (finished_ ? nd < ns : nd + dwin_ < ns) {
      Regress(statics_, ns, nd, dwin_, static_dim_, deltas_.Append());
      ++nd;
    }
  }
  const int64_t first_out = NumFramesReady();
  int64_t na = first_out;
  if (awin_ > 0) {
    while (finished_ ? na < nd : na + awin_ < nd) ++na;
  } else {
    na = nd;
  }
  // Assemble frames first_out .. na-1.
  const size_t old = ready_.size();
  ready_.resize(old + static_cast<size_t>(na - first_out) * dim_);
  float* out = ready_.data() + old;
  for (int64_t t = first_out; t < na; ++t, out += dim_) {
    std::copy(statics_.At(t), statics_.At(t) + static_dim_, out);
    if (dwin_ > 0) std::copy(deltas_.At(t), deltas_.At(t) + static_dim_, out + static_dim_);
    if (awin_ > 0) Regress(deltas_, nd, t, awin_, static_dim_, out + 2 * static_dim_);
  }
  // Keep what later frames still need: statics for the deltas (and the output), deltas for the
  // accelerations.
  statics_.DropBefore(std::min(na, dwin_ > 0 ? nd - dwin_ : na));
  if (dwin_ > 0) deltas_.DropBefore(std::min(na, awin_ > 0 ? na - awin_ : na));
}

std::vector<float> ComputeMfcc(const MfccOptions& opts, const float* samples, size_t n,
                               int64_t* num_frames) {
  OnlineMfcc mfcc(opts);
  mfcc.AcceptWaveform(samples, n);
  mfcc.InputFinished();
  std::vector<float> out;
  const int64_t frames = mfcc.TakeFrames(&out);
  if (num_frames) *num_frames = frames;
  return out;
}

}  // namespace chmm
