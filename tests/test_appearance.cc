// Eigenmouths and frame-rate conversion: recovery of a known basis from synthetic crops, the two
// PCA methods and solvers agreeing, channel independence, projection/expansion round trips, the
// file format (bit-exact round trip, every damaged byte refused), and 25 <-> 100 Hz resampling.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/QR>

#include <chrono>
#include <cmath>
#include <cstring>
#include <random>

#include "chmm/appearance.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/resample.h"
#include "testutil.h"

namespace chmm {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Crops = mean + sum_i pattern_i * coeff_i + noise, per channel, with K_c orthonormal patterns
// whose coefficients have sample variances exactly sigma_i^2 and are exactly uncorrelated over the
// set, so PCA must give the patterns back (up to the noise) with eigenvalues sigma_i^2.
struct Synthetic {
  int width = 0;
  int height = 0;
  std::array<Eigen::MatrixXd, kNumChannels> patterns;  // D x K_c, orthonormal columns
  std::array<Eigen::VectorXd, kNumChannels> sigmas;
  std::array<Eigen::VectorXd, kNumChannels> means;
  CropMatrix crops;  // N x 3D
};

Eigen::MatrixXd Orthonormal(int rows, int cols, std::mt19937* rng) {
  std::normal_distribution<double> g;
  const Eigen::MatrixXd a = Eigen::MatrixXd::NullaryExpr(rows, cols, [&] { return g(*rng); });
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  return qr.householderQ() * Eigen::MatrixXd::Identity(rows, cols);
}

Synthetic MakeSynthetic(int width, int height, int n, std::array<int, kNumChannels> k, double noise,
                        unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  Synthetic s;
  s.width = width;
  s.height = height;
  const int d = width * height;
  s.crops.resize(n, kNumChannels * d);
  for (int c = 0; c < kNumChannels; ++c) {
    s.patterns[c] = Orthonormal(d, k[c], &rng);
    s.sigmas[c].resize(k[c]);
    for (int i = 0; i < k[c]; ++i) s.sigmas[c][i] = (40.0 - 5.0 * c) * std::pow(0.7, i);
    s.means[c].resize(d);
    for (int p = 0; p < d; ++p) {
      const int x = p % width, y = p / width;
      s.means[c][p] = 110.0 + 20.0 * c + 25.0 * std::sin(0.3 * x + 0.2 * c) * std::cos(0.4 * y);
    }
    // Exactly centred, exactly uncorrelated coefficients: orthonormal columns of a centred matrix.
    Eigen::MatrixXd coeffs = Eigen::MatrixXd::NullaryExpr(n, k[c], [&] { return g(rng); });
    coeffs.rowwise() -= coeffs.colwise().mean();
    Eigen::HouseholderQR<Eigen::MatrixXd> qr(coeffs);
    coeffs = qr.householderQ() * Eigen::MatrixXd::Identity(n, k[c]);
    coeffs *= std::sqrt(n - 1.0);
    coeffs *= s.sigmas[c].asDiagonal();
    const Eigen::MatrixXd images = (s.patterns[c] * coeffs.transpose()).colwise() + s.means[c];
    for (int j = 0; j < n; ++j) {
      for (int p = 0; p < d; ++p) {
        s.crops(j, kNumChannels * p + c) = static_cast<float>(images(p, j) + noise * g(rng));
      }
    }
  }
  return s;
}

AppearanceModel TrainOn(const CropMatrix& crops, int width, int height,
                        const AppearanceTrainerOptions& opts = {}) {
  AppearanceTrainer trainer(width, height);
  trainer.AcceptCrops(crops);
  return trainer.Train(opts);
}

double AbsCos(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return std::abs(a.dot(b)) / (a.norm() * b.norm());
}

void ExpectSameChannel(const AppearanceChannel& a, const AppearanceChannel& b) {
  EXPECT_TRUE(a.mean == b.mean);
  EXPECT_TRUE(a.eigenvalues == b.eigenvalues);
  EXPECT_TRUE(a.basis == b.basis);
  EXPECT_EQ(a.total_variance, b.total_variance);
}

// ---------------------------------------------------------------------------------------------------
// PCA

struct PathCase {
  const char* name;
  int crops;  // 200 < D = 384: snapshot; 600 >= D: covariance
};

class RecoversKnownBasis : public ::testing::TestWithParam<PathCase> {};

TEST_P(RecoversKnownBasis, BasisEigenvaluesMeanAndRoundTrips) {
  const int n = GetParam().crops;
  const std::array<int, kNumChannels> k = {4, 6, 8};
  const double noise = 0.01;
  const Synthetic s = MakeSynthetic(24, 16, n, k, noise, 7);
  const AppearanceModel m = TrainOn(s.crops, 24, 16);
  const int d = 24 * 16;
  ASSERT_EQ(m.Width(), 24);
  ASSERT_EQ(m.Height(), 16);
  ASSERT_EQ(m.NumCoeffs(), 30);
  ASSERT_EQ(m.FeatureDim(), 90);
  EXPECT_EQ(m.NumTrainCrops(), n);
  for (int c = 0; c < kNumChannels; ++c) {
    SCOPED_TRACE(c);
    const AppearanceChannel& ch = m.Channel(c);
    // The noise fills every remaining dimension, so all min(N - 1, D) components are kept.
    EXPECT_EQ(m.NumComponents(c), std::min(n - 1, d));
    const Eigen::MatrixXd a = ch.basis.cast<double>();
    for (int i = 0; i < k[c]; ++i) {
      // The noise's sample covariance with the coefficients moves eigenvalue i by about
      // 2 sigma_i sigma_n / sqrt(N) and tilts the eigenmouth by sigma_n / (sigma_i sqrt(N)) towards
      // each of the D - K noise directions: 1 - |cos| of a few 1e-6 here.
      EXPECT_GT(AbsCos(a.col(i), s.patterns[c].col(i)), 0.9999) << "eigenmouth " << i;
      const double var = s.sigmas[c][i] * s.sigmas[c][i];
      const double tol = 5 * 2 * s.sigmas[c][i] * noise / std::sqrt(n) + 2 * noise * noise;
      EXPECT_NEAR(ch.eigenvalues[i], var, tol) << "eigenvalue " << i;
    }
    // Beyond the patterns only the noise is left.
    EXPECT_LT(ch.eigenvalues[k[c]], 20 * noise * noise);
    EXPECT_LT((ch.mean.cast<double>() - s.means[c]).cwiseAbs().maxCoeff(), 0.01);
    const Eigen::MatrixXd gram = a.transpose() * a;
    EXPECT_LT((gram - Eigen::MatrixXd::Identity(gram.rows(), gram.cols())).cwiseAbs().maxCoeff(),
              1e-5);
    EXPECT_GT(m.VariancePreserved(c), 0.9999);  // the noise holds D sigma_n^2, ~1e-5 of it
    EXPECT_LE(m.VariancePreserved(c), 1.0 + 1e-12);
    // The largest-magnitude element of every eigenmouth is positive.
    for (int i = 0; i < m.NumComponents(c); ++i) {
      Eigen::Index at;
      ch.basis.col(i).cwiseAbs().maxCoeff(&at);
      ASSERT_GT(ch.basis(at, i), 0.0f) << "eigenmouth " << i;
    }
  }
  EXPECT_GT(m.VariancePreserved(), 0.9999);

  std::vector<float> rebuilt(m.CropSize());
  for (int j = 0; j < n; j += n / 10) {
    const float* crop = s.crops.row(j).data();
    // Eq. 13 then Eq. 12: the 90 coefficients hold everything but the noise.
    const Eigen::VectorXf feature = m.Project(crop);
    ASSERT_EQ(feature.size(), 90);
    m.Expand(feature, nullptr, rebuilt.data());
    double worst = 0.0;
    for (int v = 0; v < m.CropSize(); ++v)
      worst = std::max(worst, std::abs(double{rebuilt[v]} - crop[v]));
    EXPECT_LT(worst, 8 * noise) << "crop " << j;
    // Eq. 14 and 16: with the detail coefficients of every component the crop comes back whole
    // (training crops lie in the span of the full basis).
    const ChannelCoeffs full = m.ProjectFull(crop);
    EXPECT_TRUE(m.FeatureOf(full) == feature);
    const ChannelCoeffs detail = m.DetailOf(full);
    m.Expand(m.FeatureOf(full), &detail, rebuilt.data());
    worst = 0.0;
    for (int v = 0; v < m.CropSize(); ++v)
      worst = std::max(worst, std::abs(double{rebuilt[v]} - crop[v]));
    EXPECT_LT(worst, 2e-3) << "crop " << j;
  }
}

INSTANTIATE_TEST_SUITE_P(Paths, RecoversKnownBasis,
                         ::testing::Values(PathCase{"Snapshot", 200}, PathCase{"Covariance", 600}),
                         [](const auto& info) { return std::string(info.param.name); });

TEST(AppearanceTrainer, MethodsAndSolversAgree) {
  // 300 crops of 16 x 16 (D = 256): both the Gram (300 x 300) and covariance (256 x 256) paths are
  // possible; the leading components are well separated, so all four must agree closely.
  const std::array<int, kNumChannels> k = {5, 5, 5};
  const Synthetic s = MakeSynthetic(16, 16, 300, k, 0.5, 11);
  std::vector<AppearanceModel> models;
  for (PcaMethod method : {PcaMethod::kSnapshot, PcaMethod::kCovariance}) {
    for (PcaSolver solver : {PcaSolver::kQr, PcaSolver::kDivideAndConquer}) {
      AppearanceTrainerOptions opts;
      opts.num_coeffs = 10;
      opts.method = method;
      opts.solver = solver;
      models.push_back(TrainOn(s.crops, 16, 16, opts));
    }
  }
  const AppearanceModel& ref = models[0];
  for (size_t i = 1; i < models.size(); ++i) {
    SCOPED_TRACE(i);
    for (int c = 0; c < kNumChannels; ++c) {
      const AppearanceChannel& a = ref.Channel(c);
      const AppearanceChannel& b = models[i].Channel(c);
      EXPECT_TRUE(a.mean == b.mean);
      EXPECT_NEAR(a.total_variance, b.total_variance, 1e-12 * a.total_variance);
      EXPECT_EQ(ref.NumComponents(c), models[i].NumComponents(c));
      // The signal components to near machine precision; the noise ones are nearly degenerate, so
      // only their eigenvalues are compared (their vectors may rotate within the noise subspace).
      for (int j = 0; j < k[c]; ++j) {
        EXPECT_NEAR(a.eigenvalues[j], b.eigenvalues[j], 1e-9 * a.eigenvalues[j]);
        EXPECT_LT((a.basis.col(j) - b.basis.col(j)).cwiseAbs().maxCoeff(), 1e-5) << j;
      }
      EXPECT_LT((a.eigenvalues - b.eigenvalues).cwiseAbs().maxCoeff(), 1e-8 * a.eigenvalues[0]);
    }
  }
}

TEST(AppearanceTrainer, OneByOneEqualsOneMatrixAndBytesEqualFloats) {
  Synthetic s = MakeSynthetic(12, 10, 60, {3, 3, 3}, 1.0, 3);
  s.crops = s.crops.array().round().cwiseMax(0.0f).cwiseMin(255.0f);  // whole numbers
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 5;
  AppearanceTrainer whole(12, 10), floats(12, 10), bytes(12, 10);
  whole.AcceptCrops(s.crops);
  for (Eigen::Index j = 0; j < s.crops.rows(); ++j) {
    floats.AcceptCrop(s.crops.row(j).data());
    std::vector<uint8_t> b(s.crops.cols());
    for (Eigen::Index v = 0; v < s.crops.cols(); ++v) b[v] = static_cast<uint8_t>(s.crops(j, v));
    bytes.AcceptCrop(b.data());
  }
  EXPECT_EQ(whole.NumCrops(), 60);
  EXPECT_EQ(bytes.NumCrops(), 60);
  const std::string ref = whole.Train(opts).Serialize();
  EXPECT_EQ(floats.Train(opts).Serialize(), ref);
  EXPECT_EQ(bytes.Train(opts).Serialize(), ref);
  // Channels in parallel or one after the other: the same bits.
  opts.num_threads = 1;
  EXPECT_EQ(whole.Train(opts).Serialize(), ref);
}

TEST(AppearanceTrainer, ChannelsAreIndependent) {
  const Synthetic a = MakeSynthetic(16, 12, 80, {3, 4, 5}, 0.3, 21);
  const Synthetic b = MakeSynthetic(16, 12, 80, {7, 2, 6}, 0.3, 22);
  // Same R and B as `a`, G from `b`.
  CropMatrix mixed = a.crops;
  for (Eigen::Index v = 1; v < mixed.cols(); v += kNumChannels) mixed.col(v) = b.crops.col(v);
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 8;
  const AppearanceModel ma = TrainOn(a.crops, 16, 12, opts);
  const AppearanceModel mm = TrainOn(mixed, 16, 12, opts);
  ExpectSameChannel(ma.Channel(0), mm.Channel(0));
  ExpectSameChannel(ma.Channel(2), mm.Channel(2));
  // G follows b's patterns (2 of them), not a's.
  const Eigen::MatrixXd g = mm.Channel(1).basis.cast<double>();
  EXPECT_GT(AbsCos(g.col(0), b.patterns[1].col(0)), 0.999);
  EXPECT_GT(AbsCos(g.col(1), b.patterns[1].col(1)), 0.999);
  EXPECT_LT(mm.Channel(1).eigenvalues[2], 1.0);
  // The feature's layout is [30 R | 30 G | 30 B]: R and B parts do not see the G change.
  const Eigen::VectorXf fa = ma.Project(a.crops.row(5).data());
  const Eigen::VectorXf fm = mm.Project(mixed.row(5).data());
  EXPECT_TRUE(fa.head(8) == fm.head(8));
  EXPECT_TRUE(fa.tail(8) == fm.tail(8));
  EXPECT_FALSE(fa.segment(8, 8).isApprox(fm.segment(8, 8)));
}

TEST(AppearanceTrainer, BatchAndByteProjectionsMatch) {
  const Synthetic s = MakeSynthetic(10, 8, 50, {4, 4, 4}, 2.0, 5);
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 6;
  const AppearanceModel m = TrainOn(s.crops, 10, 8, opts);
  const Eigen::MatrixXf batch = m.Project(s.crops);
  ASSERT_EQ(batch.rows(), 50);
  ASSERT_EQ(batch.cols(), 18);
  for (int j = 0; j < 50; ++j) {
    const Eigen::VectorXf one = m.Project(s.crops.row(j).data());
    EXPECT_LT((batch.row(j).transpose() - one).cwiseAbs().maxCoeff(), 1e-3) << j;
  }
  std::vector<uint8_t> bytes(m.CropSize());
  std::vector<float> floats(m.CropSize());
  for (int v = 0; v < m.CropSize(); ++v) {
    bytes[v] = static_cast<uint8_t>(std::clamp(std::lround(s.crops(3, v)), 0L, 255L));
    floats[v] = bytes[v];
  }
  EXPECT_TRUE(m.Project(bytes.data()) == m.Project(floats.data()));
  const ChannelCoeffs fb = m.ProjectFull(bytes.data()), ff = m.ProjectFull(floats.data());
  for (int c = 0; c < kNumChannels; ++c) EXPECT_TRUE(fb[c] == ff[c]);
}

TEST(AppearanceTrainer, ExpandToBytesRoundsAndClamps) {
  const Synthetic s = MakeSynthetic(8, 6, 30, {3, 3, 3}, 1.0, 9);
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 4;
  const AppearanceModel m = TrainOn(s.crops, 8, 6, opts);
  Eigen::VectorXf feature = Eigen::VectorXf::Zero(m.FeatureDim());
  std::vector<float> f(m.CropSize());
  std::vector<uint8_t> b(m.CropSize());
  m.Expand(feature, nullptr, f.data());
  m.Expand(feature, nullptr, b.data());
  for (int p = 0; p < m.PixelsPerChannel(); ++p) {
    for (int c = 0; c < kNumChannels; ++c) {
      EXPECT_EQ(f[3 * p + c], m.Channel(c).mean[p]);  // a zero feature is the mean crop
      EXPECT_EQ(b[3 * p + c], std::lround(m.Channel(c).mean[p]));
    }
  }
  feature[0] = 1e6f;  // far out along R's first eigenmouth: every R value clamps to 0 or 255
  m.Expand(feature, nullptr, b.data());
  m.Expand(feature, nullptr, f.data());
  for (int p = 0; p < m.PixelsPerChannel(); ++p) {
    if (f[3 * p] > 255.0f) {
      EXPECT_EQ(b[3 * p], 255);
    } else if (f[3 * p] < 0.0f) {
      EXPECT_EQ(b[3 * p], 0);
    }
  }
}

TEST(AppearanceTrainer, ReconstructionPsnr) {
  // Without noise only the 6 patterns are above the negligible threshold (the float rounding of the
  // crops is ~1e-13 of the largest eigenvalue), and they rebuild the crops to float precision.
  const Synthetic clean = MakeSynthetic(16, 12, 100, {6, 6, 6}, 0.0, 13);
  AppearanceTrainerOptions six;
  six.num_coeffs = 6;
  const AppearanceModel mc = TrainOn(clean.crops, 16, 12, six);
  for (int c = 0; c < kNumChannels; ++c) EXPECT_EQ(mc.NumComponents(c), 6);
  EXPECT_NEAR(mc.VariancePreserved(), 1.0, 1e-9);
  EXPECT_GT(mc.ReconstructionPsnr(clean.crops), 90.0);
  // With noise of standard deviation 2. On the training crops the mean squared residual is, by the
  // PCA identity, (N - 1) / N times the eigenvalues left out, over D: two ways to the same figure.
  const Synthetic noisy = MakeSynthetic(16, 12, 800, {6, 6, 6}, 2.0, 13);
  const CropMatrix train = noisy.crops.topRows(400), held_out = noisy.crops.bottomRows(400);
  const AppearanceModel mn = TrainOn(train, 16, 12);
  const double d = 16 * 12;
  double left_out = 0.0;
  for (int c = 0; c < kNumChannels; ++c) {
    left_out += mn.Channel(c).total_variance - mn.Channel(c).eigenvalues.head(30).sum();
  }
  const double identity_mse = left_out * (400 - 1) / 400 / (kNumChannels * d);
  EXPECT_NEAR(mn.ReconstructionPsnr(train), 10 * std::log10(255.0 * 255.0 / identity_mse), 1e-3);
  // On crops it has not seen, the noise outside the 30 kept directions stays: (D - 30) / D of it.
  const double expect = 10 * std::log10(255.0 * 255.0 / (4.0 * (d - 30) / d));
  EXPECT_NEAR(mn.ReconstructionPsnr(held_out), expect, 0.2);
  // Bytes in, the same figure (up to the summation order of the chunks).
  CropMatrix rounded = train.array().round().cwiseMax(0.0f).cwiseMin(255.0f);
  std::vector<uint8_t> bytes(rounded.size());
  for (Eigen::Index i = 0; i < rounded.size(); ++i)
    bytes[i] = static_cast<uint8_t>(rounded.data()[i]);
  EXPECT_NEAR(mn.ReconstructionPsnr(bytes.data(), rounded.rows()), mn.ReconstructionPsnr(rounded),
              1e-9);
}

TEST(AppearanceTrainer, MaxComponentsCapsTheBasisNotTheTotalVariance) {
  const Synthetic s = MakeSynthetic(12, 12, 100, {5, 5, 5}, 1.0, 17);
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 10;
  const AppearanceModel all = TrainOn(s.crops, 12, 12, opts);
  opts.max_components = 20;
  const AppearanceModel capped = TrainOn(s.crops, 12, 12, opts);
  for (int c = 0; c < kNumChannels; ++c) {
    EXPECT_EQ(all.NumComponents(c), 99);
    EXPECT_EQ(capped.NumComponents(c), 20);
    EXPECT_EQ(capped.Channel(c).total_variance, all.Channel(c).total_variance);
    EXPECT_DOUBLE_EQ(capped.VariancePreserved(c), all.VariancePreserved(c));
  }
}

TEST(AppearanceTrainer, RefusesWhatItCannotTrain) {
  AppearanceTrainer t(8, 6);
  AppearanceTrainerOptions opts;
  EXPECT_THROW(t.Train(opts), std::runtime_error);  // no crops
  const Synthetic s = MakeSynthetic(8, 6, 12, {3, 3, 3}, 1.0, 1);
  t.AcceptCrops(s.crops);
  try {
    t.Train(opts);  // 12 crops give at most 11 components, not 30
    ADD_FAILURE() << "trained 30 coefficients from 12 crops";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("num_coeffs"), std::string::npos) << e.what();
  }
  opts.num_coeffs = 0;
  EXPECT_THROW(t.Train(opts), std::invalid_argument);
  opts = {};
  opts.max_components = 5;  // below num_coeffs
  EXPECT_THROW(t.Train(opts), std::invalid_argument);
  EXPECT_THROW(t.AcceptCrops(CropMatrix::Zero(2, 10)), std::invalid_argument);
  EXPECT_THROW(AppearanceTrainer(0, 5), std::invalid_argument);

