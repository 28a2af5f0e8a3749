// Objective evaluation and the state-mean oracle (see evaluation.h).
#include "chmm/evaluation.h"

#include <cmath>
#include <stdexcept>

#include "chmm/binio.h"

namespace chmm {

namespace {
constexpr char kMagic[8] = {'C', 'H', 'M', 'M', 'S', 'T', 'M', '1'};
}  // namespace

StateMeans StateMeans::Estimate(const std::vector<AvUtterance>& utts, int states) {
  if (states < 1) throw std::invalid_argument("StateMeans: states must be >= 1");
  const int n = NumPhonemes();
  int dim = -1;
  Eigen::MatrixXd sum;
  Eigen::VectorXd count;
  Eigen::RowVectorXd total;
  long frames = 0;
  for (const AvUtterance& u : utts) {
    if (u.visual.rows() == 0 || u.phoneme_starts.size() != u.phonemes.size() + 1) continue;
    if (dim < 0) {
      dim = static_cast<int>(u.visual.cols());
      sum = Eigen::MatrixXd::Zero(n * states, dim);
      count = Eigen::VectorXd::Zero(n * states);
      total = Eigen::RowVectorXd::Zero(dim);
    }
    if (u.visual.cols() != dim) throw std::invalid_argument(u.id + ": visual dimension differs");
    for (size_t k = 0; k < u.phonemes.size(); ++k) {
      const int a = u.phoneme_starts[k],
                b = std::min<int>(u.phoneme_starts[k + 1], static_cast<int>(u.visual.rows()));
      for (int t = a; t < b; ++t) {
        const int row = u.phonemes[k] * states + StateOfFrame(t, a, b, states);
        const Eigen::RowVectorXd v = u.visual.row(t).cast<double>();
        sum.row(row) += v;
        count[row] += 1.0;
        total += v;
        ++frames;
      }
    }
  }
  if (dim < 0 || frames == 0) {
    throw std::invalid_argument(
        "StateMeans: no utterance with visual features and a phone "
        "alignment");
  }
  StateMeans m;
  m.states_ = states;
  m.counts_ = count;
  m.global_ = (total / static_cast<double>(frames)).cast<float>();
  m.means_.resize(n * states, dim);
  for (int p = 0; p < n; ++p) {
    const double pc = count.segment(p * states, states).sum();
    const Eigen::RowVectorXd pm =
        pc > 0 ? Eigen::RowVectorXd(sum.middleRows(p * states, states).colwise().sum() / pc)
               : Eigen::RowVectorXd(total / static_cast<double>(frames));
    for (int s = 0; s < states; ++s) {
      const int r = p * states + s;
      if (count[r] > 0) {
        m.means_.row(r) = (sum.row(r) / count[r]).cast<float>();
      } else {
        m.means_.row(r) = pm.cast<float>();
      }
    }
  }
  return m;
}

Eigen::MatrixXf StateMeans::Lookup(const std::vector<PhonemeId>& phonemes,
                                   const std::vector<int>& starts) const {
  if (empty()) throw std::invalid_argument("StateMeans: empty");
  if (starts.size() != phonemes.size() + 1) {
    throw std::invalid_argument("StateMeans::Lookup: want one start per phoneme and the end");
  }
  const int frames = starts.back();
  Eigen::MatrixXf out(std::max(frames, 0), dim());
  for (int t = 0; t < frames; ++t) out.row(t) = global_;
  for (size_t k = 0; k < phonemes.size(); ++k) {
    if (phonemes[k] < 0 || phonemes[k] >= NumPhonemes()) {
      throw std::invalid_argument("StateMeans::Lookup: unknown phoneme");
    }
    const int a = std::max(0, starts[k]), b = std::min(frames, starts[k + 1]);
    for (int t = a; t < b; ++t) {
      out.row(t) = means_.row(phonemes[k] * states_ + StateOfFrame(t, a, b, states_));
    }
  }
  return out;
}

std::string StateMeans::Serialize() const {
  std::string s(kMagic, sizeof kMagic);
  binio::PutU32(&s, static_cast<uint32_t>(states_));
  binio::PutU32(&s, static_cast<uint32_t>(dim()));
  binio::PutU32(&s, static_cast<uint32_t>(means_.rows()));
  binio::PutF32s(&s, global_.data(), static_cast<size_t>(global_.size()));
  for (Eigen::Index r = 0; r < means_.rows(); ++r) {
    binio::PutF64(&s, counts_[r]);
    const Eigen::RowVectorXf row = means_.row(r);
    binio::PutF32s(&s, row.data(), static_cast<size_t>(row.size()));
  }
  binio::PutU64(&s, binio::Fnv1a64(s.data(), s.size()));
  return s;
}

StateMeans StateMeans::Parse(const std::string& bytes, const std::string& name) {
  const size_t head = sizeof kMagic + 12;
  if (bytes.size() < head + 8 || bytes.compare(0, sizeof kMagic, kMagic, sizeof kMagic) != 0) {
    throw std::runtime_error(name + ": not a chmm state-means file");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  if (binio::GetU64(u + bytes.size() - 8) != binio::Fnv1a64(bytes.data(), bytes.size() - 8)) {
    throw std::runtime_error(name + ": checksum mismatch (corrupt or truncated)");
  }
  const uint32_t states = binio::GetU32(u + 8), dim = binio::GetU32(u + 12),
                 rows = binio::GetU32(u + 16);
  if (states < 1 || states > 100 || dim < 1 || dim > 10000 ||
      rows != static_cast<uint32_t>(NumPhonemes()) * states) {
    throw std::runtime_error(name + ": bad sizes");
  }
  const size_t want = head + 4 * size_t{dim} + size_t{rows} * (8 + 4 * size_t{dim}) + 8;
  if (bytes.size() != want) throw std::runtime_error(name + ": wrong size");
  StateMeans m;
  m.states_ = static_cast<int>(states);
  m.global_.resize(dim);
  m.means_.resize(rows, dim);
  m.counts_.resize(rows);
  const unsigned char* p = u + head;
  binio::GetF32s(p, m.global_.data(), dim);
  p += 4 * size_t{dim};
  Eigen::RowVectorXf row(dim);
  for (uint32_t r = 0; r < rows; ++r) {
    m.counts_[r] = binio::GetF64(p);
    p += 8;
    binio::GetF32s(p, row.data(), dim);
    p += 4 * size_t{dim};
    m.means_.row(r) = row;
  }
  if (!m.means_.allFinite() || !m.global_.allFinite()) {
    throw std::runtime_error(name + ": non-finite values");
  }
  return m;
}

Eigen::MatrixXf MovingAverage(const Eigen::MatrixXf& x, int width) {
  if (width < 1) throw std::invalid_argument("MovingAverage: width must be >= 1");
  const int half = width / 2;
  const Eigen::Index T = x.rows();
  Eigen::MatrixXf out(T, x.cols());
  for (Eigen::Index t = 0; t < T; ++t) {
    const Eigen::Index a = std::max<Eigen::Index>(0, t - half);
    const Eigen::Index b = std::min<Eigen::Index>(T - 1, t + half);
    out.row(t) = x.middleRows(a, b - a + 1).colwise().mean();
  }
  return out;
}

void ScoreAccumulator::Add(const Eigen::MatrixXf& predicted, const Eigen::MatrixXf& actual) {
  if (predicted.rows() != actual.rows() || predicted.cols() != actual.cols()) {
    throw std::invalid_argument("ScoreAccumulator: predicted and actual sizes differ");
  }
  if (sp_.size() == 0) {
    const Eigen::Index P = actual.cols();
    sp_ = sa_ = spp_ = saa_ = spa_ = Eigen::ArrayXd::Zero(P);
  } else if (sp_.size() != actual.cols()) {
    throw std::invalid_argument("ScoreAccumulator: coefficient count changed");
  }
  const Eigen::ArrayXXd p = predicted.cast<double>().array(), a = actual.cast<double>().array();
  norm_sum_ += (p - a).square().rowwise().sum().sqrt().sum();
  sp_ += p.colwise().sum().transpose();
  sa_ += a.colwise().sum().transpose();
  spp_ += p.square().colwise().sum().transpose();
  saa_ += a.square().colwise().sum().transpose();
  spa_ += (p * a).colwise().sum().transpose();
  n_ += static_cast<long>(actual.rows());
}

double ScoreAccumulator::Correlation(int i) const {
  if (n_ < 2 || i < 0 || i >= sp_.size()) return 0.0;
  const double n = static_cast<double>(n_);
  const double cov = spa_[i] - sp_[i] * sa_[i] / n;
  const double vp = spp_[i] - sp_[i] * sp_[i] / n, va = saa_[i] - sa_[i] * sa_[i] / n;
  if (!(vp > 1e-12 * std::max(1.0, spp_[i])) || !(va > 0.0)) return 0.0;
  return cov / std::sqrt(vp * va);
}

Scores ScoreAccumulator::Result() const {
  Scores s;
  s.frames = n_;
  if (n_ == 0) return s;
  s.amse = norm_sum_ / static_cast<double>(n_);
  double acc = 0.0;
  for (Eigen::Index i = 0; i < sp_.size(); ++i) acc += Correlation(static_cast<int>(i));
  s.acc = acc / static_cast<double>(sp_.size());
  return s;
}

}  // namespace chmm
