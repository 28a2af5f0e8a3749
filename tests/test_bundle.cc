// The model bundle: round trip, and every kind of damage refused with a message naming it.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "chmm/bundle.h"
#include "chmm/fileutil.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;

Bundle SmallBundle() {
  std::mt19937 rng(1);
  std::uniform_int_distribution<int> px(0, 255);
  AppearanceTrainer trainer(8, 5);
  std::vector<uint8_t> crop(trainer.CropSize());
  for (int n = 0; n < 30; ++n) {
    for (uint8_t& v : crop) v = static_cast<uint8_t>(px(rng));
    trainer.AcceptCrop(crop.data());
  }
  AppearanceTrainerOptions ao;
  ao.num_coeffs = 3;
  Bundle b;
  b.appearance = trainer.Train(ao);
  b.attribution = "test attribution";
  b.appearance.set_attribution(b.attribution);
  b.recognition =
      AvModel::Create("recognition", Structure::kHmm, UnitSet::kPhoneme, 3, 39, 9, Feature::kAudio);
  for (const SystemSpec& s : TableSystems())
    b.systems.push_back(AvModel::CreateSystem(s, 3, 39, 9));
  b.systems[4].chains[0].stay(7, 2) = 0.25;
  b.dictionary = "bin B IH N\n";
  b.training_json = "{\"systems\": {}}\n";
  return b;
}

std::string Dir(const std::string& name) { return test::TempDir() + "/" + name; }

