#include "estimator/viz/charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "estimator/input/io.h"
#include "estimator/method/method.h"

namespace ss::viz {

namespace {

const int kW = 800, kH = 460;
const int kLeft = 80, kRight = 30, kTop = 50, kBottom = 70;
const cv::Scalar kInk(30, 30, 30), kGrid(225, 225, 225), kBar(70, 130, 200), kMedian(200, 60, 40),
    kTrue(40, 150, 60);

std::string fmt(double v) {
  char b[32];
  if (std::abs(v) >= 100 || (std::abs(v - std::round(v)) < 1e-9 && std::abs(v) >= 1))
    std::snprintf(b, sizeof b, "%.0f", v);
  else if (std::abs(v) >= 1)
    std::snprintf(b, sizeof b, "%.1f", v);
  else
    std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

void text(cv::Mat& m, const std::string& s, cv::Point p, double scale = 0.5, cv::Scalar c = kInk, int align = 0) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base);
  if (align == 1) p.x -= sz.width / 2;
  if (align == 2) p.x -= sz.width;
  cv::putText(m, s, p, cv::FONT_HERSHEY_SIMPLEX, scale, c, 1, cv::LINE_AA);
}

void dashed_vline(cv::Mat& m, int x, int y0, int y1, cv::Scalar c) {
  for (int y = y0; y < y1; y += 10) cv::line(m, {x, y}, {x, std::min(y + 5, y1)}, c, 2, cv::LINE_AA);
}

struct Axes {
  double x0, x1, y0, y1;
  bool integer_x = false;  // frame numbers: no fractional ticks
  int px(double x) const { return kLeft + int(std::lround((x - x0) / (x1 - x0) * (kW - kLeft - kRight))); }
  int py(double y) const { return kH - kBottom - int(std::lround((y - y0) / (y1 - y0) * (kH - kTop - kBottom))); }
};

// Frame, grid, ticks and labels. y axis optional (box plots have none).
void draw_axes(cv::Mat& m, const Axes& a, const std::string& title, const std::string& xl, const std::string& yl,
               bool y_axis) {
  text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
  for (double t : nice_ticks(a.x0, a.x1, 6, a.integer_x)) {
    if (t < a.x0 - 1e-12 || t > a.x1 + 1e-12) continue;
    const int x = a.px(t);
    cv::line(m, {x, kTop}, {x, kH - kBottom}, kGrid, 1);
    cv::line(m, {x, kH - kBottom}, {x, kH - kBottom + 6}, kInk, 1);
    text(m, fmt(t), {x, kH - kBottom + 22}, 0.45, kInk, 1);
  }
  if (y_axis)
    for (double t : nice_ticks(a.y0, a.y1, 5)) {
      if (t < a.y0 - 1e-12 || t > a.y1 + 1e-12) continue;
      const int y = a.py(t);
      cv::line(m, {kLeft, y}, {kW - kRight, y}, kGrid, 1);
      cv::line(m, {kLeft - 6, y}, {kLeft, y}, kInk, 1);
      text(m, fmt(t), {kLeft - 10, y + 5}, 0.45, kInk, 2);
    }
  cv::line(m, {kLeft, kH - kBottom}, {kW - kRight, kH - kBottom}, kInk, 1);
  if (y_axis) cv::line(m, {kLeft, kTop}, {kLeft, kH - kBottom}, kInk, 1);
  text(m, xl, {(kLeft + kW - kRight) / 2, kH - 25}, 0.5, kInk, 1);
  if (y_axis && !yl.empty()) {
    // Vertical label: draw horizontally, rotate into place.
    cv::Mat lab(24, 300, CV_8UC3, cv::Scalar(255, 255, 255));
    text(lab, yl, {150, 17}, 0.5, kInk, 1);
    cv::Mat rot;
    cv::rotate(lab, rot, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y0 = std::max(0, (kTop + kH - kBottom) / 2 - 150);
    rot.copyTo(m(cv::Rect(4, y0, rot.cols, std::min(rot.rows, m.rows - y0))));
  }
}

double quantile(std::vector<double> s, double q) {
  std::sort(s.begin(), s.end());
  return est::quantile_sorted(s, q);
}

void no_data(cv::Mat& m, const std::string& title) {
  text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
  text(m, "no per-frame estimates", {kW / 2, kH / 2}, 0.7, kMedian, 1);
}

double upper_range(const std::vector<double>& v, std::optional<double> marker) {
  double hi = 0;
  for (double x : v) hi = std::max(hi, x);
  if (marker) hi = std::max(hi, *marker);
  const auto t = nice_ticks(0, std::max(hi * 1.05, 1e-3));
  return t.back() >= hi ? t.back() : hi * 1.1;
}

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int target, bool integer) {
  if (!(hi > lo)) hi = lo + 1;
  double raw = (hi - lo) / std::max(1, target);
  if (integer) raw = std::max(raw, 1.0);
  const double mag = std::pow(10, std::floor(std::log10(raw)));
  double step = mag;
  for (double k : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (k * mag >= raw) {
      step = k * mag;
      break;
    }
  std::vector<double> t;
  for (double v = std::floor(lo / step) * step; v <= hi + step * 0.999; v += step) t.push_back(std::abs(v) < 1e-12 ? 0 : v);
  return t;
}

ss::RgbImage histogram_chart(const std::vector<double>& values, const std::string& title, const std::string& xl,
                                 std::optional<double> marker) {
  cv::Mat m(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));
  if (values.empty()) {
    no_data(m, title);
    return io::rgb_from_mat(m);
  }
  const double xmax = upper_range(values, marker);
  // Freedman-Diaconis-like bin count, clamped to stay readable.
  const int bins = std::clamp(int(std::ceil(std::sqrt(double(values.size())) * 2)), 8, 40);
  std::vector<int> count(size_t(bins), 0);
  for (double v : values) count[size_t(std::clamp(int(v / xmax * bins), 0, bins - 1))]++;
  const int cmax = *std::max_element(count.begin(), count.end());
  const Axes a{0, xmax, 0, double(nice_ticks(0, cmax, 5).back())};
  draw_axes(m, a, title, xl, "frames", true);
  for (int b = 0; b < bins; ++b) {
    if (!count[size_t(b)]) continue;
    const int x0 = a.px(xmax * b / bins) + 1, x1 = a.px(xmax * (b + 1) / bins) - 1;
    cv::rectangle(m, {x0, a.py(count[size_t(b)])}, {x1, a.py(0)}, kBar, cv::FILLED);
  }
  const double med = quantile(values, 0.5);
  // Labels go on the side of their line with more room.
  auto label_at = [&](double v, int dy, const std::string& s, cv::Scalar c) {
    const bool right = a.px(v) < (kLeft + kW - kRight) / 2;
    text(m, s, {a.px(v) + (right ? 6 : -6), kTop + dy}, 0.5, c, right ? 0 : 2);
  };
  cv::line(m, {a.px(med), kTop}, {a.px(med), kH - kBottom}, kMedian, 2, cv::LINE_AA);
  label_at(med, 16, "median " + fmt(med), kMedian);
  if (marker) {
    dashed_vline(m, a.px(*marker), kTop, kH - kBottom, kTrue);
    label_at(*marker, 36, "true " + fmt(*marker), kTrue);
  }
  text(m, std::to_string(values.size()) + " frames", {kLeft, kTop - 8}, 0.45, kInk, 0);
  return io::rgb_from_mat(m);
}

ss::RgbImage box_chart(const std::vector<double>& values, const std::string& title, const std::string& xl) {
  cv::Mat m(kH / 2 + 60, kW, CV_8UC3, cv::Scalar(255, 255, 255));
  const int H = m.rows;
  if (values.empty()) {
    text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
    text(m, "no per-frame estimates", {kW / 2, H / 2}, 0.7, kMedian, 1);
    return io::rgb_from_mat(m);
  }
  const double q1 = quantile(values, 0.25), q2 = quantile(values, 0.5), q3 = quantile(values, 0.75);
  const double iqr = q3 - q1;
  double wlo = q3, whi = q1;
  for (double v : values) {
    if (v >= q1 - 1.5 * iqr) wlo = std::min(wlo, v);
    if (v <= q3 + 1.5 * iqr) whi = std::max(whi, v);
  }
  const double xmax = upper_range(values, std::nullopt);
  const double span = kW - kLeft - kRight;
  auto px = [&](double x) { return kLeft + int(std::lround(x / xmax * span)); };
  const int axis_y = H - kBottom, cy = (kTop + axis_y) / 2, bh = 26;
  text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
  for (double t : nice_ticks(0, xmax)) {
    if (t > xmax + 1e-12) continue;
    cv::line(m, {px(t), kTop}, {px(t), axis_y}, kGrid, 1);
    cv::line(m, {px(t), axis_y}, {px(t), axis_y + 6}, kInk, 1);
    text(m, fmt(t), {px(t), axis_y + 22}, 0.45, kInk, 1);
  }
  cv::line(m, {kLeft, axis_y}, {kW - kRight, axis_y}, kInk, 1);
  text(m, xl, {(kLeft + kW - kRight) / 2, H - 25}, 0.5, kInk, 1);
  cv::line(m, {px(wlo), cy}, {px(q1), cy}, kInk, 1, cv::LINE_AA);
  cv::line(m, {px(q3), cy}, {px(whi), cy}, kInk, 1, cv::LINE_AA);
  cv::line(m, {px(wlo), cy - bh / 2}, {px(wlo), cy + bh / 2}, kInk, 1);
  cv::line(m, {px(whi), cy - bh / 2}, {px(whi), cy + bh / 2}, kInk, 1);
  cv::rectangle(m, {px(q1), cy - bh}, {px(q3), cy + bh}, cv::Scalar(200, 220, 240), cv::FILLED);
  cv::rectangle(m, {px(q1), cy - bh}, {px(q3), cy + bh}, kBar, 1);
  cv::line(m, {px(q2), cy - bh}, {px(q2), cy + bh}, kMedian, 2);
  for (double v : values)
    if (v < wlo || v > whi) cv::circle(m, {px(v), cy}, 3, kMedian, 1, cv::LINE_AA);
  text(m, "Q1 " + fmt(q1) + "   median " + fmt(q2) + "   Q3 " + fmt(q3) + "   n = " + std::to_string(values.size()),
       {kW / 2, kTop + 8}, 0.45, kInk, 1);
  return io::rgb_from_mat(m);
}

ss::RgbImage timeline_chart(const std::vector<int64_t>& frames, const std::vector<std::optional<double>>& values,
                                const std::string& title, const std::string& yl, std::optional<double> median,
                                std::optional<std::pair<double, double>> band, const std::vector<TimelineSpan>& spans,
                                const std::string& median_label) {
  cv::Mat m(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<double> have;
  for (const auto& v : values)
    if (v) have.push_back(*v);
  if (frames.empty()) {
    no_data(m, title);
    return io::rgb_from_mat(m);
  }
  const double fmin = double(frames.front()), fmax = std::max(double(frames.back()), fmin + 1);
  for (const auto& sp : spans)
    if (sp.level) have.push_back(*sp.level);
  const double ymax = upper_range(have.empty() ? std::vector<double>{1.0} : have, band ? std::optional<double>(band->second) : std::nullopt);
  const Axes a{fmin, fmax, 0, ymax, true};
  draw_axes(m, a, title, "frame", yl, true);
  if (band) {
    cv::Mat over = m.clone();
    cv::rectangle(over, {kLeft, a.py(band->second)}, {kW - kRight, a.py(band->first)}, cv::Scalar(250, 215, 200),
                  cv::FILLED);
    cv::addWeighted(over, 0.5, m, 0.5, 0, m);
  }
  for (const auto& sp : spans) {
    const int x0 = a.px(sp.first - 0.5), x1 = a.px(sp.last + 0.5);
    if (sp.flagged) {
      cv::Mat over = m.clone();
      cv::rectangle(over, {std::max(kLeft, x0), a.py(ymax)}, {std::min(kW - kRight, x1), a.py(0)},
                    cv::Scalar(255, 200, 200), cv::FILLED);  // RGB (these charts draw in RGB order): light red
      cv::addWeighted(over, 0.45, m, 0.55, 0, m);
    }
    if (sp.level)
      cv::line(m, {std::max(kLeft, x0), a.py(*sp.level)}, {std::min(kW - kRight, x1), a.py(*sp.level)},
               sp.flagged ? cv::Scalar(200, 30, 30) : cv::Scalar(60, 140, 60), 3, cv::LINE_AA);
    if (!sp.label.empty())
      text(m, sp.label, {std::clamp((x0 + x1) / 2, kLeft + 30, kW - kRight - 30), a.py(ymax) + 14}, 0.4,
           sp.flagged ? cv::Scalar(170, 0, 0) : cv::Scalar(60, 100, 60), 1);
  }
  if (median) {
    cv::line(m, {kLeft, a.py(*median)}, {kW - kRight, a.py(*median)}, kMedian, 2, cv::LINE_AA);
    text(m, median_label + " " + fmt(*median), {kW - kRight - 4, a.py(*median) - 6}, 0.45, kMedian, 2);
  }
  cv::Point prev(-1, -1);
  for (size_t i = 0; i < frames.size(); ++i) {
    const int x = a.px(double(frames[i]));
    if (!values[i]) {
      cv::drawMarker(m, {x, a.py(0) - 4}, cv::Scalar(120, 120, 120), cv::MARKER_CROSS, 7, 1);
      prev = {-1, -1};
      continue;
    }
    const cv::Point p(x, a.py(*values[i]));
    if (prev.x >= 0) cv::line(m, prev, p, kBar, 1, cv::LINE_AA);
    cv::circle(m, p, 3, kBar, cv::FILLED, cv::LINE_AA);
    prev = p;
  }
  return io::rgb_from_mat(m);
}

ss::RgbImage stacked(const ss::RgbImage& a, const ss::RgbImage& b) {
  ss::RgbImage out;
  out.width = std::max(a.width, b.width);
  out.height = a.height + b.height;
  out.rgb.assign(size_t(out.width) * size_t(out.height) * 3, 255);
  int y0 = 0;
  for (const ss::RgbImage* im : {&a, &b}) {
    for (int y = 0; y < im->height; ++y)
      std::copy_n(im->rgb.begin() + long(size_t(y) * size_t(im->width) * 3), size_t(im->width) * 3,
                  out.rgb.begin() + long(size_t(y0 + y) * size_t(out.width) * 3));
    y0 += im->height;
  }
  return out;
}

}  // namespace ss::viz
