// Jaw selection (chmm/jaw.h): the proportion fitted from known data, the candidates and their mask,
// the file format and its checks, the stream's selector and the mouth cloned into a candidate.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm/jaw.h"

namespace {

using chmm::JawBuildOptions;
using chmm::JawCandidates;
using chmm::JawPatchSpec;
using chmm::JawSample;

// A small patch: 30 x 28 with a 12 x 8 mouth crop at (9, 6).
JawPatchSpec SmallSpec() {
  JawPatchSpec s;
  s.width = 30;
  s.height = 28;
  s.mouth_x = 9;
  s.mouth_y = 6;
  return s;
}

JawBuildOptions SmallOptions() {
  JawBuildOptions o;
  o.candidates = 6;
  o.crop_width = 12;
  o.crop_height = 8;
  o.face_units_per_pixel = 1.4 / 12;
  o.margin_units = 0.12;
  o.inset_units = 0.06;
  o.ellipse_margin = 1;
  return o;
}

// Frames whose opening follows opening = 0.1 + 0.02 * energy_rel (+ noise); the patch's pixels
// encode the opening (so a candidate can be told by its colour), the outline is a fixed lower face.
std::vector<JawSample> KnownSamples(int n, double noise, uint32_t seed = 3) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> energy(-10.0f, 0.0f);
  std::normal_distribution<float> eps(0.0f, static_cast<float>(noise));
  const JawPatchSpec s = SmallSpec();
  std::vector<JawSample> out;
  for (int i = 0; i < n; ++i) {
    JawSample j;
    j.energy_rel = energy(rng);
    j.opening = 0.1f + 0.02f * j.energy_rel + eps(rng);
    j.angle_rad = (i % 5 == 0) ? 0.3f : 0.0f;  // every fifth frame too rolled to be a candidate
    j.outline_xy = {4, 8, 6, 18, 15, 24, 24, 18, 26, 8, 15, 10};
    j.rgb.assign(size_t(s.width) * s.height * 3,
                 static_cast<uint8_t>(std::lround(128 + 400 * j.opening)));
    out.push_back(std::move(j));
  }
  return out;
}

TEST(Jaw, FitRecoversTheProportion) {
  const JawCandidates j =
      JawCandidates::Build(SmallSpec(), KnownSamples(2000, 0.005), SmallOptions());
  EXPECT_NEAR(j.slope(), 0.02, 0.001);
  EXPECT_NEAR(j.intercept(), 0.1, 0.003);
  EXPECT_NEAR(j.PredictOpening(-5.0), 0.0, 0.006);
}

TEST(Jaw, CandidatesSpanTheOpeningsInOrder) {
  const std::vector<JawSample> samples = KnownSamples(500, 0.0);
  const JawCandidates j = JawCandidates::Build(SmallSpec(), samples, SmallOptions());
  ASSERT_EQ(j.size(), 6);
  for (int i = 1; i < j.size(); ++i) EXPECT_GT(j.opening(i), j.opening(i - 1));
  // 2 % and 98 % quantiles of 0.1 + 0.02 U(-10, 0) = U(-0.1, 0.1).
  EXPECT_NEAR(j.opening(0), -0.096, 0.01);
  EXPECT_NEAR(j.opening(5), 0.096, 0.01);
  // Each candidate's patch is its own frame's (the colour encodes the opening).
  for (int i = 0; i < j.size(); ++i) {
    EXPECT_EQ(j.Rgb(i)[0], static_cast<uint8_t>(std::lround(128 + 400 * j.opening(i))));
  }
  EXPECT_EQ(j.Nearest(-1.0), 0);
  EXPECT_EQ(j.Nearest(1.0), 5);
  EXPECT_EQ(j.Nearest(j.opening(3) + 1e-4), 3);
}

TEST(Jaw, RolledFramesAreNeverCandidates) {
  std::vector<JawSample> samples = KnownSamples(500, 0.0);
  // Give the rolled frames a colour of their own.
  for (JawSample& s : samples) {
    if (s.angle_rad != 0.0f) std::fill(s.rgb.begin(), s.rgb.end(), uint8_t{7});
  }
  const JawCandidates j = JawCandidates::Build(SmallSpec(), samples, SmallOptions());
  for (int i = 0; i < j.size(); ++i) EXPECT_NE(j.Rgb(i)[0], 7);
}

TEST(Jaw, MaskHoldsTheMouthAndTheLowerFaceAndClearsTheEdge) {
  const JawPatchSpec s = SmallSpec();
  const JawCandidates j = JawCandidates::Build(s, KnownSamples(300, 0.0), SmallOptions());
  const std::vector<uint8_t>& m = j.mask();
  ASSERT_EQ(m.size(), size_t(s.width) * s.height);
  auto at = [&](int x, int y) { return m[size_t(y) * s.width + x]; };
  for (int x = 0; x < s.width; ++x) EXPECT_EQ(at(x, 0) | at(x, s.height - 1), 0);
  for (int y = 0; y < s.height; ++y) EXPECT_EQ(at(0, y) | at(s.width - 1, y), 0);
  EXPECT_EQ(at(15, 10), 255);  // the mouth's centre
  EXPECT_EQ(at(15, 20), 255);  // the chin
  EXPECT_EQ(at(2, 2), 0);      // above the face's side
  // The chin reaches below the outline's lowest point (24): the margin beyond the chin.
  EXPECT_EQ(at(15, 25), 255);
  // Every mouth-mask pixel is in the mask.
  for (size_t i = 0; i < m.size(); ++i) {
    if (j.mouth_mask()[i]) {
      EXPECT_EQ(m[i], 255);
    }
  }
}

