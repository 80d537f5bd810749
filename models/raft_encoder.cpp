#include "models/raft_encoder.h"

#include <algorithm>
#include <array>
#include <cstring>

#include "core/error.h"

namespace ss::models {

using kernels::Activation;
using kernels::Conv2dShape;
using nn::Bump;

static Conv2dShape conv_shape(int in_c, int out_c, int k, int stride, int pad) {
  Conv2dShape s;
  s.in_c = in_c;
  s.out_c = out_c;
  s.kh = s.kw = k;
  s.stride_h = s.stride_w = stride;
  s.pad_h = s.pad_w = pad;
  return s;
}

// out = relu(out + skip), the residual join of both block kinds.
static void add_relu(float* out, const float* skip, std::size_t n) {
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) {
    const float v = out[i] + skip[i];
    out[i] = v > 0.f ? v : 0.f;
  }
}

// ---------------------------------------------------------------------------
// SkipBlock and its two chains

SkipBlock::SkipBlock(const std::string& p, int in_planes, int planes, Norm norm, int stride,
                     std::vector<ConvNormReLU> chain, const std::string& norm_alias)
    : prefix_(p), planes_(planes), chain_(std::move(chain)) {
  if (chain_.empty() || chain_.size() > kMaxChain)
    throw Error(ErrorKind::Internal, p + ": a block chains 1 to " + std::to_string(kMaxChain) + " layers");
  // The authors build downsample = Sequential(conv1x1, norm) only for stride
  // != 1 (every RAFT block with a channel change is also strided); with batch
  // norm, torch saves that BN twice (downsample.1 and the alias).
  has_down_ = stride != 1;
  if (!has_down_ && in_planes != planes)
    throw Error(ErrorKind::Internal, p + ": stride-1 block with a channel change has no skip projection");
  if (has_down_)
    down_ = ConvNormReLU(p + ".downsample.0", p + ".downsample.1", conv_shape(in_planes, planes, 1, stride, 0), norm,
                         /*relu=*/false, {p + "." + norm_alias});
}

ResidualBlock::ResidualBlock(const std::string& p, int in_planes, int planes, Norm norm, int stride)
    : SkipBlock(p, in_planes, planes, norm, stride,
                {ConvNormReLU(p + ".conv1", p + ".norm1", conv_shape(in_planes, planes, 3, stride, 1), norm),
                 ConvNormReLU(p + ".conv2", p + ".norm2", conv_shape(planes, planes, 3, 1, 1), norm)},
                "norm3") {}

BottleneckBlock::BottleneckBlock(const std::string& p, int in_planes, int planes, Norm norm, int stride)
    : SkipBlock(p, in_planes, planes, norm, stride,
                {ConvNormReLU(p + ".conv1", p + ".norm1", conv_shape(in_planes, planes / 4, 1, 1, 0), norm),
                 ConvNormReLU(p + ".conv2", p + ".norm2", conv_shape(planes / 4, planes / 4, 3, stride, 1), norm),
                 ConvNormReLU(p + ".conv3", p + ".norm3", conv_shape(planes / 4, planes, 1, 1, 0), norm)},
                "norm4") {}

void SkipBlock::manifest(Manifest& m, bool aliases) const {
  for (const auto& c : chain_) c.manifest(m, aliases);
  if (has_down_) down_.manifest(m, aliases);
}

void SkipBlock::load(const WeightStore& ws) {
  for (auto& c : chain_) c.load(ws);
  if (has_down_) down_.load(ws);
}

int SkipBlock::out_h(int h) const {
  for (const auto& c : chain_) h = c.out_h(h);
  return h;
}

int SkipBlock::out_w(int w) const {
  for (const auto& c : chain_) w = c.out_w(w);
  return w;
}

double SkipBlock::flops(int h, int w) const {
  double f = has_down_ ? down_.flops(h, w) : 0.0;
  for (const auto& c : chain_) {
    f += c.flops(h, w);
    h = c.out_h(h);
    w = c.out_w(w);
  }
  return f;
}

// One buffer per intermediate layer output, the projected skip, and the
// largest layer scratch.
std::size_t SkipBlock::scratch_floats(int h, int w) const {
  Bump b;
  std::size_t conv = has_down_ ? down_.scratch_floats(h, w) : 0;
  const int ho = out_h(h), wo = out_w(w);
  for (std::size_t i = 0; i < chain_.size(); ++i) {
    conv = std::max(conv, chain_[i].scratch_floats(h, w));
    h = chain_[i].out_h(h);
    w = chain_[i].out_w(w);
    if (i + 1 < chain_.size()) b.take(std::size_t(chain_[i].out_c()) * h * w);  // y_i
  }
  if (has_down_) b.take(std::size_t(planes_) * ho * wo);  // skip
  return b.used + conv;
}

