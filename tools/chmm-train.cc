// chmm-train: trains everything the A/V conversion needs from a GRID folder (Fig. 1's AV modelling
// phase, Fig. 4): the appearance model, the recognition model and the six systems of Table 2, and
// writes them as one model bundle (bundle.h) with BUNDLE/training.json.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "chmm-media.h"
#include "chmm/appearance.h"
#include "chmm/av_model.h"
#include "chmm/bundle.h"
#include "chmm/corpus.h"
#include "chmm/evaluation.h"
#include "chmm/mfcc.h"
#include "chmm/mouth_renderer.h"
#include "chmm/recognizer.h"
#include "chmm/training.h"
#include "chmm/units.h"
#include "cli.h"
#include "frontend.h"

namespace {

const char kUsage[] =
    "Usage: chmm-train --data DIR --list FILE --val FILE --out BUNDLE [OPTIONS]\n"
    "\n"
    "Trains the eigenmouth appearance model, the recognition model (an audio HMM of phoneme\n"
    "states) and the AV systems of the paper's Table 2 on the sentences of FILE from a GRID folder\n"
    "(either layout), choosing mixture counts on the sentences of the --val FILE, and writes them\n"
    "all to the bundle folder BUNDLE with BUNDLE/training.json.\n"
    "\n"
    "Options:\n"
    "  --systems LIST       comma-separated, from ph-hmm, ph-mshmm, ph-fhmm, ph-vi-fhmm,\n"
    "                       ph-chmm, ph-vi-chmm (default: all six)\n"
    "  --cache DIR          keep each sentence's MFCCs and mouth crops here and reuse them (the\n"
    "                       mouth tracking is most of the time of a first run)\n"
    "  --limit N            only the first N sentences of FILE\n"
    "  --val-limit N        only the first N sentences of the --val FILE\n"
    "  --flat-start         train from the word transcripts and the dictionary alone, without\n"
    "                       the phone alignments (forced for GRID's official layout, which has none)\n"
    "  --states N           emitting states a phoneme or viseme (default 3: HTK's five-state\n"
    "                       model, entry and exit not emitting)\n"
    "  --max-components K   mixture splitting up to K Gaussians a state (default 8)\n"
    "  --max-iterations N   EM iterations a stage, at most (default 8)\n"
    "  --tolerance X        relative log-likelihood gain that ends a stage (default 1e-4)\n"
    "  --threads N          worker threads (default: the machine's cores)\n"
    "  --per-sentence N     crops a training sentence gives the appearance model (default 3)\n"
    "  --jaw-sentences N    training sentences whose frames give the jaw candidates (Sec. 6.2;\n"
    "                       default 40, spread over FILE; 0: no jaw selection)\n"
    "  --jaw-only           only choose new jaw candidates for the existing bundle BUNDLE (the\n"
    "                       rest of it is kept; --val is not needed)\n"
    "  --appearance FILE    use this appearance model instead of training one\n"
    "  --dict FILE          CMUdict-format dictionary (default: Debian's pocketsphinx-en-us)\n"
    "  --audio-data DIR     the second training stage: re-train the audio densities of the\n"
    "  --audio-list FILE    recognition model, the FHMMs and the CHMMs on these sentences' audio\n"
    "                       (a GRID-layout folder: audio and phone alignments or word transcripts)\n"
    "  -h, --help           this text\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-train: %s (try --help)\n", why.c_str());
  return 2;
}

std::string Duration(double s) {
  char buf[32];
  if (s < 60) {
    std::snprintf(buf, sizeof buf, "%.0fs", s);
  } else {
    std::snprintf(buf, sizeof buf, "%dm%02ds", static_cast<int>(s) / 60, static_cast<int>(s) % 60);
  }
  return buf;
}

// A progress bar with ETA on a terminal, a line every tenth otherwise.
// The time left if the rest goes as fast as the share `fraction` took `spent` seconds.
double Eta(double spent, double fraction) {
  return fraction > 0.0 ? spent * (1.0 - fraction) / fraction : 0.0;
}

// One progress bar line on a terminal, drawn over the previous one: label, 30 cells, then `tail`.
void DrawBar(const std::string& label, double fraction, const std::string& tail) {
  const int width = 30;
  const int filled = static_cast<int>(width * std::clamp(fraction, 0.0, 1.0));
  std::fprintf(stderr, "\r%s [%s%s] %s   ", label.c_str(), std::string(filled, '#').c_str(),
               std::string(width - filled, '.').c_str(), tail.c_str());
}

