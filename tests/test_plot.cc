// The tools' line plots (tools/plot.h): image size, each series in its palette colour inside the
// axes and in the legend, dashes, lines broken at NaN/Inf, constant and empty figures, the PNG
// files (round trip, stacks, write errors), and the nice ticks and their labels.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <stdlib.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "plot.h"

namespace chmm::plot {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// A scratch directory for this process, removed at exit (the plot library needs nothing of libchmm,
// so neither does its test).
const std::string& TempDir() {
  struct Dir {
    std::string path;
    Dir() {
      const char* base = std::getenv("TMPDIR");
      std::string tmpl = std::string(base && *base ? base : "/tmp") + "/chmm-test-plot-XXXXXX";
      if (!mkdtemp(tmpl.data())) throw std::runtime_error(tmpl + ": cannot create");
      path = tmpl;
    }
    ~Dir() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  };
  static const Dir dir;
  return dir.path;
}

// Pixels of exactly `colour` inside `r` (clipped to the image).
int CountColour(const cv::Mat& img, const cv::Scalar& colour, cv::Rect r) {
  r &= cv::Rect(0, 0, img.cols, img.rows);
  const cv::Vec3b c(static_cast<uint8_t>(colour[0]), static_cast<uint8_t>(colour[1]),
                    static_cast<uint8_t>(colour[2]));
  int n = 0;
  for (int y = r.y; y < r.y + r.height; ++y) {
    for (int x = r.x; x < r.x + r.width; ++x) n += img.at<cv::Vec3b>(y, x) == c;
  }
  return n;
}

int CountColour(const cv::Mat& img, const cv::Scalar& colour) {
  return CountColour(img, colour, cv::Rect(0, 0, img.cols, img.rows));
}

// Pixels that are not white inside `r`.
int CountInk(const cv::Mat& img, cv::Rect r) {
  r &= cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = r.y; y < r.y + r.height; ++y) {
    for (int x = r.x; x < r.x + r.width; ++x)
      n += img.at<cv::Vec3b>(y, x) != cv::Vec3b(255, 255, 255);
  }
  return n;
}

Series Line(const std::string& label, std::vector<double> y) {
  Series s;
  s.label = label;
  s.y = std::move(y);
  return s;
}

std::vector<double> Sine(int n, double phase = 0.0) {
  std::vector<double> y(n);
  for (int i = 0; i < n; ++i) y[i] = std::sin(i * 0.1 + phase);
  return y;
}

TEST(Plot, RendersTheRequestedSize) {
  Figure fig;
  fig.series.push_back(Line("a", Sine(50)));
  cv::Mat img = Render(fig);
  EXPECT_EQ(img.cols, 900);
  EXPECT_EQ(img.rows, 360);
  EXPECT_EQ(img.type(), CV_8UC3);

  fig.width = 413;
  fig.height = 197;
  cv::Rect area;
  img = Render(fig, &area);
  EXPECT_EQ(img.cols, 413);
  EXPECT_EQ(img.rows, 197);
  EXPECT_GT(area.width, 300);
  EXPECT_GT(area.height, 100);
  EXPECT_EQ(area & cv::Rect(0, 0, img.cols, img.rows), area);

  fig.width = 0;
  EXPECT_THROW(Render(fig), std::invalid_argument);
}

TEST(Plot, TinyFiguresDoNotCrash) {
  Figure fig;
  fig.title = "a title far too long for the image";
  fig.x_label = "x";
  fig.y_label = "y";
  fig.series.push_back(Line("a long legend label", Sine(20)));
  for (int w : {1, 5, 30}) {
    for (int h : {1, 5, 30}) {
      fig.width = w, fig.height = h;
      const cv::Mat img = Render(fig);
      EXPECT_EQ(img.cols, w);
      EXPECT_EQ(img.rows, h);
    }
  }
}

TEST(Plot, EachSeriesInItsColourInsideTheAxes) {
  Figure fig;
  fig.title = "two lines";
  fig.series.push_back(Line("sin", Sine(200)));
  fig.series.push_back(Line("cos", Sine(200, 1.5707963)));
  cv::Rect area;
  const cv::Mat img = Render(fig, &area);
  // Each line crosses the plot's width: at least that many pixels of its exact colour.
  EXPECT_GT(CountColour(img, PaletteColour(0), area), area.width);
  EXPECT_GT(CountColour(img, PaletteColour(1), area), area.width);
  // No third series, no third colour.
  EXPECT_EQ(CountColour(img, PaletteColour(2)), 0);
  EXPECT_NE(PaletteColour(0), PaletteColour(1));
  // The legend sits above the plot, with a swatch in each colour.
  const cv::Rect above(0, 0, img.cols, area.y);
  EXPECT_GT(CountColour(img, PaletteColour(0), above), 10);
  EXPECT_GT(CountColour(img, PaletteColour(1), above), 10);
}

