// Inference over an utterance model: forward-backward and Viterbi for one left-to-right chain (the
// HMM, the MSHMM, each chain of an FHMM) and for the two coupled chains of a CHMM (Sec. 3, Fig. 3;
// the transition constraints of Sec. 7.1, Eq. 17-19; the frontier algorithm of Appendix A).
// Everything is in log space; emissions come in as precomputed log-likelihoods, so this code knows
// nothing of GMMs (the GMM layer multiplies its component posteriors by the gammas here, Eq. A.15).
//
// Vocabulary:
//   utterance model  the states of the utterance's label sequence concatenated (5 states a unit),
//               S states, 0..S-1. A path starts in state 0 at the first frame and is in state S-1
//               at the last frame: the utterance is traversed completely.
//   stay / advance  the only moves of a chain (Eq. 17, 18: no skips): q_t = q_{t-1} or
//               q_{t-1} + 1. Their log probabilities are given per state, and are used as given
//               (not renormalised); a move the model forbids is -inf or simply never taken.
//   exit        with InferenceOptions::final_exit, the last state's advance is taken once more
//               after the last frame (HTK's transition into the exit state), so the likelihood is
//               a probability over utterances of every length and the re-estimated self-loop of
//               the last state is well defined. Without it the utterance just ends in S-1.
//   loglik      T x S: log p(o_t | state s), one row a frame.
//   gamma       T x S: P(q_t = s | O), the state posteriors (occupations); each row sums to 1.
//   expected counts  Σ_t P(q_{t-1} = s, q_t = s | O) (stay) and Σ_t P(q_{t-1} = s, q_t = s + 1 |
//               O) (advance, plus the exit): the xi sums, numerators of the transition update;
//               stay + advance of a state is its occupation over the frames that have a successor.
//   impossible  no path has non-zero probability (T < S, every path through a -inf emission, a
//               start or end the mask excludes): ok == false, log_likelihood == -inf, gammas and
//               counts zero, empty Viterbi paths. Never NaN.
//
// The coupled chains (CHMM, Eq. 19):
//   meta-state  (i, j): audio chain in state i (0..S_a-1), visual chain in state j (0..S_v-1).
//   transition  P(i_t, j_t | i_{t-1}, j_{t-1}) = P_a(i_t | i_{t-1}, j_{t-1}) P_v(j_t | i_{t-1},
//               j_{t-1}): each chain stays or advances by one, with probabilities that depend on
//               the predecessor meta-state (the paper's 3-D table), and a chain may not move to
//               two states away from the other chain's previous state (|i_t - j_{t-1}| >= 2 or
//               |j_t - i_{t-1}| >= 2 is forbidden: at most one state of asynchrony). From (0, 0)
//               this keeps every reachable meta-state in the band |i - j| <= 1, and the
//               meta-state lattice is the band: the frontier algorithm of Appendix A reduces to
//               forward-backward over it, O(T S) (at most 3 S meta-states, 4 predecessors each).
//   positions   state indices of the two chains are compared directly, as Eq. 19 does. The
//               caller expresses both chains over the SAME label sequence with the same number
//               of states a unit, so S_a == S_v and "one state of asynchrony" means one state of
//               the same unit or a neighbour. The ph-vi CHMM differs only in which parameters
//               the visual states tie to (viseme states rather than phoneme states): that is in
//               loglik_v's columns and in the transition tables, not here. S_a != S_v is allowed
//               (the band is still |i - j| <= 1); it is impossible unless |S_a - S_v| <= 1.
//   mask        an optional further restriction of the meta-states (true = allowed): e.g. the
//               diagonal alone locks the chains together. A path through a masked meta-state has
//               probability 0. The probabilities are not renormalised for it.
//   band layout tables over meta-states are S_a x 3: row i, column d = j - i + 1 (j = i - 1,
//               i, i + 1); MetaColumn(i, j) gives d. Entries for j outside 0..S_v-1 are unused.
//   emission    of (i, j) at frame t: loglik_a(t, i) + loglik_v(t, j) (Eq. A.6).
//   gamma_a, gamma_v  the per-chain state posteriors: marginals of the meta-state posteriors
//               (Eq. A.15's first factor). gamma_meta (T x 3 S_a, column 3 i + d) on request.
//   expected counts  per chain and predecessor meta-state (S_a x 3 each): Σ_t of the posterior
//               of the predecessor at t-1 with that chain staying / advancing at t (summed over
//               the other chain's move), plus the exit of (S_a-1, S_v-1) for both chains with
//               final_exit. These are the numerators of Eq. A.16; stay + advance (of one chain)
//               is the predecessor's occupation, its denominator.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace chmm {

