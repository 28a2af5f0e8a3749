// Poisson image editing, seamless cloning (Perez, Gangnet & Blake 2003, "Poisson image editing",
// Sec. 2-3, the guidance field being the source gradient): the facial animation's last step, where
// the synthesized mouth-and-jaw patch is blended into the background face video (Xie & Liu 2007,
// Sec. 6). Plain float planes and interleaved 8-bit images; no OpenCV.
//
// Vocabulary:
//   dst          the background frame, which the result equals outside the mask.
//   src          the patch pasted into it (the synthesized mouth), with its mask.
//   mask         src-sized bytes, nonzero = inside. Omega is the set of inside pixels.
//   placement    (x0, y0): src pixel (i, j) lands on dst pixel (x0 + i, y0 + j). The mask's
//                bounding box must lie strictly inside dst (at least one dst pixel on each side),
//                so that every boundary pixel is a dst pixel.
//   boundary     the pixels outside Omega with a 4-neighbour in Omega (Perez's dOmega).
//   guidance     v_pq = src_p - src_q on each pair of 4-neighbours p in Omega, q (Perez's Eq. 11).
//                Where q falls outside src (a mask touching src's edge), src has no gradient to
//                give and dst's is used: v_pq = dst_p - dst_q there, so f_p = dst_p at such a pixel
//                when src = dst (a src equal to dst gives dst back for every mask).
//   solution     f on Omega with, for every p in Omega (Perez's Eq. 7, |N_p| = 4):
//                  4 f_p - sum_{q in N_p, Omega} f_q = sum_{q in N_p, boundary} dst_q + sum_q v_pq.
//                One solve per channel; outside Omega the output is dst, bit for bit.
//
// How it is solved: exactly, by the capacitance-matrix method (Buzbee, Dorr, George & Golub 1971,
// "The direct solution of the discrete Poisson equation on irregular regions") around a fast DST-I
// box solver. With u = f - src the system is the discrete Laplace equation on Omega with u = dst -
// src on the boundary: a membrane spanning the seam's mismatch. u is taken as the potential of
// charges sigma on the boundary pixels, u = L^-1 P' sigma, L the 5-point Laplacian of a box holding
// Omega and its boundary with zero values around it. Asking u = dst - src on the boundary gives
// C sigma = dst - src with C = P L^-1 P' (boundary x boundary), symmetric positive definite,
// computed and Cholesky-factored once per mask. A frame then costs one m x m solve (m boundary
// pixels) and one box solve per channel: a DST-I along one axis (sums for the sparse charges
// forward; back, an FFT of the Numerical Recipes sinft kind, two lines per complex FFT of the box's
// length + 1, only on the lines holding Omega) and tridiagonal solves along the other (Hockney's
// Fourier analysis and cyclic reduction in its simplest form). The axis is x or y, whichever a
// cost model says is cheaper.
//
// Not the usual box shortcut (cv::seamlessClone's): that one solves on the bounding box with the
// src gradient inside the mask and dst's outside it, dst being fixed only on the box's frame. Its
// solution does not stay dst between the mask and the frame, so the pixels inside the mask miss
// Eq. 7 near the seam by grey levels (on bench/bench_poisson.cc's patch, with cv's own 3-pixel
// erosion of the mask on top: 2.6 mean, 8 max), and the pixels outside it change. Here Eq. 7 holds
// to rounding, under 1e-4 grey levels against a sparse direct solve (tests/test_poisson.cc: at
// most 3.5e-5; 9e-5 on a 400 x 300 ellipse), and dst is untouched outside the mask.
//
// Cost, m boundary pixels: set-up O(m^3) (the Cholesky factor, and C^-1 unless
// invert_capacitance is off) plus O(box log box); a frame O(m^2 + box log box) a channel. For video
// keep one PoissonSolver per mask and move the placement freely: nothing in it depends on where
// the patch goes. Figures for a 64 x 48 mouth are in bench/bench_poisson.cc's output.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace chmm {

// One channel of an image, row-major.
struct Plane {
  int width = 0;
  int height = 0;
  std::vector<float> data;  // width * height values

  Plane() = default;
  Plane(int w, int h, float fill = 0.0f);  // throws std::invalid_argument on a negative size
  float& at(int x, int y) { return data[static_cast<size_t>(y) * width + x]; }
  float at(int x, int y) const { return data[static_cast<size_t>(y) * width + x]; }
};

