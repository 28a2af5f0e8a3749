// chmm-track-stats: how well chmm::MouthTracker holds the mouth on GRID sentences or any videos.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "cli.h"
#include "chmm/corpus.h"
#include "chmm/mouth_tracker.h"

namespace {

const char kUsage[] =
    "Usage: chmm-track-stats [OPTIONS] --data DIR --list FILE [--limit N]\n"
    "       chmm-track-stats [OPTIONS] --video FILE...\n"
    "\n"
    "Tracks the mouth through each GRID sentence of the list (a file, or train/val/test.txt of\n"
    "DIR's splits/) or through each video, and prints per file and overall:\n"
    "  found     frames where the face and its landmarks were found (the detection rate), %\n"
    "  held      frames where the last pose was held through a dropout, %\n"
    "  det       face detections run\n"
    "  med, p90  median and 90th percentile of the crop centre's motion from one frame to the\n"
    "            next, px (over pairs of consecutive frames that are both found)\n"
    "  ms/frame  time in MouthTracker::Track (grey conversion, detection, landmarks), decoding "
    "not\n"
    "            counted: wall clock, and cpu (the thread's CPU time, which a busy machine\n"
    "            inflates less)\n"
    "\n"
    "Options:\n"
    "  --detect-interval N  frames between detections (default 10)\n"
    "  --hold-frames N      frames to hold the last pose after a loss (default 12)\n"
    "  --model PATH         dlib 68-point landmark model\n"
    "  -v, --verbose        also print every frame where the mouth was not found, and why\n"
    "  -h, --help           this text\n"
    "\n"
    "Exit status: 0 on success, 1 when a file cannot be read, 2 on bad usage.\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-track-stats: %s (try --help)\n", why.c_str());
  return 2;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return NAN;
  const size_t k =
      std::min(v.size() - 1, static_cast<size_t>(std::floor(p * (v.size() - 1) + 0.5)));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

struct Stats {
  int64_t frames = 0, found = 0, held = 0, detections = 0;
  double seconds = 0.0, cpu_seconds = 0.0;
  std::vector<double> motion;

  void Add(const Stats& o) {
    frames += o.frames;
    found += o.found;
    held += o.held;
    detections += o.detections;
    seconds += o.seconds;
    cpu_seconds += o.cpu_seconds;
    motion.insert(motion.end(), o.motion.begin(), o.motion.end());
  }
  void Print(const std::string& name) const {
    const double n = frames > 0 ? static_cast<double>(frames) : 1.0;
    std::printf("%-30s %6lld %7.1f %6.1f %5lld %6.2f %6.2f %8.2f %6.2f\n", name.c_str(),
                static_cast<long long>(frames), 100.0 * found / n, 100.0 * held / n,
                static_cast<long long>(detections), Percentile(motion, 0.5),
                Percentile(motion, 0.9), 1000.0 * seconds / n, 1000.0 * cpu_seconds / n);
  }
};

// The file's frames are decoded by another thread; the tracker runs on this one.
Stats TrackFile(const std::string& path, chmm::MouthTracker& tracker, bool verbose) {
  tracker.Reset();
  const int64_t detections_before = tracker.detections_run();
  Stats s;
  bool prev_found = false;
  chmm::PointF prev;
  chmm::media::ForEachVideoFrame(path, [&](const chmm::media::VideoFrame& f) {
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = chmm::tools::ThreadCpuSeconds();
    const chmm::MouthObservation o =
        tracker.Track(chmm::ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), f.pts_ns);
    s.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    s.cpu_seconds += chmm::tools::ThreadCpuSeconds() - c0;
    s.frames++;
    if (o.found) s.found++;
    if (o.held) s.held++;
    if (verbose && !o.found) {
      std::printf("  frame %lld: %s%s\n", static_cast<long long>(s.frames - 1), o.reason.c_str(),
                  o.held ? " (held)" : "");
    }
    if (o.found && prev_found)
      s.motion.push_back(std::hypot(o.centre.x - prev.x, o.centre.y - prev.y));
    prev_found = o.found;
    prev = o.centre;
    return true;
  });
  s.detections = tracker.detections_run() - detections_before;
  return s;
}

std::string BaseName(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

}  // namespace

int main(int argc, char** argv) {
  chmm::MouthTrackerOptions opts;
  std::string data, list;
  int limit = -1;
  std::vector<std::string> videos;
  bool video_mode = false;
  bool verbose = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](int* v) {
      if (i + 1 >= argc || !chmm::tools::ParseInt(argv[++i], 0, 1000000, v)) return false;
      return true;
    };
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "-v" || a == "--verbose") {
      verbose = true;
    } else if (a == "--data" || a == "--list" || a == "--model") {
      if (i + 1 >= argc) return Usage(a + " needs a value");
      (a == "--data" ? data : a == "--list" ? list : opts.model_path) = argv[++i];
    } else if (a == "--limit") {
      if (!value(&limit)) return Usage("--limit needs a whole number");
    } else if (a == "--detect-interval") {
      if (!value(&opts.detect_interval)) return Usage("--detect-interval needs a whole number");
    } else if (a == "--hold-frames") {
      if (!value(&opts.hold_frames)) return Usage("--hold-frames needs a whole number");
    } else if (a == "--video") {
      video_mode = true;
    } else if (a.size() > 1 && a[0] == '-') {
      return Usage("unknown option " + a);
    } else if (video_mode) {
      videos.push_back(a);
    } else {
      return Usage("unexpected argument " + a);
    }
  }
  if (video_mode == !data.empty())
    return Usage("needs either --data DIR --list FILE or --video FILE...");
  if (video_mode && videos.empty()) return Usage("--video needs at least one file");
  if (!video_mode && list.empty()) return Usage("--data needs --list");
  const std::string bad = opts.Validate();
  if (!bad.empty()) return Usage(bad);

  try {
    std::vector<std::pair<std::string, std::string>> files;  // name, path
    if (video_mode) {
      for (const auto& v : videos) files.emplace_back(BaseName(v), v);
    } else {
      const chmm::Corpus corpus(data);
      for (const auto& id : corpus.ReadList(list)) files.emplace_back(id, corpus.MediaPath(id));
    }
    if (limit >= 0 && static_cast<size_t>(limit) < files.size()) files.resize(limit);

    std::printf("%-30s %6s %7s %6s %5s %6s %6s %8s %6s\n", "file", "frames", "found%", "held%",
                "det", "med", "p90", "ms/frame", "cpu");
    chmm::MouthTracker tracker(opts);
    Stats all;
    for (const auto& f : files) {
      const Stats s = TrackFile(f.second, tracker, verbose);
      s.Print(f.first);
      std::fflush(stdout);
      all.Add(s);
    }
    all.Print("overall (" + std::to_string(files.size()) + " files)");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-track-stats: %s\n", e.what());
    return 1;
  }
  return 0;
}
