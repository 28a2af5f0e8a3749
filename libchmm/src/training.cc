// Training of the AV models (see training.h).
#include "chmm/training.h"

#include "chmm/parallel.h"

#include <Eigen/Core>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace chmm {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A fall of the per-frame log-likelihood smaller than this is rounding (the E step sums some
// 10^5 frames in double; emissions are computed by matrix products), not a failure of EM.
constexpr double kRoundingSlack = 1e-6;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

void Log(const TrainOptions& opts, const std::string& line) {
  if (opts.log) opts.log(line);
}

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Labels

void LabelsFromPhones(const std::vector<PhoneSegment>& phones, int frames, const std::string& name,
                      std::vector<PhonemeId>* phonemes, std::vector<int>* starts) {
  phonemes->clear();
  starts->clear();
  if (phones.empty()) throw std::runtime_error(name + ": empty phone alignment");
  for (const PhoneSegment& seg : phones) {
    const PhonemeId p = PhonemeIndex(seg.phone);
    if (p < 0) throw std::runtime_error(name + ": unknown phone '" + seg.phone + "'");
    if (!phonemes->empty() && p == SilPhoneme() && phonemes->back() == p) continue;
    const long rounded = std::lround(seg.start * 100.0);
    int start = static_cast<int>(std::clamp<long>(rounded, 0, frames));
    if (phonemes->empty()) start = 0;
    if (!starts->empty()) start = std::max(start, starts->back());
    phonemes->push_back(p);
    starts->push_back(start);
  }
  starts->push_back(frames);
}

std::vector<PhonemeId> LabelsFromWords(const std::vector<WordSegment>& words,
                                       const Dictionary& dict, const std::string& name) {
  std::vector<PhonemeId> out;
  for (const WordSegment& w : words) {
    if (w.word == "sil" || w.word == "sp") {
      if (out.empty() || out.back() != SilPhoneme()) out.push_back(SilPhoneme());
      continue;
    }
    if (!dict.Contains(w.word)) {
      throw std::runtime_error(name + ": the dictionary has no pronunciation of '" + w.word + "'");
    }
    const std::vector<PhonemeId> pron = GridPronunciations(dict, w.word).front();
    out.insert(out.end(), pron.begin(), pron.end());
  }
  if (out.empty()) throw std::runtime_error(name + ": empty word transcript");
  return out;
}

void TrainingProgress::Advance(double units) {
  done_ += units;
  if (report_) report_(fraction());
}

namespace {

// The cost of one E step of `model`, in units of one audio E step.
double StepCost(const AvModel& m) {
  double dims = 0.0;
  for (const ChainParams& c : m.chains) {
    for (const StreamParams& s : c.streams) dims += m.FeatureDim(s.feature);
  }
  return dims / 39.0;
}

void Advance(const TrainOptions& opts, double units) {
  if (opts.progress != nullptr) opts.progress->Advance(units);
}

}  // namespace

std::string TrainOptions::Validate() const {
  if (states_per_unit < 1 || states_per_unit > 16) return "states per unit must be 1..16";
  if (max_iterations < 1) return "max_iterations must be >= 1";
  if (split_iterations < 1) return "split_iterations must be >= 1";
  if (!(tolerance >= 0.0) || !std::isfinite(tolerance)) return "tolerance must be >= 0";
  if (viterbi_iterations < 0) return "viterbi_iterations must be >= 0";
  if (max_components < 1 || max_components > 1024) return "max_components must be 1..1024";
  if (num_threads < 1 || num_threads > 256) return "num_threads must be 1..256";
  return update.gmm.Validate();
}

// ---------------------------------------------------------------------------------------------------
// ConvergenceMonitor

ConvergenceMonitor::ConvergenceMonitor(std::string name, double tolerance, int max_iterations)
    : name_(std::move(name)), tolerance_(tolerance), max_iterations_(max_iterations) {}

void ConvergenceMonitor::Report(double ll) {
  if (!std::isfinite(ll)) {
    throw std::runtime_error(name_ + ": iteration " + std::to_string(history_.size() + 1) +
                             ": log-likelihood is " + std::to_string(ll));
  }
  if (!history_.empty()) {
    const double prev = history_.back();
    if (ll < prev - kRoundingSlack * std::max(1.0, std::fabs(prev))) {
      std::ostringstream err;
      err.precision(9);
      err << name_ << ": log-likelihood went down at iteration " << history_.size() + 1 << ", "
          << prev << " -> " << ll << " per frame: EM must not lower it (a bug, or a variance "
          << "floor or kept-old component interfering)";
      throw std::runtime_error(err.str());
    }
  }
  history_.push_back(ll);
}

