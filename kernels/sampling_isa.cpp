// Optimized sampling, pooling and upsampling; references in sampling_ref.cpp.
// All are memory-bound, so the work is: OpenMP over rows/blocks so both cores
// stream, AVX-512 where the access pattern needs shuffles/gathers the
// compiler will not produce, and the same arithmetic order as the reference
// where that makes the results bit-identical (pooling). Compiled once per
// ISA; the public entry points are in sampling.cpp.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "kernels/isa_kernels.h"
#include "kernels/simd_math.h"
#include "kernels/simd_platform.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

void bilinear_sample_zeros_f32_opt(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                               float* out) {
  // Per block of points: tap indices and weights once, then every channel
  // reuses them (the reference recomputes them per channel).
  constexpr int B = 64;
  const long blocks = (long(N) + B - 1) / B;
  const std::size_t HW = std::size_t(H) * W;
#pragma omp parallel for schedule(static)
  for (long b = 0; b < blocks; ++b) {
    const int n0 = int(b * B), nb = std::min(B, N - n0);
    alignas(64) int32_t idx[B];
    alignas(64) float w[4][B];
    alignas(64) uint8_t ok[4][B];
    for (int k = 0; k < nb; ++k) {
      const float x = xs[n0 + k], y = ys[n0 + k];
      const float x0f = std::floor(x), y0f = std::floor(y);
      const bool reach = x0f >= -1.f && x0f <= float(W - 1) && y0f >= -1.f && y0f <= float(H - 1);
      if (!reach) {
        idx[k] = 0;
        for (int t = 0; t < 4; ++t) ok[t][k] = 0, w[t][k] = 0.f;
        continue;
      }
      const int x0 = int(x0f), y0 = int(y0f);
      const float wx1 = x - x0f, wx0 = (x0f + 1.f) - x, wy1 = y - y0f, wy0 = (y0f + 1.f) - y;
      const bool xa = x0 >= 0, xb = x0 + 1 < W, ya = y0 >= 0, yb = y0 + 1 < H;
      idx[k] = y0 * W + x0;  // may be negative: only taps with ok set are read
      ok[0][k] = xa && ya, ok[1][k] = xb && ya, ok[2][k] = xa && yb, ok[3][k] = xb && yb;
      w[0][k] = wx0 * wy0, w[1][k] = wx1 * wy0, w[2][k] = wx0 * wy1, w[3][k] = wx1 * wy1;
    }
    const long off[4] = {0, 1, W, long(W) + 1};
    for (int c = 0; c < C; ++c) {
      const float* p = img + c * HW;
      float* o = out + std::size_t(c) * N + n0;
      for (int k = 0; k < nb; ++k) {
        float v = 0.f;
        for (int t = 0; t < 4; ++t)
          if (ok[t][k]) v += p[idx[k] + off[t]] * w[t][k];
        o[k] = v;
      }
    }
  }
}

void avg_pool2x2_f32_opt(const float* in, int N, int H, int W, float* out) {
  const int Ho = H / 2, Wo = W / 2;
  const long rows = long(N) * Ho;
#pragma omp parallel for schedule(static)
  for (long r = 0; r < rows; ++r) {
    const long n = r / Ho, y = r % Ho;
    const float* a = in + (std::size_t(n) * H + 2 * y) * W;
    const float* b = a + W;
    float* o = out + std::size_t(r) * Wo;
    int x = 0;
#if SS_ISA_AVX512
    // Deinterleave 32 inputs of each row into even/odd lanes and sum in the
    // reference's order ((a0 + a1) + b0) + b1, so results are bit-identical.
    const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i od = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    const __m512 q = _mm512_set1_ps(0.25f);
    for (; x + 16 <= Wo; x += 16) {
      const __m512 a0 = _mm512_loadu_ps(a + 2 * x), a1 = _mm512_loadu_ps(a + 2 * x + 16);
      const __m512 b0 = _mm512_loadu_ps(b + 2 * x), b1 = _mm512_loadu_ps(b + 2 * x + 16);
      __m512 s = _mm512_add_ps(_mm512_permutex2var_ps(a0, ev, a1), _mm512_permutex2var_ps(a0, od, a1));
      s = _mm512_add_ps(s, _mm512_permutex2var_ps(b0, ev, b1));
      s = _mm512_add_ps(s, _mm512_permutex2var_ps(b0, od, b1));
      _mm512_storeu_ps(o + x, _mm512_mul_ps(s, q));
    }
#endif
    for (; x < Wo; ++x) o[x] = (a[2 * x] + a[2 * x + 1] + b[2 * x] + b[2 * x + 1]) * 0.25f;
  }
}

