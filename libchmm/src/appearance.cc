// Eigenmouths: PCA per colour channel, projection (Eq. 13), expansion (Eq. 12, 16), file format.
// Training centres the crops in double, forms the smaller of the Gram (N x N) and covariance (D x
// D) matrices with one symmetric rank-k product, and decomposes it; everything per pixel is a
// matrix product. What remains is the O(m^3) full eigen-decomposition (m = min(N, D)): the whole
// basis is kept for Eq. 16, so no partial solver can stand in for it.

// Eigen is a system include (meson.build): GCC 12's false maybe-uninitialized warnings inside
// Eigen 3.4.0's kernels stay out of -Werror builds.
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include "chmm/appearance.h"

#include "chmm/binio.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <future>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "chmm/fileutil.h"

namespace chmm {

namespace {

constexpr char kMagic[8] = {'C', 'H', 'M', 'M', 'A', 'P', 'P', '1'};
constexpr uint32_t kFormatVersion = 1;
constexpr int kMaxSide = 4096;       // pixels, each of W and H
constexpr int kMaxPixels = 1 << 22;  // D
constexpr uint32_t kMaxAttribution = 1 << 20;
constexpr int kQrSolverMaxSize = 500;  // PcaSolver::kAuto: QR up to here (the measured crossover)
const char* const kChannelNames[kNumChannels] = {"R", "G", "B"};

// Channel c of `count` crops as a D x count column-major view (crop i is column i).
using ChannelView =
    Eigen::Map<const Eigen::MatrixXf, 0, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>>;
ChannelView ChannelOf(const float* crops, int64_t count, int pixels, int c) {
  return ChannelView(
      crops + c, pixels, count,
      Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(kNumChannels * pixels, kNumChannels));
}

template <typename T>
Eigen::VectorXf ChannelVector(const T* rgb, int pixels, int c) {
  Eigen::VectorXf v(pixels);
  for (int p = 0; p < pixels; ++p) v[p] = static_cast<float>(rgb[kNumChannels * p + c]);
  return v;
}

uint8_t ToByte(float v) {
  if (!(v > 0.0f)) return 0;  // also NaN
  if (v >= 255.0f) return 255;
  return static_cast<uint8_t>(v + 0.5f);
}

using binio::Fnv1a64;

// Makes each column's largest-magnitude element (the first, on a tie) positive.
template <typename Matrix>
void FixSigns(Matrix* basis) {
  for (Eigen::Index i = 0; i < basis->cols(); ++i) {
    Eigen::Index at = 0;
    basis->col(i).cwiseAbs().maxCoeff(&at);
    if ((*basis)(at, i) < 0) basis->col(i) *= -1;
  }
}

// Why a model's parts are inconsistent, or "" when they are fine.
std::string ModelProblem(int width, int height, int num_coeffs,
                         const std::array<AppearanceChannel, kNumChannels>& channels,
                         int64_t num_train_crops) {
  std::ostringstream err;
  if (width < 1 || width > kMaxSide || height < 1 || height > kMaxSide) {
    err << "crop size " << width << " x " << height << " is outside 1..." << kMaxSide;
    return err.str();
  }
  const int64_t pixels = int64_t{width} * height;
  if (pixels > kMaxPixels) {
    err << "crop size " << width << " x " << height << " has more than " << kMaxPixels << " pixels";
    return err.str();
  }
  if (num_coeffs < 1) return "num_coeffs " + std::to_string(num_coeffs) + " is below 1";
  if (num_train_crops < 2) {
    return "trained on " + std::to_string(num_train_crops) + " crops (at least 2 are needed)";
  }
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels[c];
    const std::string where = std::string("channel ") + kChannelNames[c] + ": ";
    const Eigen::Index k = ch.basis.cols();
    if (ch.mean.size() != pixels) {
      return where + "mean has " + std::to_string(ch.mean.size()) + " values, not " +
             std::to_string(pixels);
    }
    if (ch.basis.rows() != pixels) {
      return where + "eigenmouths have " + std::to_string(ch.basis.rows()) + " values, not " +
             std::to_string(pixels);
    }
    if (k < num_coeffs) {
      return where + std::to_string(k) + " eigenmouths, fewer than num_coeffs (" +
             std::to_string(num_coeffs) + ")";
    }
    if (k > pixels || k > num_train_crops - 1) {
      return where + std::to_string(k) + " eigenmouths, more than min(D, N - 1) = " +
             std::to_string(std::min<int64_t>(pixels, num_train_crops - 1));
    }
    if (ch.eigenvalues.size() != k) {
      return where + std::to_string(ch.eigenvalues.size()) + " eigenvalues for " +
             std::to_string(k) + " eigenmouths";
    }
    if (!ch.mean.allFinite()) return where + "the mean is not finite";
    if (!ch.basis.allFinite()) return where + "an eigenmouth is not finite";
    if (!ch.eigenvalues.allFinite()) return where + "an eigenvalue is not finite";
    for (Eigen::Index i = 0; i < k; ++i) {
      if (!(ch.eigenvalues[i] > 0.0)) {
        return where + "eigenvalue " + std::to_string(i + 1) + " is not positive";
      }
      if (i > 0 && ch.eigenvalues[i] > ch.eigenvalues[i - 1]) {
        return where + "eigenvalue " + std::to_string(i + 1) + " is larger than the one before it";
      }
      const double norm = ch.basis.col(i).cast<double>().norm();
      if (std::abs(norm - 1.0) > 1e-3) {
        err << where << "eigenmouth " << i + 1 << " has norm " << norm << ", not 1";
        return err.str();
      }
    }
    const double kept = ch.eigenvalues.sum();
    if (!std::isfinite(ch.total_variance) || ch.total_variance < kept * (1.0 - 1e-6)) {
      err << where << "total variance " << ch.total_variance << " is below the sum of the kept "
          << "eigenvalues (" << kept << ")";
      return err.str();
    }
  }
  return "";
}

// ---------------------------------------------------------------------------------------------------
// Little-endian encoding.

using binio::GetF32s;
using binio::GetF64;
using binio::GetU32;
using binio::GetU64;
using binio::PutF32s;
using binio::PutF64;
using binio::PutU32;
using binio::PutU64;

// Sizes in the file, in bytes.
constexpr size_t kFixedHeader = 8 + 4 + 4 + 4 + 4 + 8 + 4;  // magic .. attribution length
size_t ChannelBytes(int64_t pixels, int64_t k) {
  return 4 + 8 + 4 * static_cast<size_t>(pixels) + 8 * static_cast<size_t>(k) +
         4 * static_cast<size_t>(pixels) * static_cast<size_t>(k);
}

// ---------------------------------------------------------------------------------------------------
// Training.

// Eigenvalues (decreasing) and eigenvectors of the symmetric positive semi-definite matrix whose
// lower triangle is in *s (the upper triangle may be overwritten).
void DecomposePsd(PcaSolver solver, Eigen::MatrixXd* s, Eigen::VectorXd* values,
                  Eigen::MatrixXd* vectors) {
  const Eigen::Index m = s->rows();
  if (solver == PcaSolver::kAuto) {
    solver = m <= kQrSolverMaxSize ? PcaSolver::kQr : PcaSolver::kDivideAndConquer;
  }
  if (solver == PcaSolver::kDivideAndConquer) {
    // For a PSD matrix the singular values are the eigenvalues and U holds the eigenvectors (an
    // eigenvalue that rounding made slightly negative comes out as its magnitude, but it is far
    // below the negligible threshold). BDCSVD's work is mostly matrix products, hence its speed.
    s->triangularView<Eigen::StrictlyUpper>() = s->transpose();
    Eigen::BDCSVD<Eigen::MatrixXd> svd(*s, Eigen::ComputeThinU);
    if (svd.info() == Eigen::Success && svd.singularValues().allFinite() &&
        svd.matrixU().allFinite()) {
      *values = svd.singularValues();
      *vectors = svd.matrixU();
      return;
    }
    // Fall through to the QR solver, which reads the lower triangle (untouched above).
  }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(*s);
  if (es.info() != Eigen::Success) {
    throw std::runtime_error("appearance training: the eigen-decomposition did not converge");
  }
  *values = es.eigenvalues().reverse();
  *vectors = es.eigenvectors().rowwise().reverse();
}

AppearanceChannel TrainChannel(const float* crops, int64_t n, int pixels, int c,
                               const AppearanceTrainerOptions& opts) {
  Eigen::MatrixXd x = ChannelOf(crops, n, pixels, c).cast<double>();  // D x N
  const Eigen::VectorXd mean = x.rowwise().mean();
  x.colwise() -= mean;
  const double scale = 1.0 / static_cast<double>(n - 1);
  const double total_variance = x.squaredNorm() * scale;

  const bool snapshot =
      opts.method == PcaMethod::kSnapshot || (opts.method == PcaMethod::kAuto && n < pixels);
  const Eigen::Index m = snapshot ? n : pixels;
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(m, m);
  if (snapshot) {
    s.selfadjointView<Eigen::Lower>().rankUpdate(x.transpose());
  } else {
    s.selfadjointView<Eigen::Lower>().rankUpdate(x);
    x.resize(0, 0);  // only the snapshot path needs the crops again
  }
  Eigen::VectorXd values;
  Eigen::MatrixXd vectors;
  DecomposePsd(opts.solver, &s, &values, &vectors);
  s.resize(0, 0);

  // Centred crops span at most N - 1 dimensions; the rest is rounding noise.
  Eigen::Index limit = std::min<Eigen::Index>(m, n - 1);
  if (opts.max_components > 0) limit = std::min<Eigen::Index>(limit, opts.max_components);
  const double negligible = opts.min_relative_eigenvalue * std::max(values[0], 0.0);
  Eigen::Index k = 0;
  while (k < limit && values[k] > negligible && values[k] > 0.0) ++k;
  if (k < opts.num_coeffs) {
    std::ostringstream err;
    err << "appearance training: channel " << kChannelNames[c] << " has " << k
        << " non-negligible components from " << n << " crops, fewer than num_coeffs ("
        << opts.num_coeffs << "); give more (and more varied) crops or lower num_coeffs";
    throw std::runtime_error(err.str());
  }

  AppearanceChannel ch;
  ch.mean = mean.cast<float>();
  ch.eigenvalues = values.head(k) * scale;
  ch.total_variance = total_variance;
  if (snapshot) {
    // Gram eigenvector v with eigenvalue μ gives the unit eigenmouth X v / sqrt(μ); normalising
    // again only removes rounding.
    Eigen::MatrixXd basis = x * vectors.leftCols(k);
    basis.colwise().normalize();
    ch.basis = basis.cast<float>();
  } else {
    ch.basis = vectors.leftCols(k).cast<float>();
  }
  FixSigns(&ch.basis);
  return ch;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// AppearanceModel

AppearanceModel::AppearanceModel(int width, int height, int num_coeffs,
                                 std::array<AppearanceChannel, kNumChannels> channels,
                                 int64_t num_train_crops) {
  const std::string problem = ModelProblem(width, height, num_coeffs, channels, num_train_crops);
  if (!problem.empty()) throw std::invalid_argument("appearance model: " + problem);
  width_ = width;
  height_ = height;
  num_coeffs_ = num_coeffs;
  num_train_crops_ = num_train_crops;
  channels_ = std::move(channels);
}

int AppearanceModel::NumComponents(int c) const {
  return static_cast<int>(Channel(c).basis.cols());
}

const AppearanceChannel& AppearanceModel::Channel(int c) const {
  if (c < 0 || c >= kNumChannels)
    throw std::out_of_range("appearance model: no channel " + std::to_string(c));
  return channels_[c];
}

double AppearanceModel::VariancePreserved(int c) const {
  const AppearanceChannel& ch = Channel(c);
  if (IsEmpty() || !(ch.total_variance > 0.0)) return 0.0;
  return ch.eigenvalues.head(num_coeffs_).sum() / ch.total_variance;
}

double AppearanceModel::VariancePreserved() const {
  if (IsEmpty()) return 0.0;
  double kept = 0.0, total = 0.0;
  for (const AppearanceChannel& ch : channels_) {
    kept += ch.eigenvalues.head(num_coeffs_).sum();
    total += ch.total_variance;
  }
  return total > 0.0 ? kept / total : 0.0;
}

template <typename T>
Eigen::VectorXf AppearanceModel::ProjectImpl(const T* rgb) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: projecting with an empty model");
  Eigen::VectorXf feature(FeatureDim());
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels_[c];
    const Eigen::VectorXf centred = ChannelVector(rgb, PixelsPerChannel(), c) - ch.mean;
    feature.segment(c * num_coeffs_, num_coeffs_).noalias() =
        ch.basis.leftCols(num_coeffs_).transpose() * centred;
  }
  return feature;
}

