// The per-pixel linear blur classifier FCN of Gong et al. (CVPR 2017), Caffe
// deploy semantics (see weights-tools/blurnet/model.py for the same net in
// PyTorch):
//   conv1 7x7 pad 30 -> pool -> conv2 5x5 -> pool -> conv3 3x3 -> pool (pool3)
//   -> conv4 3x3 -> pool -> conv5 3x3 -> score_fr 1x1 -> upscore2 (deconv 4/2)
//   + crop(score_pool3(0.01 * pool3), 2) -> upscore_pool3 (deconv 4/2)
//   + crop(score_pool2(0.0001 * pool2), 4) -> upscore_pool2 (deconv 8/4)
//   -> crop to the input at offset 9.
// All convs but the score layers are followed by ReLU; pooling is 2x2/2 in
// Caffe's ceil mode. Channel widths and the class tables come from the weight
// file (attrs "widths" = "c1,c2,c3,c4,c5", datasets classes.u / classes.v).
#pragma once
#include <map>
#include <string>
#include <vector>

#include "models/interfaces.h"
#include "nn/arena.h"
#include "nn/layers.h"
#include "nn/weights.h"

namespace ss::models {

struct BlurNetConfig {
  int widths[5] = {96, 256, 512, 512, 1024};
  std::vector<float> u_classes, v_classes;  // px
  int classes() const { return int(u_classes.size() + v_classes.size()); }
};

// Spatial sizes of every blob for an input side (one axis).
struct BlurNetSizes {
  int conv1, pool1, conv2, pool2, conv3, pool3, conv4, pool4, conv5, up2, up3, up4;
  bool valid = false;  // every blob non-empty and every crop inside its bottom
};
BlurNetSizes blurnet_sizes(int side);

class BlurNet : public BlurModel {
 public:
  // Smallest input side the net accepts (conv5 non-empty, crops valid).
  static constexpr int kMinSide = 11;
  // Output pixels more than this from a tile edge see none of the tile's
  // zero padding (the receptive field reaches 63 px up/left, 39 down/right);
  // a multiple of the net's total stride 16, which keeps tiles on the same
  // pooling lattice as the whole frame.
  static constexpr int kTileMargin = 64;
  static constexpr int kStride = 16;

  // Reads the configuration (widths, label tables) from the file, validates
  // the store against the manifest of that configuration (throws
  // Error(BadWeights) listing every mismatch), then packs.
  BlurNet(const nn::WeightStore& ws, const BlurOptions& opt);

  // Names and shapes every blurnet weight file of this configuration holds.
  static nn::Manifest manifest(const BlurNetConfig& cfg);

  std::string name() const override { return name_; }
  BlurField blur(const RgbImage& img) override;
  BlurOptions& options() override { return opt_; }

  const BlurNetConfig& config() const { return cfg_; }
  // Raw scores (classes, H, W) of the whole image, no tiling. When `blobs` is
  // given it receives a copy of every intermediate blob by its Caffe name
  // (conv1 ... pool4, conv5, score_fr, upscore2, score_pool3, score_pool3c,
  // fuse_pool3, upscore_pool3, score_pool2, score_pool2c, fuse_pool2, upscore_pool2).
  nn::Tensor logits(const RgbImage& img, std::map<std::string, nn::Tensor>* blobs = nullptr);

  // Decodes scores (classes, H, W) at offset (oy, ox) of a larger score map
  // into rows [y0, y1) x cols [x0, x1) of a (2|1, Ho, Wo) field.
  static void decode(const float* scores, int sh, int sw, int oy, int ox, const std::vector<float>& u_cls,
                     const std::vector<float>& v_cls, BlurDecode mode, int rows, int cols, nn::Tensor& blur,
                     nn::Tensor& conf, int y0, int x0);

  // Arena bytes one forward pass at (H, W) takes; what blur() reserves per tile size.
  std::size_t plan_bytes(int H, int W) const;
  // High-water mark of the arena after the last forward pass.
  std::size_t arena_high_water() const { return arena_.high_water(); }
  double flops(int H, int W) const;

 private:
  BlurNet() = default;  // layers only, for manifest()
  void init_layers();
  nn::Manifest layer_manifest() const;

  // Every buffer of one forward pass over an (h, w) window. Phases share
  // bytes (mark/release in layout()): a conv output lives until its pooling
  // (conv5 until score_fr), a skip score until it is added, a scratch block
  // for its own layer only; x, the pools and the upscores live to the end.
  struct Bufs {
    nn::Tensor x;                     // (3, h, w) BGR - mean
    nn::Tensor conv[5];               // conv_i + ReLU (c_i, conv_i h, w)
    nn::Tensor pool[4];               // pool_i (c_i, ceil(conv_i h / 2), ceil(conv_i w / 2))
    nn::Tensor score_fr;              // (classes, conv5 h, w)
    nn::Tensor up2, up3, up4;         // upscore2, upscore_pool3, upscore_pool2 (classes, up h, w)
    nn::Tensor score_pool3;           // (classes, pool3 h, w), cropped into up2
    nn::Tensor score_pool2;           // (classes, pool2 h, w), cropped into up3
    nn::Scratch conv_scratch[5];      // conv_i's (conv5's also serves score_fr)
    nn::Scratch up_scratch[3];        // upscore2's, upscore_pool3's, upscore_pool2's
    nn::Scratch skip_scratch[2];      // score_pool3's, score_pool2's
  };
  // The single list of buffers for an (h, w) window, for a planning or a
  // carving pass.
  Bufs layout(nn::ArenaPass& al, int h, int w) const;
  // Runs the net on the window at (y0, x0) of img that b_ was laid out for
  // and returns the uncropped upscore_pool2 (classes, Hu, Wu): input pixel
  // (y, x) of the window is answered at (y + 9, x + 9).
  nn::Tensor forward(const RgbImage& img, int y0, int x0, std::map<std::string, nn::Tensor>* blobs) const;

  BlurOptions opt_;
  BlurNetConfig cfg_;
  std::string name_;

  // Layers (names as in the weight file: Caffe's layer names).
  nn::Conv2d conv_[5];                                     // conv1..conv5, ReLU
  nn::Conv2d score_fr_, score_pool3_, score_pool2_;        // 1x1 class scores
  nn::Deconv2d upscore2_, upscore_pool3_, upscore_pool2_;  // x2, x2, x4 upsampling

  nn::Arena arena_;
  Bufs b_;
};

}  // namespace ss::models
