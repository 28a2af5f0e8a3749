// The recognition pass (the paper's Fig. 6, left): the phoneme sequence of unseen audio and where
// each phoneme lies, from the bundle's recognition model (an audio HMM of phoneme states). Its
// output is the label sequence and the state path the A/V conversion starts from.
//
// Vocabulary:
//   network     a graph of phoneme nodes; each node is the recognition model's left-to-right
//               chain of that phoneme's states (no skips, as in training). Arcs join a node's exit
//               to another node's entry with a log weight (the language model's, scaled, plus the
//               insertion penalty).
//   phone loop  every phoneme may follow every phoneme, weighted by a phone bigram estimated from
//               the training label sequences (Witten-Bell-free add-k smoothing: every pair stays
//               possible, so any phoneme string of any language can be recognised).
//   GRID words  GRID's sentence grammar, command colour preposition letter digit adverb, each word
//               its dictionary pronunciations, optional silence before, between and after words:
//               an option for GRID-style input only.
//   beam        a state whose score is more than `beam` (natural log) below the frame's best is
//               dropped (Viterbi beam search, HTK's -t).
//   forced      the known-transcript mode: the phoneme sequence is given (words through the
//               dictionary, silence allowed between words) and only its timing is found.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/units.h"

namespace chmm {

// A unit (phoneme or viseme) with its frames [start, end) at 100 Hz.
struct TimedUnit {
  int unit = 0;
  int start = 0;
  int end = 0;
};

// Phoneme bigram counts from label sequences, each sequence bracketed by SIL.
class PhoneBigram {
 public:
  PhoneBigram();  // all counts zero: the add-k smoothing alone, a uniform loop
  void Add(const std::vector<PhonemeId>& labels);
  // log P(next | prev), add-k smoothed: (c(prev, next) + k) / (c(prev) + k N).
  double LogProb(PhonemeId prev, PhonemeId next, double k = 0.5) const;
  double Count(PhonemeId prev, PhonemeId next) const;
  double TotalCount() const;
  // Text: "chmm-phone-bigram 1", then "PREV NEXT COUNT" lines (non-zero counts), then "end".
  std::string ToText() const;
  // Throws std::runtime_error("<name>:<line>: ...") on anything malformed.
  static PhoneBigram Parse(const std::string& text, const std::string& name);

 private:
  Eigen::MatrixXd counts_;  // N x N, N = NumPhonemes()
};

struct RecognizerOptions {
  enum class Grammar { kPhoneLoop, kGridWords };
  Grammar grammar = Grammar::kPhoneLoop;
  double lm_scale = 8.0;            // multiplies the language model's log probabilities
  double insertion_penalty = -4.0;  // added at every phoneme entry (natural log)
  double beam = 250.0;              // natural log; <= 0 means no pruning
  double bigram_k = 0.5;            // add-k smoothing of the phone bigram
  std::string Validate() const;
};

struct Recognition {
  bool ok = false;                        // false: no path (too few frames for any network path)
  std::vector<TimedUnit> phones;          // the best path's phonemes, in order, covering all frames
  std::vector<int> states;                // per frame: state within its phoneme (0..S-1)
  double log_likelihood = 0.0;            // acoustic log-likelihood of the best path
  double score = 0.0;                     // with the language model's weights and penalties
  std::vector<PhonemeId> Labels() const;  // the phonemes of `phones`
};

class Recognizer {
 public:
  // `model`: a one-chain audio model of phoneme units (the bundle's recognition model).
  // `dictionary`: needed only for kGridWords and forced alignment from words.
  // Throws std::invalid_argument on a model of another kind, bad options, or (kGridWords) a GRID
  // word the dictionary lacks.
  Recognizer(const AvModel& model, const PhoneBigram& bigram, const Dictionary& dictionary,
             const RecognizerOptions& opts = {});

  // audio: T x audio_dim. Throws std::invalid_argument on a dimension that disagrees or NaN/Inf.
  Recognition Recognize(const Eigen::MatrixXf& audio) const;
  // Forced alignment of a known phoneme sequence; ok=false when the audio is too short for it.
  Recognition Align(const Eigen::MatrixXf& audio, const std::vector<PhonemeId>& labels) const;
  // The words (any case; punctuation dropped) to a label sequence, SIL between words and at both
  // ends (Align lets each be skipped), first pronunciation (GRID's letter "a" as EY under the
  // GRID grammar). Throws std::runtime_error naming a word the dictionary lacks.
  std::vector<PhonemeId> LabelsFromText(const std::string& text) const;

  const RecognizerOptions& options() const { return opts_; }
  const AvModel& model() const { return model_; }

 private:
  struct Network;
  Recognition Decode(const Eigen::MatrixXf& audio, const Network& net, double penalty) const;
  Recognition Search(const Eigen::MatrixXd& loglik, const Network& net, double penalty,
                     double beam) const;
  Eigen::MatrixXd StateLogLikelihoods(const Eigen::MatrixXf& audio) const;  // T x (N S)

  const AvModel& model_;
  PhoneBigram bigram_;
  Dictionary dictionary_;
  RecognizerOptions opts_;
  int states_ = 0;
};

// Phone error rate: (substitutions + deletions + insertions) / reference length, by Levenshtein
// alignment of the label strings; both sequences with SIL removed (silence is not scored).
struct ErrorCounts {
  int reference = 0;
  int substitutions = 0;
  int deletions = 0;
  int insertions = 0;
  double Rate() const {
    return reference > 0 ? double(substitutions + deletions + insertions) / reference : 0.0;
  }
};
ErrorCounts PhoneErrors(const std::vector<PhonemeId>& reference,
                        const std::vector<PhonemeId>& hypothesis);

// Consecutive repeats merged; adjacent units of the same class joined.
std::vector<TimedUnit> MergeRuns(const std::vector<TimedUnit>& units);
// Per-frame units (T values) into runs.
std::vector<TimedUnit> RunsOf(const std::vector<int>& per_frame);
// Phoneme timings to viseme timings (Table 1's map), runs merged.
std::vector<TimedUnit> VisemesOfPhones(const std::vector<TimedUnit>& phones);

// Export: JSON {"frame_rate": 100, "phones": [{"label": "B", "start": s, "end": e}, ...],
// "visemes": [...]} with times in seconds (offset added), and TSV "start\tend\tlabel" a line
// (Audacity's label-track format), phones or visemes. Labels as Phonemes() and Visemes() spell
// them; times with 10 ms resolution.
std::string TimingsJson(const std::vector<TimedUnit>& phones, const std::vector<TimedUnit>& visemes,
                        double offset_seconds = 0.0);
std::string TimingsTsv(const std::vector<TimedUnit>& units, bool visemes,
                       double offset_seconds = 0.0);

}  // namespace chmm
