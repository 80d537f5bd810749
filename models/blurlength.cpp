// The blur-length model, top to bottom: layers and manifest, loading (with
// the geometry check), the arena layout of one chunk, the forward pass over
// a chunk of patches, and the decoder. models/blurlength.h draws the shapes.
#include "models/blurlength.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/error.h"
#include "kernels/resample_along.h"
#include "nn/profiler.h"

namespace ss::models {

using kernels::Activation;
using kernels::Conv2dShape;

namespace {

// No padding: every convolution is 'valid'.
Conv2dShape shape(int in_c, int out_c, int kh, int kw, int sh, int sw) {
  return Conv2dShape::of(in_c, out_c, kh, kw, sh, sw);
}

// A number-valued attribute that must exist and parse: a weight file for
// another geometry must fail loudly, not run with a default.
double required_number(const nn::WeightStore& ws, const std::string& key) {
  if (!ws.has_attr(key)) throw Error(ErrorKind::BadWeights, ws.path() + ": attribute '" + key + "' is missing");
  const std::string v = ws.attr(key);
  try {
    std::size_t used = 0;
    const double d = std::stod(v, &used);
    if (used != v.size()) throw std::invalid_argument(v);
    return d;
  } catch (const std::exception&) {
    throw Error(ErrorKind::BadWeights, ws.path() + ": attribute '" + key + "' is not a number: '" + v + "'");
  }
}

}  // namespace

nn::Tensor grey_of(const RgbImage& img) {
  nn::Tensor g = nn::Tensor::zeros({1, img.height, img.width});  // (1,H,W)
  const std::size_t n = std::size_t(img.width) * img.height;
  const uint8_t* p = img.rgb.data();
  float* o = g.data();
  for (std::size_t i = 0; i < n; ++i)
    o[i] = (0.299f * float(p[3 * i]) + 0.587f * float(p[3 * i + 1]) + 0.114f * float(p[3 * i + 2])) / 255.f;
  return g;
}

// The layer tables: PyTorch's LAYERS_V2 / V3 / V4 in model.py, with the
// engine's stride for the collapsing conv (header) and each output's rows
// per patch and rows between patches in the stacked chunk.
std::vector<BlurLength::Layer> BlurLength::make_layers(const std::string& variant) {
  using nn::Norm;
  auto bn = [](const char* name, Conv2dShape s, int rows, int stride) {
    const std::string n(name);
    return Layer{name, nn::Conv2d(n + ".conv", s, Norm::Batch, n + ".bn"), rows, stride};
  };
  auto plain = [](const char* name, Conv2dShape s) { return Layer{name, nn::Conv2d(std::string(name) + ".conv", s), 1, 1}; };
  if (variant == "v2")
    return {
        bn("c1", shape(1, 16, 3, 3, 2, 1), 7, 8),
        bn("c2", shape(16, 32, 3, 3, 1, 1), 5, 8),
        bn("c3", shape(32, 64, 5, 3, 8, 1), 1, 1),
        bn("c4", shape(64, 64, 1, 3, 1, 2), 1, 1),
        bn("c5", shape(64, 96, 1, 3, 1, 1), 1, 1),
        bn("c6", shape(96, 96, 1, 3, 1, 2), 1, 1),
        plain("fc1", shape(96, 128, 1, 12, 1, 1)),
        plain("fc2", shape(128, kBins, 1, 1, 1, 1)),
    };
  if (variant == "v3" || variant == "v4") {
    std::vector<Layer> t;  // v4 is v3 up to c7 (model.py's LAYERS_V4 = LAYERS_V3[:7] + ...)
    t.push_back(bn("c1", shape(1, 16, 3, 3, 2, 1), 23, 24));
    t.push_back(bn("c2", shape(16, 32, 3, 3, 2, 1), 11, 12));
    t.push_back(bn("c3", shape(32, 48, 3, 3, 2, 1), 5, 6));
    t.push_back(bn("c4", shape(48, 64, 5, 3, 6, 1), 1, 1));
    t.push_back(bn("c5", shape(64, 64, 1, 3, 1, 2), 1, 1));
    t.push_back(bn("c6", shape(64, 96, 1, 3, 1, 1), 1, 1));
    t.push_back(bn("c7", shape(96, 96, 1, 3, 1, 2), 1, 1));
    if (variant == "v3") {
      t.push_back(plain("fc1", shape(96, 128, 1, 12, 1, 1)));
    } else {
      t.push_back(bn("c8", shape(96, 128, 1, 3, 1, 1), 1, 1));
      // PyTorch's mean over the 10 positions + 1x1 conv, exported tied (header)
      t.push_back(plain("fc1", shape(128, 128, 1, 10, 1, 1)));
    }
    t.push_back(plain("fc2", shape(128, kBins, 1, 1, 1, 1)));
    return t;
  }
  throw Error(ErrorKind::BadWeights, "blurlength variant '" + variant + "' is not one this engine runs (v2, v3, v4)");
}

int BlurLength::across_of(const std::string& variant) {
  return variant == "v2" ? kAcrossV2 : (variant == "v3" || variant == "v4") ? kAcrossV3 : 0;
}

BlurLength::BlurLength(const nn::WeightStore& ws)
    : variant_(ws.attr("variant")), across_(across_of(variant_)), layers_(make_layers(variant_)) {
  ws.validate("blurlength", variant_, manifest(variant_));
  const std::pair<const char*, double> geometry[] = {{"across", across_}, {"along", kAlong},     {"bins", kBins},
                                                     {"bin_step", kBinStep}, {"l_max", kMaxLength}, {"norm_eps", kNormEps}};
  for (const auto& [key, want] : geometry) {
    const double got = required_number(ws, key);
    if (std::abs(got - want) > 1e-6 * std::max(1.0, std::abs(want)))
      throw Error(ErrorKind::BadWeights, ws.path() + ": attribute " + key + " = " + ws.attr(key) +
                                             ", this engine runs the blur-length geometry " + variant_ + " with " +
                                             key + " = " + std::to_string(want));
  }
  for (Layer& l : layers_) l.conv.load(ws);
}

nn::Manifest BlurLength::manifest(const std::string& variant) {
  nn::Manifest m;
  for (const Layer& l : make_layers(variant)) l.conv.manifest(m);
  return m;
}

// The single list of buffers for a chunk of n patches; run once planning,
// once carving (nn::ArenaPass), so plan and layout cannot disagree.
BlurLength::Bufs BlurLength::layout(nn::ArenaPass& al, int n) const {
  Bufs b;
  b.x = al.alloc_uninit({1, n * across_, kAlong});  // (1, n*across, 64)
  std::size_t scratch = 0;
  int h = b.x.h(), w = b.x.w();
  for (const Layer& l : layers_) {
    scratch = std::max(scratch, l.conv.scratch_floats(h, w));
    h = l.conv.out_h(h);
    w = l.conv.out_w(w);
    b.out.push_back(al.alloc_uninit({l.conv.shape().out_c, h, w}));  // shapes in the header
  }
  b.scratch = al.scratch(scratch);
  return b;
}

void BlurLength::carve(int n) {
  if (n < 1 || n > kChunk) throw Error(ErrorKind::Internal, "BlurLength: chunk of " + std::to_string(n) + " patches");
  if (!planned_) {  // sized once, for the largest chunk
    arena_.reserve(nn::planned_bytes([&](nn::ArenaPass& p) { layout(p, kChunk); }));
    planned_ = true;
  }
  arena_.release(0);
  nn::ArenaPass carving(arena_);
  b_ = layout(carving, n);
}

static void length_distribution(const float* lg, std::size_t stride, double* p);

nn::Tensor BlurLength::logits(const float* patches, int n) {
  carve(n);
  if (patches != b_.x.data()) std::memcpy(b_.x.data(), patches, sizeof(float) * std::size_t(n) * across_ * kAlong);
  nn::ScopedStage st("blur length", flops_per_patch() * n);
  std::string prefix;
  if (trace_) {
    if (batches_of_ != trace_) traced_batches_ = 0;
    batches_of_ = trace_;
    prefix = "batch" + std::to_string(traced_batches_++) + "_";
    trace_->record(prefix + "input", b_.x.reshaped({n, across_, kAlong}), {"resample_along + normalise_patches"});
  }
  const nn::Tensor* in = &b_.x;
  for (size_t i = 0; i < layers_.size(); ++i) {
    const Layer& l = layers_[i];
    nn::Tensor& out = b_.out[i];
    l.conv.forward(in->data(), in->h(), in->w(), i + 1 < layers_.size() ? Activation::ReLU : Activation::None,
                   out.data(), b_.scratch);
    if (trace_) {
      // The stacked chunk's rows of patch p, as PyTorch's (n, C, h, w); model.py's Unit holds its ReLU ("none").
      const int C = out.c(), w = out.w();
      nn::Tensor t = nn::Tensor::zeros({n * C, l.rows_per_patch, w});  // (n*C, h, w)
      for (int p = 0; p < n; ++p)
        for (int c = 0; c < C; ++c)
          for (int r = 0; r < l.rows_per_patch; ++r)
            std::memcpy(&t.at(p * C + c, r, 0), &out.at(c, p * l.patch_stride + r, 0), sizeof(float) * w);
      trace_->record(prefix + l.name, t, {l.conv.kernel_desc()});
    }
    in = &out;
  }
  const nn::Tensor& last = b_.out.back();  // (41, n, 1)
  if (last.h() != n || last.w() != 1)
    throw Error(ErrorKind::Internal, "BlurLength: logits " + last.shape().str() + " for " + std::to_string(n) +
                                         " patches");
  if (trace_) {
    nn::Tensor dist = nn::Tensor::zeros({1, n, kBins});  // (1, n, bins): softmax per patch, as decode() takes it
    for (int p = 0; p < n; ++p) {
      double d[kBins];
      length_distribution(last.data() + p, std::size_t(n), d);
      for (int k = 0; k < kBins; ++k) dist.at(0, p, k) = float(d[k]);
    }
    trace_->record(prefix + "distribution", dist, {"softmax"});
  }
  return last.reshaped({kBins, n, 1});
}

// The length distribution: softmax over the bins of one patch's logits.
static void length_distribution(const float* lg, std::size_t stride, double* p /* (kBins) */) {
  constexpr int kBins = BlurLength::kBins;
  double mx = lg[0];
  for (int k = 1; k < kBins; ++k) mx = std::max(mx, double(lg[k * stride]));
  double sum = 0;
  for (int k = 0; k < kBins; ++k) sum += (p[k] = std::exp(double(lg[k * stride]) - mx));
  for (int k = 0; k < kBins; ++k) p[k] /= sum;
}

void BlurLength::decode(const float* lg, std::size_t stride, LengthEstimate& e) {
  double p[kBins];
  length_distribution(lg, stride, p);
  double mean = 0;
  for (int k = 0; k < kBins; ++k) mean += p[k] * (k * double(kBinStep));
  double var = 0, near = 0;
  for (int k = 0; k < kBins; ++k) {
    const double d = k * double(kBinStep) - mean;
    var += p[k] * d * d;
    if (std::abs(d) <= 1.0) near += p[k];
  }
  e.length = float(mean);
  e.spread = float(std::sqrt(std::max(0.0, var)));
  e.confidence = float(near);
}

void BlurLength::measure(const float* grey, int H, int W, const kernels::OrientedPatches& p, LengthEstimate* out) {
  std::vector<float> contrast(kChunk);
  for (int s = 0; s < p.n; s += kChunk) {
    const int n = std::min(kChunk, p.n - s);
    kernels::OrientedPatches part = p;
    part.n = n;
    part.cx += s;
    part.cy += s;
    part.cos_t += s;
    part.sin_t += s;
    part.across = across_;
    part.along = kAlong;
    carve(n);  // the patches are resampled straight into the net's input
    {
      nn::ScopedStage st("resample");
      kernels::resample_along_f32(grey, H, W, part, b_.x.data());
      kernels::normalise_patches_f32(b_.x.data(), n, across_ * kAlong, kNormEps, contrast.data());
    }
    const nn::Tensor lg = logits(b_.x.data(), n);  // (41, n, 1)
    for (int i = 0; i < n; ++i) {
      decode(lg.data() + i, std::size_t(n), out[s + i]);
      out[s + i].contrast = contrast[i];
    }
  }
}

double BlurLength::flops_per_patch() const {
  // PyTorch's shapes (one patch): the valid rows only.
  double f = 0;
  int w = kAlong;
  for (const Layer& l : layers_) {
    const int ho = l.rows_per_patch, wo = l.conv.out_w(w);
    const auto& s = l.conv.shape();
    f += 2.0 * s.out_c * s.in_c * s.kh * s.kw * ho * wo;
    w = wo;
  }
  return f;
}

}  // namespace ss::models
