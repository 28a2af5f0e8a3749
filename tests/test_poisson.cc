// Seamless cloning (chmm/poisson.h) against an independent reference: Perez's Eq. 7 on the masked
// pixels, assembled here pixel by pixel and solved with a sparse direct factorisation. Irregular
// masks, masks on their box's and src's edges, several components and holes; dst untouched outside
// the mask; invariances; the 8-bit path; reuse across frames; bad input.
#include <gtest/gtest.h>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstring>
#include <functional>
#include <random>
#include <stdexcept>
#include <vector>

#include "chmm/poisson.h"

namespace chmm {
namespace {

using Mask = std::vector<uint8_t>;  // w x h, tightly packed

Mask MakeMask(int w, int h, const std::function<bool(int, int)>& inside) {
  Mask m(static_cast<size_t>(w) * h, 0);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) m[static_cast<size_t>(y) * w + x] = inside(x, y) ? 255 : 0;
  }
  return m;
}

Mask Ellipse(int w, int h, double cx, double cy, double rx, double ry) {
  return MakeMask(w, h, [=](int x, int y) {
    const double u = (x - cx) / rx, v = (y - cy) / ry;
    return u * u + v * v <= 1.0;
  });
}

// Smooth content plus pixel noise, different per seed: the noise gives the guidance field
// high-frequency content, the smooth part a mismatch along the seam.
Plane Texture(int w, int h, uint32_t seed, double mean) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double a = 40.0 * u(rng), b = 30.0 * u(rng), fx = 0.2 + 0.1 * u(rng),
               fy = 0.3 + 0.1 * u(rng);
  Plane p(w, h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      p.at(x, y) = static_cast<float>(mean + a * std::sin(fx * x + 0.7 * seed) +
                                      b * std::cos(fy * y) + 0.8 * (x - y) + 12.0 * u(rng));
    }
  }
  return p;
}

Plane Quantised(Plane p) {
  for (float& v : p.data) v = std::clamp(std::round(v), 0.0f, 255.0f);
  return p;
}

// The reference: for every p in the mask, 4 f_p - sum_{q in mask} f_q = sum_{q not in mask} dst_q +
// sum_q v_pq, v_pq = src_p - src_q, or dst_p - dst_q where q is outside src. Returns dst-sized
// values: dst outside the mask, the solution inside.
std::vector<double> Reference(const Plane& dst, const Plane& src, const Mask& mask, int x0,
                              int y0) {
  const int w = src.width, h = src.height;
  std::vector<int> id(static_cast<size_t>(w) * h, -1);
  int n = 0;
  for (int i = 0; i < w * h; ++i) {
    if (mask[i] != 0) id[i] = n++;
  }
  std::vector<Eigen::Triplet<double>> trip;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(n);
  const int dx[4] = {1, -1, 0, 0}, dy[4] = {0, 0, 1, -1};
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int p = id[static_cast<size_t>(y) * w + x];
      if (p < 0) continue;
      trip.emplace_back(p, p, 4.0);
      for (int d = 0; d < 4; ++d) {
        const int qx = x + dx[d], qy = y + dy[d];
        const bool in_src = qx >= 0 && qx < w && qy >= 0 && qy < h;
        rhs[p] += in_src ? src.at(x, y) - src.at(qx, qy)
                         : dst.at(x0 + x, y0 + y) - dst.at(x0 + qx, y0 + qy);
        const int q = in_src ? id[static_cast<size_t>(qy) * w + qx] : -1;
        if (q >= 0) {
          trip.emplace_back(p, q, -1.0);
        } else {
          rhs[p] += dst.at(x0 + qx, y0 + qy);
        }
      }
    }
  }
  Eigen::SparseMatrix<double> a(n, n);
  a.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(a);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  const Eigen::VectorXd f = ldlt.solve(rhs);
  std::vector<double> out(dst.data.begin(), dst.data.end());
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const int p = id[static_cast<size_t>(y) * w + x];
      if (p >= 0) out[static_cast<size_t>(y0 + y) * dst.width + x0 + x] = f[p];
    }
  }
  return out;
}

