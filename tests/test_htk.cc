// HTK parameter files: round trip, byte layout, and refusal of damaged files.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "chmm/fileutil.h"
#include "chmm/htk.h"
#include "testutil.h"

namespace chmm {
namespace {

HtkFeatures Example() {
  HtkFeatures f;
  f.frames = 3;
  f.dim = 39;
  f.parm_kind = 838;
  for (int i = 0; i < 3 * 39; ++i) f.data.push_back(std::sin(0.1f * i) * 100.0f);
  return f;
}

TEST(Htk, KindNamesRoundTrip) {
  EXPECT_EQ(ParmKindName(838), "MFCC_E_D_A");
  EXPECT_EQ(ParmKindFromName("MFCC_E_D_A"), 838);
  EXPECT_EQ(ParmKindFromName("MFCC"), 6);
  EXPECT_EQ(ParmKindFromName("USER"), 9);
  EXPECT_THROW(ParmKindFromName("MFCC_Q"), std::invalid_argument);
  EXPECT_THROW(ParmKindFromName("NOPE"), std::invalid_argument);
}

TEST(Htk, HeaderIsBigEndian) {
  const std::string s = SerializeHtk(Example());
  ASSERT_EQ(s.size(), 12u + 3 * 39 * 4);
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  EXPECT_EQ(p[3], 3);         // nSamples
  EXPECT_EQ(p[0] + p[1] + p[2], 0);
  EXPECT_EQ((p[4] << 24) | (p[5] << 16) | (p[6] << 8) | p[7], 100000);  // sampPeriod
  EXPECT_EQ((p[8] << 8) | p[9], 156);   // sampSize
  EXPECT_EQ((p[10] << 8) | p[11], 838);  // parmKind
  // The first value, 0.0f, then sin(0.1)*100 = 9.9833f = 0x411FBA... big-endian.
  EXPECT_EQ(p[16], 0x41);
}

TEST(Htk, RoundTripThroughAFile) {
  const std::string path = test::TempDir() + "/x.htk";
  const HtkFeatures f = Example();
  WriteHtk(path, f);
  const HtkFeatures g = ReadHtk(path);
  EXPECT_EQ(g.frames, 3);
  EXPECT_EQ(g.dim, 39);
  EXPECT_EQ(g.sample_period, 100000);
  EXPECT_EQ(g.parm_kind, 838);
  EXPECT_EQ(g.data, f.data);
}

TEST(Htk, DamagedFilesAreRefusedWithTheirName) {
  const std::string good = SerializeHtk(Example());
  auto expect_error = [](const std::string& bytes, const char* what) {
    try {
      ParseHtk(bytes, "bad.htk");
      ADD_FAILURE() << "accepted: " << what;
    } catch (const std::runtime_error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("bad.htk: ", 0), 0u) << e.what();
    }
  };
  expect_error("", "empty");
  expect_error(good.substr(0, 11), "short header");
  expect_error(good.substr(0, good.size() - 1), "truncated data");
  expect_error(good + "x", "trailing byte");
  std::string s = good;
  s[8] = 0;
  s[9] = 3;  // sampSize 3: not floats
  expect_error(s, "odd frame size");
  s = good;
  s[0] = static_cast<char>(0x80);  // negative count
  expect_error(s, "negative count");
  s = good;
  s[10] = static_cast<char>((838 | 02000) >> 8);  // compressed
  expect_error(s, "compressed kind");
  s = good;
  s[4] = s[5] = s[6] = s[7] = 0;
  expect_error(s, "zero period");
}

TEST(Htk, MissingFileIsNamed) {
  try {
    ReadHtk("/nonexistent/dir/f.htk");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/f.htk"), std::string::npos);
  }
}

TEST(FileUtil, AtomicWriteLeavesNoTemporaryBehind) {
  const std::string dir = test::TempDir() + "/atomic";
  ASSERT_EQ(0, system(("mkdir -p " + dir).c_str()));
  WriteFileAtomic(dir + "/a.bin", "hello");
  EXPECT_EQ(ReadFileBytes(dir + "/a.bin"), "hello");
  EXPECT_THROW(WriteFileAtomic(dir + "/missing/a.bin", "x"), std::runtime_error);
  int files = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 1);
}

}  // namespace
}  // namespace chmm
