#include "nn/layers.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "nn/error.h"

namespace ss::nn {

using kernels::Activation;
using kernels::Conv2dShape;

// ---------------------------------------------------------------------------
// Elementwise helpers and instance norm (memory-bound model-level loops).

void relu_inplace(float* x, std::size_t n) {
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) x[i] = x[i] > 0.f ? x[i] : 0.f;
}

void tanh_inplace(float* x, std::size_t n) {
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) x[i] = std::tanh(x[i]);
}

void instance_norm_inplace(float* x, int C, int H, int W, bool relu, float eps) {
  const std::size_t n = std::size_t(H) * W;
  // Two passes in double: the mean first so the variance is not a difference
  // of large sums (the planes reach 512x218 values).
#pragma omp parallel for schedule(static)
  for (int c = 0; c < C; ++c) {
    float* p = x + std::size_t(c) * n;
    // Eight independent double lanes: the compiler may vectorise them (a
    // single accumulator is a serial add chain), and double keeps the sum of
    // ~1e5 terms exact to float precision.
    constexpr int L = 8;
    const std::size_t nb = n / L * L;
    double acc[L] = {};
    for (std::size_t i = 0; i < nb; i += L)
      for (int j = 0; j < L; ++j) acc[j] += double(p[i + j]);
    double s = 0;
    for (int j = 0; j < L; ++j) s += acc[j];
    for (std::size_t i = nb; i < n; ++i) s += p[i];
    const double mean = s / double(n);
    double vacc[L] = {};
    for (std::size_t i = 0; i < nb; i += L)
      for (int j = 0; j < L; ++j) {
        const double d = double(p[i + j]) - mean;
        vacc[j] += d * d;
      }
    double v = 0;
    for (int j = 0; j < L; ++j) v += vacc[j];
    for (std::size_t i = nb; i < n; ++i) {
      const double d = double(p[i]) - mean;
      v += d * d;
    }
    const double var = v / double(n);  // biased, as torch's instance norm
    const float inv = float(1.0 / std::sqrt(var + double(eps)));
    const float m = float(mean);
    if (relu) {
      for (std::size_t i = 0; i < n; ++i) {
        const float y = (p[i] - m) * inv;
        p[i] = y > 0.f ? y : 0.f;
      }
    } else {
      for (std::size_t i = 0; i < n; ++i) p[i] = (p[i] - m) * inv;
    }
  }
}

// ---------------------------------------------------------------------------
// Conv2d

Conv2d::Conv2d(std::string prefix, Conv2dShape shape, Norm norm, std::string bn_prefix,
               std::vector<std::string> bn_aliases)
    : prefix_(std::move(prefix)),
      bn_prefix_(std::move(bn_prefix)),
      bn_aliases_(std::move(bn_aliases)),
      shape_(shape),
      norm_(norm) {}

void Conv2d::manifest(Manifest& m, bool with_aliases) const {
  const Conv2dShape& s = shape_;
  m.push_back({prefix_ + ".weight", {s.out_c, s.in_c, s.kh, s.kw}});
  m.push_back({prefix_ + ".bias", {s.out_c}});
  if (norm_ == Norm::Batch) {
    std::vector<std::string> names = {bn_prefix_};
    if (with_aliases) names.insert(names.end(), bn_aliases_.begin(), bn_aliases_.end());
    for (const std::string& p : names)
      for (const char* f : {".weight", ".bias", ".running_mean", ".running_var"}) m.push_back({p + f, {s.out_c}});
  }
}

void Conv2d::read_oihw(const WeightStore& ws, std::vector<float>& w, std::vector<float>& b) const {
  const Conv2dShape& s = shape_;
  w = ws.get(prefix_ + ".weight").data;
  b = ws.get(prefix_ + ".bias").data;
  if (w.size() != std::size_t(s.out_c) * s.in_c * s.kh * s.kw || b.size() != std::size_t(s.out_c))
    throw Error(ErrorKind::BadWeights, prefix_ + ": weight or bias has the wrong size");
  if (norm_ != Norm::Batch) return;
  const auto& g = ws.get(bn_prefix_ + ".weight").data;
  const auto& beta = ws.get(bn_prefix_ + ".bias").data;
  const auto& mean = ws.get(bn_prefix_ + ".running_mean").data;
  const auto& var = ws.get(bn_prefix_ + ".running_var").data;
  // torch's state_dict lists a BN module shared by two attributes under both
  // names; the copies must agree or the file was assembled wrongly.
  for (const std::string& a : bn_aliases_)
    if (ws.has(a + ".weight"))
    for (const char* f : {".weight", ".bias", ".running_mean", ".running_var"})
      if (ws.get(a + f).data != ws.get(bn_prefix_ + f).data)
        throw Error(ErrorKind::BadWeights, a + f + " differs from " + bn_prefix_ + f + " (the same BatchNorm)");
  const std::size_t per_out = std::size_t(s.in_c) * s.kh * s.kw;
  for (int o = 0; o < s.out_c; ++o) {
    if (!(var[o] >= 0.f)) throw Error(ErrorKind::BadWeights, bn_prefix_ + ".running_var has a negative value");
    const double k = double(g[o]) / std::sqrt(double(var[o]) + 1e-5);
    for (std::size_t i = 0; i < per_out; ++i) w[o * per_out + i] = float(double(w[o * per_out + i]) * k);
    b[o] = float((double(b[o]) - double(mean[o])) * k + double(beta[o]));
  }
}

