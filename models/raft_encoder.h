// RAFT's feature and context encoders (the authors' core/extractor.py),
// built from the shared layers of nn/layers.h. They are RAFT's own
// architecture, so they live with the model, not in the layer library.
#pragma once
#include <string>
#include <vector>

#include "nn/layers.h"

namespace ss::models {

using nn::Conv2d;
using nn::ConvNormReLU;
using nn::Manifest;
using nn::Norm;
using nn::WeightStore;

// The authors' extractor.py blocks: a chain of conv + norm + relu layers
// whose output joins the input (projected when strided):
//   y = chain(x);  x = downsample(x) = norm(conv1x1 strided(x)) when stride != 1;
//   out = relu(x + y)
// ResidualBlock and BottleneckBlock below are its two chains.
class SkipBlock {
 public:
  SkipBlock() = default;
  void manifest(Manifest& m, bool aliases = true) const;
  void load(const WeightStore& ws);
  int out_c() const { return planes_; }
  int out_h(int h) const;
  int out_w(int w) const;
  double flops(int h, int w) const;
  std::size_t scratch_floats(int h, int w) const;
  // With a trace, every chain layer's output, the projected skip and the
  // block's output go to it under their module names + suffix.
  void forward(const float* in /* (in_planes,h,w) */, int h, int w, float* out /* (planes,Ho,Wo) */,
               nn::Scratch scratch, nn::Trace* trace = nullptr, const char* suffix = "") const;

 protected:
  // chain: the layers in order, the last one giving `planes` channels; the
  // downsample (stride != 1 only) has its batch norm also saved as
  // `<prefix>.<norm_alias>` by torch.
  SkipBlock(const std::string& prefix, int in_planes, int planes, Norm norm, int stride,
            std::vector<ConvNormReLU> chain, const std::string& norm_alias);

 private:
  static constexpr std::size_t kMaxChain = 3;  // the bottleneck's three layers
  std::string prefix_;  // "fnet.layer1.0": the block's trace name
  int planes_ = 0;
  bool has_down_ = false;
  std::vector<ConvNormReLU> chain_;
  ConvNormReLU down_;
};

// ResidualBlock (BasicEncoder): conv3x3 (strided) -> conv3x3; norm3 is the
// downsample's norm.
class ResidualBlock : public SkipBlock {
 public:
  ResidualBlock(const std::string& prefix, int in_planes, int planes, Norm norm, int stride);
};

// BottleneckBlock (SmallEncoder): conv1x1 -> planes/4, conv3x3 (strided),
// conv1x1 -> planes; norm4 is the downsample's norm.
class BottleneckBlock : public SkipBlock {
 public:
  BottleneckBlock(const std::string& prefix, int in_planes, int planes, Norm norm, int stride);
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
  // in (3,h,w) normalised image -> out (output_dim, out_h, out_w). With a
  // trace, every layer's output goes to it by module name + suffix (the
  // stem `fnet.conv1`, each block and its layers, the head `fnet.conv2`).
  void forward(const float* in, int h, int w, float* out, nn::Scratch scratch, nn::Trace* trace = nullptr,
               const char* suffix = "") const;

 private:
  Kind kind_ = Kind::Basic;
  int output_dim_ = 0;
  ConvNormReLU stem_;
  std::vector<SkipBlock> blocks_;  // three layers of two blocks
  Conv2d head_;
};

}  // namespace ss::models
