// The AV models and their training: lattices against brute force, recovery of a known CHMM from
// data sampled from it, EM's guarantees, the constraints, the second stage, the flat start and the
// model files.
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/training.h"
#include "chmm/units.h"

namespace chmm {
namespace {

constexpr int kN = 2;  // states a unit in these tests: small enough to enumerate paths
// The lattice computes emissions with a single-precision matrix product (av_model.cc): its
// log-likelihoods agree with double-precision enumeration to a few 1e-6 relative.
constexpr double kEmissionPrecision = 1e-5;
// EM never lowers the log-likelihood (per frame); single-precision emissions make it wobble by
// far less than this near convergence (ConvergenceMonitor allows 1e-6 relative).
constexpr double kMonotonicSlack = 1e-5;

std::vector<PhonemeId> Set() {
  return {PhonemeIndex("AA"), PhonemeIndex("B"), PhonemeIndex("M"), PhonemeIndex("S")};
}

// Means that tell the used classes apart: class c of a chain gets [c % 7 * 3, -(c / 7) * 2 ...].
void SetDistinctMeans(AvModel* m, double variance) {
  for (size_t c = 0; c < m->chains.size(); ++c) {
    for (StreamParams& s : m->chains[c].streams) {
      for (size_t k = 0; k < s.gmms.size(); ++k) {
        const int dim = s.gmms[k].Dim();
        Eigen::MatrixXd mean(1, dim);
        for (int d = 0; d < dim; ++d) {
          mean(0, d) = std::sin(0.9 * k + 1.7 * d + 0.5 * c) * 6.0;
        }
        s.gmms[k] = DiagGmm(Eigen::VectorXd::Ones(1), mean,
                            Eigen::MatrixXd::Constant(1, dim, variance));
      }
    }
  }
}

AvModel TrueChmm(UnitSet visual_units) {
  AvModel m = AvModel::Create("truth", Structure::kChmm, visual_units, kN, 2, 3);
  SetDistinctMeans(&m, 0.3);
  for (int k = 0; k < m.chains[0].NumClasses(); ++k) {
    m.chains[0].stay(k, 1) = 0.55 + 0.03 * (k % 5);
    m.chains[0].stay(k, 2) = 0.35;
  }
  for (int k = 0; k < m.chains[1].NumClasses(); ++k) {
    m.chains[1].stay(k, 0) = 0.3;
    m.chains[1].stay(k, 1) = 0.65 - 0.02 * (k % 4);
  }
  EXPECT_EQ(m.Problem(), "");
  return m;
}

Eigen::RowVectorXf Sample(const DiagGmm& g, std::mt19937* rng) {
  std::normal_distribution<double> z(0.0, 1.0);
  Eigen::RowVectorXf x(g.Dim());
  for (int d = 0; d < g.Dim(); ++d) {
    x[d] = static_cast<float>(g.means()(0, d) + std::sqrt(g.variances()(0, d)) * z(*rng));
  }
  return x;
}

// Draws utterances from a CHMM as inference.h defines it: both chains start in their first state,
// move by Eq. 19, and end when both leave their last state together; a draw that would leave the
// model otherwise has no probability there and is drawn again.
std::vector<AvUtterance> SampleChmm(const AvModel& m, int count, std::mt19937* rng,
                                    std::vector<std::vector<int>>* audio_paths = nullptr) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(Set().size()) - 1);
  std::uniform_int_distribution<int> length(1, 3);
  std::vector<AvUtterance> out;
  while (static_cast<int>(out.size()) < count) {
    AvUtterance utt;
    utt.id = "u" + std::to_string(out.size());
    const int n = length(*rng);
    for (int i = 0; i < n; ++i) utt.phonemes.push_back(Set()[pick(*rng)]);
    // Every utterance ends in silence, as GRID's do. The end is where the rejected draws come
    // from (one chain leaving the last state alone), which biases the estimate of that one class's
    // P(stay) with the chains level: SIL's last state, not checked below.
    utt.phonemes.push_back(SilPhoneme());
    const int s = (n + 1) * kN;
    auto cls = [&](int chain, int pos) {
      return UnitOf(m.chains[chain].units, utt.phonemes[pos / kN]) * kN + pos % kN;
    };
    std::vector<int> pa = {0}, pv = {0};
    bool ok = true;
    while (true) {
      const int i = pa.back(), j = pv.back();
      const int d = j - i + 1;
      const bool a_adv = u(*rng) >= m.chains[0].stay(cls(0, i), d);
      const bool v_adv = u(*rng) >= m.chains[1].stay(cls(1, j), d);
      if (i == s - 1 && j == s - 1 && a_adv && v_adv) break;
      const int ni = i + a_adv, nj = j + v_adv;
      if (ni >= s || nj >= s || pa.size() > 400) {
        ok = false;
        break;
      }
      pa.push_back(ni);
      pv.push_back(nj);
    }
    if (!ok) continue;
    const int t_len = static_cast<int>(pa.size());
    utt.audio.resize(t_len, m.audio_dim);
    utt.visual.resize(t_len, m.visual_dim);
    for (int t = 0; t < t_len; ++t) {
      utt.audio.row(t) = Sample(m.chains[0].streams[0].gmms[cls(0, pa[t])], rng);
      utt.visual.row(t) = Sample(m.chains[1].streams[0].gmms[cls(1, pv[t])], rng);
    }
    if (audio_paths != nullptr) audio_paths->push_back(pa);
    out.push_back(std::move(utt));
  }
  return out;
}

