#include "util/chart.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/error.h"

namespace sq::chart {

const cv::Scalar kInk(40, 40, 40), kGrid(225, 225, 225);

const cv::Scalar& series_colour(int i) {
  static const cv::Scalar colours[] = {{180, 110, 30}, {40, 150, 40}, {30, 120, 220}, {150, 60, 150}};
  return colours[((i % 4) + 4) % 4];
}

double Axis::to_px(double v) const {
  const double a = log ? std::log10(lo) : lo, b = log ? std::log10(hi) : hi, x = log ? std::log10(v) : v;
  return p0 + (x - a) / (b - a) * (p1 - p0);
}

int Axis::px(double v) const { return static_cast<int>(std::lround(to_px(v))); }

std::vector<double> Axis::ticks() const {
  std::vector<double> t;
  if (log) {
    for (double d = std::pow(10, std::floor(std::log10(lo))); d <= hi * 1.0001; d *= 10)
      if (d >= lo * 0.9999) t.push_back(d);
    return t;
  }
  const double raw = (hi - lo) / 6, mag = std::pow(10, std::floor(std::log10(raw)));
  const double step = raw / mag < 2 ? 2 * mag : raw / mag < 5 ? 5 * mag : 10 * mag;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) t.push_back(v);
  return t;
}

double Axis::tick_spacing() const {
  const auto t = ticks();
  return t.size() > 1 ? t[1] - t[0] : 1;
}

std::string tick_label(double v, bool log, double spacing) {
  char buf[32];
  if (log) {
    std::snprintf(buf, sizeof buf, "1e%d", static_cast<int>(std::lround(std::log10(v))));
  } else {
    const int decimals = std::clamp(static_cast<int>(std::ceil(-std::log10(spacing) - 1e-9)), 0, 6);
    std::snprintf(buf, sizeof buf, "%.*f", decimals, std::abs(v) < 0.5 * spacing ? 0.0 : v);
  }
  return buf;
}

int text_width(const std::string& s, double scale) {
  int base = 0;
  return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base).width;
}

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale, int align) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base);
  if (align == 1) at.x -= sz.width / 2;
  if (align == 2) at.x -= sz.width;
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, kInk, 1, cv::LINE_AA);
}

int left_margin(const Axis& y) {
  const double spacing = y.tick_spacing();
  int label_w = 0;
  for (double t : y.ticks()) label_w = std::max(label_w, text_width(tick_label(t, y.log, spacing), kTickScale));
  return std::max(90, 45 + 8 + label_w + 8);  // the rotated label takes x 15..45
}

void draw_frame(cv::Mat& img, const Axis& x, const Axis& y, const std::string& title, const std::string& xlabel,
                const std::string& ylabel, bool x_ticks) {
  const int left = std::min(x.p0, x.p1), right = std::max(x.p0, x.p1);
  const int top = std::min(y.p0, y.p1), bottom = std::max(y.p0, y.p1);
  if (x_ticks) {
    const double xs = x.tick_spacing();
    for (double t : x.ticks()) {
      const int px = x.px(t);
      cv::line(img, {px, top}, {px, bottom}, kGrid, 1);
      cv::line(img, {px, bottom}, {px, bottom + 5}, kInk, 1);
      text(img, tick_label(t, x.log, xs), {px, bottom + 22}, kTickScale, 1);
    }
  }
  const double ys = y.tick_spacing();
  for (double t : y.ticks()) {
    const int py = y.px(t);
    cv::line(img, {left, py}, {right, py}, kGrid, 1);
    cv::line(img, {left - 5, py}, {left, py}, kInk, 1);
    text(img, tick_label(t, y.log, ys), {left - 8, py + 5}, kTickScale, 2);
  }
  cv::rectangle(img, {left, top}, {right, bottom}, kInk, 1);
  if (!title.empty()) text(img, title, {img.cols / 2, 30}, 0.65, 1);
  if (!xlabel.empty()) text(img, xlabel, {(left + right) / 2, bottom + 45}, 0.55, 1);
  cv::Mat label(30, bottom - top, CV_8UC3, cv::Scalar(255, 255, 255));  // drawn flat, then rotated
  text(label, ylabel, {label.cols / 2, 20}, 0.55, 1);
  cv::rotate(label, label, cv::ROTATE_90_COUNTERCLOCKWISE);
  label.copyTo(img(cv::Rect(15, top, label.cols, label.rows)));
}

void write_png(const std::string& path, const cv::Mat& img) {
  const std::string tmp = path + ".tmp.png";
  SQ_CHECK(cv::imwrite(tmp, img), "cannot write '" << path << "'");
  SQ_CHECK(std::rename(tmp.c_str(), path.c_str()) == 0, "cannot move '" << tmp << "' to '" << path << "'");
}

}  // namespace sq::chart
