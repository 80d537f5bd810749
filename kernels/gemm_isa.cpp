// GEMM micro-kernels (see gemm.h for the contract); compiled once per ISA.
#include "kernels/gemm.h"

#include "kernels/conv2d_internal.h"
#include "kernels/simd_math.h"
#include "kernels/simd_platform.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

namespace {
// Sigmoid/Tanh are rare (GRU gates) and cheap next to the K-long reduction,
// so they run as a scalar pass over the finished tile.
inline void finish_tile_scalar_act(float* C, const GemmTile& t) {
  if (!t.last || (t.act != Activation::Sigmoid && t.act != Activation::Tanh)) return;
  for (int r = 0; r < t.mr; ++r)
    for (int n = 0; n < t.nr; ++n) C[r * t.ldc + n] = apply_activation(t.act, C[r * t.ldc + n]);
}
inline float bias_of(const GemmTile& t, int r) { return t.bias ? t.bias[r] : 0.f; }
}  // namespace

void f32_gemm_tile_scalar(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  float acc[kGemmMR][kGemmNR];
  for (int r = 0; r < kGemmMR; ++r)
    for (int n = 0; n < kGemmNR; ++n)
      acc[r][n] = t.first ? bias_of(t, r) : (r < t.mr && n < t.nr ? C[r * t.ldc + n] : 0.f);
  for (int k = 0; k < kc; ++k)
    for (int r = 0; r < kGemmMR; ++r) {
      const float a = A[k * kGemmMR + r];
      for (int n = 0; n < t.nr; ++n) acc[r][n] += a * B[k * t.ldb + n];
    }
  const bool relu = t.last && t.act == Activation::ReLU;
  for (int r = 0; r < t.mr; ++r)
    for (int n = 0; n < t.nr; ++n) C[r * t.ldc + n] = relu ? (acc[r][n] > 0.f ? acc[r][n] : 0.f) : acc[r][n];
  finish_tile_scalar_act(C, t);
}

#if SS_ISA_AVX512
namespace {
// 12 x 32: 24 zmm accumulators hide the 4-cycle FMA latency on two FMA pipes;
// per k step 2 vector loads of B and 12 broadcast loads of A feed 24 FMAs.
// Masked B loads keep partial tiles from reading past row ends.
void f32_gemm_12x32_avx512(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  static_assert(kGemmMR == 12 && kGemmNR == 32, "tile mismatch");
  const __mmask16 m0 = t.nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << t.nr) - 1);
  const __mmask16 m1 = t.nr >= 32 ? __mmask16(0xFFFF) : t.nr > 16 ? __mmask16((1u << (t.nr - 16)) - 1) : 0;
  __m512 c[12][2];
#pragma GCC unroll 12
  for (int r = 0; r < 12; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = _mm512_set1_ps(bias_of(t, r));
    } else if (r < t.mr) {
      c[r][0] = _mm512_maskz_loadu_ps(m0, C + r * t.ldc);
      c[r][1] = _mm512_maskz_loadu_ps(m1, C + r * t.ldc + 16);
    } else {
      c[r][0] = c[r][1] = _mm512_setzero_ps();
    }
  }
  const std::size_t ldb = t.ldb;
  for (int k = 0; k < kc; ++k) {
    const __m512 b0 = _mm512_maskz_loadu_ps(m0, B + k * ldb), b1 = _mm512_maskz_loadu_ps(m1, B + k * ldb + 16);
    const float* a = A + k * 12;
#pragma GCC unroll 12
    for (int r = 0; r < 12; ++r) {
      const __m512 av = _mm512_set1_ps(a[r]);
      c[r][0] = _mm512_fmadd_ps(av, b0, c[r][0]);
      c[r][1] = _mm512_fmadd_ps(av, b1, c[r][1]);
    }
  }
  // Fused activation in registers: the GRU's sigmoid/tanh convolutions would
  // otherwise spend as long in scalar exp/tanh as in the GEMM.
  const Activation act = t.last ? t.act : Activation::None;
  const __m512 z = _mm512_setzero_ps();
