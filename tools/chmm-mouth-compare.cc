// chmm-mouth-compare: the mouth of an animated video against the original's, frame by frame:
// where it is (placement) and how it opens (lip sync), next to the audio-energy baseline.
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/mfcc.h"
#include "chmm/mouth_tracker.h"
#include "cli.h"

namespace {

const char kUsage[] =
    "Usage: chmm-mouth-compare --reference VIDEO --animated VIDEO [--json FILE]\n"
    "\n"
    "Tracks the mouth (dlib's 68 landmarks) through both videos and compares them frame by frame\n"
    "(frame k with frame k, over the frames both have):\n"
    "  found       frames where the landmarks were found in the reference / the animated video, %\n"
    "  placement   distance between the lip landmarks' centroids in the two, in face units (the\n"
    "              reference's inter-ocular distance): median and 95th percentile, over the\n"
    "              frames found in both\n"
    "  lip sync    Pearson correlation, at lag 0, of the mouth opening (inner-lip gap / mouth\n"
    "              width) of the animated video with the reference's\n"
    "  baseline    the same correlation for the audio energy envelope of the reference's sound\n"
    "              (MFCC energy term at the video frames) instead of the animated opening\n"
    "With the animated video made from the reference's own sound onto the reference's own video\n"
    "(pipelines/animate.sh --audio V --background V), placement says whether the mouth lands on\n"
    "the mouth and follows it, and lip sync whether it moves with the speech.\n"
    "\n"
    "Options:\n"
    "  --json FILE   also write the figures and the per-frame series as JSON\n"
    "  -h, --help    this text\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-mouth-compare: %s\n%s", why.c_str(), kUsage);
  return 2;
}

struct Track {
  std::vector<bool> found;
  std::vector<double> cx, cy, scale, opening;
  int width = 0, height = 0;
};

Track TrackVideo(const std::string& path) {
  chmm::MouthTracker tracker;
  Track t;
  chmm::media::ForEachVideoFrame(path, [&](const chmm::media::VideoFrame& f) {
    const chmm::MouthObservation o =
        tracker.Track(chmm::ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), f.pts_ns);
    t.width = f.width;
    t.height = f.height;
    double x = 0, y = 0;
    for (const chmm::PointF& p : o.lips) {
      x += p.x / 20.0;
      y += p.y / 20.0;
    }
    t.found.push_back(o.found);
    t.cx.push_back(x);
    t.cy.push_back(y);
    t.scale.push_back(o.scale);
    t.opening.push_back(o.opening);
    return true;
  });
  if (t.found.empty()) throw std::runtime_error(path + ": no video frames");
  return t;
}

double Pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const size_t n = std::min(a.size(), b.size());
  if (n < 3) return std::nan("");
  double ma = 0, mb = 0;
  for (size_t i = 0; i < n; ++i) {
    ma += a[i] / n;
    mb += b[i] / n;
  }
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < n; ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : std::nan("");
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(std::lround(q * (v.size() - 1)))];
}

int Run(const std::string& reference, const std::string& animated, const std::string& json) {
  chmm::media::EnsureGstInit();
  const Track r = TrackVideo(reference), a = TrackVideo(animated);
  if (r.width != a.width || r.height != a.height) {
    std::fprintf(stderr, "chmm-mouth-compare: the videos differ in size (%dx%d and %dx%d)\n",
                 r.width, r.height, a.width, a.height);
    return 1;
  }
  // The reference's sound: the energy term at the video frames (25 Hz or the video's rate, taken
  // as the frame count over the audio's duration).
  const std::vector<float> audio = chmm::media::DecodeAudio(reference, 16000);
  int64_t frames100 = 0;
  const std::vector<float> mfcc =
      chmm::ComputeMfcc(chmm::MfccOptions(), audio.data(), audio.size(), &frames100);
  const int dim = chmm::MfccOptions().Dim();
  const int col = chmm::MfccOptions().StaticDim() - 1;
  std::vector<float> e100(static_cast<size_t>(frames100));
  for (int64_t t = 0; t < frames100; ++t) e100[t] = mfcc[static_cast<size_t>(t) * dim + col];

  const size_t n = std::min(r.found.size(), a.found.size());
  const double audio_s = audio.size() / 16000.0;
  const double fps = audio_s > 0 ? r.found.size() / audio_s : 25.0;
  std::vector<double> dist, ref_open, anim_open, energy;
  int found_r = 0, found_a = 0;
  for (size_t k = 0; k < n; ++k) {
    found_r += r.found[k];
    found_a += a.found[k];
    if (!r.found[k] || !a.found[k]) continue;
    dist.push_back(std::hypot(r.cx[k] - a.cx[k], r.cy[k] - a.cy[k]) / r.scale[k]);
    ref_open.push_back(r.opening[k]);
    anim_open.push_back(a.opening[k]);
    // The five audio frames centred on the video frame's time (chmm::EnergyAtRate's window).
    const int64_t t = std::min<int64_t>(frames100 - 1, std::llround(k * 100.0 / fps));
    double sum = 0;
    int count = 0;
    for (int64_t u = std::max<int64_t>(0, t - 2); u <= std::min(frames100 - 1, t + 2);
         ++u, ++count) {
      sum += e100[u];
    }
    energy.push_back(count > 0 ? sum / count : 0.0);
  }
  const double sync = Pearson(anim_open, ref_open), base = Pearson(energy, ref_open);
  std::printf("frames %zu (reference %zu, animated %zu)\n", n, r.found.size(), a.found.size());
  std::printf("found: reference %.1f %%, animated %.1f %%\n", 100.0 * found_r / n,
              100.0 * found_a / n);
  std::printf("placement: median %.3f, p95 %.3f face units (%zu frames)\n", Quantile(dist, 0.5),
              Quantile(dist, 0.95), dist.size());
  std::printf("lip sync: %.3f (audio energy baseline %.3f)\n", sync, base);
  if (!json.empty()) {
    FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "chmm-mouth-compare: cannot write %s: %s\n", json.c_str(),
                   std::strerror(errno));
      return 1;
    }
    std::fprintf(f,
                 "{\"reference\": \"%s\", \"animated\": \"%s\", \"frames\": %zu, "
                 "\"found_reference\": %s, \"found_animated\": %s, \"placement_median\": %s, "
                 "\"placement_p95\": %s, \"lip_sync\": %s, \"energy_baseline\": %s}\n",
                 reference.c_str(), animated.c_str(), n,
                 chmm::tools::JsonNumber(double(found_r) / n).c_str(),
                 chmm::tools::JsonNumber(double(found_a) / n).c_str(),
                 chmm::tools::JsonNumber(Quantile(dist, 0.5)).c_str(),
                 chmm::tools::JsonNumber(Quantile(dist, 0.95)).c_str(),
                 chmm::tools::JsonNumber(sync).c_str(), chmm::tools::JsonNumber(base).c_str());
    std::fclose(f);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::string reference, animated, json;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const char* v = argv[++i];
    if (arg == "--reference")
      reference = v;
    else if (arg == "--animated")
      animated = v;
    else if (arg == "--json")
      json = v;
    else
      return Usage("unknown option " + arg);
  }
  if (reference.empty() || animated.empty())
    return Usage("--reference and --animated are required");
  try {
    return Run(reference, animated, json);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-mouth-compare: %s\n", e.what());
    return 1;
  }
}
