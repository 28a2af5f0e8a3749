// Seamless cloning of a mouth-sized patch into a GRID-sized frame: chmm::PoissonSolver against
// cv::seamlessClone (NORMAL_CLONE) on the same patch, mask and placement, one core. Before timing,
// both results are compared with an exact solve of Perez's Eq. 7 on the mask (a sparse direct
// solve written here); after timing, the medians over the repetitions and cv's over ours.
//
//   ninja -C build bench/bench-poisson && taskset -c 0 build/bench/bench-poisson
//
// 9 repetitions, interleaved at random so that a slow spell on a shared machine falls on both
// sides, are the defaults; Google Benchmark's flags after them override them.
//
// Two elliptical masks in the 64 x 48 patch (the benchmark's argument): 0 with a 61 x 46 bounding
// box, where cv's DST lengths (2 w - 2 = 120 and 90) are 5-smooth, its fast case; 1 with a 62 x 46
// box, where one is 122 = 2 x 61 and cv's FFT slows down. Ours pads its box to fast lengths
// either way.
//
// Conventions matched: the same 8-bit mask (clear of the patch's border, which cv::seamlessClone
// zeroes), and cv's centre p chosen so that its ROI, the mask's bounding box placed at p - size /
// 2, lands where our placement (x0, y0) puts it. Not matched, being cv's own: it erodes the mask by
// 3 pixels for the guidance, takes dst's gradient in the rest of the bounding box, fixes dst only
// on the box's frame, writes the whole box and truncates rather than rounds. The check prints what
// these do to its result.
#include <benchmark/benchmark.h>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/photo.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "chmm/poisson.h"

namespace {

constexpr int kFrameW = 360, kFrameH = 288;  // GRID's video
constexpr int kPatchW = 64, kPatchH = 48;
constexpr int kX0 = 148, kY0 = 170;  // the patch's top-left in the frame: about where a mouth is

struct Scene {
  std::vector<uint8_t> frame;  // kFrameW x kFrameH RGB
  std::vector<uint8_t> patch;  // kPatchW x kPatchH RGB
  std::vector<uint8_t> mask;   // kPatchW x kPatchH, 255 inside
  int box_x = 0, box_y = 0, box_w = 0, box_h = 0;
};

uint8_t Byte(double v) { return static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L)); }

// A smooth skin-toned background with shading, and a mouth-like patch (lips around a dark opening,
// texture, a colour cast of its own) so the seam has a mismatch to hide.
struct Ellipse {
  double cx, cy, rx, ry;
};
constexpr Ellipse kMasks[2] = {{32.0, 23.5, 30.4, 22.6}, {31.5, 23.5, 30.9, 22.6}};

