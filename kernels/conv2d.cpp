// Convolution: weight packing and the dispatching entry point.
#include "kernels/conv2d.h"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>

#include "core/error.h"
#include "kernels/conv2d_internal.h"
#include "kernels/isa_table.h"
#include "kernels/kernel_path.h"

namespace ss::kernels {

namespace {

// SHUTTERSCOPE_CONV=direct starts the process with the direct form (A/B
// timings and audits of the CLI); anything else, or unset, is Auto.
ConvAlgo initial_conv_algo() {
  const char* e = std::getenv("SHUTTERSCOPE_CONV");
  return e && std::string(e) == "direct" ? ConvAlgo::Direct : ConvAlgo::Auto;
}

// Atomic like the other process-wide switches (the ISA override): a
// benchmark thread may flip it while another runs a forward.
std::atomic<ConvAlgo> g_conv_algo{initial_conv_algo()};

// U = G g G^T for one 3x3 filter g, in double (the transform is exact in
// binary except the halvings, which are exact too).
void winograd_filter(const float* g /* 3x3 */, double U[4][4]) {
  static const double G[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
  double t[4][3];
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 3; ++j) t[i][j] = G[i][0] * g[0 * 3 + j] + G[i][1] * g[1 * 3 + j] + G[i][2] * g[2 * 3 + j];
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) U[i][j] = t[i][0] * G[j][0] + t[i][1] * G[j][1] + t[i][2] * G[j][2];
}

// U = G g for one 5-tap filter of F(2, 5) (conv2d_winograd_isa.cpp), in double.
void winograd_filter5(const float* g /* 5 */, double U[6]) {
  static const double G[6][5] = {{1.0 / 4, 0, 0, 0, 0},
                                 {-1.0 / 6, -1.0 / 6, -1.0 / 6, -1.0 / 6, -1.0 / 6},
                                 {-1.0 / 6, 1.0 / 6, -1.0 / 6, 1.0 / 6, -1.0 / 6},
                                 {1.0 / 24, 1.0 / 12, 1.0 / 6, 1.0 / 3, 2.0 / 3},
                                 {1.0 / 24, -1.0 / 12, 1.0 / 6, -1.0 / 3, 2.0 / 3},
                                 {0, 0, 0, 0, 1}};
  for (int i = 0; i < 6; ++i) {
    U[i] = 0;
    for (int k = 0; k < 5; ++k) U[i] += G[i][k] * g[k];
  }
}

}  // namespace

void set_conv_algo(ConvAlgo a) { g_conv_algo = a; }
ConvAlgo conv_algo() { return g_conv_algo; }

bool conv2d_winograd_eligible(const Conv2dShape& s) {
  if (s.stride_h != 1 || s.stride_w != 1 || s.in_c < 8 || s.out_c < 8) return false;
  const bool k3x3 = s.kh == 3 && s.kw == 3 && s.pad_h == s.pad_w && s.pad_h <= 1;
  const bool row5 = s.kh == 1 && s.kw == 5 && s.pad_h == 0 && s.pad_w <= 2;
  const bool col5 = s.kh == 5 && s.kw == 1 && s.pad_w == 0 && s.pad_h <= 2;
  return k3x3 || row5 || col5;
}

PackedConv2d conv2d_pack(const Conv2dShape& s, const float* weight_oihw, const float* bias) {
  if (s.in_c <= 0 || s.out_c <= 0 || s.kh <= 0 || s.kw <= 0 || s.stride_h <= 0 || s.stride_w <= 0 || s.pad_h < 0 ||
      s.pad_w < 0)
    throw Error(ErrorKind::Internal, "conv2d_pack: invalid convolution shape");
  if (!weight_oihw) throw Error(ErrorKind::Internal, "conv2d_pack: no weights");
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
  if (g_conv_algo == ConvAlgo::Auto && conv2d_winograd_eligible(s)) {
    const std::size_t C = std::size_t(s.in_c);
    const bool k3x3 = s.kh == 3;
    const int positions = k3x3 ? 16 : 6;
    p.winograd_floats = std::size_t(positions) * nob * C * MR;
    p.winograd = conv_alloc_aligned(p.winograd_floats);
    float* u = p.winograd.get();
    std::memset(u, 0, p.winograd_floats * sizeof(float));
    double U[16];
    for (int o = 0; o < s.out_c; ++o)
      for (std::size_t c = 0; c < C; ++c) {
        const float* g = weight_oihw + (std::size_t(o) * C + c) * (k3x3 ? 9 : 5);
        if (k3x3)
          winograd_filter(g, reinterpret_cast<double(*)[4]>(U));
        else
          winograd_filter5(g, U);
        for (int xi = 0; xi < positions; ++xi)
          u[((std::size_t(xi) * nob + o / MR) * C + c) * MR + o % MR] = float(U[xi]);
      }
    return p;
  }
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
  const KernelTable& kt = kernel_table(p.isa);
  return p.winograd ? kt.conv2d_winograd_scratch_floats(p.shape, H, W) : kt.conv2d_scratch_floats(p.shape, H, W);
}

void conv2d_f32(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch,
                std::size_t scratch_floats) {
  // Both paths read the pack and the input size, so both check them.
  if (p.weight_oihw.empty()) throw Error(ErrorKind::Internal, "conv2d_f32: layer was not packed with conv2d_pack");
  if (H <= 0 || W <= 0 || p.shape.out_h(H) <= 0 || p.shape.out_w(W) <= 0)
    throw Error(ErrorKind::BadInput, "conv2d_f32: input smaller than the kernel");
  if (reference_mode()) {
    conv2d_f32_ref(p.shape, in, H, W, p.weight_oihw.data(), p.bias.data(), act, out);
    return;
  }
  if (!p.packed && !p.winograd) throw Error(ErrorKind::Internal, "conv2d_f32: layer was not packed with conv2d_pack");
  const Isa isa = active_isa();
  if (p.isa != isa)
    throw Error(ErrorKind::Internal, std::string("conv2d_f32: weights packed for ") + isa_name(p.isa) +
                                         " but the active ISA is " + isa_name(isa) + "; pack them again after set_isa()");
  const KernelTable& kt = kernel_table(p.isa);
  if (p.mr != kt.conv_mr) throw Error(ErrorKind::Internal, "conv2d_f32: packed tile rows do not match the kernel");
  const std::size_t need = conv2d_scratch_floats(p, H, W);
  if (!scratch || scratch_floats < need)
    throw Error(ErrorKind::Internal, "conv2d_f32: scratch of " + std::to_string(scratch ? scratch_floats : 0) +
                                         " floats, the optimized path needs conv2d_scratch_floats() = " +
                                         std::to_string(need));
  if (p.winograd)
    kt.conv2d_winograd(p, in, H, W, act, out, scratch);
  else
    kt.conv2d(p, in, H, W, act, out, scratch);
}

}  // namespace ss::kernels
