// Parsers of GRID's word alignments, the shared phone alignments and id lists.
#include <gtest/gtest.h>

#include "chmm/corpus.h"

namespace chmm {
namespace {

TEST(WordAlignment, ParsesGridUnits) {
  const auto w = ParseWordAlignment("0 23750 sil\n23750 29500 bin\n29500 34000 blue\n", "x.align");
  ASSERT_EQ(w.size(), 3u);
  EXPECT_EQ(w[1].start, 23750);
  EXPECT_EQ(w[1].end, 29500);
  EXPECT_EQ(w[1].word, "bin");
  EXPECT_EQ(w[1].start / 1000, 23);  // the 25 fps video frame it starts in
}

TEST(WordAlignment, ToleratesCrlfAndBlankLines) {
  const auto w = ParseWordAlignment("0 100 sil\r\n\r\n100 200 bin\r\n", "x.align");
  ASSERT_EQ(w.size(), 2u);
  EXPECT_EQ(w[1].word, "bin");
}

TEST(WordAlignment, BadLinesNameFileAndLine) {
  auto msg = [](const std::string& text) {
    try {
      ParseWordAlignment(text, "x.align");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_EQ(msg("0 100 sil\n100 abc bin\n").rfind("x.align:2: ", 0), 0u);
  EXPECT_EQ(msg("0 100\n").rfind("x.align:1: ", 0), 0u);
  EXPECT_EQ(msg("200 100 sil\n").rfind("x.align:1: ", 0), 0u);
  EXPECT_EQ(msg("0 100 sil\n50 200 bin\n").rfind("x.align:2: ", 0), 0u);
  EXPECT_EQ(msg("-5 100 sil\n").rfind("x.align:1: ", 0), 0u);
  EXPECT_NE(msg("").find("empty"), std::string::npos);
  EXPECT_NE(msg("\x01\x02\xff binary").find("x.align"), std::string::npos);
}

TEST(PhoneAlignment, ParsesSecondsPhonesAndWords) {
  const auto p = ParsePhoneAlignment("0.000 0.950 SIL -\n0.950 1.010 B bin\n", "x.phn");
  ASSERT_EQ(p.size(), 2u);
  EXPECT_DOUBLE_EQ(p[1].start, 0.95);
  EXPECT_EQ(p[1].phone, "B");
  EXPECT_EQ(p[1].word, "bin");
  EXPECT_THROW(ParsePhoneAlignment("0.0 0.5 b bin\n", "x.phn"), std::runtime_error);
  EXPECT_THROW(ParsePhoneAlignment("0.0 nan B bin\n", "x.phn"), std::runtime_error);
  EXPECT_THROW(ParsePhoneAlignment("0.0 0.5 B\n", "x.phn"), std::runtime_error);
}

TEST(IdList, SkipsCommentsAndRejectsJunk) {
  const auto ids = ParseIdList("bbaf2n\n# a comment\n\nbbaf3s\n", "l.txt");
  ASSERT_EQ(ids.size(), 2u);
  EXPECT_EQ(ids[1], "bbaf3s");
  EXPECT_THROW(ParseIdList("bbaf2n extra\n", "l.txt"), std::runtime_error);
  EXPECT_THROW(ParseIdList("../etc/passwd\n", "l.txt"), std::runtime_error);
}

}  // namespace
}  // namespace chmm