class Progress {
 public:
  explicit Progress(std::string what)
      : what_(std::move(what)), tty_(isatty(2)), start_(std::chrono::steady_clock::now()) {}
  void Update(int done, int total) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const double fraction = total > 0 ? static_cast<double>(done) / total : 1.0;
    const double eta = Eta(elapsed, fraction);
    if (tty_) {
      DrawBar(what_, fraction,
              std::to_string(done) + "/" + std::to_string(total) + ", " + Duration(elapsed) +
                  " elapsed, ETA " + Duration(eta));
      if (done == total) std::fprintf(stderr, "\n");
    } else if (done == total || done * 10 / total != (done - 1) * 10 / total) {
      std::fprintf(stderr, "%s: %d/%d, %s elapsed, ETA %s\n", what_.c_str(), done, total,
                   Duration(elapsed).c_str(), Duration(eta).c_str());
    }
  }

 private:
  std::string what_;
  bool tty_;
  std::chrono::steady_clock::time_point start_;
};

std::string JsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6f", v);
  return buf;
}

std::string JsonList(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + JsonNumber(v[i]);
  return s + "]";
}

std::string RecordJson(const chmm::TrainingRecord& r, const std::string& indent) {
  std::ostringstream o;
  o << "{\n"
    << indent << "  \"log_likelihood\": " << JsonList(r.log_likelihood) << ",\n"
    << indent << "  \"val_log_likelihood\": " << JsonNumber(r.val_log_likelihood) << ",\n"
    << indent << "  \"audio_components\": " << r.audio_components << ",\n"
    << indent << "  \"visual_components\": " << r.visual_components << ",\n"
    << indent << "  \"utterances\": " << r.utterances << ",\n"
    << indent << "  \"left_out\": " << r.impossible << ",\n"
    << indent << "  \"seconds\": " << JsonNumber(r.seconds) << ",\n"
    << indent << "  \"stages\": [";
  for (size_t i = 0; i < r.stages.size(); ++i) {
    const chmm::StageRecord& s = r.stages[i];
    o << (i ? "," : "") << "\n"
      << indent << "    {\"components\": " << s.components
      << ", \"log_likelihood\": " << JsonList(s.log_likelihood)
      << ", \"val_log_likelihood\": " << JsonNumber(s.val_log_likelihood)
      << ", \"converged\": " << (s.converged ? "true" : "false")
      << ", \"chosen\": " << (static_cast<int>(i) == r.chosen ? "true" : "false") << "}";
  }
  o << "\n" << indent << "  ]\n" << indent << "}";
  return o.str();
}

struct Args {
  std::string data, list, val, out, cache, appearance, dict = chmm::kCmuDictPath;
  std::string audio_data, audio_list;
  std::vector<std::string> systems;
  int limit = 0, val_limit = 0, per_sentence = 3, jaw_sentences = 40;
  bool flat_start = false, jaw_only = false;
  chmm::TrainOptions train;
};

std::vector<std::string> Limit(std::vector<std::string> ids, int n) {
  if (n > 0 && static_cast<int>(ids.size()) > n) ids.resize(n);
  return ids;
}

// Jaw selection's candidates (Sec. 6.2): the lower faces of a.jaw_sentences sentences spread over
// the training list (`fes`, in list order), and how their openings follow the audio energy.
// Empty (with a message) when there are too few usable frames.
std::string TrainJaw(const Args& a, const chmm::Corpus& corpus,
                     const std::vector<chmm::tools::SentenceFrontEnd>& fes,
                     const chmm::AppearanceModel& appearance,
                     const std::function<double()>& elapsed) {
  using namespace chmm;
  std::vector<const tools::SentenceFrontEnd*> chosen;
  const size_t n = std::min<size_t>(a.jaw_sentences, fes.size());
  for (size_t j = 0; j < n; ++j) chosen.push_back(&fes[j * fes.size() / n]);
  std::vector<float> peaks;
  const JawPatchSpec spec;
  const std::vector<JawSample> samples =
      tools::CollectJawSamples(corpus, chosen, spec, a.train.num_threads, &peaks);
  try {
    JawBuildOptions jo;
    jo.crop_width = appearance.Width();
    jo.crop_height = appearance.Height();
    jo.face_units_per_pixel = CropSpec().extent / appearance.Width();
    JawCandidates jaw = JawCandidates::Build(spec, samples, jo);
    double mean_peak = 0;
    for (float p : peaks) mean_peak += p;
    jaw.set_typical_peak(peaks.empty() ? 0.0 : mean_peak / static_cast<double>(peaks.size()));
    std::fprintf(stderr,
                 "[%s] jaw candidates: %d from %zu frames of %zu sentences (opening = %.3f + "
                 "%.4f x relative energy, face units)\n",
                 Duration(elapsed()).c_str(), jaw.size(), samples.size(), peaks.size(),
                 jaw.intercept(), jaw.slope());
    return jaw.Serialize();
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "chmm-train: no jaw selection: %s\n", e.what());
    return "";
  }
}

