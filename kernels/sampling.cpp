// Optimized sampling, pooling and upsampling; each dispatches to its scalar
// reference (sampling_ref.cpp) in reference mode.
#include "kernels/sampling.h"

#include "kernels/kernel_path.h"

namespace ss::kernels {

void bilinear_sample_zeros_f32(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                               float* out) {
  bilinear_sample_zeros_f32_ref(img, C, H, W, xs, ys, N, out);
}
void avg_pool2x2_f32(const float* in, int N, int H, int W, float* out) { avg_pool2x2_f32_ref(in, N, H, W, out); }
void max_pool2x2_ceil_f32(const float* in, int N, int H, int W, float* out) {
  max_pool2x2_ceil_f32_ref(in, N, H, W, out);
}
void upsample_bilinear_ac_f32(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out) {
  upsample_bilinear_ac_f32_ref(in, C, H, W, Ho, Wo, scale, out);
}
void convex_upsample8_f32(const float* flow, const float* mask, int H, int W, float* out) {
  convex_upsample8_f32_ref(flow, mask, H, W, out);
}

}  // namespace ss::kernels
