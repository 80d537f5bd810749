#include "nn/layers.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/error.h"
#include "kernels/kernel_path.h"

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

void Conv2d::load(const WeightStore& ws, float scale) { load_scaled(ws, scale, 1.f); }

void Conv2d::load_scaling_input(const WeightStore& ws, float input_scale) { load_scaled(ws, 1.f, input_scale); }

void Conv2d::load_scaled(const WeightStore& ws, float output_scale, float input_scale) {
  std::vector<float> w, b;  // (out_c,in_c,kh,kw), (out_c)
  read_oihw(ws, w, b);
  if (output_scale != 1.f) {
    for (float& v : w) v *= output_scale;
    for (float& v : b) v *= output_scale;
  }
  // conv(s * x) = (s * w) conv x + b: the bias stays.
  if (input_scale != 1.f)
    for (float& v : w) v *= input_scale;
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

std::string Conv2d::kernel_desc() const {
  if (kernels::reference_mode()) return "conv2d reference";
  std::string form = "direct";
  if (packed_.winograd) form = shape_.kh == 3 && shape_.kw == 3 ? "winograd F(2x2,3x3)" : "winograd F(2,5)";
  return "conv2d " + form + " " + kernels::isa_name(packed_.isa);
}

std::size_t Conv2d::scratch_floats(int h, int w) const { return kernels::conv2d_scratch_floats(packed_, h, w); }

void Conv2d::forward(const float* in, int h, int w, Activation act, float* out, Scratch scratch) const {
  if (packed_.weight_oihw.empty()) throw Error(ErrorKind::Internal, "Conv2d " + prefix_ + " used before load()");
  kernels::conv2d_f32(packed_, in, h, w, act, out, scratch.data, scratch.floats);
}

// ---------------------------------------------------------------------------
// ConvNormReLU

ConvNormReLU::ConvNormReLU(const std::string& conv_prefix, const std::string& norm_prefix, Conv2dShape s, Norm norm,
                           bool relu, std::vector<std::string> bn_aliases)
    : conv_(conv_prefix, s, norm, norm == Norm::Batch ? norm_prefix : "", std::move(bn_aliases)),
      norm_(norm),
      relu_(relu) {}

void ConvNormReLU::forward(const float* in, int h, int w, float* out, Scratch scratch) const {
  if (norm_ == Norm::Instance) {
    conv_.forward(in, h, w, Activation::None, out, scratch);
    instance_norm_inplace(out, conv_.shape().out_c, conv_.out_h(h), conv_.out_w(w), relu_);
  } else {
    conv_.forward(in, h, w, relu_ ? Activation::ReLU : Activation::None, out, scratch);
  }
}

void ConvNormReLU::trace(Trace* trace, const float* out, int h, int w, const char* suffix) const {
  if (!trace) return;
  TraceMeta meta;
  meta.kernel = conv_.kernel_desc() + (norm_ == Norm::Instance ? " + instance_norm" : "");
  trace->record(name() + suffix, Tensor(const_cast<float*>(out), Shape{out_c(), out_h(h), out_w(w)}), meta);
}

// ---------------------------------------------------------------------------
// Deconv2d

Deconv2d::Deconv2d(std::string prefix, kernels::Deconv2dShape shape) : prefix_(std::move(prefix)), shape_(shape) {}

void Deconv2d::manifest(Manifest& m) const {
  const kernels::Deconv2dShape& s = shape_;
  m.push_back({prefix_ + ".weight", {s.in_c, s.out_c, s.k, s.k}});
}

void Deconv2d::load(const WeightStore& ws) {
  const kernels::Deconv2dShape& s = shape_;
  const std::vector<float>& w = ws.get(prefix_ + ".weight").data;  // (in_c, out_c, k, k)
  if (w.size() != std::size_t(s.in_c) * s.out_c * s.k * s.k)
    throw Error(ErrorKind::BadWeights, prefix_ + ": weight has the wrong size");
  packed_ = kernels::deconv2d_pack(s, w.data());
}

void Deconv2d::forward(const float* in, int h, int w, float* out, Scratch scratch) const {
  if (packed_.weight_iokk.empty()) throw Error(ErrorKind::Internal, "Deconv2d " + prefix_ + " used before load()");
  kernels::deconv2d_f32(packed_, in, h, w, out, scratch.data, scratch.floats);
}

}  // namespace ss::nn
