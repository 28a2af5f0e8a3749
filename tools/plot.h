// Line plots as PNG images for the tools' figures (OpenCV only): one figure per image, or several
// stacked vertically in one image (one panel per utterance, like the paper's Fig. 11).
#pragma once

#include <opencv2/core.hpp>

#include <cstddef>
#include <string>
#include <vector>

namespace chmm::plot {

// One line. x empty: the points are at 0, 1, 2, ...; otherwise the first min(x, y) points are
// drawn. A NaN or infinite x or y leaves its point out and breaks the line there.
struct Series {
  std::string label;  // in the legend; empty: not in the legend
  std::vector<double> x, y;
  bool dashed = false;
};

struct Figure {
  std::string title, x_label, y_label;
  std::vector<Series> series;  // series i in PaletteColour(i)
  int width = 900, height = 360;
};

// About `target` evenly spaced ticks at a step of 1, 2 or 5 x 10^k, from the largest multiple of
// the step <= lo to the smallest >= hi (so they cover [lo, hi]). lo > hi are swapped; lo == hi
// gives ticks around the value; a NaN or infinite bound gives no ticks.
std::vector<double> NiceTicks(double lo, double hi, int target = 5);

// A tick's label: as many decimals as the step needs ("0.2", "15", "-0.05"), %g for very large or
// small magnitudes, never "-0".
std::string FormatTick(double value, double step);

// Series i's colour (BGR, as cv::Mat holds it): a fixed palette of 10 distinct colours, repeating.
cv::Scalar PaletteColour(size_t i);

// The figure as a fig.height x fig.width 8-bit BGR image: white background, light grid lines and
// labelled ticks on both axes, the title above, the legend between the title and the plot, the axis
// labels below and (rotated) left. The y axis spans the ticks around the data (a constant series
// gets +-10 % of its value, or +-1 around 0); the x axis spans the data exactly. No finite point:
// both axes 0..1. `plot_area`, if given, receives the rectangle inside the axes.
// Throws std::invalid_argument for a width or height below 1.
cv::Mat Render(const Figure& fig, cv::Rect* plot_area = nullptr);

// Render and write `path` as PNG (through a temporary beside it, renamed into place).
// Throws std::runtime_error("<path>: cannot write") on failure.
void WritePng(const Figure& fig, const std::string& path);

// The figures rendered and stacked top to bottom in one PNG (narrower ones padded white on the
// right). Throws std::invalid_argument for no figures, std::runtime_error as WritePng.
void WritePngStack(const std::vector<Figure>& figs, const std::string& path);

}  // namespace chmm::plot
