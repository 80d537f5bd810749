// Optimized RAFT correlation. References: correlation_ref.cpp.
//
// Both lookups use one fact: the (2r+1)^2 sample points of a pixel sit at
// integer offsets from one centre, so they share the fractional weights and
// read a single (2r+2)^2 window of integer taps. We fetch (or, for the
// alternate path, compute) that window once and interpolate it separably:
// (2r+2)(2r+1) horizontal lerps then (2r+1)^2 vertical ones, instead of
// 4 (2r+1)^2 bounds-checked taps. Pixels are processed in blocks of kPB so
// each output channel is written as one contiguous run. The alternate path
// computes its window as (2r+2)^2 dot products on channels-last copies of f1
// and the f2 pyramid made in caller scratch at the start of each call.
// Compiled once per ISA; the public entry points, which validate the
// arguments, are in correlation.cpp.
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/correlation.h"
#include "kernels/correlation_internal.h"
#include "kernels/gemm.h"
#include "kernels/isa_kernels.h"
#include "kernels/simd_platform.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

namespace {

constexpr int kMaxRadius = kCorrMaxRadius;
constexpr int kMaxWin = 2 * kMaxRadius + 2;
constexpr int kPB = 16;                 // pixels per output block

// Window placement of one pixel at one level: integer top-left tap (xs, ys)
// and the shared fractional weights. Returns false when no tap can touch the
// plane (far outside, or NaN coordinates): the whole window is zero.
struct Window {
  long xs, ys;
  float fx, fy;
};
inline bool place_window(float cx, float cy, int radius, int h, int w, Window* win) {
  const float x0 = std::floor(cx), y0 = std::floor(cy);
  const int n = 2 * radius + 2;
  // A window that misses the plane entirely (also rejects NaN).
  if (!(x0 - radius + n - 1 >= 0.f && x0 - radius <= float(w - 1) && y0 - radius + n - 1 >= 0.f &&
        y0 - radius <= float(h - 1)))
    return false;
  win->xs = long(x0) - radius;
  win->ys = long(y0) - radius;
  win->fx = cx - x0;
  win->fy = cy - y0;
  return true;
}

// Bilinear interpolation of a (2r+2)^2 window D (row stride kMaxWin) into
// the (2r+1)^2 lookup channels of one pixel: res[(i*d + j) * kPB].
inline void interpolate_window(const float* D, int radius, float fx, float fy, float* res) {
  const int d = 2 * radius + 1;
  float hx[kMaxWin][kMaxWin];  // hx[row][i]: window row lerped along x
  const float gx = 1.f - fx, gy = 1.f - fy;
  for (int jj = 0; jj <= d; ++jj)
    for (int i = 0; i < d; ++i) hx[jj][i] = gx * D[jj * kMaxWin + i] + fx * D[jj * kMaxWin + i + 1];
  for (int i = 0; i < d; ++i)
    for (int j = 0; j < d; ++j) res[(i * d + j) * kPB] = gy * hx[j][i] + fy * hx[j + 1][i];
}

// Writes a block's lookup results res[ch][kPB] to out[ch][p0 .. p0+np).
inline void store_block(const float* res, int nch, int np, std::size_t HW1, std::size_t p0, float* out) {
  if (np == kPB) {  // fixed-size copies the compiler turns into vector moves
    for (int ch = 0; ch < nch; ++ch) std::memcpy(out + ch * HW1 + p0, res + ch * kPB, kPB * sizeof(float));
    return;
  }
  for (int ch = 0; ch < nch; ++ch) std::memcpy(out + ch * HW1 + p0, res + ch * kPB, np * sizeof(float));
}

// The (2r+2)^2 integer taps of one correlation plane, zero outside.
inline void fetch_window(const float* plane, int h, int w, const Window& win, int n, float* D) {
  const bool inside = win.xs >= 0 && win.ys >= 0 && win.xs + n <= w && win.ys + n <= h;
  if (inside) {
    for (int jj = 0; jj < n; ++jj) {
      const float* row = plane + (win.ys + jj) * w + win.xs;
      for (int ii = 0; ii < n; ++ii) D[jj * kMaxWin + ii] = row[ii];
    }
    return;
  }
  for (int jj = 0; jj < n; ++jj) {
    const long yy = win.ys + jj;
    for (int ii = 0; ii < n; ++ii) {
      const long xx = win.xs + ii;
      D[jj * kMaxWin + ii] = (yy >= 0 && yy < h && xx >= 0 && xx < w) ? plane[yy * w + xx] : 0.f;
    }
  }
}


// dst[q][c] = src[c][q] for q < hw, c < Cp (zero for c >= C), in 16x16 tiles;
// a work-shared loop, called inside a parallel region.
void transpose_to_hwc(const float* src, int C, std::size_t hw, std::size_t Cp, float* dst) {
  const long qblocks = long((hw + 15) / 16);
#pragma omp for schedule(static)
  for (long qb = 0; qb < qblocks; ++qb) {
    const std::size_t q0 = std::size_t(qb) * 16, nq = std::min<std::size_t>(16, hw - q0);
    for (std::size_t c0 = 0; c0 < Cp; c0 += 16)
      for (std::size_t q = q0; q < q0 + nq; ++q) {
        float* d = dst + q * Cp + c0;
        for (std::size_t c = c0; c < c0 + 16; ++c) d[c - c0] = c < std::size_t(C) ? src[c * hw + q] : 0.f;
      }
  }
}

// D[jj][ii] = <f1[:,p], f2[:, ys+jj, xs+ii]> * inv for in-plane taps, zero
// elsewhere. f1p: the pixel's Cp-vector; g: the level in HWC.
inline void dot_window_hwc(const float* f1p, std::size_t Cp, const float* g, int h, int w, const Window& win, int n,
                           float inv, float* D) {
  const long y_lo = std::max<long>(0, -win.ys), y_hi = std::min<long>(n, h - win.ys);  // valid rows [y_lo, y_hi)
  const long x_lo = std::max<long>(0, -win.xs), x_hi = std::min<long>(n, w - win.xs);
  for (int jj = 0; jj < n; ++jj)
    for (int ii = 0; ii < n; ++ii) D[jj * kMaxWin + ii] = 0.f;
  if (y_lo >= y_hi || x_lo >= x_hi) return;
  for (long jj = y_lo; jj < y_hi; ++jj) {
    const float* row = g + ((win.ys + jj) * w + win.xs) * Cp;
    float* drow = D + jj * kMaxWin;
    long ii = x_lo;
#if SS_ISA_AVX512
    // Four taps at a time: f1 is loaded once per 16 channels for four FMAs,
    // and four independent chains hide the FMA latency.
    for (; ii + 4 <= x_hi; ii += 4) {
      const float* t = row + ii * Cp;
      __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
      for (std::size_t c = 0; c < Cp; c += 16) {
        const __m512 f = _mm512_loadu_ps(f1p + c);
        a0 = _mm512_fmadd_ps(f, _mm512_loadu_ps(t + c), a0);
        a1 = _mm512_fmadd_ps(f, _mm512_loadu_ps(t + Cp + c), a1);
        a2 = _mm512_fmadd_ps(f, _mm512_loadu_ps(t + 2 * Cp + c), a2);
        a3 = _mm512_fmadd_ps(f, _mm512_loadu_ps(t + 3 * Cp + c), a3);
      }
      drow[ii] = _mm512_reduce_add_ps(a0) * inv;
      drow[ii + 1] = _mm512_reduce_add_ps(a1) * inv;
      drow[ii + 2] = _mm512_reduce_add_ps(a2) * inv;
      drow[ii + 3] = _mm512_reduce_add_ps(a3) * inv;
    }
    for (; ii < x_hi; ++ii) {
      const float* t = row + ii * Cp;
      __m512 a0 = _mm512_setzero_ps();
      for (std::size_t c = 0; c < Cp; c += 16) a0 = _mm512_fmadd_ps(_mm512_loadu_ps(f1p + c), _mm512_loadu_ps(t + c), a0);
      drow[ii] = _mm512_reduce_add_ps(a0) * inv;
    }
#else
    for (; ii < x_hi; ++ii) {
      const float* t = row + ii * Cp;
      float acc[16] = {};  // 16 partial sums the compiler can keep in vector lanes
      for (std::size_t c = 0; c < Cp; c += 16)
        for (int k = 0; k < 16; ++k) acc[k] += f1p[c + k] * t[c + k];
      float sum = 0.f;
      for (int k = 0; k < 16; ++k) sum += acc[k];
      drow[ii] = sum * inv;
    }
#endif
  }
}

}  // namespace

