// The blur-length model, top to bottom: layers and manifest, loading (with
// the geometry check), the arena layout of one chunk, the forward pass over
// a chunk of patches, and the decoder. models/blurlength.h draws the shapes.
#include "models/blurlength.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/resample_along.h"
#include "nn/error.h"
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

// The layer table: PyTorch's LAYERS in model.py, with the engine's stride
// for the collapsing c3 (header) and each output's rows per patch.
std::vector<BlurLength::Layer> BlurLength::make_layers() {
  using nn::Norm;
  return {
      {"c1", nn::Conv2d("c1.conv", shape(1, 16, 3, 3, 2, 1), Norm::Batch, "c1.bn"), 7, 8},
      {"c2", nn::Conv2d("c2.conv", shape(16, 32, 3, 3, 1, 1), Norm::Batch, "c2.bn"), 5, 8},
      {"c3", nn::Conv2d("c3.conv", shape(32, 64, 5, 3, 8, 1), Norm::Batch, "c3.bn"), 1, 1},
      {"c4", nn::Conv2d("c4.conv", shape(64, 64, 1, 3, 1, 2), Norm::Batch, "c4.bn"), 1, 1},
      {"c5", nn::Conv2d("c5.conv", shape(64, 96, 1, 3, 1, 1), Norm::Batch, "c5.bn"), 1, 1},
      {"c6", nn::Conv2d("c6.conv", shape(96, 96, 1, 3, 1, 2), Norm::Batch, "c6.bn"), 1, 1},
      {"fc1", nn::Conv2d("fc1.conv", shape(96, 128, 1, 12, 1, 1)), 1, 1},
      {"fc2", nn::Conv2d("fc2.conv", shape(128, kBins, 1, 1, 1, 1)), 1, 1},
  };
}

BlurLength::BlurLength(const nn::WeightStore& ws) : layers_(make_layers()) {
  ws.validate("blurlength", "v2", manifest());
  const std::pair<const char*, double> geometry[] = {{"across", kAcross}, {"along", kAlong},     {"bins", kBins},
                                                     {"bin_step", kBinStep}, {"l_max", kMaxLength}, {"norm_eps", kNormEps}};
  for (const auto& [key, want] : geometry) {
    const double got = required_number(ws, key);
    if (std::abs(got - want) > 1e-6 * std::max(1.0, std::abs(want)))
      throw Error(ErrorKind::BadWeights, ws.path() + ": attribute " + key + " = " + ws.attr(key) +
                                             ", this engine runs the blur-length geometry with " + key + " = " +
                                             std::to_string(want));
  }
  for (Layer& l : layers_) l.conv.load(ws);
}

nn::Manifest BlurLength::manifest() {
  nn::Manifest m;
  for (const Layer& l : make_layers()) l.conv.manifest(m);
  return m;
}

// The single list of buffers for a chunk of n patches; run once planning,
// once carving (nn::ArenaPass), so plan and layout cannot disagree.
void BlurLength::layout(nn::ArenaPass& al, int n) {
  x_ = al.alloc_uninit({1, n * kAcross, kAlong});  // (1, n*16, 64)
  out_.clear();
  std::size_t scratch = 0;
  int h = x_.h(), w = x_.w();
  for (const Layer& l : layers_) {
    scratch = std::max(scratch, l.conv.scratch_floats(h, w));
    h = l.conv.out_h(h);
    w = l.conv.out_w(w);
    out_.push_back(al.alloc_uninit({l.conv.shape().out_c, h, w}));  // shapes in the header
  }
  scratch_ = al.alloc_floats(scratch);
}

void BlurLength::carve(int n) {
  if (n < 1 || n > kChunk) throw Error(ErrorKind::Internal, "BlurLength: chunk of " + std::to_string(n) + " patches");
  if (!planned_) {  // sized once, for the largest chunk
    nn::ArenaPass planning;
    layout(planning, kChunk);
    arena_.reserve(planning.planned_bytes());
    planned_ = true;
  }
  arena_.release(0);
  nn::ArenaPass carving(arena_);
  layout(carving, n);
}

nn::Tensor BlurLength::logits(const float* patches, int n, std::map<std::string, nn::Tensor>* blobs) {
  carve(n);
  if (patches != x_.data()) std::memcpy(x_.data(), patches, sizeof(float) * std::size_t(n) * kAcross * kAlong);
  nn::ScopedStage st("blur length", flops_per_patch() * n);
  const nn::Tensor* in = &x_;
  for (size_t i = 0; i < layers_.size(); ++i) {
    const Layer& l = layers_[i];
    nn::Tensor& out = out_[i];
    l.conv.forward(in->data(), in->h(), in->w(), i + 1 < layers_.size() ? Activation::ReLU : Activation::None,
                   out.data(), scratch_);
    if (blobs) {
      const int C = out.c(), w = out.w();
      nn::Tensor t = nn::Tensor::zeros({n * C, l.rows_per_patch, w});  // (n*C, h, w): PyTorch's (n, C, h, w)
      for (int p = 0; p < n; ++p)
        for (int c = 0; c < C; ++c)
          for (int r = 0; r < l.rows_per_patch; ++r)
            std::memcpy(&t.at(p * C + c, r, 0), &out.at(c, p * l.patch_stride + r, 0), sizeof(float) * w);
      (*blobs)[l.name] = std::move(t);
    }
    in = &out;
  }
  if (out_.back().h() != n || out_.back().w() != 1)
    throw Error(ErrorKind::Internal, "BlurLength: logits " + out_.back().shape().str() + " for " + std::to_string(n) +
                                         " patches");
  return out_.back().reshaped({kBins, n, 1});
}

void BlurLength::decode(const float* lg, std::size_t stride, LengthEstimate& e) {
  double mx = lg[0];
  for (int k = 1; k < kBins; ++k) mx = std::max(mx, double(lg[k * stride]));
  double p[kBins], sum = 0;
  for (int k = 0; k < kBins; ++k) sum += (p[k] = std::exp(double(lg[k * stride]) - mx));
  double mean = 0;
  for (int k = 0; k < kBins; ++k) mean += (p[k] /= sum) * (k * double(kBinStep));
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
    part.across = kAcross;
    part.along = kAlong;
    carve(n);  // the patches are resampled straight into the net's input
    {
      nn::ScopedStage st("resample");
      kernels::resample_along_f32(grey, H, W, part, x_.data());
      kernels::normalise_patches_f32(x_.data(), n, kAcross * kAlong, kNormEps, contrast.data());
    }
    const nn::Tensor lg = logits(x_.data(), n);  // (41, n, 1)
    for (int i = 0; i < n; ++i) {
      decode(lg.data() + i, std::size_t(n), out[s + i]);
      out[s + i].contrast = contrast[i];
    }
  }
}

double BlurLength::flops_per_patch() const {
  // PyTorch's shapes (one patch): the valid rows only.
  double f = 0;
  int h = kAcross, w = kAlong;
  for (const Layer& l : layers_) {
    const int ho = l.conv.shape().stride_h == 8 ? 1 : l.conv.out_h(h), wo = l.conv.out_w(w);
    const auto& s = l.conv.shape();
    f += 2.0 * s.out_c * s.in_c * s.kh * s.kw * ho * wo;
    h = ho;
    w = wo;
  }
  return f;
}

std::unique_ptr<BlurLengthModel> load_blur_length_model(const std::string& weights_h5) {
  const nn::WeightStore ws = nn::WeightStore::load(weights_h5);
  return std::make_unique<BlurLength>(ws);
}

}  // namespace ss::models
