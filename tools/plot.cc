#include "plot.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <system_error>

namespace chmm::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickScale = 0.4, kLabelScale = 0.45, kTitleScale = 0.55;
constexpr int kPad = 8;      // between the image's edge, texts and the plot
constexpr int kTickLen = 4;  // tick marks, outside the axes
constexpr int kTickGap = 4;  // tick mark to its label
constexpr int kSwatch = 24;  // the legend's line sample
constexpr int kLineWidth = 2;
constexpr int kDotRadius = 3;  // a finite point with no finite neighbour
constexpr int kShift = 3;      // sub-pixel bits of the coordinates given to cv::line
constexpr double kDash = 7.0, kGap = 5.0;
const cv::Scalar kWhite(255, 255, 255), kText(0, 0, 0), kAxes(0, 0, 0), kGrid(225, 225, 225);

struct Text {
  int width = 0, height = 0, baseline = 0;
};

Text Measure(const std::string& s, double scale, int thickness = 1) {
  Text t;
  if (s.empty()) return t;
  const cv::Size sz = cv::getTextSize(s, kFont, scale, thickness, &t.baseline);
  t.width = sz.width;
  t.height = sz.height;
  return t;
}

void Put(cv::Mat& img, const std::string& s, cv::Point origin, double scale, int thickness = 1) {
  if (!s.empty()) cv::putText(img, s, origin, kFont, scale, kText, thickness, cv::LINE_AA);
}

// `src` onto `dst` with its top left at (x, y), whatever part falls inside.
void Blit(const cv::Mat& src, cv::Mat& dst, int x, int y) {
  const cv::Rect to = cv::Rect(x, y, src.cols, src.rows) & cv::Rect(0, 0, dst.cols, dst.rows);
  if (to.empty()) return;
  src(cv::Rect(to.x - x, to.y - y, to.width, to.height)).copyTo(dst(to));
}

// Scale a range that is a single value out to something drawable.
void Widen(double& lo, double& hi) {
  if (lo != hi) return;
  const double d = lo == 0.0 ? 1.0 : std::abs(lo) * 0.1;
  lo -= d;
  hi += d;
}

// Draws connected segments, solid or dashed, the dash pattern running on across joints.
class Pen {
 public:
  Pen(cv::Mat& img, cv::Scalar colour, bool dashed) : img_(img), colour_(colour), dashed_(dashed) {}

  void Segment(cv::Point2d a, cv::Point2d b) {
    if (!dashed_) return Solid(a, b);
    const double len = cv::norm(b - a);
    if (len <= 0.0) return;
    // Steps of at least 1e-6 px, so that rounding can never stall the walk along the segment.
    constexpr double kMinStep = 1e-6;
    double t = 0.0;
    while (t < len) {
      const bool ink = phase_ < kDash - kMinStep;
      const double room = ink ? kDash - phase_ : kDash + kGap - phase_;
      const double step = std::min(len - t, std::max(room, kMinStep));
      if (ink) Solid(a + (b - a) * (t / len), a + (b - a) * ((t + step) / len));
      t += step;
      phase_ += step;
      if (phase_ >= kDash + kGap - kMinStep) phase_ = 0.0;
    }
  }

  void Dot(cv::Point2d p) {
    cv::circle(img_, Fixed(p), kDotRadius << kShift, colour_, cv::FILLED, cv::LINE_AA, kShift);
  }

  void Break() { phase_ = 0.0; }

 private:
  static cv::Point Fixed(cv::Point2d p) {
    // Clamped well inside int range: the data lies in the plot, this only guards the arithmetic.
    const double s = 1 << kShift, lim = 1e6;
    return cv::Point(static_cast<int>(std::lround(std::clamp(p.x, -lim, lim) * s)),
                     static_cast<int>(std::lround(std::clamp(p.y, -lim, lim) * s)));
  }

  void Solid(cv::Point2d a, cv::Point2d b) {
    cv::line(img_, Fixed(a), Fixed(b), colour_, kLineWidth, cv::LINE_AA, kShift);
  }

  cv::Mat& img_;
  cv::Scalar colour_;
  bool dashed_;
  double phase_ = 0.0;
};

