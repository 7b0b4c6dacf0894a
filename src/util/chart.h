// The pieces every PNG figure of the product is drawn with (OpenCV): an axis mapping
// data to pixels with its ticks, text, a plot box with grid, ticks, title and labels,
// and an atomic PNG write. The sensitivity figures (sensitivity/plot.h) and the SEU
// vulnerability figures (seu/seu_report.h) share them, so they look alike.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace sq::chart {

extern const cv::Scalar kInk, kGrid;
constexpr double kTickScale = 0.45;
// Four series colours (BGR), the first blue.
const cv::Scalar& series_colour(int i);

// A linear or log10 map from data [lo, hi] to pixels [p0, p1], and its ticks.
struct Axis {
  double lo, hi;
  bool log;
  int p0, p1;
  double to_px(double v) const;
  int px(double v) const;  // rounded
  std::vector<double> ticks() const;
  double tick_spacing() const;  // between the first two ticks (1 with fewer)
};

// Log ticks as powers of ten; linear ticks with as many decimals as their spacing needs.
std::string tick_label(double v, bool log, double spacing);
int text_width(const std::string& s, double scale);
// align 0: left, 1: centred, 2: right-aligned at `at`.
void text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.5, int align = 0);

// The left margin a y axis over [lo, hi] needs: the rotated label and the widest tick.
int left_margin(const Axis& y);
// Grid, ticks and tick labels of both axes (x ticks optional), the box, the title above
// the figure, the x label below and the rotated y label left of the box.
void draw_frame(cv::Mat& img, const Axis& x, const Axis& y, const std::string& title, const std::string& xlabel,
                const std::string& ylabel, bool x_ticks = true);
// Writes `img` as PNG at `path` atomically; errors name the path.
void write_png(const std::string& path, const cv::Mat& img);

}  // namespace sq::chart