  opts = {};
  opts.num_coeffs = 4;
  const AppearanceModel m = t.Train(opts);
  std::vector<float> out(m.CropSize());
  EXPECT_THROW(m.Expand(Eigen::VectorXf::Zero(11), nullptr, out.data()), std::invalid_argument);
  ChannelCoeffs detail;
  detail[1] = Eigen::VectorXf::Zero(8);  // more than K - r = 7
  EXPECT_THROW(m.Expand(Eigen::VectorXf::Zero(12), &detail, out.data()), std::invalid_argument);
  EXPECT_THROW(m.Project(CropMatrix::Zero(1, 5)), std::invalid_argument);
  const AppearanceModel empty;
  EXPECT_TRUE(empty.IsEmpty());
  EXPECT_THROW(empty.Project(out.data()), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------------
// File format

AppearanceModel SmallModel() {
  const Synthetic s = MakeSynthetic(6, 4, 12, {2, 3, 4}, 1.0, 31);
  AppearanceTrainerOptions opts;
  opts.num_coeffs = 3;
  AppearanceModel m = TrainOn(s.crops, 6, 4, opts);
  m.set_attribution("test notice");
  return m;
}

uint64_t Fnv1a(const std::string& s, size_t n) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(s[i]);
    h *= 0x100000001b3ULL;
  }
  return h;
}

