// Both models are compiled into one small lattice (states, edges grouped by destination and by
// source, start, end, exit) and run through the same forward-backward and Viterbi code, so the
// single chain and the coupled chains share their numerics and their edge cases.
#include "chmm/inference.h"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace chmm {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Edge {
  int from = 0;
  int to = 0;
  double logp = 0.0;
  int slot_a = -1;  // expected-count slots this edge adds to (-1: none)
  int slot_b = -1;
};

struct Lattice {
  int num_states = 0;
  std::vector<Edge> edges;
  std::vector<std::vector<int>> in_edges;   // by destination
  std::vector<std::vector<int>> out_edges;  // by source
  int start = -1;                           // -1: no path possible
  int end = -1;
  double exit_logp = 0.0;  // added after the last frame
  std::vector<int> exit_slots;
  int num_slots = 0;
  RowMatrix emission;  // T x num_states, -inf for states that do not exist

  void AddEdge(const Edge& e) {
    if (e.logp == kNegInf) return;
    in_edges[e.to].push_back(static_cast<int>(edges.size()));
    out_edges[e.from].push_back(static_cast<int>(edges.size()));
    edges.push_back(e);
  }
  void Resize(int n) {
    num_states = n;
    in_edges.assign(n, {});
    out_edges.assign(n, {});
  }
};

// log Σ exp over the values; -inf when they all are (or there are none).
class LogSum {
 public:
  void Add(double x) { values_[n_++] = x; }
  double Result() const {
    double m = kNegInf;
    for (int k = 0; k < n_; ++k) m = std::max(m, values_[k]);
    if (m == kNegInf) return kNegInf;
    double s = 0.0;
    for (int k = 0; k < n_; ++k) s += std::exp(values_[k] - m);
    return m + std::log(s);
  }

 private:
  double values_[8] = {};
  int n_ = 0;
};

void CheckLoglik(const Eigen::MatrixXd& loglik, const char* name) {
  if (loglik.rows() < 1 || loglik.cols() < 1) {
    throw std::invalid_argument(std::string(name) + ": needs at least one frame and one state");
  }
  for (Eigen::Index c = 0; c < loglik.cols(); ++c) {
    for (Eigen::Index r = 0; r < loglik.rows(); ++r) {
      const double x = loglik(r, c);
      if (std::isnan(x) || x == std::numeric_limits<double>::infinity()) {
        throw std::invalid_argument(std::string(name) + ": NaN or +inf log-likelihood");
      }
    }
  }
}

void CheckLogProbs(const Eigen::MatrixXd& m, Eigen::Index rows, Eigen::Index cols,
                   const char* name) {
  if (m.rows() != rows || m.cols() != cols) {
    throw std::invalid_argument(std::string(name) + ": wrong size");
  }
  for (Eigen::Index c = 0; c < cols; ++c) {
    for (Eigen::Index r = 0; r < rows; ++r) {
      const double x = m(r, c);
      if (std::isnan(x) || x > 1e-9) {
        throw std::invalid_argument(std::string(name) + ": log probability NaN or above 0");
      }
    }
  }
}

Lattice ChainLattice(const Eigen::MatrixXd& loglik, const ChainTransitions& trans,
                     const InferenceOptions& opts) {
  CheckLoglik(loglik, "ForwardBackward");
  const int s_count = static_cast<int>(loglik.cols());
  CheckLogProbs(trans.log_stay, s_count, 1, "ChainTransitions.log_stay");
  CheckLogProbs(trans.log_advance, s_count, 1, "ChainTransitions.log_advance");
  Lattice lat;
  lat.Resize(s_count);
  lat.num_slots = 2 * s_count;  // slot 2 s: stay of s, 2 s + 1: advance of s
  for (int s = 0; s < s_count; ++s) {
    lat.AddEdge({s, s, trans.log_stay(s), 2 * s, -1});
    if (s + 1 < s_count) lat.AddEdge({s, s + 1, trans.log_advance(s), 2 * s + 1, -1});
  }
  lat.start = 0;
  lat.end = s_count - 1;
  if (opts.final_exit) {
    lat.exit_logp = trans.log_advance(s_count - 1);
    lat.exit_slots = {2 * (s_count - 1) + 1};
  }
  lat.emission = loglik;
  return lat;
}

