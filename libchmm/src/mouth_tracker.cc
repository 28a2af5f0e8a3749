#include "chmm/mouth_tracker.h"

#include <dlib/image_processing.h>
#include <dlib/image_processing/frontal_face_detector.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace chmm {

const char kDefaultLandmarkModel[] = "/usr/share/dlib/shape_predictor_68_face_landmarks.dat";

namespace {

// A grey cv::Mat seen by dlib as an image, without a copy (dlib's cv_image goes through IplImage).
struct DlibGrey {
  const cv::Mat* mat;
};

}  // namespace
}  // namespace chmm

namespace dlib {
template <>
struct image_traits<chmm::DlibGrey> {
  typedef unsigned char pixel_type;
};
}  // namespace dlib

namespace chmm {
namespace {

long num_rows(const DlibGrey& img) { return img.mat->rows; }
long num_columns(const DlibGrey& img) { return img.mat->cols; }
const void* image_data(const DlibGrey& img) { return img.mat->data; }
[[maybe_unused]] void* image_data(DlibGrey& img) { return img.mat->data; }
long width_step(const DlibGrey& img) { return static_cast<long>(img.mat->step[0]); }

constexpr double kPi = 3.14159265358979323846;

// The shape predictor file is 95 MB and takes most of a second to read: one copy per path for the
// whole process, shared read-only (shape_predictor::operator() is const), freed with its last user.
std::shared_ptr<const dlib::shape_predictor> LoadShapePredictor(const std::string& path) {
  static std::mutex mutex;
  static std::map<std::string, std::weak_ptr<const dlib::shape_predictor>> cache;

  std::lock_guard<std::mutex> lock(mutex);
  if (auto sp = cache[path].lock()) return sp;
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    throw std::runtime_error(path +
                             ": cannot open the landmark model (dlib's 68-point shape predictor; "
                             "Debian's libdlib-data installs it at " +
                             std::string(kDefaultLandmarkModel) + ")");
  }
  auto sp = std::make_shared<dlib::shape_predictor>();
  try {
    dlib::deserialize(*sp, in);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not a dlib shape predictor (" + e.what() + ")");
  }
  if (sp->num_parts() != 68) {
    throw std::runtime_error(path + ": the landmark model has " + std::to_string(sp->num_parts()) +
                             " points, 68 are needed");
  }
  cache[path] = sp;
  return sp;
}

// The detector's model is compiled into dlib, compressed: decode it once and copy it per tracker
// (the detector keeps per-image scratch state, so trackers cannot share one).
const dlib::frontal_face_detector& DetectorPrototype() {
  static const dlib::frontal_face_detector prototype = dlib::get_frontal_face_detector();
  return prototype;
}

struct Vec2 {
  double x = 0.0, y = 0.0;
};
Vec2 operator+(Vec2 a, Vec2 b) { return {a.x + b.x, a.y + b.y}; }
Vec2 operator-(Vec2 a, Vec2 b) { return {a.x - b.x, a.y - b.y}; }
Vec2 operator*(Vec2 a, double k) { return {a.x * k, a.y * k}; }
double Norm(Vec2 a) { return std::hypot(a.x, a.y); }
Vec2 Rotate(Vec2 a, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c * a.x - s * a.y, s * a.x + c * a.y};
}
double WrapAngle(double a) { return std::remainder(a, 2 * kPi); }

// The smoothing factor of a first-order low-pass at `cutoff` Hz for a step of dt seconds.
double Alpha(double cutoff, double dt) {
  const double tau = 1.0 / (2 * kPi * cutoff);
  return 1.0 / (1.0 + tau / dt);
}