struct PoissonOptions {
  // The box may be padded along the DST's axis by up to this many pixels, to the length a cost
  // model ranks fastest (kissfft is fast on lengths of factors 2, 3, 5; a prime one is 20 times
  // slower). Speed only: the solution does not depend on the box.
  int max_pad = 32;
  // The capacitance matrix holds boundary^2 doubles and its factorisation costs boundary^3 / 3
  // flops: a mask with more boundary pixels than this (4096: 128 MB, and 64 MB for C^-1) is
  // refused rather than allocated. A 64 x 48 ellipse has about 160.
  int max_boundary = 4096;
  // Form C^-1 at set-up (m^3 flops more), so that a frame's charges take one matrix-vector
  // product a channel (in float, see poisson.cc) instead of two triangular solves: a fifth of the
  // time for that step. Worth it from the second frame on; the one-shot functions turn it off.
  bool invert_capacitance = true;

  // Empty when the options are usable, else a one-line reason.
  std::string Validate() const;
};

// Seamless cloning for one mask, reused across frames (and placements). Not thread-safe: Clone uses
// buffers of the solver's own; use one solver per thread.
class PoissonSolver {
 public:
  // mask: width x height bytes, rows mask_stride bytes apart, nonzero = inside. Throws
  // std::invalid_argument on bad options, a null mask, sizes below 1, mask_stride < width, or more
  // boundary pixels than opts.max_boundary. An empty mask is allowed: Clone then copies dst.
  PoissonSolver(const uint8_t* mask, int width, int height, int mask_stride,
                const PoissonOptions& opts = {});
  ~PoissonSolver();
  PoissonSolver(PoissonSolver&&) noexcept;
  PoissonSolver& operator=(PoissonSolver&&) noexcept;
  PoissonSolver(const PoissonSolver&) = delete;
  PoissonSolver& operator=(const PoissonSolver&) = delete;

  int width() const;  // the mask's, which src must have
  int height() const;
  int InsideCount() const;    // |Omega|
  int BoundaryCount() const;  // m, the capacitance matrix's size
  // The mask's bounding box in src coordinates (all 0 for an empty mask).
  int BoxX() const;
  int BoxY() const;
  int BoxWidth() const;
  int BoxHeight() const;
  // True when the mask's bounding box lies strictly inside a dst_w x dst_h frame at (x0, y0).
  bool Fits(int dst_w, int dst_h, int x0, int y0) const;

  // Float planes, one per channel: dst and src planes in equal numbers, dst planes of one size, src
  // planes of the mask's. Returns dst with Omega's pixels replaced by the solution, unrounded.
  // Throws std::invalid_argument on mismatched sizes or a placement that does not fit.
  std::vector<Plane> Clone(const std::vector<Plane>& dst, const std::vector<Plane>& src, int x0,
                           int y0);
  Plane Clone(const Plane& dst, const Plane& src, int x0, int y0);

  // Interleaved 8-bit images of `channels` (1..4) bytes a pixel; strides in bytes. src is the
  // mask's size. out gets dst with Omega's pixels replaced by the solution rounded to nearest and
  // clamped to 0..255. out may be dst itself (then only Omega's pixels are written) but must not
  // overlap it otherwise. Throws std::invalid_argument on null pointers, sizes, strides, channels
  // or a placement that does not fit.
  void Clone(const uint8_t* dst, int dst_w, int dst_h, int dst_stride, const uint8_t* src,
             int src_stride, int channels, int x0, int y0, uint8_t* out, int out_stride);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One-shot forms: a PoissonSolver for `mask` (src_w x src_h bytes, tightly packed) and one Clone.
// Video should keep the solver instead: its set-up is most of a one-shot call's time.
// RGB (3 bytes a pixel) in and out.
void PoissonClone(const uint8_t* dst_rgb, int dst_w, int dst_h, int dst_stride,
                  const uint8_t* src_rgb, int src_w, int src_h, int src_stride, const uint8_t* mask,
                  int x0, int y0, uint8_t* out_rgb, int out_stride,
                  const PoissonOptions& opts = {});
// One channel, unrounded; mask is src.width x src.height bytes.
Plane PoissonCloneFloat(const Plane& dst, const Plane& src, const uint8_t* mask, int x0, int y0,
                        const PoissonOptions& opts = {});

}  // namespace chmm
