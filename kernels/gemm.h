// The register-tile GEMM micro-kernel shared by convolution and the all-pairs
// correlation (private to kernels/): C[mr x nr] (=|+=) A[kc x MR] * B[kc x NR], with
//   A packed k-major ([k][kGemmMR], rows past mr zero),
//   B rows of NR floats at stride ldb (a packed panel, or rows of a CHW tensor),
//   C rows at stride ldc (contiguous along the NR axis).
// One variant per ISA copy of the kernels (isa_config.h): f32_gemm_12x32_avx512,
// f32_gemm_6x16_avx2, f32_gemm_8x8_neon, and f32_gemm_tile_scalar (built in
// every copy: the scalar copy's kernel, NEON's partial-tile fallback). The
// tile, and so the packed weight layout, differs per ISA; packs record theirs.
#pragma once
#include <cstddef>

#include "kernels/conv2d.h"
#include "kernels/isa_config.h"

#if !SS_ISA_TU
#error "gemm.h is for the per-ISA kernel sources (kernels/*_isa.cpp): its tile differs per ISA"
#endif

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

#if SS_ISA_AVX512
constexpr int kGemmMR = 12, kGemmNR = 32;  // 24 zmm accumulators
#elif SS_ISA_AVX2
constexpr int kGemmMR = 6, kGemmNR = 16;   // 12 ymm accumulators
#elif SS_ISA_NEON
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

// This ISA copy's micro-kernel.
void f32_gemm_tile(int kc, const float* A, const float* B, float* C, const GemmTile& t);
// The portable version of the same contract.
void f32_gemm_tile_scalar(int kc, const float* A, const float* B, float* C, const GemmTile& t);

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
