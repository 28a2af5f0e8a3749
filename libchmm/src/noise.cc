// Additive noise at a given SNR (see noise.h).
#include "chmm/noise.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

namespace chmm {

double MeanPower(const float* x, size_t n) {
  if (n == 0) return 0.0;
  double sum = 0.0;
  for (size_t i = 0; i < n; ++i) sum += static_cast<double>(x[i]) * x[i];
  return sum / static_cast<double>(n);
}

std::vector<float> WhiteNoise(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::vector<float> out(n);
  for (float& v : out) v = static_cast<float>(gauss(rng));
  return out;
}

std::vector<float> TrimSilence(const std::vector<float>& x, int rate, double floor) {
  const size_t frame = static_cast<size_t>(std::max(1, rate / 100));
  const double threshold = floor * MeanPower(x.data(), x.size());
  const size_t frames = x.size() / frame;
  auto loud = [&](size_t f) { return MeanPower(x.data() + f * frame, frame) > threshold; };
  size_t first = 0, last = frames;
  while (first < frames && !loud(first)) ++first;
  while (last > first && !loud(last - 1)) --last;
  if (first >= last) return {};
  return std::vector<float>(x.begin() + static_cast<std::ptrdiff_t>(first * frame),
                            x.begin() + static_cast<std::ptrdiff_t>(last * frame));
}

std::vector<float> Babble(const std::vector<std::vector<float>>& talkers, size_t n, uint64_t seed) {
  if (talkers.empty()) throw std::invalid_argument("babble needs at least one talker");
  std::mt19937_64 rng(seed);
  std::vector<double> sum(n, 0.0);
  for (const std::vector<float>& t : talkers) {
    const double power = MeanPower(t.data(), t.size());
    if (!(power > 0.0)) throw std::invalid_argument("babble: a talker has no power");
    const double gain = 1.0 / std::sqrt(power);
    size_t at = std::uniform_int_distribution<size_t>(0, t.size() - 1)(rng);
    for (size_t i = 0; i < n; ++i) {
      sum[i] += gain * t[at];
      if (++at == t.size()) at = 0;
    }
  }
  double power = 0.0;
  for (double v : sum) power += v * v;
  power = n > 0 ? power / static_cast<double>(n) : 0.0;
  const double gain = power > 0.0 ? 1.0 / std::sqrt(power) : 0.0;
  std::vector<float> out(n);
  for (size_t i = 0; i < n; ++i) out[i] = static_cast<float>(gain * sum[i]);
  return out;
}

void AddNoiseAtSnr(std::vector<float>* signal, const std::vector<float>& noise, double snr_db) {
  if (!std::isfinite(snr_db)) throw std::invalid_argument("the SNR must be a finite number of dB");
  if (noise.size() < signal->size()) {
    throw std::invalid_argument("the noise is shorter than the signal");
  }
  const double ps = MeanPower(signal->data(), signal->size());
  const double pn = MeanPower(noise.data(), signal->size());
  if (!(ps > 0.0)) throw std::invalid_argument("the signal has no power: no SNR can be set");
  if (!(pn > 0.0)) throw std::invalid_argument("the noise has no power");
  const double gain = std::sqrt(ps / (pn * std::pow(10.0, snr_db / 10.0)));
  for (size_t i = 0; i < signal->size(); ++i) {
    (*signal)[i] = static_cast<float>((*signal)[i] + gain * noise[i]);
  }
}

}  // namespace chmm