bool InMask(const Mask& mask, int w, int h, int x0, int y0, int dx, int dy) {
  const int x = dx - x0, y = dy - y0;
  return x >= 0 && x < w && y >= 0 && y < h && mask[static_cast<size_t>(y) * w + x] != 0;
}

// Max |out - reference| inside the mask; outside it out must be dst bit for bit.
double CheckAgainstReference(const Plane& out, const Plane& dst, const Plane& src, const Mask& mask,
                             int x0, int y0) {
  const std::vector<double> ref = Reference(dst, src, mask, x0, y0);
  double worst = 0.0;
  int changed_outside = 0;
  for (int y = 0; y < dst.height; ++y) {
    for (int x = 0; x < dst.width; ++x) {
      const size_t i = static_cast<size_t>(y) * dst.width + x;
      if (InMask(mask, src.width, src.height, x0, y0, x, y)) {
        worst = std::max(worst, std::abs(out.data[i] - ref[i]));
      } else if (std::memcmp(&out.data[i], &dst.data[i], sizeof(float)) != 0) {
        ++changed_outside;
      }
    }
  }
  EXPECT_EQ(changed_outside, 0);
  return worst;
}

struct Case {
  const char* name;
  int src_w, src_h;
  Mask mask;
  int dst_w, dst_h, x0, y0;
};

std::vector<Case> Cases() {
  std::vector<Case> cases;
  cases.push_back({"ellipse", 24, 20, Ellipse(24, 20, 11.5, 9.5, 10.2, 7.7), 40, 32, 9, 5});
  cases.push_back({"L-shape", 20, 20,
                   MakeMask(20, 20,
                            [](int x, int y) {
                              return x >= 2 && y >= 2 && x < 18 && y < 18 && (x < 8 || y >= 12);
                            }),
                   36, 30, 7, 4});
  // The flat side of a half disc lies along its bounding box's bottom edge, so the box's frame
  // meets the mask over a whole row.
  cases.push_back({"half disc on its box's edge", 22, 14,
                   MakeMask(22, 14,
                            [](int x, int y) {
                              const double u = (x - 10.5) / 9.5, v = (y - 11.0) / 9.0;
                              return y <= 11 && u * u + v * v <= 1.0;
                            }),
                   34, 26, 5, 6});
  // Touching src's own left and top edges: the guidance across src's edge is dst's.
  cases.push_back(
      {"touching src's edge", 18, 16,
       MakeMask(18, 16, [](int x, int y) { return (x < 12 && y < 9) || (x + y < 20 && x < 16); }),
       30, 28, 4, 3});
  cases.push_back({"the whole src", 15, 11, Mask(15 * 11, 1), 25, 19, 5, 4});
  // An annulus (a hole of dst inside) plus a separate blob and an isolated pixel.
  cases.push_back({"annulus, blob and a pixel", 30, 24,
                   MakeMask(30, 24,
                            [](int x, int y) {
                              const double r2 = (x - 10.0) * (x - 10.0) + (y - 11.0) * (y - 11.0);
                              const bool ring = r2 <= 81.0 && r2 >= 12.0;
                              const bool blob = (x - 24) * (x - 24) + (y - 6) * (y - 6) <= 9;
                              return ring || blob || (x == 25 && y == 19);
                            }),
                   44, 36, 6, 5});
  {
    // Thresholded noise: ragged, with many boundary pixels.
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> coin(0, 99);
    Mask m(26 * 18);
    for (int y = 0; y < 18; ++y) {
      for (int x = 0; x < 26; ++x) {
        m[y * 26 + x] = (x > 1 && y > 1 && x < 24 && y < 16 && coin(rng) < 70) ? 1 : 0;
      }
    }
    cases.push_back({"ragged", 26, 18, m, 40, 30, 7, 6});
  }
  cases.push_back({"one pixel", 5, 5, MakeMask(5, 5, [](int x, int y) { return x == 2 && y == 3; }),
                   9, 9, 1, 0});
  // A mouth-sized ellipse filling its 64 x 48 patch, edges included, in a GRID-sized frame.
  cases.push_back({"64 x 48 ellipse in 360 x 288", 64, 48, Ellipse(64, 48, 31.5, 23.5, 32.0, 24.0),
                   360, 288, 150, 170});
  return cases;
}

