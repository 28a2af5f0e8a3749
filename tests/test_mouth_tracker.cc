// chmm::MouthTracker on real faces: GRID sentences (found everywhere, a still crop, deterministic
// crops), frames without a face (found = false, then held, then not), a head moved by a known
// amount (followed), other people's clips (found, and on the mouth of an independent face box).
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/corpus.h"
#include "chmm/mouth_tracker.h"
#include "testutil.h"

namespace chmm {
namespace {

namespace fs = std::filesystem;
using media::VideoFrame;

// The first sentences of GRID's test split.
const char* const kSentences[] = {"bbbf8p", "bgaa6n", "lbbe3a"};

// Decoded once per process.
const std::vector<VideoFrame>& Frames(const std::string& path, size_t limit = 0) {
  static std::map<std::string, std::vector<VideoFrame>> cache;
  auto it = cache.find(path);
  if (it != cache.end()) return it->second;
  std::vector<VideoFrame> frames;
  media::ForEachVideoFrame(path, [&](const VideoFrame& f) {
    frames.push_back(f);
    return limit == 0 || frames.size() < limit;
  });
  return cache[path] = std::move(frames);
}

const std::vector<VideoFrame>& GridFrames(const std::string& grid, const std::string& id) {
  return Frames(Corpus(grid).MediaPath(id));
}

std::string ClipsDirOrEmpty() {
  const char* env = std::getenv("CHMM_CLIPS_DIR");
  const std::string dir = env ? env : CHMM_DEFAULT_CLIPS_DIR;
  std::error_code ec;
  return fs::is_directory(dir, ec) ? dir : "";
}

// Skips when clips-dev is absent, even under CI: unlike GRID, it is a development set that a
// checkout need not have.
#define CHMM_REQUIRE_CLIPS(var)                                                             \
  std::string var = ClipsDirOrEmpty();                                                      \
  if (var.empty()) {                                                                        \
    GTEST_SKIP()                                                                            \
        << "clips-dev not found: set CHMM_CLIPS_DIR or put it at ../shared/data/clips-dev"; \
  }

ImageView View(const VideoFrame& f) {
  return ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3);
}

std::vector<MouthObservation> TrackAll(MouthTracker& t, const std::vector<VideoFrame>& frames) {
  std::vector<MouthObservation> out;
  for (const auto& f : frames) out.push_back(t.Track(View(f), f.pts_ns));
  return out;
}

std::vector<double> CentreMotion(const std::vector<MouthObservation>& obs) {
  std::vector<double> m;
  for (size_t i = 1; i < obs.size(); i++) {
    if (obs[i].found && obs[i - 1].found) {
      m.push_back(
          std::hypot(obs[i].centre.x - obs[i - 1].centre.x, obs[i].centre.y - obs[i - 1].centre.y));
    }
  }
  return m;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

VideoFrame Uniform(int width, int height, uint8_t value, int64_t pts) {
  VideoFrame f;
  f.width = width;
  f.height = height;
  f.pts_ns = pts;
  f.rgb.assign(static_cast<size_t>(width) * height * 3, value);
  return f;
}

// Something like videotestsrc's SMPTE bars: edges and colour, no face.
VideoFrame Bars(int width, int height, int64_t pts) {
  static const uint8_t kColours[7][3] = {{191, 191, 191}, {191, 191, 0}, {0, 191, 191}, {0, 191, 0},
                                         {191, 0, 191},   {191, 0, 0},   {0, 0, 191}};
  VideoFrame f = Uniform(width, height, 0, pts);
  for (int y = 0; y < height; y++) {
    for (int x = 0; x < width; x++) {
      const uint8_t* c = kColours[x * 7 / width];
      const bool low = y > height * 3 / 4;
      for (int k = 0; k < 3; k++) {
        f.rgb[(static_cast<size_t>(y) * width + x) * 3 + k] = low ? c[2 - k] / 2 : c[k];
      }
    }
  }
  return f;
}

// The model is 95 MB: one tracker alive for the whole suite keeps it loaded for the others.
class MouthTrackerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { keep_ = std::make_unique<MouthTracker>(); }
  static void TearDownTestSuite() { keep_.reset(); }
  static std::unique_ptr<MouthTracker> keep_;
};
std::unique_ptr<MouthTracker> MouthTrackerTest::keep_;

// --- Options and model ---------------------------------------------------------------------------

TEST(MouthTrackerOptions, DefaultsAreUsableAndBadValuesNamed) {
  const MouthTrackerOptions d;
  EXPECT_EQ(d.Validate(), "");
  EXPECT_EQ(d.model_path, kDefaultLandmarkModel);
  EXPECT_EQ(d.crop.width, 64);
  EXPECT_EQ(d.crop.height, 40);
  MouthTrackerOptions o;
  o.detect_interval = 0;
  EXPECT_NE(o.Validate().find("detect_interval"), std::string::npos);
  o = d;
  o.hold_frames = -1;
  EXPECT_NE(o.Validate().find("hold_frames"), std::string::npos);
  o = d;
  o.crop.extent = 0;
  EXPECT_NE(o.Validate(), "");
  EXPECT_THROW(MouthTracker{o}, std::invalid_argument);
}

TEST(MouthTrackerModel, MissingFileIsAnErrorNamingIt) {
  MouthTrackerOptions o;
  o.model_path = test::TempDir() + "/no-such-model.dat";
  try {
    MouthTracker t(o);
    FAIL() << "a tracker without a model";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(o.model_path), std::string::npos) << e.what();
  }
}

