// Diagonal GMMs: evaluation against the closed-form density and per frame vs per matrix,
// statistics accumulated three ways, EM recovering a known mixture with a likelihood that never
// goes down, the floors and the minimum occupancy, HHEd-style splitting, the binary form (bit-exact
// round trip, damaged bytes refused) and invalid models.
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

#include "chmm/gmm.h"

namespace chmm {
namespace {

constexpr double kPi = 3.14159265358979323846;

// n frames drawn from gmm with a fixed seed.
Eigen::MatrixXf Sample(const DiagGmm& gmm, int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::discrete_distribution<int> pick(gmm.weights().data(),
                                       gmm.weights().data() + gmm.weights().size());
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXf x(n, gmm.Dim());
  for (int t = 0; t < n; ++t) {
    const int k = pick(rng);
    for (int d = 0; d < gmm.Dim(); ++d) {
      x(t, d) =
          static_cast<float>(gmm.means()(k, d) + std::sqrt(gmm.variances()(k, d)) * normal(rng));
    }
  }
  return x;
}

// The known mixture of the recovery tests: three well-separated 2-D components.
DiagGmm TrueMixture() {
  Eigen::VectorXd w(3);
  w << 0.5, 0.3, 0.2;
  Eigen::MatrixXd mu(3, 2);
  mu << 0.0, 0.0, 5.0, 1.0, -1.0, 6.0;
  Eigen::MatrixXd var(3, 2);
  var << 1.0, 0.5, 0.8, 1.5, 0.6, 0.9;
  return DiagGmm(w, mu, var);
}

// One EM iteration on frames; returns the data log-likelihood before the update.
double EmStep(DiagGmm* gmm, const Eigen::MatrixXf& frames, MleDiagGmmUpdateStats* stats = nullptr,
              const MleDiagGmmOptions& opts = MleDiagGmmOptions()) {
  AccumDiagGmm acc(*gmm);
  const double loglike = acc.AccumulateForFrames(*gmm, frames);
  const MleDiagGmmUpdateStats s = MleDiagGmmUpdate(opts, acc, gmm);
  if (stats != nullptr) *stats = s;
  return loglike;
}

// Direct per-component log density, in double, written out from the definition.
double DirectLogDensity(const Eigen::RowVectorXd& mu, const Eigen::RowVectorXd& var,
                        const float* x) {
  double s = 0.0;
  for (Eigen::Index d = 0; d < mu.size(); ++d) {
    const double diff = x[d] - mu[d];
    s += -0.5 * (std::log(2.0 * kPi * var[d]) + diff * diff / var[d]);
  }
  return s;
}

TEST(DiagGmm, OneComponentIsTheGaussianDensity) {
  Eigen::MatrixXd mu(1, 3);
  mu << 0.5, -2.0, 10.0;
  Eigen::MatrixXd var(1, 3);
  var << 0.25, 4.0, 1e-2;
  const DiagGmm gmm(Eigen::VectorXd::Ones(1), mu, var);
  const float x[3] = {0.1f, -1.0f, 10.05f};
  const double expected = DirectLogDensity(mu.row(0), var.row(0), x);
  EXPECT_NEAR(gmm.LogLikelihood(x), expected, 1e-12 * std::abs(expected) + 1e-12);
  Eigen::VectorXd post;
  EXPECT_NEAR(gmm.ComponentPosteriors(x, &post), expected, 1e-12 * std::abs(expected) + 1e-12);
  ASSERT_EQ(post.size(), 1);
  EXPECT_DOUBLE_EQ(post[0], 1.0);
  // gconst as defined in the header.
  const double gconst = -0.5 * (3 * std::log(2 * kPi) + var.array().log().sum() +
                                (mu.array().square() / var.array()).sum());
  EXPECT_NEAR(gmm.gconsts()[0], gconst, 1e-12 * std::abs(gconst));
}

TEST(DiagGmm, MixtureIsTheLogSumOfWeightedDensities) {
  const DiagGmm gmm = TrueMixture();
  const Eigen::MatrixXf x = Sample(gmm, 50, 7);
  for (int t = 0; t < x.rows(); ++t) {
    const Eigen::RowVectorXf row = x.row(t);
    double p = 0.0;
    for (int k = 0; k < 3; ++k) {
      p += gmm.weights()[k] *
           std::exp(DirectLogDensity(gmm.means().row(k), gmm.variances().row(k), row.data()));
    }
    EXPECT_NEAR(gmm.LogLikelihood(row.data()), std::log(p), 1e-10);
  }
  // Far from every component the log-sum-exp stays finite where the plain sum underflows.
  const float far[2] = {1e3f, -1e3f};
  EXPECT_TRUE(std::isfinite(gmm.LogLikelihood(far)));
  EXPECT_LT(gmm.LogLikelihood(far), -1e5);
}

TEST(DiagGmm, MatrixLogLikelihoodsEqualPerFrame) {
  const DiagGmm gmm = TrueMixture();
  const Eigen::MatrixXf x = Sample(gmm, 500, 11);
  const Eigen::VectorXd all = gmm.LogLikelihoods(x);  // 500 frames: across matrix blocks
  const Eigen::MatrixXd per_component = gmm.ComponentLogLikelihoods(x);
  ASSERT_EQ(all.size(), 500);
  ASSERT_EQ(per_component.rows(), 500);
  ASSERT_EQ(per_component.cols(), 3);
  for (int t = 0; t < x.rows(); ++t) {
    const Eigen::RowVectorXf row = x.row(t);
    const double one = gmm.LogLikelihood(row.data());
    EXPECT_NEAR(all[t], one, 1e-9 * std::abs(one)) << "frame " << t;
    Eigen::VectorXd comp;
    gmm.ComponentLogLikelihoods(row.data(), &comp);
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(per_component(t, k), comp[k], 1e-9 * std::abs(comp[k])) << t << ", " << k;
    }
  }
  EXPECT_THROW(gmm.LogLikelihoods(Eigen::MatrixXf::Zero(4, 3)), std::invalid_argument);
}

TEST(DiagGmm, PosteriorsSumToOne) {
  const DiagGmm gmm = TrueMixture();
  const Eigen::MatrixXf x = Sample(gmm, 200, 13);
  for (int t = 0; t < x.rows(); ++t) {
    const Eigen::RowVectorXf row = x.row(t);
    Eigen::VectorXd post;
    const double loglike = gmm.ComponentPosteriors(row.data(), &post);
    EXPECT_NEAR(post.sum(), 1.0, 1e-12);
    EXPECT_GE(post.minCoeff(), 0.0);
    EXPECT_DOUBLE_EQ(loglike, gmm.LogLikelihood(row.data()));
  }
}

TEST(AccumDiagGmm, AtOnceInPiecesAndThroughAddAgree) {
  const DiagGmm gmm = TrueMixture();
  const Eigen::MatrixXf x = Sample(gmm, 1000, 17);
  Eigen::VectorXd frame_weights(x.rows());
  for (int t = 0; t < x.rows(); ++t) frame_weights[t] = 0.25 + 0.5 * ((t * 37) % 11) / 10.0;

  AccumDiagGmm at_once(gmm);
  const double ll_at_once = at_once.AccumulateForFrames(gmm, x, &frame_weights);

  AccumDiagGmm per_frame(gmm);
  double ll_per_frame = 0.0;
  for (int t = 0; t < x.rows(); ++t) {
    const Eigen::RowVectorXf row = x.row(t);
    ll_per_frame += per_frame.AccumulateForFrame(gmm, row.data(), frame_weights[t]);
  }

  // Three threads' worth, merged.
  AccumDiagGmm merged(gmm);
  const int cuts[4] = {0, 300, 301, 1000};
  for (int i = 0; i < 3; ++i) {
    AccumDiagGmm part(gmm);
    for (int t = cuts[i]; t < cuts[i + 1]; ++t) {
      const Eigen::RowVectorXf row = x.row(t);
      Eigen::VectorXd post;
      gmm.ComponentPosteriors(row.data(), &post);
      part.AccumulateFromPosteriors(row.data(), post, frame_weights[t]);
    }
    merged.Add(part);
  }

  // The same sums in different orders: equal to rounding.
  const auto expect_same = [](const AccumDiagGmm& a, const AccumDiagGmm& b, const char* what) {
    const double tol = 1e-12;
    EXPECT_LE((a.occupancy() - b.occupancy()).cwiseAbs().maxCoeff(),
              tol * a.occupancy().cwiseAbs().maxCoeff())
        << what;
    EXPECT_LE((a.mean_stats() - b.mean_stats()).cwiseAbs().maxCoeff(),
              tol * a.mean_stats().cwiseAbs().maxCoeff())
        << what;
    EXPECT_LE((a.var_stats() - b.var_stats()).cwiseAbs().maxCoeff(),
              tol * a.var_stats().cwiseAbs().maxCoeff())
        << what;
  };
  expect_same(at_once, per_frame, "matrix vs per frame");
  expect_same(per_frame, merged, "per frame vs merged");
  EXPECT_NEAR(ll_at_once, ll_per_frame, 1e-10 * std::abs(ll_at_once));
  EXPECT_NEAR(at_once.TotalOccupancy(), frame_weights.sum(), 1e-9);

  // Add into a zero accumulator is exact.
  AccumDiagGmm copy(gmm);
  copy.Add(per_frame);
  EXPECT_EQ(copy.occupancy(), per_frame.occupancy());
  EXPECT_EQ(copy.mean_stats(), per_frame.mean_stats());
  EXPECT_EQ(copy.var_stats(), per_frame.var_stats());

  EXPECT_THROW(copy.Add(AccumDiagGmm(2, 2)), std::invalid_argument);
  EXPECT_THROW(copy.AccumulateFromPosteriors(x.data(), Eigen::VectorXd::Ones(2)),
               std::invalid_argument);
  EXPECT_THROW(copy.AccumulateForFrame(DiagGmm(3, 4), x.data()), std::invalid_argument);
  EXPECT_THROW(copy.AccumulateForFrames(gmm, Eigen::MatrixXf::Zero(5, 3)), std::invalid_argument);
  const Eigen::VectorXd short_weights = Eigen::VectorXd::Ones(4);
  EXPECT_THROW(copy.AccumulateForFrames(gmm, x, &short_weights), std::invalid_argument);
}

TEST(MleDiagGmmUpdate, OneComponentGivesTheSampleMeanAndVariance) {
  const Eigen::MatrixXf x = Sample(TrueMixture(), 2000, 19);
  DiagGmm gmm(1, 2);
  EmStep(&gmm, x);
  const Eigen::MatrixXd xd = x.cast<double>();
  const Eigen::RowVectorXd mean = xd.colwise().mean();
  const Eigen::RowVectorXd var = (xd.rowwise() - mean).array().square().colwise().mean();
  EXPECT_LE((gmm.means().row(0) - mean).cwiseAbs().maxCoeff(), 1e-10);
  EXPECT_LE((gmm.variances().row(0) - var).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_DOUBLE_EQ(gmm.weights()[0], 1.0);
}

TEST(MleDiagGmmUpdate, EmRecoversAKnownMixture) {
  const DiagGmm truth = TrueMixture();
  const Eigen::MatrixXf x = Sample(truth, 30000, 23);
  // A reasonable start: means off by about one standard deviation, unit variances, equal weights.
  Eigen::MatrixXd mu(3, 2);
  mu << 0.8, -0.7, 4.2, 1.9, -0.1, 5.0;
  DiagGmm gmm(Eigen::VectorXd::Constant(3, 1.0 / 3), mu, Eigen::MatrixXd::Ones(3, 2));
  for (int it = 0; it < 100; ++it) EmStep(&gmm, x);
  for (int k = 0; k < 3; ++k) {
    SCOPED_TRACE("component " + std::to_string(k));
    EXPECT_NEAR(gmm.weights()[k], truth.weights()[k], 0.02);
    for (int d = 0; d < 2; ++d) {
      EXPECT_NEAR(gmm.means()(k, d), truth.means()(k, d), 0.05);
      EXPECT_NEAR(gmm.variances()(k, d), truth.variances()(k, d), 0.1 * truth.variances()(k, d));
    }
  }
}

TEST(MleDiagGmmUpdate, LikelihoodNeverDecreases) {
  const Eigen::MatrixXf x = Sample(TrueMixture(), 5000, 29);
  // A poor start (every component near the data mean) makes the climb long and uneven.
  Eigen::MatrixXd mu(3, 2);
  mu << 1.0, 2.0, 1.1, 2.0, 1.0, 2.1;
  DiagGmm gmm(Eigen::VectorXd::Constant(3, 1.0 / 3), mu, Eigen::MatrixXd::Constant(3, 2, 4.0));
  double previous = -std::numeric_limits<double>::infinity();
  for (int it = 0; it < 20; ++it) {
    MleDiagGmmUpdateStats stats;
    const double loglike = EmStep(&gmm, x, &stats);
    EXPECT_GE(loglike, previous - 1e-9 * std::abs(loglike)) << "iteration " << it;
    EXPECT_GE(stats.objective_change, -1e-9 * std::abs(loglike)) << "iteration " << it;
    EXPECT_EQ(stats.floored_variances, 0);
    EXPECT_EQ(stats.components_kept_old, 0);
    EXPECT_NEAR(stats.occupancy, 5000.0, 1e-8);
    // EM's guarantee: the likelihood grows by at least the auxiliary function's gain.
    const double after = gmm.LogLikelihoods(x).sum();
    EXPECT_GE(after - loglike, stats.objective_change - 1e-8 * std::abs(loglike));
    previous = loglike;
  }
  EXPECT_GT(previous, gmm.LogLikelihoods(x).sum() - 1.0);  // and it has converged somewhere
}

TEST(MleDiagGmmUpdate, VarianceFloorHolds) {
  // Component 0 sees only copies of one point; component 1 sees spread data far away.
  Eigen::MatrixXf x(200, 2);
  std::mt19937 rng(31);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  for (int t = 0; t < 100; ++t) x.row(t) << 3.0f, -4.0f;
  for (int t = 100; t < 200; ++t)
    x.row(t) << 20.0f + 3.0f * normal(rng), 20.0f + 5.0f * normal(rng);
  Eigen::MatrixXd mu(2, 2);
  mu << 3.0, -4.0, 20.0, 20.0;
  const DiagGmm start(Eigen::VectorXd::Constant(2, 0.5), mu, Eigen::MatrixXd::Ones(2, 2));

  // Without a global variance: the absolute floor.
  DiagGmm gmm = start;
  MleDiagGmmUpdateStats stats;
  EmStep(&gmm, x, &stats);
  EXPECT_EQ(stats.floored_variances, 2);
  EXPECT_EQ(gmm.variances()(0, 0), MleDiagGmmOptions().min_variance);
  EXPECT_EQ(gmm.variances()(0, 1), MleDiagGmmOptions().min_variance);
  EXPECT_GT(gmm.variances()(1, 0), 4.0);
  EXPECT_TRUE(std::isfinite(gmm.LogLikelihoods(x).sum()));

  // With one (HCompV -f): a fraction of it, per dimension.
  gmm = start;
  AccumDiagGmm acc(gmm);
  acc.AccumulateForFrames(gmm, x);
  const Eigen::VectorXd global = PooledVariance(acc);
  MleDiagGmmOptions opts;
  opts.variance_floor_fraction = 0.02;
  stats = MleDiagGmmUpdate(opts, acc, &gmm, &global);
  EXPECT_EQ(stats.floored_variances, 2);
  EXPECT_DOUBLE_EQ(gmm.variances()(0, 0), 0.02 * global[0]);
  EXPECT_DOUBLE_EQ(gmm.variances()(0, 1), 0.02 * global[1]);
  EXPECT_GT(gmm.variances()(1, 0), 0.02 * global[0]);  // component 1 is above it, untouched
  EXPECT_GT(global[1], global[0]);                     // the floor is per dimension

  // The pooled variance is the variance of all the data.
  const Eigen::MatrixXd xd = x.cast<double>();
  const Eigen::RowVectorXd mean = xd.colwise().mean();
  const Eigen::RowVectorXd var = (xd.rowwise() - mean).array().square().colwise().mean();
  EXPECT_LE((global.transpose() - var).cwiseAbs().maxCoeff(), 1e-9 * var.maxCoeff());

  const Eigen::VectorXd bad = Eigen::VectorXd::Constant(2, -1.0);
  EXPECT_THROW(MleDiagGmmUpdate(opts, acc, &gmm, &bad), std::invalid_argument);
  const Eigen::VectorXd short_floor = Eigen::VectorXd::Ones(3);
  EXPECT_THROW(MleDiagGmmUpdate(opts, acc, &gmm, &short_floor), std::invalid_argument);
}

TEST(MleDiagGmmUpdate, LowOccupancyComponentsKeepTheirParameters) {
  // Component 2 sits where only two frames fall: below min_occupancy = 3.
  Eigen::MatrixXf x = Sample(TrueMixture(), 1000, 37);
  x.row(0) << 40.0f, 40.0f;
  x.row(1) << 41.0f, 40.5f;
  Eigen::MatrixXd mu(3, 2);
  mu << 0.0, 0.0, 5.0, 1.0, 40.5, 40.0;
  Eigen::MatrixXd var(3, 2);
  var << 1.0, 1.0, 1.0, 1.0, 2.0, 3.0;
  DiagGmm gmm(Eigen::VectorXd::Constant(3, 1.0 / 3), mu, var);
  AccumDiagGmm acc(gmm);
  acc.AccumulateForFrames(gmm, x);
  ASSERT_LT(acc.occupancy()[2], 3.0);
  ASSERT_GT(acc.occupancy()[2], 1.9);
  const MleDiagGmmUpdateStats stats = MleDiagGmmUpdate(MleDiagGmmOptions(), acc, &gmm);
  EXPECT_EQ(stats.components_kept_old, 1);
  EXPECT_EQ(gmm.means().row(2), mu.row(2));
  EXPECT_EQ(gmm.variances().row(2), var.row(2));
  EXPECT_NEAR(gmm.weights()[2], acc.occupancy()[2] / 1000.0, 1e-9);  // the weight is re-estimated
  EXPECT_NE(gmm.means().row(0), mu.row(0));
  EXPECT_NEAR(gmm.weights().sum(), 1.0, 1e-12);

  // A component no frame reaches: kept, its weight floored at min_weight (then renormalised).
  mu.row(2) << 1e4, 1e4;
  gmm = DiagGmm(Eigen::VectorXd::Constant(3, 1.0 / 3), mu, var);
  acc.SetZero();
  acc.AccumulateForFrames(gmm, x.bottomRows(998));
  const MleDiagGmmUpdateStats far = MleDiagGmmUpdate(MleDiagGmmOptions(), acc, &gmm);
  EXPECT_EQ(far.components_kept_old, 1);
  EXPECT_EQ(far.floored_weights, 1);
  EXPECT_NEAR(gmm.weights()[2], 1e-5, 1e-10);

  // No statistics at all: the model is unchanged.
  const DiagGmm before = gmm;
  acc.SetZero();
  const MleDiagGmmUpdateStats none = MleDiagGmmUpdate(MleDiagGmmOptions(), acc, &gmm);
  EXPECT_EQ(none.components_kept_old, 3);
  EXPECT_EQ(gmm.weights(), before.weights());
  EXPECT_EQ(gmm.means(), before.means());
}

TEST(MleDiagGmmUpdate, BadOptionsAndSizesAreRefused) {
  DiagGmm gmm(2, 2);
  AccumDiagGmm acc(gmm);
  MleDiagGmmOptions opts;
  EXPECT_EQ(opts.Validate(), "");
  opts.min_variance = 0.0;
  EXPECT_NE(opts.Validate(), "");
  EXPECT_THROW(MleDiagGmmUpdate(opts, acc, &gmm), std::invalid_argument);
  opts = MleDiagGmmOptions();
  opts.min_weight = 0.6;  // two components cannot both have 0.6
  EXPECT_THROW(MleDiagGmmUpdate(opts, acc, &gmm), std::invalid_argument);
  EXPECT_THROW(MleDiagGmmUpdate(MleDiagGmmOptions(), AccumDiagGmm(3, 2), &gmm),
               std::invalid_argument);
}

TEST(SplitMixtures, HtkRuleThenEmBeatsOneComponent) {
  const Eigen::MatrixXf x = Sample(TrueMixture(), 6000, 41);
  DiagGmm gmm(1, 2);
  EmStep(&gmm, x);  // the single Gaussian of the data (exact ML in one step)
  const double one_component = gmm.LogLikelihoods(x).sum();
  const DiagGmm single = gmm;

  DiagGmm two = single;
  SplitMixtures(&two, 2);
  ASSERT_EQ(two.NumComponents(), 2);
  const Eigen::RowVectorXd sd = single.variances().row(0).cwiseSqrt();
  EXPECT_EQ(two.weights()[0], 0.5);
  EXPECT_EQ(two.weights()[1], 0.5);
  EXPECT_LE((two.means().row(0) - (single.means().row(0) + 0.2 * sd)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LE((two.means().row(1) - (single.means().row(0) - 0.2 * sd)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(two.variances().row(1), single.variances().row(0));

  SplitMixtures(&gmm, 4);
  ASSERT_EQ(gmm.NumComponents(), 4);
  EXPECT_NEAR(gmm.weights().sum(), 1.0, 1e-12);
  // 1 -> (0.5, 0.5) -> (0.25, 0.5, 0.25) -> (0.25, 0.25, 0.25, 0.25): the heaviest each time.
  for (int k = 0; k < 4; ++k) EXPECT_EQ(gmm.weights()[k], 0.25);

  for (int it = 0; it < 30; ++it) EmStep(&gmm, x);
  EXPECT_NEAR(gmm.weights().sum(), 1.0, 1e-9);
  const double four_components = gmm.LogLikelihoods(x).sum();
  EXPECT_GT(four_components, one_component + 0.1 * x.rows());  // clearly better, not just noise

  // At or below the current count nothing changes; an empty model is refused.
  const DiagGmm before = gmm;
  SplitMixtures(&gmm, 3);
  EXPECT_EQ(gmm.means(), before.means());
  DiagGmm empty;
  EXPECT_THROW(SplitMixtures(&empty, 2), std::invalid_argument);
}

TEST(DiagGmmIo, RoundTripIsBitExact) {
  DiagGmm gmm = TrueMixture();
  EmStep(&gmm, Sample(gmm, 500, 43));  // values with full mantissas
  const DiagGmm other(3, 5);
  std::string bytes = "prefix";
  WriteDiagGmm(&bytes, gmm);
  WriteDiagGmm(&bytes, other);
  ASSERT_EQ(bytes.size(), 6 + (12 + 8 * 3 * (1 + 2 * 2)) + (12 + 8 * 3 * (1 + 2 * 5)));

  const char* p = bytes.data() + 6;
  const char* end = bytes.data() + bytes.size();
  const DiagGmm a = ReadDiagGmm(p, end, "bundle");
  const DiagGmm b = ReadDiagGmm(p, end, "bundle");
  EXPECT_EQ(p, end);
  EXPECT_EQ(std::memcmp(a.weights().data(), gmm.weights().data(), 3 * sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(a.means().data(), gmm.means().data(), 6 * sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(a.variances().data(), gmm.variances().data(), 6 * sizeof(double)), 0);
  EXPECT_EQ(std::memcmp(a.gconsts().data(), gmm.gconsts().data(), 3 * sizeof(double)), 0);
  EXPECT_EQ(b.NumComponents(), 3);
  EXPECT_EQ(b.Dim(), 5);
  std::string again = "prefix";
  WriteDiagGmm(&again, a);
  WriteDiagGmm(&again, b);
  EXPECT_EQ(again, bytes);
}

TEST(DiagGmmIo, DamagedBytesAreRefusedWithTheName) {
  const DiagGmm gmm = TrueMixture();
  std::string good;
  WriteDiagGmm(&good, gmm);
  const auto read = [](const std::string& s) {
    const char* p = s.data();
    const char* start = p;
    try {
      ReadDiagGmm(p, s.data() + s.size(), "voice.chmm");
    } catch (const std::runtime_error& e) {
      EXPECT_EQ(p, start) << "p moved on a failed read";
      return std::string(e.what());
    }
    return std::string();
  };
  ASSERT_EQ(read(good), "");

  // Every truncation.
  for (size_t n = 0; n < good.size(); ++n) {
    const std::string msg = read(good.substr(0, n));
    EXPECT_EQ(msg.rfind("voice.chmm: ", 0), 0u) << n << " bytes: '" << msg << "'";
  }

  const auto with_f64 = [&good](size_t offset, double v) {
    std::string s = good;
    uint64_t u;
    std::memcpy(&u, &v, 8);
    for (int i = 0; i < 8; ++i) s[offset + i] = static_cast<char>(u >> (8 * i));
    return s;
  };
  const auto with_u32 = [&good](size_t offset, uint32_t v) {
    std::string s = good;
    for (int i = 0; i < 4; ++i) s[offset + i] = static_cast<char>(v >> (8 * i));
    return s;
  };
  const size_t weights_at = 12;
  const size_t means_at = weights_at + 8 * 3;
  const size_t vars_at = means_at + 8 * 6;
  struct Case {
    std::string bytes;
    const char* expect;
  };
  const Case cases[] = {
      {std::string("XGMM") + good.substr(4), "tag"},
      {with_u32(4, 0), "component count"},
      {with_u32(4, 0x7fffffff), "component count"},
      {with_u32(4, 4), "truncated"},
      {with_u32(8, 0), "dimension"},
      {with_u32(8, 1 << 20), "dimension"},
      {with_f64(weights_at, 0.6), "sum"},
      {with_f64(weights_at, std::numeric_limits<double>::quiet_NaN()), "weight 0"},
      {with_f64(weights_at + 8, -0.3), "weight 1"},
      {with_f64(means_at + 16, std::numeric_limits<double>::infinity()), "mean"},
      {with_f64(vars_at + 8, 0.0), "variance 1 of component 0"},
      {with_f64(vars_at + 40, -1.0), "variance 1 of component 2"},
      {with_f64(vars_at, std::numeric_limits<double>::quiet_NaN()), "variance 0"},
  };
  for (const Case& c : cases) {
    const std::string msg = read(c.bytes);
    EXPECT_EQ(msg.rfind("voice.chmm: ", 0), 0u) << c.expect << ": '" << msg << "'";
    EXPECT_NE(msg.find(c.expect), std::string::npos) << c.expect << ": '" << msg << "'";
  }
}

TEST(DiagGmm, InvalidModelsAreRejected) {
  const Eigen::MatrixXd mu = Eigen::MatrixXd::Zero(2, 3);
  const Eigen::MatrixXd var = Eigen::MatrixXd::Ones(2, 3);
  const Eigen::VectorXd w = Eigen::VectorXd::Constant(2, 0.5);
  EXPECT_NO_THROW(DiagGmm(w, mu, var));
  Eigen::VectorXd w_near(2);
  w_near << 0.5, 0.5 + 5e-7;  // within 1e-6
  EXPECT_NO_THROW(DiagGmm(w_near, mu, var));

  Eigen::VectorXd w_bad(2);
  w_bad << 0.5, 0.5 + 2e-6;
  EXPECT_THROW(DiagGmm(w_bad, mu, var), std::invalid_argument);
  w_bad << 1.5, -0.5;
  EXPECT_THROW(DiagGmm(w_bad, mu, var), std::invalid_argument);
  EXPECT_THROW(DiagGmm(Eigen::VectorXd::Constant(3, 1.0 / 3), mu, var), std::invalid_argument);
  EXPECT_THROW(DiagGmm(w, mu, Eigen::MatrixXd::Ones(2, 2)), std::invalid_argument);
  EXPECT_THROW(DiagGmm(Eigen::VectorXd(), Eigen::MatrixXd(), Eigen::MatrixXd()),
               std::invalid_argument);
  for (const double v : {0.0, -1.0, std::numeric_limits<double>::infinity(),
                         std::numeric_limits<double>::quiet_NaN()}) {
    Eigen::MatrixXd var_bad = var;
    var_bad(1, 2) = v;
    EXPECT_THROW(DiagGmm(w, mu, var_bad), std::invalid_argument) << v;
  }
  Eigen::MatrixXd mu_bad = mu;
  mu_bad(0, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(DiagGmm(w, mu_bad, var), std::invalid_argument);
  EXPECT_THROW(DiagGmm(0, 3), std::invalid_argument);

  // A failed SetParameters leaves the model as it was.
  DiagGmm gmm(w, mu, var);
  Eigen::MatrixXd var_bad = var;
  var_bad(0, 0) = -1.0;
  EXPECT_THROW(gmm.SetParameters(w, mu, var_bad), std::invalid_argument);
  EXPECT_EQ(gmm.variances(), var);
  const float x[3] = {0.0f, 0.0f, 0.0f};
  EXPECT_TRUE(std::isfinite(gmm.LogLikelihood(x)));

  // Zero weights are a valid model: that component gets no posterior.
  Eigen::VectorXd w_zero(2);
  w_zero << 1.0, 0.0;
  const DiagGmm half(w_zero, mu, var);
  Eigen::VectorXd post;
  half.ComponentPosteriors(x, &post);
  EXPECT_EQ(post[1], 0.0);
  EXPECT_DOUBLE_EQ(post[0], 1.0);

  DiagGmm empty;
  EXPECT_THROW(empty.LogLikelihood(x), std::invalid_argument);
  std::string out;
  EXPECT_THROW(WriteDiagGmm(&out, empty), std::invalid_argument);
}

}  // namespace
}  // namespace chmm
