// chmm-phones: phone recognition scored on a folder of the GRID layout, the same way for any
// recogniser: our recognition pass on each sentence's audio (--bundle), or another recogniser's
// output read from a file (--hypotheses), against the folder's reference phonemes (its phone
// alignment, or in GRID's official layout the word alignment through the dictionary). The phone
// error rate is chmm-eval's: PhoneErrors, a Levenshtein alignment with silence removed from both.
#include <algorithm>
#include <cctype>
#include <cstdio>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/bundle.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/mfcc.h"
#include "chmm/recognizer.h"
#include "chmm/training.h"
#include "chmm/units.h"
#include "cli.h"

namespace {

const char kUsage[] =
    "Usage: chmm-phones --data DIR --list FILE (--bundle BUNDLE | --hypotheses FILE) [OPTIONS]\n"
    "\n"
    "Scores phone recognition on the sentences of FILE (a GRID folder of either layout) against\n"
    "their reference phonemes: the phone error rate (substitutions + deletions + insertions over\n"
    "the reference's phonemes, silence not scored), as chmm-eval reports it.\n"
    "\n"
    "  --bundle BUNDLE      recognise each sentence's audio with the bundle's recognition model\n"
    "                       (phone loop and bigram), timing the recognition (thread CPU)\n"
    "  --hypotheses FILE    score another recogniser's output instead: '<id> PH PH ...' a line,\n"
    "                       ARPAbet in any case, stress digits ignored (TIMIT's ax, axr, ix, el,\n"
    "                       em, en folded as in training); SIL, SP and fillers (+NSN+, +SPN+, any\n"
    "                       +...+) are silence; '#' comments and lines of other sentences are\n"
    "                       ignored\n"
    "\n"
    "The reference: the folder's phone alignment (phones/<id>.phn), or in GRID's official layout\n"
    "the word alignment through the bundle's dictionary (with --hypotheses: Debian's CMUdict).\n"
    "\n"
    "Options:\n"
    "  --json OUT.json      the figures and every sentence's hypothesis\n"
    "  --audio-dir DIR      with --bundle: read each sentence's audio from DIR/<id>.wav (the\n"
    "                       files another recogniser reads) instead of the corpus's media\n"
    "  --grammar G          phone-loop (default) or grid-words (GRID's grammar)\n"
    "  --lm-scale X         language model scale of the recogniser (default 8)\n"
    "  --insertion-penalty X  log penalty a phoneme (default -4)\n"
    "  -h, --help           this text\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-phones: %s (chmm-phones --help for usage)\n", why.c_str());
  return 2;
}

struct Args {
  std::string data, list, bundle, hypotheses, json, audio_dir;
  chmm::RecognizerOptions recognizer;
};

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (const char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

// A sentence id as GRID spells them (ParseIdList's rule).
bool IsId(const std::string& s) {
  if (s.empty()) return false;
  for (const char c : s) {
    if (!std::islower(static_cast<unsigned char>(c)) &&
        !std::isdigit(static_cast<unsigned char>(c)))
      return false;
  }
  return true;
}

// One phone of a hypothesis: its PhonemeId (SIL for silence and fillers), or -1 when unknown.
chmm::PhonemeId HypothesisPhone(const std::string& token) {
  if (token.size() >= 2 && token.front() == '+' && token.back() == '+') return chmm::SilPhoneme();
  std::string p = token;
  while (!p.empty() && std::isdigit(static_cast<unsigned char>(p.back()))) p.pop_back();
  for (const char c : p) {
    if (!std::isalpha(static_cast<unsigned char>(c))) return -1;
  }
  return p.empty() ? -1 : chmm::PhonemeIndex(p);
}

// The file's hypotheses by sentence. Throws std::runtime_error("<path>:<line>: ...").
std::map<std::string, std::vector<chmm::PhonemeId>> ReadHypotheses(const std::string& path) {
  std::map<std::string, std::vector<chmm::PhonemeId>> out;
  std::map<std::string, int> first_line;
  std::istringstream in(chmm::ReadFileBytes(path));
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream words(line);
    std::string id, token;
    if (!(words >> id) || id[0] == '#') continue;  // blank or a comment
    const std::string where = path + ":" + std::to_string(n) + ": ";
    if (!IsId(id)) {
      const std::string shown = line.size() > 60 ? line.substr(0, 60) + "..." : line;
      throw std::runtime_error(where + "not '<id> PHONE ...' (an id is lower-case letters and " +
                               "digits): '" + shown + "'");
    }
    if (first_line.count(id)) {
      throw std::runtime_error(where + "sentence " + id + " again (first on line " +
                               std::to_string(first_line[id]) + ")");
    }
    first_line[id] = n;
    std::vector<chmm::PhonemeId>& phones = out[id];
    while (words >> token) {
      const chmm::PhonemeId p = HypothesisPhone(token);
      if (p < 0) throw std::runtime_error(where + "unknown phone '" + token + "' (" + id + ")");
      phones.push_back(p);
    }
  }
  return out;
}