struct InferenceOptions {
  // Multiply in the last state's advance after the last frame (see "exit" above), and count it.
  bool final_exit = true;
  // CoupledForwardBackward only: fill gamma_meta (T x 3 S_a).
  bool meta_posteriors = false;
  // Forward-backward in scaled probabilities (fast), falling back by itself to the log-space
  // recursion when a lattice would underflow there; false: log space throughout (the reference
  // the tests compare the fast path with). Viterbi is always in log space.
  bool scaled = true;
};

// One left-to-right chain of S states: log P(stay) and log P(advance) of every state, S values
// each. Values must not be NaN or above 0 (a probability above 1); -inf forbids the move.
struct ChainTransitions {
  Eigen::VectorXd log_stay;
  Eigen::VectorXd log_advance;
};

struct ChainPosteriors {
  bool ok = false;  // false: impossible utterance (see above)
  double log_likelihood = 0.0;
  Eigen::MatrixXd gamma;           // T x S
  Eigen::VectorXd stay_counts;     // S
  Eigen::VectorXd advance_counts;  // S (the last state's is the exit, 0 or 1)
};

struct ChainPath {
  bool ok = false;
  double log_prob = 0.0;    // of the best path, with the exit when final_exit
  std::vector<int> states;  // T states, empty when !ok
};

// loglik: T x S (T >= 1, S >= 1); values may be -inf, not NaN or +inf. Throws
// std::invalid_argument on sizes that disagree or values that are refused.
ChainPosteriors ForwardBackward(const Eigen::MatrixXd& loglik, const ChainTransitions& trans,
                                const InferenceOptions& opts = {});
ChainPath Viterbi(const Eigen::MatrixXd& loglik, const ChainTransitions& trans,
                  const InferenceOptions& opts = {});

// Column of meta-state (i, j) in the band layout (j - i + 1, 0..2 when |i - j| <= 1).
inline int MetaColumn(int i, int j) { return j - i + 1; }

using MetaStateMask = Eigen::Array<bool, Eigen::Dynamic, 3>;

// The coupled chains' transitions, each table S_a x 3 in the band layout and indexed by the
// PREDECESSOR meta-state: log P_a(stay | i, j), log P_a(advance | i, j), and the same for the
// visual chain. A move Eq. 19 forbids from (i, j) (the audio chain advancing from j = i - 1, the
// visual from j = i + 1, either past its last state) is never taken, whatever its entry says; a
// proper model has P(stay) = 1 there. mask: empty (every meta-state of the band) or S_a x 3.
struct CoupledTransitions {
  int num_audio_states = 0;   // S_a
  int num_visual_states = 0;  // S_v
  Eigen::MatrixXd log_stay_a, log_advance_a;
  Eigen::MatrixXd log_stay_v, log_advance_v;
  MetaStateMask mask;
};

struct CoupledPosteriors {
  bool ok = false;
  double log_likelihood = 0.0;
  Eigen::MatrixXd gamma_a;     // T x S_a
  Eigen::MatrixXd gamma_v;     // T x S_v
  Eigen::MatrixXd gamma_meta;  // T x 3 S_a (column 3 i + d) with meta_posteriors, else empty
  // S_a x 3 each, by predecessor meta-state.
  Eigen::MatrixXd stay_counts_a, advance_counts_a;
  Eigen::MatrixXd stay_counts_v, advance_counts_v;
};

struct CoupledPath {
  bool ok = false;
  double log_prob = 0.0;
  std::vector<int> audio_states;   // T, empty when !ok
  std::vector<int> visual_states;  // T
};

// loglik_a: T x S_a, loglik_v: T x S_v (same T >= 1). Throws std::invalid_argument as above, and
// on tables or a mask of the wrong size.
CoupledPosteriors CoupledForwardBackward(const Eigen::MatrixXd& loglik_a,
                                         const Eigen::MatrixXd& loglik_v,
                                         const CoupledTransitions& trans,
                                         const InferenceOptions& opts = {});
CoupledPath CoupledViterbi(const Eigen::MatrixXd& loglik_a, const Eigen::MatrixXd& loglik_v,
                           const CoupledTransitions& trans, const InferenceOptions& opts = {});

}  // namespace chmm
