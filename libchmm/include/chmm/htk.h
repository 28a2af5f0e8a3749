// HTK parameter files (HTK Book 5.10.1): a 12-byte big-endian header, then frames of big-endian floats.
//   header: nSamples (int32, frames), sampPeriod (int32, 100 ns units), sampSize (int16, bytes per
//   frame), parmKind (int16: base kind in the low 6 bits, qualifiers above: _E 0100, _D 0400, _A 01000).
// Only uncompressed float kinds are read and written (no _C, no _K CRC, no WAVEFORM).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace chmm {

struct HtkFeatures {
  int64_t frames = 0;
  int dim = 0;
  int32_t sample_period = 100000;  // 100 ns units: 100000 = 10 ms = 100 Hz
  uint16_t parm_kind = 0;
  std::vector<float> data;  // frames x dim, row-major
};

// Parses the bytes of an HTK parameter file; `name` is used in error messages.
// Throws std::runtime_error("<name>: <reason>") on a short, oversized or inconsistent file.
HtkFeatures ParseHtk(const std::string& bytes, const std::string& name);
HtkFeatures ReadHtk(const std::string& path);

// Serialises features as an HTK parameter file.
std::string SerializeHtk(const HtkFeatures& f);
// Writes atomically: to a temporary name beside `path`, then renames. Throws std::runtime_error.
void WriteHtk(const std::string& path, const HtkFeatures& f);

// "MFCC_E_D_A" for 838, and back; ParmKindFromName throws std::invalid_argument on an unknown name.
std::string ParmKindName(uint16_t kind);
uint16_t ParmKindFromName(const std::string& name);

}  // namespace chmm