bool ConvergenceMonitor::Converged() const {
  const size_t n = history_.size();
  return n >= 2 && history_[n - 1] - history_[n - 2] < tolerance_ * std::fabs(history_[n - 2]);
}

bool ConvergenceMonitor::Done() const {
  return Converged() || static_cast<int>(history_.size()) >= max_iterations_;
}

// ---------------------------------------------------------------------------------------------------
// Alignments

std::vector<int> AlignPhonemes(const AvModel& model, const AvUtterance& utt) {
  if (model.chains.size() != 1) {
    throw std::invalid_argument("AlignPhonemes: " + model.name + " is not a single-chain model");
  }
  const UtteranceLattice lat = BuildLattice(model, utt);
  const ChainPath path = Viterbi(lat.loglik[0], lat.chain_trans[0]);
  if (!path.ok) return {};
  const int n = model.chains[0].states_per_unit;
  std::vector<int> starts(utt.phonemes.size(), -1);
  for (size_t t = path.states.size(); t-- > 0;) starts[path.states[t] / n] = static_cast<int>(t);
  return starts;
}

AlignmentAgreement CompareAlignments(const AvModel& model, const std::vector<AvUtterance>& utts) {
  AlignmentAgreement a;
  double sum = 0.0;
  int within = 0;
  for (const AvUtterance& u : utts) {
    if (u.phoneme_starts.size() != u.phonemes.size() + 1) continue;
    const std::vector<int> got = AlignPhonemes(model, u);
    if (got.empty()) continue;
    ++a.utterances;
    for (size_t i = 1; i < u.phonemes.size(); ++i) {
      const int diff = std::abs(got[i] - u.phoneme_starts[i]);
      sum += 10.0 * diff;
      within += diff <= 2;
      ++a.boundaries;
    }
  }
  if (a.boundaries > 0) {
    a.mean_abs_ms = sum / a.boundaries;
    a.within_20ms = static_cast<double>(within) / a.boundaries;
  }
  return a;
}

// ---------------------------------------------------------------------------------------------------
// E steps

AvAccumulator AccumulateAll(const AvModel& model, const std::vector<AvUtterance>& utts,
                            AvAccumulator::Mode mode, int threads) {
  threads = std::max(1, std::min<int>(threads, static_cast<int>(utts.size())));
  std::vector<AvAccumulator> accs(threads, AvAccumulator(model));
  RunWorkers(threads, [&](int w) {
    for (size_t i = w; i < utts.size(); i += threads) accs[w].Accumulate(model, utts[i], mode);
  });
  for (int w = 1; w < threads; ++w) accs[0].Add(accs[w]);
  return std::move(accs[0]);
}

double AverageLogLikelihood(const AvModel& model, const std::vector<AvUtterance>& utts,
                            int threads) {
  if (utts.empty()) return kNaN;
  threads = std::max(1, std::min<int>(threads, static_cast<int>(utts.size())));
  std::vector<double> sum(threads, 0.0);
  std::vector<int64_t> frames(threads, 0);
  RunWorkers(threads, [&](int w) {
    for (size_t i = w; i < utts.size(); i += threads) {
      const double ll = UtteranceLogLikelihood(model, utts[i]);
      if (std::isfinite(ll)) {
        sum[w] += ll;
        frames[w] += utts[i].NumFrames();
      }
    }
  });
  double total = 0.0;
  int64_t n = 0;
  for (int w = 0; w < threads; ++w) {
    total += sum[w];
    n += frames[w];
  }
  return n > 0 ? total / static_cast<double>(n) : kNaN;
}

namespace {

// At least as many frames as the utterance model has states (no skips: every state takes one).
bool HasPath(const AvUtterance& u, int states_per_unit) {
  const size_t positions = u.phonemes.size() * static_cast<size_t>(states_per_unit);
  return !u.phonemes.empty() && static_cast<size_t>(u.NumFrames()) >= positions;
}

}  // namespace

