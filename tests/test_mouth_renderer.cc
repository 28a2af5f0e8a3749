// Mouth synthesis (Sec. 6, 6.1): typical-mouth selection and its file, the refinement restoring
// detail, the sensor-noise estimate on crops of known noise, the smoothing's frames and delay, and
// reproducible noise.
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "chmm/appearance.h"
#include "chmm/mouth_renderer.h"

namespace chmm {
namespace {

constexpr int kW = 16, kH = 10;

// Crops of a few smooth patterns (the "signal": 6 random amplitudes) plus Gaussian pixel noise.
std::vector<uint8_t> Crops(int n, double noise_sigma, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<uint8_t> out(static_cast<size_t>(n) * kW * kH * 3);
  for (int i = 0; i < n; ++i) {
    double a[6];
    for (double& v : a) v = 15.0 * z(rng);
    for (int y = 0; y < kH; ++y) {
      for (int x = 0; x < kW; ++x) {
        for (int c = 0; c < 3; ++c) {
          const double s = 128.0 + a[0] * std::sin(0.4 * x + c) + a[1] * std::cos(0.5 * y) +
                           a[2] * std::sin(0.3 * (x + y)) + a[3] * std::cos(0.7 * x - 0.2 * y) +
                           a[4] * ((x * y) % 7 - 3) / 3.0 + a[5] * (x > kW / 2 ? 0.5 : -0.5);
          const double v = s + noise_sigma * z(rng);
          out[(static_cast<size_t>(i) * kH * kW + y * kW + x) * 3 + c] =
              static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
        }
      }
    }
  }
  return out;
}

AppearanceModel Model(const std::vector<uint8_t>& crops, int num_coeffs) {
  AppearanceTrainer t(kW, kH);
  const int n = static_cast<int>(crops.size() / t.CropSize());
  for (int i = 0; i < n; ++i) t.AcceptCrop(crops.data() + static_cast<size_t>(i) * t.CropSize());
  AppearanceTrainerOptions o;
  o.num_coeffs = num_coeffs;
  return t.Train(o);
}

double Psnr(const uint8_t* a, const uint8_t* b, int n) {
  double se = 0.0;
  for (int i = 0; i < n; ++i) se += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
  return 10.0 * std::log10(255.0 * 255.0 / (se / n));
}

TEST(TypicalMouths, SelectsCoveringMouthsAndRoundTrips) {
  const std::vector<uint8_t> crops = Crops(600, 3.0, 1);
  const AppearanceModel m = Model(crops, 4);
  const TypicalMouths t = TypicalMouths::Select(m, crops.data(), 600, 50, 20);
  EXPECT_EQ(t.size(), 50);
  EXPECT_EQ(t.FeatureDim(), 12);
  EXPECT_EQ(t.Detail(), 20);
  // Every typical mouth is a training mouth: its own feature finds itself.
  for (int i = 0; i < t.size(); ++i) {
    EXPECT_EQ(t.Nearest(t.features().row(i).transpose()), i);
  }
  const ChannelCoeffs d = t.DetailFor(3, m);
  for (int c = 0; c < 3; ++c) EXPECT_EQ(d[c].size(), std::min(20, m.NumComponents(c) - 4));
  // Deterministic for a seed; the file round-trips and refuses damage.
  EXPECT_EQ(TypicalMouths::Select(m, crops.data(), 600, 50, 20).Serialize(), t.Serialize());
  const TypicalMouths back = TypicalMouths::Parse(t.Serialize(), "t");
  EXPECT_EQ(back.Serialize(), t.Serialize());
  std::string bad = t.Serialize();
  bad[40] ^= 4;
  EXPECT_THROW(TypicalMouths::Parse(bad, "t"), std::runtime_error);
  EXPECT_THROW(TypicalMouths::Parse(t.Serialize().substr(0, 30), "t"), std::runtime_error);
  EXPECT_THROW(TypicalMouths::Select(m, crops.data(), 0), std::invalid_argument);
  // Fewer crops than k: every crop at most once.
  EXPECT_LE(TypicalMouths::Select(m, crops.data(), 7, 50, 20).size(), 7);
}

TEST(MouthRenderer, RefinementRestoresDetail) {
  const std::vector<uint8_t> crops = Crops(400, 2.0, 2);
  const AppearanceModel m = Model(crops, 3);  // three coefficients of six: truncation loses detail
  const TypicalMouths t = TypicalMouths::Select(m, crops.data(), 400, 400, 200);
  MouthRenderOptions plain;
  plain.smooth = plain.refine = plain.noise = false;
  MouthRenderOptions refined = plain;
  refined.refine = true;
  const MouthRenderer a(m, t, plain), b(m, t, refined);
  const int size = m.CropSize();
  std::vector<uint8_t> ra(size), rb(size);
  double pa = 0.0, pb = 0.0;
  for (int i = 0; i < 20; ++i) {
    const uint8_t* crop = crops.data() + static_cast<size_t>(i) * size;
    const Eigen::VectorXf f = m.Project(crop);
    a.RenderOne(f, nullptr, ra.data());
    b.RenderOne(f, nullptr, rb.data());
    pa += Psnr(crop, ra.data(), size) / 20;
    pb += Psnr(crop, rb.data(), size) / 20;
  }
  EXPECT_GT(pb, pa + 3.0) << "refinement " << pb << " dB, expansion alone " << pa << " dB";
  // Without refinement the crop is Eq. 12's expansion, rounded.
  std::vector<uint8_t> want(size);
  const Eigen::VectorXf f = m.Project(crops.data());
  m.Expand(f, nullptr, want.data());
  a.RenderOne(f, nullptr, ra.data());
  EXPECT_EQ(ra, want);
}

TEST(MouthRenderer, SensorNoiseEstimateAndReproducibleNoise) {
  const std::vector<uint8_t> crops = Crops(800, 4.0, 3);
  const AppearanceModel m = Model(crops, 6);
  // Beyond the 6 components of the signal: 4 grey levels of noise plus the rounding's 1/sqrt(12).
  const std::array<double, kNumChannels> s = SensorNoiseSigma(m, 6);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(s[c], std::sqrt(16.0 + 1.0 / 12.0), 0.3) << c;
  // Fewer components leave signal in the estimate: more.
  EXPECT_GT(SensorNoiseSigma(m, 2)[0], s[0] + 1.0);
  MouthRenderOptions o;
  o.smooth = o.refine = false;
  o.seed = 9;
  MouthRenderer r1(m, TypicalMouths(), o), r2(m, TypicalMouths(), o);
  o.seed = 10;
  MouthRenderer r3(m, TypicalMouths(), o);
  const Eigen::VectorXf f = m.Project(crops.data());
  std::vector<uint8_t> a, b, c;
  r1.Push(f.data(), &a);
  r2.Push(f.data(), &b);
  r3.Push(f.data(), &c);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  // Reset starts the noise again.
  r1.Reset();
  std::vector<uint8_t> again;
  r1.Push(f.data(), &again);
  EXPECT_EQ(again, a);
}

TEST(MouthRenderer, SmoothingDelaysOneFrameAndAveragesThree) {
  const std::vector<uint8_t> crops = Crops(100, 1.0, 4);
  const AppearanceModel m = Model(crops, 3);
  MouthRenderOptions o;
  o.refine = o.noise = false;
  MouthRenderer r(m, TypicalMouths(), o);
  EXPECT_EQ(r.Delay(), 1);
  const int size = m.CropSize();
  std::vector<Eigen::VectorXf> f;
  for (int i = 0; i < 4; ++i) f.push_back(m.Project(crops.data() + static_cast<size_t>(i) * size));
  std::vector<uint8_t> out;
  EXPECT_EQ(r.Push(f[0].data(), &out), 0);
  EXPECT_EQ(r.Push(f[1].data(), &out), 1);
  EXPECT_EQ(r.Push(f[2].data(), &out), 1);
  EXPECT_EQ(r.Push(f[3].data(), &out), 1);
  EXPECT_EQ(r.Finish(&out), 1);
  ASSERT_EQ(out.size(), static_cast<size_t>(4 * size));
  const std::vector<Eigen::VectorXf> want = {(f[0] + f[1]) / 2, (f[0] + f[1] + f[2]) / 3,
                                             (f[1] + f[2] + f[3]) / 3, (f[2] + f[3]) / 2};
  std::vector<uint8_t> w(size);
  for (int k = 0; k < 4; ++k) {
    m.Expand(want[k], nullptr, w.data());
    for (int i = 0; i < size; ++i) {
      ASSERT_NEAR(int(out[static_cast<size_t>(k) * size + i]), int(w[i]), 1) << k;
    }
  }
  EXPECT_EQ(r.Finish(&out), 0);
  Eigen::VectorXf bad = f[0];
  bad[1] = NAN;
  EXPECT_THROW(r.Push(bad.data(), &out), std::invalid_argument);
}

}  // namespace
}  // namespace chmm
