#include "estimator/viz/charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "estimator/method/method.h"
#include "estimator/viz/canvas.h"

namespace ss::viz {

namespace {

const int kW = 800, kH = 460;
const int kLeft = 80, kRight = 30, kTop = 50, kBottom = 70;
const Colour kInk{30, 30, 30}, kGrid{225, 225, 225}, kBar{70, 130, 200}, kMedian{200, 60, 40}, kTrue{40, 150, 60};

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

void text(Canvas& m, const std::string& s, Point p, double scale = 0.5, Colour c = kInk, int align = 0) {
  const TextSize sz = Canvas::text_size(s, scale);
  if (align == 1) p.x -= sz.width / 2;
  if (align == 2) p.x -= sz.width;
  m.text(s, p, scale, c);
}

void dashed_vline(Canvas& m, int x, int y0, int y1, Colour c) {
  for (int y = y0; y < y1; y += 10) m.line({x, y}, {x, std::min(y + 5, y1)}, c, 2, Stroke::Smooth);
}

struct Axes {
  double x0, x1, y0, y1;
  bool integer_x = false;  // frame numbers: no fractional ticks
  int px(double x) const { return kLeft + int(std::lround((x - x0) / (x1 - x0) * (kW - kLeft - kRight))); }
  int py(double y) const { return kH - kBottom - int(std::lround((y - y0) / (y1 - y0) * (kH - kTop - kBottom))); }
};

// Frame, grid, ticks and labels. y axis optional (box plots have none).
void draw_axes(Canvas& m, const Axes& a, const std::string& title, const std::string& xl, const std::string& yl,
               bool y_axis) {
  text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
  for (double t : nice_ticks(a.x0, a.x1, 6, a.integer_x)) {
    if (t < a.x0 - 1e-12 || t > a.x1 + 1e-12) continue;
    const int x = a.px(t);
    m.line({x, kTop}, {x, kH - kBottom}, kGrid, 1);
    m.line({x, kH - kBottom}, {x, kH - kBottom + 6}, kInk, 1);
    text(m, fmt(t), {x, kH - kBottom + 22}, 0.45, kInk, 1);
  }
  if (y_axis)
    for (double t : nice_ticks(a.y0, a.y1, 5)) {
      if (t < a.y0 - 1e-12 || t > a.y1 + 1e-12) continue;
      const int y = a.py(t);
      m.line({kLeft, y}, {kW - kRight, y}, kGrid, 1);
      m.line({kLeft - 6, y}, {kLeft, y}, kInk, 1);
      text(m, fmt(t), {kLeft - 10, y + 5}, 0.45, kInk, 2);
    }
  m.line({kLeft, kH - kBottom}, {kW - kRight, kH - kBottom}, kInk, 1);
  if (y_axis) m.line({kLeft, kTop}, {kLeft, kH - kBottom}, kInk, 1);
  text(m, xl, {(kLeft + kW - kRight) / 2, kH - 25}, 0.5, kInk, 1);
  if (y_axis && !yl.empty()) {
    // Vertical label: draw horizontally, rotate into place.
    Canvas lab(300, 24, {255, 255, 255});
    text(lab, yl, {150, 17}, 0.5, kInk, 1);
    const int y0 = std::max(0, (kTop + kH - kBottom) / 2 - 150);
    m.paste(lab.rotated_ccw(), 4, y0);
  }
}

double quantile(std::vector<double> s, double q) {
  std::sort(s.begin(), s.end());
  return est::quantile_sorted(s, q);
}

void no_data(Canvas& m, const std::string& title) {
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
  Canvas m(kW, kH, {255, 255, 255});
  if (values.empty()) {
    no_data(m, title);
    return m.to_rgb();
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
    m.rectangle({x0, a.py(count[size_t(b)])}, {x1, a.py(0)}, kBar, kFilled);
  }
  const double med = quantile(values, 0.5);
  // Labels go on the side of their line with more room.
  auto label_at = [&](double v, int dy, const std::string& s, Colour c) {
    const bool right = a.px(v) < (kLeft + kW - kRight) / 2;
    text(m, s, {a.px(v) + (right ? 6 : -6), kTop + dy}, 0.5, c, right ? 0 : 2);
  };
  m.line({a.px(med), kTop}, {a.px(med), kH - kBottom}, kMedian, 2, Stroke::Smooth);
  label_at(med, 16, "median " + fmt(med), kMedian);
  if (marker) {
    dashed_vline(m, a.px(*marker), kTop, kH - kBottom, kTrue);
    label_at(*marker, 36, "true " + fmt(*marker), kTrue);
  }
  text(m, std::to_string(values.size()) + " frames", {kLeft, kTop - 8}, 0.45, kInk, 0);
  return m.to_rgb();
}

ss::RgbImage box_chart(const std::vector<double>& values, const std::string& title, const std::string& xl) {
  Canvas m(kW, kH / 2 + 60, {255, 255, 255});
  const int H = m.height();
  if (values.empty()) {
    text(m, title, {kW / 2, 30}, 0.65, kInk, 1);
    text(m, "no per-frame estimates", {kW / 2, H / 2}, 0.7, kMedian, 1);
    return m.to_rgb();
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
    m.line({px(t), kTop}, {px(t), axis_y}, kGrid, 1);
    m.line({px(t), axis_y}, {px(t), axis_y + 6}, kInk, 1);
    text(m, fmt(t), {px(t), axis_y + 22}, 0.45, kInk, 1);
  }
  m.line({kLeft, axis_y}, {kW - kRight, axis_y}, kInk, 1);
  text(m, xl, {(kLeft + kW - kRight) / 2, H - 25}, 0.5, kInk, 1);
  m.line({px(wlo), cy}, {px(q1), cy}, kInk, 1, Stroke::Smooth);
  m.line({px(q3), cy}, {px(whi), cy}, kInk, 1, Stroke::Smooth);
  m.line({px(wlo), cy - bh / 2}, {px(wlo), cy + bh / 2}, kInk, 1);
  m.line({px(whi), cy - bh / 2}, {px(whi), cy + bh / 2}, kInk, 1);
  m.rectangle({px(q1), cy - bh}, {px(q3), cy + bh}, Colour{200, 220, 240}, kFilled);
  m.rectangle({px(q1), cy - bh}, {px(q3), cy + bh}, kBar, 1);
  m.line({px(q2), cy - bh}, {px(q2), cy + bh}, kMedian, 2);
  for (double v : values)
    if (v < wlo || v > whi) m.circle({px(v), cy}, 3, kMedian, 1, Stroke::Smooth);
  text(m, "Q1 " + fmt(q1) + "   median " + fmt(q2) + "   Q3 " + fmt(q3) + "   n = " + std::to_string(values.size()),
       {kW / 2, kTop + 8}, 0.45, kInk, 1);
  return m.to_rgb();
}

ss::RgbImage timeline_chart(const std::vector<int64_t>& frames, const std::vector<std::optional<double>>& values,
                                const std::string& title, const std::string& yl, std::optional<double> median,
                                std::optional<std::pair<double, double>> band, const std::vector<TimelineSpan>& spans,
                                const std::string& median_label) {
  Canvas m(kW, kH, {255, 255, 255});
  std::vector<double> have;
  for (const auto& v : values)
    if (v) have.push_back(*v);
  if (frames.empty()) {
    no_data(m, title);
    return m.to_rgb();
  }
  const double fmin = double(frames.front()), fmax = std::max(double(frames.back()), fmin + 1);
  for (const auto& sp : spans)
    if (sp.level) have.push_back(*sp.level);
  const double ymax = upper_range(have.empty() ? std::vector<double>{1.0} : have, band ? std::optional<double>(band->second) : std::nullopt);
  const Axes a{fmin, fmax, 0, ymax, true};
  draw_axes(m, a, title, "frame", yl, true);
  if (band) {
    Canvas over = m;
    over.rectangle({kLeft, a.py(band->second)}, {kW - kRight, a.py(band->first)}, Colour{250, 215, 200},
                  kFilled);
    m.blend(over, 0.5, 0.5);
  }
  for (const auto& sp : spans) {
    const int x0 = a.px(sp.first - 0.5), x1 = a.px(sp.last + 0.5);
    if (sp.flagged) {
      Canvas over = m;
      over.rectangle({std::max(kLeft, x0), a.py(ymax)}, {std::min(kW - kRight, x1), a.py(0)},
                    Colour{255, 200, 200}, kFilled);  // RGB (these charts draw in RGB order): light red
      m.blend(over, 0.45, 0.55);
    }
    if (sp.level)
      m.line({std::max(kLeft, x0), a.py(*sp.level)}, {std::min(kW - kRight, x1), a.py(*sp.level)},
               sp.flagged ? Colour{200, 30, 30} : Colour{60, 140, 60}, 3, Stroke::Smooth);
    if (!sp.label.empty())
      text(m, sp.label, {std::clamp((x0 + x1) / 2, kLeft + 30, kW - kRight - 30), a.py(ymax) + 14}, 0.4,
           sp.flagged ? Colour{170, 0, 0} : Colour{60, 100, 60}, 1);
  }
  if (median) {
    m.line({kLeft, a.py(*median)}, {kW - kRight, a.py(*median)}, kMedian, 2, Stroke::Smooth);
    text(m, median_label + " " + fmt(*median), {kW - kRight - 4, a.py(*median) - 6}, 0.45, kMedian, 2);
  }
  Point prev{-1, -1};
  for (size_t i = 0; i < frames.size(); ++i) {
    const int x = a.px(double(frames[i]));
    if (!values[i]) {
      m.cross({x, a.py(0) - 4}, Colour{120, 120, 120}, 7, 1);
      prev = {-1, -1};
      continue;
    }
    const Point p{x, a.py(*values[i])};
    if (prev.x >= 0) m.line(prev, p, kBar, 1, Stroke::Smooth);
    m.circle(p, 3, kBar, kFilled, Stroke::Smooth);
    prev = p;
  }
  return m.to_rgb();
}

ss::RgbImage stacked(const ss::RgbImage& a, const ss::RgbImage& b) {
  Canvas out(std::max(a.width, b.width), a.height + b.height, {255, 255, 255});
  out.paste(Canvas(a), 0, 0);
  out.paste(Canvas(b), 0, a.height);
  return out.to_rgb();
}

}  // namespace ss::viz
