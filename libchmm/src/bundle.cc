// The model bundle (see bundle.h).
#include "chmm/bundle.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cinttypes>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "chmm/binio.h"
#include "chmm/fileutil.h"
#include "textlines.h"

namespace chmm {

namespace {

constexpr char kAvmMagic[8] = {'C', 'H', 'M', 'M', 'A', 'V', 'M', '1'};
constexpr uint32_t kAvmVersion = 1;
constexpr uint32_t kMaxAttribution = 1 << 20;
constexpr size_t kMaxManifestFiles = 64;

std::string Hex(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016" PRIx64, v);
  return buf;
}

uint64_t Checksum(const std::string& s) { return binio::Fnv1a64(s.data(), s.size()); }

// System names become file names: only what chmm-train's names use.
bool SafeName(const std::string& n) {
  if (n.empty() || n.size() > 64) return false;
  for (char c : n) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_')) return false;
  }
  return true;
}

}  // namespace

const AvModel& Bundle::System(const std::string& name) const {
  std::string names;
  for (const AvModel& m : systems) {
    if (m.name == name) return m;
    names += (names.empty() ? "" : ", ") + m.name;
  }
  throw std::out_of_range("the bundle has no system '" + name + "' (it has " +
                          (names.empty() ? std::string("none") : names) + ")");
}

PhoneBigram Bundle::Bigram() const {
  return phone_bigram.empty() ? PhoneBigram()
                              : PhoneBigram::Parse(phone_bigram, "phone-bigram.txt");
}

Dictionary Bundle::Pronunciations() const {
  return Dictionary::Parse(dictionary, "dictionary.txt");
}

std::string SerializeAvModelFile(const AvModel& model, const std::string& attribution) {
  std::string s(kAvmMagic, sizeof kAvmMagic);
  binio::PutU32(&s, kAvmVersion);
  binio::PutU32(&s, static_cast<uint32_t>(attribution.size()));
  s += attribution;
  model.Serialize(&s);
  binio::PutU64(&s, Checksum(s));
  return s;
}

