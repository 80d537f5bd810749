// This ISA copy's KernelTable (isa_table.h), compiled once per ISA like the
// kernels it points to.
#include "kernels/gemm.h"
#include "kernels/isa_kernels.h"
#include "kernels/isa_table.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

#if SS_ISA_AVX512
#define SS_THIS_ISA Isa::Avx512
#elif SS_ISA_AVX2
#define SS_THIS_ISA Isa::Avx2
#elif SS_ISA_NEON
#define SS_THIS_ISA Isa::Neon
#else
#define SS_THIS_ISA Isa::Scalar
#endif

namespace {
// The table's ISA-neutral view of one micro-kernel call (isa_table.h).
GemmTile gemm_tile_of(const GemmTileArgs& a) {
  GemmTile t;
  t.ldb = a.ldb;
  t.ldc = a.ldc;
  t.mr = a.mr;
  t.nr = a.nr;
  t.bias = a.bias;
  t.first = a.first;
  t.last = a.last;
  t.act = a.act;
  return t;
}
void gemm_tile_entry(int kc, const float* A, const float* B, float* C, const GemmTileArgs& a) {
  f32_gemm_tile(kc, A, B, C, gemm_tile_of(a));
}
void gemm_tile_scalar_entry(int kc, const float* A, const float* B, float* C, const GemmTileArgs& a) {
  f32_gemm_tile_scalar(kc, A, B, C, gemm_tile_of(a));
}
}  // namespace

extern const KernelTable kTable;
const KernelTable kTable = {
    SS_THIS_ISA,
    kGemmMR,
    conv2d_scratch_floats_opt,
    conv2d_f32_opt,
    conv2d_winograd_scratch_floats_opt,
    conv2d_winograd_f32_opt,
    corr_all_pairs_f32_opt,
    corr_lookup_f32_opt,
    corr_lookup_alt_f32_opt,
    bilinear_sample_zeros_f32_opt,
    avg_pool2x2_f32_opt,
    max_pool2x2_ceil_f32_opt,
    upsample_bilinear_ac_f32_opt,
    convex_upsample8_f32_opt,
    softmax_peak_f32_opt,
    fma_peak_loop_opt,
    kGemmMR,
    kGemmNR,
    gemm_tile_entry,
    gemm_tile_scalar_entry,
};

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
