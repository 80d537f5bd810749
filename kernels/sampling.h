// Bilinear sampling, pooling and flow upsampling, float32 CHW.
#pragma once
#include <cstddef>

namespace ss::kernels {

// PyTorch grid_sample(align_corners=True, padding_mode='zeros', mode='bilinear')
// expressed in pixel coordinates: out[c][n] = img[c] sampled at (xs[n], ys[n]),
// where (0,0) is the centre of the top-left pixel and every tap outside the
// image contributes zero.
void bilinear_sample_zeros_f32_ref(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                                   float* out /* (C,N) */);
void bilinear_sample_zeros_f32(const float* img, int C, int H, int W, const float* xs, const float* ys, int N,
                               float* out /* (C,N) */);

// avg_pool2d(kernel 2, stride 2), floor mode, over N planes of (H,W) -> (H/2, W/2).
void avg_pool2x2_f32_ref(const float* in, int N, int H, int W, float* out);
void avg_pool2x2_f32(const float* in, int N, int H, int W, float* out);

// Caffe max pooling 2x2 stride 2 with ceil-mode output size ceil((H-2)/2)+1;
// windows clipped at the border.
void max_pool2x2_ceil_f32_ref(const float* in, int N, int H, int W, float* out);
void max_pool2x2_ceil_f32(const float* in, int N, int H, int W, float* out);

// F.interpolate(mode='bilinear', align_corners=True) to (Ho,Wo), times `scale`
// (RAFT-small's 8x flow upsampling uses scale = 8).
void upsample_bilinear_ac_f32_ref(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out);
void upsample_bilinear_ac_f32(const float* in, int C, int H, int W, int Ho, int Wo, float scale, float* out);

// RAFT convex upsampling: for each coarse pixel, softmax over the 9 neighbours
// of mask channel k*64 + sy*8 + sx (k = ky*3+kx), then a weighted sum of 8*flow
// over the zero-padded 3x3 neighbourhood. flow (2,H,W), mask (576,H,W) -> (2,8H,8W).
void convex_upsample8_f32_ref(const float* flow, const float* mask, int H, int W, float* out);
void convex_upsample8_f32(const float* flow, const float* mask, int H, int W, float* out);

// Per-pixel softmax over `classes` score planes, reduced to its peak: the
// decoder of a classification head. Scores of class k at pixel (r, c) are
// scores[k*plane + r*row_stride + c], r < rows, c < cols. At each pixel, with
// a = the first argmax (as torch.argmax) and p_k the softmax probabilities:
//   window 0:  value = values[a],                          mass = p_a
//   window 1:  value = sum p_k values[k] / sum p_k,        mass = sum p_k
//              over k in [a-1, a+1] inside the table,
// written to value/mass[r*out_stride + c]. The reference sums in double; the
// optimized copies in float with the vector exp (a few ulp).
void softmax_peak_f32_ref(const float* scores, std::size_t plane, int classes, int rows, int cols,
                          std::size_t row_stride, const float* values /* (classes) */, int window, float* value,
                          float* mass, std::size_t out_stride);
void softmax_peak_f32(const float* scores, std::size_t plane, int classes, int rows, int cols, std::size_t row_stride,
                      const float* values /* (classes) */, int window, float* value, float* mass,
                      std::size_t out_stride);

}  // namespace ss::kernels