// One-euro filter on a vector: a low-pass whose cut-off rises with the (filtered) speed, so that
// jitter at rest is removed and motion passes with little lag. Speed is measured in `unit`s a
// second (face units for positions), so the tuning does not depend on the image size.
template <int N>
class OneEuro {
 public:
  void Reset() { init_ = false; }
  std::array<double, N> Filter(const std::array<double, N>& x, double dt, double unit,
                               double min_cutoff, double beta) {
    if (!init_) {
      x_ = x;
      dx_.fill(0.0);
      init_ = true;
      return x_;
    }
    const double ad = Alpha(kDerivativeCutoff, dt);
    double speed = 0.0;
    for (int i = 0; i < N; i++) {
      dx_[i] += ad * ((x[i] - x_[i]) / dt - dx_[i]);
      speed += dx_[i] * dx_[i];
    }
    const double cutoff = min_cutoff + beta * std::sqrt(speed) / unit;
    const double a = Alpha(cutoff, dt);
    for (int i = 0; i < N; i++) x_[i] += a * (x[i] - x_[i]);
    return x_;
  }

 private:
  static constexpr double kDerivativeCutoff = 1.0;  // Hz, Casiez et al.'s recommended value
  bool init_ = false;
  std::array<double, N> x_{};
  std::array<double, N> dx_{};
};

// The rigid frame of a face from its landmarks, and the mouth's place in it.
struct FaceGeometry {
  Vec2 anchor;         // centroid of the rigid points (eye corners, nose)
  double angle = 0.0;  // eye line
  double scale = 0.0;  // inter-ocular distance, px
  Vec2 mouth_offset;   // lip centroid in the face frame, face units
  double mouth_width = 0.0;
  double opening = 0.0;
  double nose_y = 0.0;  // nose tip below the anchor, face units
  std::array<PointF, 20> lips{};
  std::array<PointF, 17> jaw{};
  std::array<PointF, 5> nostrils{};
  double chin_drop = 0.0;  // chin (8) below the anchor, face units
};

Vec2 Part(const dlib::full_object_detection& s, int i) {
  const dlib::point p = s.part(static_cast<unsigned long>(i));
  return {static_cast<double>(p.x()), static_cast<double>(p.y())};
}

FaceGeometry Measure(const dlib::full_object_detection& s) {
  FaceGeometry g;
  const Vec2 eye_l = (Part(s, 36) + Part(s, 39)) * 0.5;
  const Vec2 eye_r = (Part(s, 42) + Part(s, 45)) * 0.5;
  const Vec2 eyes = eye_r - eye_l;
  g.angle = std::atan2(eyes.y, eyes.x);
  g.scale = Norm(eyes);

  static const int kRigid[] = {27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 39, 42, 45};
  for (int i : kRigid) g.anchor = g.anchor + Part(s, i);
  g.anchor = g.anchor * (1.0 / (sizeof(kRigid) / sizeof(kRigid[0])));

  Vec2 lip_sum;
  for (int i = 0; i < 20; i++) {
    const Vec2 p = Part(s, 48 + i);
    g.lips[i] = {p.x, p.y};
    lip_sum = lip_sum + p;
  }
  const double inv = g.scale > 0 ? 1.0 / g.scale : 0.0;
  g.mouth_offset = Rotate(lip_sum * (1.0 / 20) - g.anchor, -g.angle) * inv;
  g.nose_y = Rotate(Part(s, 30) - g.anchor, -g.angle).y * inv;
  for (int i = 0; i < 17; i++) {
    const Vec2 p = Part(s, i);
    g.jaw[i] = {p.x, p.y};
  }
  for (int i = 0; i < 5; i++) {
    const Vec2 p = Part(s, 31 + i);
    g.nostrils[i] = {p.x, p.y};
  }
  g.chin_drop = Rotate(Part(s, 8) - g.anchor, -g.angle).y * inv;

  g.mouth_width = Norm(Part(s, 54) - Part(s, 48));
  const double gap = (Norm(Part(s, 67) - Part(s, 61)) + Norm(Part(s, 66) - Part(s, 62)) +
                      Norm(Part(s, 65) - Part(s, 63))) /
                     3.0;
  g.opening = g.mouth_width > 0 ? gap / g.mouth_width : 0.0;
  return g;
}

