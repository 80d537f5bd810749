// Optimized RAFT correlation. References: correlation_ref.cpp.
//
// Both lookups use one fact: the (2r+1)^2 sample points of a pixel sit at
// integer offsets from one centre, so they share the fractional weights and
// read a single (2r+2)^2 window of integer taps. We fetch (or, for the
// alternate path, compute) that window once and interpolate it separably:
// (2r+2)(2r+1) horizontal lerps then (2r+1)^2 vertical ones, instead of
// 4 (2r+1)^2 bounds-checked taps. Pixels are processed in blocks of kPB so
// each output channel is written as one contiguous run.
#include "kernels/correlation.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/gemm.h"
#include "kernels/kernel_path.h"
#include "nn/error.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace ss::kernels {

namespace {

constexpr int kMaxRadius = 7;           // window side 2r+2 <= 16: one zmm per window row
constexpr int kMaxWin = 2 * kMaxRadius + 2;
constexpr int kPB = 16;                 // pixels per output block

void check_radius(int radius) {
  if (radius < 0 || radius > kMaxRadius) throw Error(ErrorKind::Internal, "corr lookup: radius must be in [0, 7]");
}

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

// Alternate path: D[jj][ii] = <f1[:,p], f2[:, ys+jj, xs+ii]> * inv, zero
// outside. Channel-outer so every f2 access is a run of 2r+2 floats of one row.
inline void dot_window(const float* f1p, std::size_t HW1, int C, const float* g, int h, int w, const Window& win,
                       int n, float inv, float* D) {
  const long y_lo = std::max<long>(0, -win.ys), y_hi = std::min<long>(n, h - win.ys);  // valid rows [y_lo, y_hi)
  const long x_lo = std::max<long>(0, -win.xs), x_hi = std::min<long>(n, w - win.xs);
  for (int jj = 0; jj < n; ++jj)
    for (int ii = 0; ii < n; ++ii) D[jj * kMaxWin + ii] = 0.f;
  if (y_lo >= y_hi || x_lo >= x_hi) return;
  const std::size_t hw = std::size_t(h) * w;
#if defined(__AVX512F__)
  // One zmm accumulator per window row; lanes [x_lo, x_hi) are the in-plane taps.
  const __mmask16 m = __mmask16(((1u << x_hi) - 1) & ~((1u << x_lo) - 1));
  __m512 acc[kMaxWin];
  for (int jj = 0; jj < kMaxWin; ++jj) acc[jj] = _mm512_setzero_ps();
  const float* base = g + win.ys * w + win.xs;  // may point before g; only masked lanes are read
  const int ny = int(y_hi - y_lo);
  if (n <= 8 && ny == n) {
    // Full-height window of side <= 8 (radius <= 3): fixed-count inner loop.
    for (int c = 0; c < C; ++c) {
      const __m512 f = _mm512_set1_ps(f1p[c * HW1]);
      const float* row = base + c * hw;
#pragma GCC unroll 8
      for (int jj = 0; jj < 8; ++jj)
        if (jj < n) acc[jj] = _mm512_fmadd_ps(f, _mm512_maskz_loadu_ps(m, row + jj * w), acc[jj]);
    }
  } else {
    for (int c = 0; c < C; ++c) {
      const __m512 f = _mm512_set1_ps(f1p[c * HW1]);
      const float* row = base + c * hw;
      for (long jj = y_lo; jj < y_hi; ++jj)
        acc[jj] = _mm512_fmadd_ps(f, _mm512_maskz_loadu_ps(m, row + jj * w), acc[jj]);
    }
  }
  const __m512 vinv = _mm512_set1_ps(inv);
  for (long jj = y_lo; jj < y_hi; ++jj) _mm512_storeu_ps(D + jj * kMaxWin, _mm512_mul_ps(acc[jj], vinv));
#else
  float acc[kMaxWin][kMaxWin] = {};
  for (int c = 0; c < C; ++c) {
    const float f = f1p[c * HW1];
    const float* plane = g + c * hw;
    for (long jj = y_lo; jj < y_hi; ++jj) {
      const float* row = plane + (win.ys + jj) * w + win.xs;
      for (long ii = x_lo; ii < x_hi; ++ii) acc[jj][ii] += f * row[ii];
    }
  }
  for (long jj = y_lo; jj < y_hi; ++jj)
    for (long ii = x_lo; ii < x_hi; ++ii) D[jj * kMaxWin + ii] = acc[jj][ii] * inv;
#endif
}

}  // namespace

void corr_all_pairs_f32(const float* f1, const float* f2, int C, int H, int W, float* corr) {
  if (reference_mode()) {
    corr_all_pairs_f32_ref(f1, f2, C, H, W, corr);
    return;
  }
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

void corr_lookup_f32(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out) {
  if (reference_mode()) {
    corr_lookup_f32_ref(pyr, H1, W1, coords, radius, out);
    return;
  }
  check_radius(radius);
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

void corr_lookup_alt_f32(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                         int radius, float* out, float* scratch) {
  if (reference_mode()) {
    corr_lookup_alt_f32_ref(f1, C, H1, W1, f2, coords, radius, out);
    return;
  }
  check_radius(radius);
  const std::size_t HW1 = std::size_t(H1) * W1;
  const int d = 2 * radius + 1, n = d + 1, nch = f2.levels * d * d;
  const float inv = 1.f / std::sqrt(float(C));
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
        for (int l = 0; l < f2.levels; ++l) {
          const int h = f2.h[l], w = f2.w[l];
          const float s = 1.f / float(1 << l);
          float* r = res + std::size_t(l) * d * d * kPB + k;
          Window win;
          if (!place_window(coords[p] * s, coords[HW1 + p] * s, radius, h, w, &win)) {
            for (int c = 0; c < d * d; ++c) r[c * kPB] = 0.f;
            continue;
          }
          dot_window(f1 + p, HW1, C, f2.data[l], h, w, win, n, inv, D);
          interpolate_window(D, radius, win.fx, win.fy, r);
        }
      }
      store_block(res, nch, np, HW1, p0, out);
    }
  }
}

// The alternate lookup keeps its window accumulators in registers and its
// per-block results on the stack, so it needs no caller scratch.
std::size_t corr_lookup_alt_scratch_floats(int C, int H1, int W1, int radius) { return 0; }

}  // namespace ss::kernels
