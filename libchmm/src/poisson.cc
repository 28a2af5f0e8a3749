// Seamless cloning by the capacitance-matrix method around a DST-I box solver; the formulation and
// the conventions are in poisson.h.
//
// The box: the mask's bounding box with a one-pixel ring (where the boundary lies), zero Dirichlet
// values around it, padded along the DST's axis to a fast FFT length. Its pixel (0, 0) is src
// pixel (BoxX() - 1, BoxY() - 1); it may reach beyond src and dst, since only Omega and its
// boundary are ever read. The solver works in box coordinates (a, b): a along the lines the DST
// runs on, b across them (the tridiagonal solves). a is x or y, whichever the cost model in Build
// ranks cheaper: for the benchmark's 61 x 46 ellipse, DSTs down its 61 columns (length 48, FFTs of
// 50 points) beat DSTs along its 46 rows (length 63, FFTs of 64), 54 against 60 us a frame.
//
// Arithmetic is double, but for the m x m product of the charges (float, see Solve). All in float
// (tried: the same code with float for double) the tests' 64 x 48 ellipse is off the sparse solve
// by up to 3.4e-4 grey levels, a third of the tests' 1e-3, growing with the box: the box solve
// amplifies the lowest frequency by 1 / lambda_min (about 180 here) and the potential comes back
// to the seam's range by cancellation. Double costs little where it is kept: kissfft is scalar
// code, as fast in double as in float.
#include "chmm/poisson.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <unsupported/Eigen/FFT>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace chmm {

namespace {

constexpr double kPi = 3.14159265358979323846;

[[noreturn]] void Fail(const std::string& what) { throw std::invalid_argument("poisson: " + what); }

// Relative cost of one complex FFT of length n with Eigen's kissfft, per point: the radices as its
// factorize() takes them (4s, then 2s, then 3, 5, 7, ...), each stage weighted by its measured
// nanoseconds a point on x86-64 (radix 2: 1.5, 3: 1.8, 4: 2.5, 5: 2.1, others ~2.5 p: the generic
// butterfly is quadratic). Only ranks candidates: a 64-point FFT 7.5, 50-point 5.7, 67-point 168.
double KissCostPerPoint(int n) {
  double cost = 0.0;
  int p = 4;
  while (n > 1) {
    while (n % p != 0) {
      p = p == 4 ? 2 : p == 2 ? 3 : p + 2;
      if (p * p > n) p = n;
    }
    n /= p;
    cost += p == 2 ? 1.5 : p == 3 ? 1.8 : p == 4 ? 2.5 : p == 5 ? 2.1 : 2.5 * p;
  }
  return cost;
}

}  // namespace

Plane::Plane(int w, int h, float fill) : width(w), height(h) {
  if (w < 0 || h < 0) {
    Fail("plane size " + std::to_string(w) + " x " + std::to_string(h) + " is negative");
  }
  data.assign(static_cast<size_t>(w) * static_cast<size_t>(h), fill);
}

std::string PoissonOptions::Validate() const {
  std::ostringstream err;
  if (max_pad < 0 || max_pad > 1024) {
    err << "max_pad " << max_pad << " is outside 0..1024";
  } else if (max_boundary < 1) {
    err << "max_boundary " << max_boundary << " must be positive";
  }
  return err.str();
}

// ---------------------------------------------------------------------------------------------------
// PoissonSolver

struct PoissonSolver::Impl {
  int mask_w = 0;
  int mask_h = 0;
  int bx = 0, by = 0, bw = 0, bh = 0;  // the mask's bounding box, src coordinates
  int ox = 0, oy = 0;                  // box pixel (0, 0) in src coordinates
  bool transposed = false;             // a is src's y
  int na = 0, nb = 0;                  // box size along a (the DST's length) and b
  int n = 0;                           // na + 1: the DST-I's half period, the FFT's length
  int ld = 0;                          // na rounded up to even: lines start 16-byte aligned
  int inside = 0;
  // The boundary pixels: box coordinates, and src coordinates (possibly outside src by one).
  std::vector<int> bnd_a, bnd_b, bnd_sx, bnd_sy;
  std::vector<int> bnd_line;  // nb + 1: line b's boundary pixels are bnd_line[b] .. bnd_line[b + 1]
  struct Run {
    int b, a0, len;  // Omega's pixels a0 <= a < a0 + len of box line b
    int sx, sy;      // src coordinates of its first pixel
  };
  std::vector<Run> runs;
  std::vector<int> lines;  // the box lines b holding Omega pixels, ascending