Eigen::VectorXf AppearanceModel::Project(const uint8_t* rgb) const { return ProjectImpl(rgb); }
Eigen::VectorXf AppearanceModel::Project(const float* rgb) const { return ProjectImpl(rgb); }

Eigen::MatrixXf AppearanceModel::Project(const CropMatrix& crops) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: projecting with an empty model");
  if (crops.cols() != CropSize()) {
    throw std::invalid_argument("appearance model: crops have " + std::to_string(crops.cols()) +
                                " values, the model's " + std::to_string(width_) + " x " +
                                std::to_string(height_) + " crops " + std::to_string(CropSize()));
  }
  Eigen::MatrixXf features(crops.rows(), FeatureDim());
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels_[c];
    const Eigen::MatrixXf centred =
        ChannelOf(crops.data(), crops.rows(), PixelsPerChannel(), c).colwise() - ch.mean;
    features.middleCols(c * num_coeffs_, num_coeffs_).noalias() =
        centred.transpose() * ch.basis.leftCols(num_coeffs_);
  }
  return features;
}

template <typename T>
ChannelCoeffs AppearanceModel::ProjectFullImpl(const T* rgb) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: projecting with an empty model");
  ChannelCoeffs full;
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels_[c];
    const Eigen::VectorXf centred = ChannelVector(rgb, PixelsPerChannel(), c) - ch.mean;
    full[c].noalias() = ch.basis.transpose() * centred;
  }
  return full;
}

