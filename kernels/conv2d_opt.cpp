// Optimized convolution: an implicit-im2col packed GEMM.
//   out (O, P=Ho*Wo) = W (O, K=in_c*kh*kw) x col (K, P)
// W is packed once (conv2d_pack) into kConvMR-row panels; col is packed per
// thread, one chunk of pixel columns and one kConvKC block of K at a time,
// into kConvNR-wide panels in caller scratch, so no call allocates and the
// scratch stays small whatever the image size. The micro-kernel keeps an
// MR x NR tile of outputs in registers with NR along the contiguous pixel axis,
// so stores go straight into the CHW output (or a channel slice of it).
#include <omp.h>

#include <algorithm>
#include <cstring>

#include "kernels/conv2d.h"
#include "kernels/conv2d_internal.h"

#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#elif defined(__ARM_NEON)
#include <arm_neon.h>
#endif

namespace ss::kernels {

namespace {

struct TileArgs {
  std::size_t ldc;     // row stride of C (= P)
  int mr, nr;          // valid rows / columns of this tile
  const float* bias;   // kConvMR values (already offset to the block)
  bool first, last;    // first K block: start from bias; last: apply activation
  Activation act;
};

// Sigmoid/Tanh are rare (GRU gates) and cheap next to the K-long reduction,
// so they run as a scalar pass over the finished tile.
inline void finish_tile_scalar_act(float* C, const TileArgs& t) {
  if (!t.last || (t.act != Activation::Sigmoid && t.act != Activation::Tanh)) return;
  for (int r = 0; r < t.mr; ++r)
    for (int n = 0; n < t.nr; ++n) C[r * t.ldc + n] = apply_activation(t.act, C[r * t.ldc + n]);
}

// Portable micro-kernel; also the tail-free reference shape every SIMD
// variant must match. A: [kc][kConvMR], B: [kc][kConvNR].
[[maybe_unused]] void f32_gemm_tile_scalar(int kc, const float* A, const float* B, float* C, const TileArgs& t) {
  float acc[kConvMR][kConvNR];
  for (int r = 0; r < kConvMR; ++r)
    for (int n = 0; n < kConvNR; ++n)
      acc[r][n] = t.first ? t.bias[r] : (r < t.mr && n < t.nr ? C[r * t.ldc + n] : 0.f);
  for (int k = 0; k < kc; ++k)
    for (int r = 0; r < kConvMR; ++r) {
      const float a = A[k * kConvMR + r];
      for (int n = 0; n < kConvNR; ++n) acc[r][n] += a * B[k * kConvNR + n];
    }
  const bool relu = t.last && t.act == Activation::ReLU;
  for (int r = 0; r < t.mr; ++r)
    for (int n = 0; n < t.nr; ++n) C[r * t.ldc + n] = relu ? (acc[r][n] > 0.f ? acc[r][n] : 0.f) : acc[r][n];
  finish_tile_scalar_act(C, t);
}

#if defined(__AVX512F__)
// 12 x 32: 24 zmm accumulators hide the 4-cycle FMA latency on two FMA pipes;
// per k step 2 vector loads of B and 12 broadcast loads of A feed 24 FMAs.
void f32_gemm_12x32_avx512(int kc, const float* A, const float* B, float* C, const TileArgs& t) {
  static_assert(kConvMR == 12 && kConvNR == 32, "tile mismatch");
  const __mmask16 m0 = t.nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << t.nr) - 1);
  const __mmask16 m1 = t.nr >= 32 ? __mmask16(0xFFFF) : t.nr > 16 ? __mmask16((1u << (t.nr - 16)) - 1) : 0;
  __m512 c[12][2];
#pragma GCC unroll 12
  for (int r = 0; r < 12; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = _mm512_set1_ps(t.bias[r]);
    } else if (r < t.mr) {
      c[r][0] = _mm512_maskz_loadu_ps(m0, C + r * t.ldc);
      c[r][1] = _mm512_maskz_loadu_ps(m1, C + r * t.ldc + 16);
    } else {
      c[r][0] = c[r][1] = _mm512_setzero_ps();
    }
  }
  for (int k = 0; k < kc; ++k) {
    const __m512 b0 = _mm512_loadu_ps(B + k * 32), b1 = _mm512_loadu_ps(B + k * 32 + 16);
    const float* a = A + k * 12;
#pragma GCC unroll 12
    for (int r = 0; r < 12; ++r) {
      const __m512 av = _mm512_set1_ps(a[r]);
      c[r][0] = _mm512_fmadd_ps(av, b0, c[r][0]);
      c[r][1] = _mm512_fmadd_ps(av, b1, c[r][1]);
    }
  }
  const bool relu = t.last && t.act == Activation::ReLU;
  const __m512 z = _mm512_setzero_ps();