Lattice CoupledLattice(const Eigen::MatrixXd& loglik_a, const Eigen::MatrixXd& loglik_v,
                       const CoupledTransitions& trans, const InferenceOptions& opts) {
  CheckLoglik(loglik_a, "CoupledForwardBackward loglik_a");
  CheckLoglik(loglik_v, "CoupledForwardBackward loglik_v");
  const int sa = trans.num_audio_states;
  const int sv = trans.num_visual_states;
  if (sa < 1 || sv < 1 || loglik_a.cols() != sa || loglik_v.cols() != sv ||
      loglik_a.rows() != loglik_v.rows()) {
    throw std::invalid_argument(
        "CoupledForwardBackward: loglik_a must be T x S_a and loglik_v T x S_v");
  }
  CheckLogProbs(trans.log_stay_a, sa, 3, "CoupledTransitions.log_stay_a");
  CheckLogProbs(trans.log_advance_a, sa, 3, "CoupledTransitions.log_advance_a");
  CheckLogProbs(trans.log_stay_v, sa, 3, "CoupledTransitions.log_stay_v");
  CheckLogProbs(trans.log_advance_v, sa, 3, "CoupledTransitions.log_advance_v");
  if (trans.mask.size() != 0 && trans.mask.rows() != sa) {
    throw std::invalid_argument("CoupledTransitions.mask: must be empty or S_a x 3");
  }
  const int frames = static_cast<int>(loglik_a.rows());
  auto valid = [&](int i, int j) {
    if (i < 0 || i >= sa || j < 0 || j >= sv || std::abs(i - j) > 1) return false;
    return trans.mask.size() == 0 || trans.mask(i, MetaColumn(i, j));
  };
  auto index = [](int i, int j) { return 3 * i + MetaColumn(i, j); };
  Lattice lat;
  lat.Resize(3 * sa);
  // Slots: audio chain 2 m + move, visual chain 6 S_a + 2 m + move (move 0 stay, 1 advance).
  lat.num_slots = 12 * sa;
  const int v_off = 6 * sa;
  lat.emission = RowMatrix::Constant(frames, 3 * sa, kNegInf);
  for (int i = 0; i < sa; ++i) {
    for (int j = i - 1; j <= i + 1; ++j) {
      if (!valid(i, j)) continue;
      const int m = index(i, j);
      const int d = MetaColumn(i, j);
      lat.emission.col(m) = loglik_a.col(i) + loglik_v.col(j);
      for (int di = 0; di <= 1; ++di) {
        for (int dj = 0; dj <= 1; ++dj) {
          const int ni = i + di;
          const int nj = j + dj;
          // Eq. 19: each chain within one state of the other chain's previous state.
          if (std::abs(ni - j) > 1 || std::abs(nj - i) > 1 || !valid(ni, nj)) continue;
          const double pa = di ? trans.log_advance_a(i, d) : trans.log_stay_a(i, d);
          const double pv = dj ? trans.log_advance_v(i, d) : trans.log_stay_v(i, d);
          lat.AddEdge({m, index(ni, nj), pa + pv, 2 * m + di, v_off + 2 * m + dj});
        }
      }
    }
  }
  if (valid(0, 0) && valid(sa - 1, sv - 1)) {
    lat.start = index(0, 0);
    lat.end = index(sa - 1, sv - 1);
    if (opts.final_exit) {
      const int d = MetaColumn(sa - 1, sv - 1);
      lat.exit_logp = trans.log_advance_a(sa - 1, d) + trans.log_advance_v(sa - 1, d);
      lat.exit_slots = {2 * lat.end + 1, v_off + 2 * lat.end + 1};
    }
  }
  return lat;
}

