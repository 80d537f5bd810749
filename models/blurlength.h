// The blur-length model: how long a linear blur is along a known direction.
// Twin of weights-tools/blurlength/model.py; read the shapes there. Every
// convolution is 'valid' (no padding), which lets the engine run a chunk of
// N patches as ONE tall image (1, N*A, 64) (A: the variant's rows across)
// through the stock conv kernel. Variant v2 (A = 16):
//
//   x   (1, N*16, 64)        patch n in rows [16n, 16n+16)
//   c1  3x3 /(2,1)  (16, N*8-1, 62)  rows 8n..8n+6 are patch n's; the row
//                                     after them straddles two patches
//   c2  3x3         (32, N*8-3, 60)  rows 8n..8n+4 are patch n's
//   c3  5x3, stride (8,1) here (64, N, 58): one row per patch, reading
//                                     exactly rows 8n..8n+4, so nothing that
//                                     straddles patches is ever read again
//                                     (PyTorch's stride 1 on a 5-row input
//                                     gives the same single row)
//   c4  1x3 /(1,2) (64, N, 28);  c5 1x3 (96, N, 26);  c6 1x3 /(1,2) (96, N, 12)
//   fc1 1x12 (128, N, 1);  fc2 1x1 (41, N, 1): logits of patch n in column n.
//
// Variant v3 (A = 48: three times as much image across the flow):
//
//   x   (1, N*48, 64)
//   c1  3x3 /(2,1)  (16, N*24-1, 62)  rows 24n..24n+22 are patch n's
//   c2  3x3 /(2,1)  (32, N*12-1, 60)  rows 12n..12n+10
//   c3  3x3 /(2,1)  (48, N*6-1, 58)   rows 6n..6n+4
//   c4  5x3, stride (6,1) here (64, N, 56): one row per patch
//   c5  1x3 /(1,2) (64, N, 27);  c6 1x3 (96, N, 25);  c7 1x3 /(1,2) (96, N, 12)
//   fc1 1x12 (128, N, 1);  fc2 1x1 (41, N, 1)
//
// Variant v4 (A = 48): v3 up to c7, then
//   c8  1x3 (128, N, 10)
//   fc1 1x10 (128, N, 1): PyTorch averages c8 over the 10 positions and
//       applies a 1x1 conv; the file holds that conv tied (weights / 10 at
//       every position), which is the same function as a plain 1x10 conv
//   fc2 1x1 (41, N, 1)
//
// BatchNorm is folded into the convolutions at load time, ReLU fused into
// each conv. Weight file: model "blurlength", variant "v2", "v3" or "v4" (the file
// says which); attributes across, along, bins, bin_step, l_max, norm_eps
// must equal the variant's geometry.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "models/interfaces.h"
#include "nn/arena.h"
#include "nn/layers.h"
#include "nn/weights.h"

namespace ss::models {

class BlurLength : public BlurLengthModel {
 public:
  static constexpr int kAlong = 64, kBins = 41;
  static constexpr float kBinStep = 0.5f, kMaxLength = 20.f, kNormEps = 0.01f;
  static constexpr int kChunk = 256;  // patches per pass through the net
  static constexpr int kAcrossV2 = 16, kAcrossV3 = 48;

  // The variant is the weight file's ("v2", "v3", "v4"); anything else is refused.
  explicit BlurLength(const nn::WeightStore& ws);
  static nn::Manifest manifest(const std::string& variant);
  static int across_of(const std::string& variant);  // 0: no such variant

  std::string name() const override { return "blurlength-" + variant_; }
  const std::string& variant() const { return variant_; }
  int across() const override { return across_; }
  int along() const override { return kAlong; }
  float max_length() const override { return kMaxLength; }
  void measure(const float* grey, int H, int W, const kernels::OrientedPatches& p, LengthEstimate* out) override;

  // Logits (kBins, n) of n normalised patches (n, across, 64), n <= kChunk.
  // Tracing (Model::set_trace) records, for the b-th chunk since the trace
  // was set, under "batch{b}_": `input` (n, across, 64), every layer's output
  // by its PyTorch name (c1 ... fc2), each cut back to what PyTorch computes:
  // (n*C, h, w) with patch-major channels, i.e. the (n, C, h, w) tensor
  // flattened; and `distribution` (1, n, kBins), the softmax of the logits
  // the decoder reads.
  nn::Tensor logits(const float* patches, int n);
  // expectation, spread, confidence of one patch's logits (stride between bins).
  static void decode(const float* logits, std::size_t stride, LengthEstimate& e);
  double flops_per_patch() const;

 private:
  // One row of the layer table (blurlength.cpp): the PyTorch layer and how
  // its output rows map to patches in the stacked chunk.
  struct Layer {
    const char* name;
    nn::Conv2d conv;
    int rows_per_patch;   // output rows that belong to one patch (PyTorch's height)
    int patch_stride;     // output rows between two patches
  };
  static std::vector<Layer> make_layers(const std::string& variant);
  // Every buffer of one chunk of n patches.
  struct Bufs {
    nn::Tensor x;                  // (1, n*across, 64): the chunk's input
    std::vector<nn::Tensor> out;   // each layer's output, shapes in the header
    nn::Scratch scratch;           // the largest conv scratch of any layer
  };
  // The single list of buffers for a chunk of n, for a planning or a carving pass.
  Bufs layout(nn::ArenaPass& al, int n) const;
  void carve(int n);  // sizes the arena once (for kChunk), then lays out a chunk of n in it

  std::string variant_;
  int across_ = 0;
  std::vector<Layer> layers_;
  Bufs b_;
  nn::Arena arena_;
  bool planned_ = false;
  const nn::Trace* batches_of_ = nullptr;  // the trace traced_batches_ counts for
  int traced_batches_ = 0;
};

}  // namespace ss::models