TEST(Plot, PaletteColoursAreDistinct) {
  for (size_t i = 0; i < 10; ++i) {
    for (size_t j = i + 1; j < 10; ++j)
      EXPECT_NE(PaletteColour(i), PaletteColour(j)) << i << " " << j;
  }
  EXPECT_EQ(PaletteColour(10), PaletteColour(0));
}

TEST(Plot, UnlabelledSeriesStayOutOfTheLegend) {
  Figure fig;
  fig.series.push_back(Line("", Sine(100)));
  cv::Rect area;
  const cv::Mat img = Render(fig, &area);
  EXPECT_GT(CountColour(img, PaletteColour(0), area), area.width);
  EXPECT_EQ(CountColour(img, PaletteColour(0), cv::Rect(0, 0, img.cols, area.y)), 0);
}

TEST(Plot, DashedLinesHaveGaps) {
  Figure solid;
  solid.series.push_back(Line("", {0.0, 1.0}));
  Figure dashed = solid;
  dashed.series[0].dashed = true;
  cv::Rect area;
  const cv::Mat a = Render(solid, &area), b = Render(dashed);
  const int ns = CountColour(a, PaletteColour(0), area),
            nd = CountColour(b, PaletteColour(0), area);
  EXPECT_GT(nd, ns / 4);
  EXPECT_LT(nd, ns * 3 / 4);
}

TEST(Plot, ExplicitXPositionsThePoints) {
  // y = 1 from x = 10 to 20, on an axis from 0 to 20 fixed by a second series: the line covers
  // only the right half of the plot.
  Figure fig;
  Series s;
  s.x = {10, 20};
  s.y = {1, 1};
  Series t;
  t.x = {0, 20};
  t.y = {0, 0};
  fig.series = {s, t};
  cv::Rect area;
  const cv::Mat img = Render(fig, &area);
  const int half = area.width / 2;
  EXPECT_EQ(CountColour(img, PaletteColour(0), cv::Rect(area.x, area.y, half - 3, area.height)), 0);
  EXPECT_GT(CountColour(img, PaletteColour(0), cv::Rect(area.x + half, area.y, half, area.height)),
            half / 2);
}

TEST(Plot, NaNAndInfBreakTheLine) {
  // A flat line over x = 0..100 with no finite point from 40 to 60.
  Figure fig;
  Series s;
  s.label = "gappy";
  for (int i = 0; i <= 100; ++i) {
    s.x.push_back(i);
    s.y.push_back(i >= 40 && i <= 50 ? kNaN : i > 50 && i <= 60 ? kInf : 1.0);
  }
  s.x[55] = kNaN;
  fig.series.push_back(s);
  cv::Rect area;
  cv::Mat img;
  ASSERT_NO_THROW(img = Render(fig, &area));
  const auto column = [&](double x) {
    return static_cast<int>(std::lround(area.x + x / 100.0 * (area.width - 1)));
  };
  const cv::Scalar c = PaletteColour(0);
  const int gap0 = column(39) + 3, gap1 = column(61) - 3;
  ASSERT_GT(gap1, gap0);
  EXPECT_EQ(CountColour(img, c, cv::Rect(gap0, area.y, gap1 - gap0, area.height)), 0);
  EXPECT_GT(CountColour(img, c, cv::Rect(area.x, area.y, column(39) - area.x, area.height)),
            column(39) - area.x - 4);
  EXPECT_GT(
      CountColour(img, c,
                  cv::Rect(column(61), area.y, area.x + area.width - column(61), area.height)),
      area.x + area.width - column(61) - 4);
}

TEST(Plot, IsolatedPointsAreDrawn) {
  Figure fig;
  fig.series.push_back(Line("", {kNaN, 1.0, kNaN, 2.0, kNaN}));
  cv::Rect area;
  const cv::Mat img = Render(fig, &area);
  EXPECT_GT(CountColour(img, PaletteColour(0), area), 4);
}

TEST(Plot, AllNonFiniteIsLikeEmpty) {
  Figure fig;
  fig.series.push_back(Line("nothing", {kNaN, kInf, -kInf}));
  cv::Rect area;
  const cv::Mat img = Render(fig, &area);
  EXPECT_EQ(CountColour(img, PaletteColour(0), area), 0);
}