// --jaw-only: new jaw candidates for the bundle at a.out, everything else kept.
int RunJawOnly(const Args& a) {
  using namespace chmm;
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  Bundle b = LoadBundle(a.out);
  const Corpus corpus(a.data);
  const std::vector<std::string> train_ids = Limit(corpus.ReadList(a.list), a.limit);
  if (train_ids.empty()) throw std::runtime_error(a.list + ": no sentences");
  // Only the sentences the candidates come from need their front ends.
  const size_t n = std::min<size_t>(std::max(a.jaw_sentences, 1), train_ids.size());
  std::vector<std::string> ids;
  for (size_t j = 0; j < n; ++j) ids.push_back(train_ids[j * train_ids.size() / n]);
  tools::FrontEndOptions fo;
  fo.cache_dir = a.cache;
  fo.num_threads = a.train.num_threads;
  const std::vector<tools::SentenceFrontEnd> fes = tools::RunFrontEnds(corpus, ids, fo);
  Args all = a;
  all.jaw_sentences = static_cast<int>(n);
  b.jaw_candidates = TrainJaw(all, corpus, fes, b.appearance, elapsed);
  if (b.jaw_candidates.empty()) return 1;
  SaveBundle(b, a.out);
  std::fprintf(stderr, "wrote %s: new jaw-candidates.bin\n", a.out.c_str());
  return 0;
}

