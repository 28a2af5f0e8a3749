// The front ends over whole files, with a cache (see frontend.h).
#include "frontend.h"

#include <sys/stat.h>

#include <atomic>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <stdexcept>

#include "chmm-media.h"
#include "chmm/binio.h"
#include "chmm/fileutil.h"
#include "chmm/mfcc.h"
#include "chmm/parallel.h"
#include "chmm/resample.h"
#include "chmm/training.h"

namespace chmm::tools {

namespace {

// Bump when the MFCC or the tracker/crop change what they produce: old cache files are then
// recomputed, not reused.
constexpr uint32_t kCacheVersion = 1;
constexpr char kCacheMagic[8] = {'C', 'H', 'M', 'M', 'F', 'E', 'C', '1'};

// A little-endian u32 at *at, advancing it; false past the end.
bool GetU32(const std::string& s, size_t* at, uint32_t* v) {
  if (*at + 4 > s.size()) return false;
  *v = binio::GetU32(reinterpret_cast<const unsigned char*>(s.data()) + *at);
  *at += 4;
  return true;
}

// What identifies the source: its size and modification time.
std::string SourceKey(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) return "";
  return std::to_string(st.st_size) + ":" + std::to_string(st.st_mtim.tv_sec) + "." +
         std::to_string(st.st_mtim.tv_nsec);
}

std::string SerializeCache(const SentenceFrontEnd& fe, const std::string& key) {
  std::string s(kCacheMagic, 8);
  binio::PutU32(&s, kCacheVersion);
  binio::PutU32(&s, static_cast<uint32_t>(key.size()));
  s += key;
  binio::PutU32(&s, static_cast<uint32_t>(fe.mfcc.rows()));
  binio::PutU32(&s, static_cast<uint32_t>(fe.mfcc.cols()));
  binio::PutF32s(&s, fe.mfcc.data(), fe.mfcc.size());  // column by column
  binio::PutU32(&s, static_cast<uint32_t>(fe.video_frames));
  binio::PutU32(&s, static_cast<uint32_t>(fe.crop_width));
  binio::PutU32(&s, static_cast<uint32_t>(fe.crop_height));
  binio::PutU32(&s, static_cast<uint32_t>(fe.untracked));
  s.append(reinterpret_cast<const char*>(fe.crops.data()), fe.crops.size());
  binio::PutU64(&s, binio::Fnv1a64(s.data(), s.size()));
  return s;
}

// False when the cache file is stale, of another version or damaged (then it is recomputed).
bool ParseCache(const std::string& s, const std::string& key, SentenceFrontEnd* fe) {
  if (s.size() < 8 + 8 || s.compare(0, 8, kCacheMagic, 8) != 0) return false;
  const auto* bytes = reinterpret_cast<const unsigned char*>(s.data());
  if (binio::GetU64(bytes + s.size() - 8) != binio::Fnv1a64(s.data(), s.size() - 8)) return false;
  size_t at = 8;
  uint32_t version = 0, key_len = 0, rows = 0, cols = 0, n = 0, w = 0, h = 0, untracked = 0;
  if (!GetU32(s, &at, &version) || version != kCacheVersion || !GetU32(s, &at, &key_len)) {
    return false;
  }
  if (at + key_len > s.size() || s.compare(at, key_len, key) != 0) return false;
  at += key_len;
  if (!GetU32(s, &at, &rows) || !GetU32(s, &at, &cols) || cols != 39 || rows > 1000000) {
    return false;
  }
  const size_t mfcc_bytes = size_t{rows} * cols * sizeof(float);
  if (at + mfcc_bytes > s.size()) return false;
  fe->mfcc.resize(rows, cols);
  binio::GetF32s(bytes + at, fe->mfcc.data(), fe->mfcc.size());
  at += mfcc_bytes;
  if (!GetU32(s, &at, &n) || !GetU32(s, &at, &w) || !GetU32(s, &at, &h) ||
      !GetU32(s, &at, &untracked)) {
    return false;
  }
  const size_t crop_bytes = size_t{n} * w * h * 3;
  if (w > 4096 || h > 4096 || n > 1000000 || at + crop_bytes + 8 != s.size()) return false;
  fe->video_frames = static_cast<int>(n);
  fe->crop_width = static_cast<int>(w);
  fe->crop_height = static_cast<int>(h);
  fe->untracked = static_cast<int>(untracked);
  fe->crops.assign(s.begin() + static_cast<std::ptrdiff_t>(at),
                   s.begin() + static_cast<std::ptrdiff_t>(at + crop_bytes));
  fe->from_cache = true;
  return true;
}

SentenceFrontEnd Compute(const std::string& id, const std::string& path, MouthTracker* tracker) {
  SentenceFrontEnd fe;
  fe.id = id;
  const std::vector<float> audio = media::DecodeAudio(path, 16000);
  int64_t frames = 0;
  const std::vector<float> mfcc = ComputeMfcc(MfccOptions(), audio.data(), audio.size(), &frames);
  if (frames < 1) throw std::runtime_error(path + ": audio too short for one MFCC frame");
  fe.mfcc = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      mfcc.data(), frames, static_cast<Eigen::Index>(mfcc.size() / frames));