  bool use_inverse = true;
  Eigen::MatrixXf cinv;                 // C^-1 (m x m), when use_inverse; float, see Solve
  Eigen::LLT<Eigen::MatrixXd> cfactor;  // C's Cholesky factor, otherwise
  std::vector<double> phi;    // na x na (rows ld apart): (2 / n) sin(pi (a + 1)(k + 1) / n), row a
  std::vector<double> pivot;  // nb x na (rows ld apart): inverse pivots of (lambda_k + T_b)'s LU
  std::vector<double> sinj;   // sin(pi j / n), j < n
  Eigen::FFT<double> fft;     // keeps its plan for n between frames

  // Per-frame buffers, kept between frames.
  Eigen::MatrixXf mismatch;  // m x channels: dst - src on the boundary
  Eigen::MatrixXf charge_f;  // m x channels: C^-1 mismatch, from cinv
  Eigen::MatrixXd charge;    // the same in double, for the box solve
  std::vector<double> pot;   // channels x nb x na (lines ld apart): the spectrum, then u
  std::vector<std::complex<double>> z, zf;
  std::vector<double> zero_line, spare_line;  // the partner of an odd line out

  void Build(const uint8_t* mask, int stride, const PoissonOptions& opts);
  void BuildCapacitance();
  // From `mismatch`, leaves u = f - src in pot on Omega's lines.
  void Solve(int channels);
  // Two inverse DSTs at once, in place: line[a] <- sum_k line[k] sin(pi (a + 1)(k + 1) / n).
  void InverseDstPair(double* la, double* lb);
  const double* U(int c, const Run& r) const {
    return pot.data() + (static_cast<size_t>(c) * nb + r.b) * ld + r.a0;
  }
  bool Fits(int dst_w, int dst_h, int x0, int y0) const {
    if (inside == 0) return true;
    const int64_t left = int64_t{x0} + bx, top = int64_t{y0} + by;
    return left >= 1 && top >= 1 && left + bw <= int64_t{dst_w} - 1 &&
           top + bh <= int64_t{dst_h} - 1;
  }
  void CheckFits(int dst_w, int dst_h, int x0, int y0) const {
    if (!Fits(dst_w, dst_h, x0, y0)) {
      std::ostringstream err;
      err << "the mask's bounding box " << bw << " x " << bh << " at src (" << bx << ", " << by
          << "), placed at (" << x0 << ", " << y0 << "), is not strictly inside the " << dst_w
          << " x " << dst_h << " dst";
      Fail(err.str());
    }
  }
};

