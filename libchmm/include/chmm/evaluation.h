// Objective evaluation of predicted visual parameters (the paper's Sec. 7.2) and the oracle that
// tells the recogniser's share of the error from the method's.
//
// Vocabulary:
//   AMSE (Eq. 20)  (1/T) Σ_t ||ô_t - o_t||: the mean Euclidean norm of the error vector over all T
//                  frames of the test set. The paper calls it a mean square error but prints the
//                  norm without a square; the norm is what is computed.
//   ACC (Eq. 21)   (1/P) Σ_i corr(o_i, ô_i): the Pearson correlation of each coefficient's actual
//                  and predicted values over all T frames (means and deviations over the whole
//                  set), averaged over the P coefficients. A constant prediction has no
//                  correlation; it counts as 0.
//   state means    per phoneme and state (the phoneme's frames cut into `states` equal parts), the
//                  mean visual parameters of the training frames: looked up with a phone alignment,
//                  a Viterbi single-state prediction with a perfect recogniser (the oracle).
//   smoothing      the 3-frame moving average of the paper's Sec. 6 (centred; the end frames
//                  average the frames that exist).
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <string>
#include <vector>

#include "chmm/av_model.h"

namespace chmm {

// The oracle: 5 states a phoneme.
constexpr int kOracleStates = 5;

class StateMeans {
 public:
  StateMeans() = default;
  // From utterances with visual features and phoneme_starts. Throws std::invalid_argument when
  // none has both.
  static StateMeans Estimate(const std::vector<AvUtterance>& utts, int states = 5);
  // Per frame (starts.back() frames), the mean of its state; a state never seen in training takes
  // its phoneme's mean, a phoneme never seen the global mean. starts: phonemes.size() + 1 values.
  Eigen::MatrixXf Lookup(const std::vector<PhonemeId>& phonemes,
                         const std::vector<int>& starts) const;
  int states() const { return states_; }
  int dim() const { return static_cast<int>(means_.cols()); }
  bool empty() const { return means_.size() == 0; }

  // Binary: "CHMMSTM1", u32 states, u32 dim, u32 rows, then rows x (f64 count, dim x f32), and an
  // FNV-1a checksum. Parse throws std::runtime_error naming `name`.
  std::string Serialize() const;
  static StateMeans Parse(const std::string& bytes, const std::string& name);

 private:
  int states_ = 0;
  Eigen::MatrixXf means_;   // (NumPhonemes() x states) x dim
  Eigen::VectorXd counts_;  // frames behind each row
  Eigen::RowVectorXf global_;
};

// The state index (0..states-1) of frame `t` of a phoneme spanning [start, end).
inline int StateOfFrame(int t, int start, int end, int states) {
  const int len = end - start;
  return len <= 0 ? 0 : std::min(states - 1, (t - start) * states / len);
}

Eigen::MatrixXf MovingAverage(const Eigen::MatrixXf& x, int width = 3);

struct Scores {
  double amse = 0.0;
  double acc = 0.0;
  long frames = 0;
};

// Eq. 20-21 over every frame added, accumulated in double.
class ScoreAccumulator {
 public:
  // predicted, actual: frames x P, the same size. Throws std::invalid_argument otherwise.
  void Add(const Eigen::MatrixXf& predicted, const Eigen::MatrixXf& actual);
  Scores Result() const;
  // The correlation of one coefficient alone (Fig. 7/11's first coefficient, for instance).
  double Correlation(int i) const;

 private:
  long n_ = 0;
  double norm_sum_ = 0.0;
  Eigen::ArrayXd sp_, sa_, spp_, saa_, spa_;
};

}  // namespace chmm