struct LatticePosteriors {
  bool ok = false;
  double log_likelihood = kNegInf;
  RowMatrix gamma;              // T x num_states
  Eigen::VectorXd slot_counts;  // num_slots
};

// The emissions with each frame's largest subtracted (into *offset, their sum): exact, posteriors
// do not depend on it, and the recursions below then add numbers near 0. A frame whose emissions
// are all -inf leaves the row as it is and makes *offset -inf.
RowMatrix ShiftedEmissions(const RowMatrix& emission, double* offset) {
  RowMatrix e = emission;
  *offset = 0.0;
  for (Eigen::Index t = 0; t < e.rows(); ++t) {
    const double m = e.row(t).maxCoeff();
    if (m == kNegInf) {
      *offset = kNegInf;
      continue;
    }
    e.row(t).array() -= m;
    *offset += m;
  }
  return e;
}

// Log alpha and beta are kept scaled frame by frame (the log-space form of Rabiner's scaling):
// alpha_hat(t) = log alpha(t) - C_t with C_t = c_0 + ... + c_t and c_t the log-sum of frame t's
// unscaled values, beta_hat(t) = log beta(t) - (C_{T-1} - C_t). Unscaled, log alpha reaches
// T x (log-likelihood a frame), -2e7 for 2000 frames of -1e4, where a double's spacing is 4e-9 and
// rounding over the frames costs posteriors 1e-7; scaled, every value stays near 0.
LatticePosteriors RunForwardBackward(const Lattice& lat) {
  const int frames = static_cast<int>(lat.emission.rows());
  const int n = lat.num_states;
  LatticePosteriors out;
  out.gamma = RowMatrix::Zero(frames, n);
  out.slot_counts = Eigen::VectorXd::Zero(lat.num_slots);
  if (lat.start < 0) return out;
  double shift = 0.0;
  const RowMatrix emission = ShiftedEmissions(lat.emission, &shift);
  if (shift == kNegInf) return out;

  RowMatrix alpha = RowMatrix::Constant(frames, n, kNegInf);
  Eigen::VectorXd scale(frames);  // c_t
  alpha(0, lat.start) = 0.0;
  scale(0) = emission(0, lat.start);
  if (scale(0) == kNegInf) return out;
  for (int t = 1; t < frames; ++t) {
    double c = kNegInf;
    for (int m = 0; m < n; ++m) {
      const double e = emission(t, m);
      if (e == kNegInf) continue;
      LogSum sum;
      for (int k : lat.in_edges[m]) {
        const Edge& edge = lat.edges[k];
        sum.Add(alpha(t - 1, edge.from) + edge.logp);
      }
      const double a = sum.Result();
      if (a == kNegInf) continue;
      alpha(t, m) = a + e;
      c = c == kNegInf
              ? alpha(t, m)
              : std::max(c, alpha(t, m)) + std::log1p(std::exp(-std::abs(c - alpha(t, m))));
    }
    if (c == kNegInf) return out;
    scale(t) = c;
    alpha.row(t).array() -= c;  // -inf stays -inf
  }
  // z = log-likelihood - C_{T-1}.
  const double z = alpha(frames - 1, lat.end) + lat.exit_logp;
  if (z == kNegInf) return out;

  RowMatrix beta = RowMatrix::Constant(frames, n, kNegInf);
  beta(frames - 1, lat.end) = lat.exit_logp;
  for (int t = frames - 2; t >= 0; --t) {
    for (int m = 0; m < n; ++m) {
      if (alpha(t, m) == kNegInf) continue;  // unreachable: posterior 0 whatever beta is
      LogSum sum;
      for (int k : lat.out_edges[m]) {
        const Edge& edge = lat.edges[k];
        sum.Add(edge.logp + emission(t + 1, edge.to) + beta(t + 1, edge.to));
      }
      const double b = sum.Result();
      if (b != kNegInf) beta(t, m) = b - scale(t + 1);
    }
  }

  out.ok = true;
  out.log_likelihood = shift + scale.sum() + z;
  for (int t = 0; t < frames; ++t) {
    for (int m = 0; m < n; ++m) {
      const double x = alpha(t, m) + beta(t, m);
      if (x != kNegInf) out.gamma(t, m) = std::exp(x - z);
    }
  }
  for (const Edge& edge : lat.edges) {
    double c = 0.0;
    for (int t = 1; t < frames; ++t) {
      const double x =
          alpha(t - 1, edge.from) + edge.logp + emission(t, edge.to) + beta(t, edge.to);
      if (x != kNegInf) c += std::exp(x - scale(t) - z);
    }
    if (edge.slot_a >= 0) out.slot_counts(edge.slot_a) += c;
    if (edge.slot_b >= 0) out.slot_counts(edge.slot_b) += c;
  }
  for (int s : lat.exit_slots) out.slot_counts(s) += 1.0;
  return out;
}