#pragma GCC unroll 12
  for (int r = 0; r < 12; ++r) {
    if (r >= t.mr) break;
    __m512 v0 = c[r][0], v1 = c[r][1];
    if (relu) {
      v0 = _mm512_max_ps(v0, z);
      v1 = _mm512_max_ps(v1, z);
    }
    _mm512_mask_storeu_ps(C + r * t.ldc, m0, v0);
    _mm512_mask_storeu_ps(C + r * t.ldc + 16, m1, v1);
  }
  finish_tile_scalar_act(C, t);
}
#elif defined(__AVX2__) && defined(__FMA__)
// 6 x 16: 12 ymm accumulators, 2 B loads + 6 A broadcasts per 12 FMAs.
void f32_gemm_6x16_avx2(int kc, const float* A, const float* B, float* C, const TileArgs& t) {
  static_assert(kConvMR == 6 && kConvNR == 16, "tile mismatch");
  alignas(32) static const int kLane[16] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15};
  const __m256i n = _mm256_set1_epi32(t.nr);
  const __m256i m0 = _mm256_cmpgt_epi32(n, _mm256_load_si256((const __m256i*)kLane));
  const __m256i m1 = _mm256_cmpgt_epi32(n, _mm256_load_si256((const __m256i*)(kLane + 8)));
  __m256 c[6][2];
#pragma GCC unroll 6
  for (int r = 0; r < 6; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = _mm256_set1_ps(t.bias[r]);
    } else if (r < t.mr) {
      c[r][0] = _mm256_maskload_ps(C + r * t.ldc, m0);
      c[r][1] = _mm256_maskload_ps(C + r * t.ldc + 8, m1);
    } else {
      c[r][0] = c[r][1] = _mm256_setzero_ps();
    }
  }
  for (int k = 0; k < kc; ++k) {
    const __m256 b0 = _mm256_loadu_ps(B + k * 16), b1 = _mm256_loadu_ps(B + k * 16 + 8);
    const float* a = A + k * 6;
#pragma GCC unroll 6
    for (int r = 0; r < 6; ++r) {
      const __m256 av = _mm256_broadcast_ss(a + r);
      c[r][0] = _mm256_fmadd_ps(av, b0, c[r][0]);
      c[r][1] = _mm256_fmadd_ps(av, b1, c[r][1]);
    }
  }
  const bool relu = t.last && t.act == Activation::ReLU;
  const __m256 z = _mm256_setzero_ps();
  for (int r = 0; r < t.mr; ++r) {
    __m256 v0 = c[r][0], v1 = c[r][1];
    if (relu) {
      v0 = _mm256_max_ps(v0, z);
      v1 = _mm256_max_ps(v1, z);
    }
    _mm256_maskstore_ps(C + r * t.ldc, m0, v0);
    _mm256_maskstore_ps(C + r * t.ldc + 8, m1, v1);
  }
  finish_tile_scalar_act(C, t);
}
#elif defined(__ARM_NEON)
// 8 x 8: 16 q accumulators; partial tiles go through a stack tile.
void f32_gemm_8x8_neon(int kc, const float* A, const float* B, float* C, const TileArgs& t) {
  static_assert(kConvMR == 8 && kConvNR == 8, "tile mismatch");
  float tmp[8][8];
  const bool full = t.nr == 8;
  float32x4_t c[8][2];
  for (int r = 0; r < 8; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = vdupq_n_f32(t.bias[r]);
    } else {
      for (int n = 0; n < 8; ++n) tmp[r][n] = (r < t.mr && n < t.nr) ? C[r * t.ldc + n] : 0.f;
      c[r][0] = vld1q_f32(tmp[r]);
      c[r][1] = vld1q_f32(tmp[r] + 4);
    }
  }
  for (int k = 0; k < kc; ++k) {
    const float32x4_t b0 = vld1q_f32(B + k * 8), b1 = vld1q_f32(B + k * 8 + 4);
    const float* a = A + k * 8;
    for (int r = 0; r < 8; ++r) {
      c[r][0] = vfmaq_n_f32(c[r][0], b0, a[r]);
      c[r][1] = vfmaq_n_f32(c[r][1], b1, a[r]);
    }
  }
  const bool relu = t.last && t.act == Activation::ReLU;
  const float32x4_t z = vdupq_n_f32(0.f);
  for (int r = 0; r < t.mr; ++r) {
    float32x4_t v0 = c[r][0], v1 = c[r][1];
    if (relu) {
      v0 = vmaxq_f32(v0, z);
      v1 = vmaxq_f32(v1, z);
    }
    if (full) {
      vst1q_f32(C + r * t.ldc, v0);
      vst1q_f32(C + r * t.ldc + 4, v1);
    } else {
      vst1q_f32(tmp[r], v0);
      vst1q_f32(tmp[r] + 4, v1);
      for (int n = 0; n < t.nr; ++n) C[r * t.ldc + n] = tmp[r][n];
    }
  }
  finish_tile_scalar_act(C, t);
}
#endif

