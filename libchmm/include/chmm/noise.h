// Additive noise at a given signal-to-noise ratio, for measuring how the recognition and the A/V
// conversion hold up in noise (the paper's future work; issue #7): Gaussian white noise, and babble
// made of other sentences summed. Deterministic for a given seed, so a noisy evaluation reruns
// exactly.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace chmm {

// The mean square of n samples (0 for none), accumulated in double.
double MeanPower(const float* x, size_t n);

// n samples of zero-mean, unit-variance Gaussian white noise from `seed`.
std::vector<float> WhiteNoise(size_t n, uint64_t seed);

// The leading and trailing silence of a sentence cut off: the 10 ms frames (at `rate` Hz) at either
// end whose power is below `floor` times the whole signal's mean power. A signal of silence only
// comes back empty.
std::vector<float> TrimSilence(const std::vector<float>& x, int rate, double floor = 0.01);

// Babble: n samples of the talkers spoken at once. Each talker is scaled to unit power, started at
// a random point of itself (from `seed`) and repeated as often as n needs; the sum is scaled to unit
// power. Throws std::invalid_argument for no talkers or a talker of no power.
std::vector<float> Babble(const std::vector<std::vector<float>>& talkers, size_t n, uint64_t seed);

// signal + g * noise, with g chosen so that 10 log10(P_signal / P_noise) = snr_db over the whole
// signal (P the mean power, silences included). Uses noise's first signal->size() samples. Throws
// std::invalid_argument when the noise is shorter than the signal, either has no power, or snr_db
// is not finite.
void AddNoiseAtSnr(std::vector<float>* signal, const std::vector<float>& noise, double snr_db);

}  // namespace chmm
