// Diagonal GMMs: evaluation through gconsts (per frame and per frame matrix), double statistics,
// the ML update of Eq. A.12-A.14 with HTK-style floors, HHEd MU splitting and the binary form.

#include <Eigen/Core>

#include "chmm/gmm.h"

#include "chmm/binio.h"
#include "logmath.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace chmm {

namespace {

constexpr double kLog2Pi = 1.8378770664093454836;  // log(2π)
constexpr int kMaxComponents = 1 << 20;
constexpr int kMaxDim = 1 << 16;
constexpr int64_t kMaxElements = int64_t{1} << 26;  // K * D
constexpr char kTag[4] = {'D', 'G', 'M', 'M'};
constexpr Eigen::Index kFrameBlock = 256;  // frames a matrix product (FillBlock)

// The checks shared by the constructor, SetParameters and ReadDiagGmm; "" when usable.
std::string CheckParameters(const Eigen::VectorXd& weights, const Eigen::MatrixXd& means,
                            const Eigen::MatrixXd& variances) {
  std::ostringstream why;
  const Eigen::Index k = weights.size();
  if (k < 1) return "a GMM needs at least one component";
  if (means.cols() < 1) return "a GMM needs dimension >= 1";
  if (means.rows() != k || variances.rows() != k || variances.cols() != means.cols()) {
    why << "sizes disagree: " << k << " weights, means " << means.rows() << " x " << means.cols()
        << ", variances " << variances.rows() << " x " << variances.cols();
    return why.str();
  }
  double sum = 0.0;
  for (Eigen::Index i = 0; i < k; ++i) {
    if (!std::isfinite(weights[i]) || weights[i] < 0.0) {
      why << "weight " << i << " is " << weights[i] << " (must be finite and >= 0)";
      return why.str();
    }
    sum += weights[i];
  }
  if (std::abs(sum - 1.0) > 1e-6) {
    why.precision(17);
    why << "weights sum to " << sum << ", not 1";
    return why.str();
  }
  if (!means.allFinite()) return "a mean is not finite";
  for (Eigen::Index i = 0; i < k; ++i) {
    for (Eigen::Index d = 0; d < variances.cols(); ++d) {
      const double v = variances(i, d);
      if (!std::isfinite(v) || v <= 0.0) {
        why << "variance " << d << " of component " << i << " is " << v
            << " (must be finite and > 0)";
        return why.str();
      }
    }
  }
  return "";
}

using internal::LogSumExp;
using internal::RowLogSumExp;
using internal::ShiftedExp;

void CheckFrames(const DiagGmm& gmm, const Eigen::MatrixXf& frames) {
  if (gmm.NumComponents() == 0) throw std::invalid_argument("DiagGmm: empty model");
  if (frames.cols() != gmm.Dim()) {
    throw std::invalid_argument("DiagGmm: frames have " + std::to_string(frames.cols()) +
                                " columns, the model " + std::to_string(gmm.Dim()));
  }
}

// [μ/σ², -0.5/σ²]: K x 2D, so that log (w_k N(x)) = gconst_k + [x, x²] · row k.
Eigen::MatrixXd LinearParams(const DiagGmm& gmm) {
  Eigen::MatrixXd params(gmm.NumComponents(), 2 * gmm.Dim());
  params << gmm.means_invvars(), -0.5 * gmm.inv_vars();
  return params;
}

// Frames t0 .. t0 + n - 1 as [x, x²] in double: the left operand of one block's product. Blocks of
// kFrameBlock frames stay in cache, where whole-matrix double copies of the frames cost more than
// the products themselves.
void FillBlock(const Eigen::MatrixXf& frames, Eigen::Index t0, Eigen::Index n,
               Eigen::MatrixXd* block) {
  const Eigen::Index dim = frames.cols();
  block->resize(n, 2 * dim);
  block->leftCols(dim) = frames.middleRows(t0, n).cast<double>();
  block->rightCols(dim) = block->leftCols(dim).cwiseAbs2();
}

// Posteriors from component log-likelihoods and their row-wise log-sum-exp, in place; exactly 0
// for a zero-weight component.
void ToPosteriors(const Eigen::VectorXd& loglikes, Eigen::MatrixXd* l) {
  *l = (l->array() == -std::numeric_limits<double>::infinity())
           .select(0.0, (l->colwise() - loglikes).array().exp())
           .matrix();
}

// The EM auxiliary function of gmm for the statistics in acc:
// Σ_k [occ_k gconst_k + Σ_d (μ/σ²)_kd (Σγx)_kd - 0.5 Σ_d (1/σ²)_kd (Σγx²)_kd].
double Auxiliary(const DiagGmm& gmm, const AccumDiagGmm& acc) {
  double q = 0.0;
  for (int k = 0; k < gmm.NumComponents(); ++k) {
    const double occ = acc.occupancy()[k];
    if (occ == 0.0) continue;  // also when w_k = 0: no 0 * -inf
    q += occ * gmm.gconsts()[k] + gmm.means_invvars().row(k).dot(acc.mean_stats().row(k)) -
         0.5 * gmm.inv_vars().row(k).dot(acc.var_stats().row(k));
  }
  return q;
}

using binio::GetF64;
using binio::GetU32;
using binio::PutF64;
using binio::PutU32;

}  // namespace