// log P(O) of a CHMM by enumerating every meta-state path (Eq. 2 with Eq. 19), from the model's
// parameters directly: the reference for the lattice and the inference over it.
double BruteForceChmm(const AvModel& m, const AvUtterance& utt) {
  const int s = static_cast<int>(utt.phonemes.size()) * m.chains[0].states_per_unit;
  const int n = m.chains[0].states_per_unit;
  auto cls = [&](int chain, int pos) {
    return UnitOf(m.chains[chain].units, utt.phonemes[pos / n]) * n + pos % n;
  };
  const int t_len = utt.NumFrames();
  double total = -std::numeric_limits<double>::infinity();
  auto add = [&](double lp) {
    const double hi = std::max(total, lp);
    if (std::isfinite(hi)) total = hi + std::log(std::exp(total - hi) + std::exp(lp - hi));
  };
  std::function<void(int, int, int, double)> walk = [&](int t, int i, int j, double p) {
    p += m.chains[0].streams[0].gmms[cls(0, i)].LogLikelihood(utt.audio.row(t).eval().data()) +
         m.chains[1].streams[0].gmms[cls(1, j)].LogLikelihood(utt.visual.row(t).eval().data());
    const int d = j - i + 1;
    const double sa = m.chains[0].stay(cls(0, i), d), sv = m.chains[1].stay(cls(1, j), d);
    if (t == t_len - 1) {
      if (i == s - 1 && j == s - 1) add(p + std::log((1 - sa) * (1 - sv)));
      return;
    }
    for (int ai = 0; ai <= 1; ++ai) {
      for (int vj = 0; vj <= 1; ++vj) {
        const int ni = i + ai, nj = j + vj;
        if (ni >= s || nj >= s || std::abs(ni - j) >= 2 || std::abs(nj - i) >= 2) continue;
        walk(t + 1, ni, nj, p + std::log((ai ? 1 - sa : sa) * (vj ? 1 - sv : sv)));
      }
    }
  };
  walk(0, 0, 0, 0.0);
  return total;
}

TEST(AvModel, CoupledLatticeMatchesBruteForce) {
  std::mt19937 rng(1);
  for (UnitSet v : {UnitSet::kPhoneme, UnitSet::kViseme}) {
    const AvModel m = TrueChmm(v);
    const std::vector<AvUtterance> utts = SampleChmm(m, 30, &rng);
    int checked = 0;
    for (const AvUtterance& u : utts) {
      if (u.NumFrames() > 11) continue;  // keep the enumeration small
      const double want = BruteForceChmm(m, u);
      EXPECT_NEAR(UtteranceLogLikelihood(m, u), want, kEmissionPrecision * std::fabs(want)) << u.id;
      ++checked;
    }
    EXPECT_GE(checked, 3);
  }
}

