// Phonemes, visemes (the paper's Table 1) and the CMUdict pronunciations of GRID's words.
#include <gtest/gtest.h>

#include <set>

#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/units.h"
#include "testutil.h"

namespace chmm {
namespace {

TEST(Units, SetSizes) {
  EXPECT_EQ(NumPhonemes(), 40);  // 39 ARPAbet + SIL
  EXPECT_EQ(Phonemes()[SilPhoneme()], "SIL");
  EXPECT_EQ(TimitPhonemes().size(), 47u);  // the paper's 47
  EXPECT_EQ(NumVisemes(), 13);
  EXPECT_EQ(VisemeTable().size(), 13u);
  std::set<std::string> in_table;
  for (const auto& [v, phones] : VisemeTable()) in_table.insert(phones.begin(), phones.end());
  EXPECT_EQ(in_table, std::set<std::string>(TimitPhonemes().begin(), TimitPhonemes().end()))
      << "Table 1 must cover the 47 phonemes exactly once";
}

TEST(Units, PhonemeNames) {
  EXPECT_EQ(PhonemeIndex("AH0"), PhonemeIndex("AH"));
  EXPECT_EQ(PhonemeIndex("ah"), PhonemeIndex("AH"));
  EXPECT_EQ(PhonemeIndex("sp"), SilPhoneme());
  EXPECT_EQ(PhonemeIndex("sil"), SilPhoneme());
  EXPECT_EQ(PhonemeIndex("en"), PhonemeIndex("N"));
  EXPECT_EQ(PhonemeIndex("XX"), -1);
  EXPECT_EQ(PhonemeIndex(""), -1);
}

TEST(Units, EveryPhonemeHasTheVisemeOfTable1) {
  const auto& names = Visemes();
  for (PhonemeId p = 0; p < NumPhonemes(); ++p) ASSERT_GE(VisemeOf(p), 0) << Phonemes()[p];
  EXPECT_EQ(names[VisemeOf(SilPhoneme())], "sip");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("B"))], "bi");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("M"))], "bi");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("UW"))], "lr2");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("ER"))], "lr1");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("F"))], "ld");
  EXPECT_EQ(names[VisemeOf(PhonemeIndex("W"))], "ve");
  // Every entry of the table lands in its own viseme, except the TIMIT phones that CMUdict cannot
  // tell apart from another phoneme (ax = AH, axr = ER, em = M): those fold onto their ARPAbet twin.
  const std::set<std::string> folded = {"ax", "axr", "em"};
  for (int v = 0; v < NumVisemes(); ++v) {
    for (const std::string& t : VisemeTable().at(names[v])) {
      if (folded.count(t)) continue;
      EXPECT_EQ(VisemeOf(PhonemeIndex(t)), v) << t;
    }
  }
  EXPECT_THROW(VisemeOf(-1), std::out_of_range);
}

TEST(Dictionary, ParsesCmudictFormat) {
  const Dictionary d = Dictionary::Parse(";;; comment\na AH\na(2) EY\nzero Z IH1 R OW0\n", "t.dict");
  EXPECT_EQ(d.size(), 2u);
  ASSERT_EQ(d.Pronunciations("a").size(), 2u);
  EXPECT_EQ(d.Pronunciations("a")[1], std::vector<PhonemeId>{PhonemeIndex("EY")});
  EXPECT_EQ(d.Pronunciations("zero").size(), 1u);
  EXPECT_EQ(d.Pronunciations("zero")[0].size(), 4u);
  EXPECT_THROW(d.Pronunciations("b"), std::out_of_range);
  try {
    Dictionary::Parse("a AH\nb QQ\n", "t.dict");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("t.dict:2: ", 0), 0u) << e.what();
  }
  EXPECT_THROW(Dictionary::Parse("", "t.dict"), std::runtime_error);
  EXPECT_THROW(Dictionary::Parse("word\n", "t.dict"), std::runtime_error);
  try {
    d.Subset({"a", "blue", "green"});
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("blue green"), std::string::npos) << e.what();
  }
}

TEST(Dictionary, CmudictCoversGridsWords) {
  EXPECT_EQ(GridWords().size(), 51u);
  EXPECT_EQ(std::set<std::string>(GridWords().begin(), GridWords().end()).size(), 51u);
  if (!FileExists(kCmuDictPath)) {
    if (test::InCi()) FAIL() << kCmuDictPath << " missing (Debian package pocketsphinx-en-us)";
    GTEST_SKIP() << kCmuDictPath << " missing: install pocketsphinx-en-us";
  }
  const Dictionary cmu = Dictionary::Load(kCmuDictPath);
  EXPECT_GT(cmu.size(), 100000u);
  const Dictionary grid = cmu.Subset(GridWords());
  EXPECT_EQ(grid.size(), 51u);
  // Letter names: "a" as EY is among its pronunciations.
  bool ey = false;
  for (const auto& p : grid.Pronunciations("a")) ey |= p == std::vector<PhonemeId>{PhonemeIndex("EY")};
  EXPECT_TRUE(ey);
}

TEST(Units, GridPhoneAlignmentsUseOurPhonemes) {
  CHMM_REQUIRE_GRID(dir);
  const Corpus c(dir);
  std::set<std::string> seen;
  for (const std::string& id : c.Ids()) {
    for (const PhoneSegment& p : c.Phones(id)) {
      ASSERT_GE(PhonemeIndex(p.phone), 0) << id << ": " << p.phone;
      seen.insert(p.phone);
    }
  }
  EXPECT_EQ(seen.size(), 34u);  // the README: 33 phones + SIL occur
}

}  // namespace
}  // namespace chmm
