// RAFT optical flow (Teed & Deng, ECCV 2020), both of the authors' variants,
// inference only, batch 1, float32, with every layer our own code.
//
//   large: BasicEncoder fnet (256, instance norm) + cnet (256, batch norm ->
//          hidden 128 tanh | context 128 relu), 4-level pyramid radius 4,
//          BasicMotionEncoder, SepConvGRU (1x5 then 5x1), FlowHead 256,
//          mask head (x0.25) and convex 8x upsampling.
//   small: SmallEncoder fnet (128, instance norm) + cnet (160, no norm ->
//          hidden 96 | context 64), radius 3, SmallMotionEncoder, ConvGRU 3x3,
//          FlowHead 128, bilinear (align_corners) 8x upsampling.
//
// Numerics follow the authors' core/raft.py and its InputPadder ("sintel"
// mode: replicate padding to a multiple of 8, split evenly). Everything the
// update loop touches lives in one nn::Arena planned per input resolution.
//
// Small inputs (our own behaviour, documented): below 128 px padded a coarse
// pyramid level is 1 px wide or tall, where the authors' and torchvision's
// samplers divide by W-1 = 0 and return NaN flow. Our lookups sample in pixel
// coordinates, so such a level is well defined (one tap, zeros outside), and
// a level with no pixels at all (padded side < 8 * 2^level) reads as zeros.
// Inputs under 16 px in either dimension are refused (Error BadInput).
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "kernels/isa.h"
#include "models/interfaces.h"
#include "models/raft_encoder.h"
#include "nn/arena.h"
#include "nn/layers.h"
#include "nn/weights.h"

namespace ss::models {

struct RaftConfig {
  bool small = true;
  int hidden = 96, context = 64, fnet_dim = 128;
  int levels = 4, radius = 3;
  static RaftConfig for_variant(const std::string& variant);  // "small" | "large"
  int corr_planes() const { return levels * (2 * radius + 1) * (2 * radius + 1); }
  // Motion-encoder output without the 2 flow channels: small 80, large 126.
  int motion_dim() const { return small ? 80 : 126; }
};

// The authors' InputPadder in "sintel" mode.
struct RaftPadding {
  int left = 0, right = 0, top = 0, bottom = 0;
  static RaftPadding for_size(int h, int w);
};

class Raft : public OpticalFlowModel {
 public:
  // Validates the store against the manifest of its `variant` attribute
  // (throws Error(BadWeights) listing every mismatch), then folds and packs.
  explicit Raft(const nn::WeightStore& ws, const FlowOptions& opt = {});

  static nn::Manifest manifest(const std::string& variant);

  std::string name() const override { return cfg_.small ? "raft-small" : "raft-large"; }
  FlowOptions& options() override { return opt_; }
  const RaftConfig& config() const { return cfg_; }

  // Interface entry point. warm_start (2,H,W), when given, is reduced to the
  // 1/8 grid by padding it like the images and averaging each 8x8 block of
  // the padded flow, divided by 8 (the low-res grid's pixel unit). This is
  // the plain box downsample, not the authors' forward_interpolate of a
  // previous low-res flow: both only seed the iterations.
  nn::Tensor flow(const RgbImage& a, const RgbImage& b, const nn::Tensor& warm_start = {}) override;

  // The engine itself: flow_init_lowres, when non-null, is (2, Hp/8, Wp/8)
  // and sets coords1 = coords0 + flow_init exactly as the authors' forward().
  // Returns the unpadded flow (2,H,W).
  nn::Tensor run(const RgbImage& a, const RgbImage& b, const nn::Tensor* flow_init_lowres, int iters);

  // Tracing (Model::set_trace, nn/trace.h) receives every named
  // intermediate, in execution order: the normalised padded inputs
  // (image1_normalised, image2_normalised), every encoder layer by module
  // name (fnet.* with [0] / [1] for the two images, cnet.*), fmap1, fmap2,
  // net0, inp, corr_level{l} (all-pairs only), and per iteration k:
  // iter{k}_corr, iter{k}_update_block.encoder.* (the motion encoder's
  // layers and its output), iter{k}_update_block.gru.conv{z,r,q}[12] (after
  // their sigmoid / tanh), iter{k}_net, iter{k}_update_block.flow_head.conv1,
  // iter{k}_delta_flow, iter{k}_flow_lowres, iter{k}_update_block.mask.0 and
  // iter{k}_mask (large), iter{k}_flow_up; then flow. The golden tests and
  // weights-tools/compare_trace.py use these names. Views are only valid
  // during the call. Tracing also computes the mask and upsampled flow of
  // every iteration, not only the last (the result is unchanged).

  // Called with k = 0..iters-1 right before update iteration k and with
  // k = iters right after the last one, so a caller can bracket the update
  // loop (the zero-allocation test counts heap calls between the two).
  using IterationFn = std::function<void(int k)>;
  void set_iteration_hook(IterationFn f) { iter_hook_ = std::move(f); }

