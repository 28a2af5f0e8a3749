// MFCC front end: HTK golden values, frame counts, streaming equals batch, edge handling.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include "chmm/mfcc.h"
#include "testutil.h"

namespace chmm {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The golden signal of tests/reference/make_golden.py (see tests/reference/README.md).
std::vector<float> GoldenSignal(int n) {
  std::vector<float> s(n);
  uint64_t x = 1;
  for (int i = 0; i < n; ++i) {
    x = (1103515245ULL * x + 12345ULL) % 2147483648ULL;
    const int noise = static_cast<int>(x % 401) - 200;
    const double tone = 3000.0 * std::sin(2 * kPi * 300.0 * i / 16000.0) +
                        1500.0 * std::sin(2 * kPi * 2100.0 * i / 16000.0);
    s[i] = static_cast<float>(std::nearbyint(tone) + noise);
  }
  return s;
}

std::vector<float> Noise(int n, unsigned seed, float amp) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.0f, amp);
  std::vector<float> s(n);
  for (float& v : s) v = std::nearbyint(g(rng));
  return s;
}

TEST(MfccOptions, DefaultsAreThePapersSetUp) {
  MfccOptions o;
  EXPECT_EQ(o.Validate(), "");
  EXPECT_EQ(o.WindowSize(), 400);
  EXPECT_EQ(o.FrameShift(), 160);
  EXPECT_EQ(o.FftSize(), 512);
  EXPECT_EQ(o.StaticDim(), 13);
  EXPECT_EQ(o.Dim(), 39);
  EXPECT_DOUBLE_EQ(o.FrameRate(), 100.0);
  EXPECT_EQ(o.ParmKind(), 838);
  EXPECT_EQ(o.ParmKindName(), "MFCC_E_D_A");
}

TEST(MfccOptions, VariantsChangeTheDimensionAndKind) {
  MfccOptions o;
  o.add_energy = false;
  EXPECT_EQ(o.Dim(), 36);
  EXPECT_EQ(o.ParmKindName(), "MFCC_D_A");
  o.accel_window = 0;
  EXPECT_EQ(o.Dim(), 24);
  o.delta_window = 0;
  o.accel_window = 2;  // no accelerations without deltas
  EXPECT_EQ(o.Dim(), 12);
  EXPECT_EQ(o.ParmKind(), 6);
}

TEST(MfccOptions, BadSettingsAreNamed) {
  MfccOptions o;
  o.num_ceps = 30;
  EXPECT_NE(o.Validate().find("num-ceps"), std::string::npos);
  o = MfccOptions();
  o.preemph = 1.5;
  EXPECT_NE(o.Validate().find("preemph"), std::string::npos);
  o = MfccOptions();
  o.lo_freq = 5000;
  o.hi_freq = 4000;
  EXPECT_NE(o.Validate().find("lo-freq"), std::string::npos);
  EXPECT_THROW(OnlineMfcc bad(o), std::invalid_argument);
}

// Golden values from the independent numpy implementation of the HTK definitions.
TEST(Mfcc, MatchesHtkGoldenValues) {
  std::ifstream in(test::SourceDir() + "/tests/data/mfcc_golden.txt");
  ASSERT_TRUE(in) << "tests/data/mfcc_golden.txt is missing";
  std::string line;
  int frames = -1, dim = -1;
  std::vector<std::vector<double>> golden;
  std::vector<double> fbank0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    if (line.rfind("fbank0", 0) == 0) {
      std::string tag;
      ls >> tag;
      double v;
      while (ls >> v) fbank0.push_back(v);
      continue;
    }
    if (frames < 0) {
      ls >> frames >> dim;
      continue;
    }
    std::vector<double> row;
    double v;
    while (ls >> v) row.push_back(v);
    ASSERT_EQ(static_cast<int>(row.size()), dim);
    golden.push_back(row);
  }
  ASSERT_EQ(dim, 39);
  ASSERT_EQ(static_cast<int>(golden.size()), frames);
  ASSERT_EQ(fbank0.size(), 26u);

  const std::vector<float> sig = GoldenSignal(8000);
  MfccOptions opts;
  int64_t n = 0;
  const std::vector<float> got = ComputeMfcc(opts, sig.data(), sig.size(), &n);
  ASSERT_EQ(n, frames);
  for (int t = 0; t < frames; ++t) {
    for (int d = 0; d < dim; ++d) {
      const double want = golden[t][d];
      EXPECT_NEAR(got[t * dim + d], want, 2e-4 + 2e-5 * std::fabs(want)) << "frame " << t << " coef " << d;
    }
  }
  MfccComputer comp(opts);
  double fb[26];
  comp.ComputeLogFbank(sig.data(), fb);
  for (int c = 0; c < 26; ++c) EXPECT_NEAR(fb[c], fbank0[c], 1e-6 + 1e-7 * std::fabs(fbank0[c])) << "channel " << c;
}

