// The facial animation unit's mouth synthesis (the paper's Sec. 6, 6.1, Eq. 14-16): predicted
// visual parameters in, mouth images out.
//
// Vocabulary:
//   smoothing     the 3-frame moving average over the visual parameters at the video rate, centred
//                 (frame k averages k-1, k, k+1; the first and last frames average the two they
//                 have), to remove jitter (Sec. 6).
//   typical mouths  about 500 training mouths chosen to cover the visual-feature space (k-means++
//                 seeding, then Lloyd iterations; each centre replaced by the training mouth
//                 nearest it), each kept with its visual feature g^r and its detail coefficients
//                 g^d (the first `detail` coefficients after g^r, per channel).
//   refinement    Eq. 14-16: the predicted g^r expanded together with the detail coefficients g^d
//                 of the typical mouth whose g^r is nearest (Euclidean), which restores the fine
//                 texture (teeth, tongue, lip edges) PCA truncation loses.
//   sensor noise  zero-mean Gaussian noise added to every pixel, one standard deviation a
//                 channel, estimated from the training images as probabilistic PCA's
//                 maximum-likelihood noise variance: the channel's total variance less its leading
//                 q eigenvalues, over the D - q other directions, q being the components the
//                 renderer reproduces (the visual feature's, plus the typical mouths' detail when
//                 refining). The texture rendering cannot reproduce comes back as noise of the
//                 same energy.
//   rendering     PCA expansion (Eq. 12, or 16 with refinement), noise, rounding and clamping to
//                 0..255: an RGB crop of the appearance model's W x H.
#pragma once

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "chmm/appearance.h"

namespace chmm {

class TypicalMouths {
 public:
  TypicalMouths() = default;
  // From training crops (`count` crops of model.CropSize() bytes): at most `k` typical mouths,
  // `detail` detail coefficients a channel (fewer if a channel has fewer components). Deterministic
  // for a given seed. Throws std::invalid_argument on an empty model or no crops.
  static TypicalMouths Select(const AppearanceModel& model, const uint8_t* crops, int64_t count,
                              int k = 500, int detail = 200, uint32_t seed = 1);

  int size() const { return static_cast<int>(features_.rows()); }
  bool empty() const { return features_.rows() == 0; }
  int FeatureDim() const { return static_cast<int>(features_.cols()); }
  int Detail() const { return detail_; }
  // The index of the typical mouth whose visual feature is nearest `feature`.
  int Nearest(const Eigen::VectorXf& feature) const;
  // Its detail coefficients per channel, as AppearanceModel::Expand takes them: the first
  // min(Detail(), NumComponents(c) - NumCoeffs()) of channel c (the rest count as 0).
  ChannelCoeffs DetailFor(int index, const AppearanceModel& model) const;
  const Eigen::MatrixXf& features() const { return features_; }

  // Binary: "CHMMTYP1", u32 count, u32 feature dim, u32 detail, count x (feature dim + 3 detail)
  // f32, FNV-1a checksum. Parse throws std::runtime_error naming `name`.
  std::string Serialize() const;
  static TypicalMouths Parse(const std::string& bytes, const std::string& name);

 private:
  int detail_ = 0;
  Eigen::MatrixXf features_;                           // count x FeatureDim()
  std::array<Eigen::MatrixXf, kNumChannels> details_;  // per channel: count x detail_
};

// The per-channel standard deviation of the sensor noise beyond the first `components`
// eigenmouths, from the model's eigenvalues and total variance (see above).
std::array<double, kNumChannels> SensorNoiseSigma(const AppearanceModel& model, int components);

struct MouthRenderOptions {
  bool smooth = true;
  bool refine = true;  // needs typical mouths; without them, rendering is Eq. 12 alone
  bool noise = true;
  uint32_t seed = 1;  // the noise's; the same seed gives the same frames
};

// Renders mouths frame by frame for a stream (what pcamouth wraps). Smoothing needs the next
// frame, so a frame comes out one frame late: Push() returns the frames that became ready, Finish()
// the last one.
class MouthRenderer {
 public:
  // The models must outlive the renderer. typical may be empty (no refinement). Throws
  // std::invalid_argument on an empty appearance model or typical mouths of another dimension.
  MouthRenderer(const AppearanceModel& model, const TypicalMouths& typical,
                const MouthRenderOptions& opts);

  // One frame of visual parameters (model.FeatureDim() values, finite). Appends the crops that
  // became ready (model.CropSize() bytes each) to *out; returns how many.
  int Push(const float* feature, std::vector<uint8_t>* out);
  // The end of a run: the frame smoothing held back comes out. The noise carries on (a run after a
  // gap continues the same noise sequence).
  int Finish(std::vector<uint8_t>* out);
  // Drops the held frame and starts the noise again from the seed (a flush: what follows is what
  // a new renderer would give).
  void Reset();
  // Frames of delay between Push and its crop: 1 when smoothing, else 0.
  int Delay() const { return opts_.smooth ? 1 : 0; }
  // One frame, without smoothing or state: expansion (+ refinement) + noise from `rng`.
  void RenderOne(const Eigen::VectorXf& feature, std::mt19937* rng, uint8_t* rgb) const;

 private:
  void Emit(const Eigen::VectorXf& feature, std::vector<uint8_t>* out);
  const AppearanceModel& model_;
  const TypicalMouths& typical_;
  MouthRenderOptions opts_;
  std::array<double, kNumChannels> sigma_{};
  std::mt19937 rng_;
  std::vector<Eigen::VectorXf> window_;  // the last frames not yet emitted (smoothing)
};

}  // namespace chmm