// Why a landmark fit is not a frontal face, or "" when it looks like one. The bounds are loose:
// they catch a predictor run on background or a collapsed fit, not unusual faces.
std::string Implausible(const FaceGeometry& g, const dlib::rectangle& box) {
  const double box_w = static_cast<double>(box.width());
  if (g.scale < 8.0) return "eyes closer than 8 px";
  const double rel = g.scale / box_w;
  if (rel < 0.2 || rel > 0.65) return "eye distance does not fit the face box";
  if (std::abs(g.angle) > kPi / 4) return "eye line tilted more than 45 degrees";
  if (g.mouth_offset.y < 0.5 || g.mouth_offset.y > 2.0 || std::abs(g.mouth_offset.x) > 0.6) {
    return "mouth not below the eyes";
  }
  const double mw = g.mouth_width / g.scale;
  if (mw < 0.4 || mw > 1.8) return "mouth width out of proportion";
  if (g.nose_y < 0.0 || g.nose_y > g.mouth_offset.y) return "nose not between eyes and mouth";
  return "";
}

// Rectangles in dlib's convention (inclusive pixel indices); Centre(RectAround(c, s)) ~ c.
dlib::rectangle RectAround(Vec2 centre, double side) {
  const long n = std::max(1L, std::lround(side));
  const long x0 = std::lround(centre.x - (n - 1) / 2.0);
  const long y0 = std::lround(centre.y - (n - 1) / 2.0);
  return dlib::rectangle(x0, y0, x0 + n - 1, y0 + n - 1);
}

Vec2 Centre(const dlib::rectangle& r) {
  return {(r.left() + r.right()) / 2.0, (r.top() + r.bottom()) / 2.0};
}

double Iou(const dlib::rectangle& a, const dlib::rectangle& b) {
  const double inter = static_cast<double>(a.intersect(b).area());
  const double uni = static_cast<double>(a.area() + b.area()) - inter;
  return uni > 0 ? inter / uni : 0.0;
}

// Same integer weights as OpenCV's RGB2GRAY (BT.601 luma, 14-bit fixed point), so that every
// packed layout of one picture gives the same grey picture.
void ToGrey(const ImageView& v, cv::Mat* out) {
  out->create(v.height, v.width, CV_8UC1);
  for (int y = 0; y < v.height; y++) {
    const uint8_t* row = v.data + static_cast<size_t>(y) * v.stride;
    uint8_t* dst = out->ptr<uint8_t>(y);
    for (int x = 0; x < v.width; x++) {
      const uint8_t* p = row + static_cast<size_t>(x) * v.pixel_stride;
      dst[x] = static_cast<uint8_t>((p[v.r] * 4899 + p[v.g] * 9617 + p[v.b] * 1868 + 8192) >> 14);
    }
  }
}

}  // namespace

std::string MouthTrackerOptions::Validate() const {
  if (model_path.empty()) return "model_path is empty";
  if (detect_interval < 1) return "detect_interval must be at least 1";
  if (hold_frames < 0) return "hold_frames must not be negative";
  if (detect_max_side < 80) return "detect_max_side must be at least 80 (the detector's window)";
  if (!(detect_face_size >= 80.0)) return "detect_face_size must be at least 80";
  if (!(scene_change_correlation >= -1.0 && scene_change_correlation <= 1.0)) {
    return "scene_change_correlation must be in [-1, 1]";
  }
  if (!(pose_min_cutoff > 0.0) || !(pose_beta >= 0.0) || !(mouth_offset_cutoff > 0.0)) {
    return "smoothing cut-offs must be positive and pose_beta not negative";
  }
  if (!(frame_rate > 0.0)) return "frame_rate must be positive";
  if (crop.width < 1 || crop.height < 1 || !(crop.extent > 0.0))
    return "crop size must be positive";
  return "";
}

ImageView ImageView::Grey(const uint8_t* data, int width, int height, int stride) {
  ImageView v;
  v.data = data;
  v.width = width;
  v.height = height;
  v.stride = stride;
  return v;
}

ImageView ImageView::Rgb(const uint8_t* data, int width, int height, int stride) {
  return Packed(data, width, height, stride, 3, 0, 1, 2);
}

ImageView ImageView::Packed(const uint8_t* data, int width, int height, int stride,
                            int pixel_stride, int r, int g, int b) {
  ImageView v = Grey(data, width, height, stride);
  v.pixel_stride = pixel_stride;
  v.r = r;
  v.g = g;
  v.b = b;
  v.grey = false;
  return v;
}