void max_pool2x2_ceil_f32_opt(const float* in, int N, int H, int W, float* out) {
  const int Ho = (H + 1) / 2, Wo = (W + 1) / 2;
  const int Wfull = W / 2;  // output columns whose window has both input columns
  const long rows = long(N) * Ho;
#pragma omp parallel for schedule(static)
  for (long r = 0; r < rows; ++r) {
    const long n = r / Ho, y = r % Ho;
    const float* a = in + (std::size_t(n) * H + 2 * y) * W;
    // The last window row of an odd-height input is clipped to one row.
    const float* b = (2 * y + 1 < H) ? a + W : a;
    float* o = out + std::size_t(r) * Wo;
    int x = 0;
#if SS_ISA_AVX512
    const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i od = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    for (; x + 16 <= Wfull; x += 16) {
      const __m512 a0 = _mm512_loadu_ps(a + 2 * x), a1 = _mm512_loadu_ps(a + 2 * x + 16);
      const __m512 b0 = _mm512_loadu_ps(b + 2 * x), b1 = _mm512_loadu_ps(b + 2 * x + 16);
      const __m512 m = _mm512_max_ps(_mm512_max_ps(_mm512_permutex2var_ps(a0, ev, a1), _mm512_permutex2var_ps(a0, od, a1)),
                                     _mm512_max_ps(_mm512_permutex2var_ps(b0, ev, b1), _mm512_permutex2var_ps(b0, od, b1)));
      _mm512_storeu_ps(o + x, m);
    }
#endif
    for (; x < Wfull; ++x)
      o[x] = std::max(std::max(a[2 * x], a[2 * x + 1]), std::max(b[2 * x], b[2 * x + 1]));
    if (Wo > Wfull) o[Wfull] = std::max(a[2 * Wfull], b[2 * Wfull]);  // clipped last column
  }
}

void upsample_bilinear_ac_f32_opt(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out) {
  const float ry = Ho > 1 ? float(H - 1) / float(Ho - 1) : 0.f;
  const float rx = Wo > 1 ? float(W - 1) / float(Wo - 1) : 0.f;
  const long rows = long(C) * Ho;
  constexpr int CB = 256;  // column tables on the stack, per 256 output columns
#pragma omp parallel for schedule(static)
  for (long r = 0; r < rows; ++r) {
    const long c = r / Ho, y = r % Ho;
    const float sy = ry * y;
    const int y0 = std::min(int(sy), H - 1);
    const int y1 = y0 + (y0 < H - 1 ? 1 : 0);
    const float ly = sy - y0, gy = 1.f - ly;
    const float* p0 = in + (std::size_t(c) * H + y0) * W;
    const float* p1 = in + (std::size_t(c) * H + y1) * W;
    float* o = out + std::size_t(r) * Wo;
    for (int xb = 0; xb < Wo; xb += CB) {
      const int nx = std::min(CB, Wo - xb);
      int x0[CB], x1[CB];
      float lx[CB];
      for (int k = 0; k < nx; ++k) {
        const float sx = rx * (xb + k);
        x0[k] = std::min(int(sx), W - 1);
        x1[k] = x0[k] + (x0[k] < W - 1 ? 1 : 0);
        lx[k] = sx - x0[k];
      }
      for (int k = 0; k < nx; ++k) {
        const float t = (1.f - lx[k]) * p0[x0[k]] + lx[k] * p0[x1[k]];
        const float u = (1.f - lx[k]) * p1[x0[k]] + lx[k] * p1[x1[k]];
        o[xb + k] = (gy * t + ly * u) * scale;
      }
    }
  }
}

