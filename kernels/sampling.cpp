// Sampling, pooling and upsampling: dispatch to the reference
// (sampling_ref.cpp) or the active ISA's optimized copy (sampling_isa.cpp).
#include "kernels/sampling.h"

#include "core/error.h"
#include "kernels/isa_table.h"
#include "kernels/kernel_path.h"

namespace ss::kernels {

void bilinear_sample_zeros_f32(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                               float* out) {
  if (reference_mode())
    bilinear_sample_zeros_f32_ref(img, C, H, W, xs, ys, N, out);
  else
    active_kernels().bilinear_sample_zeros(img, C, H, W, xs, ys, N, out);
}

void avg_pool2x2_f32(const float* in, int N, int H, int W, float* out) {
  if (reference_mode())
    avg_pool2x2_f32_ref(in, N, H, W, out);
  else
    active_kernels().avg_pool2x2(in, N, H, W, out);
}

void max_pool2x2_ceil_f32(const float* in, int N, int H, int W, float* out) {
  if (reference_mode())
    max_pool2x2_ceil_f32_ref(in, N, H, W, out);
  else
    active_kernels().max_pool2x2_ceil(in, N, H, W, out);
}

void upsample_bilinear_ac_f32(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out) {
  if (reference_mode())
    upsample_bilinear_ac_f32_ref(in, C, H, W, Ho, Wo, scale, out);
  else
    active_kernels().upsample_bilinear_ac(in, C, H, W, Ho, Wo, scale, out);
}

void convex_upsample8_f32(const float* flow, const float* mask, int H, int W, float* out) {
  if (reference_mode())
    convex_upsample8_f32_ref(flow, mask, H, W, out);
  else
    active_kernels().convex_upsample8(flow, mask, H, W, out);
}

void softmax_peak_f32(const float* scores, std::size_t plane, int classes, int rows, int cols, std::size_t row_stride,
                      const float* values, int window, float* value, float* mass, std::size_t out_stride) {
  if (classes < 1 || rows < 0 || cols < 0 || (window != 0 && window != 1))
    throw Error(ErrorKind::Internal, "softmax_peak_f32: bad arguments");
  if (reference_mode())
    softmax_peak_f32_ref(scores, plane, classes, rows, cols, row_stride, values, window, value, mass, out_stride);
  else
    active_kernels().softmax_peak(scores, plane, classes, rows, cols, row_stride, values, window, value, mass,
                                  out_stride);
}

}  // namespace ss::kernels