ChannelCoeffs AppearanceModel::ProjectFull(const uint8_t* rgb) const {
  return ProjectFullImpl(rgb);
}
ChannelCoeffs AppearanceModel::ProjectFull(const float* rgb) const { return ProjectFullImpl(rgb); }

Eigen::VectorXf AppearanceModel::FeatureOf(const ChannelCoeffs& full) const {
  Eigen::VectorXf feature(FeatureDim());
  for (int c = 0; c < kNumChannels; ++c) {
    if (full[c].size() < num_coeffs_) {
      throw std::invalid_argument(std::string("appearance model: channel ") + kChannelNames[c] +
                                  " has " + std::to_string(full[c].size()) +
                                  " coefficients, fewer than num_coeffs");
    }
    feature.segment(c * num_coeffs_, num_coeffs_) = full[c].head(num_coeffs_);
  }
  return feature;
}

ChannelCoeffs AppearanceModel::DetailOf(const ChannelCoeffs& full) const {
  ChannelCoeffs detail;
  for (int c = 0; c < kNumChannels; ++c) {
    if (full[c].size() != NumComponents(c)) {
      throw std::invalid_argument(std::string("appearance model: channel ") + kChannelNames[c] +
                                  " has " + std::to_string(full[c].size()) +
                                  " coefficients, not its " + std::to_string(NumComponents(c)));
    }
    detail[c] = full[c].tail(NumComponents(c) - num_coeffs_);
  }
  return detail;
}