Scene MakeScene(const Ellipse& e) {
  Scene s;
  {
    s.frame.resize(static_cast<size_t>(kFrameW) * kFrameH * 3);
    for (int y = 0; y < kFrameH; ++y) {
      for (int x = 0; x < kFrameW; ++x) {
        const double shade =
            0.75 + 0.25 * std::cos((x - 180.0) / 140.0) * std::cos((y - 130.0) / 160.0);
        const double ripple =
            6.0 * std::sin(0.05 * x + 0.03 * y) + 3.0 * std::sin(0.21 * x - 0.17 * y);
        uint8_t* p = &s.frame[(static_cast<size_t>(y) * kFrameW + x) * 3];
        p[0] = Byte(215.0 * shade + ripple);
        p[1] = Byte(160.0 * shade + 0.8 * ripple);
        p[2] = Byte(135.0 * shade + 0.6 * ripple);
      }
    }
    s.patch.resize(static_cast<size_t>(kPatchW) * kPatchH * 3);
    s.mask.assign(static_cast<size_t>(kPatchW) * kPatchH, 0);
    uint32_t noise = 12345;
    for (int y = 0; y < kPatchH; ++y) {
      for (int x = 0; x < kPatchW; ++x) {
        const double u = (x - e.cx) / e.rx, v = (y - e.cy) / e.ry, r = std::sqrt(u * u + v * v);
        const double lips = std::exp(-std::pow((r - 0.55) / 0.18, 2.0));
        const double opening = r < 0.35 ? 1.0 - r / 0.35 : 0.0;
        noise = noise * 1664525u + 1013904223u;
        const double n = static_cast<double>(noise >> 24) / 255.0 * 10.0 - 5.0;
        uint8_t* p = &s.patch[(static_cast<size_t>(y) * kPatchW + x) * 3];
        p[0] = Byte(190.0 - 20.0 * lips - 120.0 * opening + n + 0.4 * x);
        p[1] = Byte(125.0 - 55.0 * lips - 90.0 * opening + n);
        p[2] = Byte(115.0 - 40.0 * lips - 80.0 * opening + n - 0.3 * y);
        if (r <= 1.0) s.mask[static_cast<size_t>(y) * kPatchW + x] = 255;
      }
    }
    int x_lo = kPatchW, x_hi = -1, y_lo = kPatchH, y_hi = -1;
    for (int y = 0; y < kPatchH; ++y) {
      for (int x = 0; x < kPatchW; ++x) {
        if (s.mask[static_cast<size_t>(y) * kPatchW + x] == 0) continue;
        x_lo = std::min(x_lo, x), x_hi = std::max(x_hi, x);
        y_lo = std::min(y_lo, y), y_hi = std::max(y_hi, y);
      }
    }
    s.box_x = x_lo, s.box_y = y_lo, s.box_w = x_hi - x_lo + 1, s.box_h = y_hi - y_lo + 1;
  }
  return s;
}

const Scene& TheScene(int which) {
  static const Scene scenes[2] = {MakeScene(kMasks[0]), MakeScene(kMasks[1])};
  return scenes[which];
}

// cv::seamlessClone's centre for our placement: its ROI is the mask's bounding rectangle (width w,
// height h) with its top-left at (p.x - w / 2, p.y - h / 2).
cv::Point CvCentre(const Scene& s) {
  return {kX0 + s.box_x + s.box_w / 2, kY0 + s.box_y + s.box_h / 2};
}

void RunSeamlessClone(const Scene& s, cv::Mat* out) {
  const cv::Mat frame(kFrameH, kFrameW, CV_8UC3, const_cast<uint8_t*>(s.frame.data()));
  const cv::Mat patch(kPatchH, kPatchW, CV_8UC3, const_cast<uint8_t*>(s.patch.data()));
  const cv::Mat mask(kPatchH, kPatchW, CV_8UC1, const_cast<uint8_t*>(s.mask.data()));
  cv::seamlessClone(patch, frame, mask, CvCentre(s), *out, cv::NORMAL_CLONE);
}

// The exact solution per channel (dst-sized doubles): Eq. 7 on the mask, as tests/test_poisson.cc
// assembles it, solved directly.
std::vector<std::vector<double>> ExactSolve(const Scene& s) {
  std::vector<int> id(s.mask.size(), -1);
  int n = 0;
  for (size_t i = 0; i < s.mask.size(); ++i) {
    if (s.mask[i] != 0) id[i] = n++;
  }
  std::vector<Eigen::Triplet<double>> trip;
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, 3);
  auto frame = [&](int x, int y, int c) {
    return static_cast<double>(s.frame[(static_cast<size_t>(y) * kFrameW + x) * 3 + c]);
  };
  auto patch = [&](int x, int y, int c) {
    return static_cast<double>(s.patch[(static_cast<size_t>(y) * kPatchW + x) * 3 + c]);
  };
  const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
  for (int y = 0; y < kPatchH; ++y) {
    for (int x = 0; x < kPatchW; ++x) {
      const int p = id[static_cast<size_t>(y) * kPatchW + x];
      if (p < 0) continue;
      trip.emplace_back(p, p, 4.0);
      for (int d = 0; d < 4; ++d) {
        const int qx = x + dx[d], qy = y + dy[d];  // the mask is clear of the patch's border
        const int q = id[static_cast<size_t>(qy) * kPatchW + qx];
        if (q >= 0) trip.emplace_back(p, q, -1.0);
        for (int c = 0; c < 3; ++c) {
          rhs(p, c) +=
              patch(x, y, c) - patch(qx, qy, c) + (q >= 0 ? 0.0 : frame(kX0 + qx, kY0 + qy, c));
        }
      }
    }
  }
  Eigen::SparseMatrix<double> a(n, n);
  a.setFromTriplets(trip.begin(), trip.end());
  const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(a);
  const Eigen::MatrixXd f = ldlt.solve(rhs);
  std::vector<std::vector<double>> out(3,
                                       std::vector<double>(static_cast<size_t>(kFrameW) * kFrameH));
  for (int c = 0; c < 3; ++c) {
    for (int y = 0; y < kFrameH; ++y) {
      for (int x = 0; x < kFrameW; ++x)
        out[c][static_cast<size_t>(y) * kFrameW + x] = frame(x, y, c);
    }
    for (int y = 0; y < kPatchH; ++y) {
      for (int x = 0; x < kPatchW; ++x) {
        const int p = id[static_cast<size_t>(y) * kPatchW + x];
        if (p >= 0) out[c][static_cast<size_t>(kY0 + y) * kFrameW + kX0 + x] = f(p, c);
      }
    }
  }
  return out;
}