  const CropSpec spec;
  fe.crop_width = spec.width;
  fe.crop_height = spec.height;
  const size_t crop_bytes = size_t(spec.width) * spec.height * 3;
  std::vector<bool> found;
  tracker->Reset();
  media::ForEachVideoFrame(path, [&](const media::VideoFrame& f) {
    const MouthObservation obs =
        tracker->Track(ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), f.pts_ns);
    if (obs.found) {
      const std::vector<uint8_t> crop =
          ExtractMouthCrop(f.rgb.data(), f.width, f.height, f.width * 3, obs, spec);
      fe.crops.insert(fe.crops.end(), crop.begin(), crop.end());
    } else {
      fe.crops.resize(fe.crops.size() + crop_bytes, 0);
    }
    found.push_back(obs.found);
    return true;
  });
  fe.video_frames = static_cast<int>(found.size());
  // Lost frames hold the nearest tracked frame's crop (earlier one on a tie).
  int first_found = -1;
  for (int i = 0; i < fe.video_frames; ++i) {
    if (found[i]) {
      first_found = i;
      break;
    }
  }
  if (first_found < 0) throw std::runtime_error(path + ": the mouth was found in no video frame");
  for (int i = 0; i < fe.video_frames; ++i) {
    if (found[i]) continue;
    ++fe.untracked;
    int best = -1;
    for (int d = 1; best < 0; ++d) {
      if (i - d >= 0 && found[i - d]) best = i - d;
      else if (i + d < fe.video_frames && found[i + d]) best = i + d;
    }
    std::memcpy(fe.crops.data() + size_t(i) * crop_bytes, fe.crops.data() + size_t(best) * crop_bytes,
                crop_bytes);
  }
  return fe;
}

}  // namespace

std::vector<SentenceFrontEnd> RunFrontEnds(const Corpus& corpus, const std::vector<std::string>& ids,
                                           const FrontEndOptions& opts) {
  media::EnsureGstInit();
  if (!opts.cache_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(opts.cache_dir, ec);
    if (!IsDirectory(opts.cache_dir)) {
      throw std::runtime_error(opts.cache_dir + ": cannot create the cache folder");
    }
  }
  std::vector<SentenceFrontEnd> out(ids.size());
  std::atomic<size_t> next{0};
  std::atomic<int> done{0};
  std::mutex progress_lock;
  const int threads = std::max(1, std::min<int>(opts.num_threads, static_cast<int>(ids.size())));
  std::atomic<bool> failed{false};
  RunWorkers(threads, [&](int) {
    try {
      std::unique_ptr<MouthTracker> tracker;
      for (size_t i = next++; i < ids.size(); i = next++) {
        const std::string path = corpus.MediaPath(ids[i]);
        const std::string key = SourceKey(path);
        const std::string cache =
            opts.cache_dir.empty() ? "" : opts.cache_dir + "/" + ids[i] + ".fe";
        bool ok = false;
        if (!cache.empty() && FileExists(cache)) {
          ok = ParseCache(ReadFileBytes(cache), key, &out[i]);
          out[i].id = ids[i];
        }
        if (!ok) {
          if (!tracker) tracker = std::make_unique<MouthTracker>();
          out[i] = Compute(ids[i], path, tracker.get());
          if (!cache.empty()) WriteFileAtomic(cache, SerializeCache(out[i], key));
        }
        const int d = ++done;
        if (opts.progress) {
          std::lock_guard<std::mutex> lock(progress_lock);
          opts.progress(d, static_cast<int>(ids.size()));
        }
        if (failed) return;
      }
    } catch (...) {
      failed = true;
      next = ids.size();  // the others stop too
      throw;
    }
  });
  return out;
}