TEST(PoissonClone, MatchesSparseDirectSolve) {
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    PoissonSolver solver(t.mask.data(), t.src_w, t.src_h, t.src_w);
    std::vector<Plane> dst, src;
    for (int c = 0; c < 3; ++c) {
      dst.push_back(Texture(t.dst_w, t.dst_h, 10 + c, 120.0));
      src.push_back(Texture(t.src_w, t.src_h, 20 + c, 90.0 + 30.0 * c));
    }
    const std::vector<Plane> out = solver.Clone(dst, src, t.x0, t.y0);
    ASSERT_EQ(out.size(), 3u);
    for (int c = 0; c < 3; ++c) {
      const double worst = CheckAgainstReference(out[c], dst[c], src[c], t.mask, t.x0, t.y0);
      EXPECT_LT(worst, 1e-3) << "channel " << c;
      EXPECT_LT(worst, 1e-4) << "channel " << c << " (the header's claim)";
    }
    // The one-channel one-shot form agrees: it solves with the Cholesky factor, not C^-1.
    const Plane one = PoissonCloneFloat(dst[1], src[1], t.mask.data(), t.x0, t.y0);
    EXPECT_LT(CheckAgainstReference(one, dst[1], src[1], t.mask, t.x0, t.y0), 1e-3);
  }
}

TEST(PoissonClone, SolverReportsItsGeometry) {
  const Case t = Cases()[0];
  PoissonSolver solver(t.mask.data(), t.src_w, t.src_h, t.src_w);
  int inside = 0, x_lo = INT_MAX, x_hi = -1, y_lo = INT_MAX, y_hi = -1;
  for (int y = 0; y < t.src_h; ++y) {
    for (int x = 0; x < t.src_w; ++x) {
      if (t.mask[y * t.src_w + x] == 0) continue;
      ++inside;
      x_lo = std::min(x_lo, x), x_hi = std::max(x_hi, x);
      y_lo = std::min(y_lo, y), y_hi = std::max(y_hi, y);
    }
  }
  EXPECT_EQ(solver.width(), t.src_w);
  EXPECT_EQ(solver.height(), t.src_h);
  EXPECT_EQ(solver.InsideCount(), inside);
  EXPECT_EQ(solver.BoxX(), x_lo);
  EXPECT_EQ(solver.BoxY(), y_lo);
  EXPECT_EQ(solver.BoxWidth(), x_hi - x_lo + 1);
  EXPECT_EQ(solver.BoxHeight(), y_hi - y_lo + 1);
  EXPECT_GT(solver.BoundaryCount(), 0);
  EXPECT_TRUE(solver.Fits(t.dst_w, t.dst_h, t.x0, t.y0));
  EXPECT_TRUE(solver.Fits(x_hi - x_lo + 3, y_hi - y_lo + 3, 1 - x_lo, 1 - y_lo));
  EXPECT_FALSE(solver.Fits(x_hi - x_lo + 2, y_hi - y_lo + 3, 1 - x_lo, 1 - y_lo));
  EXPECT_FALSE(solver.Fits(x_hi - x_lo + 3, y_hi - y_lo + 3, -x_lo, 1 - y_lo));
}

// The box's padding changes the solver's arithmetic, not the solution: computed two ways.
TEST(PoissonClone, BoxPaddingDoesNotChangeTheSolution) {
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    const Plane dst = Texture(t.dst_w, t.dst_h, 3, 100.0), src = Texture(t.src_w, t.src_h, 4, 60.0);
    PoissonOptions tight;
    tight.max_pad = 0;
    PoissonOptions wide;
    wide.max_pad = 200;
    const Plane a = PoissonCloneFloat(dst, src, t.mask.data(), t.x0, t.y0, tight);
    const Plane b = PoissonCloneFloat(dst, src, t.mask.data(), t.x0, t.y0);
    const Plane c = PoissonCloneFloat(dst, src, t.mask.data(), t.x0, t.y0, wide);
    for (size_t i = 0; i < a.data.size(); ++i) {
      ASSERT_NEAR(a.data[i], b.data[i], 1e-4) << i;
      ASSERT_NEAR(a.data[i], c.data[i], 1e-4) << i;
    }
  }
}