TEST(AvModel, SingleChainLatticeMatchesBruteForce) {
  // An MSHMM: one chain, emission = audio stream x visual stream.
  AvModel m = AvModel::Create("ms", Structure::kMshmm, UnitSet::kPhoneme, kN, 2, 3);
  SetDistinctMeans(&m, 0.5);
  for (int k = 0; k < m.chains[0].NumClasses(); ++k) m.chains[0].stay(k, 0) = 0.3 + 0.05 * (k % 7);
  std::mt19937 rng(2);
  const std::vector<AvUtterance> utts = SampleChmm(TrueChmm(UnitSet::kPhoneme), 20, &rng);
  for (const AvUtterance& u : utts) {
    if (u.NumFrames() > 12) continue;
    const int s = static_cast<int>(u.phonemes.size()) * kN;
    auto cls = [&](int pos) { return u.phonemes[pos / kN] * kN + pos % kN; };
    double total = -std::numeric_limits<double>::infinity();
    std::function<void(int, int, double)> walk = [&](int t, int i, double p) {
      p += m.chains[0].streams[0].gmms[cls(i)].LogLikelihood(u.audio.row(t).eval().data()) +
           m.chains[0].streams[1].gmms[cls(i)].LogLikelihood(u.visual.row(t).eval().data());
      const double st = m.chains[0].stay(cls(i), 0);
      if (t == u.NumFrames() - 1) {
        if (i == s - 1) {
          const double lp = p + std::log(1 - st);
          const double hi = std::max(total, lp);
          total = hi + std::log(std::exp(total - hi) + std::exp(lp - hi));
        }
        return;
      }
      walk(t + 1, i, p + std::log(st));
      if (i + 1 < s) walk(t + 1, i + 1, p + std::log(1 - st));
    };
    walk(0, 0, 0.0);
    EXPECT_NEAR(UtteranceLogLikelihood(m, u), total, kEmissionPrecision * std::fabs(total)) << u.id;
  }
}

// EM from a perturbed start recovers the CHMM the data came from: output densities and the 3-D
// transition tables.
TEST(AvTraining, RecoversAKnownChmm) {
  for (UnitSet v : {UnitSet::kPhoneme, UnitSet::kViseme}) {
    std::mt19937 rng(v == UnitSet::kPhoneme ? 3 : 4);
    const AvModel truth = TrueChmm(v);
    const std::vector<AvUtterance> data = SampleChmm(truth, 600, &rng);
    AvModel m = truth;
    std::normal_distribution<double> z(0.0, 0.4);
    for (ChainParams& c : m.chains) {
      for (DiagGmm& g : c.streams[0].gmms) {
        Eigen::MatrixXd mean = g.means();
        for (Eigen::Index d = 0; d < mean.cols(); ++d) mean(0, d) += z(rng);
        g = DiagGmm(g.weights(), mean, g.variances() * 2.0);
      }
    }
    m.chains[0].stay.col(1).setConstant(0.5);
    m.chains[0].stay.col(2).setConstant(0.5);
    m.chains[1].stay.col(0).setConstant(0.5);
    m.chains[1].stay.col(1).setConstant(0.5);
    TrainOptions opts;
    opts.max_iterations = 40;
    opts.tolerance = 1e-7;
    const VarianceFloors floors = ComputeVarianceFloors(data);
    const StageRecord rec = RunEm(opts, data, floors, &m);
    for (size_t i = 1; i < rec.log_likelihood.size(); ++i) {
      EXPECT_GE(rec.log_likelihood[i], rec.log_likelihood[i - 1] - kMonotonicSlack) << "iteration " << i;
    }
    // Only the classes of the four phonemes have data.
    for (int c = 0; c < 2; ++c) {
      std::vector<int> used;
      for (PhonemeId p : Set()) {
        for (int k = 0; k < kN; ++k) used.push_back(UnitOf(m.chains[c].units, p) * kN + k);
      }
      for (int k : used) {
        const DiagGmm& got = m.chains[c].streams[0].gmms[k];
        const DiagGmm& want = truth.chains[c].streams[0].gmms[k];
        EXPECT_LT((got.means() - want.means()).cwiseAbs().maxCoeff(), 0.08)
            << "chain " << c << " class " << k;
        EXPECT_LT((got.variances() - want.variances()).cwiseAbs().maxCoeff(), 0.06)
            << "chain " << c << " class " << k << " got " << got.variances() << " want "
            << want.variances();
        for (int d = 0; d < 3; ++d) {
          EXPECT_NEAR(m.chains[c].stay(k, d), truth.chains[c].stay(k, d), 0.09)
              << "chain " << c << " class " << k << " column " << d;
        }
      }
    }
  }
}

