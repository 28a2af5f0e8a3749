// The recognition pass (see recognizer.h).
#include "chmm/recognizer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "textlines.h"

namespace chmm {

namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

// GRID's sentence grammar (Cooke et al. 2006): six slots, every word of a slot equally likely.
const std::vector<std::vector<std::string>>& GridSlots() {
  static const std::vector<std::vector<std::string>> slots = {
      {"bin", "lay", "place", "set"},
      {"blue", "green", "red", "white"},
      {"at", "by", "in", "with"},
      {"a", "b", "c", "d", "e", "f", "g", "h", "i", "j", "k", "l", "m",
       "n", "o", "p", "q", "r", "s", "t", "u", "v", "x", "y", "z"},
      {"zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"},
      {"again", "now", "please", "soon"},
  };
  return slots;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Phone bigram

PhoneBigram::PhoneBigram() : counts_(Eigen::MatrixXd::Zero(NumPhonemes(), NumPhonemes())) {}

void PhoneBigram::Add(const std::vector<PhonemeId>& labels) {
  const int n = NumPhonemes();
  PhonemeId prev = SilPhoneme();
  for (PhonemeId p : labels) {
    if (p < 0 || p >= n) throw std::invalid_argument("PhoneBigram::Add: unknown phoneme");
    counts_(prev, p) += 1.0;
    prev = p;
  }
  counts_(prev, SilPhoneme()) += 1.0;
}

double PhoneBigram::LogProb(PhonemeId prev, PhonemeId next, double k) const {
  const double row = counts_.row(prev).sum();
  return std::log((counts_(prev, next) + k) / (row + k * NumPhonemes()));
}

double PhoneBigram::Count(PhonemeId prev, PhonemeId next) const { return counts_(prev, next); }
double PhoneBigram::TotalCount() const { return counts_.sum(); }

std::string PhoneBigram::ToText() const {
  std::ostringstream out;
  out << "chmm-phone-bigram 1\n";
  const std::vector<std::string>& names = Phonemes();
  for (int i = 0; i < counts_.rows(); ++i) {
    for (int j = 0; j < counts_.cols(); ++j) {
      if (counts_(i, j) > 0.0) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.17g", counts_(i, j));
        out << names[i] << ' ' << names[j] << ' ' << buf << '\n';
      }
    }
  }
  out << "end\n";
  return out.str();
}

PhoneBigram PhoneBigram::Parse(const std::string& text, const std::string& name) {
  PhoneBigram b;
  bool header = false, ended = false;
  internal::ForEachLine(
      text, [&](int line_no, const std::string&, const std::vector<std::string>& f) {
        const std::string where = name + ":" + std::to_string(line_no) + ": ";
        if (f.empty()) return;
        if (ended) throw std::runtime_error(where + "text after the end line");
        if (!header) {
          if (f.size() != 2 || f[0] != "chmm-phone-bigram" || f[1] != "1") {
            throw std::runtime_error(where + "not a chmm phone bigram (version 1)");
          }
          header = true;
          return;
        }
        if (f.size() == 1 && f[0] == "end") {
          ended = true;
          return;
        }
        if (f.size() != 3) throw std::runtime_error(where + "want 'PREV NEXT COUNT'");
        const PhonemeId a = PhonemeIndex(f[0]), c = PhonemeIndex(f[1]);
        if (a < 0 || c < 0) throw std::runtime_error(where + "unknown phoneme");
        char* endp = nullptr;
        const double v = std::strtod(f[2].c_str(), &endp);
        if (endp == f[2].c_str() || *endp != '\0' || !std::isfinite(v) || v < 0.0) {
          throw std::runtime_error(where + "bad count '" + f[2] + "'");
        }
        b.counts_(a, c) = v;
      });
  if (!header) throw std::runtime_error(name + ": empty phone bigram");
  if (!ended) throw std::runtime_error(name + ": truncated (no end line)");
  return b;
}

// ---------------------------------------------------------------------------------------------------
// Options, results

std::string RecognizerOptions::Validate() const {
  if (!std::isfinite(lm_scale) || lm_scale < 0.0) return "lm_scale must be >= 0";
  if (!std::isfinite(insertion_penalty)) return "insertion_penalty must be finite";
  if (!std::isfinite(beam)) return "beam must be finite";
  if (!(bigram_k > 0.0) || !std::isfinite(bigram_k)) return "bigram_k must be > 0";
  return "";
}

std::vector<PhonemeId> Recognition::Labels() const {
  std::vector<PhonemeId> out;
  out.reserve(phones.size());
  for (const TimedUnit& u : phones) out.push_back(u.unit);
  return out;
}

// ---------------------------------------------------------------------------------------------------
// The decoder

// Nodes are phoneme instances; arcs go from a node's exit into a node's entry.
struct Recognizer::Network {
  std::vector<int> phone;
  std::vector<std::vector<std::pair<int, double>>> in_arcs;  // per node: (from, log weight)
  std::vector<double> start;                                 // log weight of starting there
  std::vector<double> final_weight;                          // log weight of ending there
  int Add(int p) {
    phone.push_back(p);
    in_arcs.emplace_back();
    start.push_back(kNegInf);
    final_weight.push_back(kNegInf);
    return static_cast<int>(phone.size()) - 1;
  }
};

Recognizer::Recognizer(const AvModel& model, const PhoneBigram& bigram,
                       const Dictionary& dictionary, const RecognizerOptions& opts)
    : model_(model), bigram_(bigram), dictionary_(dictionary), opts_(opts) {
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("Recognizer: " + why);
  if (model.structure != Structure::kHmm || model.chains.size() != 1 ||
      model.chains[0].units != UnitSet::kPhoneme || model.chains[0].streams.size() != 1 ||
      model.chains[0].streams[0].feature != Feature::kAudio) {
    throw std::invalid_argument("Recognizer: " + model.name +
                                " is not an audio HMM of phoneme states");
  }
  const std::string problem = model.Problem();
  if (!problem.empty()) throw std::invalid_argument("Recognizer: " + problem);
  states_ = model.chains[0].states_per_unit;
  if (opts.grammar == RecognizerOptions::Grammar::kGridWords) {
    for (const auto& slot : GridSlots()) {
      for (const std::string& w : slot) GridPronunciations(dictionary_, w);  // throws if missing
    }
  }
}

Eigen::MatrixXd Recognizer::StateLogLikelihoods(const Eigen::MatrixXf& audio) const {
  if (audio.cols() != model_.audio_dim) {
    throw std::invalid_argument("recogniser: audio features have " + std::to_string(audio.cols()) +
                                " dimensions, the model " + std::to_string(model_.audio_dim));
  }
  if (!audio.allFinite())
    throw std::invalid_argument("recogniser: NaN or Inf in the audio features");
  const std::vector<DiagGmm>& gmms = model_.chains[0].streams[0].gmms;
  Eigen::MatrixXd ll(audio.rows(), static_cast<Eigen::Index>(gmms.size()));
  for (size_t c = 0; c < gmms.size(); ++c) {
    ll.col(static_cast<Eigen::Index>(c)) = gmms[c].LogLikelihoods(audio);
  }
  return ll;
}

Recognition Recognizer::Decode(const Eigen::MatrixXf& audio, const Network& net,
                               double penalty) const {
  const Eigen::MatrixXd ll = StateLogLikelihoods(audio);
  Recognition rec = Search(ll, net, penalty, opts_.beam);
  // The beam can prune every path that reaches a final state in time (HTK's "no tokens survived");
  // the full search then decides.
  if (!rec.ok && opts_.beam > 0.0) rec = Search(ll, net, penalty, 0.0);
  return rec;
}

Recognition Recognizer::Search(const Eigen::MatrixXd& ll, const Network& net, double penalty,
                               double beam) const {
  const int frames = static_cast<int>(ll.rows());
  const int nodes = static_cast<int>(net.phone.size());
  const int S = states_;
  const int width = nodes * S;
  Recognition rec;
  if (frames == 0 || nodes == 0) return rec;

  // Transition logs per (phone, state).
  const Eigen::MatrixXd& stay = model_.chains[0].stay;
  auto log_stay = [&](int p, int s) { return std::log(stay(p * S + s, 0)); };
  auto log_adv = [&](int p, int s) { return std::log1p(-stay(p * S + s, 0)); };

  // Backpointers: for (t, node, state), the flat index (node * S + state) at t - 1.
  std::vector<int32_t> back(static_cast<size_t>(frames) * width, -1);
  Eigen::VectorXd prev(width), cur(width), exit_score(nodes);
  prev.setConstant(kNegInf);
  for (int n = 0; n < nodes; ++n) {
    if (net.start[n] > kNegInf) {
      prev[n * S] = net.start[n] + penalty + ll(0, net.phone[n] * S);
    }
  }
  for (int t = 1; t < frames; ++t) {
    const double best_prev = prev.maxCoeff();
    if (best_prev == kNegInf) return rec;
    const double floor = beam > 0.0 ? best_prev - beam : kNegInf;
    for (int n = 0; n < nodes; ++n) {
      const double v = prev[n * S + S - 1];
      exit_score[n] = v >= floor ? v + log_adv(net.phone[n], S - 1) : kNegInf;
    }
    int32_t* bp = &back[static_cast<size_t>(t) * width];
    for (int n = 0; n < nodes; ++n) {
      const int p = net.phone[n];
      const int base = n * S;
      // State 0: stay, or enter from a predecessor's exit.
      double best = kNegInf;
      int arg = -1;
      if (prev[base] >= floor && prev[base] > kNegInf) {
        best = prev[base] + log_stay(p, 0);
        arg = base;
      }
      for (const auto& [from, w] : net.in_arcs[n]) {
        const double v = exit_score[from] + w + penalty;
        if (v > best) {
          best = v;
          arg = from * S + S - 1;
        }
      }
      cur[base] = arg >= 0 ? best + ll(t, p * S) : kNegInf;
      bp[base] = arg;
      for (int s = 1; s < S; ++s) {
        double b = kNegInf;
        int a = -1;
        if (prev[base + s] >= floor && prev[base + s] > kNegInf) {
          b = prev[base + s] + log_stay(p, s);
          a = base + s;
        }
        if (prev[base + s - 1] >= floor && prev[base + s - 1] > kNegInf) {
          const double v = prev[base + s - 1] + log_adv(p, s - 1);
          if (v > b) {
            b = v;
            a = base + s - 1;
          }
        }
        cur[base + s] = a >= 0 ? b + ll(t, p * S + s) : kNegInf;
        bp[base + s] = a;
      }
    }
    std::swap(prev, cur);
  }
  // The end: a final node's exit.
  double best = kNegInf;
  int arg = -1;
  for (int n = 0; n < nodes; ++n) {
    const double v = prev[n * S + S - 1] + log_adv(net.phone[n], S - 1) + net.final_weight[n];
    if (net.final_weight[n] > kNegInf && v > best) {
      best = v;
      arg = n * S + S - 1;
    }
  }
  if (arg < 0) return rec;
  std::vector<int> flat(frames);
  flat[frames - 1] = arg;
  for (int t = frames - 1; t > 0; --t) flat[t - 1] = back[static_cast<size_t>(t) * width + flat[t]];
  // Phones: a new instance wherever the path enters a state 0 from elsewhere.
  double acoustic = 0.0;
  rec.states.resize(frames);
  for (int t = 0; t < frames; ++t) {
    const int n = flat[t] / S, s = flat[t] % S, p = net.phone[n];
    rec.states[t] = s;
    acoustic += ll(t, p * S + s);
    const bool entered = t == 0 || (s == 0 && flat[t - 1] != flat[t]);
    if (entered) {
      if (!rec.phones.empty()) rec.phones.back().end = t;
      rec.phones.push_back({p, t, frames});
    }
    if (t > 0) {
      const int pn = flat[t - 1] / S, ps = flat[t - 1] % S, pp = net.phone[pn];
      acoustic += flat[t - 1] == flat[t] ? log_stay(pp, ps) : log_adv(pp, ps);
    }
  }
  acoustic += log_adv(net.phone[flat[frames - 1] / S], S - 1);
  rec.ok = true;
  rec.log_likelihood = acoustic;
  rec.score = best;
  return rec;
}

Recognition Recognizer::Recognize(const Eigen::MatrixXf& audio) const {
  Network net;
  const double scale = opts_.lm_scale;
  if (opts_.grammar == RecognizerOptions::Grammar::kPhoneLoop) {
    const int n = NumPhonemes();
    for (int p = 0; p < n; ++p) net.Add(p);
    for (int q = 0; q < n; ++q) {
      net.start[q] = scale * bigram_.LogProb(SilPhoneme(), q, opts_.bigram_k);
      net.final_weight[q] = scale * bigram_.LogProb(q, SilPhoneme(), opts_.bigram_k);
      for (int p = 0; p < n; ++p) {
        net.in_arcs[q].emplace_back(p, scale * bigram_.LogProb(p, q, opts_.bigram_k));
      }
    }
    return Decode(audio, net, opts_.insertion_penalty);
  }
  // GRID words: optional SIL before the first slot, between slots and after the last.
  std::vector<int> prev_ends;  // exits that lead into the next slot
  std::vector<int> sil_nodes;
  int sil = net.Add(SilPhoneme());
  net.start[sil] = 0.0;
  bool first = true;
  for (const auto& slot : GridSlots()) {
    const double word_w = scale * std::log(1.0 / static_cast<double>(slot.size()));
    std::vector<int> ends;
    for (const std::string& w : slot) {
      const auto prons = GridPronunciations(dictionary_, w);
      const double pron_w = word_w - scale * std::log(static_cast<double>(prons.size()));
      for (const std::vector<PhonemeId>& pron : prons) {
        int last = -1;
        for (size_t i = 0; i < pron.size(); ++i) {
          const int node = net.Add(pron[i]);
          if (i == 0) {
            net.in_arcs[node].emplace_back(sil, pron_w);
            for (int e : prev_ends) net.in_arcs[node].emplace_back(e, pron_w);
            if (first) net.start[node] = pron_w;
          } else {
            net.in_arcs[node].emplace_back(last, 0.0);
          }
          last = node;
        }
        ends.push_back(last);
      }
    }
    first = false;
    sil = net.Add(SilPhoneme());
    for (int e : ends) net.in_arcs[sil].emplace_back(e, 0.0);
    prev_ends = ends;
  }
  net.final_weight[sil] = 0.0;
  for (int e : prev_ends) net.final_weight[e] = 0.0;
  return Decode(audio, net, opts_.insertion_penalty);
}

Recognition Recognizer::Align(const Eigen::MatrixXf& audio,
                              const std::vector<PhonemeId>& labels) const {
  if (labels.empty()) throw std::invalid_argument("forced alignment: no labels");
  for (PhonemeId p : labels) {
    if (p < 0 || p >= NumPhonemes()) throw std::invalid_argument("forced alignment: bad phoneme");
  }
  // A chain of the labels; every SIL may be skipped (a pause the speaker did not make).
  Network net;
  const int n = static_cast<int>(labels.size());
  for (int i = 0; i < n; ++i) net.Add(labels[i]);
  auto skippable = [&](int i) { return labels[i] == SilPhoneme(); };
  for (int i = 0; i < n; ++i) {
    if (i == 0 || (i == 1 && skippable(0))) net.start[i] = 0.0;
    if (i == n - 1 || (i == n - 2 && skippable(n - 1))) net.final_weight[i] = 0.0;
    if (i >= 1) net.in_arcs[i].emplace_back(i - 1, 0.0);
    if (i >= 2 && skippable(i - 1)) net.in_arcs[i].emplace_back(i - 2, 0.0);
  }
  return Decode(audio, net, 0.0);  // a fixed sequence: no insertion penalty
}

std::vector<PhonemeId> Recognizer::LabelsFromText(const std::string& text) const {
  std::vector<PhonemeId> out{SilPhoneme()};
  std::istringstream in(text);
  std::string w;
  bool any = false;
  while (in >> w) {
    std::string lw;
    for (char c : w) {
      if (std::isalpha(static_cast<unsigned char>(c)) || c == '\'') {
        lw += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      }
    }
    if (lw.empty()) continue;
    if (!dictionary_.Contains(lw)) {
      throw std::runtime_error("the dictionary has no pronunciation of '" + lw + "'");
    }
    // GRID's letter "a" is the letter name only under the GRID grammar; elsewhere the first
    // pronunciation (the article's).
    const auto prons = opts_.grammar == RecognizerOptions::Grammar::kGridWords
                           ? GridPronunciations(dictionary_, lw)
                           : dictionary_.Pronunciations(lw);
    out.insert(out.end(), prons.front().begin(), prons.front().end());
    out.push_back(SilPhoneme());
    any = true;
  }
  if (!any) throw std::runtime_error("the text has no words");
  return out;
}

// ---------------------------------------------------------------------------------------------------
// Scoring and timings

ErrorCounts PhoneErrors(const std::vector<PhonemeId>& reference,
                        const std::vector<PhonemeId>& hypothesis) {
  std::vector<PhonemeId> r, h;
  for (PhonemeId p : reference)
    if (p != SilPhoneme()) r.push_back(p);
  for (PhonemeId p : hypothesis)
    if (p != SilPhoneme()) h.push_back(p);
  const size_t R = r.size(), H = h.size();
  // d[i][j]: cost of r[0..i) against h[0..j); op: 0 match/sub, 1 deletion, 2 insertion.
  std::vector<std::vector<int>> d(R + 1, std::vector<int>(H + 1));
  std::vector<std::vector<int>> op(R + 1, std::vector<int>(H + 1));
  for (size_t i = 0; i <= R; ++i) d[i][0] = static_cast<int>(i), op[i][0] = 1;
  for (size_t j = 0; j <= H; ++j) d[0][j] = static_cast<int>(j), op[0][j] = 2;
  for (size_t i = 1; i <= R; ++i) {
    for (size_t j = 1; j <= H; ++j) {
      int best = d[i - 1][j - 1] + (r[i - 1] != h[j - 1]), o = 0;
      if (d[i - 1][j] + 1 < best) best = d[i - 1][j] + 1, o = 1;
      if (d[i][j - 1] + 1 < best) best = d[i][j - 1] + 1, o = 2;
      d[i][j] = best;
      op[i][j] = o;
    }
  }
  ErrorCounts e;
  e.reference = static_cast<int>(R);
  size_t i = R, j = H;
  while (i > 0 || j > 0) {
    const int o = (i == 0) ? 2 : (j == 0) ? 1 : op[i][j];
    if (o == 0) {
      e.substitutions += r[i - 1] != h[j - 1];
      --i, --j;
    } else if (o == 1) {
      ++e.deletions;
      --i;
    } else {
      ++e.insertions;
      --j;
    }
  }
  return e;
}

std::vector<TimedUnit> MergeRuns(const std::vector<TimedUnit>& units) {
  std::vector<TimedUnit> out;
  for (const TimedUnit& u : units) {
    if (!out.empty() && out.back().unit == u.unit && out.back().end == u.start) {
      out.back().end = u.end;
    } else {
      out.push_back(u);
    }
  }
  return out;
}

std::vector<TimedUnit> RunsOf(const std::vector<int>& per_frame) {
  std::vector<TimedUnit> out;
  for (size_t t = 0; t < per_frame.size(); ++t) {
    const int ti = static_cast<int>(t);
    if (!out.empty() && out.back().unit == per_frame[t]) {
      out.back().end = ti + 1;
    } else {
      out.push_back({per_frame[t], ti, ti + 1});
    }
  }
  return out;
}

std::vector<TimedUnit> VisemesOfPhones(const std::vector<TimedUnit>& phones) {
  std::vector<TimedUnit> v;
  v.reserve(phones.size());
  for (const TimedUnit& p : phones) v.push_back({VisemeOf(p.unit), p.start, p.end});
  return MergeRuns(v);
}

namespace {

std::string Seconds(int frame, double offset) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", offset + frame / 100.0);
  return buf;
}

void JsonUnits(std::ostringstream& out, const std::vector<TimedUnit>& units,
               const std::vector<std::string>& names, double offset) {
  out << '[';
  for (size_t i = 0; i < units.size(); ++i) {
    out << (i ? ", " : "") << "{\"label\": \"" << names.at(units[i].unit)
        << "\", \"start\": " << Seconds(units[i].start, offset)
        << ", \"end\": " << Seconds(units[i].end, offset) << '}';
  }
  out << ']';
}

}  // namespace

std::string TimingsJson(const std::vector<TimedUnit>& phones, const std::vector<TimedUnit>& visemes,
                        double offset_seconds) {
  std::ostringstream out;
  out << "{\"frame_rate\": 100, \"phones\": ";
  JsonUnits(out, phones, Phonemes(), offset_seconds);
  out << ", \"visemes\": ";
  JsonUnits(out, visemes, Visemes(), offset_seconds);
  out << "}";
  return out.str();
}

std::string TimingsTsv(const std::vector<TimedUnit>& units, bool visemes, double offset_seconds) {
  const std::vector<std::string>& names = visemes ? Visemes() : Phonemes();
  std::ostringstream out;
  for (const TimedUnit& u : units) {
    out << Seconds(u.start, offset_seconds) << '\t' << Seconds(u.end, offset_seconds) << '\t'
        << names.at(u.unit) << '\n';
  }
  return out.str();
}

}  // namespace chmm
