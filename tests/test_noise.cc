// Additive noise (chmm/noise.h): the SNR that is asked for is the SNR that results, white noise is
// white, babble is the talkers at equal power, and everything reruns exactly from its seed.
#include "chmm/noise.h"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <stdexcept>
#include <vector>

namespace chmm {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<float> Tone(size_t n, double freq, double amp, int rate = 16000) {
  std::vector<float> x(n);
  for (size_t i = 0; i < n; ++i) x[i] = static_cast<float>(amp * std::sin(2 * kPi * freq * i / rate));
  return x;
}

double SnrDb(const std::vector<float>& clean, const std::vector<float>& noisy) {
  std::vector<float> diff(clean.size());
  for (size_t i = 0; i < clean.size(); ++i) diff[i] = noisy[i] - clean[i];
  return 10.0 * std::log10(MeanPower(clean.data(), clean.size()) / MeanPower(diff.data(), diff.size()));
}

TEST(Noise, MeanPowerOfKnownSignals) {
  EXPECT_EQ(MeanPower(nullptr, 0), 0.0);
  const std::vector<float> tone = Tone(16000, 100.0, 2.0);  // whole periods: power A^2 / 2
  EXPECT_NEAR(MeanPower(tone.data(), tone.size()), 2.0, 1e-4);
}

TEST(Noise, WhiteNoiseIsUnitVarianceFlatAndRepeatable) {
  const size_t n = 1 << 16;
  const std::vector<float> a = WhiteNoise(n, 7), b = WhiteNoise(n, 7), c = WhiteNoise(n, 8);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  double mean = 0.0;
  for (float v : a) mean += v;
  mean /= n;
  EXPECT_NEAR(mean, 0.0, 0.02);
  EXPECT_NEAR(MeanPower(a.data(), n), 1.0, 0.02);
  // Flat spectrum: the lag-1 and lag-5 autocorrelations are near 0 (a coloured noise is not).
  for (size_t lag : {1u, 5u}) {
    double r = 0.0;
    for (size_t i = lag; i < n; ++i) r += double(a[i]) * a[i - lag];
    EXPECT_NEAR(r / n, 0.0, 0.02) << "lag " << lag;
  }
}

TEST(Noise, AddNoiseGivesTheSnrAskedFor) {
  const std::vector<float> clean = Tone(32000, 220.0, 0.3);
  for (double snr : {20.0, 10.0, 0.0, -5.0}) {
    std::vector<float> noisy = clean;
    AddNoiseAtSnr(&noisy, WhiteNoise(clean.size() + 100, 3), snr);
    EXPECT_NEAR(SnrDb(clean, noisy), snr, 1e-3) << snr;
  }
  // The noise's own level does not matter, only its shape.
  std::vector<float> loud = WhiteNoise(clean.size(), 3);
  for (float& v : loud) v *= 1000.0f;
  std::vector<float> noisy = clean;
  AddNoiseAtSnr(&noisy, loud, 10.0);
  EXPECT_NEAR(SnrDb(clean, noisy), 10.0, 1e-3);
}

TEST(Noise, AddNoiseRejectsWhatCannotGiveAnSnr) {
  std::vector<float> clean = Tone(1000, 220.0, 0.3);
  EXPECT_THROW(AddNoiseAtSnr(&clean, WhiteNoise(999, 1), 10.0), std::invalid_argument);
  EXPECT_THROW(AddNoiseAtSnr(&clean, std::vector<float>(1000, 0.0f), 10.0), std::invalid_argument);
  EXPECT_THROW(AddNoiseAtSnr(&clean, WhiteNoise(1000, 1), NAN), std::invalid_argument);
  EXPECT_THROW(AddNoiseAtSnr(&clean, WhiteNoise(1000, 1), INFINITY), std::invalid_argument);
  std::vector<float> silence(1000, 0.0f);
  EXPECT_THROW(AddNoiseAtSnr(&silence, WhiteNoise(1000, 1), 10.0), std::invalid_argument);
}

TEST(Noise, TrimSilenceCutsTheEndsOnly) {
  std::vector<float> x(1600, 0.0f);                      // 100 ms of silence
  const std::vector<float> speech = Tone(3200, 300, 0.5);  // 200 ms
  x.insert(x.end(), speech.begin(), speech.end());
  x.insert(x.end(), 800, 0.0f);  // a 50 ms pause inside
  x.insert(x.end(), speech.begin(), speech.end());
  x.insert(x.end(), 2400, 0.0f);
  const std::vector<float> t = TrimSilence(x, 16000);
  EXPECT_EQ(t.size(), 3200u + 800u + 3200u);
  EXPECT_FLOAT_EQ(t[160], x[1600 + 160]);
  EXPECT_TRUE(TrimSilence(std::vector<float>(1600, 0.0f), 16000).empty());
}

TEST(Noise, BabbleHasEveryTalkerAtEqualPower) {
  // Two tones at very different levels: in the babble they come out at the same power.
  const std::vector<std::vector<float>> talkers = {Tone(16000, 250.0, 0.01),
                                                   Tone(16000, 1000.0, 0.8)};
  const size_t n = 40000;  // longer than each talker: they repeat
  const std::vector<float> b = Babble(talkers, n, 11);
  EXPECT_EQ(b, Babble(talkers, n, 11));
  EXPECT_NEAR(MeanPower(b.data(), n), 1.0, 1e-4);
  auto power_at = [&](double f) {
    std::complex<double> s = 0.0;
    for (size_t i = 0; i < n; ++i) s += double(b[i]) * std::polar(1.0, -2 * kPi * f * i / 16000);
    return std::norm(s) / (double(n) * n);
  };
  EXPECT_NEAR(power_at(250.0) / power_at(1000.0), 1.0, 0.05);
  EXPECT_THROW(Babble({}, 10, 1), std::invalid_argument);
  EXPECT_THROW(Babble({std::vector<float>(100, 0.0f)}, 10, 1), std::invalid_argument);
}

}  // namespace
}  // namespace chmm
