// The entry points of one ISA copy of the optimized kernels (private to
// kernels/). Each kernels/*_isa.cpp copy fills one KernelTable
// (table_isa.cpp); the public kernels (conv2d.cpp, correlation.cpp,
// sampling.cpp) validate their arguments in baseline code and call through
// kernel_table(). Nothing here throws: the per-ISA code never constructs an
// exception, so no exception machinery is instantiated under ISA flags.
#pragma once
#include <cstddef>

#include "kernels/conv2d.h"
#include "kernels/correlation.h"
#include "kernels/isa.h"

namespace ss::kernels {

// One call of a GEMM micro-kernel: gemm.h's GemmTile, spelled without its
// per-ISA defaults so that one struct serves every copy (GemmTile lives in
// each copy's own namespace). For the micro-kernel tests; the kernels
// themselves call f32_gemm_tile directly.
struct GemmTileArgs {
  std::size_t ldb = 0, ldc = 0;
  int mr = 0, nr = 0;            // 1..MR, 1..NR
  const float* bias = nullptr;   // MR values (rows past mr too) used when first; null: zero
  bool first = true, last = true;
  Activation act = Activation::None;
};
using GemmTileFn = void (*)(int kc, const float* A, const float* B, float* C, const GemmTileArgs& t);

struct KernelTable {
  Isa isa;
  int conv_mr;  // output channels per packed A panel (the GEMM tile's MR)
  std::size_t (*conv2d_scratch_floats)(const Conv2dShape& s, int H, int W);
  // Arguments validated: the output is at least 1x1, scratch holds
  // conv2d_scratch_floats(), p was packed with conv_mr.
  void (*conv2d)(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch);
  // The Winograd form of an eligible shape (p.winograd set), same contract.
  std::size_t (*conv2d_winograd_scratch_floats)(const Conv2dShape& s, int H, int W);
  void (*conv2d_winograd)(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out,
                          float* scratch);
  void (*corr_all_pairs)(const float* f1, const float* f2, int C, int H, int W, float* corr);
  // radius in [0, 7], levels in [0, 8].
  void (*corr_lookup)(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out);
  // Also: C > 0, the f2 pyramid fits the scratch, HW1 > 0, levels > 0.
  void (*corr_lookup_alt)(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                          int radius, float* out, float* scratch);
  void (*bilinear_sample_zeros)(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                                float* out);
  void (*avg_pool2x2)(const float* in, int N, int H, int W, float* out);
  void (*max_pool2x2_ceil)(const float* in, int N, int H, int W, float* out);
  void (*upsample_bilinear_ac)(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out);
  void (*convex_upsample8)(const float* flow, const float* mask, int H, int W, float* out);
  // classes >= 1, rows, cols >= 0, window 0 or 1.
  void (*softmax_peak)(const float* scores, std::size_t plane, int classes, int rows, int cols, std::size_t row_stride,
                       const float* values, int window, float* value, float* mass, std::size_t out_stride);
  // Runs `iters` rounds of independent FMA chains; returns the FLOPs done
  // and adds the chains' values into *sink (kernels/peak.h).
  double (*fma_peak_loop)(long iters, float* sink);
  // The GEMM micro-kernel of this copy and its tile (gemm.h: A packed
  // [kc][gemm_mr], B rows of gemm_nr at stride ldb), and the same copy's
  // f32_gemm_tile_scalar (same tile, portable code), for the tile tests.
  int gemm_mr, gemm_nr;
  GemmTileFn gemm_tile;
  GemmTileFn gemm_tile_scalar;
};

// The table of a compiled-in ISA (the CPU is not consulted: callers check
// isa_supported() or go through active_isa()). Throws ss::Error for an ISA
// this binary was built without.
const KernelTable& kernel_table(Isa isa);
inline const KernelTable& active_kernels() { return kernel_table(active_isa()); }

// One ISA copy's table, defined by table_isa.cpp in that copy's namespace.
#define SS_DECLARE_KERNEL_TABLE(ns) \
  namespace ns {                    \
  extern const KernelTable kTable;  \
  }

}  // namespace ss::kernels
