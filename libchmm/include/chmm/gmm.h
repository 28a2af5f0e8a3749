// Diagonal-covariance Gaussian mixtures: the output densities of the audio and visual chains'
// states, and their maximum-likelihood re-estimation (the paper's Appendix A, Eq. A.12-A.14).
//
// Vocabulary, as in Kaldi's gmm/ and the HTK Book:
//   frame       one observation vector o_t of D values (a row of a frame matrix, as floats).
//   component   k = 0..K-1: one Gaussian N(o; μ_k, Σ_k) with diagonal Σ_k = diag(σ²_k), and its
//               weight w_k (w_k >= 0, Σ_k w_k = 1).
//   gconst      the part of component k's log (w_k N(o; μ_k, Σ_k)) that does not depend on o:
//               log w_k - 0.5 (D log 2π + Σ_d log σ²_kd + Σ_d μ²_kd / σ²_kd), so that
//               log (w_k N(o)) = gconst_k + (μ_k / σ²_k) · o - 0.5 (1 / σ²_k) · o².
//               Kaldi's definition (it includes the μ² / σ² term); kept with μ / σ² and 1 / σ² so a
//               frame costs two dot products a component, and a frame matrix two matrix products.
//   log-likelihood  log p(o) = log Σ_k w_k N(o; μ_k, Σ_k), by log-sum-exp over components.
//   posterior   γ_k(o) = w_k N(o; μ_k, Σ_k) / p(o): the component's share of the frame (the second
//               factor of Eq. A.15). The HMM layer multiplies it by the state's occupation.
//   occupancy   Σ_t γ_t(k): the statistics' count for component k; with the frame weights of
//               Eq. A.15's first factor (state occupation) it is the denominator of Eq. A.12-A.13.
//   statistics  per component, in double: occupancy, Σ γ o (first order), Σ γ o² (second order,
//               element by element). They add across frames, files and threads (AccumDiagGmm::Add).
//   variance floor  a lower bound per dimension on every re-estimated σ²: a fraction of a global
//               variance vector (HTK's HCompV -f), or an absolute floor when there is none.
//
// The model (DiagGmm), its statistics (AccumDiagGmm) and its update (MleDiagGmmUpdate with
// MleDiagGmmOptions) are kept apart, as in Kaldi: the same statistics serve one EM step, a merge of
// per-thread accumulators, or a check of the update two ways.
#pragma once

#include <Eigen/Core>

#include <string>

namespace chmm {

class DiagGmm {
 public:
  DiagGmm() = default;  // empty: NumComponents() == 0; only assignment or SetParameters helps
  // K components of dimension D, weights 1/K, means 0, variances 1.
  DiagGmm(int num_components, int dim);
  // weights: K values; means, variances: K x D, component k in row k. Throws std::invalid_argument
  // unless sizes agree (K, D >= 1), weights are finite, >= 0 and sum to 1 within 1e-6, means are
  // finite and variances finite and > 0. The weights are stored as given (not renormalised).
  DiagGmm(const Eigen::VectorXd& weights, const Eigen::MatrixXd& means,
          const Eigen::MatrixXd& variances);

  // The same checks as the constructor; recomputes the gconsts. On a throw the model is unchanged.
  void SetParameters(const Eigen::VectorXd& weights, const Eigen::MatrixXd& means,
                     const Eigen::MatrixXd& variances);

  int NumComponents() const { return static_cast<int>(weights_.size()); }
  int Dim() const { return static_cast<int>(means_.cols()); }
  const Eigen::VectorXd& weights() const { return weights_; }
  const Eigen::MatrixXd& means() const { return means_; }          // K x D
  const Eigen::MatrixXd& variances() const { return variances_; }  // K x D
  const Eigen::VectorXd& gconsts() const { return gconsts_; }
  const Eigen::MatrixXd& means_invvars() const { return means_invvars_; }  // K x D, μ / σ²
  const Eigen::MatrixXd& inv_vars() const { return inv_vars_; }            // K x D, 1 / σ²

  // Recomputes gconsts, means_invvars and inv_vars from weights, means and variances. Every
  // setter calls it; it is public for symmetry with Kaldi and costs O(K D).
  void ComputeGconsts();

  // log (w_k N(x; μ_k, Σ_k)) for every component k: K values. x: Dim() values.
  void ComponentLogLikelihoods(const float* x, Eigen::VectorXd* loglikes) const;
  // The same for a frame matrix (rows = frames, Dim() columns): frames x K, two matrix products.
  Eigen::MatrixXd ComponentLogLikelihoods(const Eigen::MatrixXf& frames) const;
  // log p(x), by log-sum-exp over the components.
  double LogLikelihood(const float* x) const;
  // Posteriors γ_k(x) into *post (K values, summing to 1); returns log p(x).
  double ComponentPosteriors(const float* x, Eigen::VectorXd* post) const;
  // log p(x_t) of every row of `frames`: one value a frame. Throws std::invalid_argument when the
  // column count is not Dim().
  Eigen::VectorXd LogLikelihoods(const Eigen::MatrixXf& frames) const;

 private:
  Eigen::VectorXd weights_;
  Eigen::MatrixXd means_;
  Eigen::MatrixXd variances_;
  Eigen::VectorXd gconsts_;
  Eigen::MatrixXd means_invvars_;
  Eigen::MatrixXd inv_vars_;
};

// Double-precision statistics for re-estimating a DiagGmm of K components and dimension D.
class AccumDiagGmm {
 public:
  AccumDiagGmm() = default;
  AccumDiagGmm(int num_components, int dim);  // zeroed; throws std::invalid_argument if < 1
  explicit AccumDiagGmm(const DiagGmm& gmm);  // zeroed, sized for gmm