#pragma GCC unroll 12
  for (int r = 0; r < 12; ++r) {
    if (r >= t.mr) break;
    __m512 v0 = c[r][0], v1 = c[r][1];
    if (act == Activation::ReLU) {
      v0 = _mm512_max_ps(v0, z);
      v1 = _mm512_max_ps(v1, z);
    } else if (act == Activation::Sigmoid) {
      v0 = f32_sigmoid_avx512(v0);
      v1 = f32_sigmoid_avx512(v1);
    } else if (act == Activation::Tanh) {
      v0 = f32_tanh_avx512(v0);
      v1 = f32_tanh_avx512(v1);
    }
    _mm512_mask_storeu_ps(C + r * t.ldc, m0, v0);
    _mm512_mask_storeu_ps(C + r * t.ldc + 16, m1, v1);
  }
}
}  // namespace
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  f32_gemm_12x32_avx512(kc, A, B, C, t);
}
#elif SS_ISA_AVX2
namespace {
// 6 x 16: 12 ymm accumulators, 2 B loads + 6 A broadcasts per 12 FMAs. AVX2
// has only 16 ymm registers, so the lane masks of a partial tile are rebuilt
// where needed instead of being held across the k loop (that spilled the
// accumulators and halved the speed).
inline __m256i lane_mask_avx2(int nr, int first_lane) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(nr - first_lane), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

void f32_gemm_6x16_avx2(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  static_assert(kGemmMR == 6 && kGemmNR == 16, "tile mismatch");
  __m256 c[6][2];
#pragma GCC unroll 6
  for (int r = 0; r < 6; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = _mm256_set1_ps(bias_of(t, r));
    } else if (r < t.mr) {
      c[r][0] = _mm256_maskload_ps(C + r * t.ldc, lane_mask_avx2(t.nr, 0));
      c[r][1] = _mm256_maskload_ps(C + r * t.ldc + 8, lane_mask_avx2(t.nr, 8));
    } else {
      c[r][0] = c[r][1] = _mm256_setzero_ps();
    }
  }
  const std::size_t ldb = t.ldb;
  if (t.nr == 16) {
    for (int k = 0; k < kc; ++k) {
      const __m256 b0 = _mm256_loadu_ps(B + k * ldb), b1 = _mm256_loadu_ps(B + k * ldb + 8);
      const float* a = A + k * 6;
#pragma GCC unroll 6
      for (int r = 0; r < 6; ++r) {
        const __m256 av = _mm256_broadcast_ss(a + r);
        c[r][0] = _mm256_fmadd_ps(av, b0, c[r][0]);
        c[r][1] = _mm256_fmadd_ps(av, b1, c[r][1]);
      }
    }
  } else {
    for (int k = 0; k < kc; ++k) {
      const __m256 b0 = _mm256_maskload_ps(B + k * ldb, lane_mask_avx2(t.nr, 0));
      const __m256 b1 = _mm256_maskload_ps(B + k * ldb + 8, lane_mask_avx2(t.nr, 8));
      const float* a = A + k * 6;
#pragma GCC unroll 6
      for (int r = 0; r < 6; ++r) {
        const __m256 av = _mm256_broadcast_ss(a + r);
        c[r][0] = _mm256_fmadd_ps(av, b0, c[r][0]);
        c[r][1] = _mm256_fmadd_ps(av, b1, c[r][1]);
      }
    }
  }
  const Activation act = t.last ? t.act : Activation::None;
  const __m256i m0 = lane_mask_avx2(t.nr, 0), m1 = lane_mask_avx2(t.nr, 8);
  const __m256 z = _mm256_setzero_ps();
  // Constant trip count with an exit: a runtime-bounded index into c[][]
  // would force the accumulators into memory for the whole k loop.
#pragma GCC unroll 6
  for (int r = 0; r < 6; ++r) {
    if (r >= t.mr) break;
    __m256 v0 = c[r][0], v1 = c[r][1];
    if (act == Activation::ReLU) {
      v0 = _mm256_max_ps(v0, z);
      v1 = _mm256_max_ps(v1, z);
    } else if (act == Activation::Sigmoid) {
      v0 = f32_sigmoid_avx2(v0);
      v1 = f32_sigmoid_avx2(v1);
    } else if (act == Activation::Tanh) {
      v0 = f32_tanh_avx2(v0);
      v1 = f32_tanh_avx2(v1);
    }
    _mm256_maskstore_ps(C + r * t.ldc, m0, v0);
    _mm256_maskstore_ps(C + r * t.ldc + 8, m1, v1);
  }
}
}  // namespace
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  f32_gemm_6x16_avx2(kc, A, B, C, t);
}
#elif SS_ISA_NEON
namespace {
// 8 x 8: 16 q accumulators; partial tiles go through a stack tile.
void f32_gemm_8x8_neon(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  static_assert(kGemmMR == 8 && kGemmNR == 8, "tile mismatch");
  if (t.nr != 8) {  // partial columns: the portable kernel, B reads stay in [0, nr)
    f32_gemm_tile_scalar(kc, A, B, C, t);
    return;
  }
  float32x4_t c[8][2];
  for (int r = 0; r < 8; ++r) {
    if (t.first) {
      c[r][0] = c[r][1] = vdupq_n_f32(bias_of(t, r));
    } else if (r < t.mr) {
      c[r][0] = vld1q_f32(C + r * t.ldc);
      c[r][1] = vld1q_f32(C + r * t.ldc + 4);
    } else {
      c[r][0] = c[r][1] = vdupq_n_f32(0.f);
    }
  }
  for (int k = 0; k < kc; ++k) {
    const float32x4_t b0 = vld1q_f32(B + k * t.ldb), b1 = vld1q_f32(B + k * t.ldb + 4);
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
    vst1q_f32(C + r * t.ldc, v0);
    vst1q_f32(C + r * t.ldc + 4, v1);
  }
  finish_tile_scalar_act(C, t);
}
}  // namespace
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  f32_gemm_8x8_neon(kc, A, B, C, t);
}
#else
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t) {
  f32_gemm_tile_scalar(kc, A, B, C, t);
}
#endif

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