void PoissonSolver::Impl::Build(const uint8_t* mask, int stride, const PoissonOptions& opts) {
  int x_lo = mask_w, x_hi = -1, y_lo = mask_h, y_hi = -1;
  for (int y = 0; y < mask_h; ++y) {
    const uint8_t* row = mask + static_cast<size_t>(y) * stride;
    for (int x = 0; x < mask_w; ++x) {
      if (row[x] == 0) continue;
      ++inside;
      x_lo = std::min(x_lo, x);
      x_hi = std::max(x_hi, x);
      y_lo = std::min(y_lo, y);
      y_hi = std::max(y_hi, y);
    }
  }
  if (inside == 0) return;
  bx = x_lo;
  by = y_lo;
  bw = x_hi - x_lo + 1;
  bh = y_hi - y_lo + 1;
  ox = bx - 1;
  oy = by - 1;
  // Omega in the unpadded box, x-major, and its lines of each kind.
  const int wx = bw + 2, hy = bh + 2;
  std::vector<uint8_t> box(static_cast<size_t>(wx) * hy, 0);
  for (int y = 1; y <= bh; ++y) {
    const uint8_t* row = mask + static_cast<size_t>(oy + y) * stride + ox;
    for (int x = 1; x <= bw; ++x) box[static_cast<size_t>(y) * wx + x] = row[x] != 0;
  }
  auto in_xy = [&](int x, int y) {
    return x >= 0 && y >= 0 && x < wx && y < hy && box[static_cast<size_t>(y) * wx + x] != 0;
  };
  int rows_used = 0, cols_used = 0;
  for (int y = 1; y <= bh; ++y) {
    bool any = false;
    for (int x = 1; x <= bw; ++x) any = any || in_xy(x, y);
    rows_used += any;
  }
  for (int x = 1; x <= bw; ++x) {
    bool any = false;
    for (int y = 1; y <= bh; ++y) any = any || in_xy(x, y);
    cols_used += any;
  }
  int boundary = 0;
  for (int y = 0; y < hy; ++y) {
    for (int x = 0; x < wx; ++x) {
      boundary += !in_xy(x, y) &&
                  (in_xy(x - 1, y) || in_xy(x + 1, y) || in_xy(x, y - 1) || in_xy(x, y + 1));
    }
  }
  if (boundary > opts.max_boundary) {
    Fail("the mask has " + std::to_string(boundary) + " boundary pixels, over max_boundary " +
         std::to_string(opts.max_boundary));
  }

  // The DST's axis and length: per channel, pairs of Omega's lines through an FFT of n points plus
  // the sinft's O(n) work, and the forward sums and tridiagonal solves over the box; weights in
  // nanoseconds as measured (KissCostPerPoint). Ties go to x.
  double best = std::numeric_limits<double>::infinity();
  for (const bool t : {false, true}) {
    const int used = t ? cols_used : rows_used;
    const int ext_a = (t ? bh : bw) + 2, ext_b = (t ? bw : bh) + 2;
    for (int len = ext_a; len <= ext_a + opts.max_pad; ++len) {
      const int fft_n = len + 1;
      const double cost = 0.5 * used * fft_n * (KissCostPerPoint(fft_n) + 2.3) + 1.5 * len * ext_b +
                          0.4 * boundary * len;
      if (cost < best) {
        best = cost;
        transposed = t;
        na = len;
        nb = ext_b;
      }
    }
  }
  n = na + 1;
  ld = (na + 1) / 2 * 2;

  // Omega in box coordinates (a, b), padded; its boundary and runs in line order.
  auto in_ab = [&](int a, int b) { return transposed ? in_xy(b, a) : in_xy(a, b); };
  auto src_x = [&](int a, int b) { return ox + (transposed ? b : a); };
  auto src_y = [&](int a, int b) { return oy + (transposed ? a : b); };
  for (int b = 0; b < nb; ++b) {
    bnd_line.push_back(static_cast<int>(bnd_a.size()));
    for (int a = 0; a < na; ++a) {
      if (in_ab(a, b)) continue;
      if (in_ab(a - 1, b) || in_ab(a + 1, b) || in_ab(a, b - 1) || in_ab(a, b + 1)) {
        bnd_a.push_back(a);
        bnd_b.push_back(b);
        bnd_sx.push_back(src_x(a, b));
        bnd_sy.push_back(src_y(a, b));
      }
    }
  }
  bnd_line.push_back(static_cast<int>(bnd_a.size()));
  for (int b = 1; b < nb - 1; ++b) {
    bool any = false;
    for (int a = 1; a < na;) {
      if (!in_ab(a, b)) {
        ++a;
        continue;
      }
      const int a0 = a;
      while (in_ab(a, b)) ++a;
      runs.push_back({b, a0, a - a0, src_x(a0, b), src_y(a0, b)});
      any = true;
    }
    if (any) lines.push_back(b);
  }

  // The box solver's tables: the sine basis along a (scaled by 2 / n so that the inverse DST needs
  // no scaling), the tridiagonal factors along b per frequency, the sinft twiddles.
  std::vector<double> la(na);
  for (int k = 0; k < na; ++k) {
    const double s = std::sin(kPi * (k + 1) / (2.0 * n));
    la[k] = 4.0 * s * s;
  }
  phi.assign(static_cast<size_t>(na) * ld, 0.0);
  std::vector<double> sin_n(2 * n);  // sin(pi j / n): (a + 1)(k + 1) mod 2n indexes it exactly
  for (int j = 0; j < 2 * n; ++j) sin_n[j] = std::sin(kPi * j / n);
  for (int a = 0; a < na; ++a) {
    for (int k = 0; k < na; ++k) {
      phi[static_cast<size_t>(a) * ld + k] = 2.0 / n * sin_n[int64_t{a + 1} * (k + 1) % (2 * n)];
    }
  }
  pivot.assign(static_cast<size_t>(nb) * ld, 0.0);
  for (int k = 0; k < na; ++k) {
    const double diag = 2.0 + la[k];
    double m = 1.0 / diag;
    pivot[k] = m;
    for (int b = 1; b < nb; ++b) {
      m = 1.0 / (diag - m);
      pivot[static_cast<size_t>(b) * ld + k] = m;
    }
  }
  sinj.resize(n);
  for (int j = 0; j < n; ++j) sinj[j] = std::sin(kPi * j / n);
  z.resize(n);
  zf.resize(n);
  zero_line.assign(ld, 0.0);
  spare_line.assign(ld, 0.0);

  use_inverse = opts.invert_capacitance;
  BuildCapacitance();
}

