// Training of the AV models (the paper's Sec. 3.4, Fig. 4 and Appendix A): Viterbi initialisation
// from phone alignments or a flat start, EM with embedded re-estimation over whole utterances,
// mixture splitting with the count chosen on a validation set, the second stage that re-trains
// the audio densities on more audio, and the recipe that builds the six systems of Table 2.
//
// Vocabulary:
//   E step      one pass of AvAccumulator over the training utterances (both cores: utterances
//               are shared between threads, each with its own statistics, merged after).
//   iteration   an E step followed by the update. The log-likelihood of an iteration is that of
//               the model the E step saw, averaged per frame over the training utterances (Eq.
//               A.11 summed over l, divided by Σ T_l). EM never lowers it; the monitor checks.
//   stage       EM at one mixture count until it converges (gain per frame below the tolerance)
//               or reaches max_iterations. Converged: the gain of an iteration is below
//               tolerance times the magnitude of the log-likelihood. The model a stage returns is the last one whose
//               log-likelihood was measured, so the last value recorded is the returned model's.
//   validation log-likelihood  the same average over the validation utterances: it picks the
//               mixture count (splitting stops when it no longer rises).
//   impossible  an utterance with fewer frames than its utterance model has states (no path):
//               left out of training, and reported.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/corpus.h"
#include "chmm/units.h"

namespace chmm {

// Label sequences. From a phone alignment (times in seconds) of an utterance of `frames` frames at
// 100 Hz: the phonemes in order (adjacent silences merged) and where each starts (rounded to the
// nearest frame, clamped to the utterance; *starts gets phonemes.size() + 1 values ending in
// `frames`). Throws std::runtime_error naming `name` on an unknown phone or an empty alignment.
void LabelsFromPhones(const std::vector<PhoneSegment>& phones, int frames, const std::string& name,
                      std::vector<PhonemeId>* phonemes, std::vector<int>* starts);
// From a word transcript (GRID .align) and a dictionary, for the flat start: sil and sp become
// SIL (adjacent ones merged), each word its pronunciation. A word with several pronunciations
// takes the first, except where `preferred` names one (GRID's letters are spoken as letter
// names: "a" is EY, not AH). Throws std::runtime_error naming the word the dictionary lacks.
std::vector<PhonemeId> LabelsFromWords(const std::vector<WordSegment>& words,
                                       const Dictionary& dict, const std::string& name);

// The share of a training run's planned work that is done, for a progress bar: E steps weighted
// by their cost (the dimensions their streams add up to, 39 for one audio E step). A stage that
// converges early counts its unused iterations as done, so the share only grows.
class TrainingProgress {
 public:
  explicit TrainingProgress(std::function<void(double fraction)> report)
      : report_(std::move(report)) {}
  void Plan(double units) { total_ += units; }
  void Advance(double units);
  double fraction() const { return total_ > 0.0 ? std::min(1.0, done_ / total_) : 0.0; }

 private:
  std::function<void(double)> report_;
  double total_ = 0.0;
  double done_ = 0.0;
};

// Where the best path of single-chain `model` (e.g. the audio HMM) puts each phoneme of the
// utterance's label sequence: the first frame of each (phonemes.size() values); empty when there
// is no path.
std::vector<int> AlignPhonemes(const AvModel& model, const AvUtterance& utt);

// How well the phoneme boundaries of `model`'s best paths agree with the utterances' own
// (phoneme_starts, e.g. a phone alignment): over the boundaries between phonemes of every
// utterance that has both.
struct AlignmentAgreement {
  int utterances = 0;
  int boundaries = 0;
  double mean_abs_ms = 0.0;      // mean |difference|
  double within_20ms = 0.0;      // share of boundaries within 20 ms (2 frames)
};
AlignmentAgreement CompareAlignments(const AvModel& model, const std::vector<AvUtterance>& utts);

struct TrainOptions {
  int states_per_unit = kDefaultEmittingStates;
  int max_iterations = 8;      // EM iterations of a model's final stage, at most
  // EM iterations at each mixture count before the next split (HTK re-estimates 2 to 4 times a
  // mixture increment); the count chosen on validation data then gets its final stage.
  int split_iterations = 4;
  // A stage ends when an iteration gains less than tolerance * |log-likelihood| per frame (the
  // features' scales differ: about -60 a frame for the audio, -500 with the visual features).
  double tolerance = 1e-4;
  int viterbi_iterations = 2;  // after the uniform segmentation, before EM
  int max_components = 8;      // mixture splitting 1, 2, 4, ... up to this
  int num_threads = 2;
  AvUpdateOptions update;
  // Progress: one line a finished iteration (no newline).
  std::function<void(const std::string& line)> log;
  // Where TrainSystems plans and reports its work (optional; not owned).
  TrainingProgress* progress = nullptr;

