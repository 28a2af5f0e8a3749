// EM-based A/V conversion (the paper's Sec. 4, Fig. 6, Eq. 3-11): the visual parameters that
// maximise the likelihood of the audio and themselves under a trained AV model, given the audio
// and the utterance's label sequence. The same iteration serves every structure with a visual
// stream: CHMM (Eq. 9), MSHMM (Eq. 10), FHMM (Eq. 11), and the joint-observation HMM, where it is
// Choi and Hwang's HMM inversion (HMMI).
//
// Vocabulary:
//   visual estimate  O^v(l): T x visual_dim at 100 Hz, the l-th iterate. O^v(0) comes from a state
//               path (Fig. 6: the mixture centre Σ_k w_k μ_k of each frame's visual state on the
//               Viterbi sequence of a recogniser) or is given.
//   E step      forward-backward over the utterance model with the audio and O^v(l-1): the
//               posterior γ_t(q, k) of each visual state and component (Eq. A.15).
//   M step      each frame and dimension independently (diagonal covariances):
//                 o_t,i = Σ_{q,k} γ_t(q, k) μ_qk(i) / σ²_qk(i)  /  Σ_{q,k} γ_t(q, k) / σ²_qk(i),
//               the maximiser of the auxiliary function of Eq. 5. The paper's Eq. 9 prints an
//               extra factor w_qk; γ_t(q, k) already holds the component's weight (A.15), and
//               multiplying it in again would not maximise Eq. 5, so it is not.
//               For the joint HMM the components' visual halves are used, with γ from the joint
//               vector.
//   objective   log P(O^a, O^v(l) | labels) per frame: EM never lowers it (recorded per iteration,
//               the paper's Fig. 10).
//   change      RMS difference between successive estimates over all frames and dimensions; the
//               iteration stops when it falls below tolerance * (RMS of the estimate), or at
//               max_iterations.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

#include "chmm/av_model.h"

namespace chmm {

// How the M step weights each state's mixture components.
enum class ComponentWeighting {
  kPosterior,  // γ_t(q, k) of A.15: the EM maximiser of Eq. 5 (the objective never falls)
  kPrinted,    // γ_t(q, k) w_qk: Eq. 9-11 as printed, the weight counted twice
  kPrior,      // γ_t(q) w_qk: state occupation times the component's prior weight (Eq. 8 without
               // the Gaussian's exponential): each state's precision-weighted mixture centre
};

struct ConversionOptions {
  ComponentWeighting weighting = ComponentWeighting::kPosterior;
  int max_iterations = 10;
  double tolerance = 1e-3;
  std::string Validate() const;
};

struct ConversionResult {
  Eigen::MatrixXf visual;         // T x visual_dim: the last estimate
  std::vector<double> objective;  // per frame, of O^v(0), O^v(1), ... (iterations + 1 values)
  std::vector<double> change;     // RMS change of each iteration
  int iterations = 0;
  bool converged = false;
  // T x NumVisemes(): the visual chain's state occupation under the last estimate, summed per
  // viseme (phoneme states through Table 1's map); rows sum to 1.
  Eigen::MatrixXf viseme_posteriors;
};

// The visual state of every frame's position on a path of the visual chain (or of the single
// chain), turned into mixture centres: T x visual_dim. positions: T values in 0..positions-1.
Eigen::MatrixXf MixtureCentres(const AvModel& model, const AvUtterance& utt,
                               const std::vector<int>& positions);

// The best path of the visual chain (or the single chain) given the audio alone: the Viterbi
// state sequence that initialises the conversion when the label sequence is known. For models
// whose visual chain sees no audio (FHMM), the audio chain's path is used, positions shared.
std::vector<int> AudioViterbiPositions(const AvModel& model, const AvUtterance& utt);

// Runs the conversion from `initial` (T x visual_dim). utt supplies the audio and the label
// sequence; its visual features are ignored. Throws std::invalid_argument for a model without a
// visual stream, or sizes that disagree; std::runtime_error if the objective falls (a bug).
ConversionResult ConvertEm(const AvModel& model, const AvUtterance& utt,
                           const Eigen::MatrixXf& initial, const ConversionOptions& opts = {});

}  // namespace chmm
