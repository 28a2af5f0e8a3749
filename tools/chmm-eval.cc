// chmm-eval: the paper's objective evaluation (Sec. 7.2, Table 3) on any folder of the GRID layout.
// Each sentence's audio is recognised once, converted by every system of the bundle, and the
// predicted visual parameters are compared with the ones the bundle's appearance model measures
// on the sentence's own video: AMSE (Eq. 20) and ACC (Eq. 21) over all frames, with an oracle and
// the single-state baseline beside them.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "chmm-media.h"
#include "chmm/binio.h"
#include "chmm/bundle.h"
#include "chmm/corpus.h"
#include "chmm/evaluation.h"
#include "chmm/fileutil.h"
#include "chmm/mfcc.h"
#include "chmm/noise.h"
#include "chmm/parallel.h"
#include "chmm/recognizer.h"
#include "chmm/resample.h"
#include "chmm/stream_converter.h"
#include "chmm/training.h"
#include "chmm/units.h"
#include "cli.h"
#include "frontend.h"
#include "plot.h"

namespace {

const char kUsage[] =
    "Usage: chmm-eval --data DIR --list FILE --bundle BUNDLE --json OUT.json [OPTIONS]\n"
    "\n"
    "Converts the audio of the sentences of FILE (a GRID folder of either layout) with every\n"
    "system of BUNDLE and scores the predicted visual parameters against the ones the bundle's\n"
    "appearance model measures on each sentence's video: AMSE (Eq. 20) and ACC (Eq. 21) over all\n"
    "video frames (25 Hz), as in the paper's Table 3. Writes OUT.json and prints a table.\n"
    "\n"
    "Options:\n"
    "  --plots DIR          PNG figures: predicted vs actual first coefficient (Fig. 7, 11) and\n"
    "                       the conversion's objective per iteration (Fig. 10)\n"
    "  --systems LIST       comma-separated systems of the bundle (default: all)\n"
    "  --cache DIR          the front ends' cache (as chmm-train's --cache)\n"
    "  --limit N            only the first N sentences of FILE\n"
    "  --grammar G          phone-loop (default: the phone bigram) or grid-words (GRID's grammar)\n"
    "  --max-iterations N   conversion EM iterations at most (default 10)\n"
    "  --tolerance X        relative change that ends the conversion (default 1e-3)\n"
    "  --weighting W        the M step's component weights: posterior (default; EM, A.15),\n"
    "                       printed (Eq. 9 as printed, w counted twice) or prior (state\n"
    "                       occupation x component weight)\n"
    "  --merge-visual       convert with each visual GMM merged into one Gaussian (its mean and\n"
    "                       variance); the visual chain's posteriors then follow the audio more\n"
    "  --lm-scale X         language model scale of the recogniser (default 8)\n"
    "  --insertion-penalty X  log penalty a phoneme (default -4)\n"
    "  --threads N          worker threads (default: the machine's cores)\n"
    "\n"
    "Noise (the audio decoded again, the noise added, the MFCCs recomputed; video unchanged):\n"
    "  --noise KINDS        also score every system with white and/or babble noise added to the\n"
    "                       audio (comma-separated: white,babble), at each SNR of --snr\n"
    "  --snr LIST           comma-separated SNRs in dB over each whole sentence (default 20,10,0)\n"
    "  --babble-talkers N   babble is N other sentences of DIR spoken at once, none of FILE's\n"
    "                       (default 6)\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-eval: %s\n(chmm-eval --help for usage)\n", why.c_str());
  return 2;
}

struct Args {
  std::string data, list, bundle, json, plots, cache;
  std::vector<std::string> systems;
  std::vector<std::string> noise_kinds;  // "white", "babble"
  std::vector<double> snrs;
  int babble_talkers = 6;
  int limit = 0, threads = 2;
  bool merge_visual = false;
  chmm::StreamConverterOptions conv;
};