bool InMask(const Scene& s, int x, int y) {
  const int px = x - kX0, py = y - kY0;
  return px >= 0 && px < kPatchW && py >= 0 && py < kPatchH &&
         s.mask[static_cast<size_t>(py) * kPatchW + px] != 0;
}

struct Diff {
  double mean_in = 0.0, max_in = 0.0, max_out = 0.0;  // over mask pixels; outside it, against dst
};

template <class At>
Diff Compare(const Scene& s, const std::vector<std::vector<double>>& exact, At at) {
  Diff d;
  int64_t count = 0;
  for (int c = 0; c < 3; ++c) {
    for (int y = 0; y < kFrameH; ++y) {
      for (int x = 0; x < kFrameW; ++x) {
        const double e = std::abs(at(x, y, c) - exact[c][static_cast<size_t>(y) * kFrameW + x]);
        if (InMask(s, x, y)) {
          d.mean_in += e;
          d.max_in = std::max(d.max_in, e);
          ++count;
        } else {
          d.max_out = std::max(d.max_out, e);
        }
      }
    }
  }
  d.mean_in /= static_cast<double>(count);
  return d;
}

void PrintCheck(int which) {
  const Scene& s = TheScene(which);
  const std::vector<std::vector<double>> exact = ExactSolve(s);
  chmm::PoissonSolver solver(s.mask.data(), kPatchW, kPatchH, kPatchW);
  std::vector<uint8_t> ours(s.frame.size());
  solver.Clone(s.frame.data(), kFrameW, kFrameH, kFrameW * 3, s.patch.data(), kPatchW * 3, 3, kX0,
               kY0, ours.data(), kFrameW * 3);
  std::vector<chmm::Plane> dst(3, chmm::Plane(kFrameW, kFrameH)),
      src(3, chmm::Plane(kPatchW, kPatchH));
  for (int c = 0; c < 3; ++c) {
    for (size_t i = 0; i < dst[c].data.size(); ++i) dst[c].data[i] = s.frame[i * 3 + c];
    for (size_t i = 0; i < src[c].data.size(); ++i) src[c].data[i] = s.patch[i * 3 + c];
  }
  const std::vector<chmm::Plane> ours_f = solver.Clone(dst, src, kX0, kY0);
  cv::Mat cv_out;
  RunSeamlessClone(s, &cv_out);

  const Diff d8 = Compare(s, exact, [&](int x, int y, int c) {
    return static_cast<double>(ours[(static_cast<size_t>(y) * kFrameW + x) * 3 + c]);
  });
  const Diff df =
      Compare(s, exact, [&](int x, int y, int c) { return double{ours_f[c].at(x, y)}; });
  const Diff dcv = Compare(s, exact, [&](int x, int y, int c) {
    return static_cast<double>(cv_out.ptr<uint8_t>(y)[x * 3 + c]);
  });
  std::printf(
      "Mask %d: %dx%d RGB frame, %dx%d patch, elliptical mask of %d pixels (%d on its "
      "boundary), bounding box %dx%d, placed at (%d, %d); cv centre (%d, %d)\n",
      which, kFrameW, kFrameH, kPatchW, kPatchH, solver.InsideCount(), solver.BoundaryCount(),
      s.box_w, s.box_h, kX0, kY0, CvCentre(s).x, CvCentre(s).y);
  std::printf(
      "Against the exact solve (sparse direct), grey levels:  mean |diff| in mask   "
      "max |diff| in mask   max |change| outside mask\n");
  std::printf("  chmm::PoissonSolver, 8-bit                         %10.4f %20.4f %20.4f\n",
              d8.mean_in, d8.max_in, d8.max_out);
  std::printf("  chmm::PoissonSolver, float                         %10.2e %20.2e %20.4f\n",
              df.mean_in, df.max_in, df.max_out);
  std::printf("  cv::seamlessClone NORMAL_CLONE                     %10.4f %20.4f %20.4f\n",
              dcv.mean_in, dcv.max_in, dcv.max_out);
  std::printf("\n");
}

