// Audio features in, visual parameters out, for input of any length (what the chmmconvert element
// wraps): recognition, then the A/V conversion of the paper's Fig. 6, segment by segment.
//
// Vocabulary:
//   segment     the frames converted together. Frames are buffered until `max_segment` of them
//               wait (or the input ends); the recogniser then runs over the buffer, and the buffer
//               is cut in the middle of its last pause (a recognised SIL of at least `min_pause`
//               frames) that leaves at least `min_segment` frames before it. Without such a pause
//               the cut is in the middle of the longest SIL (of those that leave min_segment
//               frames, if any do), or, with no SIL at all, at the end of the buffer (a hard cut,
//               the one place a seam can show). Frames after the cut wait for the next segment.
//               Memory and latency are bounded by `max_segment`; segments meet inside a silence,
//               where both sides are the closed mouth of SIL, so no seam shows.
//   latency     a frame can wait for max_segment - 1 more frames before its segment is converted.
//   result      per segment: the visual parameters (100 Hz), per-frame viseme posteriors (the
//               visual chain's state occupation summed per viseme, a confidence), the recognised
//               phonemes and the visemes (runs of the most probable viseme), the conversion's
//               objective per iteration.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/conversion.h"
#include "chmm/recognizer.h"

namespace chmm {

struct StreamConverterOptions {
  ConversionOptions conversion;
  RecognizerOptions recognizer;
  // Initialise from the recogniser and stop there (the Viterbi single-state baseline of Sec. 4:
  // each frame takes the mixture centre of its visual state), no EM.
  bool viterbi_only = false;
  int max_segment = 800;  // frames (8 s at 100 Hz)
  int min_segment = 100;  // frames
  int min_pause = 15;     // frames
  std::string Validate() const;
};

struct SegmentResult {
  int64_t start = 0;                  // first frame, counted from the stream's start (Reset)
  Eigen::MatrixXf visual;             // frames x visual_dim, 100 Hz
  Eigen::MatrixXf viseme_posteriors;  // frames x NumVisemes(), rows sum to 1
  std::vector<TimedUnit> phones;      // frames relative to `start`
  std::vector<TimedUnit> visemes;     // frames relative to `start`
  double log_likelihood = 0.0;        // per frame, of the audio and the final visual estimate
  std::vector<double> objective;      // per frame, per iteration (Fig. 10)
  int iterations = 0;
  bool converged = false;
  int64_t end() const { return start + visual.rows(); }
};

// Converts one utterance's audio (T x audio_dim) in one piece, with labels from the recogniser, or
// from `labels` when given (the known-transcript mode: forced alignment). Throws
// std::invalid_argument on features that do not fit, std::runtime_error when no path exists.
SegmentResult ConvertUtterance(const AvModel& system, const Recognizer& recognizer,
                               const Eigen::MatrixXf& audio, const StreamConverterOptions& opts,
                               const std::vector<PhonemeId>* labels = nullptr);

// The conversion of `audio` with the phonemes of a recognition (or alignment) of it that covers
// every frame: what ConvertUtterance does after its recognition pass, for callers that recognise
// once and convert with several systems.
SegmentResult ConvertRecognized(const AvModel& system, const Eigen::MatrixXf& audio,
                                const Recognition& recognition, const StreamConverterOptions& opts);

class StreamConverter {
 public:
  // The models must outlive the converter. Throws std::invalid_argument on bad options or a
  // system without a visual stream.
  StreamConverter(const AvModel& system, const Recognizer& recognizer,
                  const StreamConverterOptions& opts);

  // frames: n x audio_dim floats, row-major. NaN or Inf: std::invalid_argument, nothing kept.
  void Push(const float* frames, int n);
  // The end of the input: the buffered frames become segments.
  void Finish();
  // Segments completed since the last call, in order.
  std::vector<SegmentResult> Take();
  // Drop everything buffered; frame numbering starts again at 0.
  void Reset();

  int64_t frames_in() const { return next_start_ + buffered_; }
  int buffered() const { return buffered_; }
  int latency_frames() const { return opts_.max_segment - 1; }

 private:
  void ConvertBuffered(bool final_flush);
  const AvModel& system_;
  const Recognizer& recognizer_;
  StreamConverterOptions opts_;
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> buffer_;
  int buffered_ = 0;
  int64_t next_start_ = 0;
  std::vector<SegmentResult> done_;
};

}  // namespace chmm
