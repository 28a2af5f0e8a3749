// Log-sum-exp over vectors and matrix rows, for the GMM and lattice code. Internal to libchmm.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <limits>

namespace chmm::internal {

// exp(l - shift) element by element, exactly 0 where l is -inf (a zero weight): Eigen's vectorised
// exp clamps its argument and would give a subnormal there.
template <typename Derived>
inline auto ShiftedExp(const Eigen::ArrayBase<Derived>& l, double shift) {
  return (l == -std::numeric_limits<double>::infinity()).select(0.0, (l - shift).exp());
}

// log Σ_k exp(l_k) of a vector; -inf (or NaN) when its largest value is.
inline double LogSumExp(const Eigen::VectorXd& l) {
  const double m = l.maxCoeff();
  if (!std::isfinite(m)) return m;
  return m + std::log(ShiftedExp(l.array(), m).sum());
}
// The same for every row of a frames x K matrix, on whole columns (a row-by-row loop over the
// column-major matrix costs more than the matrix products). A row whose maximum is -inf gives -inf.
inline Eigen::VectorXd RowLogSumExp(const Eigen::MatrixXd& l) {
  const Eigen::VectorXd m = l.rowwise().maxCoeff();
  const Eigen::ArrayXd sums = (l.array() == -std::numeric_limits<double>::infinity())
                                  .select(0.0, (l.colwise() - m).array().exp())
                                  .rowwise()
                                  .sum();
  return m + sums.log().matrix();
}

}  // namespace chmm::internal