size_t PointCount(const Series& s) {
  return s.x.empty() ? s.y.size() : std::min(s.x.size(), s.y.size());
}

double XAt(const Series& s, size_t i) { return s.x.empty() ? static_cast<double>(i) : s.x[i]; }

}  // namespace

std::vector<double> NiceTicks(double lo, double hi, int target) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return {};
  if (lo > hi) std::swap(lo, hi);
  target = std::max(target, 2);
  Widen(lo, hi);
  const double raw = (hi - lo) / (target - 1);
  if (!std::isfinite(raw) || !(raw > 0.0)) return {};
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  // The step of 1, 2, 5 or 10 x mag nearest the raw step (on a log scale).
  double step = mag, best = std::numeric_limits<double>::infinity();
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    const double d = std::abs(std::log(raw / (m * mag)));
    if (d < best) best = d, step = m * mag;
  }
  const double first = std::floor(lo / step + 1e-9), last = std::ceil(hi / step - 1e-9);
  if (!std::isfinite(first) || !std::isfinite(last) || last - first > 1000) return {};
  std::vector<double> ticks;
  for (double i = first; i <= last; i += 1.0) {
    double v = i * step;
    if (std::abs(v) < step * 1e-9) v = 0.0;
    ticks.push_back(v);
  }
  return ticks;
}

std::string FormatTick(double value, double step) {
  char buf[64];
  step = std::abs(step);
  if (!std::isfinite(value)) return value != value ? "nan" : value > 0 ? "inf" : "-inf";
  if (step > 0 && std::abs(value) < step * 1e-9) value = 0.0;
  const double mag = std::max(std::abs(value), step);
  if (!std::isfinite(step) || step == 0.0 || mag >= 1e7 || step < 1e-5) {
    // Significant digits enough to tell neighbouring ticks apart.
    int digits = 6;
    if (std::isfinite(step) && step > 0 && value != 0.0) {
      digits =
          std::clamp(static_cast<int>(std::ceil(std::log10(std::abs(value) / step))) + 1, 1, 15);
    }
    std::snprintf(buf, sizeof buf, "%.*g", digits, value);
  } else {
    int decimals = 0;
    for (double scaled = step; decimals < 10; ++decimals, scaled *= 10.0) {
      if (std::abs(scaled - std::round(scaled)) < 1e-6 * std::max(1.0, scaled)) break;
    }
    std::snprintf(buf, sizeof buf, "%.*f", decimals, value);
  }
  std::string s = buf;
  if (s.size() > 1 && s[0] == '-' && s.find_first_not_of("0.", 1) == std::string::npos)
    s.erase(0, 1);
  return s;
}

cv::Scalar PaletteColour(size_t i) {
  // Tableau 10 (matplotlib's default cycle), as BGR.
  static const cv::Scalar kPalette[] = {
      {180, 119, 31}, {14, 127, 255},  {44, 160, 44},   {40, 39, 214},  {189, 103, 148},
      {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23},
  };
  return kPalette[i % (sizeof kPalette / sizeof kPalette[0])];
}

