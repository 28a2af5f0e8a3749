// The model bundle: one folder with everything chmm-train makes and the A/V conversion needs.
//
//   BUNDLE/MANIFEST          "chmm-bundle <version>", the settings, then one line a file:
//                            "file <name> <bytes> <fnv1a64 hex>"; its last line is
//                            "end <fnv1a64 hex of every line before>"
//   BUNDLE/ATTRIBUTION.txt   the GRID attribution (CC BY 4.0) and CMUdict's notice
//   BUNDLE/appearance.app    the eigenmouths (appearance.h)
//   BUNDLE/recognition.avm   the audio HMM of phoneme states, for the recognition pass
//   BUNDLE/<system>.avm      each trained system of Table 2 (av_model.h)
//   BUNDLE/dictionary.txt    the pronunciations of the words the models were trained on
//   BUNDLE/training.json     what training measured, iteration by iteration
//   BUNDLE/phone-bigram.txt  optional: the recogniser's phone bigram counts (recognizer.h)
//   BUNDLE/state-means.bin   optional: per phoneme state, the mean visual parameters of the
//                            training frames (the evaluation's oracle, evaluation.h)
//   BUNDLE/typical-mouths.bin optional: ~500 training mouths' features and detail coefficients,
//                            for the performance refinement (mouth_renderer.h)
//   BUNDLE/jaw-candidates.bin optional: lower faces of training frames and the energy-to-opening
//                            proportion, for jaw selection (jaw.h)
// An .avm file is "CHMMAVM1", u32 format version, the attribution, one serialised AvModel and an
// FNV-1a checksum of everything before it.
//
// Writing is atomic for the whole folder: the files go to a sibling temporary folder that is
// renamed into place (a previous bundle there is replaced only once the new one is complete).
// Loading checks the manifest's version and checksum, every file's size and checksum, and every
// model's consistency, and throws std::runtime_error naming the file and what is wrong.
#pragma once

#include <string>
#include <vector>

#include "chmm/appearance.h"
#include "chmm/av_model.h"
#include "chmm/recognizer.h"
#include "chmm/units.h"

namespace chmm {

constexpr int kBundleFormatVersion = 1;

struct Bundle {
  AppearanceModel appearance;
  AvModel recognition;
  std::vector<AvModel> systems;            // the systems loaded (all of them by default)
  std::vector<std::string> system_names;   // every system the bundle has, loaded or not
  int visual_dim = 0;  // the appearance model's FeatureDim(), also when it is not loaded
  std::string dictionary;     // CMUdict-format text
  std::string training_json;  // may be empty
  // Optional files (bundles written before they existed lack them):
  std::string phone_bigram;  // phone-bigram.txt, PhoneBigram::ToText(); empty: a uniform loop
  std::string state_means;   // state-means.bin, StateMeans::Serialize() (chmm/evaluation.h)
  std::string typical_mouths;  // typical-mouths.bin, TypicalMouths::Serialize() (mouth_renderer.h)
  std::string jaw_candidates;  // jaw-candidates.bin, JawCandidates::Serialize() (jaw.h)
  std::string attribution;   // written to ATTRIBUTION.txt and into every model file

  // The system named `name`; throws std::out_of_range listing the bundle's systems.
  const AvModel& System(const std::string& name) const;
  // The recogniser's phone bigram (a uniform loop when the bundle has none) and the dictionary,
  // parsed (LoadBundle has checked that they parse).
  PhoneBigram Bigram() const;
  Dictionary Pronunciations() const;
};

// What LoadBundle reads: a program that needs part of a bundle (pcamouth: the eigenmouths, the
// typical mouths and the jaw candidates; chmmconvert: one system) skips reading, checking and
// parsing the rest, most of a bundle's bytes and of its load time. The manifest is always
// checked, and every file that is read is checked against it.
struct BundleLoadOptions {
  bool recognition = true;  // recognition.avm
  // appearance.app: without it only its header is read, for Bundle::visual_dim (chmmconvert needs
  // the dimension, not the eigenmouths: most of the bundle's bytes).
  bool appearance = true;
  bool all_systems = true;  // every <system>.avm
  // When !all_systems: only those of these systems that the bundle has (Bundle::system_names
  // lists what it has).
  std::vector<std::string> systems;
};

void SaveBundle(const Bundle& bundle, const std::string& dir);
Bundle LoadBundle(const std::string& dir, const BundleLoadOptions& opts = {});

// One AV model file on its own (the format above).
std::string SerializeAvModelFile(const AvModel& model, const std::string& attribution);
AvModel ParseAvModelFile(const std::string& bytes, const std::string& name,
                         std::string* attribution = nullptr);

}  // namespace chmm
