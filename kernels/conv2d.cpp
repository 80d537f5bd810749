// Convolution: weight packing and the dispatching entry point.
#include "kernels/conv2d.h"

#include <algorithm>
#include <cstring>
#include <string>

#include "kernels/conv2d_internal.h"
#include "kernels/isa_table.h"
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
  // A panels for the active ISA's micro-kernel: output channels in blocks of
  // MR (its tile rows), each block stored k-major ([k][MR]) so one k step
  // reads MR adjacent weights; the last block is zero-padded so the kernel
  // never branches on MR.
  const KernelTable& kt = active_kernels();
  const int MR = kt.conv_mr;
  p.isa = kt.isa;
  p.mr = MR;
  const int nob = (s.out_c + MR - 1) / MR;
  p.packed_floats = std::size_t(nob) * K * MR;
  p.packed = conv_alloc_aligned(p.packed_floats);
  float* a = p.packed.get();
  std::memset(a, 0, p.packed_floats * sizeof(float));
  for (int ob = 0; ob < nob; ++ob)
    for (int r = 0; r < MR; ++r) {
      const int o = ob * MR + r;
      if (o >= s.out_c) break;
      for (std::size_t k = 0; k < K; ++k) a[(std::size_t(ob) * K + k) * MR + r] = weight_oihw[o * K + k];
    }
  return p;
}

std::size_t conv2d_scratch_floats(const PackedConv2d& p, int H, int W) {
  if (H <= 0 || W <= 0 || p.shape.out_h(H) <= 0 || p.shape.out_w(W) <= 0) return 0;
  return kernel_table(p.isa).conv2d_scratch_floats(p.shape, H, W);
}

void conv2d_f32(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch) {
  if (reference_mode()) {
    conv2d_f32_ref(p.shape, in, H, W, p.weight_oihw.data(), p.bias.data(), act, out);
    return;
  }
  if (!p.packed) throw Error(ErrorKind::Internal, "conv2d_f32: layer was not packed with conv2d_pack");
  const Isa isa = active_isa();
  if (p.isa != isa)
    throw Error(ErrorKind::Internal, std::string("conv2d_f32: weights packed for ") + isa_name(p.isa) +
                                         " but the active ISA is " + isa_name(isa) + "; pack them again after set_isa()");
  const KernelTable& kt = kernel_table(p.isa);
  if (p.mr != kt.conv_mr) throw Error(ErrorKind::Internal, "conv2d_f32: packed tile rows do not match the kernel");
  if (H <= 0 || W <= 0 || p.shape.out_h(H) <= 0 || p.shape.out_w(W) <= 0)
    throw Error(ErrorKind::BadInput, "conv2d_f32: input smaller than the kernel");
  if (!scratch && kt.conv2d_scratch_floats(p.shape, H, W) > 0)
    throw Error(ErrorKind::Internal, "conv2d_f32: optimized path needs conv2d_scratch_floats() of scratch");
  kt.conv2d(p, in, H, W, act, out, scratch);
}

}  // namespace ss::kernels