// Every structure's EM: the log-likelihood never goes down, the class occupations of every stream
// add up to one a frame (the posteriors sum to one), and the model stays valid.
TEST(AvTraining, EveryStructureNeverLowersTheLikelihood) {
  std::mt19937 rng(5);
  const std::vector<AvUtterance> data = SampleChmm(TrueChmm(UnitSet::kViseme), 150, &rng);
  const VarianceFloors floors = ComputeVarianceFloors(data);
  for (const SystemSpec& spec : TableSystems()) {
    AvModel m = AvModel::CreateSystem(spec, kN, 2, 3);
    std::vector<AvUtterance> aligned = data;
    TrainOptions opts;
    opts.states_per_unit = kN;
    opts.max_iterations = 6;
    opts.tolerance = 0.0;
    FlatStart(aligned, &m);
    SplitAvMixtures(&m, 2);
    const StageRecord rec = RunEm(opts, aligned, floors, &m);
    ASSERT_EQ(rec.log_likelihood.size(), 6u) << spec.name;
    for (size_t i = 1; i < rec.log_likelihood.size(); ++i) {
      EXPECT_GE(rec.log_likelihood[i], rec.log_likelihood[i - 1] - kMonotonicSlack)
          << spec.name << " iteration " << i;
    }
    EXPECT_GT(rec.log_likelihood.back(), rec.log_likelihood.front() + 0.1) << spec.name;
    EXPECT_EQ(m.Problem(), "") << spec.name;

    const AvAccumulator acc = AccumulateAll(m, aligned, AvAccumulator::Mode::kBaumWelch, 2);
    for (size_t c = 0; c < acc.gmm.size(); ++c) {
      for (size_t s = 0; s < acc.gmm[c].size(); ++s) {
        double occ = 0.0;
        for (const AccumDiagGmm& a : acc.gmm[c][s]) occ += a.TotalOccupancy();
        EXPECT_NEAR(occ, static_cast<double>(acc.frames()), 1e-6 * acc.frames())
            << spec.name << " chain " << c << " stream " << s;
      }
    }
  }
}

