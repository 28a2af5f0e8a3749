// Jaw selection (Xie & Liu 2007, Sec. 6.2): "the jaw downward action is approximately in proportion
// to the energy term of the acoustic signal", so each synthesized mouth gets a lower-face image
// from a set of jaw candidates taken from training frames, chosen by the frame's audio energy. The
// mouth is cloned into the candidate, and the mouth-and-jaw patch is what poissonblend stitches
// into the background face. Without it only the mouth moves, and the face below it looks frozen.
//
// Vocabulary:
//   patch        the lower face in the mouth crop's frame (CropSpec: eye line horizontal, the mouth
//                centre fixed, the same pixels per face unit), widened and extended down to below
//                the chin. The mouth crop is the rectangle (mouth_x, mouth_y, crop w, crop h) in
//                it.
//   opening      how far the chin (landmark 8) is below the eyes-and-nose anchor, in face units,
//                minus the same sentence's 5th percentile: the jaw's drop from closed.
//   energy       the MFCC's energy term E (natural log of the frame energy, mfcc.h) averaged over
//   the
//                audio frames of one video frame.
//   relative energy  energy minus the speech peak: the sentence's maximum in training; in a stream,
//                a running peak that follows a louder voice at once and a quieter one slowly, so
//                the input's gain does not move the jaw.
//   proportion   opening = intercept + slope * relative energy, fitted by least squares on the
//                training frames (the paper's proportion, with an offset for silence).
//   mask         the patch pixels that are cloned: the face below the nose (inside the jaw line, 2
//                to 14, closed along the nostrils 31 to 35; the candidates' mean outline), moved
//                out below (the seam beyond the lowest candidate's chin) and in at the sides and
//                the top (the seam on skin), and the mouth crop's ellipse.
//
// No OpenCV here: the patches come in as pixels (mouth_tracker.h's ExtractJawPatch cuts them).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace chmm {

struct JawPatchSpec {
  int width = 96;  // patch pixels
  int height = 104;
  int mouth_x = 16;  // the mouth crop's top-left corner in the patch
  int mouth_y = 12;
  // Empty when the spec holds a crop_width x crop_height mouth, else a one-line reason.
  std::string Validate(int crop_width, int crop_height) const;
};

// One training frame offered as a candidate.
struct JawSample {
  float energy_rel = 0.0f;  // relative energy
  float opening = 0.0f;     // face units (above)
  float angle_rad = 0.0f;   // head roll: near-frontal frames make the candidates
  // The lower-face outline in patch pixels: jaw landmarks 2..14 then nostrils 35..31.
  std::vector<float> outline_xy;
  // The patch, spec.width x spec.height packed RGB; may be empty for a frame that only feeds the
  // fit (then it is never a candidate).
  std::vector<uint8_t> rgb;
};

struct JawBuildOptions {
  int candidates = 12;                // openings at evenly spaced quantiles, 2 % to 98 %
  double max_angle_rad = 0.06;        // candidates are taken from frames with |roll| below this
  double margin_units = 0.12;         // the mask beyond the chin, face units
  double inset_units = 0.08;          // ... and inside the face's sides and below the nose
  double max_half_width_units = 0.7;  // ... and at most this far left or right of the mouth
  // A candidate's own face must cover this share of the mask above its chin (a turned head
  // shows the training video's background there).
  double min_coverage = 0.995;
  double face_units_per_pixel = 1.4 / 64;  // the patch's scale (CropSpec's)
  int crop_width = 64, crop_height = 40;   // the mouth crop in the patch
  int ellipse_margin = 2;                  // the mouth ellipse, in from the crop's edge
};

class JawCandidates {
 public:
  JawCandidates() = default;
  // From training frames. Throws std::invalid_argument when there are fewer than 2 samples with
  // patches or the spec does not hold the crop.
  static JawCandidates Build(const JawPatchSpec& spec, const std::vector<JawSample>& samples,
                             const JawBuildOptions& opts = {});