struct MouthTracker::Impl {
  MouthTrackerOptions opts;
  std::shared_ptr<const dlib::shape_predictor> predictor;
  dlib::frontal_face_detector detector = DetectorPrototype();
  int64_t detections = 0;

  // Scratch images, kept to avoid an allocation a frame.
  cv::Mat grey_buffer, scaled, padded;

  // The track: the last frame's landmarks, and the face box relative to the face frame, measured
  // at the last detection (box centre offset in face units, side in face units).
  bool tracking = false;
  dlib::full_object_detection shape;
  Vec2 box_offset;
  double box_side = 0.0;
  int since_detection = -1;
  // A scheduled detection that failed: tracking goes on from the landmarks, for detect_interval
  // frames at most, trying the detector on each of them.
  int unconfirmed = 0;
  cv::Mat thumbnail;  // the next frame's face box as seen in this frame

  // The last good observation, for holding, and how long ago it was.
  MouthObservation last;
  int since_found = -1;

  // Smoothing.
  OneEuro<2> anchor_filter;
  OneEuro<1> angle_filter;
  OneEuro<1> scale_filter;
  Vec2 mouth_offset;  // low-passed
  double smoothed_angle = 0.0;
  bool smoothing = false;
  int64_t last_pts = -1;

  explicit Impl(const MouthTrackerOptions& o)
      : opts(Checked(o)), predictor(LoadShapePredictor(opts.model_path)) {}

  // Before any member is made: bad options are an error without loading anything.
  static const MouthTrackerOptions& Checked(const MouthTrackerOptions& o) {
    const std::string bad = o.Validate();
    if (!bad.empty()) throw std::invalid_argument("MouthTrackerOptions: " + bad);
    return o;
  }

  void Reset() {
    tracking = false;
    since_detection = -1;
    unconfirmed = 0;
    last = MouthObservation();
    since_found = -1;
    smoothing = false;
    last_pts = -1;
  }

  // The face box for the next frame, from this frame's landmarks.
  dlib::rectangle PropagatedBox(const FaceGeometry& g) const {
    return RectAround(g.anchor + Rotate(box_offset, g.angle) * g.scale, box_side * g.scale);
  }

  // A small picture of the face box, to tell a scene change from the next frame's.
  static cv::Mat Thumbnail(const cv::Mat& grey, const dlib::rectangle& box) {
    const cv::Rect r = cv::Rect(static_cast<int>(box.left()), static_cast<int>(box.top()),
                                static_cast<int>(box.width()), static_cast<int>(box.height())) &
                       cv::Rect(0, 0, grey.cols, grey.rows);
    cv::Mat t;
    if (r.area() == 0) return t;
    cv::resize(grey(r), t, cv::Size(16, 16), 0, 0, cv::INTER_AREA);
    t.convertTo(t, CV_32F);
    return t;
  }

  static double Correlation(const cv::Mat& a, const cv::Mat& b) {
    if (a.empty() || b.empty() || a.size() != b.size()) return -1.0;
    cv::Scalar ma, sa, mb, sb;
    cv::meanStdDev(a, ma, sa);
    cv::meanStdDev(b, mb, sb);
    // A flat patch has no shape to compare: the same only if the other is flat and as bright.
    if (sa[0] < 1.0 || sb[0] < 1.0) {
      return sa[0] < 1.0 && sb[0] < 1.0 && std::abs(ma[0] - mb[0]) < 8.0 ? 1.0 : 0.0;
    }
    const double n = static_cast<double>(a.total());
    return (a - ma[0]).dot(b - mb[0]) / (n * sa[0] * sb[0]);
  }

  // Runs the detector on `img`, whose pixel (x, y) is frame point origin + (x, y) * to_frame.
  std::vector<dlib::rectangle> DetectIn(const cv::Mat& img, double to_frame, Vec2 origin) {
    detections++;
    std::vector<dlib::rect_detection> found;
    DlibGrey view{&img};
    detector(view, found, opts.detect_threshold);
    std::vector<dlib::rectangle> out;
    for (const auto& d : found) {
      const dlib::rectangle& r = d.rect;
      const long x0 = std::lround(origin.x + r.left() * to_frame);
      const long y0 = std::lround(origin.y + r.top() * to_frame);
      const long side = std::lround(static_cast<double>(r.width()) * to_frame);
      out.emplace_back(x0, y0, x0 + side - 1, y0 + side - 1);
    }
    return out;
  }