AvModel ParseAvModelFile(const std::string& bytes, const std::string& name,
                         std::string* attribution) {
  const size_t fixed = sizeof kAvmMagic + 4 + 4;
  if (bytes.size() < fixed + 8 || bytes.compare(0, sizeof kAvmMagic, kAvmMagic, sizeof kAvmMagic)) {
    throw std::runtime_error(name + ": not a chmm AV model file");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  const uint32_t version = binio::GetU32(u + 8);
  if (version != kAvmVersion) {
    throw std::runtime_error(name + ": AV model format version " + std::to_string(version) +
                             ", this build reads version " + std::to_string(kAvmVersion));
  }
  const uint64_t stored = binio::GetU64(u + bytes.size() - 8);
  if (stored != binio::Fnv1a64(bytes.data(), bytes.size() - 8)) {
    throw std::runtime_error(name + ": checksum mismatch (the file is corrupt or truncated)");
  }
  const uint32_t attr = binio::GetU32(u + 12);
  if (attr > kMaxAttribution || fixed + attr > bytes.size() - 8) {
    throw std::runtime_error(name + ": bad attribution length");
  }
  if (attribution != nullptr) *attribution = bytes.substr(fixed, attr);
  const char* p = bytes.data() + fixed + attr;
  const char* end = bytes.data() + bytes.size() - 8;
  AvModel m = AvModel::Parse(p, end, name);
  if (p != end) throw std::runtime_error(name + ": trailing bytes after the model");
  return m;
}

void SaveBundle(const Bundle& b, const std::string& dir_in) {
  namespace fs = std::filesystem;
  if (b.appearance.IsEmpty()) throw std::invalid_argument("SaveBundle: no appearance model");
  std::string dir = dir_in;
  while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
  if (fs::exists(dir) && !fs::is_directory(dir)) {
    throw std::runtime_error(dir + ": exists and is not a folder");
  }
  if (fs::is_directory(dir) && !fs::exists(fs::path(dir) / "MANIFEST") && !fs::is_empty(dir)) {
    throw std::runtime_error(dir +
                             ": a folder that is not a chmm bundle (no MANIFEST); not "
                             "replacing it");
  }
  std::vector<std::pair<std::string, std::string>> files;
  files.emplace_back("ATTRIBUTION.txt", b.attribution + "\n");
  files.emplace_back("appearance.app", b.appearance.Serialize());
  files.emplace_back("recognition.avm", SerializeAvModelFile(b.recognition, b.attribution));
  std::set<std::string> seen;
  for (const AvModel& m : b.systems) {
    if (!SafeName(m.name) || !seen.insert(m.name).second || m.name == "recognition") {
      throw std::invalid_argument("SaveBundle: bad or repeated system name '" + m.name + "'");
    }
    files.emplace_back(m.name + ".avm", SerializeAvModelFile(m, b.attribution));
  }
  files.emplace_back("dictionary.txt", b.dictionary);
  if (!b.training_json.empty()) files.emplace_back("training.json", b.training_json);
  if (!b.phone_bigram.empty()) files.emplace_back("phone-bigram.txt", b.phone_bigram);
  if (!b.state_means.empty()) files.emplace_back("state-means.bin", b.state_means);
  if (!b.typical_mouths.empty()) files.emplace_back("typical-mouths.bin", b.typical_mouths);
  if (!b.jaw_candidates.empty()) files.emplace_back("jaw-candidates.bin", b.jaw_candidates);

  std::ostringstream man;
  man << "chmm-bundle " << kBundleFormatVersion << "\n";
  for (const AvModel& m : b.systems) man << "system " << m.name << "\n";
  for (const auto& f : files) {
    man << "file " << f.first << " " << f.second.size() << " " << Hex(Checksum(f.second)) << "\n";
  }
  std::string manifest = man.str();
  manifest += "end " + Hex(Checksum(manifest)) + "\n";

  const fs::path final_dir(dir);
  const fs::path parent = final_dir.has_parent_path() ? final_dir.parent_path() : fs::path(".");
  const std::string base = final_dir.filename().string();
  const fs::path tmp = parent / ("." + base + ".partial-" + std::to_string(getpid()));
  const fs::path old = parent / ("." + base + ".old-" + std::to_string(getpid()));
  std::error_code ec;
  fs::remove_all(tmp, ec);
  if (!fs::create_directories(tmp, ec) || ec) {
    throw std::runtime_error(dir + ": cannot create " + tmp.string() + ": " + ec.message());
  }
  try {
    for (const auto& f : files) WriteFileAtomic((tmp / f.first).string(), f.second);
    WriteFileAtomic((tmp / "MANIFEST").string(), manifest);
    if (fs::exists(final_dir)) fs::rename(final_dir, old);
    fs::rename(tmp, final_dir);
  } catch (const std::exception& e) {
    fs::remove_all(tmp, ec);
    if (!fs::exists(final_dir) && fs::exists(old)) fs::rename(old, final_dir, ec);
    throw std::runtime_error(dir + ": writing the bundle failed: " + e.what());
  }
  fs::remove_all(old, ec);
}

Bundle LoadBundle(const std::string& dir, const BundleLoadOptions& opts) {
  if (!IsDirectory(dir)) throw std::runtime_error(dir + ": not a folder (a chmm model bundle)");
  const std::string man_path = dir + "/MANIFEST";
  if (!FileExists(man_path)) throw std::runtime_error(dir + ": no MANIFEST: not a chmm bundle");
  const std::string manifest = ReadFileBytes(man_path);
  // The checksummed part is everything up to the "end" line.
  const size_t end_at = manifest.rfind("end ");
  if (end_at == std::string::npos || (end_at > 0 && manifest[end_at - 1] != '\n')) {
    throw std::runtime_error(man_path + ": truncated (no end line)");
  }
  const std::string body = manifest.substr(0, end_at);
  std::string end_line = manifest.substr(end_at + 4);
  while (!end_line.empty() && (end_line.back() == '\n' || end_line.back() == '\r')) {
    end_line.pop_back();
  }
  if (end_line != Hex(Checksum(body))) {
    throw std::runtime_error(man_path + ": checksum mismatch (edited or corrupt)");
  }
  Bundle b;
  std::vector<std::string> system_names;
  std::vector<std::tuple<std::string, uint64_t, std::string>> files;
  internal::ForEachLine(
      body, [&](int line_no, const std::string& line, const std::vector<std::string>&) {
        std::istringstream in(line);
        std::string key;
        in >> key;
        const std::string where = man_path + ":" + std::to_string(line_no) + ": ";
        if (line_no == 1) {
          int version = -1;
          if (key != "chmm-bundle" || !(in >> version))
            throw std::runtime_error(where + "not a bundle");
          if (version != kBundleFormatVersion) {
            throw std::runtime_error(where + "bundle format version " + std::to_string(version) +
                                     ", this build reads version " +
                                     std::to_string(kBundleFormatVersion));
          }
        } else if (key == "system") {
          std::string n;
          if (!(in >> n) || !SafeName(n)) throw std::runtime_error(where + "bad system line");
          system_names.push_back(n);
        } else if (key == "file") {
          std::string n, hex;
          uint64_t size = 0;
          if (!(in >> n >> size >> hex) || n.find('/') != std::string::npos || hex.size() != 16) {
            throw std::runtime_error(where + "bad file line");
          }
          files.emplace_back(n, size, hex);
        } else if (!key.empty()) {
          throw std::runtime_error(where + "unknown entry '" + key + "'");
        }
      });
  if (files.size() > kMaxManifestFiles) throw std::runtime_error(man_path + ": too many files");
  b.system_names = system_names;
  // The systems to load: the requested ones the bundle has (the caller sees the others are not in
  // system_names).
  std::vector<std::string> wanted;
  for (const std::string& n : system_names) {
    const auto& asked = opts.systems;
    if (opts.all_systems || std::find(asked.begin(), asked.end(), n) != asked.end()) {
      wanted.push_back(n);
    }
  }
  // Files that are not wanted are not read.
  auto skipped = [&](const std::string& name) {
    if (name == "recognition.avm") return !opts.recognition;
    if (name == "appearance.app") return !opts.appearance;
    for (const std::string& n : system_names) {
      if (name == n + ".avm") return std::find(wanted.begin(), wanted.end(), n) == wanted.end();
    }
    return false;
  };
  std::map<std::string, std::string> contents;
  for (const auto& [name, size, hex] : files) {
    if (skipped(name)) continue;
    const std::string path = dir + "/" + name;
    if (!FileExists(path)) throw std::runtime_error(path + ": missing (the manifest lists it)");
    std::string bytes = ReadFileBytes(path);
    if (bytes.size() != size) {
      throw std::runtime_error(path + ": " + std::to_string(bytes.size()) +
                               " bytes, the manifest "
                               "says " +
                               std::to_string(size) + " (truncated or replaced)");
    }
    if (Hex(Checksum(bytes)) != hex) {
      throw std::runtime_error(path + ": checksum mismatch (corrupt or replaced)");
    }
    contents[name] = std::move(bytes);
  }
  auto need = [&](const std::string& name) -> const std::string& {
    auto it = contents.find(name);
    if (it == contents.end()) {
      throw std::runtime_error(dir + ": the manifest lists no " + name);
    }
    return it->second;
  };
  b.attribution = need("ATTRIBUTION.txt");
  while (!b.attribution.empty() && b.attribution.back() == '\n') b.attribution.pop_back();
  if (opts.appearance) {
    b.appearance = AppearanceModel::Parse(need("appearance.app"), dir + "/appearance.app");
    b.visual_dim = b.appearance.FeatureDim();
  } else {
    const std::string path = dir + "/appearance.app";
    std::ifstream in(path, std::ios::binary);
    std::string head(AppearanceModel::HeaderSize(), '\0');
    if (!in || !in.read(head.data(), static_cast<std::streamsize>(head.size()))) {
      throw std::runtime_error(path + ": missing or shorter than its header");
    }
    b.visual_dim = AppearanceModel::FeatureDimOf(head, path);
  }
  if (opts.recognition) {
    b.recognition = ParseAvModelFile(need("recognition.avm"), dir + "/recognition.avm");
  }
  for (const std::string& n : wanted) {
    AvModel m = ParseAvModelFile(need(n + ".avm"), dir + "/" + n + ".avm");
    if (m.name != n) {
      throw std::runtime_error(dir + "/" + n + ".avm: holds model '" + m.name + "'");
    }
    if ((opts.recognition && m.audio_dim != b.recognition.audio_dim) ||
        (m.UsesVisual() && m.visual_dim != b.visual_dim)) {
      throw std::runtime_error(dir + "/" + n +
                               ".avm: feature dimensions disagree with the "
                               "recognition and appearance models");
    }
    b.systems.push_back(std::move(m));
  }
  b.dictionary = need("dictionary.txt");
  auto tj = contents.find("training.json");
  if (tj != contents.end()) b.training_json = tj->second;
  Dictionary::Parse(b.dictionary, dir + "/dictionary.txt");  // throws naming the line
  auto pb = contents.find("phone-bigram.txt");
  if (pb != contents.end()) {
    b.phone_bigram = pb->second;
    PhoneBigram::Parse(b.phone_bigram, dir + "/phone-bigram.txt");
  }
  auto tm = contents.find("typical-mouths.bin");
  if (tm != contents.end()) b.typical_mouths = tm->second;
  auto jc = contents.find("jaw-candidates.bin");
  if (jc != contents.end()) b.jaw_candidates = jc->second;
  auto sm = contents.find("state-means.bin");
  if (sm != contents.end()) b.state_means = sm->second;
  return b;
}

}  // namespace chmm
