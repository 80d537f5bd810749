// The register-tile GEMM micro-kernel shared by convolution and the all-pairs
// correlation: C[mr x nr] (=|+=) A[kc x MR] * B[kc x NR], with
//   A packed k-major ([k][kGemmMR], rows past mr zero),
//   B rows of NR floats at stride ldb (a packed panel, or rows of a CHW tensor),
//   C rows at stride ldc (contiguous along the NR axis).
// ISA variants, picked at compile time (-march): f32_gemm_12x32_avx512,
// f32_gemm_6x16_avx2, f32_gemm_8x8_neon, and f32_gemm_tile_scalar (always
// built; the portable fallback and the variants' test oracle).
#pragma once
#include <cstddef>

#include "kernels/conv2d.h"

namespace ss::kernels {

#if defined(__AVX512F__)
constexpr int kGemmMR = 12, kGemmNR = 32;  // 24 zmm accumulators
#elif defined(__AVX2__) && defined(__FMA__)
constexpr int kGemmMR = 6, kGemmNR = 16;   // 12 ymm accumulators
#elif defined(__ARM_NEON)
constexpr int kGemmMR = 8, kGemmNR = 8;    // 16 q accumulators
#else
constexpr int kGemmMR = 4, kGemmNR = 8;
#endif

struct GemmTile {
  std::size_t ldb = kGemmNR;  // B row stride
  std::size_t ldc = 0;        // C row stride
  int mr = kGemmMR, nr = kGemmNR;  // valid rows / columns; B is read only in [0, nr)
  const float* bias = nullptr;     // kGemmMR values used when first (null: zero)
  bool first = true;               // start from bias instead of C
  bool last = true;                // apply the activation
  Activation act = Activation::None;
};

// The compiled-in ISA's micro-kernel.
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t);
// The portable version of the same contract (any ISA).
void f32_gemm_tile_scalar(int kc, const float* A, const float* B, float* C, const GemmTile& t);

}  // namespace ss::kernels
