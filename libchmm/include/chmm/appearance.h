// Eigenmouths: the appearance model of the paper's visual front end (Sec. 5, Eq. 12-13, Fig. 8) and
// the PCA expansion of the facial animation unit (Sec. 6.1, Eq. 14-16).
//
// Vocabulary:
//   crop          one normalised mouth image of the model's fixed size W x H: row-major, RGB
//                 interleaved, pixel (x, y) channel c at [3 * (y * W + x) + c]; uint8 (0..255) or
//                 float on the same 0..255 scale. A batch of crops is a CropMatrix, one crop a row.
//   channel       R, G or B (0, 1, 2). Each is modelled on its own, as in the paper: its D = W * H
//                 values, in row-major pixel order, are one D-vector I.
//   mean          Ī, the channel's mean over the training crops.
//   eigenmouth    a_i, a unit D-vector: the i-th principal axis of a channel (Fig. 8), with
//                 eigenvalue λ_i, the training crops' variance along it (normalised by N - 1).
//                 Eigenmouths are sorted by decreasing eigenvalue; each one's largest-magnitude
//                 element is positive, so the sign of a basis (and of every coefficient) is fixed.
//   basis         A = [a_1 .. a_K], D x K per channel: every eigenmouth whose eigenvalue is not
//                 negligible (K <= min(N - 1, D) for N training crops). All of them are kept for
//                 the performance refinement (Eq. 14-16), not just the ones in the visual feature.
//   coefficients  g = A^T (I - Ī) (Eq. 13). "Full" coefficients are all K of a channel; g^r are the
//                 first num_coeffs (r = 1..30 in the paper), the detail coefficients g^d the rest
//                 (d = 31..K).
//   visual feature  o^v = [g^r of R, g^r of G, g^r of B]: 3 * num_coeffs values (90 by default),
//   the
//                 vector the AV models see.
//   total variance  the trace of a channel's covariance: the sum of all its eigenvalues, kept ones
//                 or not. Variance preserved = (λ_1 + .. + λ_r) / total variance (96.7% in Fig. 8).
//
// The model (AppearanceModel) is separate from its training (AppearanceTrainer + options); the
// trainer keeps the crops it is given and computes the PCA in double precision.
#pragma once

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace chmm {

constexpr int kNumChannels = 3;  // R, G, B

// Crops one a row: 3 * W * H floats each, interleaved RGB on the 0..255 scale.
using CropMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
// Per-channel coefficient vectors (full coefficients, or detail coefficients), indexed by channel.
using ChannelCoeffs = std::array<Eigen::VectorXf, kNumChannels>;

// One channel of the model.
struct AppearanceChannel {
  Eigen::VectorXf mean;         // Ī: D values
  Eigen::VectorXd eigenvalues;  // λ_1 >= .. >= λ_K > 0
  Eigen::MatrixXf basis;        // A: D x K, column i is eigenmouth i + 1
  double total_variance = 0.0;  // sum of every eigenvalue, including those not kept
};

class AppearanceModel {
 public:
  AppearanceModel() = default;  // empty: IsEmpty() is true, and only Load or assignment helps
  // Checks every part (sizes, finite values, eigenvalues positive and non-increasing, unit-norm
  // eigenmouths, num_coeffs <= K in every channel) and throws std::invalid_argument if one is
  // wrong.
  AppearanceModel(int width, int height, int num_coeffs,
                  std::array<AppearanceChannel, kNumChannels> channels, int64_t num_train_crops);

  bool IsEmpty() const { return width_ == 0; }
  int Width() const { return width_; }
  int Height() const { return height_; }
  int PixelsPerChannel() const { return width_ * height_; }         // D
  int CropSize() const { return kNumChannels * width_ * height_; }  // values in one crop
  int NumCoeffs() const { return num_coeffs_; }                     // r, per channel
  int FeatureDim() const { return kNumChannels * num_coeffs_; }     // 90 by default
  int NumComponents(int c) const;                                   // K of channel c
  int64_t NumTrainCrops() const { return num_train_crops_; }
  const AppearanceChannel& Channel(int c) const;

  // Free text saved with the model: the data's licence notice. Models made from GRID carry
  // chmm::kGridAttribution (corpus.h); the caller sets it.
  const std::string& attribution() const { return attribution_; }
  void set_attribution(const std::string& text) { attribution_ = text; }

  // Share of channel c's total variance in its first NumCoeffs() eigenmouths, and the same over the
  // three channels together (sum of their kept-in-feature eigenvalues over the sum of their
  // totals).
  double VariancePreserved(int c) const;
  double VariancePreserved() const;

  // Eq. 13: the visual feature of one crop (CropSize() values), FeatureDim() values.
  Eigen::VectorXf Project(const uint8_t* rgb) const;
  Eigen::VectorXf Project(const float* rgb) const;
  // Visual features of many crops: rows = crops, FeatureDim() columns. One matrix product a
  // channel.
  Eigen::MatrixXf Project(const CropMatrix& crops) const;
  // Full coefficients of one crop: NumComponents(c) values for channel c (Eq. 14's g = [g^r, g^d]).
  ChannelCoeffs ProjectFull(const uint8_t* rgb) const;
  ChannelCoeffs ProjectFull(const float* rgb) const;
  // The two parts of full coefficients: the visual feature (g^r of each channel, concatenated) and
  // the detail coefficients g^d of each channel.
  Eigen::VectorXf FeatureOf(const ChannelCoeffs& full) const;
  ChannelCoeffs DetailOf(const ChannelCoeffs& full) const;

  // Eq. 12 (detail == nullptr) and Eq. 16: the crop Ī + A~ g^r (+ the remaining eigenmouths times
  // g^d) for a visual feature of FeatureDim() values. detail[c] holds the first n detail
  // coefficients of channel c, 0 <= n <= NumComponents(c) - NumCoeffs() (the eigenmouths after
  // those are left out: their coefficients count as 0). Writes CropSize() values: floats as computed,
  // or uint8 rounded and clamped to 0..255. Throws std::invalid_argument on a size mismatch.
  void Expand(const Eigen::VectorXf& feature, const ChannelCoeffs* detail, float* rgb) const;
  void Expand(const Eigen::VectorXf& feature, const ChannelCoeffs* detail, uint8_t* rgb) const;

  // PSNR in dB (peak 255) of the crops against their reconstruction from the visual feature alone
  // (Eq. 13 then Eq. 12, clamped to 0..255, not rounded), over every value of every crop; +infinity
  // when they are identical. `count` crops of CropSize() bytes, one after another.
  double ReconstructionPsnr(const uint8_t* crops, int64_t count) const;
  double ReconstructionPsnr(const CropMatrix& crops) const;
  // Variance preserved on these crops (held-out ones, say): 1 - (energy of the crops less their
  // reconstruction from the visual feature, Eq. 13 then Eq. 12, not clamped) / (energy of the
  // crops about the model's mean), summed over every value in double.
  double VariancePreservedOn(const CropMatrix& crops) const;

  // Binary file, little-endian, version 1:
  //   "CHMMAPP1"  u32 version  u32 W  u32 H  u32 num_coeffs  u64 training crops
  //   u32 attribution bytes, then the bytes
  //   per channel R, G, B: u32 K, f64 total variance, f32 mean[D], f64 eigenvalues[K],
  //                        f32 basis[D * K] (eigenmouth 1's D values, then eigenmouth 2's, ...)
  //   u64 FNV-1a (64-bit) of every byte before it
  std::string Serialize() const;
  // Checks every field and the checksum; throws std::runtime_error("<name>: <reason>").
  static AppearanceModel Parse(const std::string& bytes, const std::string& name);
  // FeatureDim() of the model whose file starts with `head` (at least HeaderSize() bytes), from
  // the header alone: for a program that needs the dimension and not the eigenmouths. Checks the
  // magic, the version and the sizes, not the checksum; throws like Parse.
  static int FeatureDimOf(const std::string& head, const std::string& name);
  static size_t HeaderSize();
  void Save(
      const std::string& path) const;  // atomically (WriteFileAtomic); throws std::runtime_error
  static AppearanceModel Load(const std::string& path);

 private:
  void CheckFeature(const Eigen::VectorXf& feature, const ChannelCoeffs* detail) const;
  template <typename T>
  Eigen::VectorXf ProjectImpl(const T* rgb) const;
  template <typename T>
  ChannelCoeffs ProjectFullImpl(const T* rgb) const;
  void ExpandImpl(const Eigen::VectorXf& feature, const ChannelCoeffs* detail,
                  Eigen::MatrixXf* planes) const;
  void AddSquaredError(const CropMatrix& crops, double* sum) const;

  int width_ = 0;
  int height_ = 0;
  int num_coeffs_ = 0;
  int64_t num_train_crops_ = 0;
  std::array<AppearanceChannel, kNumChannels> channels_;
  std::string attribution_;
};

// How the eigen-decomposition is done. Both methods give the same eigenmouths (the covariance
// path's directly, the snapshot path's through A = X V Λ^-1/2); the trainer picks the smaller
// matrix.
enum class PcaMethod {
  kAuto,        // kSnapshot when N < D, else kCovariance
  kSnapshot,    // the N x N Gram matrix (X - μ)^T (X - μ) (Sirovich's snapshot method)
  kCovariance,  // the D x D matrix (X - μ)(X - μ)^T
};
enum class PcaSolver {
  kAuto,              // kQr up to 500 x 500, kDivideAndConquer above
  kQr,                // Eigen::SelfAdjointEigenSolver (tridiagonal QR)
  kDivideAndConquer,  // Eigen::BDCSVD of the (positive semi-definite) matrix: the same vectors,
                      // 1.25 times as fast at 1200 x 1200 and 1.9 times at 2560 x 2560
};

struct AppearanceTrainerOptions {
  int num_coeffs = 30;  // r: eigenmouths per channel in the visual feature (Sec. 5)
  // An eigenvalue below this fraction of the channel's largest is negligible (rounding noise, or
  // the null space of the centred crops); its eigenmouth is not kept. Real 8-bit crops sit far
  // above it.
  double min_relative_eigenvalue = 1e-9;
  int max_components = 0;  // cap on K per channel (smaller files); 0 = every non-negligible one
  PcaMethod method = PcaMethod::kAuto;
  PcaSolver solver = PcaSolver::kAuto;
  // Channels are independent and are trained in parallel, up to 3 at a time. Each one in flight
  // holds a few m x m double matrices (m = min(N, D)), plus the D x N centred crops on the snapshot
  // path: about 0.5 GB for 3000 crops of 64 x 40. 0 = as many threads as the hardware has.
  int num_threads = 3;

  // Returns an empty string when the options are usable, else a one-line reason.
  std::string Validate() const;
};

// Collects training crops (kept as floats: 12 bytes a pixel, 92 MB for 3000 crops of 64 x 40) and
// computes the model from them.
class AppearanceTrainer {
 public:
  AppearanceTrainer(int width, int height);  // throws std::invalid_argument on a bad size

  int Width() const { return width_; }
  int Height() const { return height_; }
  int CropSize() const { return kNumChannels * width_ * height_; }
  int64_t NumCrops() const;

  void AcceptCrop(const uint8_t* rgb);  // CropSize() values
  void AcceptCrop(const float* rgb);
  void AcceptCrops(const CropMatrix& crops);  // rows = crops; throws std::invalid_argument on width

  // The PCA of every crop accepted so far. Throws std::invalid_argument on bad options and
  // std::runtime_error when the crops cannot give the model asked for (fewer than 2, or a channel
  // with fewer non-negligible components than num_coeffs).
  AppearanceModel Train(const AppearanceTrainerOptions& opts) const;

 private:
  int width_;
  int height_;
  std::vector<float> crops_;  // NumCrops() x CropSize(), as accepted
};

}  // namespace chmm
