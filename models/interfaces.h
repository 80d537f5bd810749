// The small interface through which the estimator (and the CLI) see the
// networks. Nothing above models/ includes a model's own header: they load
// models through the factory functions at the end, which dispatch on the
// weight file's `model` and `variant` attributes (models/registry.cpp).
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/image.h"
#include "kernels/resample_along.h"
#include "nn/tensor.h"
#include "nn/trace.h"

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

// Every network is one of the three interfaces below; this is what they share,
// and what the registry builds.
class Model {
 public:
  virtual ~Model() = default;
  virtual std::string name() const = 0;  // e.g. "raft-small", "blurnet-project-slim", "blurlength-v2"
  // The audit trace (nn/trace.h): every named intermediate of the following
  // runs goes to `t`, which must outlive them; null (the default) traces
  // nothing and costs one pointer test per named point. Results do not
  // depend on it.
  void set_trace(nn::Trace* t) { trace_ = t; }
  nn::Trace* trace() const { return trace_; }

 protected:
  nn::Trace* trace_ = nullptr;
};

// Which of the three interfaces a model implements.
enum class ModelKind { OpticalFlow, Blur, BlurLength };

class OpticalFlowModel : public Model {
 public:
  std::string name() const override = 0;  // "raft-small" | "raft-large"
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

class BlurModel : public Model {
 public:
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

class BlurLengthModel : public Model {
 public:
  virtual int across() const = 0;       // patch height, samples
  virtual int along() const = 0;        // patch width, samples (the direction)
  virtual float max_length() const = 0; // px, the last length bin
  // grey (H,W) in [0,1] (Y of the 8-bit sRGB values / 255); p.n patches.
  virtual void measure(const float* grey, int H, int W, const kernels::OrientedPatches& p,
                       LengthEstimate* out) = 0;
};

// Y = (0.299 R + 0.587 G + 0.114 B) / 255, the grey the length model reads.
nn::Tensor grey_of(const RgbImage& img);  // (1,H,W)

// The options a model may take; each model reads its interface's part.
struct ModelOptions {
  FlowOptions flow;
  BlurOptions blur;
};

// Factories: read the weight file, pick the registered model its `model`
// and `variant` attributes name among those of `kind` (Error(BadWeights)
// naming what was expected when there is none), which validates the file
// against its manifest (throwing Error(BadWeights) with every mismatch) and
// packs the weights.
std::unique_ptr<Model> load_model(const std::string& weights_h5, ModelKind kind, const ModelOptions& opt = {});
std::unique_ptr<OpticalFlowModel> load_flow_model(const std::string& weights_h5, const FlowOptions& opt = {});
std::unique_ptr<BlurModel> load_blur_model(const std::string& weights_h5, const BlurOptions& opt = {});
std::unique_ptr<BlurLengthModel> load_blur_length_model(const std::string& weights_h5);

// The weight file name the weight search path looks for when none is given
// (estimator/input/weights_locator.h): that of the first registered model
// of `kind` whose variant is `variant` (any when empty). Error(Usage) when
// there is none.
std::string default_weights_file(ModelKind kind, const std::string& variant = "");

}  // namespace ss::models
