// The audio-visual models of the paper's Table 2 and Fig. 3 as dynamic Bayesian networks over an
// utterance's label sequence: HMM, multi-stream HMM (MSHMM), factorial HMM (FHMM) and coupled HMM
// (CHMM), with phoneme states in the audio chain and phoneme (ph) or viseme (ph-vi) states in the
// visual chain. The model (AvModel), its statistics (AvAccumulator) and its update (UpdateAvModel)
// are kept apart, as for the GMMs.
//
// Vocabulary:
//   unit        a phoneme (units.h, 40: 39 ARPAbet + SIL) or a viseme (13, Table 1).
//   state class one of a unit's emitting states: class = unit * states_per_unit + k, k = 0..N-1.
//               Parameters are tied per class: every occurrence of phoneme AA's second state in
//               every utterance shares one output density and one transition probability.
//   states per unit  "five states" a unit, as the paper (Sec. 7.1) and the HTK prototypes it
//               trained with: an entry and an exit state that do not emit and N = 3 emitting
//               states between them (kDefaultEmittingStates). Why three emit: with no state skips
//               (Eq. 17-19) a unit lasts at least N frames of 10 ms, and 22% of GRID's phonemes are
//               shorter than 50 ms, 4.6% shorter than 30 ms (phones/*.phn); five emitting states
//               would force one phoneme in five to borrow frames from its neighbours. The count is
//               an option (the paper's Table 2 can also be read as five emitting states).
//   chain       a sequence of hidden states over the utterance model (inference.h): one for the
//               HMM and the MSHMM, two (audio chain, visual chain) for the FHMM and the CHMM.
//   stream      an observation a chain's states emit, with one GMM per state class: the audio
//               features (39 MFCC_E_D_A), the visual features (90 eigenmouth coefficients at
//               100 Hz) or both joined into one vector (the HMM's joint observation).
//   utterance model  for a label sequence of phonemes p_1..p_n: the audio chain's positions are
//               the states of p_1, then p_2, ...; the visual chain's are the states of the same
//               sequence's units (the phonemes themselves, or their visemes), so both chains have
//               n * N positions and Eq. 19's "one state of asynchrony" compares positions.
//   stay        P(q_t = q_{t-1}) of a class; advance = 1 - stay. An uncoupled chain has one
//               column; a CHMM chain's probability depends on both parents (the paper's 3-D
//               table) through the predecessor meta-state's band column d = j - i + 1 (the visual
//               chain one state behind the audio chain, level with it, one ahead): stay(class, d).
//               Eq. 19 fixes stay = 1 where moving would put the chains two states apart: the
//               audio chain from d = 0, the visual chain from d = 2; these are never re-estimated.
//
// The six systems (Table 2, names as chmm-train takes them):
//   ph-hmm      one chain of phoneme states emitting the joint 129-dim audio-visual vector.
//   ph-mshmm    one chain of phoneme states with an audio stream and a visual stream.
//   ph-fhmm     an audio chain and a visual chain of phoneme states, independent.
//   ph-vi-fhmm  the same with viseme states in the visual chain.
//   ph-chmm     the two chains coupled (Eq. 2, 19), phoneme states in both.
//   ph-vi-chmm  coupled, viseme states in the visual chain.
// The audio-only HMM (recognition, the A-HMM of the paper's second training stage) and the
// visual-only HMMs are single-chain models of the same form (names "audio-hmm", "visual-hmm-ph",
// "visual-hmm-vi").
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

#include "chmm/gmm.h"
#include "chmm/inference.h"
#include "chmm/units.h"