cv::Mat Render(const Figure& fig, cv::Rect* plot_area) {
  if (fig.width < 1 || fig.height < 1) {
    throw std::invalid_argument("plot: figure size " + std::to_string(fig.width) + "x" +
                                std::to_string(fig.height));
  }
  cv::Mat img(fig.height, fig.width, CV_8UC3, kWhite);

  // The data's extent over the finite points.
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  for (const Series& s : fig.series) {
    for (size_t i = 0, n = PointCount(s); i < n; ++i) {
      const double x = XAt(s, i), y = s.y[i];
      if (!std::isfinite(x) || !std::isfinite(y)) continue;
      xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y),
      yhi = std::max(yhi, y);
    }
  }
  if (xlo > xhi) xlo = 0.0, xhi = 1.0, ylo = 0.0, yhi = 1.0;
  Widen(xlo, xhi);
  std::vector<double> yticks = NiceTicks(ylo, yhi, 5);
  if (yticks.size() >= 2) {
    ylo = yticks.front(), yhi = yticks.back();
  } else {
    Widen(ylo, yhi);
  }
  std::vector<double> xticks;
  // The x axis ends at the data, not at ticks: ask for one more so that about 5 fall inside.
  for (double t : NiceTicks(xlo, xhi, 6)) {
    const double eps = (xhi - xlo) * 1e-9;
    if (t >= xlo - eps && t <= xhi + eps) xticks.push_back(t);
  }
  const double xstep = xticks.size() >= 2 ? xticks[1] - xticks[0] : xhi - xlo;
  const double ystep = yticks.size() >= 2 ? yticks[1] - yticks[0] : yhi - ylo;
  std::vector<std::string> xlabels, ylabels;
  for (double t : xticks) xlabels.push_back(FormatTick(t, xstep));
  for (double t : yticks) ylabels.push_back(FormatTick(t, ystep));

  // Margins around the plot.
  const Text digit = Measure("0", kTickScale);
  int ytick_w = 0;
  for (const std::string& l : ylabels) ytick_w = std::max(ytick_w, Measure(l, kTickScale).width);
  const Text ylabel = Measure(fig.y_label, kLabelScale), xlabel = Measure(fig.x_label, kLabelScale);
  const Text title = Measure(fig.title, kTitleScale);
  const int left = kPad + (fig.y_label.empty() ? 0 : ylabel.height + ylabel.baseline + kPad) +
                   ytick_w + kTickGap + kTickLen;
  const int last_xtick_w = xlabels.empty() ? 0 : Measure(xlabels.back(), kTickScale).width;
  const int right = std::max(2 * kPad, last_xtick_w / 2 + 4);
  const int bottom = kTickLen + kTickGap + digit.height + digit.baseline +
                     (fig.x_label.empty() ? 0 : kPad + xlabel.height + xlabel.baseline) + kPad;

  // The legend: rows of (swatch, label) items, wrapped to the plot's width.
  struct Item {
    size_t series;
    int x, row;
  };
  std::vector<Item> items;
  const Text legend_text = Measure("Ag", kTickScale);
  const int row_h = legend_text.height + legend_text.baseline + 4;
  int rows = 0;
  {
    const int avail = std::max(1, fig.width - left - right);
    int x = 0;
    for (size_t i = 0; i < fig.series.size(); ++i) {
      if (fig.series[i].label.empty()) continue;
      const int w = kSwatch + 6 + Measure(fig.series[i].label, kTickScale).width;
      if (rows == 0 || (x > 0 && x + w > avail)) ++rows, x = 0;
      items.push_back({i, x, rows - 1});
      x += w + 16;
    }
  }
  int top = kPad;
  const int title_baseline = top + title.height;
  if (!fig.title.empty()) top += title.height + title.baseline + kPad;
  const int legend_top = top;
  if (rows > 0) top += rows * row_h + 4;
  top = std::max(top, kPad + digit.height / 2 + 1);

  cv::Rect area(left, top, std::max(1, fig.width - left - right),
                std::max(1, fig.height - top - bottom));
  area &= cv::Rect(0, 0, fig.width, fig.height);
  if (area.empty()) area = cv::Rect(0, 0, fig.width, fig.height);
  if (plot_area) *plot_area = area;

  const auto px = [&](double x) { return area.x + (x - xlo) / (xhi - xlo) * (area.width - 1); };
  const auto py = [&](double y) {
    return area.y + area.height - 1 - (y - ylo) / (yhi - ylo) * (area.height - 1);
  };

  // Grid, then the lines, then the axes over them.
  for (double t : xticks) {
    const int x = static_cast<int>(std::lround(px(t)));
    cv::line(img, {x, area.y}, {x, area.y + area.height - 1}, kGrid, 1);
  }
  for (double t : yticks) {
    const int y = static_cast<int>(std::lround(py(t)));
    cv::line(img, {area.x, y}, {area.x + area.width - 1, y}, kGrid, 1);
  }

  // The lines drawn into the plot's rectangle alone, clipped to it.
  cv::Mat inside = img(area);
  for (size_t k = 0; k < fig.series.size(); ++k) {
    const Series& s = fig.series[k];
    Pen pen(inside, PaletteColour(k), s.dashed);
    const size_t n = PointCount(s);
    const auto finite = [&](size_t i) {
      return i < n && std::isfinite(XAt(s, i)) && std::isfinite(s.y[i]);
    };
    const auto at = [&](size_t i) {
      return cv::Point2d(px(XAt(s, i)) - area.x, py(s.y[i]) - area.y);
    };
    for (size_t i = 0; i < n; ++i) {
      if (!finite(i)) {
        pen.Break();
        continue;
      }
      const bool prev = i > 0 && finite(i - 1), next = finite(i + 1);
      if (next) pen.Segment(at(i), at(i + 1));
      if (!prev && !next) pen.Dot(at(i));  // a point alone between gaps
    }
  }

  cv::rectangle(img, area, kAxes, 1);
  for (size_t i = 0; i < xticks.size(); ++i) {
    const int x = static_cast<int>(std::lround(px(xticks[i])));
    const int y0 = area.y + area.height - 1;
    cv::line(img, {x, y0}, {x, y0 + kTickLen}, kAxes, 1);
    const Text t = Measure(xlabels[i], kTickScale);
    Put(img, xlabels[i], {x - t.width / 2, y0 + kTickLen + kTickGap + t.height}, kTickScale);
  }
  for (size_t i = 0; i < yticks.size(); ++i) {
    const int y = static_cast<int>(std::lround(py(yticks[i])));
    cv::line(img, {area.x - kTickLen, y}, {area.x, y}, kAxes, 1);
    const Text t = Measure(ylabels[i], kTickScale);
    Put(img, ylabels[i], {area.x - kTickLen - kTickGap - t.width, y + t.height / 2}, kTickScale);
  }

  // Texts: the title over the plot's middle, the axis labels beside their axes.
  if (!fig.title.empty()) {
    const int x = std::max(kPad, area.x + (area.width - title.width) / 2);
    Put(img, fig.title, {x, title_baseline}, kTitleScale);
  }
  if (!fig.x_label.empty()) {
    const int x = std::max(kPad, area.x + (area.width - xlabel.width) / 2);
    Put(img, fig.x_label, {x, fig.height - kPad - xlabel.baseline}, kLabelScale);
  }
  if (!fig.y_label.empty()) {
    cv::Mat text(ylabel.height + ylabel.baseline + 2, ylabel.width + 2, CV_8UC3, kWhite);
    Put(text, fig.y_label, {1, 1 + ylabel.height}, kLabelScale);
    cv::rotate(text, text, cv::ROTATE_90_COUNTERCLOCKWISE);
    Blit(text, img, kPad - 1, area.y + (area.height - text.rows) / 2);
  }
  for (const Item& it : items) {
    const Series& s = fig.series[it.series];
    const int x = area.x + it.x, y = legend_top + it.row * row_h;
    const double mid = y + row_h / 2.0 - 1;
    Pen pen(img, PaletteColour(it.series), s.dashed);
    pen.Segment({static_cast<double>(x), mid}, {static_cast<double>(x + kSwatch), mid});
    Put(img, s.label, {x + kSwatch + 6, y + legend_text.height + 1}, kTickScale);
  }
  return img;
}