inline void gemm_tile(int kc, const float* A, const float* B, float* C, const TileArgs& t) {
#if defined(__AVX512F__)
  f32_gemm_12x32_avx512(kc, A, B, C, t);
#elif defined(__AVX2__) && defined(__FMA__)
  f32_gemm_6x16_avx2(kc, A, B, C, t);
#elif defined(__ARM_NEON)
  f32_gemm_8x8_neon(kc, A, B, C, t);
#else
  f32_gemm_tile_scalar(kc, A, B, C, t);
#endif
}

// im2col of K rows [k0, k0+kc) for pixel columns [p0, p0+ncols) into
// kConvNR-wide panels: dst[panel][kk][n]. Columns past P are zero so a
// partial panel's lanes stay finite.
void pack_cols(const Conv2dShape& s, const ConvPlan& pl, const float* in, int H, int W, std::size_t p0, int ncols,
               int k0, int kc, float* dst) {
  const int khw = s.kh * s.kw;
  const bool pointwise = khw == 1 && s.stride_h == 1 && s.stride_w == 1 && s.pad_h == 0 && s.pad_w == 0;
  const std::size_t HW = std::size_t(H) * W;
  const int panels = (ncols + kConvNR - 1) / kConvNR;
  for (int j = 0; j < panels; ++j) {
    const std::size_t ps = p0 + std::size_t(j) * kConvNR;
    const int valid = int(std::min<std::size_t>(kConvNR, pl.P - ps));
    float* pd = dst + std::size_t(j) * kc * kConvNR;
    if (pointwise) {
      // Output pixel p reads input pixel p: each K row is one contiguous run.
      for (int kk = 0; kk < kc; ++kk) {
        float* d = pd + kk * kConvNR;
        std::memcpy(d, in + std::size_t(k0 + kk) * HW + ps, valid * sizeof(float));
        for (int n = valid; n < kConvNR; ++n) d[n] = 0.f;
      }
      continue;
    }
    // Split the panel's columns into runs that lie in one output row.
    int seg_n0[kConvNR + 1], seg_oy[kConvNR], seg_ox[kConvNR], nseg = 0;
    for (int n = 0; n < valid;) {
      const std::size_t q = ps + n;
      const int oy = int(q / pl.wo), ox = int(q % pl.wo);
      seg_n0[nseg] = n;
      seg_oy[nseg] = oy;
      seg_ox[nseg] = ox;
      ++nseg;
      n += std::min(valid - n, pl.wo - ox);
    }
    seg_n0[nseg] = valid;
    for (int kk = 0; kk < kc; ++kk) {
      const int k = k0 + kk;
      const int ci = k / khw, rem = k % khw, ky = rem / s.kw, kx = rem % s.kw;
      const float* plane = in + std::size_t(ci) * HW;
      float* d = pd + kk * kConvNR;
      for (int g = 0; g < nseg; ++g) {
        const int n0 = seg_n0[g], n1 = seg_n0[g + 1];
        const int iy = seg_oy[g] * s.stride_h + ky - s.pad_h;
        if (iy < 0 || iy >= H) {
          for (int n = n0; n < n1; ++n) d[n] = 0.f;
          continue;
        }
        const float* row = plane + std::size_t(iy) * W;
        const int ix0 = seg_ox[g] * s.stride_w + kx - s.pad_w;
        if (s.stride_w == 1) {
          // Columns whose input x lies in [0, W): one memcpy, zeros around it.
          const int a = std::clamp(n0 - ix0 + 0, n0, n1);       // first n with ix >= 0
          const int b = std::clamp(n0 + (W - ix0), n0, n1);     // first n with ix >= W
          for (int n = n0; n < a; ++n) d[n] = 0.f;
          if (b > a) std::memcpy(d + a, row + (ix0 + (a - n0)), (b - a) * sizeof(float));
          for (int n = std::max(a, b); n < n1; ++n) d[n] = 0.f;
        } else {
          for (int n = n0; n < n1; ++n) {
            const int ix = ix0 + (n - n0) * s.stride_w;
            d[n] = (ix >= 0 && ix < W) ? row[ix] : 0.f;
          }
        }
      }
      for (int n = valid; n < kConvNR; ++n) d[n] = 0.f;
    }
  }
}

}  // namespace