TEST(Plot, ConstantSeriesSitsInTheMiddle) {
  for (double v : {0.0, 3.0, -250.0, 1e-12}) {
    Figure fig;
    fig.series.push_back(Line("", std::vector<double>(30, v)));
    cv::Rect area;
    const cv::Mat img = Render(fig, &area);
    const cv::Vec3b c(static_cast<uint8_t>(PaletteColour(0)[0]),
                      static_cast<uint8_t>(PaletteColour(0)[1]),
                      static_cast<uint8_t>(PaletteColour(0)[2]));
    double rows = 0, n = 0;
    for (int y = area.y; y < area.y + area.height; ++y) {
      for (int x = area.x; x < area.x + area.width; ++x) {
        if (img.at<cv::Vec3b>(y, x) == c) rows += y, ++n;
      }
    }
    ASSERT_GT(n, area.width / 2) << v;
    const double mid = area.y + (area.height - 1) / 2.0;
    EXPECT_NEAR(rows / n, mid, area.height * 0.2) << v;
  }
}

TEST(Plot, EmptyFigureDrawsTheAxes) {
  Figure fig;
  fig.title = "empty";
  fig.x_label = "time (s)";
  fig.y_label = "value";
  cv::Rect area;
  cv::Mat img;
  ASSERT_NO_THROW(img = Render(fig, &area));
  ASSERT_FALSE(area.empty());
  // The box around the plot is black, its inside white except the grid.
  const cv::Vec3b black(0, 0, 0);
  EXPECT_EQ(img.at<cv::Vec3b>(area.y, area.x), black);
  EXPECT_EQ(img.at<cv::Vec3b>(area.y + area.height - 1, area.x + area.width - 1), black);
  EXPECT_EQ(img.at<cv::Vec3b>(area.y + area.height / 2, area.x), black);
  // Tick labels left of and below the axes, the title above, the y label at the far left.
  EXPECT_GT(CountInk(img, cv::Rect(0, area.y, area.x - 5, area.height)), 50);
  EXPECT_GT(CountInk(img, cv::Rect(area.x, area.y + area.height + 5, area.width, 30)), 50);
  EXPECT_GT(CountInk(img, cv::Rect(0, 0, img.cols, area.y - 2)), 20);
  EXPECT_GT(CountInk(img, cv::Rect(0, area.y, 20, area.height)), 20);
}

TEST(Plot, TitleAndLabelsNeedRoom) {
  Figure bare;
  bare.series.push_back(Line("", Sine(40)));
  Figure full = bare;
  full.title = "title";
  full.x_label = "x";
  full.y_label = "y";
  cv::Rect a, b;
  Render(bare, &a);
  Render(full, &b);
  EXPECT_GT(b.y, a.y);
  EXPECT_GT(b.x, a.x);
  EXPECT_LT(b.y + b.height, a.y + a.height);
}

TEST(Plot, WritePngRoundTrips) {
  Figure fig;
  fig.title = "round trip";
  fig.series.push_back(Line("a", Sine(80)));
  fig.series.push_back(Line("b", Sine(80, 1.0)));
  fig.series.back().dashed = true;
  const std::string path = TempDir() + "/plot.png";
  WritePng(fig, path);
  const cv::Mat read = cv::imread(path, cv::IMREAD_COLOR);
  ASSERT_FALSE(read.empty());
  const cv::Mat img = Render(fig);
  ASSERT_EQ(read.size(), img.size());
  EXPECT_EQ(cv::norm(read, img, cv::NORM_INF), 0.0);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp.png"));
}

TEST(Plot, WritePngStackStacksThePanels) {
  Figure a, b;
  a.width = 400, a.height = 200;
  b.width = 500, b.height = 300;
  a.series.push_back(Line("a", Sine(30)));
  b.series.push_back(Line("b", Sine(30, 2.0)));
  const std::string path = TempDir() + "/stack.png";
  WritePngStack({a, b}, path);
  const cv::Mat read = cv::imread(path, cv::IMREAD_COLOR);
  ASSERT_FALSE(read.empty());
  EXPECT_EQ(read.cols, 500);
  EXPECT_EQ(read.rows, 500);
  // The top panel as rendered, padded white on the right.
  EXPECT_EQ(cv::norm(read(cv::Rect(0, 0, 400, 200)), Render(a), cv::NORM_INF), 0.0);
  EXPECT_EQ(CountInk(read, cv::Rect(400, 0, 100, 200)), 0);
  EXPECT_EQ(cv::norm(read(cv::Rect(0, 200, 500, 300)), Render(b), cv::NORM_INF), 0.0);

  EXPECT_THROW(WritePngStack({}, path), std::invalid_argument);
}