  std::string Validate() const;
};

// Raises std::runtime_error naming the model and the iteration when the log-likelihood falls by
// more than rounding explains: EM must never lower it (hmmlearn warns; we refuse to go on).
class ConvergenceMonitor {
 public:
  ConvergenceMonitor(std::string name, double tolerance, int max_iterations);
  // Records an iteration's log-likelihood (average per frame).
  void Report(double log_likelihood);
  // The gain fell below the tolerance, or max_iterations were reported.
  bool Done() const;
  bool Converged() const;
  const std::vector<double>& history() const { return history_; }

 private:
  std::string name_;
  double tolerance_;
  int max_iterations_;
  std::vector<double> history_;
};

struct StageRecord {
  int components = 0;  // after the split of this stage
  std::vector<double> log_likelihood;
  double val_log_likelihood = 0.0;  // NaN when no validation data
  bool converged = false;
};

struct TrainingRecord {
  std::string name;
  std::vector<double> log_likelihood;  // the final stage's iterations
  std::vector<StageRecord> stages;     // every stage, in order (the chosen one is `chosen`)
  int chosen = -1;
  double val_log_likelihood = 0.0;
  int audio_components = 0;
  int visual_components = 0;
  int utterances = 0;
  int impossible = 0;
  double seconds = 0.0;
};

// The E step over `utts` with `threads` threads (utterances interleaved, statistics merged in a
// fixed order, so the result does not depend on the thread count beyond rounding).
AvAccumulator AccumulateAll(const AvModel& model, const std::vector<AvUtterance>& utts,
                            AvAccumulator::Mode mode, int threads);
// Average log-likelihood per frame over the utterances that have a path (NaN if none has).
double AverageLogLikelihood(const AvModel& model, const std::vector<AvUtterance>& utts,
                            int threads);
// The utterances that have a path under a model with `states_per_unit` states a unit (T at least
// the number of positions); the others' ids go to *dropped.
std::vector<AvUtterance> PossibleUtterances(const std::vector<AvUtterance>& utts,
                                            int states_per_unit,
                                            std::vector<std::string>* dropped);

// Viterbi initialisation (HInit's scheme, on whole utterances): uniform segmentation of every
// aligned phoneme among its states, single-Gaussian estimates, then viterbi_iterations of
// Viterbi alignment and re-estimation. Every utterance needs phoneme_starts.
void InitialiseFromAlignment(const TrainOptions& opts, const std::vector<AvUtterance>& utts,
                             const VarianceFloors& floors, AvModel* model);
// Flat start (HTK's HCompV): every class gets the global mean and variance of its feature and
// P(stay) = 0.5; EM then finds the segmentation. Needs no alignment.
void FlatStart(const std::vector<AvUtterance>& utts, AvModel* model);

// EM until the monitor is done; returns the stage's record. The model ends as the last one
// measured.
StageRecord RunEm(const TrainOptions& opts, const std::vector<AvUtterance>& train,
                  const VarianceFloors& floors, AvModel* model);

// Stages of EM with mixture splitting of `feature`'s densities (1, 2, 4, .. max_components), of
// split_iterations each, keeping the count whose validation log-likelihood is highest (no
// validation: the largest); then the final stage at that count, EM until converged or
// max_iterations. The record's log_likelihood is the final stage's.
TrainingRecord TrainWithSplitting(const TrainOptions& opts, Feature feature,
                                  const std::vector<AvUtterance>& train,
                                  const std::vector<AvUtterance>& val,
                                  const VarianceFloors& floors, AvModel* model);

// The second stage (Sec. 3.4): the audio chain's densities re-trained by EM on `audio`
// (utterances with audio features and labels; visual may be empty), the transitions and the
// visual densities kept. For a CHMM or FHMM the A-HMM is split out, trained, and recombined;
// for a single-chain audio HMM the model itself is trained. Returns the EM record.
StageRecord RetrainAudio(const TrainOptions& opts, const std::vector<AvUtterance>& audio,
                         AvModel* model);

// The models chmm-train builds, from the same training and validation data.
struct TrainedSystems {
  AvModel audio_hmm;  // recognition, and the A-HMM of the FHMMs and CHMMs
  std::vector<AvModel> systems;
  std::vector<TrainingRecord> records;  // one per system, and "audio-hmm" etc. first
};

struct RecipeOptions {
  TrainOptions train;
  std::vector<std::string> systems;  // names of TableSystems(); empty: all six
  bool flat_start = false;           // no phone alignments: FlatStart instead of the alignment
};

// Trains the single-modality HMMs the systems are built from (audio-hmm, visual-hmm-ph,
// visual-hmm-vi as needed) with splitting, then each system: ph-hmm with its own splitting; the
// others at the audio and visual mixture counts chosen for the single-modality HMMs, initialised
// from them (MSHMM: the chain and densities of both; CHMM: the two chains with their P(stay) in
// every column Eq. 19 allows, then a Viterbi pass of the coupled model for the 3-D tables) and
// trained by their own EM. An FHMM is the two single-modality HMMs as its chains: its EM is theirs
// side by side (the posterior factorises), so its record sums their final stages.
TrainedSystems TrainSystems(const RecipeOptions& opts, const std::vector<AvUtterance>& train,
                            const std::vector<AvUtterance>& val);

}  // namespace chmm