// ---------------------------------------------------------------------------------------------------
// DiagGmm

DiagGmm::DiagGmm(int num_components, int dim) {
  if (num_components < 1 || dim < 1 || num_components > kMaxComponents || dim > kMaxDim) {
    throw std::invalid_argument("DiagGmm: bad size " + std::to_string(num_components) + " x " +
                                std::to_string(dim));
  }
  SetParameters(Eigen::VectorXd::Constant(num_components, 1.0 / num_components),
                Eigen::MatrixXd::Zero(num_components, dim),
                Eigen::MatrixXd::Ones(num_components, dim));
}

DiagGmm::DiagGmm(const Eigen::VectorXd& weights, const Eigen::MatrixXd& means,
                 const Eigen::MatrixXd& variances) {
  SetParameters(weights, means, variances);
}

void DiagGmm::SetParameters(const Eigen::VectorXd& weights, const Eigen::MatrixXd& means,
                            const Eigen::MatrixXd& variances) {
  const std::string why = CheckParameters(weights, means, variances);
  if (!why.empty()) throw std::invalid_argument("DiagGmm: " + why);
  weights_ = weights;
  means_ = means;
  variances_ = variances;
  ComputeGconsts();
}

void DiagGmm::ComputeGconsts() {
  const Eigen::Index k = weights_.size();
  const Eigen::Index d = means_.cols();
  inv_vars_ = variances_.cwiseInverse();
  means_invvars_ = means_.cwiseProduct(inv_vars_);
  gconsts_.resize(k);
  for (Eigen::Index i = 0; i < k; ++i) {
    const double log_det = variances_.row(i).array().log().sum();
    const double mahal = means_.row(i).dot(means_invvars_.row(i));
    gconsts_[i] =
        std::log(weights_[i]) - 0.5 * (static_cast<double>(d) * kLog2Pi + log_det + mahal);
  }
}

void DiagGmm::ComponentLogLikelihoods(const float* x, Eigen::VectorXd* loglikes) const {
  if (NumComponents() == 0) throw std::invalid_argument("DiagGmm: empty model");
  const Eigen::VectorXd xd = Eigen::Map<const Eigen::VectorXf>(x, Dim()).cast<double>();
  *loglikes = gconsts_ + means_invvars_ * xd - 0.5 * (inv_vars_ * xd.cwiseAbs2());
}

