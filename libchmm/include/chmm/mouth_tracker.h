// The visual chain's front end: where the mouth is in each video frame, and a normalised image
// of it.
//
// Vocabulary:
//   landmarks    dlib's 68 facial points (iBUG 300-W numbering, 0-based): 36-41 and 42-47 the
//                eyes, 27-35 the nose, 48-59 the outer lip contour, 60-67 the inner one.
//   face unit    the inter-ocular distance: between the eye centres, each the midpoint of its
//                two corners (36/39 and 42/45). Corners move neither with blinks nor with
//                articulation, so this is the rigid measure of the face's size in the image.
//                `scale` is the number of frame pixels in one face unit; every size below in
//                "units" is a multiple of it.
//   pose         centre (the mouth's, in frame pixels), angle (of the eye line, radians,
//                positive clockwise in image coordinates, i.e. atan2(dy, dx) with y down) and
//                scale. The pose is smoothed over time; landmarks, width and opening are not.
//   mouth centre where the lips sit on the rigid face: the centroid of the 20 lip points
//                expressed in the face's own frame (origin at the centroid of the eye corners
//                and nose, eye line as x axis, face units), low-pass filtered there, and mapped
//                back through the smoothed head pose. The crop thus follows the head but not
//                the jaw: opening the mouth changes the crop's content, not its position,
//                which is what eigenmouths need.
//   opening      the inner-lip gap (mean distance between points 61-63 and 67-65) divided by
//                the mouth width (48 to 54): the articulation measure used for lip sync.
//   detection    dlib's HOG frontal face detector on a downscaled grey image: costly (about
//                10 ms at 360x288), so it runs every `detect_interval` frames, on a scene
//                change, and whenever the track is lost or the landmarks' fit looks wrong. In
//                between, the shape predictor runs in the face box propagated from the
//                previous frame's landmarks.
//   held         no face in this frame, but one within the last `hold_frames` frames: the
//                last good pose is reported with found = false, held = true (short dropouts: a
//                hand, a decoder glitch, a head turn).
//
// The tracker is a streaming front end (frames in order, one call each) and is not thread-safe;
// the landmark model is loaded once per path and shared between trackers (read-only).
// OpenCV and dlib stay out of this header: it is included by the GStreamer element.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "chmm/jaw.h"

namespace chmm {

// Debian's libdlib-data puts dlib's 68-point model here.
extern const char kDefaultLandmarkModel[];

struct PointF {
  double x = 0.0;
  double y = 0.0;
};

struct RectI {
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
  bool empty() const { return width <= 0 || height <= 0; }
};

// The normalised mouth image. 64x40 px over 1.4 x 0.875 face units: the lips (about 0.87 units
// wide at rest, up to 0.5 tall when open) plus a margin for the corners' travel and the chin. On
// GRID (inter-ocular distance about 46 px at 360x288) that is 1.01 frame pixels per crop pixel, so
// the crop keeps GRID's native mouth resolution and is neither upsampled nor thrown away; larger
// faces (a 720p speaker, about 82 px) are downsampled by the warp.
struct CropSpec {
  int width = 64;       // pixels
  int height = 40;      // pixels
  double extent = 1.4;  // face units across the width; the height follows (square pixels)

  double PixelsPerUnit() const { return width / extent; }
};

// Every setting of the tracker, defaults in one place (the element's property defaults are these).
struct MouthTrackerOptions {
  std::string model_path = kDefaultLandmarkModel;
  // Frames between face detections while the track holds (1 = detect on every frame). Detection
  // also runs at once on a scene change, a bad landmark fit, or a lost track.
  int detect_interval = 10;
  // Frames the last good pose is held (held = true) after the face is lost; 0 = none.
  int hold_frames = 12;
  // Full-frame detection runs on the grey frame downscaled so that its longer side is at most this
  // (px); the detector finds faces down to 80 px in that image, so 640 finds a 720p face of 145 px.
  int detect_max_side = 640;
  // Detection near a tracked face runs on the region around it scaled so that the face is about
  // this wide (px): cheap, and comfortably above the detector's 80 px window.
  double detect_face_size = 100.0;
  // dlib's adjust_threshold: detections scoring below it are dropped (lower finds more, and worse).
  double detect_threshold = 0.0;
  // A scene change: the face box's thumbnail correlates with the previous frame's below this.
  double scene_change_correlation = 0.5;
  // One-euro filter (Casiez et al., CHI 2012) on the head pose: cut-off in Hz at rest, and its
  // increase per face unit a second of speed. The rest cut-off takes out landmark jitter; the
  // speed term lets a moving head through with little lag.
  double pose_min_cutoff = 1.0;
  double pose_beta = 4.0;
  // Low-pass cut-off (Hz) on where the mouth sits on the face: well below the syllable rate
  // (4-5 Hz) so that the crop does not bob with the jaw.
  double mouth_offset_cutoff = 0.3;
  // The frame rate assumed when frames come without timestamps.
  double frame_rate = 25.0;
  // The crop that MouthObservation::bbox describes.
  CropSpec crop;