// The solver runs its DST along x or y, whichever is cheaper for the mask (wide masks and tall ones
// go different ways): the transposed problem must give the transposed solution.
TEST(PoissonClone, TransposedProblemGivesTransposedSolution) {
  auto transpose = [](const Plane& p) {
    Plane t(p.height, p.width);
    for (int y = 0; y < p.height; ++y) {
      for (int x = 0; x < p.width; ++x) t.at(y, x) = p.at(x, y);
    }
    return t;
  };
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    Mask mask_t(t.mask.size());
    for (int y = 0; y < t.src_h; ++y) {
      for (int x = 0; x < t.src_w; ++x) mask_t[x * t.src_h + y] = t.mask[y * t.src_w + x];
    }
    const Plane dst = Texture(t.dst_w, t.dst_h, 8, 110.0), src = Texture(t.src_w, t.src_h, 9, 70.0);
    const Plane a = PoissonCloneFloat(dst, src, t.mask.data(), t.x0, t.y0);
    const Plane b =
        transpose(PoissonCloneFloat(transpose(dst), transpose(src), mask_t.data(), t.y0, t.x0));
    for (size_t i = 0; i < a.data.size(); ++i) ASSERT_NEAR(a.data[i], b.data[i], 1e-4) << i;
  }
}

// Constant src on constant dst: no gradient to carry, so the result is dst's constant.
TEST(PoissonClone, ConstantSourceOnConstantBackgroundGivesTheBackground) {
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    const Plane dst(t.dst_w, t.dst_h, 37.0f), src(t.src_w, t.src_h, 201.0f);
    const Plane out = PoissonCloneFloat(dst, src, t.mask.data(), t.x0, t.y0);
    for (float v : out.data) ASSERT_NEAR(v, 37.0f, 1e-4);

    std::vector<uint8_t> d8(static_cast<size_t>(t.dst_w) * t.dst_h * 3, 37);
    std::vector<uint8_t> s8(static_cast<size_t>(t.src_w) * t.src_h * 3, 201);
    std::vector<uint8_t> o8(d8.size(), 0);
    PoissonClone(d8.data(), t.dst_w, t.dst_h, t.dst_w * 3, s8.data(), t.src_w, t.src_h, t.src_w * 3,
                 t.mask.data(), t.x0, t.y0, o8.data(), t.dst_w * 3);
    EXPECT_EQ(o8, d8);
  }
}

// src equal to dst under it (and src = dst + an offset, which has the same gradient): the result is
// dst.
TEST(PoissonClone, SourceEqualToTheBackgroundGivesTheBackground) {
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    const Plane dst = Quantised(Texture(t.dst_w, t.dst_h, 5, 128.0));
    Plane src(t.src_w, t.src_h), shifted(t.src_w, t.src_h);
    for (int y = 0; y < t.src_h; ++y) {
      for (int x = 0; x < t.src_w; ++x) {
        const int dx = std::clamp(t.x0 + x, 0, t.dst_w - 1),
                  dy = std::clamp(t.y0 + y, 0, t.dst_h - 1);
        src.at(x, y) = dst.at(dx, dy);
        shifted.at(x, y) = dst.at(dx, dy) + 57.0f;
      }
    }
    for (const Plane* s : {&src, &shifted}) {
      const Plane out = PoissonCloneFloat(dst, *s, t.mask.data(), t.x0, t.y0);
      for (size_t i = 0; i < out.data.size(); ++i) ASSERT_NEAR(out.data[i], dst.data[i], 1e-4) << i;
    }
    // The same through the 8-bit path, in place.
    std::vector<uint8_t> d8(static_cast<size_t>(t.dst_w) * t.dst_h * 3),
        s8(static_cast<size_t>(t.src_w) * t.src_h * 3);
    for (size_t i = 0; i < dst.data.size(); ++i) {
      for (int c = 0; c < 3; ++c) d8[i * 3 + c] = static_cast<uint8_t>(dst.data[i]);
    }
    for (size_t i = 0; i < src.data.size(); ++i) {
      for (int c = 0; c < 3; ++c) s8[i * 3 + c] = static_cast<uint8_t>(src.data[i]);
    }
    std::vector<uint8_t> o8 = d8;
    PoissonSolver solver(t.mask.data(), t.src_w, t.src_h, t.src_w);
    solver.Clone(o8.data(), t.dst_w, t.dst_h, t.dst_w * 3, s8.data(), t.src_w * 3, 3, t.x0, t.y0,
                 o8.data(), t.dst_w * 3);
    EXPECT_EQ(o8, d8);
  }
}