// What one sentence gives, at 25 Hz.
struct SentenceResult {
  std::string id;
  Eigen::MatrixXf actual;
  std::map<std::string, Eigen::MatrixXf> predicted;  // system -> frames x P
  std::map<std::string, std::vector<double>> objective;
  std::map<std::string, int> iterations;
  std::map<std::string, double> system_cpu;  // conversion only, thread CPU seconds
  double recognition_cpu = 0.0;
  Eigen::MatrixXf oracle, viterbi, reference_phones;
  std::vector<chmm::PhonemeId> ref_phonemes;
  chmm::ErrorCounts errors;
  double audio_seconds = 0.0, cpu_seconds = 0.0;
};

// The mean correlation of the first three coefficients (red 1-3), where most of the mouth's shape
// is.
double FirstThree(const chmm::ScoreAccumulator& acc) {
  return (acc.Correlation(0) + acc.Correlation(1) + acc.Correlation(2)) / 3.0;
}

std::string ScoresJson(const chmm::ScoreAccumulator& acc) {
  const chmm::Scores s = acc.Result();
  const double first3 = FirstThree(acc);
  return "{\"amse\": " + chmm::tools::JsonNumber(s.amse) +
         ", \"acc\": " + chmm::tools::JsonNumber(s.acc) +
         ", \"acc_first_three\": " + chmm::tools::JsonNumber(first3) +
         ", \"first_coefficient_correlation\": " + chmm::tools::JsonNumber(acc.Correlation(0)) +
         "}";
}

// The scores of every system in one noise condition.
struct NoiseCondition {
  std::string kind;  // "white" or "babble"
  double snr_db = 0.0;
  std::map<std::string, chmm::ScoreAccumulator> scores;
  chmm::ErrorCounts errors;
};

// Babble's talkers: `count` sentences of the corpus spread over those not in `exclude`, decoded and
// with their leading and trailing silence cut.
std::vector<std::vector<float>> BabbleTalkers(const chmm::Corpus& corpus,
                                              const std::vector<std::string>& exclude, int count,
                                              std::vector<std::string>* chosen) {
  std::vector<std::string> pool;
  for (const std::string& id : corpus.Ids()) {
    if (std::find(exclude.begin(), exclude.end(), id) == exclude.end()) pool.push_back(id);
  }
  if (static_cast<int>(pool.size()) < count) {
    throw std::runtime_error("--babble-talkers " + std::to_string(count) + ": " + corpus.dir() +
                             " has only " + std::to_string(pool.size()) +
                             " sentences outside the list");
  }
  std::vector<std::vector<float>> talkers;
  for (int k = 0; k < count; ++k) {
    const std::string& id = pool[pool.size() * k / count];
    std::vector<float> t =
        chmm::TrimSilence(chmm::media::DecodeAudio(corpus.MediaPath(id), 16000), 16000);
    if (t.empty()) throw std::runtime_error(corpus.MediaPath(id) + ": silence only (babble)");
    talkers.push_back(std::move(t));
    chosen->push_back(id);
  }
  return talkers;
}

