// The front ends of Fig. 1 over whole files, for the tools that train and evaluate: MFCCs of the
// audio (mfcc.h) and the tracked mouth crops of every video frame (mouth_tracker.h), with an
// optional on-disk cache, and the visual features once an appearance model exists.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "chmm/appearance.h"
#include "chmm/av_model.h"
#include "chmm/corpus.h"
#include "chmm/jaw.h"
#include "chmm/mouth_tracker.h"
#include "chmm/units.h"

namespace chmm::tools {

// What the front ends make of one file.
struct SentenceFrontEnd {
  std::string id;
  Eigen::MatrixXf mfcc;       // T x 39, 100 Hz
  int video_frames = 0;       // N
  int crop_width = 0, crop_height = 0;
  std::vector<uint8_t> crops;  // N crops of crop_width x crop_height RGB; a frame where the mouth
                               // was lost holds the nearest tracked frame's crop
  int untracked = 0;           // frames where the mouth was not found
  bool from_cache = false;
};

struct FrontEndOptions {
  std::string cache_dir;  // empty: no cache
  int num_threads = 2;
  std::function<void(int done, int total)> progress;  // after each file, from any thread (locked)
};

// Every id of `ids` in `corpus`, in order. A file that fails (unreadable, no audio, no frame
// where the mouth is found) throws std::runtime_error naming it.
std::vector<SentenceFrontEnd> RunFrontEnds(const Corpus& corpus, const std::vector<std::string>& ids,
                                           const FrontEndOptions& opts);

// Visual features at 100 Hz (T x 3 * num_coeffs): each frame's crop projected on the eigenmouths,
// then up-sampled to the MFCC frames (resample.h).
Eigen::MatrixXf VisualFeatures(const AppearanceModel& model, const SentenceFrontEnd& fe);

// Jaw selection's training frames (jaw.h) from the videos of `fes` (decoded and tracked again:
// the cache keeps only mouth crops): every frame where the face is found, with its patch, outline,
// opening and relative energy (from fe.mfcc's energy term). *peaks gets each sentence's energy peak.
std::vector<JawSample> CollectJawSamples(const Corpus& corpus,
                                         const std::vector<const SentenceFrontEnd*>& fes,
                                         const JawPatchSpec& spec, int num_threads,
                                         std::vector<float>* peaks);

// The labels of one sentence: from its phone alignment (phonemes and phoneme_starts), or, when
// `from_words` (a flat start, GRID's official layout), from the word alignment and the dictionary
// (phonemes only). Needs u->audio for the frame count.
void Label(const Corpus& corpus, const std::string& id, bool from_words, const Dictionary& dict,
           AvUtterance* u);

}  // namespace chmm::tools