Eigen::MatrixXd DiagGmm::ComponentLogLikelihoods(const Eigen::MatrixXf& frames) const {
  CheckFrames(*this, frames);
  const Eigen::MatrixXd params = LinearParams(*this);
  Eigen::MatrixXd l(frames.rows(), NumComponents());
  Eigen::MatrixXd block;
  for (Eigen::Index t0 = 0; t0 < frames.rows(); t0 += kFrameBlock) {
    const Eigen::Index n = std::min<Eigen::Index>(kFrameBlock, frames.rows() - t0);
    FillBlock(frames, t0, n, &block);
    l.middleRows(t0, n).noalias() = block * params.transpose();
  }
  l.rowwise() += gconsts_.transpose();
  return l;
}

double DiagGmm::LogLikelihood(const float* x) const {
  Eigen::VectorXd l;
  ComponentLogLikelihoods(x, &l);
  return LogSumExp(l);
}

double DiagGmm::ComponentPosteriors(const float* x, Eigen::VectorXd* post) const {
  ComponentLogLikelihoods(x, post);
  const double total = LogSumExp(*post);
  *post = ShiftedExp(post->array(), total).matrix();
  return total;
}

Eigen::VectorXd DiagGmm::LogLikelihoods(const Eigen::MatrixXf& frames) const {
  CheckFrames(*this, frames);
  // Block by block, so the frames x K matrix of ComponentLogLikelihoods is never formed.
  const Eigen::MatrixXd params = LinearParams(*this);
  Eigen::VectorXd out(frames.rows());
  Eigen::MatrixXd block;
  Eigen::MatrixXd l;
  for (Eigen::Index t0 = 0; t0 < frames.rows(); t0 += kFrameBlock) {
    const Eigen::Index n = std::min<Eigen::Index>(kFrameBlock, frames.rows() - t0);
    FillBlock(frames, t0, n, &block);
    l.noalias() = block * params.transpose();
    l.rowwise() += gconsts_.transpose();
    out.segment(t0, n) = RowLogSumExp(l);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------------
// AccumDiagGmm

AccumDiagGmm::AccumDiagGmm(int num_components, int dim) { Resize(num_components, dim); }

AccumDiagGmm::AccumDiagGmm(const DiagGmm& gmm) { Resize(gmm.NumComponents(), gmm.Dim()); }

void AccumDiagGmm::Resize(int num_components, int dim) {
  if (num_components < 1 || dim < 1 || num_components > kMaxComponents || dim > kMaxDim) {
    throw std::invalid_argument("AccumDiagGmm: bad size " + std::to_string(num_components) + " x " +
                                std::to_string(dim));
  }
  occupancy_ = Eigen::VectorXd::Zero(num_components);
  mean_stats_ = Eigen::MatrixXd::Zero(num_components, dim);
  var_stats_ = Eigen::MatrixXd::Zero(num_components, dim);
}

void AccumDiagGmm::SetZero() {
  occupancy_.setZero();
  mean_stats_.setZero();
  var_stats_.setZero();
}

void AccumDiagGmm::CheckSizes(const DiagGmm& gmm) const {
  if (gmm.NumComponents() != NumComponents() || gmm.Dim() != Dim()) {
    throw std::invalid_argument(
        "AccumDiagGmm: sized " + std::to_string(NumComponents()) + " x " + std::to_string(Dim()) +
        ", the model " + std::to_string(gmm.NumComponents()) + " x " + std::to_string(gmm.Dim()));
  }
}

void AccumDiagGmm::AccumulateFromPosteriors(const float* x, const Eigen::VectorXd& post,
                                            double weight) {
  if (post.size() != NumComponents()) {
    throw std::invalid_argument("AccumDiagGmm: " + std::to_string(post.size()) +
                                " posteriors for " + std::to_string(NumComponents()) +
                                " components");
  }
  const Eigen::RowVectorXd xd = Eigen::Map<const Eigen::RowVectorXf>(x, Dim()).cast<double>();
  const Eigen::RowVectorXd x2 = xd.cwiseAbs2();
  for (Eigen::Index k = 0; k < post.size(); ++k) {
    const double g = post[k] * weight;
    if (g == 0.0) continue;
    occupancy_[k] += g;
    mean_stats_.row(k) += g * xd;
    var_stats_.row(k) += g * x2;
  }
}

double AccumDiagGmm::AccumulateForFrame(const DiagGmm& gmm, const float* x, double weight) {
  CheckSizes(gmm);
  Eigen::VectorXd post;
  const double loglike = gmm.ComponentPosteriors(x, &post);
  AccumulateFromPosteriors(x, post, weight);
  return loglike;
}

double AccumDiagGmm::AccumulateForFrames(const DiagGmm& gmm, const Eigen::MatrixXf& frames,
                                         const Eigen::VectorXd* weights) {
  CheckSizes(gmm);
  CheckFrames(gmm, frames);
  if (weights != nullptr && weights->size() != frames.rows()) {
    throw std::invalid_argument("AccumDiagGmm: " + std::to_string(weights->size()) +
                                " frame weights for " + std::to_string(frames.rows()) + " frames");
  }
  const Eigen::MatrixXd params = LinearParams(gmm);
  const Eigen::Index dim = Dim();
  Eigen::VectorXd occupancy = Eigen::VectorXd::Zero(NumComponents());
  Eigen::MatrixXd stats = Eigen::MatrixXd::Zero(NumComponents(), 2 * dim);  // [Σ γ x, Σ γ x²]
  Eigen::MatrixXd block;
  Eigen::MatrixXd post;
  double total = 0.0;
  for (Eigen::Index t0 = 0; t0 < frames.rows(); t0 += kFrameBlock) {
    const Eigen::Index n = std::min<Eigen::Index>(kFrameBlock, frames.rows() - t0);
    FillBlock(frames, t0, n, &block);
    post.noalias() = block * params.transpose();
    post.rowwise() += gmm.gconsts().transpose();
    const Eigen::VectorXd loglikes = RowLogSumExp(post);
    total += loglikes.sum();
    ToPosteriors(loglikes, &post);
    if (weights != nullptr) post = weights->segment(t0, n).asDiagonal() * post;
    occupancy += post.colwise().sum().transpose();
    stats.noalias() += post.transpose() * block;
  }
  occupancy_ += occupancy;
  mean_stats_ += stats.leftCols(dim);
  var_stats_ += stats.rightCols(dim);
  return total;
}

void AccumDiagGmm::Add(const AccumDiagGmm& other) {
  if (other.NumComponents() != NumComponents() || other.Dim() != Dim()) {
    throw std::invalid_argument("AccumDiagGmm::Add: sizes differ");
  }
  occupancy_ += other.occupancy_;
  mean_stats_ += other.mean_stats_;
  var_stats_ += other.var_stats_;
}

Eigen::VectorXd PooledVariance(const AccumDiagGmm& acc) {
  const double n = acc.TotalOccupancy();
  if (!(n > 0.0)) throw std::invalid_argument("PooledVariance: no occupancy");
  const Eigen::VectorXd mean = acc.mean_stats().colwise().sum().transpose() / n;
  const Eigen::VectorXd sq = acc.var_stats().colwise().sum().transpose() / n;
  return sq - mean.cwiseAbs2();
}

// ---------------------------------------------------------------------------------------------------
// Update

std::string MleDiagGmmOptions::Validate() const {
  if (!std::isfinite(variance_floor_fraction) || variance_floor_fraction <= 0.0) {
    return "variance_floor_fraction must be finite and > 0";
  }
  if (!std::isfinite(min_variance) || min_variance <= 0.0) {
    return "min_variance must be finite and > 0";
  }
  if (!std::isfinite(min_occupancy) || min_occupancy < 0.0) {
    return "min_occupancy must be finite and >= 0";
  }
  if (!std::isfinite(min_weight) || min_weight < 0.0 || min_weight >= 1.0) {
    return "min_weight must be in [0, 1)";
  }
  return "";
}

MleDiagGmmUpdateStats MleDiagGmmUpdate(const MleDiagGmmOptions& opts, const AccumDiagGmm& acc,
                                       DiagGmm* gmm, const Eigen::VectorXd* variance_floor) {
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("MleDiagGmmOptions: " + why);
  const int num_k = gmm->NumComponents();
  const int dim = gmm->Dim();
  if (num_k == 0 || acc.NumComponents() != num_k || acc.Dim() != dim) {
    throw std::invalid_argument("MleDiagGmmUpdate: statistics and model sizes differ");
  }
  if (opts.min_weight * num_k > 1.0) {
    throw std::invalid_argument("MleDiagGmmUpdate: min_weight * components exceeds 1");
  }
  Eigen::VectorXd floor = Eigen::VectorXd::Constant(dim, opts.min_variance);
  if (variance_floor != nullptr) {
    if (variance_floor->size() != dim) {
      throw std::invalid_argument("MleDiagGmmUpdate: variance floor has " +
                                  std::to_string(variance_floor->size()) + " values, not " +
                                  std::to_string(dim));
    }
    for (int d = 0; d < dim; ++d) {
      const double v = (*variance_floor)[d];
      if (!std::isfinite(v) || v <= 0.0) {
        throw std::invalid_argument("MleDiagGmmUpdate: global variance " + std::to_string(d) +
                                    " is not finite and > 0");
      }
    }
    floor = opts.variance_floor_fraction * *variance_floor;
  }

  MleDiagGmmUpdateStats stats;
  const double total = acc.TotalOccupancy();
  stats.occupancy = total;
  if (!(total > 0.0) || !std::isfinite(total)) {
    stats.components_kept_old = num_k;
    return stats;
  }
  const double q_before = Auxiliary(*gmm, acc);

  Eigen::VectorXd weights(num_k);
  Eigen::MatrixXd means = gmm->means();
  Eigen::MatrixXd vars = gmm->variances();
  for (int k = 0; k < num_k; ++k) {
    const double occ = acc.occupancy()[k];
    // Eq. A.14 (the denominator is the total occupancy of the state: the sum over k').
    double w = occ / total;
    if (!(w >= opts.min_weight)) {  // also NaN
      w = opts.min_weight;
      ++stats.floored_weights;
    }
    weights[k] = w;
    if (!(occ >= opts.min_occupancy) || !(occ > 0.0)) {
      ++stats.components_kept_old;
      continue;
    }
    // Eq. A.12, then Eq. A.13's diagonal as E[x²] - μ².
    const Eigen::RowVectorXd mean = acc.mean_stats().row(k) / occ;
    const Eigen::RowVectorXd var = acc.var_stats().row(k) / occ - mean.cwiseAbs2();
    means.row(k) = mean;
    for (int d = 0; d < dim; ++d) {
      double v = var[d];
      if (!(v >= floor[d])) {  // also NaN
        v = floor[d];
        ++stats.floored_variances;
      }
      vars(k, d) = v;
    }
  }
  weights /= weights.sum();
  gmm->SetParameters(weights, means, vars);
  stats.objective_change = Auxiliary(*gmm, acc) - q_before;
  return stats;
}

// ---------------------------------------------------------------------------------------------------
// Splitting

void SplitMixtures(DiagGmm* gmm, int target_components) {
  int k = gmm->NumComponents();
  if (k == 0) throw std::invalid_argument("SplitMixtures: empty model");
  if (target_components > kMaxComponents) {
    throw std::invalid_argument("SplitMixtures: target " + std::to_string(target_components) +
                                " components is above the limit");
  }
  if (target_components <= k) return;
  const int dim = gmm->Dim();
  Eigen::VectorXd weights = gmm->weights();
  Eigen::MatrixXd means = gmm->means();
  Eigen::MatrixXd vars = gmm->variances();
  weights.conservativeResize(target_components);
  means.conservativeResize(target_components, dim);
  vars.conservativeResize(target_components, dim);
  for (; k < target_components; ++k) {
    Eigen::Index heaviest = 0;
    weights.head(k).maxCoeff(&heaviest);  // the first of equals
    weights[heaviest] *= 0.5;
    weights[k] = weights[heaviest];
    const Eigen::RowVectorXd offset = 0.2 * vars.row(heaviest).cwiseSqrt();
    means.row(k) = means.row(heaviest) - offset;
    means.row(heaviest) += offset;
    vars.row(k) = vars.row(heaviest);
  }
  gmm->SetParameters(weights, means, vars);
}

// ---------------------------------------------------------------------------------------------------
// Binary form

void WriteDiagGmm(std::string* out, const DiagGmm& gmm) {
  const int num_k = gmm.NumComponents();
  const int dim = gmm.Dim();
  if (num_k == 0) throw std::invalid_argument("WriteDiagGmm: empty model");
  out->reserve(out->size() + 12 + 8 * static_cast<size_t>(num_k) * (1 + 2 * dim));
  out->append(kTag, 4);
  PutU32(out, static_cast<uint32_t>(num_k));
  PutU32(out, static_cast<uint32_t>(dim));
  for (int k = 0; k < num_k; ++k) PutF64(out, gmm.weights()[k]);
  for (int k = 0; k < num_k; ++k) {
    for (int d = 0; d < dim; ++d) PutF64(out, gmm.means()(k, d));
  }
  for (int k = 0; k < num_k; ++k) {
    for (int d = 0; d < dim; ++d) PutF64(out, gmm.variances()(k, d));
  }
}

DiagGmm ReadDiagGmm(const char*& p, const char* end, const std::string& name) {
  const auto fail = [&name](const std::string& why) {
    return std::runtime_error(name + ": " + why);
  };
  if (p == nullptr || end < p) throw fail("no GMM bytes");
  const size_t left = static_cast<size_t>(end - p);
  if (left < 12) {
    throw fail("truncated GMM: 12 header bytes needed, " + std::to_string(left) + " left");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(p);
  if (std::memcmp(p, kTag, 4) != 0) throw fail("not a GMM (no DGMM tag)");
  const uint32_t num_k = GetU32(u + 4);
  const uint32_t dim = GetU32(u + 8);
  if (num_k < 1 || num_k > static_cast<uint32_t>(kMaxComponents)) {
    throw fail("GMM component count " + std::to_string(num_k) + " out of range");
  }
  if (dim < 1 || dim > static_cast<uint32_t>(kMaxDim)) {
    throw fail("GMM dimension " + std::to_string(dim) + " out of range");
  }
  const uint64_t elements = uint64_t{num_k} * dim;
  if (elements > static_cast<uint64_t>(kMaxElements)) {
    throw fail("GMM of " + std::to_string(num_k) + " x " + std::to_string(dim) + " too large");
  }
  const uint64_t need = 12 + 8 * (uint64_t{num_k} + 2 * elements);
  if (left < need) {
    throw fail("truncated GMM: " + std::to_string(need) + " bytes needed, " + std::to_string(left) +
               " left");
  }
  const unsigned char* q = u + 12;
  Eigen::VectorXd weights(num_k);
  Eigen::MatrixXd means(num_k, dim);
  Eigen::MatrixXd vars(num_k, dim);
  for (uint32_t k = 0; k < num_k; ++k, q += 8) weights[k] = GetF64(q);
  for (uint32_t k = 0; k < num_k; ++k) {
    for (uint32_t d = 0; d < dim; ++d, q += 8) means(k, d) = GetF64(q);
  }
  for (uint32_t k = 0; k < num_k; ++k) {
    for (uint32_t d = 0; d < dim; ++d, q += 8) vars(k, d) = GetF64(q);
  }
  const std::string why = CheckParameters(weights, means, vars);
  if (!why.empty()) throw fail("bad GMM: " + why);
  DiagGmm gmm(weights, means, vars);
  p += need;
  return gmm;
}

}  // namespace chmm