// The same in scaled probabilities (Rabiner's scaling, in the linear domain), which needs a few
// exp and log a state and frame instead of one of each an edge: alpha_hat(t) sums to 1 with
// s(t) = log of what was divided out (s(t) = shift + log c: the largest log term of the frame, so
// no exp overflows, and the remaining sum); beta_hat is scaled so that gamma = alpha_hat * beta_hat.
// Far-fetched lattices can still underflow here (an end state with a forward share below 1e-300,
// an emission hundreds of nats above its state's forward weight); then it returns false and the
// caller uses the log-space recursion above, so the answer never depends on the shortcut.
bool RunForwardBackwardScaled(const Lattice& lat, LatticePosteriors* out) {
  const int frames = static_cast<int>(lat.emission.rows());
  const int n = lat.num_states;
  const RowMatrix& em = lat.emission;
  std::vector<double> p(lat.edges.size());
  for (size_t k = 0; k < lat.edges.size(); ++k) p[k] = std::exp(lat.edges[k].logp);
  if (em(0, lat.start) == kNegInf) return false;

  RowMatrix alpha = RowMatrix::Zero(frames, n);
  Eigen::VectorXd s(frames);
  alpha(0, lat.start) = 1.0;
  s(0) = em(0, lat.start);
  Eigen::VectorXd a(n), la(n);
  for (int t = 1; t < frames; ++t) {
    double shift = kNegInf;
    for (int m = 0; m < n; ++m) {
      double sum = 0.0;
      for (int k : lat.in_edges[m]) sum += alpha(t - 1, lat.edges[k].from) * p[k];
      a(m) = sum;
      la(m) = (sum > 0.0 && em(t, m) != kNegInf) ? em(t, m) + std::log(sum) : kNegInf;
      shift = std::max(shift, la(m));
    }
    if (shift == kNegInf) return false;
    double c = 0.0;
    for (int m = 0; m < n; ++m) {
      if (la(m) == kNegInf) continue;
      alpha(t, m) = std::exp(la(m) - shift);
      c += alpha(t, m);
    }
    alpha.row(t) /= c;
    s(t) = shift + std::log(c);
  }
  const double end_share = alpha(frames - 1, lat.end);
  if (!(end_share > 1e-300) || lat.exit_logp == kNegInf) return false;

  // ehat(t, m) = exp(emission - s(t)): the emission's share of frame t's normaliser.
  RowMatrix ehat = RowMatrix::Zero(frames, n);
  for (int t = 1; t < frames; ++t) {
    for (int m = 0; m < n; ++m) {
      if (em(t, m) == kNegInf) continue;
      const double x = em(t, m) - s(t);
      if (x > 700.0) return false;
      ehat(t, m) = std::exp(x);
    }
  }
  RowMatrix beta = RowMatrix::Zero(frames, n);
  beta(frames - 1, lat.end) = 1.0 / end_share;
  for (int t = frames - 2; t >= 0; --t) {
    for (int m = 0; m < n; ++m) {
      if (alpha(t, m) == 0.0) continue;
      double b = 0.0;
      for (int k : lat.out_edges[m]) {
        const int to = lat.edges[k].to;
        b += p[k] * ehat(t + 1, to) * beta(t + 1, to);
      }
      beta(t, m) = b;
    }
  }
  RowMatrix gamma = alpha.cwiseProduct(beta);
  for (int t = 0; t < frames; ++t) {
    const double total = gamma.row(t).sum();
    if (!(std::fabs(total - 1.0) < 1e-6)) return false;  // underflow or overflow somewhere
  }
  out->gamma = std::move(gamma);
  out->slot_counts = Eigen::VectorXd::Zero(lat.num_slots);
  for (size_t k = 0; k < lat.edges.size(); ++k) {
    const Edge& edge = lat.edges[k];
    double c = 0.0;
    for (int t = 1; t < frames; ++t) {
      c += alpha(t - 1, edge.from) * ehat(t, edge.to) * beta(t, edge.to);
    }
    c *= p[k];
    if (edge.slot_a >= 0) out->slot_counts(edge.slot_a) += c;
    if (edge.slot_b >= 0) out->slot_counts(edge.slot_b) += c;
  }
  for (int slot : lat.exit_slots) out->slot_counts(slot) += 1.0;
  out->ok = true;
  out->log_likelihood = s.sum() + std::log(end_share) + lat.exit_logp;
  return true;
}

