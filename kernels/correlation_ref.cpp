// Plain scalar references for RAFT's correlation: literal loops over the
// definitions in correlation.h, used as ground truth and in --reference runs.
#include <cmath>
#include <cstddef>

#include "kernels/correlation.h"

namespace ss::kernels {

void corr_all_pairs_f32_ref(const float* f1, const float* f2, int C, int H, int W, float* corr) {
  const std::size_t HW = std::size_t(H) * W;
  // RAFT divides the finished dot product by sqrt(C) (a float tensor).
  const float inv = 1.f / std::sqrt(float(C));
  for (std::size_t p = 0; p < HW; ++p)
    for (std::size_t q = 0; q < HW; ++q) {
      float s = 0.f;
      for (int c = 0; c < C; ++c) s += f1[c * HW + p] * f2[c * HW + q];
      corr[p * HW + q] = s * inv;
    }
}

namespace {
// The value at one sample point of one (h,w) plane, grid_sample zeros padding.
// dot(yy, xx) supplies the (virtual) plane value at an in-image integer tap.
template <class Dot>
float sample_zeros(float x, float y, int h, int w, Dot dot) {
  const float x0f = std::floor(x), y0f = std::floor(y);
  if (!(x0f >= -1.f && x0f <= float(w - 1) && y0f >= -1.f && y0f <= float(h - 1))) return 0.f;
  const long x0 = long(x0f), y0 = long(y0f);
  const float wx1 = x - x0f, wx0 = (x0f + 1.f) - x;
  const float wy1 = y - y0f, wy0 = (y0f + 1.f) - y;
  float v = 0.f;
  for (int dy = 0; dy < 2; ++dy)
    for (int dx = 0; dx < 2; ++dx) {
      const long yy = y0 + dy, xx = x0 + dx;
      if (yy < 0 || yy >= h || xx < 0 || xx >= w) continue;
      v += dot(yy, xx) * (dx ? wx1 : wx0) * (dy ? wy1 : wy0);
    }
  return v;
}
}  // namespace

void corr_lookup_f32_ref(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out) {
  const std::size_t HW1 = std::size_t(H1) * W1;
  const int d = 2 * radius + 1;
  for (std::size_t p = 0; p < HW1; ++p) {
    const float cx = coords[p], cy = coords[HW1 + p];
    for (int l = 0; l < pyr.levels; ++l) {
      const int h = pyr.h[l], w = pyr.w[l];
      const float* plane = pyr.data[l] + p * std::size_t(h) * w;
      const float s = 1.f / float(1 << l);
      for (int i = 0; i < d; ++i)
        for (int j = 0; j < d; ++j) {
          // The authors' quirk: the first grid index i moves x, the second moves y.
          const float x = cx * s + float(i - radius), y = cy * s + float(j - radius);
          const float v = sample_zeros(x, y, h, w, [&](long yy, long xx) { return plane[yy * w + xx]; });
          out[(std::size_t(l) * d * d + i * d + j) * HW1 + p] = v;
        }
    }
  }
}

void corr_lookup_alt_f32_ref(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                             int radius, float* out) {
  const std::size_t HW1 = std::size_t(H1) * W1;
  const int d = 2 * radius + 1;
  const float inv = 1.f / std::sqrt(float(C));
  for (std::size_t p = 0; p < HW1; ++p) {
    const float cx = coords[p], cy = coords[HW1 + p];
    for (int l = 0; l < f2.levels; ++l) {
      const int h = f2.h[l], w = f2.w[l];
      const std::size_t hw = std::size_t(h) * w;
      const float* g = f2.data[l];
      const float s = 1.f / float(1 << l);
      for (int i = 0; i < d; ++i)
        for (int j = 0; j < d; ++j) {
          const float x = cx * s + float(i - radius), y = cy * s + float(j - radius);
          // Sampling the volume plane p at a tap is <f1[:,p], f2_l[:,tap]>/sqrt(C).
          const float v = sample_zeros(x, y, h, w, [&](long yy, long xx) {
            float acc = 0.f;
            for (int c = 0; c < C; ++c) acc += f1[c * HW1 + p] * g[c * hw + yy * w + xx];
            return acc * inv;
          });
          out[(std::size_t(l) * d * d + i * d + j) * HW1 + p] = v;
        }
    }
  }
}

}  // namespace ss::kernels
