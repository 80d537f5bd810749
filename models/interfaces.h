// The small interface through which the estimator (and the CLI) see the
// networks. Nothing above models/ includes a model's own header except the
// factory functions here.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/image.h"
#include "kernels/resample_along.h"
#include "nn/tensor.h"

namespace ss::models {

enum class CorrMode { AllPairs, Alternate, Auto };

struct FlowOptions {
  int iterations = 12;
  CorrMode corr = CorrMode::Auto;
  // Auto picks Alternate when the all-pairs pyramid would exceed this. 64 MiB:
  // the alternate lookup is as fast as the all-pairs volume for RAFT-large and
  // faster for RAFT-small at 440x1024 (BENCHMARKS.md, Kernels), so the volume
  // only pays off on small frames, where it is cheap to hold.
  std::size_t corr_budget_bytes = std::size_t(64) << 20;
};

// Inputs smaller than this in either dimension are refused (Error BadInput):
// RAFT's 1/8 grid would be 1-2 cells and the pyramid's coarse levels empty,
// which the network never saw in training. Callers check it up front.
constexpr int kFlowMinSide = 16;

class OpticalFlowModel {
 public:
  virtual ~OpticalFlowModel() = default;
  virtual std::string name() const = 0;  // "raft-small" | "raft-large"
  // Dense flow (2,H,W), u then v in pixels, with a(x) ~ b(x + f(x)).
  // warm_start, when non-empty, is a previous result (2,H,W) for the same size,
  // used as RAFT's flow_init (downsampled to 1/8 by the model).
  virtual nn::Tensor flow(const RgbImage& a, const RgbImage& b, const nn::Tensor& warm_start = {}) = 0;
  virtual FlowOptions& options() = 0;
};

struct BlurField {
  nn::Tensor blur;        // (2,H,W): (kx,ky) displacement during the exposure, px, kx >= 0
  nn::Tensor confidence;  // (1,H,W): softmax probability mass of the decoded class(es), in [0,1]
};

enum class BlurDecode { Argmax, Subpixel };

struct BlurOptions {
  BlurDecode decode = BlurDecode::Subpixel;
  int tile = 0;  // 0: whole frame; else tile side in px (with overlap) to bound memory
};

class BlurModel {
 public:
  virtual ~BlurModel() = default;
  virtual std::string name() const = 0;
  virtual BlurField blur(const RgbImage& img) = 0;
  virtual BlurOptions& options() = 0;
};

// The length of a linear blur along a known direction (the flow's), one
// oriented patch at a time (kernels/resample_along.h defines the patch).
struct LengthEstimate {
  float length = 0;      // px: the expectation of the length distribution
  float spread = 0;      // px: its standard deviation
  float confidence = 0;  // probability mass within 1 px of the expectation
  float contrast = 0;    // std of the grey patch before normalisation (0..1)
};

class BlurLengthModel {
 public:
  virtual ~BlurLengthModel() = default;
  virtual std::string name() const = 0;
  virtual int across() const = 0;       // patch height, samples
  virtual int along() const = 0;        // patch width, samples (the direction)
  virtual float max_length() const = 0; // px, the last length bin
  // grey (H,W) in [0,1] (Y of the 8-bit sRGB values / 255); p.n patches.
  virtual void measure(const float* grey, int H, int W, const kernels::OrientedPatches& p,
                       LengthEstimate* out) = 0;
};

// Y = (0.299 R + 0.587 G + 0.114 B) / 255, the grey the length model reads.
nn::Tensor grey_of(const RgbImage& img);  // (1,H,W)

// Factories: read the weight file, validate it against the model's manifest
// (throwing ss::Error(BadWeights) with every mismatch), pack the weights.
std::unique_ptr<OpticalFlowModel> load_flow_model(const std::string& weights_h5, const FlowOptions& opt = {});
std::unique_ptr<BlurModel> load_blur_model(const std::string& weights_h5, const BlurOptions& opt = {});
std::unique_ptr<BlurLengthModel> load_blur_length_model(const std::string& weights_h5);

}  // namespace ss::models