namespace {

void WriteImage(const cv::Mat& img, const std::string& path) {
  const std::string tmp = path + ".tmp.png";
  bool ok = false;
  try {
    ok = cv::imwrite(tmp, img);
  } catch (const cv::Exception&) {
    ok = false;
  }
  std::error_code ec;
  if (ok) std::filesystem::rename(tmp, path, ec);
  if (!ok || ec) {
    std::filesystem::remove(tmp, ec);
    throw std::runtime_error(path + ": cannot write");
  }
}

}  // namespace

void WritePng(const Figure& fig, const std::string& path) { WriteImage(Render(fig), path); }

void WritePngStack(const std::vector<Figure>& figs, const std::string& path) {
  if (figs.empty()) throw std::invalid_argument(path + ": no figures to stack");
  std::vector<cv::Mat> panels;
  int width = 0;
  for (const Figure& f : figs) {
    panels.push_back(Render(f));
    width = std::max(width, panels.back().cols);
  }
  for (cv::Mat& p : panels) {
    if (p.cols < width) {
      cv::copyMakeBorder(p, p, 0, 0, 0, width - p.cols, cv::BORDER_CONSTANT, kWhite);
    }
  }
  cv::Mat stack;
  cv::vconcat(panels, stack);
  WriteImage(stack, path);
}

}  // namespace chmm::plot