// Recomputes the trailing checksum, so a test can change a field and reach the field checks.
void Reseal(std::string* s) {
  const uint64_t h = Fnv1a(*s, s->size() - 8);
  for (int i = 0; i < 8; ++i) (*s)[s->size() - 8 + i] = static_cast<char>(h >> (8 * i));
}

uint32_t U32At(const std::string& s, size_t at) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= uint32_t{static_cast<unsigned char>(s[at + i])} << (8 * i);
  return v;
}

void ExpectRefused(const std::string& bytes, const std::string& what, const char* contains = "") {
  try {
    AppearanceModel::Parse(bytes, "bad.chmmapp");
    ADD_FAILURE() << "accepted: " << what;
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind("bad.chmmapp: ", 0), 0u) << what << ": " << msg;
    EXPECT_NE(msg.find(contains), std::string::npos) << what << ": " << msg;
  }
}

TEST(AppearanceFile, LayoutIsAsDocumented) {
  const AppearanceModel m = SmallModel();
  const std::string s = m.Serialize();
  EXPECT_EQ(s.substr(0, 8), "CHMMAPP1");
  EXPECT_EQ(U32At(s, 8), 1u);    // version
  EXPECT_EQ(U32At(s, 12), 6u);   // W
  EXPECT_EQ(U32At(s, 16), 4u);   // H
  EXPECT_EQ(U32At(s, 20), 3u);   // num_coeffs
  EXPECT_EQ(U32At(s, 24), 12u);  // training crops (u64, low half)
  EXPECT_EQ(U32At(s, 32), 11u);  // attribution bytes
  EXPECT_EQ(s.substr(36, 11), "test notice");
  EXPECT_EQ(U32At(s, 47), 11u);  // channel R's K = N - 1
  size_t size = 36 + 11 + 8;
  for (int c = 0; c < kNumChannels; ++c) size += 4 + 8 + 4 * 24 + 8 * 11 + 4 * 24 * 11;
  EXPECT_EQ(s.size(), size);
  uint64_t stored = 0;
  for (int i = 0; i < 8; ++i)
    stored |= uint64_t{static_cast<unsigned char>(s[s.size() - 8 + i])} << (8 * i);
  EXPECT_EQ(stored, Fnv1a(s, s.size() - 8));
}

