#include "models/raft_encoder.h"

#include <algorithm>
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
// ResidualBlock

ResidualBlock::ResidualBlock(const std::string& p, int in_planes, int planes, Norm norm, int stride)
    : in_planes_(in_planes), planes_(planes), stride_(stride) {
  conv1_ = ConvNormReLU(p + ".conv1", p + ".norm1", conv_shape(in_planes, planes, 3, stride, 1), norm);
  conv2_ = ConvNormReLU(p + ".conv2", p + ".norm2", conv_shape(planes, planes, 3, 1, 1), norm);
  // The authors build downsample = Sequential(conv1x1, norm3) only for stride
  // != 1 (every RAFT block with a channel change is also strided); with batch
  // norm, torch saves that BN as both downsample.1 and norm3.
  has_down_ = stride != 1;
  if (!has_down_ && in_planes != planes)
    throw Error(ErrorKind::Internal, p + ": stride-1 block with a channel change has no skip projection");
  if (has_down_)
    down_ = ConvNormReLU(p + ".downsample.0", p + ".downsample.1", conv_shape(in_planes, planes, 1, stride, 0), norm,
                         /*relu=*/false, {p + ".norm3"});
}

void ResidualBlock::manifest(Manifest& m, bool aliases) const {
  conv1_.manifest(m, aliases);
  conv2_.manifest(m, aliases);
  if (has_down_) down_.manifest(m, aliases);
}

void ResidualBlock::load(const WeightStore& ws) {
  conv1_.load(ws);
  conv2_.load(ws);
  if (has_down_) down_.load(ws);
}

double ResidualBlock::flops(int h, int w) const {
  const int ho = out_h(h), wo = out_w(w);
  return conv1_.flops(h, w) + conv2_.flops(ho, wo) + (has_down_ ? down_.flops(h, w) : 0.0);
}

std::size_t ResidualBlock::scratch_floats(int h, int w) const {
  const int ho = out_h(h), wo = out_w(w);
  const std::size_t n = std::size_t(planes_) * ho * wo;
  Bump b;
  b.take(n);                     // y1
  if (has_down_) b.take(n);      // skip
  std::size_t conv = std::max(conv1_.scratch_floats(h, w), conv2_.scratch_floats(ho, wo));
  if (has_down_) conv = std::max(conv, down_.scratch_floats(h, w));
  return b.used + conv;
}

void ResidualBlock::forward(const float* in, int h, int w, float* out, nn::Scratch scratch) const {
  const int ho = out_h(h), wo = out_w(w);
  const std::size_t n = std::size_t(planes_) * ho * wo;
  Bump b{scratch};
  float* y1 = b.take(n);                          // (planes, ho, wo)
  float* skip = has_down_ ? b.take(n) : nullptr;  // (planes, ho, wo)
  const nn::Scratch cs = b.rest();
  conv1_.forward(in, h, w, y1, cs);
  conv2_.forward(y1, ho, wo, out, cs);  // out (planes, ho, wo) = y
  if (has_down_) down_.forward(in, h, w, skip, cs);
  add_relu(out, has_down_ ? skip : in, n);
}

// ---------------------------------------------------------------------------
// BottleneckBlock

BottleneckBlock::BottleneckBlock(const std::string& p, int in_planes, int planes, Norm norm, int stride)
    : in_planes_(in_planes), planes_(planes), stride_(stride) {
  const int q = planes / 4;
  conv1_ = ConvNormReLU(p + ".conv1", p + ".norm1", conv_shape(in_planes, q, 1, 1, 0), norm);
  conv2_ = ConvNormReLU(p + ".conv2", p + ".norm2", conv_shape(q, q, 3, stride, 1), norm);
  conv3_ = ConvNormReLU(p + ".conv3", p + ".norm3", conv_shape(q, planes, 1, 1, 0), norm);
  has_down_ = stride != 1;
  if (!has_down_ && in_planes != planes)
    throw Error(ErrorKind::Internal, p + ": stride-1 block with a channel change has no skip projection");
  if (has_down_)
    down_ = ConvNormReLU(p + ".downsample.0", p + ".downsample.1", conv_shape(in_planes, planes, 1, stride, 0), norm,
                         /*relu=*/false, {p + ".norm4"});
}

void BottleneckBlock::manifest(Manifest& m, bool aliases) const {
  conv1_.manifest(m, aliases);
  conv2_.manifest(m, aliases);
  conv3_.manifest(m, aliases);
  if (has_down_) down_.manifest(m, aliases);
}

void BottleneckBlock::load(const WeightStore& ws) {
  conv1_.load(ws);
  conv2_.load(ws);
  conv3_.load(ws);
  if (has_down_) down_.load(ws);
}

double BottleneckBlock::flops(int h, int w) const {
  const int ho = out_h(h), wo = out_w(w);
  return conv1_.flops(h, w) + conv2_.flops(h, w) + conv3_.flops(ho, wo) + (has_down_ ? down_.flops(h, w) : 0.0);
}