// Every system scored again on the sentences of `results` with noise added to their audio, one
// condition per kind and SNR. The recognition and the conversion run as on clean speech; the
// ground truth (the video's parameters) stays the clean run's.
std::vector<NoiseCondition> ScoreInNoise(const Args& a, const chmm::Corpus& corpus,
                                         const std::vector<const chmm::AvModel*>& systems,
                                         const chmm::Recognizer& recognizer,
                                         const std::vector<SentenceResult>& results,
                                         std::vector<std::string>* babble_ids) {
  using namespace chmm;
  std::vector<std::vector<float>> talkers;
  if (std::find(a.noise_kinds.begin(), a.noise_kinds.end(), "babble") != a.noise_kinds.end()) {
    std::vector<std::string> ids;
    for (const SentenceResult& r : results) ids.push_back(r.id);
    talkers = BabbleTalkers(corpus, ids, a.babble_talkers, babble_ids);
  }
  std::vector<std::vector<float>> clean(results.size());
  std::vector<NoiseCondition> out;
  for (const std::string& kind : a.noise_kinds) {
    for (double snr : a.snrs) {
      std::fprintf(stderr, "%s noise at %g dB ...\n", kind.c_str(), snr);
      // Per sentence, then accumulated in sentence order (the same figures whatever the threads).
      std::vector<std::map<std::string, Eigen::MatrixXf>> predicted(results.size());
      std::vector<ErrorCounts> errors(results.size());
      std::vector<std::string> failures(results.size());
      RunWorkers(a.threads, [&](int w) {
        for (size_t i = w; i < results.size(); i += a.threads) {
          try {
            const SentenceResult& r = results[i];
            if (clean[i].empty()) clean[i] = media::DecodeAudio(corpus.MediaPath(r.id), 16000);
            std::vector<float> audio = clean[i];
            const std::string key = r.id + "/" + kind + "/" + std::to_string(snr);
            const uint64_t seed = binio::Fnv1a64(key.data(), key.size());
            AddNoiseAtSnr(&audio,
                          kind == "white" ? WhiteNoise(audio.size(), seed)
                                          : Babble(talkers, audio.size(), seed),
                          snr);
            int64_t frames = 0;
            const std::vector<float> m =
                ComputeMfcc(MfccOptions(), audio.data(), audio.size(), &frames);
            if (frames < 1) throw std::runtime_error("audio too short for one MFCC frame");
            const Eigen::MatrixXf mfcc = Eigen::Map<
                const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                m.data(), frames, 39);
            const Recognition rec = recognizer.Recognize(mfcc);
            if (!rec.ok) throw std::runtime_error("no recognition path");
            errors[i] = PhoneErrors(r.ref_phonemes, rec.Labels());
            for (const AvModel* sys : systems) {
              predicted[i][sys->name] = AudioToVideoRate(
                  ConvertRecognized(*sys, mfcc, rec, a.conv).visual, r.actual.rows());
            }
          } catch (const std::exception& e) {
            failures[i] = e.what();
          }
        }
      });
      NoiseCondition c;
      c.kind = kind;
      c.snr_db = snr;
      for (size_t i = 0; i < results.size(); ++i) {
        if (!failures[i].empty()) {
          throw std::runtime_error(results[i].id + " (" + kind + " noise): " + failures[i]);
        }
        for (const auto& [name, p] : predicted[i]) c.scores[name].Add(p, results[i].actual);
        c.errors.reference += errors[i].reference;
        c.errors.substitutions += errors[i].substitutions;
        c.errors.deletions += errors[i].deletions;
        c.errors.insertions += errors[i].insertions;
      }
      out.push_back(std::move(c));
    }
  }
  return out;
}