TEST(AvTraining, ThreadCountDoesNotChangeTheStatistics) {
  std::mt19937 rng(6);
  const std::vector<AvUtterance> data = SampleChmm(TrueChmm(UnitSet::kPhoneme), 40, &rng);
  const AvModel m = TrueChmm(UnitSet::kPhoneme);
  const AvAccumulator one = AccumulateAll(m, data, AvAccumulator::Mode::kBaumWelch, 1);
  const AvAccumulator two = AccumulateAll(m, data, AvAccumulator::Mode::kBaumWelch, 2);
  EXPECT_NEAR(one.log_likelihood(), two.log_likelihood(), 1e-9 * std::fabs(one.log_likelihood()));
  EXPECT_LT((one.stay_count[0] - two.stay_count[0]).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((one.gmm[1][0][3].mean_stats() - two.gmm[1][0][3].mean_stats()).cwiseAbs().maxCoeff(),
            1e-9);
}

// A transition the model gives probability 0 never gets any: EM keeps it at 0, and the moves
// Eq. 19 forbids keep P(stay) = 1.
TEST(AvTraining, ZeroTransitionsStayZero) {
  std::mt19937 rng(7);
  const std::vector<AvUtterance> data = SampleChmm(TrueChmm(UnitSet::kPhoneme), 120, &rng);
  const VarianceFloors floors = ComputeVarianceFloors(data);
  const int aa0 = PhonemeIndex("AA") * kN;  // first state of AA
  const int s1 = PhonemeIndex("S") * kN + 1;

  AvModel chmm = TrueChmm(UnitSet::kPhoneme);
  chmm.chains[0].stay(aa0, 1) = 0.0;  // the audio chain always advances from AA's first state
  chmm.chains[1].stay(s1, 0) = 1.0;   // the visual chain never catches up from S's second
  AvModel hmm = AvModel::Create("h", Structure::kHmm, UnitSet::kPhoneme, kN, 2, 3, Feature::kAudio);
  SetDistinctMeans(&hmm, 0.5);
  hmm.chains[0].stay(aa0, 0) = 0.0;
  TrainOptions opts;
  opts.max_iterations = 5;
  opts.tolerance = 0.0;
  RunEm(opts, data, floors, &chmm);
  RunEm(opts, data, floors, &hmm);
  EXPECT_EQ(chmm.chains[0].stay(aa0, 1), 0.0);
  EXPECT_EQ(chmm.chains[1].stay(s1, 0), 1.0);
  EXPECT_EQ(hmm.chains[0].stay(aa0, 0), 0.0);
  EXPECT_TRUE((chmm.chains[0].stay.col(0).array() == 1.0).all());
  EXPECT_TRUE((chmm.chains[1].stay.col(2).array() == 1.0).all());
  // Others did move.
  EXPECT_NE(chmm.chains[0].stay(aa0 + 1, 1), TrueChmm(UnitSet::kPhoneme).chains[0].stay(aa0 + 1, 1));
}

TEST(AvTraining, MonitorRefusesAFall) {
  ConvergenceMonitor mon("m", 1e-4, 10);
  mon.Report(-100.0);
  mon.Report(-99.0);
  EXPECT_FALSE(mon.Done());
  EXPECT_THROW(mon.Report(-99.5), std::runtime_error);
  ConvergenceMonitor nan("n", 1e-4, 10);
  EXPECT_THROW(nan.Report(std::numeric_limits<double>::quiet_NaN()), std::runtime_error);
  ConvergenceMonitor conv("c", 1e-3, 10);
  conv.Report(-100.0);
  conv.Report(-99.95);  // gain 0.05 < 1e-3 * 100
  EXPECT_TRUE(conv.Converged());
}

// Viterbi initialisation from the true segmentation, then splitting with the count chosen on
// validation data: a one-Gaussian truth gives no reason to keep two.
TEST(AvTraining, InitialisationAndSplittingOnValidation) {
  std::mt19937 rng(8);
  const AvModel truth = TrueChmm(UnitSet::kPhoneme);
  std::vector<std::vector<int>> paths;
  std::vector<AvUtterance> data = SampleChmm(truth, 300, &rng, &paths);
  for (size_t i = 0; i < data.size(); ++i) {
    // Phoneme starts from the true audio path.
    AvUtterance& u = data[i];
    u.phoneme_starts.assign(u.phonemes.size() + 1, u.NumFrames());
    for (int t = static_cast<int>(paths[i].size()) - 1; t >= 0; --t) {
      u.phoneme_starts[paths[i][t] / kN] = t;
    }
  }
  std::vector<AvUtterance> train(data.begin(), data.begin() + 250);
  std::vector<AvUtterance> val(data.begin() + 250, data.end());
  AvModel m = AvModel::Create("audio", Structure::kHmm, UnitSet::kPhoneme, kN, 2, 3,
                              Feature::kAudio);
  TrainOptions opts;
  opts.states_per_unit = kN;
  opts.max_components = 4;
  const VarianceFloors floors = ComputeVarianceFloors(train);
  InitialiseFromAlignment(opts, train, floors, &m);
  const int aa0 = PhonemeIndex("AA") * kN;
  EXPECT_LT((m.chains[0].streams[0].gmms[aa0].means() - truth.chains[0].streams[0].gmms[aa0].means())
                .cwiseAbs()
                .maxCoeff(),
            0.1);
  const TrainingRecord rec = TrainWithSplitting(opts, Feature::kAudio, train, val, floors, &m);
  ASSERT_GE(rec.stages.size(), 3u);  // 1, 2, .. components, then the final stage
  EXPECT_EQ(rec.chosen, static_cast<int>(rec.stages.size()) - 1);
  // The final stage is at the count whose validation log-likelihood was best, and splitting
  // stopped at the first count that did not improve on it (or at max_components).
  size_t best = 0;
  for (size_t i = 0; i + 1 < rec.stages.size(); ++i) {
    if (rec.stages[i].val_log_likelihood > rec.stages[best].val_log_likelihood) best = i;
    EXPECT_EQ(rec.stages[i].components, 1 << i);
    EXPECT_LE(rec.stages[i].log_likelihood.size(), 4u);  // split_iterations
  }
  EXPECT_EQ(rec.stages.back().components, rec.stages[best].components);
  EXPECT_EQ(m.NumComponents(Feature::kAudio), rec.stages[best].components);
  const size_t last_split = rec.stages.size() - 2;
  if (rec.stages[last_split].components < opts.max_components) {
    EXPECT_NE(last_split, best);
  }
  EXPECT_TRUE(std::isfinite(rec.val_log_likelihood));
  // The trained model's best paths put the phoneme boundaries of held-out utterances where the
  // sampled paths had them.
  const AlignmentAgreement agree = CompareAlignments(m, val);
  EXPECT_EQ(agree.utterances, 50);
  EXPECT_GT(agree.boundaries, 100);
  EXPECT_GT(agree.within_20ms, 0.8);
  EXPECT_LT(agree.mean_abs_ms, 15.0);
}

// Flat start: no segmentation at all, only the label sequences; EM finds the states.
TEST(AvTraining, FlatStartFindsTheStates) {
  std::mt19937 rng(9);
  const AvModel truth = TrueChmm(UnitSet::kPhoneme);
  const std::vector<AvUtterance> data = SampleChmm(truth, 400, &rng);
  AvModel m = AvModel::Create("flat", Structure::kHmm, UnitSet::kPhoneme, kN, 2, 3,
                              Feature::kAudio);
  FlatStart(data, &m);
  TrainOptions opts;
  opts.max_iterations = 30;
  opts.tolerance = 1e-7;
  RunEm(opts, data, ComputeVarianceFloors(data), &m);
  for (PhonemeId p : Set()) {
    for (int k = 0; k < kN; ++k) {
      const int c = p * kN + k;
      EXPECT_LT((m.chains[0].streams[0].gmms[c].means() - truth.chains[0].streams[0].gmms[c].means())
                    .cwiseAbs()
                    .maxCoeff(),
                0.25)
          << Phonemes()[p] << " state " << k;
    }
  }
}

// The second stage: the A-HMM split out of a CHMM is re-trained on other audio and put back; the
// audio densities follow the new audio, the visual densities and the 3-D tables do not move.
TEST(AvTraining, SecondStageRetrainsOnlyTheAudioDensities) {
  std::mt19937 rng(10);
  AvModel shifted = TrueChmm(UnitSet::kViseme);
  for (DiagGmm& g : shifted.chains[0].streams[0].gmms) {
    g = DiagGmm(g.weights(), g.means().array() + 1.0, g.variances());
  }
  std::vector<AvUtterance> audio = SampleChmm(shifted, 300, &rng);
  for (AvUtterance& u : audio) u.visual.resize(0, 0);  // audio only
  AvModel m = TrueChmm(UnitSet::kViseme);
  const AvModel before = m;
  TrainOptions opts;
  opts.max_iterations = 10;
  const StageRecord rec = RetrainAudio(opts, audio, &m);
  EXPECT_GE(rec.log_likelihood.size(), 2u);
  const int b0 = PhonemeIndex("B") * kN;
  const Eigen::MatrixXd moved = m.chains[0].streams[0].gmms[b0].means() -
                                before.chains[0].streams[0].gmms[b0].means();
  EXPECT_NEAR(moved(0, 0), 1.0, 0.15);
  EXPECT_EQ(m.chains[0].stay, before.chains[0].stay);
  EXPECT_EQ(m.chains[1].stay, before.chains[1].stay);
  EXPECT_EQ(m.chains[1].streams[0].gmms[3].means(), before.chains[1].streams[0].gmms[3].means());
  AvModel visual_only =
      AvModel::Create("v", Structure::kHmm, UnitSet::kViseme, kN, 2, 3, Feature::kVisual);
  EXPECT_THROW(RetrainAudio(opts, audio, &visual_only), std::invalid_argument);
}

TEST(AvModel, SerializationRoundTripAndDamage) {
  AvModel m = TrueChmm(UnitSet::kViseme);
  SplitAvMixtures(&m, 2);
  std::string bytes;
  m.Serialize(&bytes);
  const char* p = bytes.data();
  const AvModel back = AvModel::Parse(p, bytes.data() + bytes.size(), "test");
  EXPECT_EQ(p, bytes.data() + bytes.size());
  EXPECT_EQ(back.name, m.name);
  EXPECT_EQ(back.structure, m.structure);
  EXPECT_EQ(back.chains[1].units, UnitSet::kViseme);
  EXPECT_EQ(back.chains[0].stay, m.chains[0].stay);
  EXPECT_EQ(back.chains[1].streams[0].gmms[5].means(), m.chains[1].streams[0].gmms[5].means());
  // Truncated anywhere: refused, naming the model.
  for (size_t cut : {size_t{3}, size_t{20}, bytes.size() / 2, bytes.size() - 1}) {
    const std::string t = bytes.substr(0, cut);
    const char* q = t.data();
    try {
      AvModel::Parse(q, t.data() + t.size(), "cut");
      ADD_FAILURE() << "accepted a model cut at " << cut;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("cut"), std::string::npos) << e.what();
    }
  }
  // An Eq. 19 entry that is not 1.
  AvModel bad = m;
  bad.chains[0].stay(0, 0) = 0.5;
  EXPECT_NE(bad.Problem().find("Eq. 19"), std::string::npos);
  EXPECT_THROW(bad.Serialize(&bytes), std::invalid_argument);
}

