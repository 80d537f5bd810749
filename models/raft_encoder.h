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
               nn::Scratch scratch) const;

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
  void forward(const float* in, int h, int w, float* out, nn::Scratch scratch) const;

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
  void forward(const float* in, int h, int w, float* out, nn::Scratch scratch) const;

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

}  // namespace ss::models