LatticePosteriors ForwardBackwardOf(const Lattice& lat, bool scaled) {
  if (scaled && lat.start >= 0) {
    LatticePosteriors out;
    if (RunForwardBackwardScaled(lat, &out)) return out;
  }
  return RunForwardBackward(lat);
}

// The best state sequence of the lattice (empty when there is none) and its log probability.
std::vector<int> RunViterbi(const Lattice& lat, double* log_prob) {
  *log_prob = kNegInf;
  if (lat.start < 0) return {};
  double shift = 0.0;
  const RowMatrix emission = ShiftedEmissions(lat.emission, &shift);
  if (shift == kNegInf) return {};
  const int frames = static_cast<int>(emission.rows());
  const int n = lat.num_states;
  RowMatrix delta = RowMatrix::Constant(frames, n, kNegInf);
  Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> back =
      Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>::Constant(frames, n, -1);
  // Each frame's best is subtracted (and summed into offset) for the precision reason above.
  delta(0, lat.start) = 0.0;
  double offset = emission(0, lat.start);
  if (offset == kNegInf) return {};
  for (int t = 1; t < frames; ++t) {
    double frame_best = kNegInf;
    for (int m = 0; m < n; ++m) {
      const double e = emission(t, m);
      if (e == kNegInf) continue;
      double best = kNegInf;
      int arg = -1;
      for (int k : lat.in_edges[m]) {
        const Edge& edge = lat.edges[k];
        const double x = delta(t - 1, edge.from) + edge.logp;
        if (x > best) {
          best = x;
          arg = edge.from;
        }
      }
      if (arg >= 0) {
        delta(t, m) = best + e;
        back(t, m) = arg;
        frame_best = std::max(frame_best, delta(t, m));
      }
    }
    if (frame_best == kNegInf) return {};
    delta.row(t).array() -= frame_best;
    offset += frame_best;
  }
  const double total = delta(frames - 1, lat.end) + lat.exit_logp;
  if (total == kNegInf) return {};
  *log_prob = shift + offset + total;
  std::vector<int> path(frames);
  path[frames - 1] = lat.end;
  for (int t = frames - 1; t > 0; --t) path[t - 1] = back(t, path[t]);
  return path;
}

}  // namespace