TEST(Mfcc, FrameCountIsHtks) {
  MfccOptions opts;
  for (int n : {0, 1, 399, 400, 401, 559, 560, 1600, 16000, 48123}) {
    const std::vector<float> s = Noise(n, 7, 100.0f);
    int64_t frames = -1;
    const std::vector<float> out = ComputeMfcc(opts, s.data(), s.size(), &frames);
    const int64_t want = n < 400 ? 0 : (n - 400) / 160 + 1;
    EXPECT_EQ(frames, want) << n << " samples";
    EXPECT_EQ(out.size(), static_cast<size_t>(want) * 39);
  }
}

TEST(Mfcc, StreamingEqualsBatchBitForBit) {
  const std::vector<float> sig = Noise(24000, 3, 2000.0f);
  MfccOptions opts;
  int64_t n = 0;
  const std::vector<float> batch = ComputeMfcc(opts, sig.data(), sig.size(), &n);
  std::mt19937 rng(11);
  for (int chunk : {1, 7, 160, 399, 401, 1600, 16000, -1}) {
    OnlineMfcc online(opts);
    std::vector<float> out;
    size_t pos = 0;
    std::uniform_int_distribution<int> pick(1, 3000);
    while (pos < sig.size()) {
      const size_t len = std::min(sig.size() - pos, static_cast<size_t>(chunk > 0 ? chunk : pick(rng)));
      online.AcceptWaveform(sig.data() + pos, len);
      pos += len;
      online.TakeFrames(&out);
    }
    online.InputFinished();
    online.TakeFrames(&out);
    ASSERT_EQ(out.size(), batch.size()) << "chunk " << chunk;
    EXPECT_EQ(0, std::memcmp(out.data(), batch.data(), out.size() * sizeof(float))) << "chunk " << chunk;
  }
}

TEST(Mfcc, FramesWaitOnlyForTheirLookAhead) {
  MfccOptions opts;
  OnlineMfcc online(opts);
  const std::vector<float> sig = Noise(400 + 160 * 9, 5, 500.0f);  // 10 complete windows
  online.AcceptWaveform(sig.data(), sig.size());
  // Deltas need 2 frames ahead and accelerations 2 more deltas: 4 frames of look-ahead.
  EXPECT_EQ(online.NumFramesReady(), 6);
  online.InputFinished();
  EXPECT_EQ(online.NumFramesReady(), 10);
  std::vector<float> out;
  EXPECT_EQ(online.TakeFrames(&out), 10);
  EXPECT_EQ(online.NumFramesTaken(), 10);
  online.Reset();
  EXPECT_EQ(online.NumFramesReady(), 0);
  online.AcceptWaveform(sig.data(), sig.size());
  online.InputFinished();
  std::vector<float> again;
  online.TakeFrames(&again);
  EXPECT_EQ(out, again);
}

