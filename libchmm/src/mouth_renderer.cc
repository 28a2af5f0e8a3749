// Mouth synthesis: smoothing, performance refinement, PCA expansion, sensor noise (see
// mouth_renderer.h).
#include "chmm/mouth_renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "chmm/binio.h"

namespace chmm {

namespace {

constexpr char kMagic[8] = {'C', 'H', 'M', 'M', 'T', 'Y', 'P', '1'};
constexpr int kLloydIterations = 8;

// Row index of the row of `x` nearest `v` (squared Euclidean).
int NearestRow(const Eigen::MatrixXf& x, const Eigen::RowVectorXf& v) {
  Eigen::Index best = 0;
  (x.rowwise() - v).rowwise().squaredNorm().minCoeff(&best);
  return static_cast<int>(best);
}

}  // namespace

TypicalMouths TypicalMouths::Select(const AppearanceModel& model, const uint8_t* crops,
                                    int64_t count, int k, int detail, uint32_t seed) {
  if (model.IsEmpty()) throw std::invalid_argument("TypicalMouths: empty appearance model");
  if (count < 1 || crops == nullptr) throw std::invalid_argument("TypicalMouths: no crops");
  if (k < 1 || detail < 0) throw std::invalid_argument("TypicalMouths: bad k or detail");
  const int size = model.CropSize();
  const int dim = model.FeatureDim();
  Eigen::MatrixXf feats(count, dim);
  for (int64_t i = 0; i < count; ++i) {
    feats.row(i) = model.Project(crops + i * size).transpose();
  }
  k = static_cast<int>(std::min<int64_t>(k, count));
  // k-means++ seeding: each next centre drawn with probability proportional to the squared
  // distance to the nearest centre so far.
  std::mt19937 rng(seed);
  std::vector<int> chosen{
      static_cast<int>(std::uniform_int_distribution<int64_t>(0, count - 1)(rng))};
  Eigen::VectorXd d2 =
      (feats.rowwise() - feats.row(chosen[0])).rowwise().squaredNorm().cast<double>();
  while (static_cast<int>(chosen.size()) < k) {
    const double total = d2.sum();
    int64_t pick = 0;
    if (total > 0.0) {
      double u = std::uniform_real_distribution<double>(0.0, total)(rng);
      while (pick + 1 < count && u >= d2[pick]) u -= d2[pick++];
    } else {
      break;  // every crop coincides with a centre
    }
    chosen.push_back(static_cast<int>(pick));
    d2 = d2.cwiseMin((feats.rowwise() - feats.row(pick)).rowwise().squaredNorm().cast<double>());
  }
  k = static_cast<int>(chosen.size());
  Eigen::MatrixXf centres(k, dim);
  for (int c = 0; c < k; ++c) centres.row(c) = feats.row(chosen[c]);
  // Lloyd iterations (double sums), then each centre replaced by its nearest training mouth.
  for (int it = 0; it < kLloydIterations; ++it) {
    Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(k, dim);
    Eigen::VectorXd n = Eigen::VectorXd::Zero(k);
    for (int64_t i = 0; i < count; ++i) {
      const int c = NearestRow(centres, feats.row(i));
      sum.row(c) += feats.row(i).cast<double>();
      n[c] += 1.0;
    }
    for (int c = 0; c < k; ++c) {
      if (n[c] > 0) centres.row(c) = (sum.row(c) / n[c]).cast<float>();
    }
  }
  std::vector<int64_t> medoid(k);
  for (int c = 0; c < k; ++c) medoid[c] = NearestRow(feats, centres.row(c));
  std::sort(medoid.begin(), medoid.end());
  medoid.erase(std::unique(medoid.begin(), medoid.end()), medoid.end());

  TypicalMouths t;
  int most = 0;
  for (int c = 0; c < kNumChannels; ++c) {
    most = std::max(most, model.NumComponents(c) - model.NumCoeffs());
  }
  t.detail_ = std::min(detail, most);
  const int m = static_cast<int>(medoid.size());
  t.features_.resize(m, dim);
  for (int c = 0; c < kNumChannels; ++c) t.details_[c] = Eigen::MatrixXf::Zero(m, t.detail_);
  for (int i = 0; i < m; ++i) {
    const ChannelCoeffs full = model.ProjectFull(crops + medoid[i] * size);
    t.features_.row(i) = model.FeatureOf(full).transpose();
    const ChannelCoeffs det = model.DetailOf(full);
    for (int c = 0; c < kNumChannels; ++c) {
      const int n = std::min<int>(t.detail_, static_cast<int>(det[c].size()));
      t.details_[c].row(i).head(n) = det[c].head(n).transpose();
    }
  }
  return t;
}

int TypicalMouths::Nearest(const Eigen::VectorXf& feature) const {
  if (empty()) throw std::logic_error("TypicalMouths::Nearest: empty");
  if (feature.size() != FeatureDim()) {
    throw std::invalid_argument("TypicalMouths::Nearest: feature of the wrong dimension");
  }
  return NearestRow(features_, feature.transpose());
}

ChannelCoeffs TypicalMouths::DetailFor(int index, const AppearanceModel& model) const {
  ChannelCoeffs out;
  for (int c = 0; c < kNumChannels; ++c) {
    const int n = std::max(0, std::min(model.NumComponents(c) - model.NumCoeffs(), detail_));
    out[c] = details_[c].row(index).head(n).transpose();
  }
  return out;
}

std::string TypicalMouths::Serialize() const {
  std::string s(kMagic, sizeof kMagic);
  binio::PutU32(&s, static_cast<uint32_t>(size()));
  binio::PutU32(&s, static_cast<uint32_t>(FeatureDim()));
  binio::PutU32(&s, static_cast<uint32_t>(detail_));
  for (int i = 0; i < size(); ++i) {
    const Eigen::RowVectorXf f = features_.row(i);
    binio::PutF32s(&s, f.data(), static_cast<size_t>(f.size()));
    for (int c = 0; c < kNumChannels; ++c) {
      const Eigen::RowVectorXf d = details_[c].row(i);
      binio::PutF32s(&s, d.data(), static_cast<size_t>(d.size()));
    }
  }
  binio::PutU64(&s, binio::Fnv1a64(s.data(), s.size()));
  return s;
}

TypicalMouths TypicalMouths::Parse(const std::string& bytes, const std::string& name) {
  const size_t head = sizeof kMagic + 12;
  if (bytes.size() < head + 8 || bytes.compare(0, sizeof kMagic, kMagic, sizeof kMagic) != 0) {
    throw std::runtime_error(name + ": not a chmm typical-mouths file");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  if (binio::GetU64(u + bytes.size() - 8) != binio::Fnv1a64(bytes.data(), bytes.size() - 8)) {
    throw std::runtime_error(name + ": checksum mismatch (corrupt or truncated)");
  }
  const uint32_t count = binio::GetU32(u + 8), dim = binio::GetU32(u + 12),
                 detail = binio::GetU32(u + 16);
  if (count < 1 || count > 100000 || dim < 1 || dim > 10000 || detail > 100000) {
    throw std::runtime_error(name + ": bad sizes");
  }
  const size_t row = 4 * (size_t{dim} + kNumChannels * size_t{detail});
  if (bytes.size() != head + size_t{count} * row + 8) {
    throw std::runtime_error(name + ": wrong size");
  }
  TypicalMouths t;
  t.detail_ = static_cast<int>(detail);
  t.features_.resize(count, dim);
  for (int c = 0; c < kNumChannels; ++c) t.details_[c].resize(count, detail);
  const unsigned char* p = u + head;
  Eigen::RowVectorXf f(dim), d(detail);
  for (uint32_t i = 0; i < count; ++i) {
    binio::GetF32s(p, f.data(), dim);
    p += 4 * size_t{dim};
    t.features_.row(i) = f;
    for (int c = 0; c < kNumChannels; ++c) {
      binio::GetF32s(p, d.data(), detail);
      p += 4 * size_t{detail};
      t.details_[c].row(i) = d;
    }
  }
  if (!t.features_.allFinite()) throw std::runtime_error(name + ": non-finite values");
  for (const Eigen::MatrixXf& m : t.details_) {
    if (!m.allFinite()) throw std::runtime_error(name + ": non-finite values");
  }
  return t;
}

std::array<double, kNumChannels> SensorNoiseSigma(const AppearanceModel& model, int components) {
  std::array<double, kNumChannels> sigma{};
  const double d = model.PixelsPerChannel();
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = model.Channel(c);
    const Eigen::Index q = std::clamp<Eigen::Index>(components, 0, ch.eigenvalues.size());
    if (d - static_cast<double>(q) < 1.0) continue;
    // Probabilistic PCA's maximum-likelihood noise variance (Tipping and Bishop 1999): what the
    // leading q directions leave of the total, spread over the other D - q.
    const double rest = ch.total_variance - ch.eigenvalues.head(q).sum();
    sigma[c] = std::sqrt(std::max(0.0, rest / (d - static_cast<double>(q))));
  }
  return sigma;
}

MouthRenderer::MouthRenderer(const AppearanceModel& model, const TypicalMouths& typical,
                             const MouthRenderOptions& opts)
    : model_(model), typical_(typical), opts_(opts), rng_(opts.seed) {
  if (model.IsEmpty()) throw std::invalid_argument("MouthRenderer: empty appearance model");
  if (!typical.empty() && typical.FeatureDim() != model.FeatureDim()) {
    throw std::invalid_argument("MouthRenderer: typical mouths of dimension " +
                                std::to_string(typical.FeatureDim()) + ", the model's is " +
                                std::to_string(model.FeatureDim()));
  }
  sigma_ = SensorNoiseSigma(
      model, model.NumCoeffs() + (opts.refine && !typical.empty() ? typical.Detail() : 0));
}

void MouthRenderer::RenderOne(const Eigen::VectorXf& feature, std::mt19937* rng,
                              uint8_t* rgb) const {
  const bool refine = opts_.refine && !typical_.empty();
  ChannelCoeffs detail;
  if (refine) detail = typical_.DetailFor(typical_.Nearest(feature), model_);
  std::vector<float> px(static_cast<size_t>(model_.CropSize()));
  model_.Expand(feature, refine ? &detail : nullptr, px.data());
  if (opts_.noise && rng != nullptr) {
    std::normal_distribution<float> n(0.0f, 1.0f);
    for (size_t i = 0; i < px.size(); ++i) px[i] += static_cast<float>(sigma_[i % 3]) * n(*rng);
  }
  for (size_t i = 0; i < px.size(); ++i) {
    rgb[i] = static_cast<uint8_t>(std::clamp(std::lround(px[i]), 0L, 255L));
  }
}

void MouthRenderer::Emit(const Eigen::VectorXf& feature, std::vector<uint8_t>* out) {
  const size_t at = out->size();
  out->resize(at + static_cast<size_t>(model_.CropSize()));
  RenderOne(feature, &rng_, out->data() + at);
}

int MouthRenderer::Push(const float* feature, std::vector<uint8_t>* out) {
  const Eigen::Map<const Eigen::VectorXf> f(feature, model_.FeatureDim());
  if (!f.allFinite()) throw std::invalid_argument("NaN or Inf in the visual parameters");
  if (!opts_.smooth) {
    Emit(f, out);
    return 1;
  }
  // window_ holds frame k - 1 (if any) and frame k; the new frame k + 1 completes frame k's
  // average.
  window_.push_back(f);
  if (window_.size() < 2) return 0;
  Eigen::VectorXf sum = Eigen::VectorXf::Zero(model_.FeatureDim());
  for (const Eigen::VectorXf& w : window_) sum += w;
  Emit(sum / static_cast<float>(window_.size()), out);
  if (window_.size() == 3) window_.erase(window_.begin());
  return 1;
}

int MouthRenderer::Finish(std::vector<uint8_t>* out) {
  if (!opts_.smooth || window_.empty()) {
    window_.clear();
    return 0;
  }
  // The last frame averages itself and the one before it.
  Eigen::VectorXf sum = Eigen::VectorXf::Zero(model_.FeatureDim());
  const size_t from = window_.size() == 3 ? 1 : 0;
  for (size_t i = from; i < window_.size(); ++i) sum += window_[i];
  Emit(sum / static_cast<float>(window_.size() - from), out);
  window_.clear();
  return 1;
}

void MouthRenderer::Reset() {
  window_.clear();
  rng_.seed(opts_.seed);
}

}  // namespace chmm