TEST(Plot, UnwritablePathThrowsNamingIt) {
  Figure fig;
  fig.series.push_back(Line("a", Sine(10)));
  const std::string missing = TempDir() + "/no/such/dir/plot.png";
  try {
    WritePng(fig, missing);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), missing + ": cannot write");
  }
  // A directory in the way: the temporary is written but cannot replace it, and is removed.
  const std::string dir = TempDir() + "/a-directory";
  std::filesystem::create_directories(dir + "/inside");
  try {
    WritePngStack({fig}, dir);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(dir), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(dir + ".tmp.png"));
  EXPECT_TRUE(std::filesystem::is_directory(dir + "/inside"));
}

void ExpectTicks(const std::vector<double>& got, const std::vector<double>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], 1e-12) << i;
}

TEST(NiceTicks, KnownRanges) {
  ExpectTicks(NiceTicks(0, 1, 5), {0, 0.2, 0.4, 0.6, 0.8, 1.0});
  ExpectTicks(NiceTicks(-3.7, 12.2, 5), {-5, 0, 5, 10, 15});
  ExpectTicks(NiceTicks(0, 100, 5), {0, 20, 40, 60, 80, 100});
  ExpectTicks(NiceTicks(1, 0, 5), {0, 0.2, 0.4, 0.6, 0.8, 1.0});  // swapped
  ExpectTicks(NiceTicks(0, 1, 11), {0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0});
  ExpectTicks(NiceTicks(-0.013, 0.021, 5), {-0.02, -0.01, 0, 0.01, 0.02, 0.03});
  EXPECT_EQ(NiceTicks(0, 1, 5)[0], 0.0);
  EXPECT_FALSE(std::signbit(NiceTicks(-1, 1, 5)[2]));  // 0, not -0
}

TEST(NiceTicks, DegenerateRanges) {
  EXPECT_TRUE(NiceTicks(kNaN, 1, 5).empty());
  EXPECT_TRUE(NiceTicks(0, kInf, 5).empty());
  EXPECT_TRUE(NiceTicks(-kInf, kInf, 5).empty());
  for (double v : {0.0, 3.0, -250.0, 1e-12, 1e12}) {
    const std::vector<double> t = NiceTicks(v, v, 5);
    ASSERT_GE(t.size(), 3u) << v;
    EXPECT_LT(t.front(), v);
    EXPECT_GT(t.back(), v);
  }
  EXPECT_GE(NiceTicks(0, 1, 0).size(), 2u);  // a silly target still gives ticks
}

TEST(NiceTicks, CoverTheRangeWithNiceEvenSteps) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> exponent(-6, 6), unit(-1, 1);
  for (int k = 0; k < 2000; ++k) {
    const double scale = std::pow(10.0, exponent(rng));
    const double a = unit(rng) * scale, b = a + std::abs(unit(rng)) * scale + 1e-9 * scale;
    const std::vector<double> t = NiceTicks(a, b, 5);
    ASSERT_GE(t.size(), 3u) << a << " " << b;
    ASSERT_LE(t.size(), 9u) << a << " " << b;
    const double step = t[1] - t[0];
    EXPECT_LE(t.front(), a + step * 1e-6);
    EXPECT_GE(t.back(), b - step * 1e-6);
    EXPECT_GT(t.front() + step, a);  // no tick to spare at either end
    EXPECT_LT(t.back() - step, b);
    const double mantissa = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
    EXPECT_TRUE(std::abs(mantissa - 1) < 1e-6 || std::abs(mantissa - 2) < 1e-6 ||
                std::abs(mantissa - 5) < 1e-6)
        << step;
    for (size_t i = 1; i < t.size(); ++i) EXPECT_NEAR(t[i] - t[i - 1], step, step * 1e-6);
  }
}

TEST(FormatTick, DecimalsFromTheStep) {
  EXPECT_EQ(FormatTick(0.2, 0.2), "0.2");
  EXPECT_EQ(FormatTick(1.0, 0.2), "1.0");
  EXPECT_EQ(FormatTick(15, 5), "15");
  EXPECT_EQ(FormatTick(-0.05, 0.05), "-0.05");
  EXPECT_EQ(FormatTick(-1e-17, 0.2), "0.0");
  EXPECT_EQ(FormatTick(-0.0, 1), "0");
  EXPECT_EQ(FormatTick(2500, 500), "2500");
  EXPECT_EQ(FormatTick(3e9, 1e9), "3e+09");
  EXPECT_EQ(FormatTick(2e-7, 1e-7), "2e-07");
  for (double t : NiceTicks(-3.7, 12.2, 5))
    EXPECT_EQ(FormatTick(t, 5).find('.'), std::string::npos);
}

}  // namespace
}  // namespace chmm::plot
