// Network layers built from a WeightStore prefix, shared by the models.
//
// Every layer has the same five parts, so a model is its layers plus the
// order it runs them in:
//   constructor   the configuration (prefix in the weight file, shape, norm),
//                 no weights: a model builds its layers first, so its
//                 manifest can be derived from them;
//   manifest(m)   appends the layer's ManifestEntry items (a model's manifest
//                 is the union of its layers');
//   load(ws)      reads, folds (BatchNorm into the conv before it) and packs
//                 for the kernel, once;
//   out_h/out_w, flops, scratch_floats(h, w)   for the model's arena layout;
//   forward(...)  runs the kernel.
//
// Memory: forward() never allocates. Callers pass the output buffer and a
// Scratch block of at least scratch_floats(H, W) floats, which the layer carves
// with a Bump pointer (64-byte aligned pieces, nn::padded_floats granularity);
// the kernels check the block's size.
#pragma once
#include <string>
#include <vector>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "kernels/deconv2d.h"
#include "nn/tensor.h"
#include "nn/trace.h"
#include "nn/weights.h"

namespace ss::nn {

// Carves aligned pieces from a caller-owned scratch block. With a null block
// it only counts, which is how scratch_floats() mirrors forward() exactly.
struct Bump {
  Scratch block;
  std::size_t used = 0;  // floats
  float* take(std::size_t n) {
    float* p = block.data ? block.data + used : nullptr;
    used += padded_floats(n);
    if (block.data && used > block.floats)
      throw Error(ErrorKind::Internal, "scratch block of " + std::to_string(block.floats) + " floats is too small");
    return p;
  }
  // What is left after the pieces taken so far (null when counting).
  Scratch rest() const { return block.data ? Scratch{block.data + used, block.floats - used} : Scratch{}; }
};

enum class Norm { None, Batch, Instance };

// InstanceNorm2d(affine=False, eps=1e-5) as torch: per channel over H*W with
// the biased variance; optionally followed by ReLU. In place, no allocation.
void instance_norm_inplace(float* x /* (C,H,W) */, int C, int H, int W, bool relu, float eps = 1e-5f);

// Elementwise activations in place (OpenMP over the buffer).
void relu_inplace(float* x, std::size_t n);
void tanh_inplace(float* x, std::size_t n);

// Conv2d with its bias, and (Norm::Batch) the BatchNorm that follows it folded
// in: w' = w * g/sqrt(v+eps), b' = (b - m) * g/sqrt(v+eps) + beta, eps 1e-5.
class Conv2d {
 public:
  Conv2d() = default;
  // prefix: "fnet.conv1"; bn_prefix: "fnet.norm1" when norm == Batch.
  Conv2d(std::string prefix, kernels::Conv2dShape shape, Norm norm = Norm::None, std::string bn_prefix = "",
         std::vector<std::string> bn_aliases = {});

  // Manifest entries for the conv and, when folded, its BatchNorm (plus the
  // aliases under which torch's state_dict lists the same BN module again).
  // with_aliases=false leaves the duplicate BN names out (files that dropped them).
  void manifest(Manifest& m, bool with_aliases = true) const;
  bool defined() const { return shape_.out_c > 0; }
  // Reads, folds and packs. `scale` multiplies weights and bias afterwards,
  // i.e. the output (RAFT's 0.25 mask factor; a power of two keeps it exact).
  void load(const WeightStore& ws, float scale = 1.f);
  // The same with the input scaled instead: weights times `input_scale`,
  // bias untouched (the blur net's Caffe Scale layers in front of a conv).
  void load_scaling_input(const WeightStore& ws, float input_scale);
  // Fuses several convs that read the same input into one with their output
  // channels stacked in order (e.g. GRU convz|convr): one pass over the input.
  static Conv2d fused(const std::vector<const Conv2d*>& parts, const WeightStore& ws);