namespace chmm {

constexpr int kDefaultEmittingStates = 3;

enum class Structure { kHmm, kMshmm, kFhmm, kChmm };
enum class UnitSet { kPhoneme, kViseme };
enum class Feature { kAudio, kVisual, kJoint };

const char* StructureName(Structure s);  // "hmm", "mshmm", "fhmm", "chmm"
const char* UnitSetName(UnitSet u);      // "phoneme", "viseme"
const char* FeatureName(Feature f);      // "audio", "visual", "joint"
int NumUnits(UnitSet u);
// The unit of phoneme p in unit set u (p itself, or its viseme).
int UnitOf(UnitSet u, PhonemeId p);

struct SystemSpec {
  std::string name;
  Structure structure;
  UnitSet visual_units;  // of the visual chain (FHMM, CHMM); kPhoneme for HMM and MSHMM
};
// The six systems of Table 2, in the table's order of structures (hmm, mshmm, fhmm, chmm).
const std::vector<SystemSpec>& TableSystems();
// Throws std::invalid_argument listing the valid names.
const SystemSpec& FindSystem(const std::string& name);

struct StreamParams {
  Feature feature = Feature::kAudio;
  std::vector<DiagGmm> gmms;  // one per state class of the chain
};

struct ChainParams {
  UnitSet units = UnitSet::kPhoneme;
  int states_per_unit = kDefaultEmittingStates;
  Eigen::MatrixXd stay;  // classes x 1 (uncoupled) or classes x 3 (CHMM, column d)
  std::vector<StreamParams> streams;
  int NumClasses() const { return NumUnits(units) * states_per_unit; }
};

// One utterance: features at 100 Hz and its label sequence.
struct AvUtterance {
  std::string id;
  Eigen::MatrixXf audio;   // T x audio_dim
  Eigen::MatrixXf visual;  // T x visual_dim, or empty for audio-only data
  std::vector<PhonemeId> phonemes;
  // Optional, from a phone alignment: frame where each phoneme starts, and T at the end
  // (phonemes.size() + 1 values, non-decreasing). Only the Viterbi initialisation uses it.
  std::vector<int> phoneme_starts;
  int NumFrames() const { return static_cast<int>(audio.rows()); }
  // The id, audio and labels alone: the utterance as audio-only training data.
  AvUtterance AudioOnly() const {
    AvUtterance a;
    a.id = id;
    a.audio = audio;
    a.phonemes = phonemes;
    return a;
  }
};

class AvModel {
 public:
  std::string name;
  Structure structure = Structure::kHmm;
  int audio_dim = 0;
  int visual_dim = 0;
  std::vector<ChainParams> chains;  // 1 (HMM, MSHMM) or 2 (FHMM, CHMM: audio, visual)

  // A model with every class's GMM of one component (mean 0, variance 1) and stay = 0.5 (1 where
  // Eq. 19 requires it), of the given structure. For kHmm, `features` picks the one stream
  // (kJoint for ph-hmm; kAudio or kVisual for the single-modality HMMs).
  static AvModel Create(const std::string& name, Structure structure, UnitSet visual_units,
                        int states_per_unit, int audio_dim, int visual_dim,
                        Feature hmm_feature = Feature::kJoint);
  static AvModel CreateSystem(const SystemSpec& spec, int states_per_unit, int audio_dim,
                              int visual_dim);

  bool Coupled() const { return structure == Structure::kChmm; }
  bool UsesAudio() const;
  bool UsesVisual() const;
  int FeatureDim(Feature f) const;
  // Components of the first GMM of the first stream of that feature (0 if none): all classes of
  // a stream have the same count after splitting, except where a class kept fewer.
  int NumComponents(Feature f) const;

  // Why the model is inconsistent (sizes, probabilities outside [0, 1], Eq. 19 entries not 1,
  // dimensions), or "" when it is fine.
  std::string Problem() const;

  // Binary form (no checksum: the bundle file has one). Parse throws std::runtime_error naming
  // `name` and what is wrong, and validates with Problem().
  void Serialize(std::string* out) const;
  static AvModel Parse(const char*& p, const char* end, const std::string& name);
};

// The emission log-likelihoods and transitions of one utterance under a model: what inference.h
// takes. chain c's loglik is T x positions.
struct UtteranceLattice {
  std::vector<std::vector<int>> classes;  // per chain, the class of each position
  std::vector<Eigen::MatrixXd> loglik;    // per chain, T x positions
  // Per stream (chain c, stream s) and distinct class in the utterance: the component
  // log-likelihoods T x K, for the statistics.
  struct StreamTerms {
    int chain = 0;
    int stream = 0;
    // The stream's frames, one a row (the joint vector for a joint stream).
    Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> frames;
    std::vector<int> distinct;           // classes
    std::vector<Eigen::MatrixXd> comp;   // per distinct class: T x K
    std::vector<Eigen::VectorXd> total;  // per distinct class: T, log Σ_k
  };
  std::vector<StreamTerms> terms;
  std::vector<ChainTransitions> chain_trans;  // uncoupled chains
  CoupledTransitions coupled;                 // CHMM
};

// The state class of each position of a chain's utterance model for `labels`.
std::vector<int> PositionClasses(const ChainParams& chain, const std::vector<PhonemeId>& labels);

// Throws std::invalid_argument when the utterance's features do not fit the model (dimensions,
// frame counts of the two streams, unknown phonemes).
UtteranceLattice BuildLattice(const AvModel& model, const AvUtterance& utt);

// Total log-likelihood log P(O | label sequence) by the forward pass; -inf when impossible.
double UtteranceLogLikelihood(const AvModel& model, const AvUtterance& utt);

// Statistics of a model's parameters over utterances.
class AvAccumulator {
 public:
  AvAccumulator() = default;
  explicit AvAccumulator(const AvModel& model);

