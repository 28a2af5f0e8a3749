// GRID corpus reader (Cooke et al. 2006, CC BY 4.0): layouts, sentence ids, word and phone alignments.
//
// Two layouts are accepted, detected from what the folder holds:
//   shared    the project's folder (../shared/data/grid-s1): video/<id>.mkv (H.264 + FLAC 16 kHz),
//             align/<id>.align, phones/<id>.phn, splits/{train,val,test}.txt
//   official  GRID as downloaded: <speaker>/<id>.mpg (MPEG-1 video with MP2 audio, 44.1 kHz stereo) and
//             alignments/<speaker>/<id>.align; no phone alignment, no splits.
// Times: word alignments are in GRID's units of 1/25000 s (1000 units = one 25 fps video frame);
// phone alignments are in seconds. Decoding the media is not done here (libchmm has no GStreamer):
// MediaPath() names the file and the chmm-media library decodes it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace chmm {

constexpr int64_t kGridUnitsPerSecond = 25000;

struct WordSegment {
  int64_t start = 0;  // 1/25000 s
  int64_t end = 0;
  std::string word;  // "sil", "sp" or one of GRID's 51 words
};

struct PhoneSegment {
  double start = 0.0;  // seconds
  double end = 0.0;
  std::string phone;  // ARPAbet without stress, or SIL
  std::string word;   // the word it belongs to, "-" for silence
};

// Parsers for the text formats; `name` appears in errors. Throw std::runtime_error("<name>:<line>: ...").
std::vector<WordSegment> ParseWordAlignment(const std::string& text, const std::string& name);
std::vector<PhoneSegment> ParsePhoneAlignment(const std::string& text, const std::string& name);
// One id a line; blank lines and '#' comments are skipped; ids are [a-z0-9]+.
std::vector<std::string> ParseIdList(const std::string& text, const std::string& name);

enum class CorpusLayout { kShared, kOfficial };

class Corpus {
 public:
  // Throws std::runtime_error naming the folder when it is neither layout.
  explicit Corpus(const std::string& dir, const std::string& speaker = "s1");

  CorpusLayout layout() const { return layout_; }
  const std::string& dir() const { return dir_; }
  const std::string& speaker() const { return speaker_; }
  bool HasPhoneAlignments() const { return layout_ == CorpusLayout::kShared; }

  // Every sentence that has media, sorted.
  std::vector<std::string> Ids() const;
  // Ids from a list file; a relative path that does not exist as given is looked up in splits/.
  // Each id must have media in this corpus. Throws naming the file and the id.
  std::vector<std::string> ReadList(const std::string& list) const;

  std::string MediaPath(const std::string& id) const;
  std::string WordAlignmentPath(const std::string& id) const;
  std::string PhoneAlignmentPath(const std::string& id) const;  // empty in the official layout

  std::vector<WordSegment> Words(const std::string& id) const;
  std::vector<PhoneSegment> Phones(const std::string& id) const;  // throws in the official layout

 private:
  std::string dir_;
  std::string speaker_;
  CorpusLayout layout_;
};

// The folder tests and tools use when none is given: $CHMM_GRID_DIR, else `fallback`.
std::string DefaultGridDir(const std::string& fallback);

// The attribution every model, document or video made from GRID must carry.
extern const char kGridAttribution[];

}  // namespace chmm
