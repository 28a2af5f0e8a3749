#include "chmm/units.h"

#include <algorithm>
#include <cctype>
#include <sstream>
#include <stdexcept>

#include "chmm/fileutil.h"
#include "textlines.h"

namespace chmm {

const char kCmuDictPath[] = "/usr/share/pocketsphinx/model/en-us/cmudict-en-us.dict";

const std::vector<std::string>& Phonemes() {
  static const std::vector<std::string> p = {
      "AA", "AE", "AH", "AO", "AW", "AY", "B",  "CH", "D",  "DH", "EH", "ER", "EY", "F",
      "G",  "HH", "IH", "IY", "JH", "K",  "L",  "M",  "N",  "NG", "OW", "OY", "P",  "R",
      "S",  "SH", "T",  "TH", "UH", "UW", "V",  "W",  "Y",  "Z",  "ZH", "SIL"};
  return p;
}

int NumPhonemes() { return static_cast<int>(Phonemes().size()); }
PhonemeId SilPhoneme() { return NumPhonemes() - 1; }

PhonemeId PhonemeIndex(const std::string& name) {
  std::string n;
  for (char c : name) {
    if (!std::isdigit(static_cast<unsigned char>(c))) n += static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  }
  static const std::map<std::string, std::string> fold = {{"SP", "SIL"}, {"AX", "AH"}, {"AXR", "ER"},
                                                          {"IX", "IH"},  {"EL", "L"},  {"EM", "M"},
                                                          {"EN", "N"}};
  const auto f = fold.find(n);
  if (f != fold.end()) n = f->second;
  const auto& p = Phonemes();
  const auto it = std::find(p.begin(), p.end(), n);
  return it == p.end() ? -1 : static_cast<PhonemeId>(it - p.begin());
}

const std::vector<std::string>& TimitPhonemes() {
  static const std::vector<std::string> t = [] {
    std::vector<std::string> v;
    for (const std::string& p : Phonemes()) {
      if (p == "SIL") continue;
      std::string l;
      for (char c : p) l += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      v.push_back(l);
    }
    for (const char* extra : {"sil", "sp", "ax", "axr", "ix", "el", "em", "en"}) v.push_back(extra);
    return v;
  }();
  return t;
}

const std::map<std::string, std::vector<std::string>>& VisemeTable() {
  static const std::map<std::string, std::vector<std::string>> t = {
      {"sip", {"sil", "sp"}},
      {"lr1", {"ao", "aa", "ah", "er", "oy", "aw", "hh"}},
      {"lr2", {"uw", "uh", "ow", "em"}},
      {"lr3", {"ae", "eh", "ey", "ay"}},
      {"lr4", {"ih", "iy", "ax", "axr", "ix"}},
      {"as", {"l", "el", "r", "y"}},
      {"af", {"s", "z"}},
      {"al", {"t", "d", "n", "en"}},
      {"pa", {"sh", "zh", "ch", "jh"}},
      {"bi", {"p", "b", "m"}},
      {"de", {"th", "dh"}},
      {"ld", {"f", "v"}},
      {"ve", {"ng", "k", "g", "w"}},
  };
  return t;
}

const std::vector<std::string>& Visemes() {
  static const std::vector<std::string> v = {"sip", "lr1", "lr2", "lr3", "lr4", "as", "af",
                                             "al",  "pa",  "bi",  "de",  "ld",  "ve"};
  return v;
}

int NumVisemes() { return static_cast<int>(Visemes().size()); }

VisemeId VisemeOf(PhonemeId p) {
  // Built from Table 1 through the phonemes' own names (the ARPAbet phones are the table's
  // entries in upper case), so the table is the one source.
  static const std::vector<VisemeId> map = [] {
    std::vector<VisemeId> m(NumPhonemes(), -1);
    const auto& names = Visemes();
    for (int v = 0; v < NumVisemes(); ++v) {
      for (const std::string& ph : VisemeTable().at(names[v])) {
        std::string up;
        for (char c : ph) up += static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
        if (up == "SP") continue;
        const auto& p = Phonemes();
        const auto it = std::find(p.begin(), p.end(), up);
        if (it != p.end()) m[it - p.begin()] = v;
      }
    }
    return m;
  }();
  if (p < 0 || p >= NumPhonemes()) throw std::out_of_range("VisemeOf: phoneme id " + std::to_string(p));
  return map[p];
}

Dictionary Dictionary::Parse(const std::string& text, const std::string& name) {
  Dictionary d;
  internal::ForEachLine(text, [&](int n, const std::string& line, const std::vector<std::string>& f) {
    if (f.empty() || line.rfind(";;;", 0) == 0) return;
    std::string word = f[0];
    const size_t paren = word.find('(');
    if (paren != std::string::npos) word = word.substr(0, paren);
    std::vector<PhonemeId> pron;
    for (size_t i = 1; i < f.size() && f[i][0] != '#'; ++i) {  // '#': a trailing comment
      const PhonemeId id = PhonemeIndex(f[i]);
      if (id < 0 || id == SilPhoneme()) {
        throw std::runtime_error(name + ":" + std::to_string(n) + ": unknown phone '" + f[i] + "' in '" + word + "'");
      }
      pron.push_back(id);
    }
    if (pron.empty()) throw std::runtime_error(name + ":" + std::to_string(n) + ": '" + word + "' has no phones");
    d.entries_[word].push_back(std::move(pron));
  });
  if (d.entries_.empty()) throw std::runtime_error(name + ": no entries");
  return d;
}

Dictionary Dictionary::Load(const std::string& path) { return Parse(ReadFileBytes(path), path); }

const std::vector<std::vector<PhonemeId>>& Dictionary::Pronunciations(const std::string& word) const {
  const auto it = entries_.find(word);
  if (it == entries_.end()) throw std::out_of_range("no pronunciation for '" + word + "'");
  return it->second;
}

std::vector<std::vector<PhonemeId>> GridPronunciations(const Dictionary& dict,
                                                       const std::string& word) {
  if (!dict.Contains(word)) {
    throw std::runtime_error("the dictionary has no pronunciation of '" + word + "'");
  }
  const std::vector<std::vector<PhonemeId>>& prons = dict.Pronunciations(word);
  if (word == "a") {
    for (const std::vector<PhonemeId>& p : prons) {
      if (p.size() == 1 && p[0] == PhonemeIndex("EY")) return {p};
    }
  }
  return prons;
}

std::string Dictionary::ToText() const {
  std::string out;
  for (const auto& [word, prons] : entries_) {
    for (size_t v = 0; v < prons.size(); ++v) {
      out += word;
      if (v > 0) out += "(" + std::to_string(v + 1) + ")";
      for (PhonemeId p : prons[v]) out += " " + Phonemes()[p];
      out += "\n";
    }
  }
  return out;
}

Dictionary Dictionary::Subset(const std::vector<std::string>& words) const {
  Dictionary d;
  std::string missing;
  for (const std::string& w : words) {
    const auto it = entries_.find(w);
    if (it == entries_.end()) {
      missing += (missing.empty() ? "" : " ") + w;
    } else {
      d.entries_[w] = it->second;
    }
  }
  if (!missing.empty()) throw std::runtime_error("dictionary has no pronunciation for: " + missing);
  return d;
}

const std::vector<std::string>& GridWords() {
  static const std::vector<std::string> w = [] {
    std::vector<std::string> v = {"bin", "lay", "place", "set", "blue", "green", "red", "white",
                                  "at",  "by",  "in",    "with"};
    for (char c = 'a'; c <= 'z'; ++c) {
      if (c != 'w') v.push_back(std::string(1, c));
    }
    for (const char* d : {"zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
                          "again", "now", "please", "soon"}) {
      v.push_back(d);
    }
    return v;
  }();
  return w;
}

}  // namespace chmm