void conv2d_f32_packed(const PackedConv2d& p, const ConvPlan& pl, const float* in, int H, int W, Activation act,
                       float* out, float* scratch) {
  const Conv2dShape& s = p.shape;
  const int nob = (s.out_c + kConvMR - 1) / kConvMR;
  const float* A = p.packed.get();
  // Bias padded to whole MR blocks so the kernel reads kConvMR values.
  const int nt = std::max(1, std::min({omp_get_max_threads(), kConvMaxThreads, pl.chunks}));
#pragma omp parallel num_threads(nt)
  {
    float* bs = scratch + std::size_t(omp_get_thread_num()) * pl.per_thread;
    float bias_blk[kConvMR];
#pragma omp for schedule(static)
    for (int ch = 0; ch < pl.chunks; ++ch) {
      const std::size_t p0 = std::size_t(ch) * pl.nc;
      const int ncols = int(std::min<std::size_t>(pl.nc, pl.P - p0));
      const int panels = (ncols + kConvNR - 1) / kConvNR;
      for (std::size_t k0 = 0; k0 < pl.K; k0 += pl.kc) {
        const int kc = int(std::min<std::size_t>(pl.kc, pl.K - k0));
        pack_cols(s, pl, in, H, W, p0, ncols, int(k0), kc, bs);
        for (int ob = 0; ob < nob; ++ob) {
          const int o0 = ob * kConvMR;
          TileArgs t;
          t.ldc = pl.P;
          t.mr = std::min(kConvMR, s.out_c - o0);
          for (int r = 0; r < kConvMR; ++r) bias_blk[r] = r < t.mr ? p.bias[o0 + r] : 0.f;
          t.bias = bias_blk;
          t.first = k0 == 0;
          t.last = k0 + kc >= pl.K;
          t.act = act;
          const float* Ab = A + (std::size_t(ob) * pl.K + k0) * kConvMR;
          for (int j = 0; j < panels; ++j) {
            t.nr = std::min(kConvNR, ncols - j * kConvNR);
            float* C = out + std::size_t(o0) * pl.P + p0 + std::size_t(j) * kConvNR;
            gemm_tile(kc, Ab, bs + std::size_t(j) * kc * kConvNR, C, t);
          }
        }
      }
    }
  }
}

}  // namespace ss::kernels
