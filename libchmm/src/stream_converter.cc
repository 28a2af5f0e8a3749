// Recognition + A/V conversion of input of any length (see stream_converter.h).
#include "chmm/stream_converter.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace chmm {

namespace {}  // namespace

SegmentResult ConvertRecognized(const AvModel& system, const Eigen::MatrixXf& audio,
                                const Recognition& rec, const StreamConverterOptions& opts) {
  AvUtterance u;
  u.id = "segment";
  u.audio = audio;
  u.phonemes = rec.Labels();
  const std::vector<int> positions = AudioViterbiPositions(system, u);
  if (positions.empty()) {
    throw std::runtime_error(system.name + ": no path through the recognised phonemes (" +
                             std::to_string(audio.rows()) + " frames)");
  }
  ConversionOptions co = opts.conversion;
  if (opts.viterbi_only) co.max_iterations = 0;
  ConversionResult cr = ConvertEm(system, u, MixtureCentres(system, u, positions), co);
  SegmentResult s;
  s.visual = std::move(cr.visual);
  s.viseme_posteriors = std::move(cr.viseme_posteriors);
  s.phones = rec.phones;
  std::vector<int> best(static_cast<size_t>(s.viseme_posteriors.rows()));
  for (Eigen::Index t = 0; t < s.viseme_posteriors.rows(); ++t) {
    s.viseme_posteriors.row(t).maxCoeff(&best[static_cast<size_t>(t)]);
  }
  s.visemes = RunsOf(best);
  s.log_likelihood = cr.objective.back();
  s.objective = std::move(cr.objective);
  s.iterations = cr.iterations;
  s.converged = cr.converged;
  return s;
}

namespace {

// The first `frames` frames of a result.
void Truncate(SegmentResult* s, int frames) {
  s->visual.conservativeResize(frames, Eigen::NoChange);
  s->viseme_posteriors.conservativeResize(frames, Eigen::NoChange);
  for (std::vector<TimedUnit>* units : {&s->phones, &s->visemes}) {
    std::vector<TimedUnit> kept;
    for (TimedUnit u : *units) {
      if (u.start >= frames) break;
      u.end = std::min(u.end, frames);
      kept.push_back(u);
    }
    *units = std::move(kept);
  }
}

int StatesPerUnit(const AvModel& m) { return m.chains.empty() ? 1 : m.chains[0].states_per_unit; }

}  // namespace

std::string StreamConverterOptions::Validate() const {
  std::string why = conversion.Validate();
  if (!why.empty()) return why;
  why = recognizer.Validate();
  if (!why.empty()) return why;
  if (min_pause < 2) return "min_pause must be >= 2 frames";
  if (min_segment < 1) return "min_segment must be >= 1 frame";
  if (max_segment < 2 * min_segment || max_segment < 2 * min_pause) {
    return "max_segment must be at least twice min_segment and min_pause";
  }
  if (max_segment > 1000000) return "max_segment must be at most 10^6 frames";
  return "";
}

SegmentResult ConvertUtterance(const AvModel& system, const Recognizer& recognizer,
                               const Eigen::MatrixXf& audio, const StreamConverterOptions& opts,
                               const std::vector<PhonemeId>* labels) {
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("ConvertUtterance: " + why);
  if (!system.UsesVisual()) {
    throw std::invalid_argument(system.name + ": an audio-only model has no visual parameters");
  }
  if (audio.rows() == 0) throw std::invalid_argument("no audio frames");
  // Input shorter than a phoneme's states: padded with its last frame, the output cut back.
  const int frames = static_cast<int>(audio.rows());
  const int need = StatesPerUnit(system) * (labels ? static_cast<int>(labels->size()) : 1);
  Eigen::MatrixXf padded = audio;
  if (!labels && frames < need) {
    padded.conservativeResize(need, Eigen::NoChange);
    for (int t = frames; t < need; ++t) padded.row(t) = audio.row(frames - 1);
  }
  const Recognition rec = labels ? recognizer.Align(padded, *labels) : recognizer.Recognize(padded);
  if (!rec.ok) {
    throw std::runtime_error(labels ? "the audio (" + std::to_string(frames) +
                                          " frames) is too short for the transcript's " +
                                          std::to_string(labels->size()) + " phonemes"
                                    : "no recognition path through " + std::to_string(frames) +
                                          " frames");
  }
  SegmentResult s = ConvertRecognized(system, padded, rec, opts);
  Truncate(&s, frames);
  return s;
}

