// 2-D convolution, float32, CHW, batch 1.
// Weights arrive in PyTorch OIHW order; the optimized path packs them once
// (conv2d_pack) so inference never re-lays them out.
#pragma once
#include <cstddef>
#include <memory>
#include <vector>

#include "kernels/isa.h"

namespace ss::kernels {

enum class Activation { None, ReLU, Sigmoid, Tanh };

struct Conv2dShape {
  // One place to spell a shape out positionally (models' layer tables).
  static Conv2dShape of(int in_c, int out_c, int kh, int kw, int stride_h = 1, int stride_w = 1, int pad_h = 0,
                        int pad_w = 0) {
    Conv2dShape s;
    s.in_c = in_c;
    s.out_c = out_c;
    s.kh = kh;
    s.kw = kw;
    s.stride_h = stride_h;
    s.stride_w = stride_w;
    s.pad_h = pad_h;
    s.pad_w = pad_w;
    return s;
  }
  int in_c = 0, out_c = 0;
  int kh = 1, kw = 1;
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;  // zero padding on each side
  int out_h(int h) const { return (h + 2 * pad_h - kh) / stride_h + 1; }
  int out_w(int w) const { return (w + 2 * pad_w - kw) / stride_w + 1; }
  double macs(int h, int w) const { return double(out_c) * in_c * kh * kw * out_h(h) * out_w(w); }
};

// Reference: a direct seven-deep loop. out (out_c, Ho, Wo) = act(conv(in) + bias).
// bias may be null.
void conv2d_f32_ref(const Conv2dShape& s, const float* in /* (in_c,H,W) */, int H, int W,
                    const float* weight_oihw /* (out_c,in_c,kh,kw) */, const float* bias /* (out_c) */,
                    Activation act, float* out /* (out_c,Ho,Wo) */);

// Weights laid out once for the optimized kernel; also keeps the OIHW copy so
// the reference path can run from the same object. The layout depends on the
// ISA's register tile (gemm.h), so the pack records the ISA it was made for.
struct PackedConv2d {
  Conv2dShape shape;
  std::vector<float> weight_oihw;  // (out_c,in_c,kh,kw)
  std::vector<float> bias;         // (out_c), zeros when the layer has none
  std::shared_ptr<float> packed;   // layout private to conv2d.cpp: panels of `mr` output channels
  std::size_t packed_floats = 0;
  Isa isa = Isa::Scalar;           // the ISA whose kernel reads `packed`
  int mr = 0;                      // that kernel's tile rows (kGemmMR of its ISA copy)
  // Winograd form (conv2d_winograd_isa.cpp), packed instead of `packed` for
  // eligible shapes: U = G g G^T (F(2x2,3x3), 16 positions) or G g (F(2,5),
  // 6) of every (out, in) pair, per position xi, in the same MR panels:
  // [xi][out block][in_c][mr].
  std::shared_ptr<float> winograd;
  std::size_t winograd_floats = 0;
};

// How conv2d_pack lays out a convolution: Auto takes the Winograd form for
// every shape conv2d_winograd_eligible() accepts and the direct (im2col +
// GEMM) form otherwise; Direct always takes the direct form (for A/B
// measurements and audits of the two forms; both match the reference).
enum class ConvAlgo { Auto, Direct };
void set_conv_algo(ConvAlgo a);
ConvAlgo conv_algo();
class ScopedConvAlgo {
 public:
  explicit ScopedConvAlgo(ConvAlgo a) : saved_(conv_algo()) { set_conv_algo(a); }
  ~ScopedConvAlgo() { set_conv_algo(saved_); }
  ScopedConvAlgo(const ScopedConvAlgo&) = delete;
  ScopedConvAlgo& operator=(const ScopedConvAlgo&) = delete;

 private:
  ConvAlgo saved_;
};

// Stride 1, at least 8 input and 8 output channels (below that the
// transforms outweigh the saving), and either 3x3 with the same padding of 0
// or 1 on both axes, or 1x5 / 5x1 with padding <= 2 along the kernel and
// none across it.
bool conv2d_winograd_eligible(const Conv2dShape& s);

// Packs for active_isa(). A shape with a non-positive size, stride or a
// negative padding, or a null weight pointer, is Error(Internal).
PackedConv2d conv2d_pack(const Conv2dShape& s, const float* weight_oihw, const float* bias /* nullable */);

// Floats of scratch the optimized kernel needs for an (H,W) input; the caller
// provides it (from the arena) so the kernel never allocates. It does not
// depend on the OpenMP thread count (it covers up to 8 threads; a call uses at
// most 8) and stays at most ~6 MiB of address space whatever the image size
// (each thread's region is followed by a 512 KiB gap it never touches, see
// conv2d_internal.h; allocate it uninitialised so the gaps stay unpaged). It is the figure
// of p.isa's kernel.
std::size_t conv2d_scratch_floats(const PackedConv2d& p, int H, int W);

// Dispatches on kernel_path(): reference or optimized. The optimized path runs
// p.isa's kernel and throws ss::Error if that is no longer active_isa() (a
// pack made before set_isa() must be made again), so a layout is never read
// by another ISA's kernel and a lowered ISA is never silently ignored. `out`
// may be a channel slice of a larger tensor (CHW slices are contiguous), which
// is how models concatenate for free. `scratch` holds `scratch_floats` floats,
// at least conv2d_scratch_floats(p, H, W); it may be null (and 0) only in
// reference mode.
//
// Arguments are checked here, in both modes, and nowhere below (the ISA
// copies trust them), as deconv2d_f32 does: an input smaller than the kernel
// is Error(BadInput); an unpacked layer, a pack for another ISA or too little
// scratch is Error(Internal).
void conv2d_f32(const PackedConv2d& p, const float* in, int H, int W, Activation act, float* out, float* scratch,
                std::size_t scratch_floats);

}  // namespace ss::kernels