TEST(MouthTrackerModel, NotAModelIsAnErrorNamingIt) {
  MouthTrackerOptions o;
  o.model_path = test::TempDir() + "/not-a-model.dat";
  FILE* f = std::fopen(o.model_path.c_str(), "w");
  ASSERT_TRUE(f);
  std::fputs("this is not a shape predictor\n", f);
  std::fclose(f);
  try {
    MouthTracker t(o);
    FAIL() << "a tracker from a text file";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(o.model_path), std::string::npos) << e.what();
  }
}

// --- GRID ----------------------------------------------------------------------------------------

TEST_F(MouthTrackerTest, GridMouthFoundOnEveryFrame) {
  CHMM_REQUIRE_GRID(grid);
  for (const char* id : kSentences) {
    SCOPED_TRACE(id);
    const auto& frames = GridFrames(grid, id);
    ASSERT_GE(frames.size(), 74u);
    MouthTracker t;
    const auto obs = TrackAll(t, frames);
    for (size_t i = 0; i < obs.size(); i++) {
      const MouthObservation& o = obs[i];
      ASSERT_TRUE(o.found) << "frame " << i << ": " << o.reason;
      EXPECT_FALSE(o.held);
      EXPECT_EQ(o.reason, "");
      EXPECT_EQ(o.frames_since_found, 0);
      EXPECT_GE(o.frames_since_detection, 0);
      EXPECT_LT(o.frames_since_detection, t.options().detect_interval);
      // GRID s1 at 360x288: the eyes are about 46 px apart, the head upright, the mouth about
      // 40 px wide in the lower middle of the frame.
      EXPECT_NEAR(o.scale, 46.0, 6.0) << "frame " << i;
      EXPECT_LT(std::abs(o.angle_rad), 0.2) << "frame " << i;
      EXPECT_NEAR(o.mouth_width, 0.87 * o.scale, 0.2 * o.scale) << "frame " << i;
      EXPECT_GE(o.opening, 0.0);
      EXPECT_LT(o.opening, 1.0);
      // The centre is on the lips: inside their bounding box.
      double x0 = 1e9, x1 = -1e9, y0 = 1e9, y1 = -1e9;
      for (const PointF& p : o.lips) {
        x0 = std::min(x0, p.x), x1 = std::max(x1, p.x);
        y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
      }
      EXPECT_TRUE(o.centre.x > x0 && o.centre.x < x1 && o.centre.y > y0 - 2 && o.centre.y < y1 + 2)
          << "frame " << i << " centre (" << o.centre.x << ", " << o.centre.y << ")";
      // The crop region holds the lips and lies in the frame.
      EXPECT_LE(o.bbox.x, x0);
      EXPECT_GE(o.bbox.x + o.bbox.width, x1);
      EXPECT_LE(o.bbox.y, y0);
      EXPECT_GE(o.bbox.y + o.bbox.height, y1);
      EXPECT_GE(o.bbox.x, 0);
      EXPECT_LE(o.bbox.x + o.bbox.width, frames[i].width);
    }
    // Detection ran about every detect_interval frames, not on every frame.
    EXPECT_LE(t.detections_run(), static_cast<int64_t>(frames.size()) / 5);
  }
}