  // The whole frame, downscaled to detect_max_side; when nothing is found in a small frame, again
  // with a replicated border, for tight face crops whose face box does not fit inside the frame.
  std::vector<dlib::rectangle> DetectFull(const cv::Mat& grey) {
    const double factor =
        std::min(1.0, opts.detect_max_side / static_cast<double>(std::max(grey.cols, grey.rows)));
    const cv::Mat* img = &grey;
    if (factor < 1.0) {
      cv::resize(grey, scaled, cv::Size(), factor, factor, cv::INTER_AREA);
      img = &scaled;
    }
    std::vector<dlib::rectangle> found = DetectIn(*img, 1.0 / factor, {});
    const int side = std::max(img->cols, img->rows);
    if (found.empty() && side <= 400) {
      const int pad = side / 4;
      cv::copyMakeBorder(*img, padded, pad, pad, pad, pad, cv::BORDER_REPLICATE);
      found = DetectIn(padded, 1.0 / factor, Vec2{-pad / factor, -pad / factor});
    }
    return found;
  }

  // The region around `box` (twice its side), scaled so that the face is detect_face_size wide
  // (small faces are enlarged up to twice: the region is small), the parts outside the frame
  // filled by replication.
  std::vector<dlib::rectangle> DetectNear(const cv::Mat& grey, const dlib::rectangle& box) {
    const double box_side = static_cast<double>(box.width());
    if (box_side < 8) return {};
    const Vec2 c = Centre(box);
    const int s = static_cast<int>(std::ceil(2.0 * box_side));
    const cv::Rect want(static_cast<int>(std::floor(c.x - s / 2.0)),
                        static_cast<int>(std::floor(c.y - s / 2.0)), s, s);
    const cv::Rect inside = want & cv::Rect(0, 0, grey.cols, grey.rows);
    if (inside.area() < want.area() / 4) return {};
    const double factor = std::min(2.0, opts.detect_face_size / box_side);
    cv::resize(grey(inside), scaled, cv::Size(), factor, factor,
               factor < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
    const int left = static_cast<int>(std::lround((inside.x - want.x) * factor));
    const int top = static_cast<int>(std::lround((inside.y - want.y) * factor));
    const int right = static_cast<int>(std::lround((want.br().x - inside.br().x) * factor));
    const int bottom = static_cast<int>(std::lround((want.br().y - inside.br().y) * factor));
    const cv::Mat* img = &scaled;
    if (left || top || right || bottom) {
      cv::copyMakeBorder(scaled, padded, top, bottom, left, right, cv::BORDER_REPLICATE);
      img = &padded;
    }
    const Vec2 origin{inside.x - left / factor, inside.y - top / factor};
    return DetectIn(*img, 1.0 / factor, origin);
  }

  // The detection nearest the expected box, else the largest.
  static bool Pick(const std::vector<dlib::rectangle>& dets, const dlib::rectangle* near,
                   dlib::rectangle* out) {
    double best = -1.0;
    for (const auto& d : dets) {
      const double score = near ? Iou(d, *near) : static_cast<double>(d.area());
      if (score > best) {
        best = score;
        *out = d;
      }
    }
    return best >= (near ? 0.2 : 0.0);
  }

  MouthObservation NotFound(const std::string& reason) {
    tracking = false;
    unconfirmed = 0;
    if (since_found >= 0) since_found++;
    if (since_detection >= 0) since_detection++;
    MouthObservation o;
    if (since_found >= 0 && since_found <= opts.hold_frames) {
      o = last;
      o.found = false;
      o.held = true;
    } else {
      smoothing = false;
    }
    o.reason = reason;
    o.frames_since_found = since_found;
    o.frames_since_detection = since_detection;
    return o;
  }

  static dlib::rectangle ToDlib(const RectI& r) {
    return dlib::rectangle(r.x, r.y, r.x + r.width - 1, r.y + r.height - 1);
  }

  MouthObservation Track(const ImageView& v, int64_t pts_ns) {
    if (!v.data || v.width < 1 || v.height < 1 || v.pixel_stride < 1 ||
        v.stride < v.width * v.pixel_stride) {
      throw std::invalid_argument("MouthTracker::Track: not an image (size " +
                                  std::to_string(v.width) + "x" + std::to_string(v.height) +
                                  ", stride " + std::to_string(v.stride) + ")");
    }
    cv::Mat grey;
    if (v.grey && v.pixel_stride == 1) {
      grey = cv::Mat(v.height, v.width, CV_8UC1, const_cast<uint8_t*>(v.data),
                     static_cast<size_t>(v.stride));
    } else {
      ToGrey(v, &grey_buffer);
      grey = grey_buffer;
    }

    // Time step for the smoothing; a jump restarts it.
    double dt = 1.0 / opts.frame_rate;
    if (pts_ns >= 0 && last_pts >= 0) {
      const double d = static_cast<double>(pts_ns - last_pts) * 1e-9;
      if (d > 0.0 && d <= 1.0) {
        dt = d;
      } else {
        smoothing = false;
      }
    }
    if (pts_ns >= 0) last_pts = pts_ns;

    // Where the face should be, and whether the detector must look.
    FaceGeometry prev;
    dlib::rectangle box;
    bool have_box = false;
    bool detect = true;
    if (tracking) {
      prev = Measure(shape);
      box = PropagatedBox(prev);
      have_box = true;
      const bool scene_change =
          Correlation(Thumbnail(grey, box), thumbnail) < opts.scene_change_correlation;
      detect = scene_change || unconfirmed > 0 || since_detection + 1 >= opts.detect_interval;
      if (scene_change) have_box = false;  // the old box means nothing in a new scene
    }

    bool tried = false, detected = false;
    auto run_detector = [&]() {
      tried = true;
      std::vector<dlib::rectangle> dets;
      dlib::rectangle near;
      const bool has_near = tracking || (since_found >= 0 && since_found < opts.hold_frames);
      if (has_near) {
        near = tracking ? PropagatedBox(prev) : ToDlib(last.face_box);
        dets = DetectNear(grey, near);
      }
      if (dets.empty()) dets = DetectFull(grey);
      dlib::rectangle picked;
      if (Pick(dets, has_near ? &near : nullptr, &picked) || Pick(dets, nullptr, &picked)) {
        box = picked;
        have_box = true;
        detected = true;
      }
    };
    if (detect) {
      run_detector();
      if (detected) {
        unconfirmed = 0;
      } else {
        // A scheduled detection may miss a face the landmarks still hold (a half-turned head):
        // tracking goes on for detect_interval frames at most, asking the detector on each.
        if (!have_box || unconfirmed >= opts.detect_interval) return NotFound("no face detected");
        unconfirmed++;
      }
    }

    dlib::full_object_detection fit = (*predictor)(DlibGrey{&grey}, box);
    FaceGeometry g = Measure(fit);
    std::string bad = Implausible(g, box);
    if (bad.empty() && tracking && !detected) {
      // A tracked fit that jumps is a lost track, not a moving head (which moves a few hundredths
      // of a face unit a frame).
      if (Norm(g.anchor - prev.anchor) > 0.5 * g.scale) bad = "landmarks jumped";
      if (std::abs(g.scale / prev.scale - 1.0) > 0.2) bad = "face size jumped";
    }
    if (!bad.empty() && !tried) {
      // Tracking went wrong: ask the detector before giving up.
      run_detector();
      if (detected) {
        unconfirmed = 0;
        fit = (*predictor)(DlibGrey{&grey}, box);
        g = Measure(fit);
        bad = Implausible(g, box);
      }
    }
    if (!bad.empty()) return NotFound("landmark fit rejected: " + bad);

    // The face box relative to the face, from the detector's own box, for the frames to come.
    if (detected) {
      box_offset = Rotate(Centre(box) - g.anchor, -g.angle) * (1.0 / g.scale);
      box_side = static_cast<double>(box.width()) / g.scale;
      since_detection = 0;
    } else {
      since_detection++;
    }
    shape = fit;
    tracking = true;
    thumbnail = Thumbnail(grey, PropagatedBox(g));
    return Found(g, box, dt, v.width, v.height);
  }

  MouthObservation Found(const FaceGeometry& g, const dlib::rectangle& box, double dt, int width,
                         int height) {
    // A new track (or a restart) starts the filters from this frame.
    if (!smoothing) {
      anchor_filter.Reset();
      angle_filter.Reset();
      scale_filter.Reset();
      mouth_offset = g.mouth_offset;
      smoothed_angle = g.angle;
      smoothing = true;
    }
    const auto a = anchor_filter.Filter({g.anchor.x, g.anchor.y}, dt, g.scale, opts.pose_min_cutoff,
                                        opts.pose_beta);
    // Unwrapped against the last output, so that the filter never averages across +-pi.
    const double angle = smoothed_angle + WrapAngle(g.angle - smoothed_angle);
    smoothed_angle = angle_filter.Filter({angle}, dt, 1.0, opts.pose_min_cutoff, opts.pose_beta)[0];
    // Scale changes are relative: its speed is measured per unit of itself.
    const double scale =
        scale_filter.Filter({g.scale}, dt, g.scale, opts.pose_min_cutoff, opts.pose_beta)[0];
    mouth_offset =
        mouth_offset + (g.mouth_offset - mouth_offset) * Alpha(opts.mouth_offset_cutoff, dt);

    MouthObservation o;
    o.found = true;
    o.frames_since_detection = since_detection;
    o.frames_since_found = 0;
    const Vec2 centre = Vec2{a[0], a[1]} + Rotate(mouth_offset, smoothed_angle) * scale;
    o.centre = {centre.x, centre.y};
    o.angle_rad = WrapAngle(smoothed_angle);
    o.scale = scale;
    o.lips = g.lips;
    o.jaw = g.jaw;
    o.nostrils = g.nostrils;
    o.chin_drop = g.chin_drop;
    o.mouth_width = g.mouth_width;
    o.opening = g.opening;
    o.face_box = {static_cast<int>(box.left()), static_cast<int>(box.top()),
                  static_cast<int>(box.width()), static_cast<int>(box.height())};
    o.bbox = CropBounds(o, opts.crop, width, height);

    last = o;
    since_found = 0;
    return o;
  }

  static RectI CropBounds(const MouthObservation& o, const CropSpec& crop, int width, int height) {
    const double k = o.scale / crop.PixelsPerUnit();  // frame px per crop px
    const double hw = crop.width * k / 2, hh = crop.height * k / 2;
    double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL;
    for (int sx = -1; sx <= 1; sx += 2) {
      for (int sy = -1; sy <= 1; sy += 2) {
        const Vec2 p = Vec2{o.centre.x, o.centre.y} + Rotate({sx * hw, sy * hh}, o.angle_rad);
        x0 = std::min(x0, p.x);
        y0 = std::min(y0, p.y);
        x1 = std::max(x1, p.x);
        y1 = std::max(y1, p.y);
      }
    }
    const int ix0 = std::clamp(static_cast<int>(std::floor(x0 + 0.5)), 0, width);
    const int iy0 = std::clamp(static_cast<int>(std::floor(y0 + 0.5)), 0, height);
    const int ix1 = std::clamp(static_cast<int>(std::ceil(x1 + 0.5)), 0, width);
    const int iy1 = std::clamp(static_cast<int>(std::ceil(y1 + 0.5)), 0, height);
    return {ix0, iy0, ix1 - ix0, iy1 - iy0};
  }
};

MouthTracker::MouthTracker(const MouthTrackerOptions& opts) : impl_(new Impl(opts)) {}
MouthTracker::~MouthTracker() = default;

const MouthTrackerOptions& MouthTracker::options() const { return impl_->opts; }

void MouthTracker::SetSchedule(int detect_interval, int hold_frames) {
  impl_->opts.detect_interval = std::max(1, detect_interval);
  impl_->opts.hold_frames = std::max(0, hold_frames);
}

MouthObservation MouthTracker::Track(const ImageView& frame, int64_t pts_ns) {
  return impl_->Track(frame, pts_ns);
}

void MouthTracker::Reset() { impl_->Reset(); }

int64_t MouthTracker::detections_run() const { return impl_->detections; }

std::vector<uint8_t> ExtractMouthCrop(const uint8_t* rgb, int width, int height, int stride,
                                      const MouthObservation& obs, const CropSpec& spec) {
  if (!obs.HasPose() || !(obs.scale > 0.0)) return {};
  if (!rgb || width < 1 || height < 1 || stride < 3 * width || spec.width < 1 || spec.height < 1 ||
      !(spec.extent > 0.0)) {
    throw std::invalid_argument("ExtractMouthCrop: bad image or crop size");
  }
  const cv::Mat src(height, width, CV_8UC3, const_cast<uint8_t*>(rgb), static_cast<size_t>(stride));
  std::vector<uint8_t> out(static_cast<size_t>(spec.width) * spec.height * 3);
  cv::Mat dst(spec.height, spec.width, CV_8UC3, out.data());

  // Crop pixel (u, v) -> frame point: centre + R(angle) * k * (u - (W-1)/2, v - (H-1)/2), k frame
  // pixels per crop pixel. warpAffine takes this destination-to-source map with WARP_INVERSE_MAP.
  const double k = obs.scale / spec.PixelsPerUnit();
  const double c = std::cos(obs.angle_rad) * k, s = std::sin(obs.angle_rad) * k;
  const double u0 = (spec.width - 1) / 2.0, v0 = (spec.height - 1) / 2.0;
  const cv::Matx23d m(c, -s, obs.centre.x - c * u0 + s * v0,  //
                      s, c, obs.centre.y - s * u0 - c * v0);
  cv::warpAffine(src, dst, m, dst.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REPLICATE);
  return out;
}

bool ExtractJawPatch(const uint8_t* rgb, int width, int height, int stride,
                     const MouthObservation& obs, const CropSpec& crop, const JawPatchSpec& jaw,
                     std::vector<uint8_t>* patch, std::vector<float>* outline_xy) {
  if (!obs.HasPose() || !(obs.scale > 0.0)) return false;
  const std::string bad = jaw.Validate(crop.width, crop.height);
  if (!bad.empty()) throw std::invalid_argument("ExtractJawPatch: " + bad);
  if (!rgb || width < 1 || height < 1 || stride < 3 * width) {
    throw std::invalid_argument("ExtractJawPatch: bad image");
  }
  const cv::Mat src(height, width, CV_8UC3, const_cast<uint8_t*>(rgb), static_cast<size_t>(stride));
  patch->assign(size_t(jaw.width) * jaw.height * 3, 0);
  cv::Mat dst(jaw.height, jaw.width, CV_8UC3, patch->data());
  // Patch pixel (u, v) is crop pixel (u - mouth_x, v - mouth_y): ExtractMouthCrop's map, shifted.
  const double k = obs.scale / crop.PixelsPerUnit();
  const double c = std::cos(obs.angle_rad) * k, s = std::sin(obs.angle_rad) * k;
  const double u0 = (crop.width - 1) / 2.0 + jaw.mouth_x, v0 = (crop.height - 1) / 2.0 + jaw.mouth_y;
  const cv::Matx23d m(c, -s, obs.centre.x - c * u0 + s * v0,  //
                      s, c, obs.centre.y - s * u0 - c * v0);
  cv::warpAffine(src, dst, m, dst.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REPLICATE);
  // Frame point -> patch pixel: the inverse map.
  const double ci = std::cos(obs.angle_rad) / k, si = std::sin(obs.angle_rad) / k;
  auto to_patch = [&](const PointF& p) {
    const double dx = p.x - obs.centre.x, dy = p.y - obs.centre.y;
    outline_xy->push_back(static_cast<float>(ci * dx + si * dy + u0));
    outline_xy->push_back(static_cast<float>(-si * dx + ci * dy + v0));
  };
  outline_xy->clear();
  for (int i = 2; i <= 14; ++i) to_patch(obs.jaw[i]);
  for (int i = 4; i >= 0; --i) to_patch(obs.nostrils[i]);
  return true;
}

}  // namespace chmm
