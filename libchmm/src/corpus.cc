#include "chmm/corpus.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "chmm/fileutil.h"
#include "textlines.h"

namespace chmm {

namespace fs = std::filesystem;
using internal::ForEachLine;

const char kGridAttribution[] =
    "Made from the GRID audio-visual corpus: M. Cooke, J. Barker, S. Cunningham, X. Shao, \"An "
    "audio-visual corpus for speech perception and automatic speech recognition\", J. Acoust. Soc. "
    "Am. 120(5), 2006. Distributed under CC BY 4.0 (Zenodo record 10.5281/zenodo.3625687).";

namespace {

std::runtime_error LineError(const std::string& name, int line, const std::string& what) {
  return std::runtime_error(name + ":" + std::to_string(line) + ": " + what);
}

bool IsId(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  return std::all_of(s.begin(), s.end(), [](unsigned char c) {
    return std::islower(c) || std::isdigit(c);
  });
}

bool ParseInt64(const std::string& s, int64_t* v) {
  if (s.empty() || s.size() > 18) return false;
  for (char c : s) {
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  }
  *v = std::stoll(s);
  return true;
}

bool ParseSeconds(const std::string& s, double* v) {
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return end && *end == '\0' && !s.empty() && std::isfinite(*v) && *v >= 0.0;
}

}  // namespace

std::vector<WordSegment> ParseWordAlignment(const std::string& text, const std::string& name) {
  std::vector<WordSegment> out;
  ForEachLine(text, [&](int n, const std::string&, const std::vector<std::string>& f) {
    if (f.empty()) return;
    if (f.size() != 3) throw LineError(name, n, "expected 'start end word', got " + std::to_string(f.size()) + " fields");
    WordSegment w;
    if (!ParseInt64(f[0], &w.start) || !ParseInt64(f[1], &w.end)) {
      throw LineError(name, n, "start and end must be whole numbers of 1/25000 s");
    }
    if (w.end < w.start) throw LineError(name, n, "segment ends before it starts");
    if (!out.empty() && w.start < out.back().end) throw LineError(name, n, "segment overlaps the previous one");
    w.word = f[2];
    out.push_back(std::move(w));
  });
  if (out.empty()) throw std::runtime_error(name + ": no segments (empty alignment)");
  return out;
}

std::vector<PhoneSegment> ParsePhoneAlignment(const std::string& text, const std::string& name) {
  std::vector<PhoneSegment> out;
  ForEachLine(text, [&](int n, const std::string&, const std::vector<std::string>& f) {
    if (f.empty()) return;
    if (f.size() != 4) throw LineError(name, n, "expected 'start_s end_s PHONE WORD', got " + std::to_string(f.size()) + " fields");
    PhoneSegment p;
    if (!ParseSeconds(f[0], &p.start) || !ParseSeconds(f[1], &p.end)) {
      throw LineError(name, n, "start and end must be non-negative numbers of seconds");
    }
    if (p.end < p.start) throw LineError(name, n, "segment ends before it starts");
    if (!out.empty() && p.start < out.back().end - 1e-6) throw LineError(name, n, "segment overlaps the previous one");
    const bool ok = std::all_of(f[2].begin(), f[2].end(), [](unsigned char c) { return std::isupper(c); });
    if (!ok) throw LineError(name, n, "phone '" + f[2] + "' is not an upper-case ARPAbet label");
    p.phone = f[2];
    p.word = f[3];
    out.push_back(std::move(p));
  });
  if (out.empty()) throw std::runtime_error(name + ": no segments (empty alignment)");
  return out;
}

std::vector<std::string> ParseIdList(const std::string& text, const std::string& name) {
  std::vector<std::string> out;
  ForEachLine(text, [&](int n, const std::string& line, const std::vector<std::string>& f) {
    if (f.empty() || line.find_first_not_of(" \t") == line.find('#')) return;
    if (f.size() != 1 || !IsId(f[0])) throw LineError(name, n, "not a sentence id: '" + line + "'");
    out.push_back(f[0]);
  });
  return out;
}

Corpus::Corpus(const std::string& dir, const std::string& speaker) : dir_(dir), speaker_(speaker) {
  if (!IsDirectory(dir)) throw std::runtime_error(dir + ": no such directory (GRID corpus folder)");
  if (IsDirectory(dir + "/video") && IsDirectory(dir + "/align")) {
    layout_ = CorpusLayout::kShared;
  } else if (IsDirectory(dir + "/" + speaker) && IsDirectory(dir + "/alignments/" + speaker)) {
    layout_ = CorpusLayout::kOfficial;
  } else {
    throw std::runtime_error(dir + ": not a GRID folder: expected video/ and align/ (the shared layout) or " +
                             speaker + "/ and alignments/" + speaker + "/ (GRID's official layout)");
  }
}

std::string Corpus::MediaPath(const std::string& id) const {
  return layout_ == CorpusLayout::kShared ? dir_ + "/video/" + id + ".mkv"
                                          : dir_ + "/" + speaker_ + "/" + id + ".mpg";
}

std::string Corpus::WordAlignmentPath(const std::string& id) const {
  return layout_ == CorpusLayout::kShared ? dir_ + "/align/" + id + ".align"
                                          : dir_ + "/alignments/" + speaker_ + "/" + id + ".align";
}

std::string Corpus::PhoneAlignmentPath(const std::string& id) const {
  return layout_ == CorpusLayout::kShared ? dir_ + "/phones/" + id + ".phn" : std::string();
}

std::vector<std::string> Corpus::Ids() const {
  const std::string media_dir = layout_ == CorpusLayout::kShared ? dir_ + "/video" : dir_ + "/" + speaker_;
  const std::string ext = layout_ == CorpusLayout::kShared ? ".mkv" : ".mpg";
  std::vector<std::string> ids;
  for (const auto& e : fs::directory_iterator(media_dir)) {
    const fs::path p = e.path();
    if (p.extension() == ext && IsId(p.stem().string())) ids.push_back(p.stem().string());
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

std::vector<std::string> Corpus::ReadList(const std::string& list) const {
  std::string path = list;
  if (!FileExists(path) && fs::path(list).is_relative()) {
    const std::string in_splits = dir_ + "/splits/" + list;
    if (FileExists(in_splits)) path = in_splits;
  }
  std::vector<std::string> ids = ParseIdList(ReadFileBytes(path), path);
  for (const std::string& id : ids) {
    if (!FileExists(MediaPath(id))) throw std::runtime_error(path + ": sentence " + id + " has no media (" + MediaPath(id) + " is missing)");
  }
  return ids;
}

std::vector<WordSegment> Corpus::Words(const std::string& id) const {
  const std::string path = WordAlignmentPath(id);
  return ParseWordAlignment(ReadFileBytes(path), path);
}

std::vector<PhoneSegment> Corpus::Phones(const std::string& id) const {
  if (!HasPhoneAlignments()) {
    throw std::runtime_error(dir_ + ": GRID's official layout has no phone alignments (" + id + ")");
  }
  const std::string path = PhoneAlignmentPath(id);
  return ParsePhoneAlignment(ReadFileBytes(path), path);
}

std::string DefaultGridDir(const std::string& fallback) {
  const char* env = std::getenv("CHMM_GRID_DIR");
  if (env && *env) return env;
  return fallback;
}

}  // namespace chmm