void SkipBlock::forward(const float* in, int h, int w, float* out, nn::Scratch scratch, nn::Trace* trace,
                        const char* suffix) const {
  const int h0 = h, w0 = w, ho = out_h(h), wo = out_w(w);
  Bump b{scratch};
  std::array<float*, kMaxChain> y{};  // y[i]: (out_c_i, h_i, w_i); the last is `out` (no heap: forward never allocates)
  {
    int hh = h, ww = w;
    for (std::size_t i = 0; i + 1 < chain_.size(); ++i) {
      hh = chain_[i].out_h(hh);
      ww = chain_[i].out_w(ww);
      y[i] = b.take(std::size_t(chain_[i].out_c()) * hh * ww);
    }
  }
  y[chain_.size() - 1] = out;                                                                 // (planes, ho, wo)
  float* skip = has_down_ ? b.take(std::size_t(planes_) * ho * wo) : nullptr;  // (planes, ho, wo)
  const nn::Scratch cs = b.rest();
  const float* x = in;
  for (std::size_t i = 0; i < chain_.size(); ++i) {
    chain_[i].forward(x, h, w, y[i], cs);
    if (trace) chain_[i].trace(trace, y[i], h, w, suffix);
    h = chain_[i].out_h(h);
    w = chain_[i].out_w(w);
    x = y[i];
  }
  if (has_down_) {
    down_.forward(in, h0, w0, skip, cs);
    if (trace) down_.trace(trace, skip, h0, w0, suffix);
  }
  add_relu(out, has_down_ ? skip : in, std::size_t(planes_) * ho * wo);
  if (trace) trace->record(prefix_ + suffix, nn::Tensor(out, nn::Shape{planes_, ho, wo}), {"add_relu"});
}

// ---------------------------------------------------------------------------
// Encoder

Encoder::Encoder(const std::string& p, Kind kind, int output_dim, Norm norm) : kind_(kind), output_dim_(output_dim) {
  const int stem = kind == Kind::Basic ? 64 : 32;
  const int dims[3] = {kind == Kind::Basic ? 64 : 32, kind == Kind::Basic ? 96 : 64, kind == Kind::Basic ? 128 : 96};
  stem_ = ConvNormReLU(p + ".conv1", p + ".norm1", conv_shape(3, stem, 7, 2, 3), norm);
  int in_planes = stem;
  for (int l = 0; l < 3; ++l) {
    const int stride = l == 0 ? 1 : 2;
    const std::string lp = p + ".layer" + std::to_string(l + 1);
    if (kind == Kind::Basic) {
      blocks_.push_back(ResidualBlock(lp + ".0", in_planes, dims[l], norm, stride));
      blocks_.push_back(ResidualBlock(lp + ".1", dims[l], dims[l], norm, 1));
    } else {
      blocks_.push_back(BottleneckBlock(lp + ".0", in_planes, dims[l], norm, stride));
      blocks_.push_back(BottleneckBlock(lp + ".1", dims[l], dims[l], norm, 1));
    }
    in_planes = dims[l];
  }
  head_ = Conv2d(p + ".conv2", conv_shape(in_planes, output_dim, 1, 1, 0));
}

void Encoder::manifest(Manifest& m, bool aliases) const {
  stem_.manifest(m, aliases);
  for (const auto& b : blocks_) b.manifest(m, aliases);
  head_.manifest(m, aliases);
}

void Encoder::load(const WeightStore& ws) {
  stem_.load(ws);
  for (auto& b : blocks_) b.load(ws);
  head_.load(ws);
}

int Encoder::out_h(int h) const {
  h = stem_.out_h(h);
  for (const auto& b : blocks_) h = b.out_h(h);
  return h;
}

int Encoder::out_w(int w) const {
  w = stem_.out_w(w);
  for (const auto& b : blocks_) w = b.out_w(w);
  return w;
}

double Encoder::flops(int h, int w) const {
  double f = stem_.flops(h, w);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for (const auto& b : blocks_) {
    f += b.flops(h, w);
    h = b.out_h(h);
    w = b.out_w(w);
  }
  return f + head_.flops(h, w);
}

// Two ping-pong activation buffers sized for the largest block output, plus
// the largest per-layer scratch.
std::size_t Encoder::scratch_floats(int h, int w) const {
  std::size_t act = std::size_t(stem_.out_c()) * stem_.out_h(h) * stem_.out_w(w);
  std::size_t sc = stem_.scratch_floats(h, w);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for (const auto& b : blocks_) {
    sc = std::max(sc, b.scratch_floats(h, w));
    h = b.out_h(h);
    w = b.out_w(w);
    act = std::max(act, std::size_t(b.out_c()) * h * w);
  }
  sc = std::max(sc, head_.scratch_floats(h, w));
  Bump b;
  b.take(act);
  b.take(act);
  return b.used + sc;
}

void Encoder::forward(const float* in, int h, int w, float* out, nn::Scratch scratch, nn::Trace* trace,
                      const char* suffix) const {
  std::size_t act = std::size_t(stem_.out_c()) * stem_.out_h(h) * stem_.out_w(w);
  {
    int hh = stem_.out_h(h), ww = stem_.out_w(w);
    for (const auto& b : blocks_) {
      hh = b.out_h(hh);
      ww = b.out_w(ww);
      act = std::max(act, std::size_t(b.out_c()) * hh * ww);
    }
  }
  Bump bump{scratch};
  float* a = bump.take(act);  // ping (C_l, h_l, w_l), the largest is (64|32, h/2, w/2)
  float* b = bump.take(act);  // pong
  const nn::Scratch cs = bump.rest();
  stem_.forward(in, h, w, a, cs);
  if (trace) stem_.trace(trace, a, h, w, suffix);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for (const auto& blk : blocks_) {
    blk.forward(a, h, w, b, cs, trace, suffix);
    h = blk.out_h(h);
    w = blk.out_w(w);
    std::swap(a, b);
  }
  head_.forward(a, h, w, Activation::None, out, cs);  // out (output_dim, h/8, w/8)
  if (trace)
    trace->record(head_.name() + suffix, nn::Tensor(out, nn::Shape{output_dim_, head_.out_h(h), head_.out_w(w)}),
                  {head_.kernel_desc()});
}

}  // namespace ss::models