std::size_t BottleneckBlock::scratch_floats(int h, int w) const {
  const int ho = out_h(h), wo = out_w(w), q = planes_ / 4;
  Bump b;
  b.take(std::size_t(q) * h * w);     // y1
  b.take(std::size_t(q) * ho * wo);   // y2
  if (has_down_) b.take(std::size_t(planes_) * ho * wo);
  std::size_t conv = std::max({conv1_.scratch_floats(h, w), conv2_.scratch_floats(h, w), conv3_.scratch_floats(ho, wo)});
  if (has_down_) conv = std::max(conv, down_.scratch_floats(h, w));
  return b.used + conv;
}

void BottleneckBlock::forward(const float* in, int h, int w, float* out, nn::Scratch scratch) const {
  const int ho = out_h(h), wo = out_w(w), q = planes_ / 4;
  Bump b{scratch};
  float* y1 = b.take(std::size_t(q) * h * w);                                  // (planes/4, h, w)
  float* y2 = b.take(std::size_t(q) * ho * wo);                                // (planes/4, ho, wo)
  float* skip = has_down_ ? b.take(std::size_t(planes_) * ho * wo) : nullptr;  // (planes, ho, wo)
  const nn::Scratch cs = b.rest();
  conv1_.forward(in, h, w, y1, cs);
  conv2_.forward(y1, h, w, y2, cs);
  conv3_.forward(y2, ho, wo, out, cs);  // out (planes, ho, wo) = y
  if (has_down_) down_.forward(in, h, w, skip, cs);
  add_relu(out, has_down_ ? skip : in, std::size_t(planes_) * ho * wo);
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
      res_.emplace_back(lp + ".0", in_planes, dims[l], norm, stride);
      res_.emplace_back(lp + ".1", dims[l], dims[l], norm, 1);
    } else {
      bot_.emplace_back(lp + ".0", in_planes, dims[l], norm, stride);
      bot_.emplace_back(lp + ".1", dims[l], dims[l], norm, 1);
    }
    in_planes = dims[l];
  }
  head_ = Conv2d(p + ".conv2", conv_shape(in_planes, output_dim, 1, 1, 0));
}

template <class F>
void Encoder::for_each_block(F&& f) const {
  for (const auto& b : res_) f(b);
  for (const auto& b : bot_) f(b);
}

void Encoder::manifest(Manifest& m, bool aliases) const {
  stem_.manifest(m, aliases);
  for_each_block([&](const auto& b) { b.manifest(m, aliases); });
  head_.manifest(m, aliases);
}

void Encoder::load(const WeightStore& ws) {
  stem_.load(ws);
  for (auto& b : res_) b.load(ws);
  for (auto& b : bot_) b.load(ws);
  head_.load(ws);
}

int Encoder::out_h(int h) const {
  h = stem_.out_h(h);
  for_each_block([&](const auto& b) { h = b.out_h(h); });
  return h;
}

int Encoder::out_w(int w) const {
  w = stem_.out_w(w);
  for_each_block([&](const auto& b) { w = b.out_w(w); });
  return w;
}

double Encoder::flops(int h, int w) const {
  double f = stem_.flops(h, w);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for_each_block([&](const auto& b) {
    f += b.flops(h, w);
    h = b.out_h(h);
    w = b.out_w(w);
  });
  return f + head_.flops(h, w);
}

// Two ping-pong activation buffers sized for the largest block output, plus
// the largest per-layer scratch.
std::size_t Encoder::scratch_floats(int h, int w) const {
  std::size_t act = std::size_t(stem_.out_c()) * stem_.out_h(h) * stem_.out_w(w);
  std::size_t sc = stem_.scratch_floats(h, w);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for_each_block([&](const auto& b) {
    sc = std::max(sc, b.scratch_floats(h, w));
    h = b.out_h(h);
    w = b.out_w(w);
    act = std::max(act, std::size_t(b.out_c()) * h * w);
  });
  sc = std::max(sc, head_.scratch_floats(h, w));
  Bump b;
  b.take(act);
  b.take(act);
  return b.used + sc;
}

void Encoder::forward(const float* in, int h, int w, float* out, nn::Scratch scratch) const {
  std::size_t act = std::size_t(stem_.out_c()) * stem_.out_h(h) * stem_.out_w(w);
  {
    int hh = stem_.out_h(h), ww = stem_.out_w(w);
    for_each_block([&](const auto& b) {
      hh = b.out_h(hh);
      ww = b.out_w(ww);
      act = std::max(act, std::size_t(b.out_c()) * hh * ww);
    });
  }
  Bump bump{scratch};
  float* a = bump.take(act);  // ping (C_l, h_l, w_l), the largest is (64|32, h/2, w/2)
  float* b = bump.take(act);  // pong
  const nn::Scratch cs = bump.rest();
  stem_.forward(in, h, w, a, cs);
  h = stem_.out_h(h);
  w = stem_.out_w(w);
  for_each_block([&](const auto& blk) {
    blk.forward(a, h, w, b, cs);
    h = blk.out_h(h);
    w = blk.out_w(w);
    std::swap(a, b);
  });
  head_.forward(a, h, w, Activation::None, out, cs);  // out (output_dim, h/8, w/8)
}

}  // namespace ss::models
