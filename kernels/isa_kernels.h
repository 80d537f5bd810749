// The optimized kernels of one ISA copy (private to kernels/): the functions
// table_isa.cpp puts into that copy's KernelTable (isa_table.h has the
// contracts; arguments arrive validated).
#pragma once
#include <cstddef>

#include "kernels/conv2d.h"
#include "kernels/correlation.h"
#include "kernels/isa_config.h"

#if !SS_ISA_TU
#error "isa_kernels.h is for the per-ISA kernel sources (kernels/*_isa.cpp)"
#endif

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

std::size_t conv2d_scratch_floats_opt(const Conv2dShape& s, int H, int W);
void conv2d_f32_opt(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch);
std::size_t conv2d_winograd_scratch_floats_opt(const Conv2dShape& s, int H, int W);
void conv2d_winograd_f32_opt(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out,
                             float* scratch);

void corr_all_pairs_f32_opt(const float* f1, const float* f2, int C, int H, int W, float* corr);
void corr_lookup_f32_opt(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out);
void corr_lookup_alt_f32_opt(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                             int radius, float* out, float* scratch);

void bilinear_sample_zeros_f32_opt(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                                   float* out);
void avg_pool2x2_f32_opt(const float* in, int N, int H, int W, float* out);
void max_pool2x2_ceil_f32_opt(const float* in, int N, int H, int W, float* out);
void upsample_bilinear_ac_f32_opt(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out);
void convex_upsample8_f32_opt(const float* flow, const float* mask, int H, int W, float* out);
void softmax_peak_f32_opt(const float* scores, std::size_t plane, int classes, int rows, int cols,
                          std::size_t row_stride, const float* values, int window, float* value, float* mass,
                          std::size_t out_stride);

double fma_peak_loop_opt(long iters, float* sink);

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
