#include "kernels/resample_along.h"

#include <algorithm>
#include <cmath>

#include "kernels/kernel_path.h"

namespace ss::kernels {
namespace {

// One bilinear tap at (x, y), already clamped, in patches.py's order of
// operations (float weights, top row, bottom row, then the vertical blend).
inline float tap(const float* img, int H, int W, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const float fx = float(x - x0), fy = float(y - y0);
  const int x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
  const float* r0 = img + std::size_t(y0) * W;
  const float* r1 = img + std::size_t(y1) * W;
  const float top = r0[x0] * (1.f - fx) + r0[x1] * fx;
  const float bot = r1[x0] * (1.f - fx) + r1[x1] * fx;
  return top * (1.f - fy) + bot * fy;
}

inline double clampd(double v, double hi) { return v < 0.0 ? 0.0 : (v > hi ? hi : v); }

void resample_one(const float* img, int H, int W, const OrientedPatches& p, int n, float* out) {
  const double c = p.cos_t[n], s = p.sin_t[n];
  const double ha = (p.along - 1) / 2.0, hb = (p.across - 1) / 2.0;
  for (int j = 0; j < p.across; ++j) {
    const double b = j - hb;
    // The across term of the row, hoisted: x = cx + a c - b s = (cx - b s) + a c.
    const double bx = -b * s, by = b * c;
    float* o = out + (std::size_t(n) * p.across + j) * p.along;
    for (int k = 0; k < p.along; ++k) {
      const double a = k - ha;
      const double x = p.cx[n] + a * c + bx;
      const double y = p.cy[n] + a * s + by;
      o[k] = tap(img, H, W, clampd(x, W - 1.0), clampd(y, H - 1.0));
    }
  }
}

void normalise_one(float* x, int size, float eps, float* contrast) {
  double s = 0;
  for (int i = 0; i < size; ++i) s += x[i];
  const double m = s / size;
  double v = 0;
  for (int i = 0; i < size; ++i) v += (x[i] - m) * (x[i] - m);
  const float sd = float(std::sqrt(v / size));
  const float mf = float(m), inv = 1.f / (sd + eps);
  for (int i = 0; i < size; ++i) x[i] = (x[i] - mf) * inv;
  if (contrast) *contrast = sd;
}

}  // namespace

void resample_along_f32_ref(const float* img, int H, int W, const OrientedPatches& p, float* out) {
  const double ha = (p.along - 1) / 2.0, hb = (p.across - 1) / 2.0;
  for (int n = 0; n < p.n; ++n)
    for (int j = 0; j < p.across; ++j)
      for (int k = 0; k < p.along; ++k) {
        const double a = k - ha, b = j - hb;
        const double x = p.cx[n] + a * p.cos_t[n] - b * p.sin_t[n];
        const double y = p.cy[n] + a * p.sin_t[n] + b * p.cos_t[n];
        out[(std::size_t(n) * p.across + j) * p.along + k] = tap(img, H, W, clampd(x, W - 1.0), clampd(y, H - 1.0));
      }
}

void resample_along_f32(const float* img, int H, int W, const OrientedPatches& p, float* out) {
  if (reference_mode()) return resample_along_f32_ref(img, H, W, p, out);
#pragma omp parallel for schedule(static)
  for (int n = 0; n < p.n; ++n) resample_one(img, H, W, p, n, out);
}

void normalise_patches_f32_ref(float* x, int n, int size, float eps, float* contrast) {
  for (int i = 0; i < n; ++i) normalise_one(x + std::size_t(i) * size, size, eps, contrast ? contrast + i : nullptr);
}

void normalise_patches_f32(float* x, int n, int size, float eps, float* contrast) {
  if (reference_mode()) return normalise_patches_f32_ref(x, n, size, eps, contrast);
#pragma omp parallel for schedule(static)
  for (int i = 0; i < n; ++i) normalise_one(x + std::size_t(i) * size, size, eps, contrast ? contrast + i : nullptr);
}

}  // namespace ss::kernels