TEST(Jaw, RefusesTooFewFramesAndABadSpec) {
  EXPECT_THROW(JawCandidates::Build(SmallSpec(), KnownSamples(1, 0.0), SmallOptions()),
               std::invalid_argument);
  JawPatchSpec bad = SmallSpec();
  bad.mouth_x = 20;  // the crop would stick out
  EXPECT_THROW(JawCandidates::Build(bad, KnownSamples(100, 0.0), SmallOptions()),
               std::invalid_argument);
  EXPECT_FALSE(bad.Validate(12, 8).empty());
  EXPECT_TRUE(SmallSpec().Validate(12, 8).empty());
}

TEST(Jaw, SerializeRoundTripAndDamage) {
  JawCandidates j = JawCandidates::Build(SmallSpec(), KnownSamples(300, 0.01), SmallOptions());
  j.set_typical_peak(21.5);
  const std::string bytes = j.Serialize();
  const JawCandidates k = JawCandidates::Parse(bytes, "jaw-candidates.bin");
  ASSERT_EQ(k.size(), j.size());
  EXPECT_EQ(k.slope(), j.slope());
  EXPECT_EQ(k.intercept(), j.intercept());
  EXPECT_EQ(k.typical_peak(), 21.5);
  EXPECT_EQ(k.mask(), j.mask());
  EXPECT_EQ(k.mouth_mask(), j.mouth_mask());
  for (int i = 0; i < j.size(); ++i) {
    EXPECT_EQ(k.opening(i), j.opening(i));
    EXPECT_EQ(0, std::memcmp(k.Rgb(i), j.Rgb(i), 30 * 28 * 3));
  }
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;
  EXPECT_THROW(JawCandidates::Parse(flipped, "x"), std::runtime_error);
  EXPECT_THROW(JawCandidates::Parse(bytes.substr(0, bytes.size() - 9), "x"), std::runtime_error);
  EXPECT_THROW(JawCandidates::Parse("CHMMTYP1 not a jaw file", "x"), std::runtime_error);
  try {
    JawCandidates::Parse(flipped, "B/jaw-candidates.bin");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("B/jaw-candidates.bin"), std::string::npos);
  }
}

// The outline shape jaw.h's mask and poissonblend's face cut share: out below, in elsewhere.
TEST(Jaw, ReshapeOutlineMovesOutBelowAndInElsewhere) {
  // A diamond around (10, 10): bottom, right, top, left.
  const std::vector<double> d = {10, 14, 14, 10, 10, 6, 6, 10};
  const std::vector<double> r = chmm::ReshapeOutline(d, 2.0, 1.0);
  ASSERT_EQ(r.size(), d.size());
  EXPECT_DOUBLE_EQ(r[0], 10.0);
  EXPECT_DOUBLE_EQ(r[1], 16.0);  // bottom: out by `down`
  EXPECT_DOUBLE_EQ(r[2], 13.0);  // right: in by `in`
  EXPECT_DOUBLE_EQ(r[5], 7.0);   // top: in by `in`
  EXPECT_DOUBLE_EQ(r[6], 7.0);   // left
  EXPECT_TRUE(chmm::InsideOutline(r, 10, 15.5));
  EXPECT_FALSE(chmm::InsideOutline(d, 10, 15.5));
  EXPECT_FALSE(chmm::InsideOutline(r, 6.5, 10));
  EXPECT_TRUE(chmm::InsideOutline(d, 6.5, 10));
  // A vertex never crosses the centroid.
  EXPECT_DOUBLE_EQ(chmm::ReshapeOutline(d, 0.0, 100.0)[5], 10.0);
}

TEST(Jaw, EnergyAtRateAveragesFiveFramesCentred) {
  const std::vector<float> e = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  const std::vector<float> v = chmm::EnergyAtRate(e, 3, 4);
  ASSERT_EQ(v.size(), 3u);
  EXPECT_FLOAT_EQ(v[0], 1.0f);                              // frames 0..2
  EXPECT_FLOAT_EQ(v[1], 4.0f);                              // 2..6
  EXPECT_FLOAT_EQ(v[2], 8.0f);                              // 6..10
  EXPECT_FLOAT_EQ(chmm::EnergyAtRate(e, 11, 1)[10], 9.0f);  // 8..10
  // Past the end holds the last frames.
  EXPECT_FLOAT_EQ(chmm::EnergyAtRate(e, 5, 4)[4], 9.0f);
}