std::string LoadError(const std::string& dir) {
  try {
    LoadBundle(dir);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

void Rewrite(const std::string& path, const std::function<void(std::string*)>& edit) {
  std::string bytes = ReadFileBytes(path);
  edit(&bytes);
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

TEST(Bundle, RoundTrip) {
  const Bundle b = SmallBundle();
  const std::string dir = Dir("rt");
  SaveBundle(b, dir);
  const Bundle back = LoadBundle(dir);
  ASSERT_EQ(back.systems.size(), 6u);
  EXPECT_EQ(back.System("ph-chmm").chains[0].stay(7, 2), 0.25);
  EXPECT_EQ(back.System("ph-vi-chmm").chains[1].units, UnitSet::kViseme);
  EXPECT_EQ(back.recognition.name, "recognition");
  EXPECT_EQ(back.appearance.FeatureDim(), 9);
  EXPECT_EQ(back.dictionary, b.dictionary);
  EXPECT_EQ(back.training_json, b.training_json);
  EXPECT_EQ(back.attribution, "test attribution");
  EXPECT_THROW(back.System("ph-nn"), std::out_of_range);
  // Saving again over it replaces it whole, leaving no temporary folder beside it.
  Bundle fewer = b;
  fewer.systems.resize(2);
  SaveBundle(fewer, dir);
  EXPECT_EQ(LoadBundle(dir).systems.size(), 2u);
  for (const auto& e : fs::directory_iterator(test::TempDir())) {
    EXPECT_EQ(e.path().filename().string().find(".rt."), std::string::npos) << e.path();
  }
}

// Loading part of a bundle: only the systems asked for (the names of all of them are still
// there), without the recognition model; the files not read are not checked.
TEST(Bundle, LoadsOnlyWhatIsAskedFor) {
  const std::string dir = Dir("parts");
  SaveBundle(SmallBundle(), dir);
  BundleLoadOptions one;
  one.all_systems = false;
  one.systems = {"ph-chmm", "ph-nn"};
  const Bundle b = LoadBundle(dir, one);
  ASSERT_EQ(b.systems.size(), 1u);
  EXPECT_EQ(b.systems[0].name, "ph-chmm");
  EXPECT_EQ(b.systems[0].chains[0].stay(7, 2), 0.25);
  EXPECT_EQ(b.system_names.size(), 6u);
  EXPECT_EQ(b.recognition.name, "recognition");
  EXPECT_EQ(LoadBundle(dir).system_names, b.system_names);

  BundleLoadOptions none;
  none.all_systems = false;
  none.recognition = false;
  // A damaged file that is not read does not stop the rest from loading; the full load refuses it.
  Rewrite(dir + "/ph-hmm.avm", [](std::string* s) { (*s)[s->size() / 2] ^= 1; });
  Rewrite(dir + "/recognition.avm", [](std::string* s) { (*s)[s->size() / 2] ^= 1; });
  const Bundle c = LoadBundle(dir, none);
  EXPECT_TRUE(c.systems.empty());
  EXPECT_EQ(c.appearance.FeatureDim(), 9);
  EXPECT_EQ(c.visual_dim, 9);
  EXPECT_NE(LoadError(dir).find("checksum mismatch"), std::string::npos);
  EXPECT_NE(LoadError(dir).find("recognition.avm"), std::string::npos);
  // Without the appearance model only its header is read: the dimension, not the eigenmouths.
  BundleLoadOptions header = none;
  header.appearance = false;
  header.systems = {"ph-chmm"};
  const Bundle d = LoadBundle(dir, header);
  EXPECT_EQ(d.visual_dim, 9);
  EXPECT_TRUE(d.appearance.IsEmpty());
  ASSERT_EQ(d.systems.size(), 1u);
  Rewrite(dir + "/appearance.app", [](std::string* s) { (*s)[0] = 'X'; });
  EXPECT_THROW(LoadBundle(dir, header), std::runtime_error);
}

// The optional files: absent in older bundles (empty fields), carried and checked when present.
TEST(Bundle, OptionalBigramAndStateMeans) {
  Bundle b = SmallBundle();
  SaveBundle(b, Dir("opt0"));
  EXPECT_TRUE(LoadBundle(Dir("opt0")).phone_bigram.empty());
  EXPECT_FALSE(fs::exists(Dir("opt0") + "/phone-bigram.txt"));
  b.phone_bigram = "chmm-phone-bigram 1\nB IH 3\nend\n";
  b.state_means = std::string("CHMMSTM1 not parsed by the bundle");
  SaveBundle(b, Dir("opt"));
  const Bundle back = LoadBundle(Dir("opt"));
  EXPECT_EQ(back.phone_bigram, b.phone_bigram);
  EXPECT_EQ(back.state_means, b.state_means);
  Rewrite(Dir("opt") + "/phone-bigram.txt", [](std::string* s) { (*s)[20] ^= 1; });
  EXPECT_NE(LoadError(Dir("opt")).find("phone-bigram.txt: checksum mismatch"), std::string::npos)
      << LoadError(Dir("opt"));
}

TEST(Bundle, RefusesDamage) {
  const Bundle b = SmallBundle();
  struct Case {
    const char* name;
    std::function<void(const std::string& dir)> damage;
    const char* expect;  // in the message
  };
  const std::vector<Case> cases = {
      {"flipped byte in a model",
       [](const std::string& d) {
         Rewrite(d + "/ph-chmm.avm", [](std::string* s) { (*s)[s->size() / 2] ^= 0x20; });
       },
       "ph-chmm.avm: checksum mismatch"},
      {"truncated model",
       [](const std::string& d) {
         Rewrite(d + "/recognition.avm", [](std::string* s) { s->resize(s->size() - 10); });
       },
       "recognition.avm"},
      {"missing model", [](const std::string& d) { fs::remove(d + "/ph-hmm.avm"); },
       "ph-hmm.avm: missing"},
      {"wrong version",
       [](const std::string& d) {
         Rewrite(d + "/MANIFEST", [](std::string* s) { s->replace(0, 13, "chmm-bundle 9"); });
       },
       "MANIFEST"},
      {"edited manifest",
       [](const std::string& d) {
         Rewrite(d + "/MANIFEST",
                 [](std::string* s) { s->insert(s->find("system"), "system x\n"); });
       },
       "MANIFEST: checksum mismatch"},
      {"no manifest", [](const std::string& d) { fs::remove(d + "/MANIFEST"); }, "no MANIFEST"},
      {"damaged appearance model",
       [](const std::string& d) {
         Rewrite(d + "/appearance.app", [](std::string* s) { (*s)[100] ^= 1; });
       },
       "appearance.app"},
  };
  for (const Case& c : cases) {
    const std::string dir = Dir(std::string("dmg-") + std::to_string(&c - cases.data()));
    SaveBundle(b, dir);
    ASSERT_EQ(LoadError(dir), "") << c.name;
    c.damage(dir);
    const std::string err = LoadError(dir);
    EXPECT_NE(err.find(c.expect), std::string::npos) << c.name << ": " << err;
  }
  EXPECT_NE(LoadError(Dir("nothing-here")).find("not a folder"), std::string::npos);
}

TEST(Bundle, ModelFileVersionAndAttribution) {
  const AvModel m = AvModel::Create("m", Structure::kFhmm, UnitSet::kViseme, 3, 39, 9);
  std::string bytes = SerializeAvModelFile(m, "attr");
  std::string attribution;
  EXPECT_EQ(ParseAvModelFile(bytes, "f", &attribution).name, "m");
  EXPECT_EQ(attribution, "attr");
  bytes[8] = 7;  // the format version
  try {
    ParseAvModelFile(bytes, "f");
    ADD_FAILURE() << "accepted version 7";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("version 7"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ParseAvModelFile("garbage", "f"), std::runtime_error);
}

TEST(Bundle, DoesNotReplaceAFolderThatIsNotABundle) {
  const std::string dir = Dir("not-a-bundle");
  fs::create_directories(dir);
  std::ofstream(dir + "/precious.txt") << "keep me";
  EXPECT_THROW(SaveBundle(SmallBundle(), dir), std::runtime_error);
  EXPECT_TRUE(FileExists(dir + "/precious.txt"));
}

}  // namespace
}  // namespace chmm
