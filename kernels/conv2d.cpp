// Convolution: weight packing and the dispatching entry point.
#include "kernels/conv2d.h"

#include <algorithm>
#include <cstring>

#include "kernels/conv2d_internal.h"
#include "kernels/kernel_path.h"
#include "nn/error.h"

namespace ss::kernels {

PackedConv2d conv2d_pack(const Conv2dShape& s, const float* weight_oihw, const float* bias) {
  if (s.in_c <= 0 || s.out_c <= 0 || s.kh <= 0 || s.kw <= 0 || s.stride_h <= 0 || s.stride_w <= 0 || s.pad_h < 0 ||
      s.pad_w < 0)
    throw Error(ErrorKind::Internal, "conv2d_pack: invalid convolution shape");
  PackedConv2d p;
  p.shape = s;
  const std::size_t K = std::size_t(s.in_c) * s.kh * s.kw;
  p.weight_oihw.assign(weight_oihw, weight_oihw + K * s.out_c);
  p.bias.assign(s.out_c, 0.f);
  if (bias) std::copy(bias, bias + s.out_c, p.bias.begin());
  // A panels for the micro-kernel: output channels in blocks of kConvMR, each
  // block stored k-major ([k][MR]) so one k step reads MR adjacent weights;
  // the last block is zero-padded so the kernel never branches on MR.
  const int nob = (s.out_c + kConvMR - 1) / kConvMR;
  p.packed_floats = std::size_t(nob) * K * kConvMR;
  p.packed = conv_alloc_aligned(p.packed_floats);
  float* a = p.packed.get();
  std::memset(a, 0, p.packed_floats * sizeof(float));
  for (int ob = 0; ob < nob; ++ob)
    for (int r = 0; r < kConvMR; ++r) {
      const int o = ob * kConvMR + r;
      if (o >= s.out_c) break;
      for (std::size_t k = 0; k < K; ++k) a[(std::size_t(ob) * K + k) * kConvMR + r] = weight_oihw[o * K + k];
    }
  return p;
}

std::size_t conv2d_scratch_floats(const PackedConv2d& p, int H, int W) {
  return conv_plan(p.shape, H, W).scratch_floats;
}

void conv2d_f32(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch) {
  if (reference_mode()) {
    conv2d_f32_ref(p.shape, in, H, W, p.weight_oihw.data(), p.bias.data(), act, out);
    return;
  }
  if (!p.packed) throw Error(ErrorKind::Internal, "conv2d_f32: layer was not packed with conv2d_pack");
  const ConvPlan plan = conv_plan(p.shape, H, W);
  if (plan.ho <= 0 || plan.wo <= 0) throw Error(ErrorKind::BadInput, "conv2d_f32: input smaller than the kernel");
  if (!scratch && plan.scratch_floats > 0)
    throw Error(ErrorKind::Internal, "conv2d_f32: optimized path needs conv2d_scratch_floats() of scratch");
  conv2d_f32_packed(p, plan, in, H, W, act, out, scratch);
}

}  // namespace ss::kernels