TEST(AppearanceFile, RoundTripIsBitExact) {
  AppearanceModel m = SmallModel();
  m.set_attribution(kGridAttribution);
  const std::string path = test::TempDir() + "/eigenmouths.chmmapp";
  m.Save(path);
  const AppearanceModel back = AppearanceModel::Load(path);
  EXPECT_EQ(back.Serialize(), m.Serialize());
  EXPECT_EQ(ReadFileBytes(path), m.Serialize());
  EXPECT_EQ(back.attribution(), kGridAttribution);
  EXPECT_EQ(back.Width(), 6);
  EXPECT_EQ(back.Height(), 4);
  EXPECT_EQ(back.NumCoeffs(), 3);
  EXPECT_EQ(back.NumTrainCrops(), 12);
  for (int c = 0; c < kNumChannels; ++c) ExpectSameChannel(back.Channel(c), m.Channel(c));
  EXPECT_EQ(back.VariancePreserved(), m.VariancePreserved());
}

TEST(AppearanceFile, EveryFlippedByteIsRefused) {
  const std::string good = SmallModel().Serialize();
  for (size_t i = 0; i < good.size(); ++i) {
    for (unsigned char mask : {0x01, 0x80}) {
      std::string s = good;
      s[i] = static_cast<char>(s[i] ^ mask);
      ExpectRefused(s, "byte " + std::to_string(i) + " ^ " + std::to_string(mask));
    }
  }
}