void AppearanceModel::CheckFeature(const Eigen::VectorXf& feature,
                                   const ChannelCoeffs* detail) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: expanding with an empty model");
  if (feature.size() != FeatureDim()) {
    throw std::invalid_argument("appearance model: visual feature has " +
                                std::to_string(feature.size()) + " values, not " +
                                std::to_string(FeatureDim()));
  }
  if (!detail) return;
  for (int c = 0; c < kNumChannels; ++c) {
    const Eigen::Index want = NumComponents(c) - num_coeffs_;
    if ((*detail)[c].size() > want) {
      throw std::invalid_argument(std::string("appearance model: channel ") + kChannelNames[c] +
                                  " detail has " + std::to_string((*detail)[c].size()) +
                                  " coefficients, more than its " + std::to_string(want));
    }
  }
}

void AppearanceModel::ExpandImpl(const Eigen::VectorXf& feature, const ChannelCoeffs* detail,
                                 Eigen::MatrixXf* planes) const {
  CheckFeature(feature, detail);
  planes->resize(PixelsPerChannel(), kNumChannels);
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels_[c];
    auto plane = planes->col(c);
    plane = ch.mean;
    plane.noalias() +=
        ch.basis.leftCols(num_coeffs_) * feature.segment(c * num_coeffs_, num_coeffs_);
    if (detail && (*detail)[c].size() > 0) {
      const Eigen::Index n = (*detail)[c].size();  // the first n detail eigenmouths
      plane.noalias() += ch.basis.middleCols(num_coeffs_, n) * (*detail)[c];
    }
  }
}