// The 8-bit path is the float path rounded to nearest and clamped, with strides and any channel
// count; outside the mask it is dst byte for byte.
TEST(PoissonClone, EightBitPathIsTheFloatPathRounded) {
  for (const Case& t : Cases()) {
    SCOPED_TRACE(t.name);
    for (int channels : {1, 3, 4}) {
      SCOPED_TRACE(channels);
      std::vector<Plane> dst, src;
      for (int c = 0; c < channels; ++c) {
        // Wide ranges, so that the solution leaves 0..255 somewhere and clamping is exercised.
        dst.push_back(Quantised(Texture(t.dst_w, t.dst_h, 30 + c, c == 0 ? 40.0 : 200.0)));
        src.push_back(Quantised(Texture(t.src_w, t.src_h, 40 + c, c == 0 ? 230.0 : 20.0)));
      }
      const int dst_stride = t.dst_w * channels + 5, src_stride = t.src_w * channels + 3;
      const int out_stride = t.dst_w * channels + 1;
      std::vector<uint8_t> d8(static_cast<size_t>(dst_stride) * t.dst_h, 0xAB);
      std::vector<uint8_t> s8(static_cast<size_t>(src_stride) * t.src_h, 0xCD);
      std::vector<uint8_t> o8(static_cast<size_t>(out_stride) * t.dst_h, 0xEF);
      for (int c = 0; c < channels; ++c) {
        for (int y = 0; y < t.dst_h; ++y) {
          for (int x = 0; x < t.dst_w; ++x) d8[y * dst_stride + x * channels + c] = dst[c].at(x, y);
        }
        for (int y = 0; y < t.src_h; ++y) {
          for (int x = 0; x < t.src_w; ++x) s8[y * src_stride + x * channels + c] = src[c].at(x, y);
        }
      }
      PoissonSolver solver(t.mask.data(), t.src_w, t.src_h, t.src_w);
      solver.Clone(d8.data(), t.dst_w, t.dst_h, dst_stride, s8.data(), src_stride, channels, t.x0,
                   t.y0, o8.data(), out_stride);
      int mismatches = 0, ties = 0;
      for (int c = 0; c < channels; ++c) {
        const std::vector<double> ref = Reference(dst[c], src[c], t.mask, t.x0, t.y0);
        for (int y = 0; y < t.dst_h; ++y) {
          for (int x = 0; x < t.dst_w; ++x) {
            const int got = o8[y * out_stride + x * channels + c];
            if (!InMask(t.mask, t.src_w, t.src_h, t.x0, t.y0, x, y)) {
              mismatches += got != d8[y * dst_stride + x * channels + c];
              continue;
            }
            const double r = std::clamp(ref[static_cast<size_t>(y) * t.dst_w + x], 0.0, 255.0);
            const double frac = r - std::floor(r);
            if (std::abs(frac - 0.5) < 1e-3) {
              ++ties;
              mismatches += std::abs(got - r) > 0.5 + 1e-3;
            } else {
              mismatches += got != static_cast<int>(std::floor(r + 0.5));
            }
          }
        }
      }
      EXPECT_EQ(mismatches, 0) << ties << " near-ties";
      // The padding bytes past each row were left alone.
      for (int y = 0; y < t.dst_h; ++y) EXPECT_EQ(o8[y * out_stride + t.dst_w * channels], 0xEF);
    }
  }
}