  const kernels::Conv2dShape& shape() const { return shape_; }
  Norm norm() const { return norm_; }
  // The weight file prefix, which is also the layer's trace name.
  const std::string& name() const { return prefix_; }
  // The kernel forward() runs, for the trace (TraceMeta::kernel): the pack's
  // form and ISA ("conv2d winograd F(2x2,3x3) avx2", "conv2d direct avx2"),
  // or "conv2d reference" in reference mode.
  std::string kernel_desc() const;
  int out_h(int h) const { return shape_.out_h(h); }
  int out_w(int w) const { return shape_.out_w(w); }
  double flops(int h, int w) const { return 2.0 * shape_.macs(h, w); }
  std::size_t scratch_floats(int h, int w) const;
  // out (out_c, Ho, Wo) = act(conv(in)); `out` may be a channel slice.
  void forward(const float* in, int h, int w, kernels::Activation act, float* out, Scratch scratch) const;

 private:
  void read_oihw(const WeightStore& ws, std::vector<float>& w, std::vector<float>& b) const;
  void load_scaled(const WeightStore& ws, float output_scale, float input_scale);
  std::string prefix_, bn_prefix_;
  std::vector<std::string> bn_aliases_;
  kernels::Conv2dShape shape_;
  Norm norm_ = Norm::None;
  kernels::PackedConv2d packed_;
};

// conv -> norm -> relu, the unit every encoder block repeats. Batch norm is
// folded into the conv and ReLU fused into its epilogue; instance norm runs on
// the output in place.
class ConvNormReLU {
 public:
  ConvNormReLU() = default;
  ConvNormReLU(const std::string& conv_prefix, const std::string& norm_prefix, kernels::Conv2dShape s, Norm norm,
               bool relu = true, std::vector<std::string> bn_aliases = {});
  void manifest(Manifest& m, bool aliases = true) const { conv_.manifest(m, aliases); }
  void load(const WeightStore& ws) { conv_.load(ws); }
  int out_c() const { return conv_.shape().out_c; }
  int out_h(int h) const { return conv_.out_h(h); }
  int out_w(int w) const { return conv_.out_w(w); }
  double flops(int h, int w) const { return conv_.flops(h, w); }
  std::size_t scratch_floats(int h, int w) const { return conv_.scratch_floats(h, w); }
  void forward(const float* in, int h, int w, float* out, Scratch scratch) const;
  // Hands forward()'s output `out` for an (h, w) input to `trace` (when
  // non-null) as name() + suffix: the unit's output after its norm and ReLU,
  // which is what torchvision's Conv2dNormActivation module returns.
  void trace(Trace* trace, const float* out, int h, int w, const char* suffix = "") const;
  const std::string& name() const { return conv_.name(); }

 private:
  Conv2d conv_;
  Norm norm_ = Norm::None;
  bool relu_ = true;
};

// ConvTranspose2d = Caffe Deconvolution (kernels/deconv2d.h), square kernel,
// no padding, no bias (the blur FCN's upsampling layers have bias_term
// false, so the file holds only `prefix.weight`, (in_c, out_c, k, k)).
class Deconv2d {
 public:
  Deconv2d() = default;
  Deconv2d(std::string prefix, kernels::Deconv2dShape shape);

  void manifest(Manifest& m) const;
  bool defined() const { return shape_.out_c > 0; }
  void load(const WeightStore& ws);

  const kernels::Deconv2dShape& shape() const { return shape_; }
  int out_h(int h) const { return shape_.out_h(h); }
  int out_w(int w) const { return shape_.out_w(w); }
  double flops(int h, int w) const { return 2.0 * shape_.macs(h, w); }
  std::size_t scratch_floats(int h, int w) const { return kernels::deconv2d_scratch_floats(packed_, h, w); }
  // out (out_c, (h-1)*stride + k, (w-1)*stride + k), overwritten.
  void forward(const float* in, int h, int w, float* out, Scratch scratch) const;

 private:
  std::string prefix_;
  kernels::Deconv2dShape shape_;
  kernels::PackedDeconv2d packed_;
};

}  // namespace ss::nn