void AppearanceModel::Expand(const Eigen::VectorXf& feature, const ChannelCoeffs* detail,
                             float* rgb) const {
  Eigen::MatrixXf planes;
  ExpandImpl(feature, detail, &planes);
  for (int p = 0; p < PixelsPerChannel(); ++p) {
    for (int c = 0; c < kNumChannels; ++c) rgb[kNumChannels * p + c] = planes(p, c);
  }
}

void AppearanceModel::Expand(const Eigen::VectorXf& feature, const ChannelCoeffs* detail,
                             uint8_t* rgb) const {
  Eigen::MatrixXf planes;
  ExpandImpl(feature, detail, &planes);
  for (int p = 0; p < PixelsPerChannel(); ++p) {
    for (int c = 0; c < kNumChannels; ++c) rgb[kNumChannels * p + c] = ToByte(planes(p, c));
  }
}

void AppearanceModel::AddSquaredError(const CropMatrix& crops, double* sum) const {
  for (int c = 0; c < kNumChannels; ++c) {
    const AppearanceChannel& ch = channels_[c];
    const auto original = ChannelOf(crops.data(), crops.rows(), PixelsPerChannel(), c);
    const auto basis = ch.basis.leftCols(num_coeffs_);
    const Eigen::MatrixXf coeffs = basis.transpose() * (original.colwise() - ch.mean);
    Eigen::MatrixXf rebuilt = basis * coeffs;
    rebuilt.colwise() += ch.mean;
    *sum += (rebuilt.cwiseMax(0.0f).cwiseMin(255.0f) - original).cast<double>().squaredNorm();
  }
}

double AppearanceModel::ReconstructionPsnr(const CropMatrix& crops) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: PSNR with an empty model");
  if (crops.cols() != CropSize() || crops.rows() == 0) {
    throw std::invalid_argument("appearance model: PSNR needs at least one crop of " +
                                std::to_string(CropSize()) + " values");
  }
  double sum = 0.0;
  AddSquaredError(crops, &sum);
  const double mse = sum / (static_cast<double>(crops.rows()) * CropSize());
  return mse > 0.0 ? 10.0 * std::log10(255.0 * 255.0 / mse)
                   : std::numeric_limits<double>::infinity();
}

double AppearanceModel::VariancePreservedOn(const CropMatrix& crops) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: variance with an empty model");
  if (crops.cols() != CropSize() || crops.rows() == 0) {
    throw std::invalid_argument("appearance model: variance needs at least one crop of " +
                                std::to_string(CropSize()) + " values");
  }
  const Eigen::MatrixXf feat = Project(crops);
  const int size = CropSize();
  double resid = 0.0, total = 0.0;
  std::vector<float> rec(static_cast<size_t>(size));
  for (Eigen::Index i = 0; i < crops.rows(); ++i) {
    Expand(feat.row(i).transpose(), nullptr, rec.data());
    for (int j = 0; j < size; ++j) {
      const double x = crops(i, j), mu = channels_[j % kNumChannels].mean[j / kNumChannels];
      resid += (x - rec[j]) * (x - rec[j]);
      total += (x - mu) * (x - mu);
    }
  }
  return 1.0 - resid / total;
}