  void Resize(int num_components, int dim);  // and zero
  void SetZero();

  int NumComponents() const { return static_cast<int>(occupancy_.size()); }
  int Dim() const { return static_cast<int>(mean_stats_.cols()); }

  // Adds one frame x (Dim() values) with posteriors post (K values) scaled by weight (the frame's
  // state occupation, 1 for a plain GMM). Throws std::invalid_argument on a size mismatch.
  void AccumulateFromPosteriors(const float* x, const Eigen::VectorXd& post, double weight = 1.0);
  // Computes gmm's posteriors for x and adds them; returns log p(x) under gmm.
  double AccumulateForFrame(const DiagGmm& gmm, const float* x, double weight = 1.0);
  // Every row of `frames` at once, with matrix products (the fast path of an EM pass). weights:
  // nullptr (all 1) or one value a frame. Returns Σ_t log p(x_t), unweighted.
  double AccumulateForFrames(const DiagGmm& gmm, const Eigen::MatrixXf& frames,
                             const Eigen::VectorXd* weights = nullptr);
  // Merges another accumulator of the same size (per-thread or per-file statistics).
  void Add(const AccumDiagGmm& other);

  double TotalOccupancy() const { return occupancy_.sum(); }
  const Eigen::VectorXd& occupancy() const { return occupancy_; }    // K: Σ γ
  const Eigen::MatrixXd& mean_stats() const { return mean_stats_; }  // K x D: Σ γ x
  const Eigen::MatrixXd& var_stats() const { return var_stats_; }    // K x D: Σ γ x²

 private:
  void CheckSizes(const DiagGmm& gmm) const;

  Eigen::VectorXd occupancy_;
  Eigen::MatrixXd mean_stats_;
  Eigen::MatrixXd var_stats_;
};

// The variance of all the statistics pooled into one Gaussian: D values, for the variance floor
// (what HCompV computes from the data). Throws std::invalid_argument when the total occupancy is
// not positive. A dimension that is constant in the data gives 0 (or a rounding error below it),
// which MleDiagGmmUpdate refuses as a floor.
Eigen::VectorXd PooledVariance(const AccumDiagGmm& acc);

struct MleDiagGmmOptions {
  // With a global variance vector v given to MleDiagGmmUpdate, σ²_kd >= fraction * v_d (HTK's
  // HCompV -f, whose usual value is 0.01); without one, σ²_kd >= min_variance.
  double variance_floor_fraction = 0.01;
  double min_variance = 1e-4;
  // A component with less occupancy keeps its mean and variances, unfloored (HTK's MINOCC-like
  // behaviour); its weight is still re-estimated. Reported as components_kept_old.
  double min_occupancy = 3.0;
  // Re-estimated weights are floored here before they are renormalised to sum to 1.
  double min_weight = 1e-5;

  // Returns an empty string when the options are usable, else a one-line reason.
  std::string Validate() const;
};

struct MleDiagGmmUpdateStats {
  int floored_variances = 0;    // (component, dimension) pairs raised to the floor
  int components_kept_old = 0;  // components below min_occupancy: mean and variances unchanged
  int floored_weights = 0;      // weights raised to min_weight
  // The EM auxiliary function Q (Σ over components of occupancy-weighted log w_k N, written with
  // the statistics) after the update minus before it, and the occupancy it is summed over. Without
  // floors or kept-old components it is >= 0, and the data log-likelihood grows by at least it.
  double objective_change = 0.0;
  double occupancy = 0.0;
};

// One M-step (Eq. A.12 means, A.13 diagonal variances, A.14 weights) of gmm from acc, in place.
// variance_floor: nullptr or a D-vector of global variances (PooledVariance(acc), or HCompV's);
// the floor is applied after the update. With no occupancy at all the model is left unchanged
// (every component counted as kept old). Throws std::invalid_argument on bad options, a size
// mismatch, or a floor vector that is not finite and positive.
MleDiagGmmUpdateStats MleDiagGmmUpdate(const MleDiagGmmOptions& opts, const AccumDiagGmm& acc,
                                       DiagGmm* gmm,
                                       const Eigen::VectorXd* variance_floor = nullptr);

// HTK's HHEd MU: while gmm has fewer than target_components components, splits the one with the
// largest weight (the first of equals) into two, each with half its weight and its variances, with
// means μ + 0.2 σ (kept in place) and μ - 0.2 σ (appended as the last component). A target at or
// below the current count leaves the model unchanged, as MU does. Throws std::invalid_argument on
// an empty model or a target above 1 << 20.
void SplitMixtures(DiagGmm* gmm, int target_components);

// Binary form, little-endian, for composition into model files (no checksum: the container has
// one):
//   "DGMM"  u32 K  u32 D  f64 weights[K]  f64 means[K * D]  f64 variances[K * D]
// (means and variances component by component). WriteDiagGmm appends to *out; the model must not
// be empty. ReadDiagGmm reads one from [p, end), advances p past it, and checks the tag, sizes
// (K <= 1 << 20, D <= 1 << 16, K * D <= 1 << 26), the bytes left and every value as the
// constructor does; it throws std::runtime_error("<name>: <reason>") and leaves p unchanged.
void WriteDiagGmm(std::string* out, const DiagGmm& gmm);
DiagGmm ReadDiagGmm(const char*& p, const char* end, const std::string& name);

}  // namespace chmm