TEST(AppearanceFile, EveryTruncationAndExtraByteIsRefused) {
  const std::string good = SmallModel().Serialize();
  for (size_t n = 0; n < good.size(); ++n)
    ExpectRefused(good.substr(0, n), "length " + std::to_string(n));
  ExpectRefused(good + '\0', "one byte more", "unexpected bytes");
}

TEST(AppearanceFile, ReasonsNameWhatIsWrong) {
  const std::string good = SmallModel().Serialize();
  std::string s = good;
  s[0] = 'X';
  ExpectRefused(s, "magic", "magic");
  s = good;
  s[8] = 2;
  Reseal(&s);
  ExpectRefused(s, "version", "version 2 is not supported");
  s = good.substr(0, good.size() - 100);
  ExpectRefused(s, "truncated", "truncated");
  s = good;
  s[good.size() - 1] ^= 1;
  ExpectRefused(s, "checksum", "checksum");
  s = good;
  s[12] = 0;  // width 0
  Reseal(&s);
  ExpectRefused(s, "width", "crop size 0 x 4");
  // A NaN mean value: fields are checked after the checksum, so reseal.
  s = good;
  const size_t mean_r = 36 + 11 + 4 + 8;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&s[mean_r], &nan, 4);
  Reseal(&s);
  ExpectRefused(s, "NaN", "channel R: the mean is not finite");
  // An eigenmouth scaled by 2.
  s = good;
  const size_t basis_r = mean_r + 4 * 24 + 8 * 11;
  for (int p = 0; p < 24; ++p) {
    float v;
    std::memcpy(&v, &s[basis_r + 4 * p], 4);
    v *= 2;
    std::memcpy(&s[basis_r + 4 * p], &v, 4);
  }
  Reseal(&s);
  ExpectRefused(s, "norm", "eigenmouth 1 has norm 2");
  // Eigenvalues out of order.
  s = good;
  const size_t eig_r = mean_r + 4 * 24;
  std::string first = s.substr(eig_r, 8), second = s.substr(eig_r + 8, 8);
  s.replace(eig_r, 8, second);
  s.replace(eig_r + 8, 8, first);
  Reseal(&s);
  ExpectRefused(s, "order", "eigenvalue 2 is larger");
}