double AppearanceModel::ReconstructionPsnr(const uint8_t* crops, int64_t count) const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: PSNR with an empty model");
  if (count <= 0) throw std::invalid_argument("appearance model: PSNR needs at least one crop");
  constexpr int64_t kChunk = 256;  // crops converted to float at a time
  double sum = 0.0;
  CropMatrix chunk;
  for (int64_t first = 0; first < count; first += kChunk) {
    const int64_t rows = std::min(kChunk, count - first);
    chunk =
        Eigen::Map<const Eigen::Matrix<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            crops + first * CropSize(), rows, CropSize())
            .cast<float>();
    AddSquaredError(chunk, &sum);
  }
  const double mse = sum / (static_cast<double>(count) * CropSize());
  return mse > 0.0 ? 10.0 * std::log10(255.0 * 255.0 / mse)
                   : std::numeric_limits<double>::infinity();
}

// ---------------------------------------------------------------------------------------------------
// File format

std::string AppearanceModel::Serialize() const {
  if (IsEmpty()) throw std::invalid_argument("appearance model: cannot serialise an empty model");
  if (attribution_.size() > kMaxAttribution) {
    throw std::invalid_argument("appearance model: attribution longer than " +
                                std::to_string(kMaxAttribution) + " bytes");
  }
  size_t size = kFixedHeader + attribution_.size() + 8;
  for (int c = 0; c < kNumChannels; ++c) size += ChannelBytes(PixelsPerChannel(), NumComponents(c));
  std::string s;
  s.reserve(size);
  s.append(kMagic, sizeof(kMagic));
  PutU32(&s, kFormatVersion);
  PutU32(&s, static_cast<uint32_t>(width_));
  PutU32(&s, static_cast<uint32_t>(height_));
  PutU32(&s, static_cast<uint32_t>(num_coeffs_));
  PutU64(&s, static_cast<uint64_t>(num_train_crops_));
  PutU32(&s, static_cast<uint32_t>(attribution_.size()));
  s += attribution_;
  for (const AppearanceChannel& ch : channels_) {
    PutU32(&s, static_cast<uint32_t>(ch.basis.cols()));
    PutF64(&s, ch.total_variance);
    PutF32s(&s, ch.mean.data(), ch.mean.size());
    for (Eigen::Index i = 0; i < ch.eigenvalues.size(); ++i) PutF64(&s, ch.eigenvalues[i]);
    PutF32s(&s, ch.basis.data(), ch.basis.size());  // column-major: eigenmouth by eigenmouth
  }
  PutU64(&s, Fnv1a64(s.data(), s.size()));
  return s;
}

size_t AppearanceModel::HeaderSize() { return kFixedHeader; }

int AppearanceModel::FeatureDimOf(const std::string& head, const std::string& name) {
  const auto* p = reinterpret_cast<const unsigned char*>(head.data());
  if (head.size() < sizeof(kMagic) || std::memcmp(p, kMagic, sizeof(kMagic)) != 0) {
    throw std::runtime_error(name + ": not an appearance model (no CHMMAPP1 magic at the start)");
  }
  if (head.size() < kFixedHeader) throw std::runtime_error(name + ": truncated header");
  if (GetU32(p + 8) != kFormatVersion) {
    throw std::runtime_error(name + ": format version " + std::to_string(GetU32(p + 8)) +
                             " is not supported (this build reads " +
                             std::to_string(kFormatVersion) + ")");
  }
  const uint64_t pixels = uint64_t{GetU32(p + 12)} * GetU32(p + 16);
  const uint32_t num_coeffs = GetU32(p + 20);
  if (pixels < 1 || pixels > kMaxPixels || num_coeffs < 1 || num_coeffs > pixels) {
    throw std::runtime_error(name + ": sizes out of range");
  }
  return kNumChannels * static_cast<int>(num_coeffs);
}