void corr_all_pairs_f32_opt(const float* f1, const float* f2, int C, int H, int W, float* corr) {
  // corr (HW x HW) = (f1^T / sqrt(C)) (HW x C) * f2 (C x HW): f2's CHW rows are
  // already the micro-kernel's B rows (stride HW), and A panels of kGemmMR
  // pixels are packed on the stack per block, so nothing is allocated.
  const std::size_t HW = std::size_t(H) * W;
  if (HW == 0 || C <= 0) return;
  const float inv = 1.f / std::sqrt(float(C));
  constexpr int KC = 256;
  // Columns per chunk: the chunk's B block (C x cols) stays in L2 while every
  // A panel streams past it.
  const std::size_t cols = std::clamp<std::size_t>((std::size_t(128) << 10) / std::max(C, 1) / kGemmNR * kGemmNR,
                                                   kGemmNR, 64 * kGemmNR);
  const long chunks = long((HW + cols - 1) / cols);
  const long pblocks = long((HW + kGemmMR - 1) / kGemmMR);
#pragma omp parallel
  {
    alignas(64) float A[KC * kGemmMR];
    // Rows of f1 block outermost when there are few column chunks, so both
    // threads have work on small images.
#pragma omp for schedule(static) collapse(2)
    for (long ch = 0; ch < chunks; ++ch)
      for (long pb = 0; pb < pblocks; ++pb) {
        const std::size_t q0 = std::size_t(ch) * cols;
        const std::size_t qn = std::min(cols, HW - q0);
        const std::size_t p0 = std::size_t(pb) * kGemmMR;
        const int mr = int(std::min<std::size_t>(kGemmMR, HW - p0));
        for (int k0 = 0; k0 < C; k0 += KC) {
          const int kc = std::min(KC, C - k0);
          for (int c = 0; c < kc; ++c) {
            const float* src = f1 + std::size_t(k0 + c) * HW + p0;
            for (int r = 0; r < kGemmMR; ++r) A[c * kGemmMR + r] = r < mr ? src[r] * inv : 0.f;
          }
          GemmTile t;
          t.ldb = HW;
          t.ldc = HW;
          t.mr = mr;
          t.first = k0 == 0;
          t.last = k0 + kc >= C;
          for (std::size_t q = q0; q < q0 + qn; q += kGemmNR) {
            t.nr = int(std::min<std::size_t>(kGemmNR, q0 + qn - q));
            f32_gemm_tile(kc, A, f2 + std::size_t(k0) * HW + q, corr + p0 * HW + q, t);
          }
        }
      }
  }
}

