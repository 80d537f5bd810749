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

// Authors' extractor.py ResidualBlock (BasicEncoder):
//   y = relu(norm1(conv1(x)));  y = relu(norm2(conv2(y)))   (3x3, conv1 strided)
//   x = downsample(x) = norm3(conv1x1 strided(x))  when stride != 1
//   out = relu(x + y)
class ResidualBlock {
 public:
  ResidualBlock() = default;
  ResidualBlock(const std::string& prefix, int in_planes, int planes, Norm norm, int stride);
  void manifest(Manifest& m, bool aliases = true) const;
  void load(const WeightStore& ws);
  int out_c() const { return planes_; }
  int out_h(int h) const { return conv1_.out_h(h); }
  int out_w(int w) const { return conv1_.out_w(w); }
  double flops(int h, int w) const;
  std::size_t scratch_floats(int h, int w) const;
  void forward(const float* in /* (in_planes,h,w) */, int h, int w, float* out /* (planes,Ho,Wo) */,
               float* scratch) const;

 private:
  int in_planes_ = 0, planes_ = 0, stride_ = 1;
  bool has_down_ = false;
  ConvNormReLU conv1_, conv2_, down_;
};

// Authors' extractor.py BottleneckBlock (SmallEncoder):
//   y = relu(norm1(conv1x1(x) -> planes/4)); y = relu(norm2(conv3x3 strided(y)));
//   y = relu(norm3(conv1x1(y) -> planes));  x = norm4(conv1x1 strided(x)) when stride != 1
//   out = relu(x + y)
class BottleneckBlock {
 public:
  BottleneckBlock() = default;
  BottleneckBlock(const std::string& prefix, int in_planes, int planes, Norm norm, int stride);
  void manifest(Manifest& m, bool aliases = true) const;
  void load(const WeightStore& ws);
  int out_c() const { return planes_; }
  int out_h(int h) const { return conv2_.out_h(h); }
  int out_w(int w) const { return conv2_.out_w(w); }
  double flops(int h, int w) const;
  std::size_t scratch_floats(int h, int w) const;
  void forward(const float* in, int h, int w, float* out, float* scratch) const;

 private:
  int in_planes_ = 0, planes_ = 0, stride_ = 1;
  bool has_down_ = false;
  ConvNormReLU conv1_, conv2_, conv3_, down_;
};

// BasicEncoder (RAFT-large: 64 -> 64,96,128 residual layers) and SmallEncoder
// (RAFT-small: 32 -> 32,64,96 bottleneck layers): conv7x7/2 + norm + relu,
// three two-block layers (strides 1,2,2), conv1x1 to output_dim. 1/8 resolution.
// Dropout is identity at inference.
class Encoder {
 public:
  enum class Kind { Basic, Small };
  Encoder() = default;
  Encoder(const std::string& prefix, Kind kind, int output_dim, Norm norm);
  void manifest(Manifest& m, bool aliases = true) const;
  void load(const WeightStore& ws);
  int output_dim() const { return output_dim_; }
  // Output spatial size for an (h, w) input.
  int out_h(int h) const;
  int out_w(int w) const;
  double flops(int h, int w) const;
  std::size_t scratch_floats(int h, int w) const;
  // in (3,h,w) normalised image -> out (output_dim, out_h, out_w).
  void forward(const float* in, int h, int w, float* out, float* scratch) const;

 private:
  template <class F>
  void for_each_block(F&& f) const;
  Kind kind_ = Kind::Basic;
  int output_dim_ = 0;
  ConvNormReLU stem_;
  std::vector<ResidualBlock> res_;
  std::vector<BottleneckBlock> bot_;
  Conv2d head_;
};

}  // namespace ss::nn
