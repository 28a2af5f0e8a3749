// Jaw selection (jaw.h): the candidates, the energy-to-opening proportion, the stream's selector
// and the mouth cloned into the chosen lower face.
#include "chmm/jaw.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <utility>

#include "chmm/binio.h"
#include "chmm/poisson.h"

namespace chmm {

namespace {

constexpr char kMagic[8] = {'C', 'H', 'M', 'M', 'J', 'A', 'W', '1'};
constexpr uint32_t kMaxSide = 4096;
constexpr uint32_t kMaxCandidates = 1000;

double Quantile(std::vector<float> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

}  // namespace

bool InsideOutline(const std::vector<double>& xy, double x, double y) {
  const size_t n = xy.size() / 2;
  bool in = false;
  for (size_t i = 0, j = n - 1; i < n; j = i++) {
    const double xi = xy[2 * i], yi = xy[2 * i + 1], xj = xy[2 * j], yj = xy[2 * j + 1];
    if ((yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi) in = !in;
  }
  return in;
}

std::vector<double> ReshapeOutline(const std::vector<double>& xy, double down, double in) {
  const size_t n = xy.size() / 2;
  double cx = 0, cy = 0;
  for (size_t i = 0; i < n; ++i) {
    cx += xy[2 * i];
    cy += xy[2 * i + 1];
  }
  cx /= static_cast<double>(n);
  cy /= static_cast<double>(n);
  std::vector<double> out(xy);
  for (size_t i = 0; i < n; ++i) {
    const double dx = xy[2 * i] - cx, dy = xy[2 * i + 1] - cy;
    const double r = std::hypot(dx, dy);
    if (r < 1e-9) continue;
    const double ny = dy / r;  // 1 straight down
    const double d = ny > 0 ? down * ny * ny - in * (1 - ny * ny) : -in;
    const double f = std::max(0.0, (r + d) / r);
    out[2 * i] = cx + dx * f;
    out[2 * i + 1] = cy + dy * f;
  }
  return out;
}

std::string JawPatchSpec::Validate(int crop_width, int crop_height) const {
  if (width < 3 || height < 3 || width > static_cast<int>(kMaxSide) ||
      height > static_cast<int>(kMaxSide)) {
    return "jaw patch size out of range";
  }
  if (crop_width < 1 || crop_height < 1 || mouth_x < 1 || mouth_y < 1 ||
      mouth_x + crop_width > width - 1 || mouth_y + crop_height > height - 1) {
    return "the " + std::to_string(crop_width) + "x" + std::to_string(crop_height) +
           " mouth crop at (" + std::to_string(mouth_x) + ", " + std::to_string(mouth_y) +
           ") does not lie strictly inside the " + std::to_string(width) + "x" +
           std::to_string(height) + " jaw patch";
  }
  return "";
}

std::vector<float> EnergyAtRate(const std::vector<float>& e, int64_t frames, int factor) {
  if (frames < 0 || factor < 1) throw std::invalid_argument("EnergyAtRate: bad sizes");
  std::vector<float> out(static_cast<size_t>(frames), 0.0f);
  const int64_t n = static_cast<int64_t>(e.size());
  if (n == 0) return out;
  for (int64_t k = 0; k < frames; ++k) {
    const int64_t c = std::min(factor * k, n - 1);
    double sum = 0;
    int count = 0;
    for (int64_t t = std::max<int64_t>(0, c - 2); t <= std::min(n - 1, c + 2); ++t, ++count)
      sum += e[t];
    out[k] = static_cast<float>(sum / count);
  }
  return out;
}

void RelativeToSentence(const std::vector<float>& energy, const std::vector<float>& chin_drop,
                        std::vector<float>* energy_rel, std::vector<float>* opening, float* peak) {
  if (energy.size() != chin_drop.size() || energy.empty()) {
    throw std::invalid_argument("RelativeToSentence: energy and chin drop differ in length");
  }
  const float top = *std::max_element(energy.begin(), energy.end());
  const float closed = static_cast<float>(Quantile(chin_drop, 0.05));
  energy_rel->resize(energy.size());
  opening->resize(energy.size());
  for (size_t i = 0; i < energy.size(); ++i) {
    (*energy_rel)[i] = energy[i] - top;
    (*opening)[i] = chin_drop[i] - closed;
  }
  *peak = top;
}

JawCandidates JawCandidates::Build(const JawPatchSpec& spec, const std::vector<JawSample>& samples,
                                   const JawBuildOptions& opts) {
  const std::string bad = spec.Validate(opts.crop_width, opts.crop_height);
  if (!bad.empty()) throw std::invalid_argument("JawCandidates: " + bad);
  if (opts.candidates < 2) throw std::invalid_argument("JawCandidates: fewer than 2 candidates");
  const size_t patch = size_t(spec.width) * spec.height * 3;

  // The proportion: least squares of the opening on the relative energy, over every sample.
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  std::vector<float> openings;
  for (const JawSample& s : samples) {
    if (!std::isfinite(s.energy_rel) || !std::isfinite(s.opening)) continue;
    n += 1;
    sx += s.energy_rel;
    sy += s.opening;
    sxx += double(s.energy_rel) * s.energy_rel;
    sxy += double(s.energy_rel) * s.opening;
    openings.push_back(s.opening);
  }
  std::vector<size_t> usable;
  for (size_t i = 0; i < samples.size(); ++i) {
    const JawSample& s = samples[i];
    if (s.rgb.size() == patch && s.outline_xy.size() >= 6 && std::isfinite(s.opening) &&
        std::abs(s.angle_rad) <= opts.max_angle_rad) {
      usable.push_back(i);
    }
  }
  if (n < 2 || usable.size() < 2) {
    throw std::invalid_argument("JawCandidates: fewer than 2 near-frontal training frames");
  }
  JawCandidates j;
  j.spec_ = spec;
  j.crop_width_ = opts.crop_width;
  j.crop_height_ = opts.crop_height;
  const double var = sxx - sx * sx / n;
  j.slope_ = var > 1e-12 ? (sxy - sx * sy / n) / var : 0.0;
  j.intercept_ = (sy - j.slope_ * sx) / n;

  // The mask first, from every usable frame: their mean lower-face outline, reaching down to the
  // chin of the widest opening (the 98 % quantile), moved in at the sides and the top so that the
  // seam lies on skin; and the mouth's ellipse. One pixel clear of the patch's edge so that the
  // seam lies inside the patch.
  const size_t points = samples[usable[0]].outline_xy.size();
  std::vector<double> mean_xy(points, 0.0);
  double mean_opening = 0;
  for (size_t i : usable) {
    if (samples[i].outline_xy.size() != points) {
      throw std::invalid_argument("JawCandidates: outlines of different lengths");
    }
    for (size_t p = 0; p < points; ++p) mean_xy[p] += samples[i].outline_xy[p] / usable.size();
    mean_opening += samples[i].opening / static_cast<double>(usable.size());
  }
  const double down = opts.margin_units / opts.face_units_per_pixel,
               in = opts.inset_units / opts.face_units_per_pixel;
  const double lowest =
      std::max(0.0, (Quantile(openings, 0.98) - mean_opening) / opts.face_units_per_pixel);
  const std::vector<double> outline = ReshapeOutline(mean_xy, down + lowest, in);
  j.mask_.assign(size_t(spec.width) * spec.height, 0);
  j.mouth_mask_.assign(j.mask_.size(), 0);
  const double a = opts.crop_width / 2.0 - opts.ellipse_margin,
               b = opts.crop_height / 2.0 - opts.ellipse_margin;
  const double ecx = spec.mouth_x + (opts.crop_width - 1) / 2.0,
               ecy = spec.mouth_y + (opts.crop_height - 1) / 2.0;
  // Another face in the background may be narrower or turned: the seam stays this close to the
  // mouth's centre, well inside any face's cheeks.
  const double half_width = opts.max_half_width_units / opts.face_units_per_pixel;
  std::vector<std::pair<int, int>> inside;  // the mask's pixels
  for (int y = 1; y < spec.height - 1; ++y) {
    for (int x = 1; x < spec.width - 1; ++x) {
      const double dx = (x - ecx) / a, dy = (y - ecy) / b;
      const bool mouth = a > 0 && b > 0 && dx * dx + dy * dy <= 1.0;
      const bool face = mouth || (std::abs(x - ecx) <= half_width && InsideOutline(outline, x, y));
      j.mask_[size_t(y) * spec.width + x] = face ? 255 : 0;
      j.mouth_mask_[size_t(y) * spec.width + x] = mouth ? 255 : 0;
      if (face) inside.emplace_back(x, y);
    }
  }

  // How much of the mask above a frame's own chin its own face covers: a frame whose head is
  // turned shows the training video's background inside the mask, which cloning would paste.
  auto coverage = [&](const JawSample& f) {
    const std::vector<double> own(f.outline_xy.begin(), f.outline_xy.end());
    double chin_y = f.outline_xy[1];  // the outline's lowest point
    for (size_t p = 1; p < f.outline_xy.size(); p += 2)
      chin_y = std::max<double>(chin_y, f.outline_xy[p]);
    int above = 0, covered = 0;
    for (const auto& [x, y] : inside) {
      if (y >= chin_y) continue;
      ++above;
      covered += InsideOutline(own, x, y);
    }
    return above > 0 ? static_cast<double>(covered) / above : 1.0;
  };

  // Candidates at evenly spaced quantiles of the opening: each the usable frame nearest it whose
  // face covers the mask (else, of the nearest few hundred, the one that covers it best).
  std::vector<size_t> chosen;
  for (int c = 0; c < opts.candidates; ++c) {
    const double q = 0.02 + 0.96 * c / (opts.candidates - 1);
    const double target = Quantile(openings, q);
    std::vector<size_t> order = usable;
    std::sort(order.begin(), order.end(), [&](size_t u, size_t v) {
      return std::abs(samples[u].opening - target) < std::abs(samples[v].opening - target);
    });
    size_t best = order[0];
    double best_cover = -1;
    for (size_t k = 0; k < std::min<size_t>(order.size(), 300); ++k) {
      const double cover = coverage(samples[order[k]]);
      if (cover > best_cover) {
        best_cover = cover;
        best = order[k];
      }
      if (cover >= opts.min_coverage) break;
    }
    if (std::find(chosen.begin(), chosen.end(), best) == chosen.end()) chosen.push_back(best);
  }
  std::sort(chosen.begin(), chosen.end(),
            [&](size_t u, size_t v) { return samples[u].opening < samples[v].opening; });
  j.rgb_.reserve(chosen.size() * patch);
  for (size_t i : chosen) {
    j.openings_.push_back(samples[i].opening);
    j.rgb_.insert(j.rgb_.end(), samples[i].rgb.begin(), samples[i].rgb.end());
  }
  j.typical_peak_ = 0.0;  // set by the caller that knows the sentences' peaks
  return j;
}

const uint8_t* JawCandidates::Rgb(int i) const {
  if (i < 0 || i >= size())
    throw std::out_of_range("JawCandidates: no candidate " + std::to_string(i));
  return rgb_.data() + size_t(i) * spec_.width * spec_.height * 3;
}

int JawCandidates::Nearest(double opening) const {
  int best = 0;
  for (int i = 1; i < size(); ++i) {
    if (std::abs(openings_[i] - opening) < std::abs(openings_[best] - opening)) best = i;
  }
  return best;
}

void JawCandidates::set_typical_peak(double peak) { typical_peak_ = peak; }

std::string JawCandidates::Serialize() const {
  std::string s(kMagic, sizeof kMagic);
  for (int v : {spec_.width, spec_.height, spec_.mouth_x, spec_.mouth_y, crop_width_, crop_height_,
                size()}) {
    binio::PutU32(&s, static_cast<uint32_t>(v));
  }
  binio::PutF64(&s, slope_);
  binio::PutF64(&s, intercept_);
  binio::PutF64(&s, typical_peak_);
  binio::PutF32s(&s, openings_.data(), openings_.size());
  s.append(reinterpret_cast<const char*>(mask_.data()), mask_.size());
  s.append(reinterpret_cast<const char*>(mouth_mask_.data()), mouth_mask_.size());
  s.append(reinterpret_cast<const char*>(rgb_.data()), rgb_.size());
  binio::PutU64(&s, binio::Fnv1a64(s.data(), s.size()));
  return s;
}

JawCandidates JawCandidates::Parse(const std::string& bytes, const std::string& name) {
  const size_t head = sizeof kMagic + 7 * 4 + 3 * 8;
  if (bytes.size() < head + 8 || bytes.compare(0, sizeof kMagic, kMagic, sizeof kMagic) != 0) {
    throw std::runtime_error(name + ": not a chmm jaw-candidates file");
  }
  const auto* u = reinterpret_cast<const unsigned char*>(bytes.data());
  if (binio::GetU64(u + bytes.size() - 8) != binio::Fnv1a64(bytes.data(), bytes.size() - 8)) {
    throw std::runtime_error(name + ": checksum mismatch (corrupt or truncated)");
  }
  uint32_t v[7];
  for (int i = 0; i < 7; ++i) v[i] = binio::GetU32(u + 8 + 4 * i);
  JawCandidates j;
  j.spec_ = {static_cast<int>(v[0]), static_cast<int>(v[1]), static_cast<int>(v[2]),
             static_cast<int>(v[3])};
  if (v[0] > kMaxSide || v[1] > kMaxSide || v[4] > kMaxSide || v[5] > kMaxSide || v[6] < 1 ||
      v[6] > kMaxCandidates) {
    throw std::runtime_error(name + ": bad sizes");
  }
  j.crop_width_ = static_cast<int>(v[4]);
  j.crop_height_ = static_cast<int>(v[5]);
  const std::string bad = j.spec_.Validate(j.crop_width_, j.crop_height_);
  if (!bad.empty()) throw std::runtime_error(name + ": " + bad);
  const size_t count = v[6], px = size_t(v[0]) * v[1];
  if (bytes.size() != head + 4 * count + 2 * px + count * px * 3 + 8) {
    throw std::runtime_error(name + ": wrong size");
  }
  const unsigned char* p = u + 8 + 28;
  j.slope_ = binio::GetF64(p);
  j.intercept_ = binio::GetF64(p + 8);
  j.typical_peak_ = binio::GetF64(p + 16);
  p += 24;
  j.openings_.resize(count);
  binio::GetF32s(p, j.openings_.data(), count);
  p += 4 * count;
  j.mask_.assign(p, p + px);
  p += px;
  j.mouth_mask_.assign(p, p + px);
  p += px;
  j.rgb_.assign(p, p + count * px * 3);
  if (!std::isfinite(j.slope_) || !std::isfinite(j.intercept_) || !std::isfinite(j.typical_peak_)) {
    throw std::runtime_error(name + ": non-finite values");
  }
  for (float o : j.openings_) {
    if (!std::isfinite(o)) throw std::runtime_error(name + ": non-finite values");
  }
  return j;
}

JawSelector::JawSelector(const JawCandidates& jaw, double decay_per_frame)
    : jaw_(jaw), decay_(decay_per_frame), peak_(jaw.typical_peak()) {
  if (jaw.empty()) throw std::invalid_argument("JawSelector: no jaw candidates");
}

int JawSelector::Next(double energy) {
  if (!std::isfinite(energy)) return jaw_.Nearest(jaw_.PredictOpening(-1e9));
  // A louder voice lifts the peak at once; a quieter one lowers it slowly, never below what a
  // sentence's peak is in training minus 20 (a very quiet input still opens the jaw).
  peak_ = std::max(energy, std::max(peak_ - decay_, jaw_.typical_peak() - 20.0));
  return jaw_.Nearest(jaw_.PredictOpening(energy - peak_));
}

void JawSelector::Reset() { peak_ = jaw_.typical_peak(); }

struct JawCompositor::Impl {
  const JawCandidates& jaw;
  PoissonSolver solver;
  std::vector<uint8_t> patch;
  explicit Impl(const JawCandidates& j)
      : jaw(j),
        solver(j.mouth_mask().data() + size_t(j.spec().mouth_y) * j.spec().width + j.spec().mouth_x,
               j.CropWidth(), j.CropHeight(), j.spec().width) {}
};

JawCompositor::JawCompositor(const JawCandidates& jaw) {
  if (jaw.empty()) throw std::invalid_argument("JawCompositor: no jaw candidates");
  impl_ = new Impl(jaw);
}

JawCompositor::~JawCompositor() { delete impl_; }

void JawCompositor::Compose(int candidate, const uint8_t* mouth, uint8_t* out, int out_stride) {
  const JawPatchSpec& s = impl_->jaw.spec();
  const int cw = impl_->jaw.CropWidth();
  if (!mouth || !out || out_stride < 4 * s.width) {
    throw std::invalid_argument("JawCompositor: bad buffers");
  }
  const uint8_t* jaw = impl_->jaw.Rgb(candidate);
  impl_->patch.resize(size_t(s.width) * s.height * 3);
  impl_->solver.Clone(jaw, s.width, s.height, s.width * 3, mouth, cw * 3, 3, s.mouth_x, s.mouth_y,
                      impl_->patch.data(), s.width * 3);
  const std::vector<uint8_t>& mask = impl_->jaw.mask();
  for (int y = 0; y < s.height; ++y) {
    const uint8_t* p = impl_->patch.data() + size_t(y) * s.width * 3;
    uint8_t* o = out + size_t(y) * out_stride;
    for (int x = 0; x < s.width; ++x) {
      o[4 * x] = p[3 * x];
      o[4 * x + 1] = p[3 * x + 1];
      o[4 * x + 2] = p[3 * x + 2];
      o[4 * x + 3] = mask[size_t(y) * s.width + x];
    }
  }
}

}  // namespace chmm