std::vector<AvUtterance> PossibleUtterances(const std::vector<AvUtterance>& utts,
                                            int states_per_unit,
                                            std::vector<std::string>* dropped) {
  std::vector<AvUtterance> out;
  for (const AvUtterance& u : utts) {
    if (!HasPath(u, states_per_unit)) {
      if (dropped != nullptr) dropped->push_back(u.id);
      continue;
    }
    out.push_back(u);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------------
// Initialisation

void InitialiseFromAlignment(const TrainOptions& opts, const std::vector<AvUtterance>& utts,
                             const VarianceFloors& floors, AvModel* model) {
  AvAccumulator acc(*model);
  for (const AvUtterance& u : utts) acc.AccumulateSegmentation(*model, u);
  AvUpdateOptions up = opts.update;
  up.transition_prior = 1.0;
  UpdateAvModel(up, acc, floors, model);
  Advance(opts, StepCost(*model));
  for (int it = 0; it < opts.viterbi_iterations; ++it) {
    const AvAccumulator vacc =
        AccumulateAll(*model, utts, AvAccumulator::Mode::kViterbi, opts.num_threads);
    UpdateAvModel(up, vacc, floors, model);
    Advance(opts, StepCost(*model));
    Log(opts, model->name + " Viterbi initialisation " + std::to_string(it + 1) + ": best path " +
                  Fixed(vacc.log_likelihood() / std::max<int64_t>(1, vacc.frames()), 3) +
                  " per frame");
  }
}

void FlatStart(const std::vector<AvUtterance>& utts, AvModel* model) {
  for (ChainParams& c : model->chains) {
    for (StreamParams& s : c.streams) {
      Eigen::VectorXd mean, var;
      GlobalMoments(utts, s.feature, &mean, &var);
      if (mean.size() == 0) {
        throw std::invalid_argument(std::string("FlatStart: no ") + FeatureName(s.feature) +
                                    " frames");
      }
      const DiagGmm g(Eigen::VectorXd::Ones(1), mean.transpose(),
                      var.cwiseMax(1e-6).transpose());
      for (DiagGmm& d : s.gmms) d = g;
    }
    for (Eigen::Index k = 0; k < c.stay.rows(); ++k) {
      for (Eigen::Index d = 0; d < c.stay.cols(); ++d) {
        if (c.stay(k, d) != 1.0) c.stay(k, d) = 0.5;
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------------
// EM

StageRecord RunEm(const TrainOptions& opts, const std::vector<AvUtterance>& train,
                  const VarianceFloors& floors, AvModel* model) {
  StageRecord rec;
  rec.components = std::max(model->NumComponents(Feature::kAudio),
                            std::max(model->NumComponents(Feature::kVisual),
                                     model->NumComponents(Feature::kJoint)));
  ConvergenceMonitor monitor(model->name, opts.tolerance, opts.max_iterations);
  while (true) {
    const AvAccumulator acc =
        AccumulateAll(*model, train, AvAccumulator::Mode::kBaumWelch, opts.num_threads);
    if (acc.frames() == 0) throw std::runtime_error(model->name + ": no utterance has a path");
    const double ll = acc.log_likelihood() / static_cast<double>(acc.frames());
    const double prev = monitor.history().empty() ? kNaN : monitor.history().back();
    monitor.Report(ll);
    Log(opts, model->name + " iteration " + std::to_string(monitor.history().size()) +
                  ": log-likelihood " + Fixed(ll, 4) + " per frame" +
                  (std::isnan(prev) ? "" : " (+" + Fixed(ll - prev, 4) + ")"));
    Advance(opts, StepCost(*model));
    if (monitor.Done()) break;
    UpdateAvModel(opts.update, acc, floors, model);
  }
  Advance(opts, StepCost(*model) * (opts.max_iterations - static_cast<int>(monitor.history().size())));
  rec.log_likelihood = monitor.history();
  rec.converged = monitor.Converged();
  rec.val_log_likelihood = kNaN;
  return rec;
}

TrainingRecord TrainWithSplitting(const TrainOptions& opts, Feature feature,
                                  const std::vector<AvUtterance>& train,
                                  const std::vector<AvUtterance>& val,
                                  const VarianceFloors& floors, AvModel* model) {
  const auto start = std::chrono::steady_clock::now();
  TrainingRecord rec;
  rec.name = model->name;
  TrainOptions split_opts = opts;
  split_opts.max_iterations = std::min(opts.split_iterations, opts.max_iterations);
  StageRecord stage = RunEm(split_opts, train, floors, model);
  stage.val_log_likelihood = AverageLogLikelihood(*model, val, opts.num_threads);
  rec.stages.push_back(stage);
  int best_stage = 0;
  AvModel best = *model;
  double best_val = stage.val_log_likelihood;
  for (int k = 2; k <= opts.max_components; k *= 2) {
    AvModel candidate = best;
    SplitAvMixtures(&candidate, feature, k);
    StageRecord s = RunEm(split_opts, train, floors, &candidate);
    s.val_log_likelihood = AverageLogLikelihood(candidate, val, opts.num_threads);
    rec.stages.push_back(s);
    Log(opts, model->name + " with " + std::to_string(k) + " components: validation " +
                  Fixed(s.val_log_likelihood, 4) + " per frame");
    if (!val.empty() && !(s.val_log_likelihood > best_val)) break;
    best = std::move(candidate);
    best_val = s.val_log_likelihood;
    best_stage = static_cast<int>(rec.stages.size()) - 1;
  }
  // Stages not run because splitting stopped early count as done.
  int planned_stages = 1;
  for (int k = 2; k <= opts.max_components; k *= 2) ++planned_stages;
  Advance(opts, StepCost(*model) * split_opts.max_iterations *
                    (planned_stages - static_cast<int>(rec.stages.size())));
  *model = std::move(best);
  // The final stage continues from where the chosen count's stage stopped.
  StageRecord final_stage = RunEm(opts, train, floors, model);
  final_stage.val_log_likelihood = AverageLogLikelihood(*model, val, opts.num_threads);
  Log(opts, model->name + ": " + std::to_string(final_stage.components) +
                " components chosen (stage " + std::to_string(best_stage + 1) +
                "), validation " + Fixed(final_stage.val_log_likelihood, 4) + " per frame");
  rec.stages.push_back(final_stage);
  rec.chosen = static_cast<int>(rec.stages.size()) - 1;
  rec.log_likelihood = final_stage.log_likelihood;
  rec.val_log_likelihood = final_stage.val_log_likelihood;
  rec.audio_components = model->NumComponents(Feature::kAudio);
  rec.visual_components = model->NumComponents(Feature::kVisual);
  if (feature == Feature::kJoint) {
    rec.audio_components = rec.visual_components = model->NumComponents(Feature::kJoint);
  }
  rec.utterances = static_cast<int>(train.size());
  rec.seconds = Seconds(start);
  return rec;
}

StageRecord RetrainAudio(const TrainOptions& opts, const std::vector<AvUtterance>& audio,
                         AvModel* model) {
  TrainOptions o = opts;
  o.update.update_transitions = false;
  AvModel part;
  int chain = -1;
  if (model->structure == Structure::kFhmm || model->structure == Structure::kChmm) {
    chain = 0;
    part = SplitChain(*model, 0);
  } else if (model->structure == Structure::kHmm && model->chains[0].streams[0].feature ==
                                                        Feature::kAudio) {
    part = *model;
  } else {
    throw std::invalid_argument("RetrainAudio: " + model->name +
                                " has no audio chain to split out (an FHMM, a CHMM or an audio "
                                "HMM is needed)");
  }
  const int states = part.chains[0].states_per_unit;
  std::vector<AvUtterance> audio_only;
  for (const AvUtterance& u : audio) {
    if (HasPath(u, states)) audio_only.push_back(u.AudioOnly());  // no visual copy
  }
  if (audio_only.empty()) throw std::invalid_argument("RetrainAudio: no usable audio utterance");
  const VarianceFloors floors = ComputeVarianceFloors(audio_only);
  const StageRecord rec = RunEm(o, audio_only, floors, &part);
  if (chain >= 0) {
    RecombineChain(part, chain, model);
  } else {
    *model = std::move(part);
  }
  return rec;
}

// ---------------------------------------------------------------------------------------------------
// The recipe

TrainedSystems TrainSystems(const RecipeOptions& ropts, const std::vector<AvUtterance>& train_in,
                            const std::vector<AvUtterance>& val_in) {
  const TrainOptions& opts = ropts.train;
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("TrainSystems: " + why);
  std::vector<SystemSpec> specs;
  if (ropts.systems.empty()) {
    specs = TableSystems();
  } else {
    for (const std::string& n : ropts.systems) specs.push_back(FindSystem(n));
  }
  std::vector<std::string> dropped;
  const std::vector<AvUtterance> train =
      PossibleUtterances(train_in, opts.states_per_unit, &dropped);
  const int impossible = static_cast<int>(dropped.size());
  for (const std::string& id : dropped) {
    Log(opts, id + ": fewer frames than states in its utterance model; left out");
  }
  const std::vector<AvUtterance> val = PossibleUtterances(val_in, opts.states_per_unit, nullptr);
  if (train.empty()) throw std::invalid_argument("TrainSystems: no usable training utterance");
  const int audio_dim = static_cast<int>(train[0].audio.cols());
  const int visual_dim = static_cast<int>(train[0].visual.cols());
  const VarianceFloors floors = ComputeVarianceFloors(train);

  auto single = [&](const std::string& name, Feature f, UnitSet units, int max_k) {
    const auto start = std::chrono::steady_clock::now();
    AvModel m = AvModel::Create(name, Structure::kHmm, units, opts.states_per_unit, audio_dim,
                                visual_dim, f);
    if (ropts.flat_start) {
      FlatStart(train, &m);
    } else {
      InitialiseFromAlignment(opts, train, floors, &m);
    }
    TrainOptions o = opts;
    o.max_components = max_k;
    TrainingRecord rec = TrainWithSplitting(o, f, train, val, floors, &m);
    rec.impossible = impossible;
    rec.seconds = Seconds(start);
    return std::make_pair(std::move(m), std::move(rec));
  };
  auto needs = [&](Structure s, UnitSet v) {
    for (const SystemSpec& sp : specs) {
      if (sp.structure == s && sp.visual_units == v) return true;
    }
    return false;
  };
  const bool need_vph = needs(Structure::kMshmm, UnitSet::kPhoneme) ||
                        needs(Structure::kFhmm, UnitSet::kPhoneme) ||
                        needs(Structure::kChmm, UnitSet::kPhoneme);
  const bool need_vvi =
      needs(Structure::kFhmm, UnitSet::kViseme) || needs(Structure::kChmm, UnitSet::kViseme);

  if (opts.progress != nullptr) {
    int stages = 1;
    for (int k = 2; k <= opts.max_components; k *= 2) ++stages;
    const double single_steps = 1 + opts.viterbi_iterations +
                                stages * std::min(opts.split_iterations, opts.max_iterations) +
                                opts.max_iterations;
    const double a = audio_dim / 39.0, v = visual_dim / 39.0;
    opts.progress->Plan(single_steps * a);
    if (need_vph) opts.progress->Plan(single_steps * v);
    if (need_vvi) opts.progress->Plan(single_steps * v);
    for (const SystemSpec& spec : specs) {
      if (spec.structure == Structure::kHmm) opts.progress->Plan(single_steps * (a + v));
      if (spec.structure == Structure::kMshmm) opts.progress->Plan(opts.max_iterations * (a + v));
      if (spec.structure == Structure::kChmm) opts.progress->Plan((1 + opts.max_iterations) * (a + v));
    }
  }

  TrainedSystems out;
  auto a = single("audio-hmm", Feature::kAudio, UnitSet::kPhoneme, opts.max_components);
  out.audio_hmm = a.first;
  out.records.push_back(a.second);
  AvModel vph, vvi;
  if (need_vph) {
    auto v = single("visual-hmm-ph", Feature::kVisual, UnitSet::kPhoneme, opts.max_components);
    vph = std::move(v.first);
    out.records.push_back(std::move(v.second));
  }
  if (need_vvi) {
    auto v = single("visual-hmm-vi", Feature::kVisual, UnitSet::kViseme, opts.max_components);
    vvi = std::move(v.first);
    out.records.push_back(std::move(v.second));
  }

  // A system trained in one stage: its record, and the model into the output.
  auto finish = [&](StageRecord stage, AvModel m, std::chrono::steady_clock::time_point start) {
    TrainingRecord rec;
    rec.name = m.name;
    rec.stages.push_back(stage);
    rec.chosen = 0;
    rec.log_likelihood = stage.log_likelihood;
    rec.val_log_likelihood = stage.val_log_likelihood;
    rec.audio_components = m.NumComponents(Feature::kAudio);
    rec.visual_components = m.NumComponents(Feature::kVisual);
    rec.utterances = static_cast<int>(train.size());
    rec.impossible = impossible;
    rec.seconds = Seconds(start);
    out.systems.push_back(std::move(m));
    out.records.push_back(std::move(rec));
  };
  for (const SystemSpec& spec : specs) {
    const auto start = std::chrono::steady_clock::now();
    if (spec.structure == Structure::kHmm) {
      auto j = single(spec.name, Feature::kJoint, UnitSet::kPhoneme, opts.max_components);
      out.systems.push_back(std::move(j.first));
      out.records.push_back(std::move(j.second));
      continue;
    }
    const AvModel& vis = spec.visual_units == UnitSet::kPhoneme ? vph : vvi;
    AvModel m = AvModel::CreateSystem(spec, opts.states_per_unit, audio_dim, visual_dim);
    if (spec.structure == Structure::kMshmm) {
      m.chains[0].streams[0] = out.audio_hmm.chains[0].streams[0];
      m.chains[0].streams[1] = vis.chains[0].streams[0];
      m.chains[0].stay = out.audio_hmm.chains[0].stay;
    } else {
      m.chains[0].streams = out.audio_hmm.chains[0].streams;
      m.chains[1].streams = vis.chains[0].streams;
      if (spec.structure == Structure::kFhmm) {
        m.chains[0].stay = out.audio_hmm.chains[0].stay;
        m.chains[1].stay = vis.chains[0].stay;
      } else {
        // Every column Eq. 19 allows starts from the single chain's P(stay); a Viterbi pass of
        // the coupled model then estimates the 3-D tables (Appendix A: Viterbi in the E step for
        // the initial values).
        m.chains[0].stay.col(1) = out.audio_hmm.chains[0].stay.col(0);
        m.chains[0].stay.col(2) = out.audio_hmm.chains[0].stay.col(0);
        m.chains[1].stay.col(0) = vis.chains[0].stay.col(0);
        m.chains[1].stay.col(1) = vis.chains[0].stay.col(0);
        const AvAccumulator vacc =
            AccumulateAll(m, train, AvAccumulator::Mode::kViterbi, opts.num_threads);
        AvUpdateOptions up = opts.update;
        up.update_densities = false;
        up.transition_prior = 1.0;
        UpdateAvModel(up, vacc, floors, &m);
        Advance(opts, StepCost(m));
        Log(opts, spec.name + " Viterbi initialisation of the coupled transitions: best path " +
                      Fixed(vacc.log_likelihood() / std::max<int64_t>(1, vacc.frames()), 3) +
                      " per frame");
      }
    }
    if (spec.structure == Structure::kFhmm) {
      // The FHMM's posterior factorises (each stream depends on its own chain), so its EM is the
      // two chains' EMs side by side, and those have just run: the audio-hmm's and the visual
      // HMM's final stages. Running them again would repeat the same computation. Its per-frame
      // log-likelihood is their sum; a chain that converged first keeps its last value.
      const TrainingRecord& ra = out.records[0];
      const TrainingRecord* rv = nullptr;
      for (const TrainingRecord& r : out.records) {
        if (r.name == vis.name) rv = &r;
      }
      StageRecord stage;
      stage.components = std::max(m.NumComponents(Feature::kAudio), m.NumComponents(Feature::kVisual));
      const size_t n = std::max(ra.log_likelihood.size(), rv->log_likelihood.size());
      for (size_t i = 0; i < n; ++i) {
        stage.log_likelihood.push_back(
            ra.log_likelihood[std::min(i, ra.log_likelihood.size() - 1)] +
            rv->log_likelihood[std::min(i, rv->log_likelihood.size() - 1)]);
      }
      stage.converged = ra.stages.back().converged && rv->stages.back().converged;
      stage.val_log_likelihood = AverageLogLikelihood(m, val, opts.num_threads);
      Log(opts, spec.name + ": the chains of audio-hmm and " + vis.name + ", validation " +
                    Fixed(stage.val_log_likelihood, 4) + " per frame");
      finish(std::move(stage), std::move(m), start);
      continue;
    }
    StageRecord stage = RunEm(opts, train, floors, &m);
    stage.val_log_likelihood = AverageLogLikelihood(m, val, opts.num_threads);
    finish(std::move(stage), std::move(m), start);
  }
  return out;
}

}  // namespace chmm