TEST(AppearanceFile, FileErrorsNameThePath) {
  const std::string missing = test::TempDir() + "/missing.chmmapp";
  try {
    AppearanceModel::Load(missing);
    ADD_FAILURE() << "loaded a missing file";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(missing + ": ", 0), 0u) << e.what();
  }
  const std::string bad = test::TempDir() + "/damaged.chmmapp";
  std::string bytes = SmallModel().Serialize();
  bytes[100] ^= 0x10;
  WriteFileAtomic(bad, bytes);
  try {
    AppearanceModel::Load(bad);
    ADD_FAILURE() << "loaded a damaged file";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(bad + ": ", 0), 0u) << e.what();
  }
  try {
    AppearanceModel().Save(bad);
    ADD_FAILURE() << "saved an empty model";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(bad + ": ", 0), 0u) << e.what();
  }
}

// A timing check, not run by default (meson test): ./test-appearance
// --gtest_also_run_disabled_tests
// --gtest_filter='*ThreeThousand*'. Crops with a realistic falling spectrum plus 8-bit noise.
TEST(AppearanceTrainer, DISABLED_ThreeThousandCropsOf64x40) {
  const int w = 64, h = 40, n = 3000, d = w * h;
  std::mt19937 rng(1);
  std::normal_distribution<float> g;
  const Eigen::MatrixXd patterns = Orthonormal(d, 200, &rng);
  CropMatrix crops(n, kNumChannels * d);
  for (int c = 0; c < kNumChannels; ++c) {
    Eigen::MatrixXf coeffs(200, n);
    for (int i = 0; i < 200; ++i) {
      for (int j = 0; j < n; ++j) coeffs(i, j) = 600.0f / (i + 1) * g(rng);
    }
    const Eigen::MatrixXf images = patterns.cast<float>() * coeffs;
    for (int j = 0; j < n; ++j) {
      for (int p = 0; p < d; ++p) {
        crops(j, 3 * p + c) =
            std::clamp(std::round(128.0f + images(p, j) + 2.0f * g(rng)), 0.0f, 255.0f);
      }
    }
  }
  const auto t0 = std::chrono::steady_clock::now();
  const AppearanceModel m = TrainOn(crops, w, h);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "trained %d crops of %dx%d in %.1f s; K = %d/%d/%d; variance preserved %.4f; PSNR %.2f dB\n",
      n, w, h, secs, m.NumComponents(0), m.NumComponents(1), m.NumComponents(2),
      m.VariancePreserved(), m.ReconstructionPsnr(crops));
  EXPECT_LT(secs, 120.0);
}