// The reference phonemes of one sentence: its phone alignment, or in the official layout its
// words through the dictionary (as chmm-train's flat start and chmm-eval read them).
std::vector<chmm::PhonemeId> Reference(const chmm::Corpus& corpus, const std::string& id,
                                       const chmm::Dictionary* dict) {
  if (!corpus.HasPhoneAlignments()) {
    return chmm::LabelsFromWords(corpus.Words(id), *dict, corpus.WordAlignmentPath(id));
  }
  std::vector<chmm::PhonemeId> out;
  const std::string path = corpus.PhoneAlignmentPath(id);
  for (const chmm::PhoneSegment& s : corpus.Phones(id)) {
    const chmm::PhonemeId p = chmm::PhonemeIndex(s.phone);
    if (p < 0) throw std::runtime_error(path + ": unknown phone '" + s.phone + "'");
    out.push_back(p);
  }
  return out;
}

std::string Spelled(const std::vector<chmm::PhonemeId>& phones) {
  std::string s;
  for (const chmm::PhonemeId p : phones) {
    if (p != chmm::SilPhoneme()) s += (s.empty() ? "" : " ") + chmm::Phonemes()[p];
  }
  return s;
}

struct SentenceScore {
  std::string id, hypothesis;
  chmm::ErrorCounts errors;
};