void BM_PoissonSolver(benchmark::State& state) {
  const Scene& s = TheScene(static_cast<int>(state.range(0)));
  chmm::PoissonSolver solver(s.mask.data(), kPatchW, kPatchH, kPatchW);
  std::vector<uint8_t> out(s.frame.size());
  for (auto _ : state) {
    solver.Clone(s.frame.data(), kFrameW, kFrameH, kFrameW * 3, s.patch.data(), kPatchW * 3, 3, kX0,
                 kY0, out.data(), kFrameW * 3);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
}
// The video case: one solver for the mask, one Clone a frame into a separate output frame (the
// full-frame copy included, as cv::seamlessClone copies dst into its output too).
BENCHMARK(BM_PoissonSolver)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void BM_PoissonSolverInPlace(benchmark::State& state) {
  const Scene& s = TheScene(static_cast<int>(state.range(0)));
  chmm::PoissonSolver solver(s.mask.data(), kPatchW, kPatchH, kPatchW);
  std::vector<uint8_t> frame = s.frame;
  for (auto _ : state) {
    // In place the result only depends on dst's pixels outside the mask, so every iteration does
    // the same work on the same data.
    solver.Clone(frame.data(), kFrameW, kFrameH, kFrameW * 3, s.patch.data(), kPatchW * 3, 3, kX0,
                 kY0, frame.data(), kFrameW * 3);
    benchmark::DoNotOptimize(frame.data());
    benchmark::ClobberMemory();
  }
}
// As a GStreamer element would run it, on the frame's own buffer.
BENCHMARK(BM_PoissonSolverInPlace)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void BM_PoissonClone(benchmark::State& state) {
  const Scene& s = TheScene(static_cast<int>(state.range(0)));
  std::vector<uint8_t> out(s.frame.size());
  for (auto _ : state) {
    chmm::PoissonClone(s.frame.data(), kFrameW, kFrameH, kFrameW * 3, s.patch.data(), kPatchW,
                       kPatchH, kPatchW * 3, s.mask.data(), kX0, kY0, out.data(), kFrameW * 3);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
}
// One-shot: the solver's set-up (the capacitance matrix and its Cholesky factor) every call.
BENCHMARK(BM_PoissonClone)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void BM_SeamlessClone(benchmark::State& state) {
  const Scene& s = TheScene(static_cast<int>(state.range(0)));
  cv::Mat out;
  for (auto _ : state) {
    RunSeamlessClone(s, &out);
    benchmark::DoNotOptimize(out.data);
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_SeamlessClone)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

// A moving jaw patch, as poissonblend places pcamouth's 96 x 104 mouth-and-jaw patch (the mouth
// crop at (16, 12, 64, 40)) with placement=auto: each frame the placement moves by a fraction of
// a pixel, turns and scales slightly. Its two solve-in paths, written here as the element
// (plugins/gstpoissonblend.cpp) runs them: `frame` warps the mouth and its mask into the frame and
// builds a solver for each warped mask; `patch` warps the background into the patch, clones with
// the one solver of the patch's own mask and warps the blend back. Two scenes, the argument: 288,
// a 360 x 288 frame at 1.1 frame pixels per patch pixel (GRID), and 720, a 1280 x 720 frame at
// 3.5 (a close-up 720p face). Before timing, the two paths' outputs are compared.
namespace jaw {

constexpr int kW = 96, kH = 104;          // the patch
constexpr double kU0 = 47.5, kV0 = 31.5;  // the mouth crop's centre in it
constexpr int kPoses = 64;

struct Scene {
  int fw = 0, fh = 0;
  std::vector<uint8_t> frame;  // fw x fh RGB, packed
  std::vector<uint8_t> patch;  // kW x kH RGB
  std::vector<uint8_t> mask;   // kW x kH, 255 inside: pcamouth's kind (below the nose, the jaw)
  std::vector<cv::Matx23d> poses;
};

Scene MakeScene(int fh) {
  Scene s;
  const bool hd = fh == 720;
  s.fw = hd ? 1280 : 360, s.fh = fh;
  const double k0 = hd ? 3.5 : 1.1, cx0 = s.fw / 2.0, cy0 = hd ? 380.0 : 170.0;
  // The background: shading and ripples at the face's scale (k0 frame pixels a patch pixel).
  s.frame.resize(static_cast<size_t>(s.fw) * s.fh * 3);
  for (int y = 0; y < s.fh; ++y) {
    for (int x = 0; x < s.fw; ++x) {
      const double u = (x - cx0) / k0, v = (y - cy0) / k0;
      const double shade = 0.75 + 0.25 * std::cos(u / 130.0) * std::cos(v / 150.0);
      const double ripple =
          6.0 * std::sin(0.05 * u + 0.03 * v) + 3.0 * std::sin(0.21 * u - 0.17 * v);
      uint8_t* p = &s.frame[(static_cast<size_t>(y) * s.fw + x) * 3];
      p[0] = Byte(215.0 * shade + ripple);
      p[1] = Byte(160.0 * shade + 0.8 * ripple);
      p[2] = Byte(135.0 * shade + 0.6 * ripple);
    }
  }
  // The patch: skin with a colour cast of its own, the lips and the opening on the mouth crop.
  // The mask: from below the nose (v = 6) down to the chin (v = 98), 39 pixels either side of the
  // centre, rounded below v = 50 as a jaw is.
  s.patch.resize(static_cast<size_t>(kW) * kH * 3);
  s.mask.assign(static_cast<size_t>(kW) * kH, 0);
  for (int v = 0; v < kH; ++v) {
    for (int u = 0; u < kW; ++u) {
      const double du = (u - kU0) / 30.0, dv = (v - kV0) / 18.0, r = std::sqrt(du * du + dv * dv);
      const double lips = std::exp(-std::pow((r - 0.55) / 0.18, 2.0));
      const double opening = r < 0.35 ? 1.0 - r / 0.35 : 0.0;
      const double chin = 8.0 * std::exp(-std::pow((v - 85.0) / 10.0, 2.0));
      uint8_t* p = &s.patch[(static_cast<size_t>(v) * kW + u) * 3];
      p[0] = Byte(200.0 - 20.0 * lips - 120.0 * opening + 0.2 * u - chin);
      p[1] = Byte(140.0 - 55.0 * lips - 90.0 * opening - chin);
      p[2] = Byte(120.0 - 40.0 * lips - 80.0 * opening - 0.2 * v - chin);
      const double half =
          v <= 50 ? 39.0 : 39.0 * std::sqrt(std::max(0.0, 1.0 - std::pow((v - 50.0) / 48.0, 2.0)));
      if (v >= 6 && v <= 98 && std::abs(u - kU0) <= half)
        s.mask[static_cast<size_t>(v) * kW + u] = 255;
    }
  }
  // The placements: poissonblend's pose map (the crop's centre to the tracked centre, rotated and
  // scaled), a fraction of a pixel apart from frame to frame.
  for (int i = 0; i < kPoses; ++i) {
    const double cx = cx0 + 1.5 * std::sin(0.37 * i), cy = cy0 + 1.1 * std::sin(0.23 * i + 1.0);
    const double angle = 0.03 * std::sin(0.19 * i), k = k0 * (1.0 + 0.01 * std::sin(0.29 * i));
    const double c = std::cos(angle) * k, sn = std::sin(angle) * k;
    s.poses.emplace_back(c, -sn, cx - c * kU0 + sn * kV0, sn, c, cy - sn * kU0 - c * kV0);
  }
  return s;
}

const Scene& TheScene(int fh) {
  static const Scene grid = MakeScene(288), hd = MakeScene(720);
  return fh == 720 ? hd : grid;
}

// The frame box around the image of a w x h pixel rectangle under m, a pixel more on each side.
cv::Rect Box(const cv::Matx23d& m, int w, int h) {
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (double u : {-0.5, w - 0.5}) {
    for (double v : {-0.5, h - 0.5}) {
      const double x = m(0, 0) * u + m(0, 1) * v + m(0, 2), y = m(1, 0) * u + m(1, 1) * v + m(1, 2);
      x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  }
  const int bx = static_cast<int>(std::floor(x0)) - 1, by = static_cast<int>(std::floor(y0)) - 1;
  return {bx, by, static_cast<int>(std::ceil(x1)) + 2 - bx,
          static_cast<int>(std::ceil(y1)) + 2 - by};
}

// The kept solver and its mask, as the element keeps them; builds counts the set-ups.
struct Blender {
  std::unique_ptr<chmm::PoissonSolver> solver;
  std::vector<uint8_t> solver_mask;
  int w = 0, h = 0;
  int64_t builds = 0;
  chmm::PoissonSolver& Solver(const std::vector<uint8_t>& mask, int mw, int mh) {
    if (!solver || w != mw || h != mh || solver_mask != mask) {
      solver = std::make_unique<chmm::PoissonSolver>(mask.data(), mw, mh, mw);
      solver_mask = mask, w = mw, h = mh;
      ++builds;
    }
    return *solver;
  }
};

void InFrame(const Scene& s, const cv::Matx23d& m, Blender* b, cv::Mat* frame) {
  const cv::Rect box = Box(m, kW, kH);
  cv::Matx23d mp = m;
  mp(0, 2) -= box.x, mp(1, 2) -= box.y;
  const cv::Mat src(kH, kW, CV_8UC3, const_cast<uint8_t*>(s.patch.data()));
  const cv::Mat mask(kH, kW, CV_8UC1, const_cast<uint8_t*>(s.mask.data()));
  cv::Mat warped, warped_mask;
  cv::warpAffine(src, warped, mp, box.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::warpAffine(mask, warped_mask, mp, box.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT);
  const std::vector<uint8_t> bytes(warped_mask.datastart, warped_mask.dataend);
  b->Solver(bytes, box.width, box.height)
      .Clone(frame->data, frame->cols, frame->rows, static_cast<int>(frame->step), warped.data,
             static_cast<int>(warped.step), 3, box.x, box.y, frame->data,
             static_cast<int>(frame->step));
}

// written (optional) gets the frame's pixels the blend was written to.
void InPatch(const Scene& s, const cv::Matx23d& m, Blender* b, cv::Mat* frame,
             cv::Mat* written = nullptr) {
  const int cw = kW + 2, ch = kH + 2;
  cv::Matx23d mc = m;  // canvas pixel (i, j) is patch pixel (i - 1, j - 1)
  mc(0, 2) -= m(0, 0) + m(0, 1), mc(1, 2) -= m(1, 0) + m(1, 1);
  const cv::Rect box = Box(mc, cw, ch);
  cv::Matx23d mb = mc;
  mb(0, 2) -= box.x, mb(1, 2) -= box.y;
  cv::Mat canvas_mask = cv::Mat::zeros(ch, cw, CV_8UC1), box_mask;
  cv::Mat(kH, kW, CV_8UC1, const_cast<uint8_t*>(s.mask.data()))
      .copyTo(canvas_mask(cv::Rect(1, 1, kW, kH)));
  cv::warpAffine(canvas_mask, box_mask, mb, box.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  chmm::PoissonSolver& solver = b->Solver(s.mask, kW, kH);
  cv::Mat roi, canvas, back;
  (*frame)(box).convertTo(roi, CV_32FC3);
  cv::warpAffine(roi, canvas, mb, cv::Size(cw, ch), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                 cv::BORDER_REPLICATE);
  std::vector<chmm::Plane> dst(3, chmm::Plane(cw, ch)), src(3, chmm::Plane(kW, kH));
  for (int y = 0; y < ch; ++y) {
    for (int x = 0; x < cw; ++x) {
      for (int c = 0; c < 3; ++c) dst[c].at(x, y) = canvas.ptr<float>(y)[3 * x + c];
    }
  }
  for (int y = 0; y < kH; ++y) {
    for (int x = 0; x < kW; ++x) {
      for (int c = 0; c < 3; ++c)
        src[c].at(x, y) = s.patch[(static_cast<size_t>(y) * kW + x) * 3 + c];
    }
  }
  const std::vector<chmm::Plane> blend = solver.Clone(dst, src, 1, 1);
  for (int y = 0; y < ch; ++y) {
    for (int x = 0; x < cw; ++x) {
      for (int c = 0; c < 3; ++c) canvas.ptr<float>(y)[3 * x + c] = blend[c].at(x, y);
    }
  }
  cv::warpAffine(canvas, back, mb, box.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  if (written) *written = cv::Mat::zeros(frame->size(), CV_8UC1);
  for (int y = 0; y < box.height; ++y) {
    for (int x = 0; x < box.width; ++x) {
      if (box_mask.at<uint8_t>(y, x) < 128) continue;
      uint8_t* out = frame->ptr<uint8_t>(box.y + y) + 3 * (box.x + x);
      for (int c = 0; c < 3; ++c)
        out[c] = cv::saturate_cast<uint8_t>(back.ptr<float>(y)[3 * x + c]);
      if (written) written->at<uint8_t>(box.y + y, box.x + x) = 255;
    }
  }
}

// Both paths on the first 16 placements: inside the pixels both changed, the mean and largest
// difference between them; outside the patch path's written pixels, its largest change.
void PrintCheck(int fh) {
  const Scene& s = TheScene(fh);
  const cv::Mat bg(s.fh, s.fw, CV_8UC3, const_cast<uint8_t*>(s.frame.data()));
  Blender in_frame, in_patch;
  double sum = 0.0, max = 0.0, max_out = 0.0;
  int64_t count = 0, changed_frame = 0, changed_patch = 0;
  for (int i = 0; i < 16; ++i) {
    cv::Mat a = bg.clone(), b = bg.clone(), written;
    InFrame(s, s.poses[i], &in_frame, &a);
    InPatch(s, s.poses[i], &in_patch, &b, &written);
    for (int y = 0; y < s.fh; ++y) {
      for (int x = 0; x < s.fw; ++x) {
        const uint8_t *pa = a.ptr<uint8_t>(y) + 3 * x, *pb = b.ptr<uint8_t>(y) + 3 * x,
                      *p0 = bg.ptr<uint8_t>(y) + 3 * x;
        const bool ca = std::memcmp(pa, p0, 3) != 0, cb = std::memcmp(pb, p0, 3) != 0;
        changed_frame += ca, changed_patch += cb;
        for (int c = 0; c < 3; ++c) {
          const double d = std::abs(static_cast<double>(pa[c]) - pb[c]);
          if (ca && cb) sum += d, max = std::max(max, d), ++count;
          if (written.at<uint8_t>(y, x) == 0)
            max_out = std::max(max_out, std::abs(static_cast<double>(pb[c]) - p0[c]));
        }
      }
    }
  }
  std::printf(
      "Jaw patch %dx%d into %dx%d at %.1f frame pixels a patch pixel, 16 moving placements: "
      "solvers "
      "built in the frame %lld, in the patch %lld; changed pixels a frame %lld (frame) %lld "
      "(patch); "
      "patch - frame inside both: mean |diff| %.3f, max %.0f grey levels; patch path's largest "
      "change "
      "outside its written pixels %.0f\n\n",
      kW, kH, s.fw, s.fh, fh == 720 ? 3.5 : 1.1, static_cast<long long>(in_frame.builds),
      static_cast<long long>(in_patch.builds), static_cast<long long>(changed_frame / 16),
      static_cast<long long>(changed_patch / 16), count ? sum / count : 0.0, max, max_out);
}

// One frame of video: the background restored under the placement's box (the same copy for both
// paths), then the blend at the next placement.
template <void (*Path)(const Scene&, const cv::Matx23d&, Blender*, cv::Mat*, cv::Mat*)>
void Run(benchmark::State& state) {
  const Scene& s = TheScene(static_cast<int>(state.range(0)));
  const cv::Mat bg(s.fh, s.fw, CV_8UC3, const_cast<uint8_t*>(s.frame.data()));
  cv::Mat frame = bg.clone();
  Blender b;
  int i = 0;
  for (auto _ : state) {
    const cv::Matx23d& m = s.poses[i++ % kPoses];
    const cv::Rect box = Box(m, kW + 2, kH + 2) & cv::Rect(0, 0, s.fw, s.fh);
    bg(box).copyTo(frame(box));
    Path(s, m, &b, &frame, nullptr);
    benchmark::DoNotOptimize(frame.data);
    benchmark::ClobberMemory();
  }
  state.counters["solvers"] = static_cast<double>(b.builds);
}
// InFrame as Run takes it.
void InFrameOf(const Scene& s, const cv::Matx23d& m, Blender* b, cv::Mat* f, cv::Mat*) {
  InFrame(s, m, b, f);
}

}  // namespace jaw

// poissonblend's solve-in=frame and solve-in=patch on a moving jaw patch, per frame.
void BM_JawPatchSolveInFrame(benchmark::State& state) { jaw::Run<jaw::InFrameOf>(state); }
void BM_JawPatchSolveInPatch(benchmark::State& state) { jaw::Run<jaw::InPatch>(state); }
BENCHMARK(BM_JawPatchSolveInFrame)
    ->ArgName("frame_h")
    ->Arg(288)
    ->Arg(720)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_JawPatchSolveInPatch)
    ->ArgName("frame_h")
    ->Arg(288)
    ->Arg(720)
    ->Unit(benchmark::kMillisecond);

// The console output, then per benchmark and mask the median wall time per call over the
// repetitions, and cv::seamlessClone's median on the same mask over it.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type != Run::RT_Iteration || r.error_occurred || r.iterations == 0) continue;
      us_[{r.run_name.args, r.run_name.function_name}].push_back(r.real_accumulated_time * 1e6 /
                                                                 static_cast<double>(r.iterations));
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    std::printf(
        "\nMedian wall time per call over the repetitions (one core), and cv::seamlessClone's "
        "over it:\n");
    for (const auto& [key, times] : us_) {
      const double t = Median(key);
      const double cv = Median({key.first, "BM_SeamlessClone"});
      std::printf("  mask %s  %-24s %9.1f us  (%zu runs)", key.first.c_str(), key.second.c_str(), t,
                  times.size());
      if (cv > 0.0 && key.second != "BM_SeamlessClone") std::printf("   cv / this = %.1f", cv / t);
      std::printf("\n");
    }
  }

 private:
  using Key = std::pair<std::string, std::string>;  // (mask, benchmark)
  double Median(const Key& key) const {
    auto it = us_.find(key);
    if (it == us_.end() || it->second.empty()) return 0.0;
    std::vector<double> v = it->second;
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  }
  std::map<Key, std::vector<double>> us_;
};

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);  // one core for both, as bench/run.sh pins the benchmarks to CPU 0
  static char reps[] = "--benchmark_repetitions=9";
  static char interleave[] = "--benchmark_enable_random_interleaving=true";
  std::vector<char*> args(argv, argv + argc);
  args.insert(args.begin() + 1, {reps, interleave});
  int nargs = static_cast<int>(args.size());
  benchmark::Initialize(&nargs, args.data());
  if (benchmark::ReportUnrecognizedArguments(nargs, args.data())) return 1;
  PrintCheck(0);
  PrintCheck(1);
  jaw::PrintCheck(288);
  jaw::PrintCheck(720);
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