// C(i, j) = L^-1(p_i, p_j). In the DST-I basis L^-1(p, q) = sum_kl phi_k(pa) phi_k(qa) phi_l(pb)
// phi_l(qb) / lambda_kl; the products of sines turn into cosines of pa -/+ qa and pb -/+ qb, so
//   L^-1(p, q) = h(|pa - qa|, |pb - qb|) - h(pa + qa, |pb - qb|) - h(|pa - qa|, pb + qb)
//                + h(pa + qa, pb + qb)            (1-based coordinates)
// with h(s, t) = sum_kl cos(pi k s / n) cos(pi l t / n_b) / (lambda_kl n n_b), n = na + 1,
// n_b = nb + 1: one table from two matrix products, then four look-ups an entry. h(2n - s, t) =
// h(s, t), so s only needs 0..n (and t 0..n_b). A route independent of the per-frame solver, which
// the tests check against a sparse direct solve.
void PoissonSolver::Impl::BuildCapacitance() {
  const int n_b = nb + 1;
  std::vector<double> cos_a(2 * n), cos_b(2 * n_b);
  for (int j = 0; j < 2 * n; ++j) cos_a[j] = std::cos(kPi * j / n);
  for (int j = 0; j < 2 * n_b; ++j) cos_b[j] = std::cos(kPi * j / n_b);
  Eigen::MatrixXd linv(na, nb), cosb(nb, n_b + 1), cosa(n + 1, na);
  for (int l = 0; l < nb; ++l) {
    const double sb = std::sin(kPi * (l + 1) / (2.0 * n_b));
    for (int k = 0; k < na; ++k) {
      const double sa = std::sin(kPi * (k + 1) / (2.0 * n));
      linv(k, l) = 1.0 / (4.0 * sa * sa + 4.0 * sb * sb);
    }
    for (int t = 0; t <= n_b; ++t) cosb(l, t) = cos_b[int64_t{l + 1} * t % (2 * n_b)];
  }
  for (int s = 0; s <= n; ++s) {
    for (int k = 0; k < na; ++k) cosa(s, k) = cos_a[int64_t{k + 1} * s % (2 * n)];
  }
  const Eigen::MatrixXd h = cosa * (linv * cosb) / (static_cast<double>(n) * n_b);
  auto fold_a = [&](int s) { return s <= n ? s : 2 * n - s; };
  auto fold_b = [&](int t) { return t <= n_b ? t : 2 * n_b - t; };

  const int m = static_cast<int>(bnd_a.size());
  Eigen::MatrixXd c(m, m);
  for (int j = 0; j < m; ++j) {
    const int qa = bnd_a[j] + 1, qb = bnd_b[j] + 1;
    for (int i = j; i < m; ++i) {
      const int pa = bnd_a[i] + 1, pb = bnd_b[i] + 1;
      const int da = std::abs(pa - qa), sa = fold_a(pa + qa);
      const int db = std::abs(pb - qb), sb = fold_b(pb + qb);
      c(i, j) = h(da, db) - h(sa, db) - h(da, sb) + h(sa, sb);
    }
  }
  cfactor.compute(c);  // reads the lower triangle only
  if (cfactor.info() != Eigen::Success) {
    throw std::runtime_error("poisson: the capacitance matrix is not positive definite");
  }
  if (use_inverse) {
    cinv = cfactor.solve(Eigen::MatrixXd::Identity(m, m)).cast<float>();
    cfactor = Eigen::LLT<Eigen::MatrixXd>();
  }
}