// One solver over several frames and placements gives what a fresh solver gives each time: the
// per-frame buffers carry nothing over.
TEST(PoissonClone, SolverReusedAcrossFramesAndPlacements) {
  const Case t = Cases()[1];
  PoissonSolver reused(t.mask.data(), t.src_w, t.src_h, t.src_w);
  const int placements[3][2] = {{t.x0, t.y0}, {1, 1}, {t.dst_w - t.src_w, t.dst_h - t.src_h}};
  for (int f = 0; f < 6; ++f) {
    const Plane dst = Texture(t.dst_w, t.dst_h, 100 + f, 90.0 + 10 * f);
    const Plane src = Texture(t.src_w, t.src_h, 200 + f, 140.0 - 10 * f);
    const int x0 = placements[f % 3][0], y0 = placements[f % 3][1];
    ASSERT_TRUE(reused.Fits(t.dst_w, t.dst_h, x0, y0));
    const Plane a = reused.Clone(dst, src, x0, y0);
    PoissonSolver fresh(t.mask.data(), t.src_w, t.src_h, t.src_w);
    const Plane b = fresh.Clone(dst, src, x0, y0);
    EXPECT_EQ(a.data, b.data) << "frame " << f;
    EXPECT_LT(CheckAgainstReference(a, dst, src, t.mask, x0, y0), 1e-3) << "frame " << f;
  }
}

TEST(PoissonClone, EmptyMaskCopiesDst) {
  const Mask empty(12 * 10, 0);
  PoissonSolver solver(empty.data(), 12, 10, 12);
  EXPECT_EQ(solver.InsideCount(), 0);
  EXPECT_EQ(solver.BoundaryCount(), 0);
  EXPECT_TRUE(solver.Fits(3, 3, -100, 50));
  const Plane dst = Texture(20, 16, 1, 100.0), src = Texture(12, 10, 2, 50.0);
  EXPECT_EQ(solver.Clone(dst, src, 4, 3).data, dst.data);
  std::vector<uint8_t> d8(20 * 16 * 3, 9), s8(12 * 10 * 3, 200), o8(d8.size(), 0);
  solver.Clone(d8.data(), 20, 16, 60, s8.data(), 36, 3, 0, 0, o8.data(), 60);
  EXPECT_EQ(o8, d8);
}