TEST(AvModel, RefusesUtterancesThatDoNotFit) {
  const AvModel m = TrueChmm(UnitSet::kPhoneme);
  AvUtterance u;
  u.id = "x";
  u.audio = Eigen::MatrixXf::Zero(10, 2);
  u.visual = Eigen::MatrixXf::Zero(9, 3);
  u.phonemes = {0};
  EXPECT_THROW(UtteranceLogLikelihood(m, u), std::invalid_argument);  // frame counts differ
  u.visual = Eigen::MatrixXf::Zero(10, 4);
  EXPECT_THROW(UtteranceLogLikelihood(m, u), std::invalid_argument);  // dimension
  u.visual = Eigen::MatrixXf::Zero(10, 3);
  u.phonemes = {};
  EXPECT_THROW(UtteranceLogLikelihood(m, u), std::invalid_argument);
  u.phonemes = {0, 1, 2, 3, 4, 5};  // 12 positions, 10 frames: no path
  EXPECT_EQ(UtteranceLogLikelihood(m, u), -std::numeric_limits<double>::infinity());
  EXPECT_THROW(FindSystem("ph-lstm"), std::invalid_argument);
}

TEST(Labels, FromPhonesAndFromWords) {
  std::vector<PhoneSegment> phones = {{0.0, 0.5, "SIL", "-"}, {0.5, 0.56, "B", "bin"},
                                      {0.56, 0.6, "IH", "bin"}, {0.6, 0.7, "N", "bin"},
                                      {0.7, 0.8, "SIL", "-"},   {0.8, 1.0, "SIL", "-"}};
  std::vector<PhonemeId> ph;
  std::vector<int> starts;
  LabelsFromPhones(phones, 100, "t", &ph, &starts);
  EXPECT_EQ(ph, (std::vector<PhonemeId>{SilPhoneme(), PhonemeIndex("B"), PhonemeIndex("IH"),
                                        PhonemeIndex("N"), SilPhoneme()}));
  EXPECT_EQ(starts, (std::vector<int>{0, 50, 56, 60, 70, 100}));
  phones[1].phone = "QQ";
  EXPECT_THROW(LabelsFromPhones(phones, 100, "t", &ph, &starts), std::runtime_error);

  const Dictionary dict = Dictionary::Parse("a AH\na(2) EY\nbin B IH N\n", "d");
  const std::vector<WordSegment> words = {
      {0, 100, "sil"}, {100, 200, "bin"}, {200, 210, "sp"}, {210, 300, "a"}, {300, 400, "sil"}};
  EXPECT_EQ(LabelsFromWords(words, dict, "w"),
            (std::vector<PhonemeId>{SilPhoneme(), PhonemeIndex("B"), PhonemeIndex("IH"),
                                    PhonemeIndex("N"), SilPhoneme(), PhonemeIndex("EY"),
                                    SilPhoneme()}));
  const std::vector<WordSegment> unknown = {{0, 100, "zebra"}};
  EXPECT_THROW(LabelsFromWords(unknown, dict, "w"), std::runtime_error);
}

}  // namespace
}  // namespace chmm