void Conv2d::load(const WeightStore& ws, float scale) {
  std::vector<float> w, b;  // (out_c,in_c,kh,kw), (out_c)
  read_oihw(ws, w, b);
  if (scale != 1.f) {
    for (float& v : w) v *= scale;
    for (float& v : b) v *= scale;
  }
  packed_ = kernels::conv2d_pack(shape_, w.data(), b.data());
}

Conv2d Conv2d::fused(const std::vector<const Conv2d*>& parts, const WeightStore& ws) {
  if (parts.empty()) throw Error(ErrorKind::Internal, "Conv2d::fused of nothing");
  Conv2d f = *parts[0];
  f.prefix_ = "";
  f.shape_.out_c = 0;
  std::vector<float> W, B;  // stacked (sum out_c, in_c, kh, kw), (sum out_c)
  for (const Conv2d* p : parts) {
    const Conv2dShape &a = p->shape_, &b = parts[0]->shape_;
    if (a.in_c != b.in_c || a.kh != b.kh || a.kw != b.kw || a.stride_h != b.stride_h || a.stride_w != b.stride_w ||
        a.pad_h != b.pad_h || a.pad_w != b.pad_w)
      throw Error(ErrorKind::Internal, "Conv2d::fused: incompatible convolutions");
    std::vector<float> w, bias;
    p->read_oihw(ws, w, bias);
    W.insert(W.end(), w.begin(), w.end());
    B.insert(B.end(), bias.begin(), bias.end());
    f.shape_.out_c += a.out_c;
  }
  f.norm_ = Norm::None;
  f.packed_ = kernels::conv2d_pack(f.shape_, W.data(), B.data());
  return f;
}

std::size_t Conv2d::scratch_floats(int h, int w) const { return kernels::conv2d_scratch_floats(packed_, h, w); }

void Conv2d::forward(const float* in, int h, int w, Activation act, float* out, float* scratch) const {
  if (packed_.weight_oihw.empty()) throw Error(ErrorKind::Internal, "Conv2d " + prefix_ + " used before load()");
  kernels::conv2d_f32(packed_, in, h, w, act, out, scratch);
}

// ---------------------------------------------------------------------------
// ConvNormReLU

ConvNormReLU::ConvNormReLU(const std::string& conv_prefix, const std::string& norm_prefix, Conv2dShape s, Norm norm,
                           bool relu, std::vector<std::string> bn_aliases)
    : conv_(conv_prefix, s, norm, norm == Norm::Batch ? norm_prefix : "", std::move(bn_aliases)),
      norm_(norm),
      relu_(relu) {}

void ConvNormReLU::forward(const float* in, int h, int w, float* out, float* scratch) const {
  if (norm_ == Norm::Instance) {
    conv_.forward(in, h, w, Activation::None, out, scratch);
    instance_norm_inplace(out, conv_.shape().out_c, conv_.out_h(h), conv_.out_w(w), relu_);
  } else {
    conv_.forward(in, h, w, relu_ ? Activation::ReLU : Activation::None, out, scratch);
  }
}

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

void ResidualBlock::forward(const float* in, int h, int w, float* out, float* scratch) const {
  const int ho = out_h(h), wo = out_w(w);
  const std::size_t n = std::size_t(planes_) * ho * wo;
  Bump b{scratch};
  float* y1 = b.take(n);                          // (planes, ho, wo)
  float* skip = has_down_ ? b.take(n) : nullptr;  // (planes, ho, wo)
  float* cs = b.rest();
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

void BottleneckBlock::forward(const float* in, int h, int w, float* out, float* scratch) const {
  const int ho = out_h(h), wo = out_w(w), q = planes_ / 4;
  Bump b{scratch};
  float* y1 = b.take(std::size_t(q) * h * w);                                  // (planes/4, h, w)
  float* y2 = b.take(std::size_t(q) * ho * wo);                                // (planes/4, ho, wo)
  float* skip = has_down_ ? b.take(std::size_t(planes_) * ho * wo) : nullptr;  // (planes, ho, wo)
  float* cs = b.rest();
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

void Encoder::forward(const float* in, int h, int w, float* out, float* scratch) const {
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
  float* cs = bump.rest();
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

}  // namespace ss::nn