int Run(const Args& a) {
  using namespace chmm;
  const auto t0 = std::chrono::steady_clock::now();
  Bundle bundle = LoadBundle(a.bundle);
  if (a.merge_visual) {
    for (AvModel& m : bundle.systems) MergeAvMixtures(&m, Feature::kVisual);
  }
  const Corpus corpus(a.data);
  std::vector<std::string> ids = corpus.ReadList(a.list);
  if (a.limit > 0 && static_cast<int>(ids.size()) > a.limit) ids.resize(a.limit);
  if (ids.empty()) throw std::runtime_error(a.list + ": no sentences");

  std::vector<const AvModel*> systems;
  if (a.systems.empty()) {
    for (const AvModel& m : bundle.systems) systems.push_back(&m);
  } else {
    for (const std::string& n : a.systems) systems.push_back(&bundle.System(n));
  }
  if (systems.empty()) throw std::runtime_error(a.bundle + ": no systems");
  const AvModel* chmm_system = nullptr;  // the timed system, the baselines' model
  for (const AvModel* m : systems) {
    if (m->name == "ph-vi-chmm") chmm_system = m;
  }
  if (chmm_system == nullptr) chmm_system = systems.back();

  const Dictionary dict = bundle.Pronunciations();
  const Recognizer recognizer(bundle.recognition, bundle.Bigram(), dict, a.conv.recognizer);
  StateMeans oracle_means;
  if (!bundle.state_means.empty()) {
    oracle_means = StateMeans::Parse(bundle.state_means, a.bundle + "/state-means.bin");
  } else {
    std::fprintf(stderr,
                 "chmm-eval: %s has no state-means.bin (made before chmm-train wrote "
                 "it): no oracle\n",
                 a.bundle.c_str());
  }
  const bool from_words = !corpus.HasPhoneAlignments();

  std::fprintf(stderr, "front ends of %zu sentences ...\n", ids.size());
  tools::FrontEndOptions fo;
  fo.cache_dir = a.cache;
  fo.num_threads = a.threads;
  std::vector<tools::SentenceFrontEnd> fes = tools::RunFrontEnds(corpus, ids, fo);

  std::vector<SentenceResult> results(fes.size());
  std::vector<std::string> failures(fes.size());
  std::atomic<int> done{0};
  RunWorkers(a.threads, [&](int w) {
    for (size_t i = w; i < fes.size(); i += a.threads) {
      SentenceResult& r = results[i];
      try {
        const tools::SentenceFrontEnd& fe = fes[i];
        r.id = fe.id;
        AvUtterance ref;
        ref.id = fe.id;
        ref.audio = fe.mfcc;
        tools::Label(corpus, fe.id, from_words, dict, &ref);
        if (from_words) {  // no phone alignment: the recognition model's forced alignment
          const Recognition f = recognizer.Align(ref.audio, ref.phonemes);
          if (f.ok) {
            ref.phonemes = f.Labels();
            ref.phoneme_starts.clear();
            for (const TimedUnit& u : f.phones) ref.phoneme_starts.push_back(u.start);
            ref.phoneme_starts.push_back(ref.NumFrames());
          }
        }
        r.ref_phonemes = ref.phonemes;
        const int video = fe.video_frames;
        r.actual = AudioToVideoRate(tools::VisualFeatures(bundle.appearance, fe), video);
        r.audio_seconds = fe.mfcc.rows() / 100.0;

        const double c0 = chmm::tools::ThreadCpuSeconds();
        const Recognition rec = recognizer.Recognize(fe.mfcc);
        if (!rec.ok) throw std::runtime_error("no recognition path");
        const double recognition_cpu = chmm::tools::ThreadCpuSeconds() - c0;
        r.recognition_cpu = recognition_cpu;
        r.errors = PhoneErrors(ref.phonemes, rec.Labels());
        for (const AvModel* m : systems) {
          const double c1 = chmm::tools::ThreadCpuSeconds();
          const SegmentResult s = ConvertRecognized(*m, fe.mfcc, rec, a.conv);
          r.system_cpu[m->name] = chmm::tools::ThreadCpuSeconds() - c1;
          if (m == chmm_system) r.cpu_seconds = recognition_cpu + r.system_cpu[m->name];
          r.predicted[m->name] = AudioToVideoRate(s.visual, video);
          r.objective[m->name] = s.objective;
          r.iterations[m->name] = s.iterations;
        }
        // Baselines with the timed system: the single-state Viterbi prediction (no EM), and the
        // conversion from the reference phonemes (a perfect recogniser).
        StreamConverterOptions vo = a.conv;
        vo.viterbi_only = true;
        r.viterbi =
            AudioToVideoRate(ConvertRecognized(*chmm_system, fe.mfcc, rec, vo).visual, video);
        if (ref.phoneme_starts.size() == ref.phonemes.size() + 1) {
          Recognition truth;
          truth.ok = true;
          for (size_t k = 0; k < ref.phonemes.size(); ++k) {
            truth.phones.push_back(
                {ref.phonemes[k], ref.phoneme_starts[k], ref.phoneme_starts[k + 1]});
          }
          r.reference_phones = AudioToVideoRate(
              ConvertRecognized(*chmm_system, fe.mfcc, truth, a.conv).visual, video);
          if (!oracle_means.empty()) {
            r.oracle = MovingAverage(
                AudioToVideoRate(oracle_means.Lookup(ref.phonemes, ref.phoneme_starts), video), 3);
          }
        }
      } catch (const std::exception& e) {
        failures[i] = e.what();
      }
      const int n = ++done;
      if (n % 20 == 0 || n == static_cast<int>(fes.size())) {
        std::fprintf(stderr, "converted %d/%zu sentences\n", n, fes.size());
      }
    }
  });
  for (size_t i = 0; i < fes.size(); ++i) {
    if (!failures[i].empty()) throw std::runtime_error(ids[i] + ": " + failures[i]);
  }

  // Scores over all frames, accumulated in sentence order.
  std::map<std::string, ScoreAccumulator> raw, smoothed;
  ScoreAccumulator oracle, viterbi, reference;
  ErrorCounts errors;
  double audio_seconds = 0.0, cpu_seconds = 0.0;
  long frames = 0;
  for (const SentenceResult& r : results) {
    for (const auto& [name, p] : r.predicted) {
      raw[name].Add(p, r.actual);
      smoothed[name].Add(MovingAverage(p, 3), r.actual);
    }
    if (r.oracle.rows() > 0) oracle.Add(r.oracle, r.actual);
    viterbi.Add(r.viterbi, r.actual);
    if (r.reference_phones.rows() > 0) reference.Add(r.reference_phones, r.actual);
    errors.reference += r.errors.reference;
    errors.substitutions += r.errors.substitutions;
    errors.deletions += r.errors.deletions;
    errors.insertions += r.errors.insertions;
    audio_seconds += r.audio_seconds;
    cpu_seconds += r.cpu_seconds;
    frames += r.actual.rows();
  }

  std::vector<std::string> babble_ids;
  const std::vector<NoiseCondition> noise =
      a.noise_kinds.empty() ? std::vector<NoiseCondition>()
                            : ScoreInNoise(a, corpus, systems, recognizer, results, &babble_ids);
  double recognition_cpu = 0.0;
  std::map<std::string, double> system_cpu;
  for (const SentenceResult& r : results) {
    recognition_cpu += r.recognition_cpu;
    for (const auto& [name, sec] : r.system_cpu) system_cpu[name] += sec;
  }

  std::ostringstream js;
  js << "{\n  \"attribution\": \""
     << "GRID corpus, Cooke et al. 2006, CC BY 4.0"
     << "\",\n";
  js << "  \"data\": \"" << corpus.dir() << "\", \"list\": \"" << a.list
     << "\", \"sentences\": " << ids.size() << ",\n";
  js << "  \"frame_rate\": 25,\n  \"systems\": {";
  bool first = true;
  for (const AvModel* m : systems) {
    const chmm::Scores sm = smoothed[m->name].Result();
    double iters = 0.0;
    for (const SentenceResult& r : results) iters += r.iterations.at(m->name);
    std::string s = ScoresJson(raw[m->name]);
    s.pop_back();
    js << (first ? "" : ",") << "\n    \"" << m->name << "\": " << s
       << ", \"amse_smoothed\": " << chmm::tools::JsonNumber(sm.amse)
       << ", \"acc_smoothed\": " << chmm::tools::JsonNumber(sm.acc)
       << ", \"mean_iterations\": " << chmm::tools::JsonNumber(iters / results.size())
       << ", \"cpu_seconds\": " << chmm::tools::JsonNumber(system_cpu[m->name]) << "}";
    first = false;
  }
  js << "\n  },\n";
  if (oracle.Result().frames > 0) js << "  \"oracle\": " << ScoresJson(oracle) << ",\n";
  js << "  \"viterbi_baseline\": {\"system\": \"" << chmm_system->name
     << "\", \"scores\": " << ScoresJson(viterbi) << "},\n";
  if (reference.Result().frames > 0) {
    js << "  \"reference_phones\": {\"system\": \"" << chmm_system->name
       << "\", \"scores\": " << ScoresJson(reference) << "},\n";
  }
  js << "  \"phone_error_rate\": " << chmm::tools::JsonNumber(errors.Rate()) << ",\n";
  js << "  \"phone_errors\": {\"reference\": " << errors.reference
     << ", \"substitutions\": " << errors.substitutions << ", \"deletions\": " << errors.deletions
     << ", \"insertions\": " << errors.insertions << "},\n";
  js << "  \"visual_mixtures\": \"" << (a.merge_visual ? "merged" : "trained") << "\",\n";
  js << "  \"weighting\": \""
     << (a.conv.conversion.weighting == ComponentWeighting::kPosterior ? "posterior"
         : a.conv.conversion.weighting == ComponentWeighting::kPrinted ? "printed"
                                                                       : "prior")
     << "\",\n";
  js << "  \"grammar\": \""
     << (a.conv.recognizer.grammar == RecognizerOptions::Grammar::kGridWords ? "grid-words"
                                                                             : "phone-loop")
     << "\",\n";
  js << "  \"audio_seconds\": " << chmm::tools::JsonNumber(audio_seconds) << ",\n";
  js << "  \"conversion_seconds\": " << chmm::tools::JsonNumber(cpu_seconds) << ",\n";
  js << "  \"recognition_seconds\": " << chmm::tools::JsonNumber(recognition_cpu) << ",\n";
  if (!noise.empty()) {
    js << "  \"noise\": [";
    for (size_t k = 0; k < noise.size(); ++k) {
      const NoiseCondition& c = noise[k];
      js << (k ? "," : "") << "\n    {\"noise\": \"" << c.kind
         << "\", \"snr_db\": " << chmm::tools::JsonNumber(c.snr_db)
         << ", \"phone_error_rate\": " << chmm::tools::JsonNumber(c.errors.Rate())
         << ", \"systems\": {";
      bool first_system = true;
      for (const AvModel* m : systems) {
        js << (first_system ? "" : ", ") << "\"" << m->name
           << "\": " << ScoresJson(c.scores.at(m->name));
        first_system = false;
      }
      js << "}}";
    }
    js << "\n  ],\n  \"noise_snr\": \"over each whole sentence, silences included\",\n";
    if (!babble_ids.empty()) {
      js << "  \"babble_talkers\": [";
      for (size_t k = 0; k < babble_ids.size(); ++k)
        js << (k ? ", " : "") << "\"" << babble_ids[k] << "\"";
      js << "],\n";
    }
  }
  js << "  \"conversion_system\": \"" << chmm_system->name << "\",\n";
  js << "  \"frames\": " << frames << ",\n";
  // How well the appearance model describes this folder's mouths: every 5th frame of up to 50
  // sentences spread over the list.
  {
    const int size = bundle.appearance.CropSize();
    std::vector<float> sample;
    for (size_t i = 0; i < fes.size(); i += std::max<size_t>(1, fes.size() / 50)) {
      const tools::SentenceFrontEnd& fe = fes[i];
      for (int k = 0; k < fe.video_frames; k += 5) {
        const uint8_t* crop = fe.crops.data() + static_cast<size_t>(k) * size;
        sample.insert(sample.end(), crop, crop + size);
      }
    }
    const Eigen::Index count = static_cast<Eigen::Index>(sample.size() / size);
    const CropMatrix crops = Eigen::Map<const CropMatrix>(sample.data(), count, size);
    js << "  \"appearance\": {\"variance_preserved\": "
       << chmm::tools::JsonNumber(bundle.appearance.VariancePreservedOn(crops))
       << ", \"psnr_db\": " << chmm::tools::JsonNumber(bundle.appearance.ReconstructionPsnr(crops))
       << ", \"crops\": " << count << "},\n";
  }
  js << "  \"elapsed_seconds\": "
     << chmm::tools::JsonNumber(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count())
     << "\n}\n";
  WriteFileAtomic(a.json, js.str());

  std::printf("%-14s %8s %8s %10s %10s %10s\n", "system", "AMSE", "ACC", "ACC(3-avg)", "ACC(1-3)",
              "r(coef 1)");
  for (const AvModel* m : systems) {
    const Scores s = raw[m->name].Result();
    std::printf("%-14s %8.3f %8.4f %10.4f %10.4f %10.4f\n", m->name.c_str(), s.amse, s.acc,
                smoothed[m->name].Result().acc, FirstThree(raw[m->name]),
                raw[m->name].Correlation(0));
  }
  auto line = [&](const char* name, const ScoreAccumulator& acc) {
    const Scores s = acc.Result();
    if (s.frames > 0) {
      std::printf("%-14s %8.3f %8.4f %10s %10.4f %10.4f\n", name, s.amse, s.acc, "",
                  FirstThree(acc), acc.Correlation(0));
    }
  };
  line("oracle", oracle);
  line("viterbi", viterbi);
  line("ref-phones", reference);
  std::printf(
      "phone error rate %.2f%% (%d phonemes); %s: %.2f s CPU for %.1f s of audio "
      "(%.1f x real time); %ld frames\n",
      100.0 * errors.Rate(), errors.reference, chmm_system->name.c_str(), cpu_seconds,
      audio_seconds, audio_seconds / std::max(1e-9, cpu_seconds), frames);
  if (!noise.empty()) {
    std::printf("\nACC in noise (SNR over each whole sentence)\n%-8s %6s %7s", "noise", "SNR",
                "PER");
    for (const AvModel* m : systems) std::printf(" %11s", m->name.c_str());
    std::printf("\n%-8s %6s %6.2f%%", "clean", "-", 100.0 * errors.Rate());
    for (const AvModel* m : systems) std::printf(" %11.4f", raw[m->name].Result().acc);
    std::printf("\n");
    for (const NoiseCondition& c : noise) {
      std::printf("%-8s %6g %6.2f%%", c.kind.c_str(), c.snr_db, 100.0 * c.errors.Rate());
      for (const AvModel* m : systems) std::printf(" %11.4f", c.scores.at(m->name).Result().acc);
      std::printf("\n");
    }
  }

  if (!a.plots.empty()) {
    std::filesystem::create_directories(a.plots);
    std::vector<plot::Figure> panels;
    for (size_t i = 0; i < std::min<size_t>(6, results.size()); ++i) {
      const SentenceResult& r = results[i];
      plot::Figure f;
      f.title = r.id + " (" + chmm_system->name + "), first visual parameter";
      f.x_label = "video frame (25 Hz)";
      f.y_label = "coefficient 1";
      f.height = 260;
      plot::Series actual{"actual", {}, {}, true}, pred{"predicted", {}, {}, false};
      for (Eigen::Index t = 0; t < r.actual.rows(); ++t) {
        actual.y.push_back(r.actual(t, 0));
        pred.y.push_back(r.predicted.at(chmm_system->name)(t, 0));
      }
      f.series = {pred, actual};
      panels.push_back(f);
    }
    plot::WritePngStack(panels, a.plots + "/first-coefficient.png");
    plot::Figure conv;
    conv.title = "EM-based A/V conversion (" + chmm_system->name + "): objective per iteration";
    conv.x_label = "iteration";
    conv.y_label = "log-likelihood per frame";
    for (size_t i = 0; i < std::min<size_t>(8, results.size()); ++i) {
      plot::Series s{results[i].id, {}, results[i].objective.at(chmm_system->name), false};
      conv.series.push_back(s);
    }
    plot::WritePng(conv, a.plots + "/convergence.png");
    plot::Figure all;
    all.title = results[0].id + ": first visual parameter, every system";
    all.x_label = "video frame (25 Hz)";
    all.y_label = "coefficient 1";
    plot::Series actual{"actual", {}, {}, true};
    for (Eigen::Index t = 0; t < results[0].actual.rows(); ++t)
      actual.y.push_back(results[0].actual(t, 0));
    for (const AvModel* m : systems) {
      plot::Series s{m->name, {}, {}, false};
      const Eigen::MatrixXf& p = results[0].predicted.at(m->name);
      for (Eigen::Index t = 0; t < p.rows(); ++t) s.y.push_back(p(t, 0));
      all.series.push_back(s);
    }
    all.series.push_back(actual);
    plot::WritePng(all, a.plots + "/systems.png");
    std::fprintf(stderr, "wrote %s/{first-coefficient,convergence,systems}.png\n", a.plots.c_str());
    if (!noise.empty()) {
      // ACC against SNR, one panel per kind of noise; clean speech drawn 10 dB above the highest
      // SNR.
      const double clean_x = *std::max_element(a.snrs.begin(), a.snrs.end()) + 10.0;
      std::vector<plot::Figure> figs;
      for (const std::string& kind : a.noise_kinds) {
        plot::Figure f;
        char title[160];
        std::snprintf(title, sizeof title,
                      "ACC in %s noise (the rightmost point, at %g dB, is clean speech)",
                      kind.c_str(), clean_x);
        f.title = title;
        f.x_label = "SNR (dB)";
        f.y_label = "ACC (Eq. 21)";
        for (const AvModel* m : systems) {
          plot::Series s{m->name, {}, {}, false};
          std::vector<std::pair<double, double>> points;
          for (const NoiseCondition& c : noise) {
            if (c.kind == kind) points.push_back({c.snr_db, c.scores.at(m->name).Result().acc});
          }
          points.push_back({clean_x, raw[m->name].Result().acc});
          std::sort(points.begin(), points.end());
          for (const auto& [x, y] : points) s.x.push_back(x), s.y.push_back(y);
          f.series.push_back(s);
        }
        figs.push_back(f);
      }
      plot::WritePngStack(figs, a.plots + "/noise.png");
      std::fprintf(stderr, "wrote %s/noise.png\n", a.plots.c_str());
    }
  }
  std::fprintf(stderr, "wrote %s\n", a.json.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  a.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--merge-visual") {
      a.merge_visual = true;
      continue;
    }
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const char* v = argv[++i];
    try {
      if (arg == "--data")
        a.data = v;
      else if (arg == "--list")
        a.list = v;
      else if (arg == "--bundle")
        a.bundle = v;
      else if (arg == "--json")
        a.json = v;
      else if (arg == "--plots")
        a.plots = v;
      else if (arg == "--cache")
        a.cache = v;
      else if (arg == "--limit")
        a.limit = chmm::tools::IntOption(arg, v, 1, 1 << 30);
      else if (arg == "--threads")
        a.threads = chmm::tools::IntOption(arg, v, 1, 256);
      else if (arg == "--max-iterations")
        a.conv.conversion.max_iterations = chmm::tools::IntOption(arg, v, 0, 1000);
      else if (arg == "--tolerance")
        a.conv.conversion.tolerance = chmm::tools::DoubleOption(arg, v, 0.0, 1.0);
      else if (arg == "--lm-scale")
        a.conv.recognizer.lm_scale = chmm::tools::DoubleOption(arg, v, 0.0, 1000.0);
      else if (arg == "--insertion-penalty") {
        a.conv.recognizer.insertion_penalty = chmm::tools::DoubleOption(arg, v, -1000.0, 1000.0);
      } else if (arg == "--weighting") {
        const std::string g = v;
        using W = chmm::ComponentWeighting;
        if (g == "posterior")
          a.conv.conversion.weighting = W::kPosterior;
        else if (g == "printed")
          a.conv.conversion.weighting = W::kPrinted;
        else if (g == "prior")
          a.conv.conversion.weighting = W::kPrior;
        else
          return Usage("--weighting is posterior, printed or prior, not '" + g + "'");
      } else if (arg == "--grammar") {
        a.conv.recognizer.grammar = chmm::tools::GrammarOption(v);
      } else if (arg == "--noise") {
        a.noise_kinds.clear();
        std::stringstream ss(v);
        std::string kind;
        while (std::getline(ss, kind, ',')) {
          if (kind != "white" && kind != "babble")
            return Usage("--noise is white, babble or white,babble, not '" + kind + "'");
          if (std::find(a.noise_kinds.begin(), a.noise_kinds.end(), kind) == a.noise_kinds.end())
            a.noise_kinds.push_back(kind);
        }
        if (a.noise_kinds.empty()) return Usage("--noise is empty");
      } else if (arg == "--snr") {
        a.snrs.clear();
        std::stringstream ss(v);
        std::string db;
        while (std::getline(ss, db, ','))
          a.snrs.push_back(chmm::tools::DoubleOption(arg, db.c_str(), -30.0, 100.0));
        if (a.snrs.empty()) return Usage("--snr is empty");
      } else if (arg == "--babble-talkers") {
        a.babble_talkers = chmm::tools::IntOption(arg, v, 1, 100);
      } else if (arg == "--systems") {
        for (const std::string& n : chmm::tools::SystemsOption(v)) a.systems.push_back(n);
      } else {
        return Usage("unknown option " + arg);
      }
    } catch (const std::exception& e) {
      return Usage(e.what());
    }
  }
  if (a.data.empty() || a.list.empty() || a.bundle.empty() || a.json.empty()) {
    return Usage("--data, --list, --bundle and --json are required");
  }
  if (!a.snrs.empty() && a.noise_kinds.empty()) return Usage("--snr needs --noise");
  if (!a.noise_kinds.empty() && a.snrs.empty()) a.snrs = {20.0, 10.0, 0.0};
  try {
    return Run(a);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-eval: %s\n", e.what());
    return 1;
  }
}
