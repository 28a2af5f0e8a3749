#include "chmm/htk.h"

#include <cstring>
#include <sstream>
#include <stdexcept>

#include "chmm/fileutil.h"

namespace chmm {

namespace {

// HTK's base kinds (HTK Book table 5.1) and qualifiers, by code.
const char* const kBaseKinds[] = {"WAVEFORM", "LPC",    "LPREFC", "LPCEPSTRA", "LPDELCEP",
                                  "IREFC",    "MFCC",   "FBANK",  "MELSPEC",   "USER",
                                  "DISCRETE", "PLP"};
constexpr int kNumBaseKinds = sizeof(kBaseKinds) / sizeof(kBaseKinds[0]);
struct Qualifier {
  const char* name;
  uint16_t bit;
};
const Qualifier kQualifiers[] = {{"_E", 0100},  {"_N", 0200},   {"_D", 0400},   {"_A", 01000},
                                 {"_C", 02000}, {"_Z", 04000},  {"_K", 010000}, {"_0", 020000},
                                 {"_V", 040000}, {"_T", 0100000}};

uint32_t GetBE32(const unsigned char* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}
uint16_t GetBE16(const unsigned char* p) {
  return static_cast<uint16_t>((p[0] << 8) | p[1]);
}
void PutBE32(std::string* s, uint32_t v) {
  const char b[4] = {static_cast<char>(v >> 24), static_cast<char>(v >> 16),
                     static_cast<char>(v >> 8), static_cast<char>(v)};
  s->append(b, 4);
}
void PutBE16(std::string* s, uint16_t v) {
  const char b[2] = {static_cast<char>(v >> 8), static_cast<char>(v)};
  s->append(b, 2);
}

}  // namespace

std::string ParmKindName(uint16_t kind) {
  const int base = kind & 077;
  std::string name = base < kNumBaseKinds ? kBaseKinds[base] : "ANON";
  for (const Qualifier& q : kQualifiers) {
    if (kind & q.bit) name += q.name;
  }
  return name;
}

uint16_t ParmKindFromName(const std::string& name) {
  const size_t us = name.find('_');
  const std::string base = name.substr(0, us);
  int code = -1;
  for (int i = 0; i < kNumBaseKinds; ++i) {
    if (base == kBaseKinds[i]) code = i;
  }
  if (code < 0) throw std::invalid_argument("unknown HTK parameter kind: " + name);
  uint16_t kind = static_cast<uint16_t>(code);
  for (size_t pos = us; pos != std::string::npos && pos < name.size(); pos += 2) {
    const std::string q = name.substr(pos, 2);
    bool found = false;
    for (const Qualifier& qual : kQualifiers) {
      if (q == qual.name) {
        kind |= qual.bit;
        found = true;
      }
    }
    if (!found) throw std::invalid_argument("unknown HTK qualifier " + q + " in " + name);
  }
  return kind;
}

HtkFeatures ParseHtk(const std::string& bytes, const std::string& name) {
  if (bytes.size() < 12) {
    throw std::runtime_error(name + ": too short for an HTK header (" + std::to_string(bytes.size()) +
                             " bytes, need 12)");
  }
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const int32_t n = static_cast<int32_t>(GetBE32(p));
  const int32_t period = static_cast<int32_t>(GetBE32(p + 4));
  const int16_t size = static_cast<int16_t>(GetBE16(p + 8));
  const uint16_t kind = GetBE16(p + 10);
  if (n < 0) throw std::runtime_error(name + ": negative frame count " + std::to_string(n));
  if (period <= 0) throw std::runtime_error(name + ": sample period " + std::to_string(period) + " is not positive");
  if (size <= 0 || size % 4 != 0) {
    throw std::runtime_error(name + ": frame size " + std::to_string(size) +
                             " bytes is not a positive multiple of 4 (float features)");
  }
  if ((kind & 077) == 0 || (kind & 02000) || (kind & 010000)) {
    throw std::runtime_error(name + ": parameter kind " + ParmKindName(kind) +
                             " is not supported (only uncompressed float features)");
  }
  const uint64_t expect = 12 + static_cast<uint64_t>(n) * static_cast<uint64_t>(size);
  if (bytes.size() != expect) {
    throw std::runtime_error(name + ": header says " + std::to_string(n) + " frames of " +
                             std::to_string(size) + " bytes (" + std::to_string(expect) +
                             " bytes in all) but the file has " + std::to_string(bytes.size()) +
                             " bytes");
  }
  HtkFeatures f;
  f.frames = n;
  f.dim = size / 4;
  f.sample_period = period;
  f.parm_kind = kind;
  f.data.resize(static_cast<size_t>(n) * f.dim);
  for (size_t i = 0; i < f.data.size(); ++i) {
    const uint32_t u = GetBE32(p + 12 + 4 * i);
    std::memcpy(&f.data[i], &u, 4);
  }
  return f;
}

HtkFeatures ReadHtk(const std::string& path) { return ParseHtk(ReadFileBytes(path), path); }

std::string SerializeHtk(const HtkFeatures& f) {
  if (f.dim <= 0 || f.dim * 4 > 32767) throw std::invalid_argument("HTK: dimension out of range");
  if (f.frames < 0 || f.frames > INT32_MAX) throw std::invalid_argument("HTK: frame count out of range");
  if (f.data.size() != static_cast<size_t>(f.frames) * f.dim) {
    throw std::invalid_argument("HTK: data size does not match frames x dim");
  }
  std::string s;
  s.reserve(12 + f.data.size() * 4);
  PutBE32(&s, static_cast<uint32_t>(f.frames));
  PutBE32(&s, static_cast<uint32_t>(f.sample_period));
  PutBE16(&s, static_cast<uint16_t>(f.dim * 4));
  PutBE16(&s, f.parm_kind);
  for (float v : f.data) {
    uint32_t u;
    std::memcpy(&u, &v, 4);
    PutBE32(&s, u);
  }
  return s;
}

void WriteHtk(const std::string& path, const HtkFeatures& f) { WriteFileAtomic(path, SerializeHtk(f)); }

}  // namespace chmm