void PoissonSolver::Impl::InverseDstPair(double* la, double* lb) {
  // Numerical Recipes' sinft, two real sequences in one complex FFT of length n:
  //   y_j = sin(pi j / n)(f_j + f_{n-j}) + (f_j - f_{n-j}) / 2,  Y = FFT(y)  (e^{-2 pi i jk / n}),
  //   F_2k = -Im Y_k,  F_1 = Re Y_0 / 2,  F_2k+1 = F_2k-1 + Re Y_k,
  // with f_j = line[j - 1] and F_j = line[j - 1] afterwards. y_{n-j} = S - D where y_j = S + D.
  z[0] = 0.0;
  for (int j = 1; 2 * j <= n; ++j) {
    const double a1 = la[j - 1], a2 = la[n - j - 1], b1 = lb[j - 1], b2 = lb[n - j - 1];
    const double sa = sinj[j] * (a1 + a2), da = 0.5 * (a1 - a2);
    const double sb = sinj[j] * (b1 + b2), db = 0.5 * (b1 - b2);
    z[j] = std::complex<double>(sa + da, sb + db);
    z[n - j] = std::complex<double>(sa - da, sb - db);
  }
  fft.fwd(zf.data(), z.data(), n);
  // Y^a_k = (Z_k + conj Z_{n-k}) / 2, Y^b_k = (Z_k - conj Z_{n-k}) / 2i.
  double acc_a = 0.5 * zf[0].real(), acc_b = 0.5 * zf[0].imag();  // F_1 = Re Y_0 / 2
  la[0] = acc_a;
  lb[0] = acc_b;
  for (int k = 1; 2 * k <= n - 1; ++k) {
    const std::complex<double> zk = zf[k], zc = zf[n - k];
    la[2 * k - 1] = -0.5 * (zk.imag() - zc.imag());  // -Im Y^a_k
    lb[2 * k - 1] = 0.5 * (zk.real() - zc.real());   // -Im Y^b_k
    if (2 * k + 1 <= n - 1) {
      acc_a += 0.5 * (zk.real() + zc.real());  // Re Y^a_k
      acc_b += 0.5 * (zk.imag() + zc.imag());  // Re Y^b_k
      la[2 * k] = acc_a;
      lb[2 * k] = acc_b;
    }
  }
}