  enum class Mode {
    kBaumWelch,  // forward-backward posteriors (EM, Eq. A.12-A.16)
    kViterbi,    // the best path's hard counts (the initialisation's E step)
  };
  // Adds one utterance; returns its log-likelihood (or best path's log probability), -inf when no
  // path exists (then nothing is added and it is counted in impossible()).
  double Accumulate(const AvModel& model, const AvUtterance& utt, Mode mode);
  // Hard counts from a segmentation: each phoneme's frames (utt.phoneme_starts) split evenly
  // among its states, in every chain (the uniform segmentation of HTK's HInit).
  void AccumulateSegmentation(const AvModel& model, const AvUtterance& utt);
  void Add(const AvAccumulator& other);

  double log_likelihood() const { return log_likelihood_; }
  int64_t frames() const { return frames_; }
  int utterances() const { return utterances_; }
  int impossible() const { return impossible_; }

  // [chain][stream][class]
  std::vector<std::vector<std::vector<AccumDiagGmm>>> gmm;
  // [chain]: classes x columns, like ChainParams::stay
  std::vector<Eigen::MatrixXd> stay_count, advance_count;

 private:
  void AccumulateHard(const AvModel& model, const AvUtterance& utt,
                      const std::vector<std::vector<int>>& positions);
  double log_likelihood_ = 0.0;
  int64_t frames_ = 0;
  int utterances_ = 0;
  int impossible_ = 0;
};

struct AvUpdateOptions {
  MleDiagGmmOptions gmm;
  bool update_transitions = true;
  bool update_densities = true;
  // Only these chains' densities (empty: all). The second training stage re-trains the audio
  // chain's alone.
  std::vector<int> density_chains;
  // Add-one smoothing of the transition counts: for the Viterbi initialisation, whose hard counts
  // would otherwise set a probability to exactly 0 or 1 that EM could never move again.
  double transition_prior = 0.0;
  // A class whose transitions saw less occupancy keeps its probabilities.
  double min_transition_occupancy = 1e-3;
};

struct AvUpdateStats {
  int classes_updated = 0;
  int classes_kept = 0;  // no occupancy at all: left as they were
  int floored_variances = 0;
};

// Variance floors: the global variance of each feature over the data (HCompV), used with
// MleDiagGmmOptions::variance_floor_fraction.
struct VarianceFloors {
  Eigen::VectorXd audio, visual, joint;
};
VarianceFloors ComputeVarianceFloors(const std::vector<AvUtterance>& utts);
// The global mean and variance of feature f over the utterances that have it (HCompV's figures);
// both empty when there are fewer than two frames.
void GlobalMoments(const std::vector<AvUtterance>& utts, Feature f, Eigen::VectorXd* mean,
                   Eigen::VectorXd* var);

AvUpdateStats UpdateAvModel(const AvUpdateOptions& opts, const AvAccumulator& acc,
                            const VarianceFloors& floors, AvModel* model);

// HHEd MU on every GMM of the model's streams of feature f (all streams when f is omitted).
void SplitAvMixtures(AvModel* model, int target_components);
void SplitAvMixtures(AvModel* model, Feature f, int target_components);
// Each GMM of the streams of feature f replaced by the single Gaussian with its mean and variance
// (moment matching; variances floored at variance_floor).
void MergeAvMixtures(AvModel* model, Feature f, double variance_floor = 1e-6);

// The paper's second stage (Sec. 3.4): a single-chain model of chain `chain` of an FHMM or CHMM
// (the A-HMM or the V-HMM), whose transitions are the chain's stay probabilities with the chains
// level (column d = 1 of the 3-D table), and whose densities are the chain's.
AvModel SplitChain(const AvModel& model, int chain);
// Puts the densities of single-chain model `part` back into chain `chain` of `model`.
void RecombineChain(const AvModel& part, int chain, AvModel* model);

}  // namespace chmm
