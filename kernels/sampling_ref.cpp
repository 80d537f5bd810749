// Plain scalar references for bilinear sampling, pooling and upsampling. They
// are the ground truth of the kernel tests and what --reference runs, so they
// follow the PyTorch/Caffe definitions literally rather than quickly.
#include <algorithm>
#include <cmath>
#include <cstddef>

#include "kernels/sampling.h"

namespace ss::kernels {

namespace {
// One tap of grid_sample(padding_mode='zeros'): out-of-image taps read zero.
inline float tap(const float* plane, int H, int W, long y, long x) {
  return (y >= 0 && y < H && x >= 0 && x < W) ? plane[std::size_t(y) * W + x] : 0.f;
}
}  // namespace

void bilinear_sample_zeros_f32_ref(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                                   float* out) {
  for (int n = 0; n < N; ++n) {
    const float x = xs[n], y = ys[n];
    const float x0f = std::floor(x), y0f = std::floor(y);
    // NaN and coordinates so far out that no tap can touch the image read zero;
    // testing in float first keeps the int conversion defined.
    const bool reachable = x0f >= -1.f && x0f <= float(W - 1) && y0f >= -1.f && y0f <= float(H - 1);
    if (!reachable) {
      for (int c = 0; c < C; ++c) out[std::size_t(c) * N + n] = 0.f;
      continue;
    }
    const long x0 = long(x0f), y0 = long(y0f);
    // grid_sample's weights: the far corner's distance, e.g. w_nw = (x1-x)(y1-y).
    const float wx1 = x - x0f, wx0 = (x0f + 1.f) - x;
    const float wy1 = y - y0f, wy0 = (y0f + 1.f) - y;
    for (int c = 0; c < C; ++c) {
      const float* p = img + std::size_t(c) * H * W;
      const float v = tap(p, H, W, y0, x0) * wx0 * wy0 + tap(p, H, W, y0, x0 + 1) * wx1 * wy0 +
                      tap(p, H, W, y0 + 1, x0) * wx0 * wy1 + tap(p, H, W, y0 + 1, x0 + 1) * wx1 * wy1;
      out[std::size_t(c) * N + n] = v;
    }
  }
}

void avg_pool2x2_f32_ref(const float* in, int N, int H, int W, float* out) {
  const int Ho = H / 2, Wo = W / 2;
  for (int n = 0; n < N; ++n) {
    const float* p = in + std::size_t(n) * H * W;
    float* o = out + std::size_t(n) * Ho * Wo;
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        const float* a = p + std::size_t(2 * y) * W + 2 * x;
        o[std::size_t(y) * Wo + x] = (a[0] + a[1] + a[W] + a[W + 1]) * 0.25f;
      }
  }
}

void max_pool2x2_ceil_f32_ref(const float* in, int N, int H, int W, float* out) {
  // Caffe: pooled = ceil((H - 2) / 2) + 1 = (H + 1) / 2 for H >= 1; with no
  // padding every window starts inside the image, only its far edge clips.
  const int Ho = (H + 1) / 2, Wo = (W + 1) / 2;
  for (int n = 0; n < N; ++n) {
    const float* p = in + std::size_t(n) * H * W;
    float* o = out + std::size_t(n) * Ho * Wo;
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        const int ye = std::min(2 * y + 2, H), xe = std::min(2 * x + 2, W);
        float m = -INFINITY;
        for (int yy = 2 * y; yy < ye; ++yy)
          for (int xx = 2 * x; xx < xe; ++xx) m = std::max(m, p[std::size_t(yy) * W + xx]);
        o[std::size_t(y) * Wo + x] = m;
      }
  }
}