int Run(const Args& a) {
  using namespace chmm;
  const Corpus corpus(a.data);
  const std::vector<std::string> ids = corpus.ReadList(a.list);
  if (ids.empty()) throw std::runtime_error(a.list + ": no sentences");

  std::vector<SentenceScore> scores;
  double audio_seconds = 0.0, recognition_cpu = 0.0, mfcc_cpu = 0.0, load_cpu = 0.0;
  if (!a.bundle.empty()) {
    // The recognition part only: no eigenmouths, no AV systems (most of a bundle's bytes).
    const double c0 = chmm::tools::ThreadCpuSeconds();
    BundleLoadOptions lo;
    lo.appearance = false;
    lo.all_systems = false;
    const Bundle bundle = LoadBundle(a.bundle, lo);
    const Dictionary dict = bundle.Pronunciations();
    const Recognizer recognizer(bundle.recognition, bundle.Bigram(), dict, a.recognizer);
    load_cpu = chmm::tools::ThreadCpuSeconds() - c0;
    for (const std::string& id : ids) {
      std::string path = corpus.MediaPath(id);
      if (!a.audio_dir.empty()) {
        path = a.audio_dir + "/" + id + ".wav";
        if (!FileExists(path)) {
          throw std::runtime_error(path + ": missing (--audio-dir has no WAV of " + id + ")");
        }
      }
      const std::vector<float> pcm = media::DecodeAudio(path, 16000);
      const double c1 = chmm::tools::ThreadCpuSeconds();
      int64_t frames = 0;
      const std::vector<float> mfcc = ComputeMfcc(MfccOptions(), pcm.data(), pcm.size(), &frames);
      if (frames < 1) throw std::runtime_error(path + ": too short for one 25 ms frame");
      const Eigen::MatrixXf audio =
          Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
              mfcc.data(), frames, bundle.recognition.audio_dim);
      const double c2 = chmm::tools::ThreadCpuSeconds();
      const Recognition rec = recognizer.Recognize(audio);
      const double c3 = chmm::tools::ThreadCpuSeconds();
      if (!rec.ok) throw std::runtime_error(path + ": no recognition path");
      mfcc_cpu += c2 - c1;
      recognition_cpu += c3 - c2;
      audio_seconds += static_cast<double>(pcm.size()) / 16000.0;
      const std::vector<PhonemeId> hyp = rec.Labels();
      scores.push_back({id, Spelled(hyp), PhoneErrors(Reference(corpus, id, &dict), hyp)});
    }
  } else {
    const auto hyps = ReadHypotheses(a.hypotheses);
    Dictionary dict;
    if (!corpus.HasPhoneAlignments()) dict = Dictionary::Load(kCmuDictPath);
    for (const std::string& id : ids) {
      const auto it = hyps.find(id);
      if (it == hyps.end()) {
        throw std::runtime_error(a.hypotheses + ": no hypothesis for sentence " + id + " (of " +
                                 a.list + ")");
      }
      scores.push_back(
          {id, Spelled(it->second), PhoneErrors(Reference(corpus, id, &dict), it->second)});
    }
  }

  ErrorCounts total;
  for (const SentenceScore& s : scores) {
    total.reference += s.errors.reference;
    total.substitutions += s.errors.substitutions;
    total.deletions += s.errors.deletions;
    total.insertions += s.errors.insertions;
  }
  const bool timed = !a.bundle.empty();
  const double x_real_time = audio_seconds / std::max(1e-9, recognition_cpu);

  std::printf(
      "PER %.2f%% on %zu sentences: %d reference phonemes, %d substitutions, %d deletions, "
      "%d insertions\n",
      100.0 * total.Rate(), scores.size(), total.reference, total.substitutions, total.deletions,
      total.insertions);
  if (timed) {
    std::printf(
        "audio %.2f s, recognition %.3f s CPU (%.1f x real time); bundle load %.3f s CPU, "
        "MFCC %.3f s CPU\n",
        audio_seconds, recognition_cpu, x_real_time, load_cpu, mfcc_cpu);
  }

  if (!a.json.empty()) {
    std::ostringstream js;
    js << "{\n  \"attribution\": " << JsonString(kGridAttribution) << ",\n";
    js << "  \"data\": " << JsonString(corpus.dir()) << ", \"list\": " << JsonString(a.list)
       << ", \"sentences\": " << scores.size() << ",\n";
    if (timed) {
      js << "  \"bundle\": " << JsonString(a.bundle) << ",\n";
      if (!a.audio_dir.empty()) js << "  \"audio_dir\": " << JsonString(a.audio_dir) << ",\n";
    } else {
      js << "  \"hypotheses\": " << JsonString(a.hypotheses) << ",\n";
    }
    js << "  \"phone_error_rate\": " << chmm::tools::JsonNumber(total.Rate()) << ",\n";
    js << "  \"phone_errors\": {\"reference\": " << total.reference
       << ", \"substitutions\": " << total.substitutions << ", \"deletions\": " << total.deletions
       << ", \"insertions\": " << total.insertions << "},\n";
    if (timed) {
      js << "  \"audio_seconds\": " << chmm::tools::JsonNumber(audio_seconds) << ",\n";
      js << "  \"recognition_cpu_seconds\": " << chmm::tools::JsonNumber(recognition_cpu) << ",\n";
      js << "  \"x_real_time\": " << chmm::tools::JsonNumber(x_real_time) << ",\n";
      js << "  \"load_cpu_seconds\": " << chmm::tools::JsonNumber(load_cpu) << ",\n";
      js << "  \"mfcc_cpu_seconds\": " << chmm::tools::JsonNumber(mfcc_cpu) << ",\n";
    }
    js << "  \"per_sentence\": [";
    for (size_t i = 0; i < scores.size(); ++i) {
      const SentenceScore& s = scores[i];
      js << (i ? "," : "") << "\n    {\"id\": " << JsonString(s.id)
         << ", \"reference\": " << s.errors.reference
         << ", \"substitutions\": " << s.errors.substitutions
         << ", \"deletions\": " << s.errors.deletions << ", \"insertions\": " << s.errors.insertions
         << ", \"hypothesis\": " << JsonString(s.hypothesis) << "}";
    }
    js << "\n  ]\n}\n";
    WriteFileAtomic(a.json, js.str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg.rfind("--", 0) != 0) return Usage("unexpected argument '" + arg + "'");
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const char* v = argv[++i];
    try {
      if (arg == "--data")
        a.data = v;
      else if (arg == "--list")
        a.list = v;
      else if (arg == "--bundle")
        a.bundle = v;
      else if (arg == "--hypotheses")
        a.hypotheses = v;
      else if (arg == "--json")
        a.json = v;
      else if (arg == "--audio-dir")
        a.audio_dir = v;
      else if (arg == "--grammar")
        a.recognizer.grammar = chmm::tools::GrammarOption(v);
      else if (arg == "--lm-scale")
        a.recognizer.lm_scale = chmm::tools::DoubleOption(arg, v, 0.0, 1000.0);
      else if (arg == "--insertion-penalty")
        a.recognizer.insertion_penalty = chmm::tools::DoubleOption(arg, v, -1000.0, 1000.0);
      else
        return Usage("unknown option " + arg);
    } catch (const std::exception& e) {
      return Usage(e.what());
    }
  }
  if (a.data.empty() || a.list.empty()) return Usage("--data and --list are required");
  if (a.bundle.empty() == a.hypotheses.empty()) {
    return Usage("name one of --bundle (recognise) and --hypotheses (score a file)");
  }
  if (!a.audio_dir.empty() && a.bundle.empty()) return Usage("--audio-dir goes with --bundle");
  try {
    return Run(a);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-phones: %s\n", e.what());
    return 1;
  }
}