void PoissonSolver::Impl::Solve(int channels) {
  using Line = Eigen::Map<Eigen::ArrayXd, Eigen::Aligned16>;
  using ConstLine = Eigen::Map<const Eigen::ArrayXd, Eigen::Aligned16>;
  const int m = static_cast<int>(bnd_a.size());
  // The charges from C^-1 in float: the mismatch of 8-bit images is a small integer, exact in
  // float, and a float product takes half the time of a double one (4 SSE lanes, not 2): 5 of a
  // frame's 55 us on the benchmark. Its rounding shows in the solution as at most 3.5e-5 grey
  // levels on the tests' masks and 9e-5 on a 400 x 300 ellipse (1000 boundary pixels), against
  // 1.5e-5 from the float output's own rounding with a double product.
  if (use_inverse) {
    charge_f.resize(m, channels);
    for (int c = 0; c < channels; ++c) charge_f.col(c).noalias() = cinv * mismatch.col(c);
    charge = charge_f.cast<double>();
  } else {
    charge = mismatch.cast<double>();
    cfactor.solveInPlace(charge);
  }
  const size_t plane = static_cast<size_t>(nb) * ld;
  pot.resize(plane * channels);
  for (int c = 0; c < channels; ++c) {
    double* spec = pot.data() + plane * c;
    // Line by line: the forward DST along a of the line's charges (sparse: direct sums) and, in the
    // same pass, the forward sweep of the tridiagonal solves along b, one per frequency, all
    // frequencies at once; then the backward sweep.
    for (int b = 0; b < nb; ++b) {
      const size_t at = static_cast<size_t>(b) * ld;
      Line cur(spec + at, na);
      const ConstLine piv(pivot.data() + at, na);
      // The line before; for b = 0, a line of zeros.
      const ConstLine prev(b == 0 ? zero_line.data() : spec + at - ld, na);
      auto basis = [&](int j) {
        return ConstLine(phi.data() + static_cast<size_t>(bnd_a[j]) * ld, na);
      };
      const int i = bnd_line[b], count = bnd_line[b + 1] - i;
      // One pass for the usual zero to two charges a line (a convex mask's), more otherwise.
      if (count == 0) {
        cur = prev * piv;
      } else if (count == 1) {
        cur = (charge(i, c) * basis(i) + prev) * piv;
      } else {
        cur = charge(i, c) * basis(i) + charge(i + 1, c) * basis(i + 1);
        for (int j = i + 2; j < i + count; ++j) cur += charge(j, c) * basis(j);
        cur = (cur + prev) * piv;
      }
    }
    for (int b = nb - 2; b >= 0; --b) {
      const size_t at = static_cast<size_t>(b) * ld;
      Line(spec + at, na) += ConstLine(pivot.data() + at, na) * ConstLine(spec + at + ld, na);
    }
  }
  // Inverse DST along a on Omega's lines, two lines per FFT across channels.
  const int nlines = static_cast<int>(lines.size());
  const int jobs = channels * nlines;
  auto line = [&](int job) {
    return pot.data() + plane * (job / nlines) + static_cast<size_t>(lines[job % nlines]) * ld;
  };
  for (int job = 0; job < jobs; job += 2) {
    if (job + 1 < jobs) {
      InverseDstPair(line(job), line(job + 1));
    } else {
      std::copy(zero_line.begin(), zero_line.end(), spare_line.begin());
      InverseDstPair(line(job), spare_line.data());
    }
  }
}

PoissonSolver::PoissonSolver(const uint8_t* mask, int width, int height, int mask_stride,
                             const PoissonOptions& opts)
    : impl_(new Impl) {
  const std::string err = opts.Validate();
  if (!err.empty()) Fail("options: " + err);
  if (mask == nullptr) Fail("null mask");
  if (width < 1 || height < 1) {
    Fail("mask size " + std::to_string(width) + " x " + std::to_string(height));
  }
  if (mask_stride < width) {
    Fail("mask stride " + std::to_string(mask_stride) + " below its width " +
         std::to_string(width));
  }
  impl_->mask_w = width;
  impl_->mask_h = height;
  impl_->Build(mask, mask_stride, opts);
}

PoissonSolver::~PoissonSolver() = default;
PoissonSolver::PoissonSolver(PoissonSolver&&) noexcept = default;
PoissonSolver& PoissonSolver::operator=(PoissonSolver&&) noexcept = default;

