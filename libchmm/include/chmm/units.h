// Speech units of the two chains: phonemes (audio chain) and visemes (visual chain), and the
// pronunciation dictionary that turns GRID's words into phonemes.
//
// Vocabulary:
//   phoneme   an ARPAbet phone without stress (the 39 of CMUdict) or SIL, silence; GRID's short pause
//             `sp` maps to SIL. This is the audio chain's unit set (index = PhonemeId).
//   TIMIT set the 47 phonemes of the paper's Table 1: the 39 ARPAbet phones, sil and sp, and TIMIT's
//             reduced and syllabic phones ax, axr, ix, el, em, en (which CMUdict transcribes as AH,
//             ER, IH, AH L, AH M, AH N).
//   viseme    one of the 13 visual classes of Table 1 (place of articulation, after Potamianos et al.
//             2003): sip, lr1..lr4, as, af, al, pa, bi, de, ld, ve. Every phoneme maps to one.
// Table 1's "/et/" in lr1 is read as /er/ (an OCR slip: Potamianos' table has /er/ there).
#pragma once

#include <map>
#include <string>
#include <vector>

namespace chmm {

using PhonemeId = int;
using VisemeId = int;

// The audio chain's phonemes: AA AE AH ... ZH (39), then SIL. Index = PhonemeId.
const std::vector<std::string>& Phonemes();
int NumPhonemes();
PhonemeId SilPhoneme();
// Upper- or lower-case ARPAbet, stress digits ignored ("AH0" = AH), sil/sp/SIL/SP = SIL, and the TIMIT
// extras folded onto their ARPAbet equivalents (ax = AH, axr = ER, ix = IH, el = L, em = M, en = N).
// Returns -1 for anything else.
PhonemeId PhonemeIndex(const std::string& name);

// The 47 phonemes of the paper's Table 1 (lower case, TIMIT spelling).
const std::vector<std::string>& TimitPhonemes();

// The 13 visemes of Table 1, in the table's order. Index = VisemeId.
const std::vector<std::string>& Visemes();
int NumVisemes();
VisemeId VisemeOf(PhonemeId p);
// Table 1 itself: viseme name -> its TIMIT phonemes.
const std::map<std::string, std::vector<std::string>>& VisemeTable();

// A pronunciation dictionary in CMUdict's format: "word PH PH ..." a line, variants as "word(2)";
// ';;;' comments. Phones are mapped with PhonemeIndex(); an unknown phone is an error.
class Dictionary {
 public:
  // Throws std::runtime_error("<path>:<line>: ...") on a malformed line or an unknown phone.
  static Dictionary Load(const std::string& path);
  static Dictionary Parse(const std::string& text, const std::string& name);

  bool Contains(const std::string& word) const { return entries_.count(word) > 0; }
  // Every pronunciation of `word`, in the file's order; throws std::out_of_range naming the word.
  const std::vector<std::vector<PhonemeId>>& Pronunciations(const std::string& word) const;
  size_t size() const { return entries_.size(); }
  // Only the given words; throws std::runtime_error listing every word the dictionary lacks.
  Dictionary Subset(const std::vector<std::string>& words) const;
  // CMUdict's format again ("word PH PH", variants as "word(2)"), words sorted; Parse reads it.
  std::string ToText() const;

 private:
  std::map<std::string, std::vector<std::vector<PhonemeId>>> entries_;
};

// The pronunciations a GRID word may take: all of the dictionary's, except GRID's letter "a",
// spoken as the letter name (EY) only. Throws std::runtime_error naming a word the dictionary
// lacks.
std::vector<std::vector<PhonemeId>> GridPronunciations(const Dictionary& dict,
                                                       const std::string& word);

// Debian's pocketsphinx-en-us ships CMUdict here.
extern const char kCmuDictPath[];
// GRID's 51 words: command, colour, preposition, letter (no w), digit, adverb.
const std::vector<std::string>& GridWords();

}  // namespace chmm
