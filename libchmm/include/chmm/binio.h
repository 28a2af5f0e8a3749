// Little-endian binary encoding and the FNV-1a checksum, shared by the model file writers and
// readers (appearance model, GMMs, AV models, bundles). Internal to libchmm.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>

namespace chmm {
namespace binio {

inline void PutU32(std::string* s, uint32_t v) {
  const char b[4] = {static_cast<char>(v), static_cast<char>(v >> 8), static_cast<char>(v >> 16),
                     static_cast<char>(v >> 24)};
  s->append(b, 4);
}
inline void PutU64(std::string* s, uint64_t v) {
  PutU32(s, static_cast<uint32_t>(v));
  PutU32(s, static_cast<uint32_t>(v >> 32));
}
inline void PutF64(std::string* s, double v) {
  uint64_t u;
  std::memcpy(&u, &v, 8);
  PutU64(s, u);
}
inline void PutF32s(std::string* s, const float* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    uint32_t u;
    std::memcpy(&u, &v[i], 4);
    PutU32(s, u);
  }
}
inline uint32_t GetU32(const unsigned char* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8) | (uint32_t{p[2]} << 16) | (uint32_t{p[3]} << 24);
}
inline uint64_t GetU64(const unsigned char* p) {
  return GetU32(p) | (uint64_t{GetU32(p + 4)} << 32);
}
inline double GetF64(const unsigned char* p) {
  const uint64_t u = GetU64(p);
  double v;
  std::memcpy(&v, &u, 8);
  return v;
}
inline void GetF32s(const unsigned char* p, float* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    const uint32_t u = GetU32(p + 4 * i);
    std::memcpy(&v[i], &u, 4);
  }
}

// FNV-1a, 64 bits: catches truncation and flipped bytes in model files (not tampering).
inline uint64_t Fnv1a64(const char* data, size_t n) {
  uint64_t h = 14695981039346656037ULL;
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= 1099511628211ULL;
  }
  return h;
}

}  // namespace binio
}  // namespace chmm