void corr_lookup_f32_opt(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out) {
  const std::size_t HW1 = std::size_t(H1) * W1;
  const int d = 2 * radius + 1, n = d + 1, nch = pyr.levels * d * d;
  const long blocks = long((HW1 + kPB - 1) / kPB);
#pragma omp parallel
  {
    alignas(64) float D[kMaxWin * kMaxWin];
    alignas(64) float res[8 * (2 * kMaxRadius + 1) * (2 * kMaxRadius + 1) * kPB];
#pragma omp for schedule(static)
    for (long b = 0; b < blocks; ++b) {
      const std::size_t p0 = std::size_t(b) * kPB;
      const int np = int(std::min<std::size_t>(kPB, HW1 - p0));
      for (int k = 0; k < np; ++k) {
        const std::size_t p = p0 + k;
        for (int l = 0; l < pyr.levels; ++l) {
          const int h = pyr.h[l], w = pyr.w[l];
          const float s = 1.f / float(1 << l);
          float* r = res + std::size_t(l) * d * d * kPB + k;
          Window win;
          if (!place_window(coords[p] * s, coords[HW1 + p] * s, radius, h, w, &win)) {
            for (int c = 0; c < d * d; ++c) r[c * kPB] = 0.f;
            continue;
          }
          fetch_window(pyr.data[l] + p * std::size_t(h) * w, h, w, win, n, D);
          interpolate_window(D, radius, win.fx, win.fy, r);
        }
      }
      store_block(res, nch, np, HW1, p0, out);
    }
  }
}

void corr_lookup_alt_f32_opt(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                             int radius, float* out, float* scratch) {
  const std::size_t HW1 = std::size_t(H1) * W1;
  const std::size_t Cp = corr_padded_channels(C);
  float* f1t = scratch;  // (HW1, Cp)
  float* f2t[8];         // level l: (h*w, Cp)
  f2t[0] = f1t + HW1 * Cp;
  for (int l = 1; l < f2.levels; ++l) f2t[l] = f2t[l - 1] + std::size_t(f2.h[l - 1]) * f2.w[l - 1] * Cp;
  const int d = 2 * radius + 1, n = d + 1, nch = f2.levels * d * d;
  const float inv = 1.f / std::sqrt(float(C));
  const long blocks = long((HW1 + kPB - 1) / kPB);
#pragma omp parallel
  {
    transpose_to_hwc(f1, C, HW1, Cp, f1t);
    for (int l = 0; l < f2.levels; ++l) transpose_to_hwc(f2.data[l], C, std::size_t(f2.h[l]) * f2.w[l], Cp, f2t[l]);
    alignas(64) float D[kMaxWin * kMaxWin];
    alignas(64) float res[8 * (2 * kMaxRadius + 1) * (2 * kMaxRadius + 1) * kPB];
#pragma omp for schedule(static)
    for (long b = 0; b < blocks; ++b) {
      const std::size_t p0 = std::size_t(b) * kPB;
      const int np = int(std::min<std::size_t>(kPB, HW1 - p0));
      // Level outermost: consecutive pixels' windows overlap, so at one level
      // most of the next window's taps are still in L1.
      for (int l = 0; l < f2.levels; ++l) {
        const int h = f2.h[l], w = f2.w[l];
        const float s = 1.f / float(1 << l);
        for (int k = 0; k < np; ++k) {
          const std::size_t p = p0 + k;
          float* r = res + std::size_t(l) * d * d * kPB + k;
          Window win;
          if (!place_window(coords[p] * s, coords[HW1 + p] * s, radius, h, w, &win)) {
            for (int c = 0; c < d * d; ++c) r[c * kPB] = 0.f;
            continue;
          }
          dot_window_hwc(f1t + p * Cp, Cp, f2t[l], h, w, win, n, inv, D);
          interpolate_window(D, radius, win.fx, win.fy, r);
        }
      }
      store_block(res, nch, np, HW1, p0, out);
    }
  }
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