int Run(const Args& a) {
  using namespace chmm;
  const auto start = std::chrono::steady_clock::now();
  auto elapsed = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  const Corpus corpus(a.data);
  const bool flat = a.flat_start || !corpus.HasPhoneAlignments();
  if (flat && !a.flat_start) {
    std::fprintf(stderr, "chmm-train: %s has no phone alignments: flat start from the words\n",
                 a.data.c_str());
  }
  const std::vector<std::string> train_ids = Limit(corpus.ReadList(a.list), a.limit);
  const std::vector<std::string> val_ids = Limit(corpus.ReadList(a.val), a.val_limit);
  if (train_ids.empty()) throw std::runtime_error(a.list + ": no sentences");
  const Dictionary dict = Dictionary::Load(a.dict).Subset(GridWords());

  std::vector<std::string> all_ids = train_ids;
  all_ids.insert(all_ids.end(), val_ids.begin(), val_ids.end());
  tools::FrontEndOptions fo;
  fo.cache_dir = a.cache;
  fo.num_threads = a.train.num_threads;
  Progress fe_progress("front ends (MFCC, mouth tracking)");
  fo.progress = [&](int d, int t) { fe_progress.Update(d, t); };
  std::vector<tools::SentenceFrontEnd> fes = tools::RunFrontEnds(corpus, all_ids, fo);
  const double fe_seconds = elapsed();
  int untracked = 0;
  int64_t video_frames = 0;
  for (const auto& fe : fes) {
    untracked += fe.untracked;
    video_frames += fe.video_frames;
  }

  AppearanceModel appearance;
  if (!a.appearance.empty()) {
    appearance = AppearanceModel::Load(a.appearance);
  } else {
    const tools::SentenceFrontEnd& f0 = fes[0];
    AppearanceTrainer trainer(f0.crop_width, f0.crop_height);
    const size_t crop_bytes = size_t(f0.crop_width) * f0.crop_height * 3;
    for (size_t i = 0; i < train_ids.size(); ++i) {
      const tools::SentenceFrontEnd& fe = fes[i];
      for (int k = 0; k < a.per_sentence; ++k) {
        const int frame = static_cast<int>((k + 0.5) * fe.video_frames / a.per_sentence);
        trainer.AcceptCrop(fe.crops.data() + size_t(frame) * crop_bytes);
      }
    }
    AppearanceTrainerOptions ao;
    ao.num_threads = a.train.num_threads;
    appearance = trainer.Train(ao);
    appearance.set_attribution(kGridAttribution);
    std::fprintf(stderr,
                 "[%s] appearance model: %lld crops, %.1f%% of the variance in %d coefficients\n",
                 Duration(elapsed()).c_str(), static_cast<long long>(trainer.NumCrops()),
                 100.0 * appearance.VariancePreserved(), appearance.FeatureDim());
  }

  // The performance refinement's typical mouths (Sec. 6.1): chosen among every 5th video frame of
  // the training sentences.
  std::string typical_bytes;
  {
    const int crop_size = appearance.CropSize();
    std::vector<uint8_t> pool;
    for (size_t i = 0; i < train_ids.size(); ++i) {
      const tools::SentenceFrontEnd& fe = fes[i];
      if (static_cast<size_t>(fe.video_frames) * crop_size > fe.crops.size()) continue;
      for (int f = 0; f < fe.video_frames; f += 5) {
        const uint8_t* c = fe.crops.data() + size_t(f) * crop_size;
        pool.insert(pool.end(), c, c + crop_size);
      }
    }
    const int64_t n = static_cast<int64_t>(pool.size() / crop_size);
    if (n > 0 && fes[0].crop_width == appearance.Width() &&
        fes[0].crop_height == appearance.Height()) {
      const TypicalMouths typical = TypicalMouths::Select(appearance, pool.data(), n);
      typical_bytes = typical.Serialize();
      std::fprintf(stderr, "[%s] typical mouths: %d of %lld training frames\n",
                   Duration(elapsed()).c_str(), typical.size(), static_cast<long long>(n));
    }
  }

  // Jaw selection's candidates (Sec. 6.2).
  std::string jaw_bytes;
  if (a.jaw_sentences > 0) {
    const std::vector<tools::SentenceFrontEnd> train_fes(fes.begin(), fes.begin() + train_ids.size());
    jaw_bytes = TrainJaw(a, corpus, train_fes, appearance, elapsed);
  }

  std::vector<AvUtterance> train, val;
  for (size_t i = 0; i < fes.size(); ++i) {
    AvUtterance u;
    u.id = fes[i].id;
    u.audio = fes[i].mfcc;
    u.visual = tools::VisualFeatures(appearance, fes[i]);
    tools::Label(corpus, u.id, flat, dict, &u);
    (i < train_ids.size() ? train : val).push_back(std::move(u));
  }
  fes.clear();
  fes.shrink_to_fit();

  RecipeOptions ro;
  ro.train = a.train;
  // On a terminal, a bar with ETA under the log lines; elsewhere the lines alone.
  const bool tty = isatty(2);
  const double models_start = elapsed();
  double fraction = 0.0;
  auto bar = [&] {
    char percent[16];
    std::snprintf(percent, sizeof percent, "%3.0f%%", 100.0 * fraction);
    DrawBar("training", fraction,
            std::string(percent) + ", ETA " + Duration(Eta(elapsed() - models_start, fraction)));
  };
  TrainingProgress progress([&](double f) {
    fraction = f;
    if (tty) bar();
  });
  ro.train.progress = &progress;
  ro.train.log = [&](const std::string& line) {
    std::fprintf(stderr, "%s[%s] %s\n", tty ? "\r\033[K" : "", Duration(elapsed()).c_str(),
                 line.c_str());
    if (tty) bar();
  };
  ro.systems = a.systems;
  ro.flat_start = flat;
  TrainedSystems trained = TrainSystems(ro, train, val);
  if (tty) std::fprintf(stderr, "\r\033[K");

  std::vector<std::pair<std::string, StageRecord>> second;
  if (!a.audio_data.empty()) {
    const Corpus audio_corpus(a.audio_data);
    const bool audio_flat = !audio_corpus.HasPhoneAlignments();
    std::vector<AvUtterance> extra;
    for (const std::string& id : audio_corpus.ReadList(a.audio_list)) {
      AvUtterance u;
      u.id = id;
      const std::vector<float> pcm = media::DecodeAudio(audio_corpus.MediaPath(id), 16000);
      int64_t frames = 0;
      const std::vector<float> m = ComputeMfcc(MfccOptions(), pcm.data(), pcm.size(), &frames);
      u.audio = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic,
                                               Eigen::RowMajor>>(m.data(), frames, 39);
      tools::Label(audio_corpus, id, audio_flat, dict, &u);
      extra.push_back(std::move(u));
    }
    // The paper's set: the AV corpus's audio and the extra audio together.
    for (const AvUtterance& u : train) extra.push_back(u.AudioOnly());
    second.emplace_back("recognition", RetrainAudio(ro.train, extra, &trained.audio_hmm));
    for (AvModel& m : trained.systems) {
      if (m.structure == Structure::kFhmm || m.structure == Structure::kChmm) {
        second.emplace_back(m.name, RetrainAudio(ro.train, extra, &m));
      }
    }
  }
  const double model_seconds = elapsed() - models_start;

  // How the recognition model's alignment of the validation sentences compares with the shared
  // phone alignment (where the word-derived labels of a flat start match its phonemes).
  AlignmentAgreement agreement;
  if (corpus.HasPhoneAlignments()) {
    std::vector<AvUtterance> check;
    for (const AvUtterance& u : val) {
      AvUtterance c;
      c.id = u.id;
      c.audio = u.audio;
      LabelsFromPhones(corpus.Phones(u.id), c.NumFrames(), corpus.PhoneAlignmentPath(u.id),
                       &c.phonemes, &c.phoneme_starts);
      if (c.phonemes == u.phonemes) check.push_back(std::move(c));
    }
    agreement = CompareAlignments(trained.audio_hmm, check);
    std::fprintf(stderr,
                 "recognition model against the shared phone alignment (%d validation sentences, "
                 "%d boundaries): mean |difference| %.1f ms, %.1f%% within 20 ms\n",
                 agreement.utterances, agreement.boundaries, agreement.mean_abs_ms,
                 100.0 * agreement.within_20ms);
  }

  std::ostringstream js;
  js << "{\n  \"attribution\": \"GRID corpus, Cooke et al. 2006, CC BY 4.0\",\n"
     << "  \"train_sentences\": " << train.size() << ",\n"
     << "  \"val_sentences\": " << val.size() << ",\n"
     << "  \"labels\": \"" << (flat ? "flat start from word transcripts" : "phone alignments")
     << "\",\n"
     << "  \"states_per_unit\": " << a.train.states_per_unit << ",\n"
     << "  \"video_frames\": " << video_frames << ",\n"
     << "  \"untracked_video_frames\": " << untracked << ",\n"
     << "  \"appearance_variance_preserved\": " << JsonNumber(appearance.VariancePreserved())
     << ",\n"
     << "  \"front_end_seconds\": " << JsonNumber(fe_seconds) << ",\n"
     << "  \"model_seconds\": " << JsonNumber(model_seconds) << ",\n"
     << "  \"alignment_agreement\": {\"utterances\": " << agreement.utterances
     << ", \"boundaries\": " << agreement.boundaries
     << ", \"mean_abs_ms\": " << JsonNumber(agreement.mean_abs_ms)
     << ", \"within_20ms\": " << JsonNumber(agreement.within_20ms) << "},\n"
     << "  \"systems\": {";
  bool first = true;
  auto emit = [&](const std::string& key, const TrainingRecord& r) {
    js << (first ? "" : ",") << "\n    \"" << key << "\": " << RecordJson(r, "    ");
    first = false;
  };
  std::vector<const TrainingRecord*> parts;
  for (const TrainingRecord& r : trained.records) {
    bool is_system = false;
    for (const AvModel& m : trained.systems) is_system |= m.name == r.name;
    if (is_system) emit(r.name, r);
    else parts.push_back(&r);
  }
  js << "\n  },\n  \"single_modality\": {";
  first = true;
  for (const TrainingRecord* r : parts) emit(r->name, *r);
  js << "\n  }";
  if (!second.empty()) {
    js << ",\n  \"second_stage\": {";
    first = true;
    for (const auto& [name, s] : second) {
      js << (first ? "" : ",") << "\n    \"" << name << "\": {\"log_likelihood\": "
         << JsonList(s.log_likelihood) << "}";
      first = false;
    }
    js << "\n  }";
  }
  js << "\n}\n";

  // The recogniser's phone bigram, and the oracle's mean visual parameters per phoneme state (5
  // states a phoneme, as the evaluation defines them) from the training frames: their phone
  // alignment, or the recognition model's where there is none (a flat start).
  PhoneBigram bigram;
  for (AvUtterance& u : train) {
    bigram.Add(u.phonemes);
    if (u.phoneme_starts.size() != u.phonemes.size() + 1) {
      std::vector<int> starts = AlignPhonemes(trained.audio_hmm, u.AudioOnly());
      if (!starts.empty()) {
        starts.push_back(u.NumFrames());
        u.phoneme_starts = std::move(starts);
      }
    }
  }

  Bundle b;
  b.phone_bigram = bigram.ToText();
  b.state_means = StateMeans::Estimate(train, kOracleStates).Serialize();
  b.typical_mouths = std::move(typical_bytes);
  b.jaw_candidates = std::move(jaw_bytes);
  b.appearance = std::move(appearance);
  b.recognition = trained.audio_hmm;
  b.recognition.name = "recognition";
  b.systems = std::move(trained.systems);
  b.dictionary =
      ";;; GRID's 51 words from CMUdict (Carnegie Mellon University, BSD licence; Debian's\n"
      ";;; pocketsphinx-en-us cmudict-en-us.dict), stress removed.\n" +
      dict.ToText();
  b.training_json = js.str();
  b.attribution = std::string(kGridAttribution) +
                  "\nPronunciations: CMUdict, Carnegie Mellon University (BSD licence).";
  SaveBundle(b, a.out);
  std::fprintf(stderr, "wrote %s: %zu systems; front ends %s, models %s, total %s\n",
               a.out.c_str(), b.systems.size(), Duration(fe_seconds).c_str(),
               Duration(model_seconds).c_str(), Duration(elapsed()).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  a.train.num_threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--flat-start") {
      a.flat_start = true;
      continue;
    }
    if (arg == "--jaw-only") {
      a.jaw_only = true;
      continue;
    }
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const char* v = argv[++i];
    try {
      if (arg == "--data") a.data = v;
      else if (arg == "--list") a.list = v;
      else if (arg == "--val") a.val = v;
      else if (arg == "--out") a.out = v;
      else if (arg == "--cache") a.cache = v;
      else if (arg == "--appearance") a.appearance = v;
      else if (arg == "--dict") a.dict = v;
      else if (arg == "--audio-data") a.audio_data = v;
      else if (arg == "--audio-list") a.audio_list = v;
      else if (arg == "--limit") a.limit = chmm::tools::IntOption(arg, v, 1, 1 << 30);
      else if (arg == "--val-limit") a.val_limit = chmm::tools::IntOption(arg, v, 1, 1 << 30);
      else if (arg == "--per-sentence") a.per_sentence = chmm::tools::IntOption(arg, v, 1, 1000);
      else if (arg == "--jaw-sentences") a.jaw_sentences = chmm::tools::IntOption(arg, v, 0, 100000);
      else if (arg == "--states") a.train.states_per_unit = chmm::tools::IntOption(arg, v, 1, 16);
      else if (arg == "--max-components")
        a.train.max_components = chmm::tools::IntOption(arg, v, 1, 1024);
      else if (arg == "--max-iterations")
        a.train.max_iterations = chmm::tools::IntOption(arg, v, 1, 1000);
      else if (arg == "--threads") a.train.num_threads = chmm::tools::IntOption(arg, v, 1, 256);
      else if (arg == "--tolerance") {
        char* end = nullptr;
        a.train.tolerance = std::strtod(v, &end);
        if (end == v || *end != '\0' || !(a.train.tolerance >= 0.0)) {
          return Usage("--tolerance wants a number >= 0, not '" + std::string(v) + "'");
        }
      } else if (arg == "--systems") {
        for (const std::string& n : chmm::tools::SystemsOption(v)) a.systems.push_back(n);
      } else {
        return Usage("unknown option " + arg);
      }
    } catch (const std::exception& e) {
      return Usage(e.what());
    }
  }
  if (a.jaw_only) {
    if (a.data.empty() || a.list.empty() || a.out.empty()) {
      return Usage("--jaw-only needs --data, --list and --out");
    }
    if (a.jaw_sentences < 1) return Usage("--jaw-only needs --jaw-sentences of at least 1");
    try {
      return RunJawOnly(a);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "chmm-train: %s\n", e.what());
      return 1;
    }
  }
  if (a.data.empty() || a.list.empty() || a.val.empty() || a.out.empty()) {
    return Usage("--data, --list, --val and --out are required");
  }
  if (a.audio_data.empty() != a.audio_list.empty()) {
    return Usage("--audio-data and --audio-list go together");
  }
  try {
    return Run(a);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-train: %s\n", e.what());
    return 1;
  }
}