  int size() const { return static_cast<int>(openings_.size()); }
  bool empty() const { return openings_.empty(); }
  const JawPatchSpec& spec() const { return spec_; }
  int CropWidth() const { return crop_width_; }
  int CropHeight() const { return crop_height_; }
  double slope() const { return slope_; }
  double intercept() const { return intercept_; }
  // The mean of the training sentences' energy peaks: where a stream's running peak starts.
  double typical_peak() const { return typical_peak_; }
  void set_typical_peak(double peak);
  float opening(int i) const { return openings_[i]; }
  // Candidate i's patch (packed RGB) and the common mask (spec.width x spec.height, 0 or 255).
  const uint8_t* Rgb(int i) const;
  const std::vector<uint8_t>& mask() const { return mask_; }
  // The mouth crop's blending ellipse inside the patch (0 or 255), used to clone the mouth in.
  const std::vector<uint8_t>& mouth_mask() const { return mouth_mask_; }

  double PredictOpening(double energy_rel) const { return intercept_ + slope_ * energy_rel; }
  // The candidate whose opening is nearest `opening` (the first on a tie).
  int Nearest(double opening) const;

  // Binary "CHMMJAW1": spec (4 u32), crop size (2 u32), count, slope, intercept, peak (f64),
  // openings (f32), mask, mouth mask, count patches; FNV-1a checksum. Parse throws
  // std::runtime_error naming `name`.
  std::string Serialize() const;
  static JawCandidates Parse(const std::string& bytes, const std::string& name);

 private:
  JawPatchSpec spec_;
  int crop_width_ = 0, crop_height_ = 0;
  double slope_ = 0.0, intercept_ = 0.0, typical_peak_ = 0.0;
  std::vector<float> openings_;  // ascending
  std::vector<uint8_t> rgb_;     // size() patches
  std::vector<uint8_t> mask_, mouth_mask_;
};

// Outlines: closed polygons as x0 y0 x1 y1 ... (the lower face of the mask above, and the
// background's face that poissonblend cuts it to). InsideOutline: the even-odd rule.
bool InsideOutline(const std::vector<double>& xy, double x, double y);
// The outline moved along the rays from its centroid: out by `down` straight below it and in by
// `in` at the sides and above, blended by the ray's direction (down x ny^2 - in x (1 - ny^2) for a
// ray pointing down by ny > 0, -in otherwise); a vertex never crosses the centroid.
std::vector<double> ReshapeOutline(const std::vector<double>& xy, double down, double in);

// The energy at another frame rate: out[k] is the mean of energy_100hz over the five audio frames
// centred on audio frame factor * k (4 for 25 Hz video, 1 for 100 Hz), clipped to the sequence.
std::vector<float> EnergyAtRate(const std::vector<float>& energy_100hz, int64_t frames, int factor);

// The per-sentence quantities of the training frames: relative energy against the sentence's peak,
// openings against its 5th percentile. energy and chin_drop have one value per video frame.
void RelativeToSentence(const std::vector<float>& energy, const std::vector<float>& chin_drop,
                        std::vector<float>* energy_rel, std::vector<float>* opening, float* peak);

// The stream's side: relative energy against a running peak, then the proportion.
class JawSelector {
 public:
  // The peak falls by `decay_per_frame` (log-energy units) a frame when the voice is quieter.
  explicit JawSelector(const JawCandidates& jaw, double decay_per_frame = 0.02);
  // The candidate for a frame of this energy.
  int Next(double energy);
  void Reset();
  double peak() const { return peak_; }

 private:
  const JawCandidates& jaw_;
  double decay_;
  double peak_;
};

// The mouth cloned into a candidate (Poisson, the mouth's ellipse as the mask): the patch's RGBA,
// alpha the mask. One per stream; not thread-safe.
class JawCompositor {
 public:
  explicit JawCompositor(const JawCandidates& jaw);
  ~JawCompositor();
  JawCompositor(const JawCompositor&) = delete;
  JawCompositor& operator=(const JawCompositor&) = delete;
  // mouth: CropWidth() x CropHeight() packed RGB. out: spec.width x spec.height RGBA, rows
  // out_stride bytes apart.
  void Compose(int candidate, const uint8_t* mouth, uint8_t* out, int out_stride);

 private:
  struct Impl;
  Impl* impl_;
};

}  // namespace chmm
