// Small file helpers shared by the readers and writers: every read is checked, every write atomic.
#pragma once

#include <string>

namespace chmm {

// Whole file as bytes. Throws std::runtime_error("<path>: <reason>") when it cannot be read.
std::string ReadFileBytes(const std::string& path);
// Writes `bytes` to a temporary file beside `path`, flushes, then renames it over `path`, so a reader
// never sees a half-written file. Throws std::runtime_error; the temporary is removed on failure.
void WriteFileAtomic(const std::string& path, const std::string& bytes);
bool FileExists(const std::string& path);
bool IsDirectory(const std::string& path);

}  // namespace chmm