TEST(PoissonClone, BadInputThrows) {
  const Case t = Cases()[0];  // 24 x 20 src, ellipse with a bounding box from (2, 2) to (21, 17)
  const Mask& mask = t.mask;
  const int w = t.src_w, h = t.src_h;
  PoissonSolver solver(mask.data(), w, h, w);
  const int bx = solver.BoxX(), by = solver.BoxY(), bw = solver.BoxWidth(), bh = solver.BoxHeight();
  const Plane dst = Texture(40, 32, 1, 100.0), src = Texture(w, h, 2, 50.0);

  // The mask's bounding box must lie strictly inside dst.
  EXPECT_NO_THROW(solver.Clone(dst, src, 1 - bx, 1 - by));
  EXPECT_NO_THROW(solver.Clone(dst, src, 40 - 1 - bw - bx, 32 - 1 - bh - by));
  EXPECT_THROW(solver.Clone(dst, src, -bx, 5), std::invalid_argument);  // on dst's left column
  EXPECT_THROW(solver.Clone(dst, src, 5, -by), std::invalid_argument);
  EXPECT_THROW(solver.Clone(dst, src, 40 - bw - bx, 5), std::invalid_argument);  // right column
  EXPECT_THROW(solver.Clone(dst, src, 5, 32 - bh - by), std::invalid_argument);
  EXPECT_THROW(solver.Clone(dst, src, 100, 100), std::invalid_argument);
  EXPECT_THROW(solver.Clone(dst, src, INT_MAX, INT_MAX), std::invalid_argument);
  EXPECT_THROW(solver.Clone(dst, src, INT_MIN, 0), std::invalid_argument);
  EXPECT_THROW(PoissonCloneFloat(dst, src, mask.data(), -bx, 5), std::invalid_argument);
  EXPECT_THROW(PoissonCloneFloat(Plane(3, 3), src, mask.data(), 0, 0), std::invalid_argument);

  // Sizes.
  EXPECT_THROW(solver.Clone(dst, Texture(w + 1, h, 2, 50.0), 5, 5), std::invalid_argument);
  EXPECT_THROW(solver.Clone(dst, Texture(w, h - 1, 2, 50.0), 5, 5), std::invalid_argument);
  Plane short_data = src;
  short_data.data.pop_back();
  EXPECT_THROW(solver.Clone(dst, short_data, 5, 5), std::invalid_argument);
  EXPECT_THROW(solver.Clone(std::vector<Plane>{dst, dst}, std::vector<Plane>{src}, 5, 5),
               std::invalid_argument);
  EXPECT_THROW(
      solver.Clone(std::vector<Plane>{dst, Plane(41, 32)}, std::vector<Plane>{src, src}, 5, 5),
      std::invalid_argument);
  EXPECT_THROW(solver.Clone(std::vector<Plane>{}, std::vector<Plane>{}, 5, 5),
               std::invalid_argument);
  EXPECT_THROW(Plane(-1, 4), std::invalid_argument);
  EXPECT_THROW(PoissonSolver(mask.data(), 0, h, w), std::invalid_argument);
  EXPECT_THROW(PoissonSolver(mask.data(), w, -2, w), std::invalid_argument);
  EXPECT_THROW(PoissonSolver(mask.data(), w, h, w - 1), std::invalid_argument);

  // Null pointers.
  std::vector<uint8_t> d8(40 * 32 * 3, 100), s8(w * h * 3, 50), o8(d8.size());
  EXPECT_THROW(PoissonSolver(nullptr, w, h, w), std::invalid_argument);
  EXPECT_THROW(
      PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, nullptr, 5, 5, o8.data(), 120),
      std::invalid_argument);
  EXPECT_THROW(
      PoissonClone(nullptr, 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 5, 5, o8.data(), 120),
      std::invalid_argument);
  EXPECT_THROW(
      PoissonClone(d8.data(), 40, 32, 120, nullptr, w, h, w * 3, mask.data(), 5, 5, o8.data(), 120),
      std::invalid_argument);
  EXPECT_THROW(
      PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 5, 5, nullptr, 120),
      std::invalid_argument);

  // 8-bit sizes, strides, channels and placement.
  EXPECT_NO_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 5, 5,
                               o8.data(), 120));
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 119, s8.data(), w, h, w * 3, mask.data(), 5, 5,
                            o8.data(), 120),
               std::invalid_argument);
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3 - 1, mask.data(), 5, 5,
                            o8.data(), 120),
               std::invalid_argument);
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 5, 5,
                            o8.data(), 100),
               std::invalid_argument);
  EXPECT_THROW(PoissonClone(d8.data(), 0, 32, 120, s8.data(), w, h, w * 3, mask.data(), 5, 5,
                            o8.data(), 120),
               std::invalid_argument);
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, 0, w * 3, mask.data(), 5, 5,
                            o8.data(), 120),
               std::invalid_argument);
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 30, 5,
                            o8.data(), 120),
               std::invalid_argument);
  for (int channels : {0, 5}) {
    EXPECT_THROW(
        solver.Clone(d8.data(), 40, 32, 160, s8.data(), w * 4, channels, 5, 5, o8.data(), 160),
        std::invalid_argument);
  }
  // Nothing was written before a throw.
  std::vector<uint8_t> untouched(d8.size(), 7), before = untouched;
  EXPECT_THROW(PoissonClone(d8.data(), 40, 32, 120, s8.data(), w, h, w * 3, mask.data(), 30, 5,
                            untouched.data(), 120),
               std::invalid_argument);
  EXPECT_EQ(untouched, before);

  // Options.
  PoissonOptions opts;
  EXPECT_EQ(opts.Validate(), "");
  opts.max_pad = -1;
  EXPECT_NE(opts.Validate(), "");
  EXPECT_THROW(PoissonSolver(mask.data(), w, h, w, opts), std::invalid_argument);
  opts = PoissonOptions();
  opts.max_boundary = 0;
  EXPECT_NE(opts.Validate(), "");
  opts.max_boundary = solver.BoundaryCount() - 1;
  EXPECT_EQ(opts.Validate(), "");
  EXPECT_THROW(PoissonSolver(mask.data(), w, h, w, opts), std::invalid_argument);
  opts.max_boundary = solver.BoundaryCount();
  EXPECT_NO_THROW(PoissonSolver(mask.data(), w, h, w, opts));
}

}  // namespace
}  // namespace chmm
