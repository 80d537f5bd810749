#include "estimator/viz/blur_viz.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "estimator/viz/canvas.h"

namespace ss::viz {

std::array<uint8_t, 3> blur_color(float kx, float ky, float max_len) {
  if (!std::isfinite(kx) || !std::isfinite(ky)) return {128, 128, 128};
  // Direction modulo pi in [0, 1): one hue turn per half turn of direction.
  double a = std::atan2(double(ky), double(kx)) / M_PI;  // (-1, 1]
  a = a - std::floor(a);
  const double len = std::hypot(double(kx), double(ky));
  const double v = max_len > 0 ? std::min(1.0, len / max_len) : 0.0;
  // HSV -> RGB with s = 1.
  const double h6 = a * 6.0;
  const int sector = int(std::floor(h6)) % 6;
  const double f = h6 - std::floor(h6);
  const double p = 0, q = v * (1 - f), t = v * f;
  double r, g, b;
  switch (sector) {
    case 0: r = v, g = t, b = p; break;
    case 1: r = q, g = v, b = p; break;
    case 2: r = p, g = v, b = t; break;
    case 3: r = p, g = q, b = v; break;
    case 4: r = t, g = p, b = v; break;
    default: r = v, g = p, b = q; break;
  }
  auto u8 = [](double x) { return uint8_t(std::lround(std::clamp(x, 0.0, 1.0) * 255.0)); };
  return {u8(r), u8(g), u8(b)};
}

float blur_auto_max_len(const nn::Tensor& blur) {
  std::vector<float> len;
  len.reserve(blur.plane());
  for (std::size_t i = 0; i < blur.plane(); ++i) {
    const float l = std::hypot(blur.data()[i], blur.data()[blur.plane() + i]);
    if (std::isfinite(l)) len.push_back(l);
  }
  float p99 = 0;
  if (!len.empty()) {
    const std::size_t k = std::min(len.size() - 1, std::size_t(0.99 * double(len.size())));
    std::nth_element(len.begin(), len.begin() + k, len.end());
    p99 = len[k];
  }
  return std::ceil(std::max(4.f, p99));
}

namespace {

Canvas field_canvas(const nn::Tensor& blur, float max_len, bool arrows, int arrow_step) {
  const int H = blur.h(), W = blur.w();
  Canvas img(W, H, {});  // RGB order throughout
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const auto c = blur_color(blur.at(0, y, x), blur.at(1, y, x), max_len);
      img.set(x, y, c[0], c[1], c[2]);
    }
  if (arrows && arrow_step > 0) {
    for (int y = arrow_step / 2; y < H; y += arrow_step)
      for (int x = arrow_step / 2; x < W; x += arrow_step) {
        const float kx = blur.at(0, y, x), ky = blur.at(1, y, x);
        if (!std::isfinite(kx) || !std::isfinite(ky) || std::hypot(kx, ky) < 0.5f) continue;
        // Sub-pixel end points in 1/16 px fixed point (cv::line's shift argument).
        const Point a{int(std::lround((x - kx / 2) * 16)), int(std::lround((y - ky / 2) * 16))};
        const Point b{int(std::lround((x + kx / 2) * 16)), int(std::lround((y + ky / 2) * 16))};
        img.line(a, b, {0, 0, 0}, 3, Stroke::Smooth, 4);
        img.line(a, b, {255, 255, 255}, 1, Stroke::Smooth, 4);
      }
  }
  return img;
}

// The key: a disc of radius R on a dark panel; the point at offset d shows
// K = d / R * max_len, so opposite points agree (K is modulo pi).
Canvas key_canvas(float max_len, int height) {
  const int panel = 120, R = 44, cx = panel / 2, cy = 56;
  Canvas img(panel, std::max(height, 150), {32, 32, 32});
  for (int dy = -R; dy <= R; ++dy)
    for (int dx = -R; dx <= R; ++dx) {
      if (dx * dx + dy * dy > R * R) continue;
      const auto c = blur_color(float(dx) / R * max_len, float(dy) / R * max_len, max_len);
      img.set(cx + dx, cy + dy, c[0], c[1], c[2]);
    }
  char txt[64];
  std::snprintf(txt, sizeof txt, "|K| 0-%.0f px", max_len);
  img.text(txt, {8, cy + R + 20}, 0.4, {230, 230, 230});
  img.text("dir mod 180", {8, cy + R + 38}, 0.4, {230, 230, 230});
  return img;
}

}  // namespace

ss::RgbImage blur_field_rgb(const nn::Tensor& blur, float max_len, bool arrows, int arrow_step) {
  if (max_len <= 0) max_len = blur_auto_max_len(blur);
  return field_canvas(blur, max_len, arrows, arrow_step).to_rgb();
}

ss::RgbImage blur_key_rgb(float max_len, int height) { return key_canvas(max_len, height).to_rgb(); }

ss::RgbImage blur_to_rgb(const nn::Tensor& blur, float max_len, bool arrows, int arrow_step) {
  if (max_len <= 0) max_len = blur_auto_max_len(blur);
  const Canvas field = field_canvas(blur, max_len, arrows, arrow_step), key = key_canvas(max_len, field.height());
  Canvas img(field.width() + key.width(), key.height(), {32, 32, 32});
  img.paste(field, 0, 0);
  img.paste(key, field.width(), 0);
  return img.to_rgb();
}

nn::Tensor blur_for_display(const nn::Tensor& blur) {
  nn::Tensor shown = blur.clone();
  for (std::size_t i = 0; i < shown.numel(); ++i)
    if (std::isnan(shown.data()[i])) shown.data()[i] = 0.f;
  return shown;
}

}  // namespace ss::viz