int PoissonSolver::width() const { return impl_->mask_w; }
int PoissonSolver::height() const { return impl_->mask_h; }
int PoissonSolver::InsideCount() const { return impl_->inside; }
int PoissonSolver::BoundaryCount() const { return static_cast<int>(impl_->bnd_a.size()); }
int PoissonSolver::BoxX() const { return impl_->bx; }
int PoissonSolver::BoxY() const { return impl_->by; }
int PoissonSolver::BoxWidth() const { return impl_->bw; }
int PoissonSolver::BoxHeight() const { return impl_->bh; }
bool PoissonSolver::Fits(int dst_w, int dst_h, int x0, int y0) const {
  return impl_->Fits(dst_w, dst_h, x0, y0);
}

std::vector<Plane> PoissonSolver::Clone(const std::vector<Plane>& dst,
                                        const std::vector<Plane>& src, int x0, int y0) {
  Impl& m = *impl_;
  if (dst.empty() || dst.size() != src.size()) {
    Fail(std::to_string(dst.size()) + " dst planes and " + std::to_string(src.size()) +
         " src planes (need as many, at least one)");
  }
  const int dst_w = dst[0].width, dst_h = dst[0].height;
  for (size_t c = 0; c < dst.size(); ++c) {
    const Plane& d = dst[c];
    const Plane& s = src[c];
    if (dst_w < 0 || dst_h < 0 || d.width != dst_w || d.height != dst_h ||
        d.data.size() != static_cast<size_t>(dst_w) * static_cast<size_t>(dst_h)) {
      Fail("dst plane " + std::to_string(c) + " is not " + std::to_string(dst_w) + " x " +
           std::to_string(dst_h) + " with as many values");
    }
    if (s.width != m.mask_w || s.height != m.mask_h ||
        s.data.size() != static_cast<size_t>(m.mask_w) * static_cast<size_t>(m.mask_h)) {
      Fail("src plane " + std::to_string(c) + " is " + std::to_string(s.width) + " x " +
           std::to_string(s.height) + ", the mask " + std::to_string(m.mask_w) + " x " +
           std::to_string(m.mask_h));
    }
  }
  m.CheckFits(dst_w, dst_h, x0, y0);
  std::vector<Plane> out = dst;
  if (m.inside == 0) return out;
  const int channels = static_cast<int>(dst.size());
  const int nbnd = static_cast<int>(m.bnd_a.size());
  m.mismatch.resize(nbnd, channels);
  for (int i = 0; i < nbnd; ++i) {
    // Outside src, src and dst are both read at src's edge pixel (poisson.h, guidance).
    const int cx = std::clamp(m.bnd_sx[i], 0, m.mask_w - 1);
    const int cy = std::clamp(m.bnd_sy[i], 0, m.mask_h - 1);
    for (int c = 0; c < channels; ++c) {
      m.mismatch(i, c) = dst[c].at(x0 + cx, y0 + cy) - src[c].at(cx, cy);
    }
  }
  m.Solve(channels);
  const int dx = m.transposed ? 0 : 1, dy = m.transposed ? 1 : 0;
  for (int c = 0; c < channels; ++c) {
    for (const Impl::Run& r : m.runs) {
      const double* u = m.U(c, r);
      for (int t = 0; t < r.len; ++t) {
        const int sx = r.sx + t * dx, sy = r.sy + t * dy;
        out[c].at(x0 + sx, y0 + sy) = static_cast<float>(src[c].at(sx, sy) + u[t]);
      }
    }
  }
  return out;
}

Plane PoissonSolver::Clone(const Plane& dst, const Plane& src, int x0, int y0) {
  std::vector<Plane> out = Clone(std::vector<Plane>{dst}, std::vector<Plane>{src}, x0, y0);
  return std::move(out[0]);
}