// ---------------------------------------------------------------------------------------------------
// Resampling

Eigen::MatrixXf Ramp(int frames) {
  Eigen::MatrixXf m(frames, 3);
  for (int k = 0; k < frames; ++k) {
    m(k, 0) = 2.0f * k - 7.0f;
    m(k, 1) = -3.0f * k;
    m(k, 2) = 5.0f;
  }
  return m;
}

TEST(Resample, ConstantStaysConstant) {
  const Eigen::MatrixXf c = Eigen::MatrixXf::Constant(9, 4, 3.25f);
  EXPECT_TRUE(VideoToAudioRate(c, 36) == Eigen::MatrixXf::Constant(36, 4, 3.25f));
  EXPECT_TRUE(AudioToVideoRate(c, 3) == Eigen::MatrixXf::Constant(3, 4, 3.25f));
  EXPECT_TRUE(ResampleLinear(c, 29.97, 100.0, 31) == Eigen::MatrixXf::Constant(31, 4, 3.25f));
}

TEST(Resample, LinearRampMapsExactly) {
  const Eigen::MatrixXf video = Ramp(10);
  const Eigen::MatrixXf audio = VideoToAudioRate(video, 40);
  ASSERT_EQ(audio.rows(), 40);
  ASSERT_EQ(audio.cols(), 3);
  for (int t = 0; t < 40; ++t) {
    const float k = std::min(t / 4.0f, 9.0f);  // held after the last video frame's time
    EXPECT_EQ(audio(t, 0), 2.0f * k - 7.0f) << t;
    EXPECT_EQ(audio(t, 1), -3.0f * k) << t;
    EXPECT_EQ(audio(t, 2), 5.0f) << t;
  }
  // Down: video frame k is audio frame 4k.
  const Eigen::MatrixXf audio_ramp = Ramp(40);
  const Eigen::MatrixXf down = AudioToVideoRate(audio_ramp, 10);
  for (int k = 0; k < 10; ++k) EXPECT_TRUE(down.row(k) == audio_ramp.row(4 * k)) << k;
}