ChainPosteriors ForwardBackward(const Eigen::MatrixXd& loglik, const ChainTransitions& trans,
                                const InferenceOptions& opts) {
  const Lattice lat = ChainLattice(loglik, trans, opts);
  const LatticePosteriors post = ForwardBackwardOf(lat, opts.scaled);
  const int s_count = lat.num_states;
  ChainPosteriors out;
  out.ok = post.ok;
  out.log_likelihood = post.log_likelihood;
  out.gamma = post.gamma;
  out.stay_counts.resize(s_count);
  out.advance_counts.resize(s_count);
  for (int s = 0; s < s_count; ++s) {
    out.stay_counts(s) = post.slot_counts(2 * s);
    out.advance_counts(s) = post.slot_counts(2 * s + 1);
  }
  return out;
}

ChainPath Viterbi(const Eigen::MatrixXd& loglik, const ChainTransitions& trans,
                  const InferenceOptions& opts) {
  const Lattice lat = ChainLattice(loglik, trans, opts);
  ChainPath out;
  out.states = RunViterbi(lat, &out.log_prob);
  out.ok = !out.states.empty();
  return out;
}

CoupledPosteriors CoupledForwardBackward(const Eigen::MatrixXd& loglik_a,
                                         const Eigen::MatrixXd& loglik_v,
                                         const CoupledTransitions& trans,
                                         const InferenceOptions& opts) {
  const Lattice lat = CoupledLattice(loglik_a, loglik_v, trans, opts);
  const LatticePosteriors post = ForwardBackwardOf(lat, opts.scaled);
  const int frames = static_cast<int>(loglik_a.rows());
  const int sa = trans.num_audio_states;
  const int sv = trans.num_visual_states;
  CoupledPosteriors out;
  out.ok = post.ok;
  out.log_likelihood = post.log_likelihood;
  out.gamma_a = Eigen::MatrixXd::Zero(frames, sa);
  out.gamma_v = Eigen::MatrixXd::Zero(frames, sv);
  for (int i = 0; i < sa; ++i) {
    for (int j = std::max(0, i - 1); j <= std::min(sv - 1, i + 1); ++j) {
      const auto g = post.gamma.col(3 * i + MetaColumn(i, j));
      out.gamma_a.col(i) += g;
      out.gamma_v.col(j) += g;
    }
  }
  if (opts.meta_posteriors) out.gamma_meta = post.gamma;
  out.stay_counts_a.resize(sa, 3);
  out.advance_counts_a.resize(sa, 3);
  out.stay_counts_v.resize(sa, 3);
  out.advance_counts_v.resize(sa, 3);
  const int v_off = 6 * sa;
  for (int i = 0; i < sa; ++i) {
    for (int d = 0; d < 3; ++d) {
      const int m = 3 * i + d;
      out.stay_counts_a(i, d) = post.slot_counts(2 * m);
      out.advance_counts_a(i, d) = post.slot_counts(2 * m + 1);
      out.stay_counts_v(i, d) = post.slot_counts(v_off + 2 * m);
      out.advance_counts_v(i, d) = post.slot_counts(v_off + 2 * m + 1);
    }
  }
  return out;
}

CoupledPath CoupledViterbi(const Eigen::MatrixXd& loglik_a, const Eigen::MatrixXd& loglik_v,
                           const CoupledTransitions& trans, const InferenceOptions& opts) {
  const Lattice lat = CoupledLattice(loglik_a, loglik_v, trans, opts);
  CoupledPath out;
  const std::vector<int> path = RunViterbi(lat, &out.log_prob);
  out.ok = !path.empty();
  for (int m : path) {
    const int i = m / 3;
    out.audio_states.push_back(i);
    out.visual_states.push_back(i - 1 + m % 3);
  }
  return out;
}

}  // namespace chmm