void convex_upsample8_f32_opt(const float* flow, const float* mask, int H, int W, float* out) {
  const std::size_t HW = std::size_t(H) * W;
  const int Wo = 8 * W;
#if SS_ISA_AVX512
  // 16 coarse pixels of one row per step: the 9 neighbour flows are loaded
  // once and shared by all 64 sub-pixels; the 9-way softmax runs in lanes.
  const long xblocks = (W + 15) / 16;
  const long work = long(H) * xblocks;
#pragma omp parallel for schedule(static)
  for (long wi = 0; wi < work; ++wi) {
    const int y = int(wi / xblocks), x0 = int((wi % xblocks) * 16);
    const int nx = std::min(16, W - x0);
    __m512 nb[2][9];
    for (int k = 0; k < 9; ++k) {
      const int yy = y + k / 3 - 1, dx = k % 3 - 1;
      // lanes whose neighbour column x0+l+dx lies in [0, W)
      uint32_t lanes = (nx == 16 ? 0xFFFFu : (1u << nx) - 1);
      if (x0 + dx < 0) lanes &= ~1u;
      const int last_ok = W - 1 - dx - x0;  // lane l valid iff l <= last_ok
      if (last_ok < 15) lanes &= (last_ok >= 0 ? (2u << last_ok) - 1 : 0u);
      for (int d = 0; d < 2; ++d) {
        if (yy < 0 || yy >= H) {
          nb[d][k] = _mm512_setzero_ps();
          continue;
        }
        const float* row = flow + d * HW + std::size_t(yy) * W + x0 + dx;  // lane 0 may point one before the row
        nb[d][k] = _mm512_mul_ps(_mm512_maskz_loadu_ps(__mmask16(lanes), row), _mm512_set1_ps(8.f));
      }
    }
    const __mmask16 mx = __mmask16(nx == 16 ? 0xFFFFu : (1u << nx) - 1);
    const float* mbase = mask + std::size_t(y) * W + x0;
    alignas(64) float tu[8][16], tv[8][16];
    for (int sy = 0; sy < 8; ++sy) {
      for (int sx = 0; sx < 8; ++sx) {
        __m512 m[9];
        for (int k = 0; k < 9; ++k) m[k] = _mm512_maskz_loadu_ps(mx, mbase + std::size_t(k * 64 + sy * 8 + sx) * HW);
        __m512 mmax = m[0];
        for (int k = 1; k < 9; ++k) mmax = _mm512_max_ps(mmax, m[k]);
        __m512 sum = _mm512_setzero_ps(), u = _mm512_setzero_ps(), v = _mm512_setzero_ps();
        for (int k = 0; k < 9; ++k) {
          const __m512 e = f32_exp_avx512(_mm512_sub_ps(m[k], mmax));
          sum = _mm512_add_ps(sum, e);
          u = _mm512_fmadd_ps(e, nb[0][k], u);
          v = _mm512_fmadd_ps(e, nb[1][k], v);
        }
        _mm512_store_ps(tu[sx], _mm512_div_ps(u, sum));
        _mm512_store_ps(tv[sx], _mm512_div_ps(v, sum));
      }
      float* ou = out + std::size_t(8 * y + sy) * Wo + 8 * x0;
      float* ov = ou + HW * 64;
      for (int l = 0; l < nx; ++l)
        for (int sx = 0; sx < 8; ++sx) {
          ou[8 * l + sx] = tu[sx][l];
          ov[8 * l + sx] = tv[sx][l];
        }
    }
  }
#else
  // Portable path: the reference's loop, parallel over coarse rows.
#pragma omp parallel for schedule(static)
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      float nb[2][9];
      for (int k = 0; k < 9; ++k) {
        const int yy = y + k / 3 - 1, xx = x + k % 3 - 1;
        const bool ok = yy >= 0 && yy < H && xx >= 0 && xx < W;
        for (int d = 0; d < 2; ++d) nb[d][k] = ok ? 8.f * flow[d * HW + std::size_t(yy) * W + xx] : 0.f;
      }
      for (int sy = 0; sy < 8; ++sy)
        for (int sx = 0; sx < 8; ++sx) {
          float m[9], mmax = -INFINITY;
          for (int k = 0; k < 9; ++k) {
            m[k] = mask[std::size_t(k * 64 + sy * 8 + sx) * HW + std::size_t(y) * W + x];
            mmax = std::max(mmax, m[k]);
          }
          float sum = 0.f, u = 0.f, v = 0.f;
          for (int k = 0; k < 9; ++k) {
            const float e = std::exp(m[k] - mmax);
            sum += e;
            u += e * nb[0][k];
            v += e * nb[1][k];
          }
          const std::size_t o = std::size_t(8 * y + sy) * Wo + 8 * x + sx;
          out[o] = u / sum;
          out[HW * 64 + o] = v / sum;
        }
    }
  }
#endif
}

namespace {

// One pixel of softmax_peak, in float: the tail and the scalar ISA copies.
inline void softmax_peak_one(const float* s, std::size_t plane, int classes, const float* values, int window,
                             float* value, float* mass) {
  int am = 0;
  float mx = s[0];
  for (int k = 1; k < classes; ++k)
    if (s[std::size_t(k) * plane] > mx) mx = s[std::size_t(k) * plane], am = k;
  float z = 0.f, pw = 0.f, pv = 0.f;
  const int lo = window ? am - 1 : am, hi = window ? am + 1 : am;
  for (int k = 0; k < classes; ++k) {
    const float e = std::exp(s[std::size_t(k) * plane] - mx);
    z += e;
    if (k >= lo && k <= hi) pw += e, pv += e * values[k];
  }
  *value = pv / pw;
  *mass = pw / z;
}

}  // namespace