  // Empty when the options are usable, else a one-line reason.
  std::string Validate() const;
};

struct MouthObservation {
  bool found = false;  // the face and its landmarks were found in this frame
  bool held = false;   // not found, but the last good pose is reported (within hold_frames)
  // Why the mouth was not found ("no face detected", "landmark fit rejected: ..."); empty if found.
  std::string reason;
  // Frames since the last detection that found the face (0: detected in this frame).
  int frames_since_detection = -1;
  // Frames since the mouth was last found (0 when found).
  int frames_since_found = -1;

  // The pose (smoothed): valid when found or held.
  PointF centre;           // frame pixels
  double angle_rad = 0.0;  // eye line, clockwise in the image (y down)
  double scale = 0.0;      // frame pixels per face unit (the inter-ocular distance)

  // This frame's measurements (not smoothed); when held, the last good frame's.
  std::array<PointF, 20> lips{};  // landmarks 48-67 in frame pixels
  double mouth_width = 0.0;       // px, corner to corner (48 to 54)
  double opening = 0.0;           // inner-lip gap / mouth width
  std::array<PointF, 17> jaw{};       // landmarks 0-16 (the face contour, 8 is the chin)
  std::array<PointF, 5> nostrils{};   // landmarks 31-35 (the bottom of the nose)
  double chin_drop = 0.0;  // the chin below the eyes-and-nose anchor, face units: the jaw's opening
  // The axis-aligned frame rectangle around the crop region (options.crop), clipped to the frame.
  RectI bbox;
  // The face box the shape predictor was given (frame pixels, may extend past the frame).
  RectI face_box;

  bool HasPose() const { return found || held; }
};

// An 8-bit image in memory: grey (pixel_stride 1) or packed colour, described by the byte offsets
// of R, G and B in a pixel, so that RGB, BGR, RGBx, xRGB, ... need no conversion by the caller.
struct ImageView {
  const uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  int stride = 0;        // bytes from one row to the next (rows may be padded)
  int pixel_stride = 1;  // bytes from one pixel to the next
  int r = 0, g = 0, b = 0;
  bool grey = true;

  static ImageView Grey(const uint8_t* data, int width, int height, int stride);
  static ImageView Rgb(const uint8_t* data, int width, int height, int stride);
  static ImageView Packed(const uint8_t* data, int width, int height, int stride, int pixel_stride,
                          int r, int g, int b);
};

class MouthTracker {
 public:
  // Loads (or shares) the landmark model; throws std::runtime_error naming the file if it is
  // missing or unreadable, std::invalid_argument on bad options.
  explicit MouthTracker(const MouthTrackerOptions& opts = MouthTrackerOptions());
  ~MouthTracker();
  MouthTracker(const MouthTracker&) = delete;
  MouthTracker& operator=(const MouthTracker&) = delete;

  const MouthTrackerOptions& options() const;
  // The detection schedule may change between frames (the element's properties are live).
  void SetSchedule(int detect_interval, int hold_frames);

  // The next frame of the stream. pts_ns: its presentation time (< 0: unknown, frame_rate is
  // assumed); a jump back or of more than a second restarts the smoothing.
  MouthObservation Track(const ImageView& frame, int64_t pts_ns = -1);
  // Forgets the track (a flush, a seek, a new stream).
  void Reset();

  // Face detections run so far (for statistics).
  int64_t detections_run() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The mouth image of `obs` (which must have a pose; else an empty vector): spec.width x spec.height
// packed RGB, rotation and scale removed by an affine warp (bilinear, border replicated), the mouth
// centre at the image centre and the eye line horizontal. rgb: packed RGB rows `stride` bytes
// apart.
std::vector<uint8_t> ExtractMouthCrop(const uint8_t* rgb, int width, int height, int stride,
                                      const MouthObservation& obs,
                                      const CropSpec& spec = CropSpec());

// The lower face of `obs` for jaw selection (jaw.h): the patch in the crop's frame (the crop sits at
// jaw.mouth_x, jaw.mouth_y inside it; same warp as ExtractMouthCrop), and the lower-face outline in
// patch pixels (jaw landmarks 2..14 then nostrils 35..31). False when `obs` has no pose.
bool ExtractJawPatch(const uint8_t* rgb, int width, int height, int stride,
                     const MouthObservation& obs, const CropSpec& crop, const JawPatchSpec& jaw,
                     std::vector<uint8_t>* patch, std::vector<float>* outline_xy);

}  // namespace chmm
