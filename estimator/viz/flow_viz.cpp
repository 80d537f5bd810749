#include "estimator/viz/flow_viz.h"

#include <cmath>

#include "core/error.h"

namespace ss::viz {

const std::vector<std::array<float, 3>>& color_wheel() {
  static const std::vector<std::array<float, 3>> wheel = [] {
    // Segment lengths chosen by Baker et al. for perceptual uniformity.
    const int RY = 15, YG = 6, GC = 4, CB = 11, BM = 13, MR = 6;
    std::vector<std::array<float, 3>> w;
    const auto ramp = [](int i, int n) { return std::floor(255.f * float(i) / float(n)); };
    for (int i = 0; i < RY; ++i) w.push_back({255.f, ramp(i, RY), 0.f});
    for (int i = 0; i < YG; ++i) w.push_back({255.f - ramp(i, YG), 255.f, 0.f});
    for (int i = 0; i < GC; ++i) w.push_back({0.f, 255.f, ramp(i, GC)});
    for (int i = 0; i < CB; ++i) w.push_back({0.f, 255.f - ramp(i, CB), 255.f});
    for (int i = 0; i < BM; ++i) w.push_back({ramp(i, BM), 0.f, 255.f});
    for (int i = 0; i < MR; ++i) w.push_back({255.f, 0.f, 255.f - ramp(i, MR)});
    return w;
  }();
  return wheel;
}

std::array<uint8_t, 3> flow_color(float u, float v) {
  const auto& wheel = color_wheel();
  const int n = int(wheel.size());
  const float rad = std::sqrt(u * u + v * v);
  // Middlebury's angle convention: atan2(-v, -u)/pi in [-1, 1] over the
  // wheel's n-1 steps, so rightwards is red, down yellow, left cyan, up violet.
  const float a = std::atan2(-v, -u) / float(M_PI);
  const float fk = (a + 1.f) / 2.f * float(n - 1);
  int k0 = int(std::floor(fk));
  if (k0 < 0) k0 = 0;
  if (k0 > n - 1) k0 = n - 1;
  const int k1 = k0 + 1 == n ? 0 : k0 + 1;
  const float f = fk - float(k0);
  std::array<uint8_t, 3> out{};
  for (int c = 0; c < 3; ++c) {
    float col = (1.f - f) * wheel[k0][c] / 255.f + f * wheel[k1][c] / 255.f;
    if (rad <= 1.f)
      col = 1.f - rad * (1.f - col);  // towards white at the centre
    else
      col *= 0.75f;  // out of range
    out[c] = uint8_t(std::floor(255.f * std::min(1.f, std::max(0.f, col))));
  }
  return out;
}

static bool known(float u, float v) {
  return std::isfinite(u) && std::isfinite(v) && std::fabs(u) <= 1e9f && std::fabs(v) <= 1e9f;
}

ss::RgbImage flow_to_rgb(const nn::Tensor& flow, float max_radius) {
  if (flow.c() != 2) throw Error(ErrorKind::Internal, "flow_to_rgb expects (2,H,W), got " + flow.shape().str());
  const int H = flow.h(), W = flow.w();
  float maxr = max_radius;
  if (maxr <= 0.f) {
    maxr = 0.f;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const float u = flow.at(0, y, x), v = flow.at(1, y, x);
        if (known(u, v)) maxr = std::max(maxr, std::sqrt(u * u + v * v));
      }
  }
  const float inv = 1.f / (maxr + 1e-5f);  // eps keeps a zero field white, not NaN
  ss::RgbImage img;
  img.width = W;
  img.height = H;
  img.rgb.assign(std::size_t(W) * H * 3, 0);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float u = flow.at(0, y, x), v = flow.at(1, y, x);
      if (!known(u, v)) continue;
      const auto c = flow_color(u * inv, v * inv);
      uint8_t* p = &img.rgb[(std::size_t(y) * W + x) * 3];
      p[0] = c[0];
      p[1] = c[1];
      p[2] = c[2];
    }
  return img;
}

}  // namespace ss::viz
