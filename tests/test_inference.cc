// Inference over utterance models, checked against brute-force enumeration of every state path of
// tiny models (written from Eq. 17-19 directly, not from the lattice): log-likelihood, posteriors,
// expected counts and Viterbi, for the single chain and the coupled chains, with and without the
// exit; impossible utterances, underflow, and the coupled model locked into a single chain.
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "chmm/inference.h"

namespace chmm {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

double LogAdd(double a, double b) {
  if (a == kNegInf) return b;
  if (b == kNegInf) return a;
  const double m = std::max(a, b);
  return m + std::log(std::exp(a - m) + std::exp(b - m));
}

Eigen::MatrixXd RandomLoglik(int frames, int states, std::mt19937* rng, double offset = 0.0) {
  std::uniform_real_distribution<double> u(-4.0, 0.0);
  Eigen::MatrixXd m(frames, states);
  for (int t = 0; t < frames; ++t) {
    for (int s = 0; s < states; ++s) m(t, s) = offset + u(*rng);
  }
  return m;
}

// A random probability p in (0.05, 0.95): returns log p, *log_rest = log (1 - p).
double RandomSplit(std::mt19937* rng, double* log_rest) {
  std::uniform_real_distribution<double> u(0.05, 0.95);
  const double p = u(*rng);
  *log_rest = std::log(1.0 - p);
  return std::log(p);
}

ChainTransitions RandomChain(int states, std::mt19937* rng) {
  ChainTransitions tr;
  tr.log_stay.resize(states);
  tr.log_advance.resize(states);
  for (int s = 0; s < states; ++s) tr.log_stay(s) = RandomSplit(rng, &tr.log_advance(s));
  return tr;
}

// Proper tables: where Eq. 19 forbids a chain's advance from (i, j), its stay is 1.
CoupledTransitions RandomCoupled(int sa, int sv, std::mt19937* rng) {
  CoupledTransitions tr;
  tr.num_audio_states = sa;
  tr.num_visual_states = sv;
  tr.log_stay_a.setZero(sa, 3);
  tr.log_advance_a.setConstant(sa, 3, kNegInf);
  tr.log_stay_v.setZero(sa, 3);
  tr.log_advance_v.setConstant(sa, 3, kNegInf);
  for (int i = 0; i < sa; ++i) {
    for (int d = 0; d < 3; ++d) {
      const int j = i - 1 + d;
      const bool last = i == sa - 1 && j == sv - 1;  // both may exit
      if (j >= i || last) tr.log_stay_a(i, d) = RandomSplit(rng, &tr.log_advance_a(i, d));
      if (j <= i || last) tr.log_stay_v(i, d) = RandomSplit(rng, &tr.log_advance_v(i, d));
    }
  }
  return tr;
}

// ---- Brute force, single chain: every sequence in {0..S-1}^T, Eq. 17 as the only rule.
struct BruteChain {
  double log_likelihood = kNegInf;
  Eigen::MatrixXd gamma;
  Eigen::VectorXd stay, advance;
  double best = kNegInf;
  std::vector<int> best_path;
};

BruteChain BruteForceChain(const Eigen::MatrixXd& ll, const ChainTransitions& tr, bool exit) {
  const int frames = static_cast<int>(ll.rows());
  const int states = static_cast<int>(ll.cols());
  std::vector<std::vector<int>> paths;
  std::vector<double> logp;
  std::vector<int> q(frames, 0);
  std::function<void(int)> rec = [&](int t) {
    if (t == frames) {
      if (q[0] != 0 || q[frames - 1] != states - 1) return;
      double lp = ll(0, q[0]);
      for (int k = 1; k < frames; ++k) {
        if (q[k] == q[k - 1]) {
          lp += tr.log_stay(q[k - 1]);
        } else if (q[k] == q[k - 1] + 1) {
          lp += tr.log_advance(q[k - 1]);
        } else {
          return;  // Eq. 17
        }
        lp += ll(k, q[k]);
      }
      if (exit) lp += tr.log_advance(states - 1);
      paths.push_back(q);
      logp.push_back(lp);
      return;
    }
    for (int s = 0; s < states; ++s) {
      q[t] = s;
      rec(t + 1);
    }
  };
  rec(0);
  BruteChain b;
  for (double lp : logp) b.log_likelihood = LogAdd(b.log_likelihood, lp);
  b.gamma = Eigen::MatrixXd::Zero(frames, states);
  b.stay = Eigen::VectorXd::Zero(states);
  b.advance = Eigen::VectorXd::Zero(states);
  for (size_t p = 0; p < paths.size(); ++p) {
    const double w = std::exp(logp[p] - b.log_likelihood);
    for (int t = 0; t < frames; ++t) b.gamma(t, paths[p][t]) += w;
    for (int t = 1; t < frames; ++t) {
      if (paths[p][t] == paths[p][t - 1]) {
        b.stay(paths[p][t - 1]) += w;
      } else {
        b.advance(paths[p][t - 1]) += w;
      }
    }
    if (exit) b.advance(states - 1) += w;
    if (logp[p] > b.best) {
      b.best = logp[p];
      b.best_path = paths[p];
    }
  }
  return b;
}

// ---- Brute force, coupled chains: every pair of sequences, Eq. 19 checked chain by chain.
struct BruteCoupled {
  double log_likelihood = kNegInf;
  Eigen::MatrixXd gamma_a, gamma_v;
  Eigen::MatrixXd stay_a, adv_a, stay_v, adv_v;  // S_a x 3 by predecessor
  double best = kNegInf;
  std::vector<int> best_a, best_v;
};

BruteCoupled BruteForceCoupled(const Eigen::MatrixXd& la, const Eigen::MatrixXd& lv,
                               const CoupledTransitions& tr, bool exit) {
  const int frames = static_cast<int>(la.rows());
  const int sa = tr.num_audio_states;
  const int sv = tr.num_visual_states;
  struct Path {
    std::vector<int> a, v;
    double logp;
  };
  std::vector<Path> paths;
  std::vector<int> qa(frames), qv(frames);
  auto allowed = [&](int i, int j) {
    return tr.mask.size() == 0 || (std::abs(i - j) <= 1 && tr.mask(i, j - i + 1));
  };
  // Eq. 19 for chain s moving to `now` from its `prev`, the other chain having been at `other`.
  auto chain_ok = [](int now, int prev, int other) {
    return (now == prev || now == prev + 1) && std::abs(now - other) < 2;
  };
  std::function<void(int)> rec = [&](int t) {
    if (t == frames) {
      if (qa[0] != 0 || qv[0] != 0 || qa[frames - 1] != sa - 1 || qv[frames - 1] != sv - 1) return;
      double lp = la(0, 0) + lv(0, 0);
      if (!allowed(0, 0)) return;
      for (int k = 1; k < frames; ++k) {
        const int i = qa[k - 1], j = qv[k - 1];
        if (!chain_ok(qa[k], i, j) || !chain_ok(qv[k], j, i) || !allowed(qa[k], qv[k])) return;
        const int d = j - i + 1;  // in the band: checked at the previous step
        lp += qa[k] == i ? tr.log_stay_a(i, d) : tr.log_advance_a(i, d);
        lp += qv[k] == j ? tr.log_stay_v(i, d) : tr.log_advance_v(i, d);
        lp += la(k, qa[k]) + lv(k, qv[k]);
      }
      if (exit) {
        const int d = (sv - 1) - (sa - 1) + 1;
        lp += tr.log_advance_a(sa - 1, d) + tr.log_advance_v(sa - 1, d);
      }
      if (lp != kNegInf) paths.push_back({qa, qv, lp});
      return;
    }
    for (int i = 0; i < sa; ++i) {
      for (int j = 0; j < sv; ++j) {
        qa[t] = i;
        qv[t] = j;
        rec(t + 1);
      }
    }
  };
  rec(0);
  BruteCoupled b;
  for (const Path& p : paths) b.log_likelihood = LogAdd(b.log_likelihood, p.logp);
  b.gamma_a = Eigen::MatrixXd::Zero(frames, sa);
  b.gamma_v = Eigen::MatrixXd::Zero(frames, sv);
  b.stay_a = b.adv_a = b.stay_v = b.adv_v = Eigen::MatrixXd::Zero(sa, 3);
  for (const Path& p : paths) {
    const double w = std::exp(p.logp - b.log_likelihood);
    for (int t = 0; t < frames; ++t) {
      b.gamma_a(t, p.a[t]) += w;
      b.gamma_v(t, p.v[t]) += w;
    }
    for (int t = 1; t < frames; ++t) {
      const int i = p.a[t - 1], d = p.v[t - 1] - i + 1;
      (p.a[t] == i ? b.stay_a : b.adv_a)(i, d) += w;
      (p.v[t] == p.v[t - 1] ? b.stay_v : b.adv_v)(i, d) += w;
    }
    if (exit) {
      b.adv_a(sa - 1, sv - sa + 1) += w;
      b.adv_v(sa - 1, sv - sa + 1) += w;
    }
    if (p.logp > b.best) {
      b.best = p.logp;
      b.best_a = p.a;
      b.best_v = p.v;
    }
  }
  return b;
}

void ExpectRowsSumToOne(const Eigen::MatrixXd& g) {
  for (Eigen::Index t = 0; t < g.rows(); ++t) EXPECT_NEAR(g.row(t).sum(), 1.0, 1e-10) << t;
}

TEST(ChainInference, MatchesBruteForce) {
  std::mt19937 rng(17);
  int cases = 0;
  for (bool exit : {true, false}) {
    for (int states = 1; states <= 3; ++states) {
      for (int frames = states; frames <= 7; ++frames) {
        for (int rep = 0; rep < 3; ++rep) {
          const Eigen::MatrixXd ll = RandomLoglik(frames, states, &rng);
          const ChainTransitions tr = RandomChain(states, &rng);
          InferenceOptions opts;
          opts.final_exit = exit;
          const BruteChain b = BruteForceChain(ll, tr, exit);
          const ChainPosteriors fb = ForwardBackward(ll, tr, opts);
          ASSERT_TRUE(fb.ok);
          EXPECT_NEAR(fb.log_likelihood, b.log_likelihood, 1e-10);
          EXPECT_LT((fb.gamma - b.gamma).cwiseAbs().maxCoeff(), 1e-10);
          EXPECT_LT((fb.stay_counts - b.stay).cwiseAbs().maxCoeff(), 1e-10);
          EXPECT_LT((fb.advance_counts - b.advance).cwiseAbs().maxCoeff(), 1e-10);
          ExpectRowsSumToOne(fb.gamma);
          const ChainPath vit = Viterbi(ll, tr, opts);
          ASSERT_TRUE(vit.ok);
          EXPECT_NEAR(vit.log_prob, b.best, 1e-10);
          EXPECT_EQ(vit.states, b.best_path);
          ++cases;
        }
      }
    }
  }
  EXPECT_GT(cases, 50);
}

TEST(ChainInference, ImpossibleUtteranceIsMinusInfinityNotNaN) {
  std::mt19937 rng(3);
  const ChainTransitions tr = RandomChain(3, &rng);
  const Eigen::MatrixXd ll = RandomLoglik(2, 3, &rng);  // T < S: would need a skip
  const ChainPosteriors fb = ForwardBackward(ll, tr);
  EXPECT_FALSE(fb.ok);
  EXPECT_EQ(fb.log_likelihood, kNegInf);
  EXPECT_TRUE(fb.gamma.allFinite());
  EXPECT_EQ(fb.gamma.cwiseAbs().sum(), 0.0);
  EXPECT_TRUE(fb.stay_counts.allFinite());
  const ChainPath vit = Viterbi(ll, tr);
  EXPECT_FALSE(vit.ok);
  EXPECT_EQ(vit.log_prob, kNegInf);
  EXPECT_TRUE(vit.states.empty());

  // Every path through a -inf emission: impossible too.
  Eigen::MatrixXd blocked = RandomLoglik(5, 3, &rng);
  blocked.row(2).setConstant(kNegInf);
  EXPECT_FALSE(ForwardBackward(blocked, tr).ok);
  EXPECT_FALSE(Viterbi(blocked, tr).ok);
}

TEST(ChainInference, SkipsNeverGetMass) {
  // T == S: the only path advances every frame, so gamma is the identity.
  std::mt19937 rng(5);
  const ChainTransitions tr = RandomChain(3, &rng);
  const ChainPosteriors fb = ForwardBackward(RandomLoglik(3, 3, &rng), tr);
  ASSERT_TRUE(fb.ok);
  EXPECT_LT((fb.gamma - Eigen::MatrixXd::Identity(3, 3)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(fb.stay_counts.sum(), 0.0, 1e-12);
  // A state whose emission is -inf everywhere would have to be skipped: impossible.
  Eigen::MatrixXd ll = RandomLoglik(6, 3, &rng);
  ll.col(1).setConstant(kNegInf);
  EXPECT_FALSE(ForwardBackward(ll, tr).ok);
}

TEST(ChainInference, LargeLogLikelihoodsDoNotUnderflow) {
  std::mt19937 rng(11);
  const int frames = 7, states = 3;
  const Eigen::MatrixXd ll = RandomLoglik(frames, states, &rng);
  const Eigen::MatrixXd big = (ll.array() - 1e4).matrix();
  const ChainTransitions tr = RandomChain(states, &rng);
  const ChainPosteriors a = ForwardBackward(ll, tr);
  const ChainPosteriors b = ForwardBackward(big, tr);
  ASSERT_TRUE(b.ok);
  EXPECT_TRUE(std::isfinite(b.log_likelihood));
  EXPECT_NEAR(b.log_likelihood, a.log_likelihood - 1e4 * frames, 1e-6);
  EXPECT_LT((a.gamma - b.gamma).cwiseAbs().maxCoeff(), 1e-9);
  ExpectRowsSumToOne(b.gamma);
  EXPECT_EQ(Viterbi(ll, tr).states, Viterbi(big, tr).states);

  // A long utterance: 2000 frames of 30 states, each frame about -1e4.
  std::mt19937 rng2(12);
  const Eigen::MatrixXd longll = RandomLoglik(2000, 30, &rng2, -1e4);
  const ChainPosteriors l = ForwardBackward(longll, RandomChain(30, &rng2));
  ASSERT_TRUE(l.ok);
  EXPECT_TRUE(std::isfinite(l.log_likelihood));
  ExpectRowsSumToOne(l.gamma);
  EXPECT_NEAR(l.stay_counts.sum() + l.advance_counts.sum(), 2000.0, 1e-6);
}

TEST(ChainInference, RefusesBadInput) {
  std::mt19937 rng(1);
  const ChainTransitions tr = RandomChain(3, &rng);
  Eigen::MatrixXd ll = RandomLoglik(4, 3, &rng);
  EXPECT_THROW(ForwardBackward(RandomLoglik(4, 2, &rng), tr), std::invalid_argument);
  ll(1, 1) = std::nan("");
  EXPECT_THROW(ForwardBackward(ll, tr), std::invalid_argument);
  ll(1, 1) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(Viterbi(ll, tr), std::invalid_argument);
  ChainTransitions bad = tr;
  bad.log_stay(0) = 0.5;
  EXPECT_THROW(ForwardBackward(RandomLoglik(4, 3, &rng), bad), std::invalid_argument);
}

TEST(CoupledInference, MatchesBruteForce) {
  std::mt19937 rng(23);
  int cases = 0;
  for (bool exit : {true, false}) {
    for (int sa = 1; sa <= 3; ++sa) {
      for (int sv = std::max(1, sa - 1); sv <= std::min(3, sa + 1); ++sv) {
        for (int frames = std::max(sa, sv); frames <= 6; ++frames) {
          for (int rep = 0; rep < 2; ++rep) {
            const Eigen::MatrixXd la = RandomLoglik(frames, sa, &rng);
            const Eigen::MatrixXd lv = RandomLoglik(frames, sv, &rng);
            const CoupledTransitions tr = RandomCoupled(sa, sv, &rng);
            InferenceOptions opts;
            opts.final_exit = exit;
            opts.meta_posteriors = true;
            const BruteCoupled b = BruteForceCoupled(la, lv, tr, exit);
            const CoupledPosteriors fb = CoupledForwardBackward(la, lv, tr, opts);
            ASSERT_TRUE(fb.ok) << sa << " " << sv << " " << frames;
            EXPECT_NEAR(fb.log_likelihood, b.log_likelihood, 1e-10);
            EXPECT_LT((fb.gamma_a - b.gamma_a).cwiseAbs().maxCoeff(), 1e-10);
            EXPECT_LT((fb.gamma_v - b.gamma_v).cwiseAbs().maxCoeff(), 1e-10);
            EXPECT_LT((fb.stay_counts_a - b.stay_a).cwiseAbs().maxCoeff(), 1e-10);
            EXPECT_LT((fb.advance_counts_a - b.adv_a).cwiseAbs().maxCoeff(), 1e-10);
            EXPECT_LT((fb.stay_counts_v - b.stay_v).cwiseAbs().maxCoeff(), 1e-10);
            EXPECT_LT((fb.advance_counts_v - b.adv_v).cwiseAbs().maxCoeff(), 1e-10);
            ExpectRowsSumToOne(fb.gamma_a);
            ExpectRowsSumToOne(fb.gamma_v);
            ExpectRowsSumToOne(fb.gamma_meta);
            const CoupledPath vit = CoupledViterbi(la, lv, tr, opts);
            ASSERT_TRUE(vit.ok);
            EXPECT_NEAR(vit.log_prob, b.best, 1e-10);
            EXPECT_EQ(vit.audio_states, b.best_a);
            EXPECT_EQ(vit.visual_states, b.best_v);
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_GT(cases, 40);
}

TEST(CoupledInference, AsynchronyOfTwoNeverGetsMass) {
  // The audio emissions pull the audio chain two states ahead of the visual chain at frame 2
  // (audio wants state 2, visual wants state 0); Eq. 19 keeps every path within one state.
  std::mt19937 rng(29);
  const int frames = 6, s = 3;
  Eigen::MatrixXd la = Eigen::MatrixXd::Constant(frames, s, -50.0);
  Eigen::MatrixXd lv = Eigen::MatrixXd::Constant(frames, s, -50.0);
  la.col(0).head(1).setZero();
  la.col(2).segment(2, 4).setZero();
  lv.col(0).head(4).setZero();
  lv.col(2).segment(5, 1).setZero();
  const CoupledTransitions tr = RandomCoupled(s, s, &rng);
  InferenceOptions opts;
  opts.meta_posteriors = true;
  const CoupledPosteriors fb = CoupledForwardBackward(la, lv, tr, opts);
  ASSERT_TRUE(fb.ok);
  const BruteCoupled b = BruteForceCoupled(la, lv, tr, true);
  EXPECT_NEAR(fb.log_likelihood, b.log_likelihood, 1e-9);
  for (int t = 0; t < frames; ++t) {
    double band = 0.0;
    for (int i = 0; i < s; ++i) {
      for (int j = 0; j < s; ++j) {
        const double pij = [&] {
          if (std::abs(i - j) > 1) return 0.0;
          return fb.gamma_meta(t, 3 * i + MetaColumn(i, j));
        }();
        band += pij;
      }
    }
    EXPECT_NEAR(band, 1.0, 1e-10);
    // gamma_a and gamma_v are the marginals of the meta-state posteriors.
    for (int i = 0; i < s; ++i) {
      double sum = 0.0;
      for (int j = std::max(0, i - 1); j <= std::min(s - 1, i + 1); ++j) {
        sum += fb.gamma_meta(t, 3 * i + MetaColumn(i, j));
      }
      EXPECT_NEAR(sum, fb.gamma_a(t, i), 1e-12);
    }
  }
  const CoupledPath vit = CoupledViterbi(la, lv, tr);
  ASSERT_TRUE(vit.ok);
  for (int t = 0; t < frames; ++t)
    EXPECT_LE(std::abs(vit.audio_states[t] - vit.visual_states[t]), 1);
}

TEST(CoupledInference, ImpossibleAndUnderflow) {
  std::mt19937 rng(31);
  const CoupledTransitions tr = RandomCoupled(3, 3, &rng);
  // T < S.
  const CoupledPosteriors fb =
      CoupledForwardBackward(RandomLoglik(2, 3, &rng), RandomLoglik(2, 3, &rng), tr);
  EXPECT_FALSE(fb.ok);
  EXPECT_EQ(fb.log_likelihood, kNegInf);
  EXPECT_TRUE(fb.gamma_a.allFinite());
  EXPECT_TRUE(fb.stay_counts_a.allFinite());
  EXPECT_FALSE(CoupledViterbi(RandomLoglik(2, 3, &rng), RandomLoglik(2, 3, &rng), tr).ok);
  // |S_a - S_v| = 2: the end meta-state is outside the band.
  const CoupledTransitions wide = RandomCoupled(3, 1, &rng);
  EXPECT_FALSE(CoupledForwardBackward(RandomLoglik(6, 3, &rng), RandomLoglik(6, 1, &rng), wide).ok);

  // About -1e4 a frame in each chain.
  const Eigen::MatrixXd la = RandomLoglik(7, 3, &rng);
  const Eigen::MatrixXd lv = RandomLoglik(7, 3, &rng);
  const CoupledPosteriors small = CoupledForwardBackward(la, lv, tr);
  const CoupledPosteriors big =
      CoupledForwardBackward((la.array() - 1e4).matrix(), (lv.array() - 1e4).matrix(), tr);
  ASSERT_TRUE(big.ok);
  EXPECT_NEAR(big.log_likelihood, small.log_likelihood - 2e4 * 7, 1e-6);
  EXPECT_LT((big.gamma_a - small.gamma_a).cwiseAbs().maxCoeff(), 1e-9);
  ExpectRowsSumToOne(big.gamma_v);

  const CoupledTransitions long_tr = RandomCoupled(30, 30, &rng);
  const CoupledPosteriors l = CoupledForwardBackward(RandomLoglik(1000, 30, &rng, -1e4),
                                                     RandomLoglik(1000, 30, &rng, -1e4), long_tr);
  ASSERT_TRUE(l.ok);
  EXPECT_TRUE(std::isfinite(l.log_likelihood));
  ExpectRowsSumToOne(l.gamma_a);
  ExpectRowsSumToOne(l.gamma_v);
  EXPECT_NEAR(l.stay_counts_a.sum() + l.advance_counts_a.sum(), 1000.0, 1e-6);
  EXPECT_NEAR(l.stay_counts_v.sum() + l.advance_counts_v.sum(), 1000.0, 1e-6);
}

TEST(CoupledInference, LockedChainsReduceToSingleChain) {
  // The diagonal mask with a visual factor of 1 for both moves locks the visual chain to the
  // audio chain: the coupled model is then the single chain with the summed emissions.
  std::mt19937 rng(37);
  for (bool exit : {true, false}) {
    for (int frames = 3; frames <= 9; ++frames) {
      const int s = 3;
      const Eigen::MatrixXd la = RandomLoglik(frames, s, &rng);
      const Eigen::MatrixXd lv = RandomLoglik(frames, s, &rng);
      const ChainTransitions chain = RandomChain(s, &rng);
      CoupledTransitions tr;
      tr.num_audio_states = tr.num_visual_states = s;
      tr.log_stay_a.setConstant(s, 3, kNegInf);
      tr.log_advance_a.setConstant(s, 3, kNegInf);
      tr.log_stay_v.setZero(s, 3);
      tr.log_advance_v.setZero(s, 3);
      tr.mask.setConstant(s, 3, false);
      for (int i = 0; i < s; ++i) {
        tr.log_stay_a(i, 1) = chain.log_stay(i);
        tr.log_advance_a(i, 1) = chain.log_advance(i);
        tr.mask(i, 1) = true;
      }
      InferenceOptions opts;
      opts.final_exit = exit;
      const ChainPosteriors single = ForwardBackward(la + lv, chain, opts);
      const CoupledPosteriors coupled = CoupledForwardBackward(la, lv, tr, opts);
      ASSERT_TRUE(single.ok && coupled.ok);
      EXPECT_NEAR(coupled.log_likelihood, single.log_likelihood, 1e-10);
      EXPECT_LT((coupled.gamma_a - single.gamma).cwiseAbs().maxCoeff(), 1e-10);
      EXPECT_LT((coupled.gamma_v - single.gamma).cwiseAbs().maxCoeff(), 1e-10);
      EXPECT_LT((coupled.stay_counts_a.col(1) - single.stay_counts).cwiseAbs().maxCoeff(), 1e-10);
      EXPECT_LT((coupled.advance_counts_a.col(1) - single.advance_counts).cwiseAbs().maxCoeff(),
                1e-10);
      const ChainPath sp = Viterbi(la + lv, chain, opts);
      const CoupledPath cp = CoupledViterbi(la, lv, tr, opts);
      EXPECT_NEAR(cp.log_prob, sp.log_prob, 1e-10);
      EXPECT_EQ(cp.audio_states, sp.states);
      EXPECT_EQ(cp.visual_states, sp.states);
    }
  }
}

TEST(CoupledInference, RefusesBadInput) {
  std::mt19937 rng(41);
  const CoupledTransitions tr = RandomCoupled(3, 3, &rng);
  EXPECT_THROW(CoupledForwardBackward(RandomLoglik(4, 3, &rng), RandomLoglik(5, 3, &rng), tr),
               std::invalid_argument);
  EXPECT_THROW(CoupledForwardBackward(RandomLoglik(4, 2, &rng), RandomLoglik(4, 3, &rng), tr),
               std::invalid_argument);
  CoupledTransitions bad = tr;
  bad.log_stay_v.resize(3, 2);
  EXPECT_THROW(CoupledViterbi(RandomLoglik(4, 3, &rng), RandomLoglik(4, 3, &rng), bad),
               std::invalid_argument);
  bad = tr;
  bad.mask.setConstant(2, 3, true);
  EXPECT_THROW(CoupledViterbi(RandomLoglik(4, 3, &rng), RandomLoglik(4, 3, &rng), bad),
               std::invalid_argument);
}

// The fast scaled-probability forward-backward against the log-space one, on ordinary lattices, on
// lattices whose emissions differ by thousands of nats between states (where the scaled path
// falls back by itself), and on a long one.
TEST(ScaledInference, AgreesWithLogSpace) {
  InferenceOptions log_space;
  log_space.scaled = false;
  std::mt19937 rng(21);
  for (int trial = 0; trial < 40; ++trial) {
    const int frames = 5 + trial, states = 1 + trial % 9;
    Eigen::MatrixXd ll = RandomLoglik(frames, states, &rng, -50.0 * trial);
    if (trial % 4 == 3) ll.col(states - 1) -= Eigen::VectorXd::Constant(frames, 3000.0);
    if (trial % 5 == 4) ll(frames / 2, 0) -= 2000.0;
    const ChainTransitions tr = RandomChain(states, &rng);
    const ChainPosteriors f = ForwardBackward(ll, tr);
    const ChainPosteriors g = ForwardBackward(ll, tr, log_space);
    ASSERT_EQ(f.ok, g.ok) << trial;
    if (!g.ok) continue;
    EXPECT_NEAR(f.log_likelihood, g.log_likelihood, 1e-9 * std::fabs(g.log_likelihood)) << trial;
    EXPECT_LT((f.gamma - g.gamma).cwiseAbs().maxCoeff(), 1e-9) << trial;
    EXPECT_LT((f.stay_counts - g.stay_counts).cwiseAbs().maxCoeff(), 1e-8) << trial;
    EXPECT_LT((f.advance_counts - g.advance_counts).cwiseAbs().maxCoeff(), 1e-8) << trial;
  }
  for (int trial = 0; trial < 30; ++trial) {
    const int frames = 6 + trial, sa = 1 + trial % 6, sv = std::max(1, sa - 1 + trial % 3);
    Eigen::MatrixXd la = RandomLoglik(frames, sa, &rng), lv = RandomLoglik(frames, sv, &rng);
    if (trial % 3 == 2) lv.col(0) -= Eigen::VectorXd::Constant(frames, 5000.0);
    const CoupledTransitions tr = RandomCoupled(sa, sv, &rng);
    const CoupledPosteriors f = CoupledForwardBackward(la, lv, tr);
    const CoupledPosteriors g = CoupledForwardBackward(la, lv, tr, log_space);
    ASSERT_EQ(f.ok, g.ok) << trial;
    if (!g.ok) continue;
    EXPECT_NEAR(f.log_likelihood, g.log_likelihood, 1e-9 * std::fabs(g.log_likelihood)) << trial;
    EXPECT_LT((f.gamma_a - g.gamma_a).cwiseAbs().maxCoeff(), 1e-9) << trial;
    EXPECT_LT((f.gamma_v - g.gamma_v).cwiseAbs().maxCoeff(), 1e-9) << trial;
    EXPECT_LT((f.stay_counts_a - g.stay_counts_a).cwiseAbs().maxCoeff(), 1e-8) << trial;
    EXPECT_LT((f.advance_counts_v - g.advance_counts_v).cwiseAbs().maxCoeff(), 1e-8) << trial;
  }
  std::mt19937 rng2(22);
  const Eigen::MatrixXd longll = RandomLoglik(3000, 60, &rng2, -1e4);
  const ChainTransitions tr = RandomChain(60, &rng2);
  const ChainPosteriors f = ForwardBackward(longll, tr);
  const ChainPosteriors g = ForwardBackward(longll, tr, log_space);
  ASSERT_TRUE(f.ok);
  EXPECT_NEAR(f.log_likelihood, g.log_likelihood, 1e-9 * std::fabs(g.log_likelihood));
  EXPECT_LT((f.gamma - g.gamma).cwiseAbs().maxCoeff(), 1e-8);
}

}  // namespace
}  // namespace chmm