TEST(Jaw, RelativeToSentence) {
  std::vector<float> energy = {1, 5, 3, 2}, chin = {1.0f, 1.2f, 1.1f, 1.0f}, rel, open;
  float peak = 0;
  chmm::RelativeToSentence(energy, chin, &rel, &open, &peak);
  EXPECT_EQ(peak, 5.0f);
  EXPECT_EQ(rel, (std::vector<float>{-4, 0, -2, -3}));
  EXPECT_NEAR(open[1], 0.2f, 1e-6);
  EXPECT_NEAR(open[0], 0.0f, 1e-6);
  EXPECT_THROW(chmm::RelativeToSentence({1, 2}, {1}, &rel, &open, &peak), std::invalid_argument);
}

// The selector depends on the energy relative to the voice's peak: a louder copy of the same
// speech (a gain, a constant in log energy) gets the same jaws once the peak has followed it.
TEST(Jaw, SelectorIsInvariantToGainOnceThePeakFollows) {
  JawCandidates j = JawCandidates::Build(SmallSpec(), KnownSamples(500, 0.0), SmallOptions());
  j.set_typical_peak(20.0);
  std::vector<double> speech;
  for (int t = 0; t < 300; ++t) speech.push_back(20.0 + 8.0 * std::sin(t * 0.3) - 4.0);
  chmm::JawSelector a(j), b(j);
  std::vector<int> ja, jb;
  for (double e : speech) ja.push_back(a.Next(e));
  for (double e : speech) jb.push_back(b.Next(e + 6.0));
  int same = 0;
  for (int t = 100; t < 300; ++t) same += ja[t] == jb[t];
  EXPECT_EQ(same, 200);
  // The loud peaks open the jaw wide and the quiet troughs close it.
  std::set<int> used(ja.begin() + 100, ja.end());
  EXPECT_GE(used.size(), 4u);
  // Silence after speech closes the jaw.
  EXPECT_EQ(a.Next(0.0), 0);
  EXPECT_EQ(a.Next(std::nan("")), 0);
  a.Reset();
  EXPECT_EQ(a.peak(), 20.0);
}

TEST(Jaw, CompositorClonesTheMouthIntoTheCandidate) {
  const JawPatchSpec s = SmallSpec();
  std::vector<JawSample> samples = KnownSamples(300, 0.0);
  // Candidates with texture, so that cloning is visible.
  for (JawSample& f : samples) {
    for (size_t i = 0; i < f.rgb.size(); ++i) f.rgb[i] = static_cast<uint8_t>(f.rgb[i] + (i % 7));
  }
  const JawCandidates j = JawCandidates::Build(s, samples, SmallOptions());
  chmm::JawCompositor c(j);
  const int stride = 4 * s.width + 8;
  std::vector<uint8_t> out(size_t(stride) * s.height, 1);
  // A mouth that is the candidate's own crop gives the candidate back (Poisson with src = dst).
  std::vector<uint8_t> mouth(12 * 8 * 3);
  for (int y = 0; y < 8; ++y) {
    for (int x = 0; x < 36; ++x) {
      mouth[size_t(y) * 36 + x] = j.Rgb(2)[size_t(y + s.mouth_y) * s.width * 3 + s.mouth_x * 3 + x];
    }
  }
  c.Compose(2, mouth.data(), out.data(), stride);
  for (int y = 0; y < s.height; ++y) {
    for (int x = 0; x < s.width; ++x) {
      for (int ch = 0; ch < 3; ++ch) {
        EXPECT_NEAR(out[size_t(y) * stride + 4 * x + ch],
                    j.Rgb(2)[(size_t(y) * s.width + x) * 3 + ch], 1);
      }
      EXPECT_EQ(out[size_t(y) * stride + 4 * x + 3], j.mask()[size_t(y) * s.width + x]);
    }
  }
  // A bright mouth changes the pixels inside the mouth's ellipse only.
  std::fill(mouth.begin(), mouth.end(), uint8_t{250});
  for (size_t i = 0; i < mouth.size(); i += 5) mouth[i] = 10;
  c.Compose(4, mouth.data(), out.data(), stride);
  int changed_inside = 0;
  for (int y = 0; y < s.height; ++y) {
    for (int x = 0; x < s.width; ++x) {
      const bool inside = j.mouth_mask()[size_t(y) * s.width + x] != 0;
      for (int ch = 0; ch < 3; ++ch) {
        const int o = out[size_t(y) * stride + 4 * x + ch];
        const int cand = j.Rgb(4)[(size_t(y) * s.width + x) * 3 + ch];
        if (!inside) {
          EXPECT_EQ(o, cand) << x << "," << y;
        } else {
          changed_inside += o != cand;
        }
      }
    }
  }
  EXPECT_GT(changed_inside, 20);
  EXPECT_THROW(c.Compose(99, mouth.data(), out.data(), stride), std::out_of_range);
  EXPECT_THROW(c.Compose(0, mouth.data(), out.data(), 4), std::invalid_argument);
}

}  // namespace
