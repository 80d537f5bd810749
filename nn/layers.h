// Network layers built from a WeightStore prefix, shared by the models.
//
// Each layer is constructed from its configuration (prefix, shapes, norm), can
// list its ManifestEntry items (so a model's manifest is the union of its
// layers'), and is then loaded once: weights are packed for the optimized conv
// kernel at load time and BatchNorm is folded into the preceding convolution.
//
// Memory: forward() never allocates. Callers pass the output buffer and a
// scratch block of at least scratch_floats(H, W) floats, which the layer carves
// with a Bump pointer (64-byte aligned pieces, nn::padded_floats granularity).
#pragma once
#include <string>
#include <vector>

#include "kernels/conv2d.h"
#include "nn/tensor.h"
#include "nn/weights.h"

namespace ss::nn {

// Carves aligned pieces from a caller-owned scratch block. With a null base it
// only counts, which is how scratch_floats() mirrors forward() exactly.
struct Bump {
  float* base = nullptr;
  std::size_t used = 0;  // floats
  float* take(std::size_t n) {
    float* p = base ? base + used : nullptr;
    used += padded_floats(n);
    return p;
  }
  float* rest() const { return base ? base + used : nullptr; }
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
  // Reads, folds and packs. `scale` multiplies weights and bias afterwards
  // (RAFT's 0.25 mask factor; a power of two keeps it exact).
  void load(const WeightStore& ws, float scale = 1.f);
  // Fuses several convs that read the same input into one with their output
  // channels stacked in order (e.g. GRU convz|convr): one pass over the input.
  static Conv2d fused(const std::vector<const Conv2d*>& parts, const WeightStore& ws);

  const kernels::Conv2dShape& shape() const { return shape_; }
  Norm norm() const { return norm_; }
  int out_h(int h) const { return shape_.out_h(h); }
  int out_w(int w) const { return shape_.out_w(w); }
  double flops(int h, int w) const { return 2.0 * shape_.macs(h, w); }
  std::size_t scratch_floats(int h, int w) const;
  // out (out_c, Ho, Wo) = act(conv(in)); `out` may be a channel slice.
  void forward(const float* in, int h, int w, kernels::Activation act, float* out, float* scratch) const;

 private:
  void read_oihw(const WeightStore& ws, std::vector<float>& w, std::vector<float>& b) const;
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
  void forward(const float* in, int h, int w, float* out, float* scratch) const;

 private:
  Conv2d conv_;
  Norm norm_ = Norm::None;
  bool relu_ = true;
};

}  // namespace ss::nn
