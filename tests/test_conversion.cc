// The EM-based A/V conversion (Sec. 4): on unambiguous audio it returns the generating visual means
// for every structure whose visual chain hears the audio, its objective never falls, and the
// initial Viterbi sequence follows the audio.
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <random>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/conversion.h"
#include "chmm/units.h"

namespace chmm {
namespace {

constexpr int kN = 2;

// Every class gets well separated means; the audio is nearly noise-free (variance 1e-4), so the
// state at each frame is beyond doubt once the audio is known.
void SetMeans(AvModel* m, double audio_var, double visual_var) {
  for (ChainParams& c : m->chains) {
    for (StreamParams& s : c.streams) {
      for (size_t k = 0; k < s.gmms.size(); ++k) {
        const int dim = s.gmms[k].Dim();
        Eigen::MatrixXd mean(1, dim), var(1, dim);
        for (int d = 0; d < dim; ++d) {
          mean(0, d) = std::sin(0.7 * k + 1.3 * d) * 5.0 + 0.1 * k;
          const bool audio_dim =
              s.feature == Feature::kAudio || (s.feature == Feature::kJoint && d < m->audio_dim);
          var(0, d) = audio_dim ? audio_var : visual_var;
        }
        s.gmms[k] = DiagGmm(Eigen::VectorXd::Ones(1), mean, var);
      }
    }
  }
}

// An utterance of three phonemes whose audio sits exactly on the audio means of a synchronous path
// (each position held for 4 frames); returns the path.
AvUtterance Unambiguous(const AvModel& m, std::vector<int>* path) {
  AvUtterance u;
  u.id = "u";
  u.phonemes = {PhonemeIndex("B"), PhonemeIndex("AA"), PhonemeIndex("S")};
  const int positions = 3 * kN, hold = 4;
  u.audio.resize(positions * hold, m.audio_dim);
  for (int p = 0; p < positions; ++p) {
    const int k = u.phonemes[p / kN] * kN + p % kN;
    const DiagGmm& g = m.chains[0].streams[0].gmms[k];
    for (int h = 0; h < hold; ++h) {
      u.audio.row(p * hold + h) = g.means().row(0).leftCols(m.audio_dim).cast<float>();
      path->push_back(p);
    }
  }
  return u;
}

Eigen::MatrixXf VisualMeansOnPath(const AvModel& m, const AvUtterance& u,
                                  const std::vector<int>& path) {
  return MixtureCentres(m, u, path);
}

// A CHMM whose visual chain follows the audio chain one frame late: it never leaves level with the
// audio chain by itself (P(stay | level) = 1, except in the last state, which must exit) and always
// catches up when one behind (P(stay | behind) = 0). Its visual states are then as certain as the
// audio's, and the visual path is the audio path delayed by a frame at each change of state.
void FollowTheAudio(AvModel* m, const std::vector<PhonemeId>& labels) {
  ChainParams& v = m->chains[1];
  v.stay.col(0).setZero();
  v.stay.col(1).setOnes();
  v.stay(UnitOf(v.units, labels.back()) * kN + kN - 1, 1) = 0.5;
}

TEST(Conversion, ReturnsTheGeneratingMeansOnUnambiguousAudio) {
  for (const char* name : {"ph-chmm", "ph-vi-chmm", "ph-mshmm", "ph-hmm"}) {
    AvModel m = AvModel::CreateSystem(FindSystem(name), kN, 2, 3);
    SetMeans(&m, 1e-4, 0.5);
    std::vector<int> path;
    const AvUtterance u = Unambiguous(m, &path);
    if (m.Coupled()) {
      FollowTheAudio(&m, u.phonemes);
      for (size_t t = path.size() - 1; t > 0; --t) path[t] = path[t - 1];
    }
    // The Viterbi sequence from the audio is the generating path.
    EXPECT_EQ(AudioViterbiPositions(m, u), path) << name;
    const Eigen::MatrixXf want = VisualMeansOnPath(m, u, path);
    const ConversionResult r =
        ConvertEm(m, u, Eigen::MatrixXf::Zero(u.NumFrames(), 3), ConversionOptions());
    EXPECT_LT((r.visual - want).cwiseAbs().maxCoeff(), 1e-3) << name;
    EXPECT_TRUE(r.converged) << name;
    EXPECT_LE(r.iterations, 3) << name;
    ASSERT_EQ(r.objective.size(), static_cast<size_t>(r.iterations) + 1);
    EXPECT_GT(r.objective.back(), r.objective.front()) << name;
  }
}

TEST(Conversion, ObjectiveNeverFalls) {
  std::mt19937 rng(3);
  std::normal_distribution<double> z(0.0, 1.0);
  for (const SystemSpec& spec : TableSystems()) {
    AvModel m = AvModel::CreateSystem(spec, kN, 2, 3);
    SetMeans(&m, 0.8, 0.6);  // ambiguous audio: the posteriors spread over states
    SplitAvMixtures(&m, 2);
    std::vector<int> path;
    AvUtterance u = Unambiguous(m, &path);
    for (Eigen::Index t = 0; t < u.audio.rows(); ++t) {
      for (Eigen::Index d = 0; d < u.audio.cols(); ++d) u.audio(t, d) += static_cast<float>(z(rng));
    }
    const std::vector<int> init = AudioViterbiPositions(m, u);
    ASSERT_EQ(init.size(), static_cast<size_t>(u.NumFrames())) << spec.name;
    ConversionOptions opts;
    opts.max_iterations = 20;
    opts.tolerance = 1e-6;
    const ConversionResult r = ConvertEm(m, u, MixtureCentres(m, u, init), opts);
    for (size_t i = 1; i < r.objective.size(); ++i) {
      EXPECT_GE(r.objective[i], r.objective[i - 1] - 1e-6 * std::fabs(r.objective[i - 1]))
          << spec.name << " iteration " << i;
    }
    EXPECT_TRUE(r.visual.allFinite()) << spec.name;
  }
}

// The joint HMM of `ms` (same states, same transitions): one Gaussian a state whose mean and
// variance are the audio stream's and the visual stream's side by side.
AvModel JointOf(const AvModel& ms) {
  AvModel j = AvModel::CreateSystem(FindSystem("ph-hmm"), kN, ms.audio_dim, ms.visual_dim);
  j.chains[0].stay = ms.chains[0].stay.col(0);
  const auto& a = ms.chains[0].streams[0].gmms;
  const auto& v = ms.chains[0].streams[1].gmms;
  for (size_t k = 0; k < a.size(); ++k) {
    Eigen::MatrixXd mean(1, ms.audio_dim + ms.visual_dim), var(1, ms.audio_dim + ms.visual_dim);
    mean << a[k].means(), v[k].means();
    var << a[k].variances(), v[k].variances();
    j.chains[0].streams[0].gmms[k] = DiagGmm(Eigen::VectorXd::Ones(1), mean, var);
  }
  return j;
}

// Where the audio and the visual states are one (a single chain, or coupled chains that cannot
// drift apart) and each state has one diagonal Gaussian, the joint density is the product of the
// streams': HMMI on the joint HMM and the EM conversion of the MSHMM, or of a locked CHMM, are the
// same iteration and must agree at every step, on ambiguous audio where the posteriors spread.
TEST(Conversion, HmmiAndTheStreamModelsAgreeWhereTheStatesAreLocked) {
  std::mt19937 rng(5);
  std::normal_distribution<double> z(0.0, 1.0);
  AvModel ms = AvModel::CreateSystem(FindSystem("ph-mshmm"), kN, 2, 3);
  SetMeans(&ms, 0.8, 0.6);
  for (Eigen::Index k = 0; k < ms.chains[0].stay.rows(); ++k)
    ms.chains[0].stay(k, 0) = 0.3 + 0.1 * static_cast<double>(k % 5);
  const AvModel joint = JointOf(ms);
  std::vector<int> path;
  AvUtterance u = Unambiguous(ms, &path);
  for (Eigen::Index t = 0; t < u.audio.rows(); ++t) {
    for (Eigen::Index d = 0; d < u.audio.cols(); ++d) u.audio(t, d) += static_cast<float>(z(rng));
  }
  ConversionOptions opts;
  opts.max_iterations = 6;
  opts.tolerance = 0.0;
  const Eigen::MatrixXf init = Eigen::MatrixXf::Constant(u.NumFrames(), 3, 0.5f);
  const ConversionResult a = ConvertEm(joint, u, init, opts);
  const ConversionResult b = ConvertEm(ms, u, init, opts);
  ASSERT_EQ(a.objective.size(), b.objective.size());
  for (size_t i = 0; i < a.objective.size(); ++i) {
    EXPECT_NEAR(a.objective[i], b.objective[i], 1e-5 * std::fabs(a.objective[i])) << i;
  }
  EXPECT_LT((a.visual - b.visual).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LT((a.viseme_posteriors - b.viseme_posteriors).cwiseAbs().maxCoeff(), 1e-4);

  // A CHMM whose chains cannot drift apart: every state lasts one frame (P(stay) = 0 wherever the
  // model is free to choose), so both chains advance together, as the joint HMM with P(stay) = 0.
  AvModel ch = AvModel::CreateSystem(FindSystem("ph-chmm"), kN, 2, 3);
  SetMeans(&ch, 0.8, 0.6);
  for (ChainParams& c : ch.chains) c.stay.setZero();
  ch.chains[0].stay.col(0).setOnes();  // Eq. 19: audio one ahead waits (fixed entries)
  ch.chains[1].stay.col(2).setOnes();
  ASSERT_EQ(ch.Problem(), "");
  AvModel locked_ms = AvModel::CreateSystem(FindSystem("ph-mshmm"), kN, 2, 3);
  locked_ms.chains[0].stay.setZero();
  for (size_t k = 0; k < ch.chains[0].streams[0].gmms.size(); ++k) {
    locked_ms.chains[0].streams[0].gmms[k] = ch.chains[0].streams[0].gmms[k];
    locked_ms.chains[0].streams[1].gmms[k] = ch.chains[1].streams[0].gmms[k];
  }
  AvUtterance one = u;
  one.audio = u.audio.topRows(3 * kN);  // one frame a position
  const Eigen::MatrixXf init1 = init.topRows(3 * kN);
  const ConversionResult c = ConvertEm(ch, one, init1, opts);
  const ConversionResult h = ConvertEm(JointOf(locked_ms), one, init1, opts);
  EXPECT_LT((c.visual - h.visual).cwiseAbs().maxCoeff(), 1e-4);
  ASSERT_EQ(c.objective.size(), h.objective.size());
  for (size_t i = 0; i < c.objective.size(); ++i) {
    EXPECT_NEAR(c.objective[i], h.objective[i], 1e-5 * std::fabs(h.objective[i])) << i;
  }
}

TEST(Conversion, RefusesWhatItCannotConvert) {
  const AvModel audio_only =
      AvModel::Create("a", Structure::kHmm, UnitSet::kPhoneme, kN, 2, 3, Feature::kAudio);
  AvModel m = AvModel::CreateSystem(FindSystem("ph-chmm"), kN, 2, 3);
  std::vector<int> path;
  const AvUtterance u = Unambiguous(m, &path);
  EXPECT_THROW(ConvertEm(audio_only, u, Eigen::MatrixXf::Zero(u.NumFrames(), 3)),
               std::invalid_argument);
  EXPECT_THROW(ConvertEm(m, u, Eigen::MatrixXf::Zero(u.NumFrames() - 1, 3)), std::invalid_argument);
  EXPECT_THROW(ConvertEm(m, u, Eigen::MatrixXf::Zero(u.NumFrames(), 4)), std::invalid_argument);
  AvUtterance too_short = u;
  too_short.audio = u.audio.topRows(3);  // 3 frames for 6 positions: no path
  EXPECT_THROW(ConvertEm(m, too_short, Eigen::MatrixXf::Zero(3, 3)), std::invalid_argument);
}

}  // namespace
}  // namespace chmm