TEST_F(MouthTrackerTest, GridCropCentreIsStill) {
  CHMM_REQUIRE_GRID(grid);
  std::vector<double> all;
  for (const char* id : kSentences) {
    MouthTracker t;
    const auto motion = CentreMotion(TrackAll(t, GridFrames(grid, id)));
    EXPECT_LT(Median(motion), 1.0) << id;
    all.insert(all.end(), motion.begin(), motion.end());
  }
  const double median = Median(all);
  std::sort(all.begin(), all.end());
  const double p90 = all[all.size() * 9 / 10];
  RecordProperty("median_motion_px", std::to_string(median));
  RecordProperty("p90_motion_px", std::to_string(p90));
  EXPECT_LT(median, 1.0);
  EXPECT_LT(p90, 2.0);
}

// The same frames shifted by a known ramp: the centre moves by the shift, with a little lag, and
// comes to rest on it.
TEST_F(MouthTrackerTest, RealHeadMotionIsFollowed) {
  CHMM_REQUIRE_GRID(grid);
  const auto& frames = GridFrames(grid, kSentences[0]);
  MouthTracker still, moved;
  const auto base = TrackAll(still, frames);
  constexpr double kSpeed = 2.0;  // px a frame: 50 px/s, about one face width a second
  constexpr int kStart = 10, kStop = 40;
  for (size_t i = 0; i < frames.size(); i++) {
    const double shift = kSpeed * std::clamp(static_cast<int>(i) - kStart, 0, kStop - kStart);
    const VideoFrame& f = frames[i];
    VideoFrame g = f;
    const cv::Mat src(f.height, f.width, CV_8UC3, const_cast<uint8_t*>(f.rgb.data()));
    cv::Mat dst(g.height, g.width, CV_8UC3, g.rgb.data());
    const cv::Matx23d m(1, 0, shift, 0, 1, 0.5 * shift);
    cv::warpAffine(src, dst, m, dst.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    const MouthObservation o = moved.Track(View(g), g.pts_ns);
    ASSERT_TRUE(o.found) << "frame " << i << ": " << o.reason;
    const double dx = o.centre.x - base[i].centre.x;
    const double dy = o.centre.y - base[i].centre.y;
    SCOPED_TRACE("frame " + std::to_string(i) + " shift " + std::to_string(shift));
    if (static_cast<int>(i) > kStart + 5 && static_cast<int>(i) <= kStop) {
      // Moving: behind by a few pixels at most.
      EXPECT_NEAR(dx, shift, 2.0);
      EXPECT_NEAR(dy, 0.5 * shift, 1.5);
    }
    if (static_cast<int>(i) > kStop + 10) {
      // At rest again: on it.
      EXPECT_NEAR(dx, shift, 1.0);
      EXPECT_NEAR(dy, 0.5 * shift, 1.0);
    }
  }
}

TEST_F(MouthTrackerTest, CropsHaveAFixedSizeAndAreDeterministic) {
  CHMM_REQUIRE_GRID(grid);
  const auto& frames = GridFrames(grid, kSentences[1]);
  MouthTracker a, b;
  const CropSpec spec;
  for (size_t i = 0; i < frames.size(); i++) {
    const VideoFrame& f = frames[i];
    const MouthObservation oa = a.Track(View(f), f.pts_ns);
    const MouthObservation ob = b.Track(View(f), f.pts_ns);
    ASSERT_TRUE(oa.found);
    const auto ca = ExtractMouthCrop(f.rgb.data(), f.width, f.height, f.width * 3, oa);
    const auto cb = ExtractMouthCrop(f.rgb.data(), f.width, f.height, f.width * 3, ob);
    ASSERT_EQ(ca.size(), static_cast<size_t>(spec.width * spec.height * 3));
    ASSERT_EQ(ca, cb) << "frame " << i;
    EXPECT_EQ(oa.centre.x, ob.centre.x);
    EXPECT_EQ(oa.bbox.x, ob.bbox.x);
    // The lips land inside the crop: frame -> crop is the inverse of the warp.
    const double k = spec.PixelsPerUnit() / oa.scale;
    for (const PointF& p : oa.lips) {
      const double dx = p.x - oa.centre.x, dy = p.y - oa.centre.y;
      const double c = std::cos(oa.angle_rad), s = std::sin(oa.angle_rad);
      const double u = (c * dx + s * dy) * k + (spec.width - 1) / 2.0;
      const double v = (-s * dx + c * dy) * k + (spec.height - 1) / 2.0;
      EXPECT_TRUE(u > 2 && u < spec.width - 3 && v > 2 && v < spec.height - 3)
          << "frame " << i << ": lip point at (" << u << ", " << v << ") in the crop";
    }
    // GRID's mouth is at its native resolution: about one frame pixel per crop pixel.
    EXPECT_NEAR(oa.scale / spec.PixelsPerUnit(), 1.0, 0.15);
  }
  // Another size on request, and none without a pose.
  CropSpec small;
  small.width = 32;
  small.height = 20;
  MouthTracker c;
  const MouthObservation o = c.Track(View(frames[0]), frames[0].pts_ns);
  EXPECT_EQ(ExtractMouthCrop(frames[0].rgb.data(), frames[0].width, frames[0].height,
                             frames[0].width * 3, o, small)
                .size(),
            32u * 20u * 3u);
  EXPECT_TRUE(ExtractMouthCrop(frames[0].rgb.data(), frames[0].width, frames[0].height,
                               frames[0].width * 3, MouthObservation())
                  .empty());
}

// The warp itself, on a picture that encodes its own coordinates: crop pixel (u, v) must sample
// the frame at centre + R(angle) * k * (u - (W-1)/2, v - (H-1)/2).
TEST(MouthCrop, WarpRemovesRotationAndScale) {
  const int w = 256, h = 256, stride = w * 3 + 5;  // a padded stride, on purpose
  std::vector<uint8_t> img(static_cast<size_t>(stride) * h, 0);
  for (int y = 0; y < h; y++) {
    for (int x = 0; x < w; x++) {
      img[static_cast<size_t>(y) * stride + x * 3 + 0] = static_cast<uint8_t>(x);
      img[static_cast<size_t>(y) * stride + x * 3 + 1] = static_cast<uint8_t>(y);
      img[static_cast<size_t>(y) * stride + x * 3 + 2] = 77;
    }
  }
  MouthObservation o;
  o.found = true;
  o.centre = {128.25, 120.5};
  o.angle_rad = 0.3;
  o.scale = 60.0;
  const CropSpec spec;
  const auto crop = ExtractMouthCrop(img.data(), w, h, stride, o, spec);
  ASSERT_EQ(crop.size(), static_cast<size_t>(spec.width * spec.height * 3));
  const double k = o.scale / spec.PixelsPerUnit();
  for (int v = 0; v < spec.height; v += 3) {
    for (int u = 0; u < spec.width; u += 3) {
      const double du = (u - (spec.width - 1) / 2.0) * k, dv = (v - (spec.height - 1) / 2.0) * k;
      const double x = o.centre.x + std::cos(o.angle_rad) * du - std::sin(o.angle_rad) * dv;
      const double y = o.centre.y + std::sin(o.angle_rad) * du + std::cos(o.angle_rad) * dv;
      const uint8_t* p = &crop[(static_cast<size_t>(v) * spec.width + u) * 3];
      ASSERT_NEAR(p[0], x, 1.0) << "crop (" << u << ", " << v << ")";
      ASSERT_NEAR(p[1], y, 1.0) << "crop (" << u << ", " << v << ")";
      ASSERT_EQ(p[2], 77);
    }
  }
}

// --- No face
// ---------------------------------------------------------------------------------------

TEST_F(MouthTrackerTest, NoFaceIsNotFoundThenHeldThenLost) {
  CHMM_REQUIRE_GRID(grid);
  const auto& frames = GridFrames(grid, kSentences[0]);
  MouthTrackerOptions opts;
  opts.hold_frames = 5;
  MouthTracker t(opts);
  const int64_t step = 40000000;
  int64_t pts = 0;
  MouthObservation good;
  for (int i = 0; i < 20; i++, pts += step) good = t.Track(View(frames[i]), pts);
  ASSERT_TRUE(good.found);

  // A cut to grey: held for hold_frames frames with the last pose, then lost.
  const VideoFrame grey = Uniform(frames[0].width, frames[0].height, 128, 0);
  for (int i = 1; i <= 8; i++, pts += step) {
    const MouthObservation o = t.Track(View(grey), pts);
    SCOPED_TRACE("grey frame " + std::to_string(i));
    EXPECT_FALSE(o.found);
    EXPECT_EQ(o.held, i <= opts.hold_frames);
    EXPECT_EQ(o.reason, "no face detected");
    EXPECT_EQ(o.frames_since_found, i);
    if (o.held) {
      EXPECT_EQ(o.centre.x, good.centre.x);
      EXPECT_EQ(o.centre.y, good.centre.y);
      EXPECT_EQ(o.scale, good.scale);
      EXPECT_EQ(o.bbox.x, good.bbox.x);
    } else {
      EXPECT_FALSE(o.HasPose());
      EXPECT_TRUE(
          ExtractMouthCrop(grey.rgb.data(), grey.width, grey.height, grey.width * 3, o).empty());
    }
  }
  // Colour bars are no face either.
  const VideoFrame bars = Bars(frames[0].width, frames[0].height, 0);
  for (int i = 0; i < 3; i++, pts += step) {
    const MouthObservation o = t.Track(View(bars), pts);
    EXPECT_FALSE(o.found);
    EXPECT_FALSE(o.held);
    EXPECT_FALSE(o.reason.empty());
  }
  // The face again: found at once.
  const MouthObservation back = t.Track(View(frames[20]), pts);
  EXPECT_TRUE(back.found) << back.reason;
  EXPECT_EQ(back.frames_since_detection, 0);
}

TEST_F(MouthTrackerTest, NoFaceFromTheStart) {
  MouthTracker t;
  for (int i = 0; i < 3; i++) {
    const MouthObservation o = t.Track(View(Uniform(320, 240, 90, i * 40000000)), i * 40000000);
    EXPECT_FALSE(o.found);
    EXPECT_FALSE(o.held);
    EXPECT_EQ(o.reason, "no face detected");
    EXPECT_EQ(o.frames_since_found, -1);
    EXPECT_EQ(o.frames_since_detection, -1);
  }
  // Tiny and odd-sized frames are no trouble.
  EXPECT_FALSE(t.Track(View(Uniform(1, 1, 0, -1))).found);
  EXPECT_FALSE(t.Track(View(Uniform(7, 3, 0, -1))).found);
  EXPECT_THROW(t.Track(ImageView::Rgb(nullptr, 10, 10, 30)), std::invalid_argument);
}

// --- Layouts
// ---------------------------------------------------------------------------------------

TEST_F(MouthTrackerTest, EveryPixelLayoutSeesTheSamePicture) {
  CHMM_REQUIRE_GRID(grid);
  const auto& frames = GridFrames(grid, kSentences[2]);
  // BGRx with a padded stride, the same pixels.
  MouthTracker rgb, bgrx;
  for (size_t i = 0; i < 30; i++) {
    const VideoFrame& f = frames[i];
    const int stride = f.width * 4 + 12;
    std::vector<uint8_t> packed(static_cast<size_t>(stride) * f.height, 0xAB);
    for (int y = 0; y < f.height; y++) {
      for (int x = 0; x < f.width; x++) {
        const uint8_t* s = &f.rgb[(static_cast<size_t>(y) * f.width + x) * 3];
        uint8_t* d = &packed[static_cast<size_t>(y) * stride + x * 4];
        d[0] = s[2], d[1] = s[1], d[2] = s[0];
      }
    }
    const MouthObservation a = rgb.Track(View(f), f.pts_ns);
    const MouthObservation b = bgrx.Track(
        ImageView::Packed(packed.data(), f.width, f.height, stride, 4, 2, 1, 0), f.pts_ns);
    ASSERT_TRUE(a.found);
    EXPECT_EQ(a.centre.x, b.centre.x) << "frame " << i;
    EXPECT_EQ(a.centre.y, b.centre.y) << "frame " << i;
    EXPECT_EQ(a.opening, b.opening) << "frame " << i;
  }
}

// --- Other people (clips-dev)
// ---------------------------------------------------------------------

TEST_F(MouthTrackerTest, ClipsMouthFoundInTheLowerMiddleOfTheFace) {
  CHMM_REQUIRE_CLIPS(clips);
  // An independent face box: OpenCV's Viola-Jones cascade (opencv-data), not dlib's detector.
  cv::CascadeClassifier cascade;
  const std::string cascade_path =
      "/usr/share/opencv4/haarcascades/haarcascade_frontalface_default.xml";
  if (!cascade.load(cascade_path)) GTEST_SKIP() << cascade_path << " missing: install opencv-data";

  for (const char* name : {"vox_Input_00010.mp4", "vox_Pose_Source_00473.mp4",
                           "vox_Audio_Source_00086.mp4", "weekly_address_34s.mp4"}) {
    SCOPED_TRACE(name);
    const auto& frames = Frames(clips + "/" + name, 125);  // 5 s
    ASSERT_GE(frames.size(), 100u);
    MouthTracker t;
    int found = 0, checked = 0, inside = 0;
    for (size_t i = 0; i < frames.size(); i++) {
      const VideoFrame& f = frames[i];
      const MouthObservation o = t.Track(View(f), f.pts_ns);
      if (!o.found) continue;
      found++;
      // The tracker's own face box, on every frame.
      const RectI& fb = o.face_box;
      EXPECT_GT(o.centre.x, fb.x + 0.25 * fb.width) << "frame " << i;
      EXPECT_LT(o.centre.x, fb.x + 0.75 * fb.width) << "frame " << i;
      EXPECT_GT(o.centre.y, fb.y + 0.5 * fb.height) << "frame " << i;
      EXPECT_LT(o.centre.y, fb.y + 1.1 * fb.height) << "frame " << i;
      if (i % 10 != 0) continue;
      const cv::Mat rgb(f.height, f.width, CV_8UC3, const_cast<uint8_t*>(f.rgb.data()));
      cv::Mat grey;
      cv::cvtColor(rgb, grey, cv::COLOR_RGB2GRAY);
      std::vector<cv::Rect> faces;
      cascade.detectMultiScale(grey, faces, 1.1, 5, 0, cv::Size(60, 60));
      if (faces.empty()) continue;
      const cv::Rect face = *std::max_element(
          faces.begin(), faces.end(),
          [](const cv::Rect& a, const cv::Rect& b) { return a.area() < b.area(); });
      checked++;
      // Viola-Jones boxes run from the brows to about the mouth, so the mouth sits at 0.8-0.9 of
      // their height; on a turned head the box can shrink onto the eyes and nose.
      if (o.centre.x > face.x + 0.25 * face.width && o.centre.x < face.x + 0.75 * face.width &&
          o.centre.y > face.y + 0.55 * face.height && o.centre.y < face.y + 1.15 * face.height) {
        inside++;
      }
    }
    EXPECT_GE(found, static_cast<int>(0.9 * frames.size()));
    ASSERT_GT(checked, 3) << "the cascade found too few faces to check against";
    EXPECT_GE(inside, 0.8 * checked) << "of " << checked << " frames checked";
  }
}

}  // namespace
}  // namespace chmm