StreamConverter::StreamConverter(const AvModel& system, const Recognizer& recognizer,
                                 const StreamConverterOptions& opts)
    : system_(system), recognizer_(recognizer), opts_(opts) {
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("StreamConverter: " + why);
  if (!system.UsesVisual()) {
    throw std::invalid_argument(system.name + ": an audio-only model has no visual parameters");
  }
  if (system.audio_dim != recognizer.model().audio_dim) {
    throw std::invalid_argument(system.name +
                                " and the recognition model disagree on the audio "
                                "dimension");
  }
  buffer_.resize(opts.max_segment, system.audio_dim);
}

void StreamConverter::Push(const float* frames, int n) {
  if (n < 0) throw std::invalid_argument("StreamConverter::Push: negative frame count");
  const int dim = system_.audio_dim;
  for (int64_t i = 0; i < static_cast<int64_t>(n) * dim; ++i) {
    if (!std::isfinite(frames[i])) {
      throw std::invalid_argument("NaN or Inf in the audio features (frame " +
                                  std::to_string(frames_in() + i / dim) + ")");
    }
  }
  int done = 0;
  while (done < n) {
    const int take = std::min(n - done, opts_.max_segment - buffered_);
    buffer_.middleRows(buffered_, take) =
        Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            frames + static_cast<int64_t>(done) * dim, take, dim);
    buffered_ += take;
    done += take;
    if (buffered_ == opts_.max_segment) ConvertBuffered(false);
  }
}

void StreamConverter::Finish() {
  if (buffered_ > 0) ConvertBuffered(true);
}

std::vector<SegmentResult> StreamConverter::Take() {
  std::vector<SegmentResult> out = std::move(done_);
  done_.clear();
  return out;
}

void StreamConverter::Reset() {
  buffered_ = 0;
  next_start_ = 0;
  done_.clear();
}

void StreamConverter::ConvertBuffered(bool final_flush) {
  const Eigen::MatrixXf audio = buffer_.topRows(buffered_);
  const int S = StatesPerUnit(system_);
  int cut = buffered_;
  SegmentResult seg;
  if (final_flush) {
    seg = ConvertUtterance(system_, recognizer_, audio, opts_);
  } else {
    const Recognition rec = recognizer_.Recognize(audio);
    if (!rec.ok) throw std::runtime_error("no recognition path through the buffered frames");
    // The last pause that leaves min_segment frames before its middle; else the longest
    // silence whose halves can each hold a phoneme's states, preferring those that leave
    // min_segment frames; else the whole buffer.
    int pause = -1, longest = -1;
    auto rank = [&](int i) {
      const TimedUnit& p = rec.phones[i];
      const int len = p.end - p.start;
      return std::make_pair(p.start + len / 2 >= opts_.min_segment, len);
    };
    for (size_t i = 0; i < rec.phones.size(); ++i) {
      const TimedUnit& p = rec.phones[i];
      if (p.unit != SilPhoneme() || p.end >= buffered_) continue;
      const int len = p.end - p.start, mid = p.start + len / 2;
      if (len >= opts_.min_pause && mid >= opts_.min_segment) pause = static_cast<int>(i);
      if (len >= 2 * S && (longest < 0 || rank(static_cast<int>(i)) > rank(longest))) {
        longest = static_cast<int>(i);
      }
    }
    const int at = pause >= 0 ? pause : longest;
    Recognition head = rec;
    if (at >= 0) {
      const TimedUnit& p = rec.phones[at];
      cut = p.start + (p.end - p.start) / 2;
      head.phones.resize(at + 1);
      head.phones.back().end = cut;
      head.states.resize(cut);
    }
    seg = ConvertRecognized(system_, audio.topRows(cut), head, opts_);
  }
  seg.start = next_start_;
  done_.push_back(std::move(seg));
  next_start_ += cut;
  const int rest = buffered_ - cut;
  if (rest > 0) buffer_.topRows(rest) = buffer_.middleRows(cut, rest).eval();
  buffered_ = rest;
}

}  // namespace chmm