// Two passes over the class planes per vector of pixels: max and first
// argmax, then exp, the partition sum and the window's sums in one sweep.
// The planes of one row chunk (classes x 16 floats) stay in L1 between them.
void softmax_peak_f32_opt(const float* scores, std::size_t plane, int classes, int rows, int cols,
                          std::size_t row_stride, const float* values, int window, float* value, float* mass,
                          std::size_t out_stride) {
  // The window's offsets around the argmax (the vector paths; the scalar tail
  // takes `window` itself).
  [[maybe_unused]] const int wlo = window ? -1 : 0, whi = window ? 1 : 0;
#pragma omp parallel for schedule(static)
  for (int r = 0; r < rows; ++r) {
    const float* srow = scores + std::size_t(r) * row_stride;
    float* vrow = value + std::size_t(r) * out_stride;
    float* mrow = mass + std::size_t(r) * out_stride;
    int c = 0;
#if SS_ISA_AVX512
    for (; c + 16 <= cols; c += 16) {
      const float* s = srow + c;
      __m512 mx = _mm512_loadu_ps(s);
      __m512i am = _mm512_setzero_si512();
      for (int k = 1; k < classes; ++k) {
        const __m512 v = _mm512_loadu_ps(s + std::size_t(k) * plane);
        const __mmask16 gt = _mm512_cmp_ps_mask(v, mx, _CMP_GT_OQ);
        mx = _mm512_mask_mov_ps(mx, gt, v);
        am = _mm512_mask_mov_epi32(am, gt, _mm512_set1_epi32(k));
      }
      const __m512i lo = _mm512_add_epi32(am, _mm512_set1_epi32(wlo)), hi = _mm512_add_epi32(am, _mm512_set1_epi32(whi));
      __m512 z = _mm512_setzero_ps(), pw = z, pv = z;
      for (int k = 0; k < classes; ++k) {
        const __m512 e = f32_exp_avx512(_mm512_sub_ps(_mm512_loadu_ps(s + std::size_t(k) * plane), mx));
        z = _mm512_add_ps(z, e);
        const __m512i kv = _mm512_set1_epi32(k);
        const __mmask16 in = _mm512_cmple_epi32_mask(lo, kv) & _mm512_cmpge_epi32_mask(hi, kv);
        pw = _mm512_mask_add_ps(pw, in, pw, e);
        pv = _mm512_mask3_fmadd_ps(e, _mm512_set1_ps(values[k]), pv, in);  // lanes outside keep pv
      }
      _mm512_storeu_ps(vrow + c, _mm512_div_ps(pv, pw));
      _mm512_storeu_ps(mrow + c, _mm512_div_ps(pw, z));
    }
#elif SS_ISA_AVX2
    for (; c + 8 <= cols; c += 8) {
      const float* s = srow + c;
      __m256 mx = _mm256_loadu_ps(s);
      __m256 am = _mm256_setzero_ps();  // class indices as floats: exact below 2^24
      for (int k = 1; k < classes; ++k) {
        const __m256 v = _mm256_loadu_ps(s + std::size_t(k) * plane);
        const __m256 gt = _mm256_cmp_ps(v, mx, _CMP_GT_OQ);
        mx = _mm256_blendv_ps(mx, v, gt);
        am = _mm256_blendv_ps(am, _mm256_set1_ps(float(k)), gt);
      }
      const __m256 lo = _mm256_add_ps(am, _mm256_set1_ps(float(wlo))), hi = _mm256_add_ps(am, _mm256_set1_ps(float(whi)));
      __m256 z = _mm256_setzero_ps(), pw = z, pv = z;
      for (int k = 0; k < classes; ++k) {
        const __m256 e = f32_exp_avx2(_mm256_sub_ps(_mm256_loadu_ps(s + std::size_t(k) * plane), mx));
        z = _mm256_add_ps(z, e);
        const __m256 kv = _mm256_set1_ps(float(k));
        const __m256 in = _mm256_and_ps(_mm256_cmp_ps(lo, kv, _CMP_LE_OQ), _mm256_cmp_ps(hi, kv, _CMP_GE_OQ));
        const __m256 ew = _mm256_and_ps(e, in);
        pw = _mm256_add_ps(pw, ew);
        pv = _mm256_fmadd_ps(ew, _mm256_set1_ps(values[k]), pv);
      }
      _mm256_storeu_ps(vrow + c, _mm256_div_ps(pv, pw));
      _mm256_storeu_ps(mrow + c, _mm256_div_ps(pw, z));
    }
#endif
    for (; c < cols; ++c) softmax_peak_one(srow + c, plane, classes, values, window, vrow + c, mrow + c);
  }
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
