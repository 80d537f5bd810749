// Transposed 2-D convolution (Caffe "Deconvolution" = PyTorch ConvTranspose2d,
// groups 1, no padding, no bias), float32, CHW, batch 1.
//   out[o][y][x] = sum_{i, ky, kx : y = s*iy + ky, x = s*ix + kx} in[i][iy][ix] * w[i][o][ky][kx]
// Output size (H - 1) * s + k. Weight layout (in_c, out_c, k, k) as both
// frameworks store it.
#pragma once
#include <cstddef>
#include <memory>
#include <vector>

#include "kernels/conv2d.h"

namespace ss::kernels {

struct Deconv2dShape {
  int in_c = 0, out_c = 0;
  int k = 1;       // square kernel side
  int stride = 1;  // same on both axes
  int out_h(int h) const { return (h - 1) * stride + k; }
  int out_w(int w) const { return (w - 1) * stride + k; }
  double macs(int h, int w) const { return double(in_c) * out_c * k * k * h * w; }
};

// Reference: the scatter form of the definition, one input pixel at a time.
void deconv2d_f32_ref(const Deconv2dShape& s, const float* in /* (in_c,H,W) */, int H, int W,
                      const float* weight_iokk /* (in_c,out_c,k,k) */, float* out /* (out_c,Ho,Wo) */);

// The optimized path, on the dispatched, packed conv kernels (so it gets the
// active ISA's micro-kernel), in one of two forms:
// - kernel = 2 x stride (the blur net's 4/2 and 8/4): phase form. Output
//   (s*by + py, s*bx + px) only sees input pixels (by - dy, bx - dx) with
//   dy, dx in {0, 1}, so the s*s output phases are one 2x2 convolution
//   in_c -> out_c*s*s over the input padded by one pixel, followed by an
//   interleave. Every output gets its in_c*4 MACs from one GEMM of depth
//   4*in_c, and the only intermediate is the output itself (the taps form
//   below writes and rereads k*k/(s*s) = 4 times as much).
// - any other shape: taps form. The taps of each band of input rows are one
//   GEMM, cols (out_c*k*k, rows*W) = wt (out_c*k*k, in_c) x band (in_c, rows*W),
//   run as a 1x1 convolution, then col2im adds each tap into place.
struct PackedDeconv2d {
  Deconv2dShape shape;
  std::vector<float> weight_iokk;  // (in_c,out_c,k,k): the reference path runs from the same object
  bool phase_form = false;         // kernel == 2 x stride
  // phase form: 2x2 conv in_c -> out_c*s*s, pad_w 1 (rows are padded in the band copy), no bias;
  //   row (o*s*s + py*s + px), tap (a, b) = w[i][o][py + s*(1-a)][px + s*(1-b)].
  // taps form: 1x1 conv in_c -> out_c*k*k, no bias; row (o*k*k + ky*k + kx).
  PackedConv2d gemm;
};

// A non-positive size or stride, or a null weight pointer, is Error(Internal).
PackedDeconv2d deconv2d_pack(const Deconv2dShape& s, const float* weight_iokk);

// Floats of scratch deconv2d_f32 needs for an (H,W) input: one band's input
// copy and GEMM output (phases or taps), plus the GEMM's scratch. It does not depend on the thread
// count: bands run one after another, each using every thread. 0 for an empty input.
std::size_t deconv2d_scratch_floats(const PackedDeconv2d& p, int H, int W);

// Dispatches on kernel_path(); `scratch` holds `scratch_floats` floats, at
// least deconv2d_scratch_floats(p, H, W); it may be null (and 0) only in
// reference mode. `out` is overwritten.
//
// Arguments are checked here, in both modes, as conv2d_f32 checks its own:
// an empty input is Error(BadInput); an unpacked layer or too little scratch
// is Error(Internal). The GEMM inside is conv2d_f32, which checks the pack's
// ISA.
void deconv2d_f32(const PackedDeconv2d& p, const float* in, int H, int W, float* out, float* scratch,
                  std::size_t scratch_floats);

}  // namespace ss::kernels