TEST(Mfcc, SilenceGivesFiniteFramesWithZeroDynamics) {
  MfccOptions opts;
  const std::vector<float> zeros(16000, 0.0f);
  int64_t n = 0;
  const std::vector<float> out = ComputeMfcc(opts, zeros.data(), zeros.size(), &n);
  ASSERT_EQ(n, 98);
  for (int t = 0; t < n; ++t) {
    for (int d = 0; d < 39; ++d) ASSERT_TRUE(std::isfinite(out[t * 39 + d]));
    EXPECT_FLOAT_EQ(out[t * 39 + 12], 0.0f);  // log of the energy floor 1.0
    for (int d = 13; d < 39; ++d) EXPECT_FLOAT_EQ(out[t * 39 + d], 0.0f);
  }
}

TEST(Mfcc, DeltasFollowHtksRegressionWithReplicatedEdges) {
  // A linear ramp of energy: a window of constant samples at level a has E = log(400 a^2).
  MfccOptions opts;
  opts.accel_window = 0;
  std::vector<float> s;
  const int frames = 12;
  for (int t = 0; t < frames; ++t) {
    // Each frame's window starts at t*160; only complete, non-overlapping data matter for this check,
    // so give every sample its own level and check deltas against the statics themselves.
    for (int i = 0; i < 160; ++i) s.push_back(static_cast<float>(100 + 37 * t + (i % 13)));
  }
  s.resize(s.size() + 240, 50.0f);
  int64_t n = 0;
  const std::vector<float> out = ComputeMfcc(opts, s.data(), s.size(), &n);
  ASSERT_GT(n, 5);
  auto st = [&](int64_t t, int d) { return static_cast<double>(out[std::clamp<int64_t>(t, 0, n - 1) * 26 + d]); };
  for (int64_t t = 0; t < n; ++t) {
    for (int d = 0; d < 13; ++d) {
      const double want = (1 * (st(t + 1, d) - st(t - 1, d)) + 2 * (st(t + 2, d) - st(t - 2, d))) / 10.0;
      EXPECT_NEAR(out[t * 26 + 13 + d], want, 1e-4 + 1e-5 * std::fabs(want)) << t << "," << d;
    }
  }
}

TEST(Mfcc, ToneLandsInTheNearestMelChannel) {
  MfccOptions opts;
  MfccComputer comp(opts);
  const double mhi = 1127.0 * std::log(1.0 + 8000.0 / 700.0);
  for (double hz : {250.0, 1000.0, 3000.0, 6000.0}) {
    std::vector<float> w(400);
    for (int i = 0; i < 400; ++i) w[i] = static_cast<float>(8000.0 * std::sin(2 * kPi * hz * i / 16000.0));
    double fb[26];
    comp.ComputeLogFbank(w.data(), fb);
    const int best = static_cast<int>(std::max_element(fb, fb + 26) - fb);
    const double mel = 1127.0 * std::log(1.0 + hz / 700.0);
    const int nearest = static_cast<int>(std::lround(mel / (mhi / 27.0))) - 1;
    EXPECT_NEAR(best, nearest, 1) << hz << " Hz";
  }
}

TEST(Mfcc, RawEnergyIgnoresPreEmphasis) {
  MfccOptions opts;
  opts.delta_window = 0;
  std::vector<float> w = Noise(400, 9, 1000.0f);
  double e = 0.0;
  for (float v : w) e += static_cast<double>(v) * v;
  MfccComputer comp(opts);
  float out[13];
  comp.ComputeStatics(w.data(), out);
  EXPECT_NEAR(out[12], std::log(e), 1e-5);
  opts.preemph = 0.0;
  MfccComputer comp2(opts);
  float out2[13];
  comp2.ComputeStatics(w.data(), out2);
  EXPECT_FLOAT_EQ(out[12], out2[12]);
  EXPECT_NE(out[0], out2[0]);
}

TEST(Mfcc, AcceptAfterFinishIsAnError) {
  OnlineMfcc online{MfccOptions()};
  online.InputFinished();
  float x = 0;
  EXPECT_THROW(online.AcceptWaveform(&x, 1), std::logic_error);
}

}  // namespace
}  // namespace chmm