  // What CorrMode::Auto resolves to for an (h, w) input, and the pyramid size
  // it compares with the budget.
  CorrMode corr_mode_for(int h, int w) const;
  static std::size_t pyramid_bytes(int h8, int w8, int levels);
  // Arena capacity planned for the last resolution.
  std::size_t arena_bytes() const { return arena_.capacity(); }
  // FLOPs (2 per multiply-add, convolutions and the all-pairs product) of one
  // frame pair at (h, w) with `iters` iterations.
  double flops(int h, int w, int iters) const;
  // Whether the last pair took its fmap1 from the pair before (see prev_img2_).
  bool reused_fmap1() const { return last_reused_fmap1_; }

 private:
  Raft() = default;  // layers only, for manifest()
  void init_layers();
  nn::Manifest layer_manifest(bool bn_aliases) const;
  // The update block's convolutions as the weight file stores them (the
  // manifest, loading, the flop count), and as they run: the same with z|r
  // and flow_head.conv1|mask.0 fused (scratch). One list each, so a conv
  // added to the model cannot be missed by one of them. Undefined entries
  // (the other variant's) are skipped by the callers.
  template <class Self>
  static auto file_convs(Self& self);  // Self: Raft (to load) or const Raft
  std::vector<const nn::Conv2d*> run_convs() const;
  struct Bufs;
  // Sizes the arena for (hp, wp, mode) and carves b_ from it (no-op when
  // already laid out for them).
  void plan(int hp, int wp, CorrMode mode);
  // The single list of per-resolution buffers (raft.cpp), for a planning or
  // a carving pass.
  Bufs layout(nn::ArenaPass& al, int hp, int wp, CorrMode mode) const;
  // Callers test trace_ first, so the names are never built without one.
  void emit(const std::string& name, const nn::Tensor& t, std::string kernel = "",
            const char* activation = "none") const {
    if (!trace_) return;
    nn::TraceMeta meta;
    meta.kernel = std::move(kernel);
    meta.activation = activation;
    trace_->record(name, t, meta);
  }
  void update_step(int k, bool last);

  RaftConfig cfg_;
  FlowOptions opt_;
  IterationFn iter_hook_;

  // Layers (names are the authors' module paths).
  Encoder fnet_, cnet_;
  nn::Conv2d convc1_, convc2_, convf1_, convf2_, conv_;                 // motion encoder
  nn::Conv2d convz_[2], convr_[2], convq_[2], convzr_[2];              // GRU; [1] only for SepConvGRU
  nn::Conv2d fh1_, fh2_, mask0_, mask2_, fh1_mask0_;                   // heads (fh1_mask0_ fused, large)

  // Video pairs overlap: the next pair's first image is usually this pair's
  // second, whose features are already in fmap2. The bytes of that image and
  // the kernels that encoded it decide whether fmap1 may be copied from fmap2
  // instead of running the feature encoder again (bit-identical: the conv
  // kernels' sums do not depend on the thread count).
  std::vector<uint8_t> prev_img2_;  // (H, W, 3) of the last pair's second image
  int prev_w_ = 0, prev_h_ = 0;
  bool prev_fmap2_valid_ = false;
  kernels::Isa prev_isa_ = kernels::Isa::Scalar;
  bool prev_reference_ = false;
  bool last_reused_fmap1_ = false;

  // Per-resolution state.
  nn::Arena arena_;
  int hp_ = 0, wp_ = 0;
  CorrMode planned_mode_ = CorrMode::Auto;
  struct Bufs {
    nn::Tensor img1, img2;        // (3, Hp, Wp) normalised
    nn::Tensor fmap1, fmap2;      // (fnet_dim, h, w), h = Hp/8, w = Wp/8
    nn::Tensor corr_lvl[4];       // (h*w, h>>l, w>>l) all-pairs pyramid
    nn::Tensor f2_lvl[4];         // (fnet_dim, h>>l, w>>l) pooled fmap2 (alternate); [0] aliases fmap2
    nn::Tensor hx;                // (hidden + context + motion + 2, h, w) = [net | inp | motion | flow]
    nn::Tensor rhx;               // same shape: [r*net | inp | motion | flow]
    nn::Tensor coords0, coords1;  // (2, h, w) absolute level-0 pixel coords
    nn::Tensor flow_init;         // (2, h, w)
    nn::Tensor corr;              // (levels*(2r+1)^2, h, w) lookup output
    nn::Tensor c1;                // (256, h, w) convc1 output, large only
    nn::Tensor f1;                // (128 | 64, h, w) convf1 output
    nn::Tensor cor_flo;           // (256 | 128, h, w) [convc2|convc1 out | convf2 out]
    nn::Tensor zr;                // (2*hidden, h, w) [z | r]
    nn::Tensor q;                 // (hidden, h, w)
    nn::Tensor head;              // (512 | 128, h, w) [flow_head.conv1 | mask.0] after relu
    nn::Tensor delta;             // (2, h, w)
    nn::Tensor flow_lr;           // (2, h, w) coords1 - coords0
    nn::Tensor mask;              // (576, h, w) large only
    nn::Tensor flow_up;           // (2, Hp, Wp)
    nn::Scratch enc_scratch;      // encoders' activations and conv scratch
    nn::Scratch scratch;          // update-loop conv / lookup scratch
    int pyr_levels = 0;           // levels with a non-empty grid
  } b_;
};

}  // namespace ss::models