AppearanceModel AppearanceModel::Parse(const std::string& bytes, const std::string& name) {
  auto fail = [&name](const std::string& why) { return std::runtime_error(name + ": " + why); };
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t size = bytes.size();
  if (size < sizeof(kMagic) || std::memcmp(p, kMagic, sizeof(kMagic)) != 0) {
    throw fail("not an appearance model (no CHMMAPP1 magic at the start)");
  }
  if (size < kFixedHeader) {
    throw fail("truncated: " + std::to_string(size) + " bytes, shorter than the " +
               std::to_string(kFixedHeader) + "-byte header");
  }
  const uint32_t version = GetU32(p + 8);
  if (version != kFormatVersion) {
    throw fail("format version " + std::to_string(version) +
               " is not supported (this build reads " + std::to_string(kFormatVersion) + ")");
  }
  const uint32_t width = GetU32(p + 12);
  const uint32_t height = GetU32(p + 16);
  const uint32_t num_coeffs = GetU32(p + 20);
  const uint64_t num_train = GetU64(p + 24);
  const uint32_t attribution_bytes = GetU32(p + 32);
  if (width < 1 || width > kMaxSide || height < 1 || height > kMaxSide ||
      int64_t{width} * height > kMaxPixels) {
    throw fail("crop size " + std::to_string(width) + " x " + std::to_string(height) +
               " is out of range");
  }
  const int64_t pixels = int64_t{width} * height;
  if (num_train < 2 || num_train > (uint64_t{1} << 40)) {
    throw fail("training crop count " + std::to_string(num_train) + " is out of range");
  }
  if (num_coeffs < 1 || num_coeffs > pixels) {
    throw fail("num_coeffs " + std::to_string(num_coeffs) + " is outside 1.." +
               std::to_string(pixels));
  }
  if (attribution_bytes > kMaxAttribution || kFixedHeader + attribution_bytes > size) {
    throw fail("attribution length " + std::to_string(attribution_bytes) +
               " runs past the end of the file (" + std::to_string(size) + " bytes)");
  }

  // Walk the channels' component counts to find the length the header implies.
  uint32_t k[kNumChannels];
  size_t at = kFixedHeader + attribution_bytes;
  for (int c = 0; c < kNumChannels; ++c) {
    if (at + 4 > size) {
      throw fail(std::string("truncated in channel ") + kChannelNames[c] + "'s header (offset " +
                 std::to_string(at) + " of " + std::to_string(size) + " bytes)");
    }
    k[c] = GetU32(p + at);
    const uint64_t max_k = std::min<uint64_t>(pixels, num_train - 1);
    if (k[c] < num_coeffs || k[c] > max_k) {
      throw fail(std::string("channel ") + kChannelNames[c] + " claims " + std::to_string(k[c]) +
                 " eigenmouths, outside num_coeffs.." + std::to_string(max_k));
    }
    at += ChannelBytes(pixels, k[c]);
    if (at > size) {
      throw fail("truncated: channel " + std::string(kChannelNames[c]) + " with " +
                 std::to_string(k[c]) + " eigenmouths of " + std::to_string(width) + " x " +
                 std::to_string(height) + " ends at byte " + std::to_string(at) +
                 ", but the file has " + std::to_string(size));
    }
  }
  if (at + 8 != size) {
    throw fail(at + 8 > size ? "truncated: the checksum is missing"
                             : std::to_string(size - at - 8) +
                                   " unexpected bytes after the checksum position (the header "
                                   "implies " +
                                   std::to_string(at + 8) + " bytes)");
  }
  const uint64_t stored = GetU64(p + at);
  const uint64_t computed = Fnv1a64(bytes.data(), at);
  if (stored != computed) {
    std::ostringstream err;
    err << "checksum mismatch (stored " << std::hex << stored << ", computed " << computed
        << "): the file is damaged";
    throw fail(err.str());
  }

  std::array<AppearanceChannel, kNumChannels> channels;
  at = kFixedHeader;
  std::string attribution(bytes.data() + at, attribution_bytes);
  at += attribution_bytes;
  for (int c = 0; c < kNumChannels; ++c) {
    AppearanceChannel& ch = channels[c];
    at += 4;
    ch.total_variance = GetF64(p + at);
    at += 8;
    ch.mean.resize(pixels);
    GetF32s(p + at, ch.mean.data(), pixels);
    at += 4 * pixels;
    ch.eigenvalues.resize(k[c]);
    for (uint32_t i = 0; i < k[c]; ++i, at += 8) ch.eigenvalues[i] = GetF64(p + at);
    ch.basis.resize(pixels, k[c]);
    GetF32s(p + at, ch.basis.data(), ch.basis.size());
    at += 4 * static_cast<size_t>(ch.basis.size());
  }
  const std::string problem =
      ModelProblem(static_cast<int>(width), static_cast<int>(height), static_cast<int>(num_coeffs),
                   channels, static_cast<int64_t>(num_train));
  if (!problem.empty()) throw fail(problem);
  AppearanceModel model(static_cast<int>(width), static_cast<int>(height),
                        static_cast<int>(num_coeffs), std::move(channels),
                        static_cast<int64_t>(num_train));
  model.attribution_ = std::move(attribution);
  return model;
}