void PoissonSolver::Clone(const uint8_t* dst, int dst_w, int dst_h, int dst_stride,
                          const uint8_t* src, int src_stride, int channels, int x0, int y0,
                          uint8_t* out, int out_stride) {
  Impl& m = *impl_;
  if (dst == nullptr || src == nullptr || out == nullptr) Fail("null image");
  if (channels < 1 || channels > 4) Fail(std::to_string(channels) + " channels (1..4)");
  if (dst_w < 1 || dst_h < 1) {
    Fail("dst size " + std::to_string(dst_w) + " x " + std::to_string(dst_h));
  }
  const int64_t dst_row = int64_t{dst_w} * channels, src_row = int64_t{m.mask_w} * channels;
  if (dst_stride < dst_row || out_stride < dst_row) {
    Fail("dst/out stride " + std::to_string(dst_stride) + "/" + std::to_string(out_stride) +
         " below a row's " + std::to_string(dst_row) + " bytes");
  }
  if (src_stride < src_row) {
    Fail("src stride " + std::to_string(src_stride) + " below a row's " + std::to_string(src_row) +
         " bytes (src is the mask's size)");
  }
  m.CheckFits(dst_w, dst_h, x0, y0);
  if (out != dst) {
    for (int y = 0; y < dst_h; ++y) {
      std::memcpy(out + static_cast<size_t>(y) * out_stride,
                  dst + static_cast<size_t>(y) * dst_stride, static_cast<size_t>(dst_row));
    }
  }
  if (m.inside == 0) return;
  const int nbnd = static_cast<int>(m.bnd_a.size());
  m.mismatch.resize(nbnd, channels);
  for (int i = 0; i < nbnd; ++i) {
    const int cx = std::clamp(m.bnd_sx[i], 0, m.mask_w - 1);
    const int cy = std::clamp(m.bnd_sy[i], 0, m.mask_h - 1);
    const uint8_t* dp =
        dst + static_cast<size_t>(y0 + cy) * dst_stride + static_cast<size_t>(x0 + cx) * channels;
    const uint8_t* sp =
        src + static_cast<size_t>(cy) * src_stride + static_cast<size_t>(cx) * channels;
    for (int c = 0; c < channels; ++c) m.mismatch(i, c) = static_cast<float>(dp[c] - sp[c]);
  }
  m.Solve(channels);
  // A run is a row segment, or a column segment when the DST ran along y.
  const ptrdiff_t s_step = m.transposed ? src_stride : channels;
  const ptrdiff_t o_step = m.transposed ? out_stride : channels;
  const size_t plane = static_cast<size_t>(m.nb) * m.ld;
  for (const Impl::Run& r : m.runs) {
    const uint8_t* sp =
        src + static_cast<size_t>(r.sy) * src_stride + static_cast<size_t>(r.sx) * channels;
    uint8_t* op = out + static_cast<size_t>(y0 + r.sy) * out_stride +
                  static_cast<size_t>(x0 + r.sx) * channels;
    const double* u = m.U(0, r);
    for (int t = 0; t < r.len; ++t, sp += s_step, op += o_step) {
      for (int c = 0; c < channels; ++c) {
        const double v = std::min(std::max(sp[c] + u[plane * c + t], 0.0), 255.0);
        op[c] = static_cast<uint8_t>(v + 0.5);
      }
    }
  }
}

void PoissonClone(const uint8_t* dst_rgb, int dst_w, int dst_h, int dst_stride,
                  const uint8_t* src_rgb, int src_w, int src_h, int src_stride, const uint8_t* mask,
                  int x0, int y0, uint8_t* out_rgb, int out_stride, const PoissonOptions& opts) {
  PoissonOptions once = opts;
  once.invert_capacitance = false;  // one frame: the inverse would cost more than it saves
  PoissonSolver solver(mask, src_w, src_h, src_w, once);
  solver.Clone(dst_rgb, dst_w, dst_h, dst_stride, src_rgb, src_stride, 3, x0, y0, out_rgb,
               out_stride);
}

Plane PoissonCloneFloat(const Plane& dst, const Plane& src, const uint8_t* mask, int x0, int y0,
                        const PoissonOptions& opts) {
  PoissonOptions once = opts;
  once.invert_capacitance = false;
  PoissonSolver solver(mask, src.width, src.height, src.width, once);
  return solver.Clone(dst, src, x0, y0);
}

}  // namespace chmm