TEST(Resample, LengthsAreAsRequested) {
  const Eigen::MatrixXf video = Ramp(75);
  for (int64_t n : {0, 1, 298, 300, 310}) {
    const Eigen::MatrixXf a = VideoToAudioRate(video, n);
    EXPECT_EQ(a.rows(), n);
    EXPECT_EQ(a.cols(), 3);
  }
  EXPECT_EQ(AudioToVideoRate(Ramp(298), 75).rows(), 75);
  EXPECT_EQ(AudioToVideoRate(Ramp(298), 80).bottomRows(5), Ramp(298).bottomRows(1).replicate(5, 1));
  EXPECT_EQ(ResampledLength(75, kVideoFrameRate, kAudioFrameRate), 300);
  EXPECT_EQ(ResampledLength(298, kAudioFrameRate, kVideoFrameRate), 75);
  EXPECT_EQ(ResampledLength(300, kAudioFrameRate, kVideoFrameRate), 75);
  EXPECT_EQ(ResampledLength(301, kAudioFrameRate, kVideoFrameRate), 76);
  EXPECT_EQ(ResampledLength(3, 30.0, 100.0), 10);
  EXPECT_EQ(ResampledLength(0, 25.0, 100.0), 0);
  EXPECT_EQ(VideoToAudioRate(Eigen::MatrixXf(0, 90), 0).cols(), 90);
  EXPECT_THROW(VideoToAudioRate(Eigen::MatrixXf(0, 90), 4), std::invalid_argument);
  EXPECT_THROW(VideoToAudioRate(video, -1), std::invalid_argument);
  EXPECT_THROW(ResampleLinear(video, 0.0, 100.0, 4), std::invalid_argument);
  EXPECT_THROW(ResampleLinear(video, 25.0, std::nan(""), 4), std::invalid_argument);
}

TEST(Resample, RoundTrips) {
  // 25 -> 100 -> 25 gives the video frames back exactly, whatever they are.
  std::mt19937 rng(4);
  std::normal_distribution<float> g;
  const Eigen::MatrixXf video = Eigen::MatrixXf::NullaryExpr(75, 90, [&] { return g(rng); });
  EXPECT_TRUE(AudioToVideoRate(VideoToAudioRate(video, 298), 75) == video);
  // 100 -> 25 -> 100 of a smooth sinusoid (1 Hz, a slow mouth movement): off by under 1% of the
  // amplitude wherever the audio frame's time is within the video's span.
  for (double hz : {0.5, 1.0}) {
    const int frames = 300;
    Eigen::MatrixXf audio(frames, 2);
    for (int t = 0; t < frames; ++t) {
      audio(t, 0) = static_cast<float>(10.0 * std::sin(2 * kPi * hz * t / 100.0 + 0.3));
      audio(t, 1) = static_cast<float>(10.0 * std::cos(2 * kPi * hz * t / 100.0));
    }
    const Eigen::MatrixXf back = VideoToAudioRate(AudioToVideoRate(audio, 75), frames);
    const int inside = 4 * (75 - 1) + 1;
    const double err = (back.topRows(inside) - audio.topRows(inside)).cwiseAbs().maxCoeff();
    EXPECT_LT(err, 0.01 * 10.0) << hz << " Hz";
    const double bound = std::pow(2 * kPi * hz * 0.04, 2) / 8 * 10.0;  // resample.h's figure
    EXPECT_LT(err, bound * 1.01) << hz << " Hz";
  }
}

}  // namespace
}  // namespace chmm