void upsample_bilinear_ac_f32_ref(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out) {
  // align_corners=True: source = dst * (in-1)/(out-1); a 1-wide output samples
  // the first pixel (PyTorch defines the ratio as 0 there).
  const float ry = Ho > 1 ? float(H - 1) / float(Ho - 1) : 0.f;
  const float rx = Wo > 1 ? float(W - 1) / float(Wo - 1) : 0.f;
  for (int c = 0; c < C; ++c) {
    const float* p = in + std::size_t(c) * H * W;
    float* o = out + std::size_t(c) * Ho * Wo;
    for (int y = 0; y < Ho; ++y) {
      const float sy = ry * y;
      const int y0 = std::min(int(sy), H - 1);
      const int y1 = y0 + (y0 < H - 1 ? 1 : 0);
      const float ly = sy - y0;
      for (int x = 0; x < Wo; ++x) {
        const float sx = rx * x;
        const int x0 = std::min(int(sx), W - 1);
        const int x1 = x0 + (x0 < W - 1 ? 1 : 0);
        const float lx = sx - x0;
        const float v = (1.f - ly) * ((1.f - lx) * p[std::size_t(y0) * W + x0] + lx * p[std::size_t(y0) * W + x1]) +
                        ly * ((1.f - lx) * p[std::size_t(y1) * W + x0] + lx * p[std::size_t(y1) * W + x1]);
        o[std::size_t(y) * Wo + x] = v * scale;
      }
    }
  }
}

void convex_upsample8_f32_ref(const float* flow, const float* mask, int H, int W, float* out) {
  const std::size_t HW = std::size_t(H) * W;
  const int Wo = 8 * W;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      // unfold(8*flow, 3x3, padding=1): neighbour k = ky*3+kx, zero outside.
      float nb[2][9];
      for (int k = 0; k < 9; ++k) {
        const int yy = y + k / 3 - 1, xx = x + k % 3 - 1;
        const bool in = yy >= 0 && yy < H && xx >= 0 && xx < W;
        for (int d = 0; d < 2; ++d) nb[d][k] = in ? 8.f * flow[d * HW + std::size_t(yy) * W + xx] : 0.f;
      }
      for (int sy = 0; sy < 8; ++sy)
        for (int sx = 0; sx < 8; ++sx) {
          float m[9], mx = -INFINITY;
          for (int k = 0; k < 9; ++k) {
            m[k] = mask[std::size_t(k * 64 + sy * 8 + sx) * HW + std::size_t(y) * W + x];
            mx = std::max(mx, m[k]);
          }
          float sum = 0.f;
          for (int k = 0; k < 9; ++k) sum += (m[k] = std::exp(m[k] - mx));
          float u = 0.f, v = 0.f;
          for (int k = 0; k < 9; ++k) {
            u += m[k] * nb[0][k];
            v += m[k] * nb[1][k];
          }
          const std::size_t o = std::size_t(8 * y + sy) * Wo + 8 * x + sx;
          out[o] = u / sum;
          out[HW * 64 + o] = v / sum;
        }
    }
}

void softmax_peak_f32_ref(const float* scores, std::size_t plane, int classes, int rows, int cols,
                          std::size_t row_stride, const float* values, int window, float* value, float* mass,
                          std::size_t out_stride) {
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const float* s = scores + std::size_t(r) * row_stride + c;
      int am = 0;
      float mx = s[0];
      for (int k = 1; k < classes; ++k)
        if (s[std::size_t(k) * plane] > mx) mx = s[std::size_t(k) * plane], am = k;
      double z = 0;
      for (int k = 0; k < classes; ++k) z += std::exp(double(s[std::size_t(k) * plane]) - mx);
      const int lo = window ? std::max(0, am - 1) : am, hi = window ? std::min(classes - 1, am + 1) : am;
      double pw = 0, pv = 0;
      for (int k = lo; k <= hi; ++k) {
        const double p = std::exp(double(s[std::size_t(k) * plane]) - mx);
        pw += p;
        pv += p * values[k];
      }
      value[std::size_t(r) * out_stride + c] = float(pv / pw);
      mass[std::size_t(r) * out_stride + c] = float(pw / z);
    }
}

}  // namespace ss::kernels