std::vector<JawSample> CollectJawSamples(const Corpus& corpus,
                                         const std::vector<const SentenceFrontEnd*>& fes,
                                         const JawPatchSpec& spec, int num_threads,
                                         std::vector<float>* peaks) {
  media::EnsureGstInit();
  const MfccOptions mfcc;
  const int energy_col = mfcc.StaticDim() - 1;  // E, the last static coefficient
  std::vector<std::vector<JawSample>> per(fes.size());
  std::vector<float> peak(fes.size(), 0.0f);
  std::atomic<size_t> next{0};
  RunWorkers(std::max(1, std::min<int>(num_threads, static_cast<int>(fes.size()))), [&](int) {
    MouthTracker tracker;
    const CropSpec crop;
    for (size_t i = next++; i < fes.size(); i = next++) {
      const SentenceFrontEnd& fe = *fes[i];
      std::vector<JawSample> frames;
      std::vector<float> chin;
      std::vector<int> index;  // video frame of each sample
      int k = 0;
      media::ForEachVideoFrame(corpus.MediaPath(fe.id), [&](const media::VideoFrame& f) {
        const MouthObservation obs =
            tracker.Track(ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), f.pts_ns);
        if (obs.found) {
          JawSample s;
          ExtractJawPatch(f.rgb.data(), f.width, f.height, f.width * 3, obs, crop, spec, &s.rgb,
                          &s.outline_xy);
          s.angle_rad = static_cast<float>(obs.angle_rad);
          frames.push_back(std::move(s));
          chin.push_back(static_cast<float>(obs.chin_drop));
          index.push_back(k);
        }
        ++k;
        return true;
      });
      tracker.Reset();
      if (frames.size() < 2 || fe.mfcc.cols() <= energy_col) continue;
      std::vector<float> e100(static_cast<size_t>(fe.mfcc.rows()));
      for (Eigen::Index t = 0; t < fe.mfcc.rows(); ++t) e100[t] = fe.mfcc(t, energy_col);
      const std::vector<float> e25 = EnergyAtRate(e100, k, 4);
      std::vector<float> energy(frames.size());
      for (size_t j = 0; j < frames.size(); ++j) energy[j] = e25[index[j]];
      std::vector<float> rel, opening;
      RelativeToSentence(energy, chin, &rel, &opening, &peak[i]);
      for (size_t j = 0; j < frames.size(); ++j) {
        frames[j].energy_rel = rel[j];
        frames[j].opening = opening[j];
      }
      per[i] = std::move(frames);
    }
  });
  std::vector<JawSample> out;
  peaks->clear();
  for (size_t i = 0; i < per.size(); ++i) {
    if (per[i].empty()) continue;
    peaks->push_back(peak[i]);
    for (JawSample& s : per[i]) out.push_back(std::move(s));
  }
  return out;
}

Eigen::MatrixXf VisualFeatures(const AppearanceModel& model, const SentenceFrontEnd& fe) {
  if (fe.crop_width != model.Width() || fe.crop_height != model.Height()) {
    throw std::runtime_error(fe.id + ": crops are " + std::to_string(fe.crop_width) + " x " +
                             std::to_string(fe.crop_height) + ", the appearance model's " +
                             std::to_string(model.Width()) + " x " + std::to_string(model.Height()));
  }
  Eigen::MatrixXf video(fe.video_frames, model.FeatureDim());
  const size_t crop_bytes = size_t(fe.crop_width) * fe.crop_height * 3;
  for (int i = 0; i < fe.video_frames; ++i) {
    video.row(i) = model.Project(fe.crops.data() + size_t(i) * crop_bytes).transpose();
  }
  return VideoToAudioRate(video, fe.mfcc.rows());
}

void Label(const Corpus& corpus, const std::string& id, bool from_words, const Dictionary& dict,
           AvUtterance* u) {
  if (from_words) {
    u->phonemes = LabelsFromWords(corpus.Words(id), dict, corpus.WordAlignmentPath(id));
    u->phoneme_starts.clear();
  } else {
    LabelsFromPhones(corpus.Phones(id), u->NumFrames(), corpus.PhoneAlignmentPath(id),
                     &u->phonemes, &u->phoneme_starts);
  }
}

}  // namespace chmm::tools