void AppearanceModel::Save(const std::string& path) const {
  std::string bytes;
  try {
    bytes = Serialize();
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  WriteFileAtomic(path, bytes);
}

AppearanceModel AppearanceModel::Load(const std::string& path) {
  return Parse(ReadFileBytes(path), path);
}

// ---------------------------------------------------------------------------------------------------
// AppearanceTrainerOptions, AppearanceTrainer

std::string AppearanceTrainerOptions::Validate() const {
  std::ostringstream err;
  if (num_coeffs < 1) {
    err << "num-coeffs " << num_coeffs << " is below 1";
  } else if (!(min_relative_eigenvalue >= 0.0 && min_relative_eigenvalue < 1.0)) {
    err << "min-relative-eigenvalue " << min_relative_eigenvalue << " is outside [0, 1)";
  } else if (max_components < 0 || (max_components > 0 && max_components < num_coeffs)) {
    err << "max-components " << max_components << " must be 0 (all) or at least num-coeffs ("
        << num_coeffs << ")";
  } else if (num_threads < 0) {
    err << "num-threads " << num_threads << " is negative";
  }
  return err.str();
}

AppearanceTrainer::AppearanceTrainer(int width, int height) : width_(width), height_(height) {
  if (width < 1 || width > kMaxSide || height < 1 || height > kMaxSide ||
      int64_t{width} * height > kMaxPixels) {
    throw std::invalid_argument("appearance trainer: crop size " + std::to_string(width) + " x " +
                                std::to_string(height) + " is out of range");
  }
}

int64_t AppearanceTrainer::NumCrops() const {
  return static_cast<int64_t>(crops_.size() / static_cast<size_t>(CropSize()));
}

void AppearanceTrainer::AcceptCrop(const uint8_t* rgb) {
  crops_.insert(crops_.end(), rgb, rgb + CropSize());
}

void AppearanceTrainer::AcceptCrop(const float* rgb) {
  crops_.insert(crops_.end(), rgb, rgb + CropSize());
}

void AppearanceTrainer::AcceptCrops(const CropMatrix& crops) {
  if (crops.rows() == 0) return;
  if (crops.cols() != CropSize()) {
    throw std::invalid_argument("appearance trainer: crops have " + std::to_string(crops.cols()) +
                                " values, not " + std::to_string(CropSize()));
  }
  crops_.insert(crops_.end(), crops.data(), crops.data() + crops.size());
}

AppearanceModel AppearanceTrainer::Train(const AppearanceTrainerOptions& opts) const {
  const std::string problem = opts.Validate();
  if (!problem.empty()) throw std::invalid_argument("appearance trainer: " + problem);
  const int64_t n = NumCrops();
  if (n < 2) {
    throw std::runtime_error("appearance training needs at least 2 crops, got " +
                             std::to_string(n));
  }
  const int pixels = width_ * height_;
  std::array<AppearanceChannel, kNumChannels> channels;
  int threads = opts.num_threads > 0 ? opts.num_threads
                                     : static_cast<int>(std::thread::hardware_concurrency());
  threads = std::clamp(threads, 1, kNumChannels);
  if (threads == 1) {
    for (int c = 0; c < kNumChannels; ++c)
      channels[c] = TrainChannel(crops_.data(), n, pixels, c, opts);
  } else {
    // Workers take channels in order; get() rethrows the first failure, and the futures'
    // destructors wait for any worker still running.
    std::atomic<int> next{0};
    auto work = [&] {
      for (int c = next++; c < kNumChannels; c = next++) {
        try {
          channels[c] = TrainChannel(crops_.data(), n, pixels, c, opts);
        } catch (...) {
          next = kNumChannels;  // the others stop after their current channel
          throw;
        }
      }
    };
    std::vector<std::future<void>> running;
    for (int t = 0; t < threads; ++t) running.push_back(std::async(std::launch::async, work));
    for (std::future<void>& f : running) f.get();
  }
  return AppearanceModel(width_, height_, opts.num_coeffs, std::move(channels), n);
}

}  // namespace chmm
