// RAFT inference, read top to bottom: configuration and manifest, loading,
// arena planning, then one frame pair: pad + normalise, encoders, correlation
// pyramid, the recurrent update iterations, upsampling, unpadding.
// Semantics follow the authors' core/raft.py, update.py, extractor.py,
// corr.py and utils/utils.py (InputPadder, upflow8).
#include "models/raft.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>

#include "core/error.h"
#include "kernels/correlation.h"
#include "kernels/kernel_path.h"
#include "kernels/sampling.h"
#include "nn/profiler.h"

namespace ss::models {

using kernels::Activation;
using kernels::Conv2dShape;
using nn::Norm;
using nn::Shape;
using nn::Tensor;

static constexpr int kMinSide = kFlowMinSide;  // models/interfaces.h says why

// ---------------------------------------------------------------------------
// Configuration

RaftConfig RaftConfig::for_variant(const std::string& variant) {
  RaftConfig c;
  if (variant == "small") {
    c.small = true;
    c.hidden = 96;
    c.context = 64;
    c.fnet_dim = 128;
    c.levels = 4;
    c.radius = 3;
  } else if (variant == "large") {
    c.small = false;
    c.hidden = 128;
    c.context = 128;
    c.fnet_dim = 256;
    c.levels = 4;
    c.radius = 4;
  } else {
    throw Error(ErrorKind::BadWeights, "unknown RAFT variant '" + variant + "' (expected 'small' or 'large')");
  }
  return c;
}

RaftPadding RaftPadding::for_size(int h, int w) {
  const int pad_ht = (((h / 8) + 1) * 8 - h) % 8;
  const int pad_wd = (((w / 8) + 1) * 8 - w) % 8;
  RaftPadding p;
  p.left = pad_wd / 2;
  p.right = pad_wd - pad_wd / 2;
  p.top = pad_ht / 2;
  p.bottom = pad_ht - pad_ht / 2;
  return p;
}

static Conv2dShape cs(int in_c, int out_c, int kh, int kw, int pad_h, int pad_w) {
  return Conv2dShape::of(in_c, out_c, kh, kw, 1, 1, pad_h, pad_w);
}

// Builds every layer from cfg_ (no weights yet); shared by manifest() and the
// constructor so the two can never disagree.
void Raft::init_layers() {
  const RaftConfig& c = cfg_;
  const int hd = c.hidden, cd = c.context;
  const int gru_in = hd + cd + c.motion_dim() + 2;  // channels of [net | inp | motion | flow]
  const std::string ub = "update_block.";
  if (c.small) {
    fnet_ = Encoder("fnet", Encoder::Kind::Small, c.fnet_dim, Norm::Instance);
    cnet_ = Encoder("cnet", Encoder::Kind::Small, hd + cd, Norm::None);
    convc1_ = nn::Conv2d(ub + "encoder.convc1", cs(c.corr_planes(), 96, 1, 1, 0, 0));
    convf1_ = nn::Conv2d(ub + "encoder.convf1", cs(2, 64, 7, 7, 3, 3));
    convf2_ = nn::Conv2d(ub + "encoder.convf2", cs(64, 32, 3, 3, 1, 1));
    conv_ = nn::Conv2d(ub + "encoder.conv", cs(128, 80, 3, 3, 1, 1));
    convz_[0] = nn::Conv2d(ub + "gru.convz", cs(gru_in, hd, 3, 3, 1, 1));
    convr_[0] = nn::Conv2d(ub + "gru.convr", cs(gru_in, hd, 3, 3, 1, 1));
    convq_[0] = nn::Conv2d(ub + "gru.convq", cs(gru_in, hd, 3, 3, 1, 1));
    fh1_ = nn::Conv2d(ub + "flow_head.conv1", cs(hd, 128, 3, 3, 1, 1));
    fh2_ = nn::Conv2d(ub + "flow_head.conv2", cs(128, 2, 3, 3, 1, 1));
  } else {
    fnet_ = Encoder("fnet", Encoder::Kind::Basic, c.fnet_dim, Norm::Instance);
    cnet_ = Encoder("cnet", Encoder::Kind::Basic, hd + cd, Norm::Batch);
    convc1_ = nn::Conv2d(ub + "encoder.convc1", cs(c.corr_planes(), 256, 1, 1, 0, 0));
    convc2_ = nn::Conv2d(ub + "encoder.convc2", cs(256, 192, 3, 3, 1, 1));
    convf1_ = nn::Conv2d(ub + "encoder.convf1", cs(2, 128, 7, 7, 3, 3));
    convf2_ = nn::Conv2d(ub + "encoder.convf2", cs(128, 64, 3, 3, 1, 1));
    conv_ = nn::Conv2d(ub + "encoder.conv", cs(64 + 192, 128 - 2, 3, 3, 1, 1));
    // SepConvGRU: stage 1 is 1x5 (horizontal), stage 2 is 5x1 (vertical).
    for (int s = 0; s < 2; ++s) {
      const Conv2dShape k = s == 0 ? cs(gru_in, hd, 1, 5, 0, 2) : cs(gru_in, hd, 5, 1, 2, 0);
      const std::string n = std::to_string(s + 1);
      convz_[s] = nn::Conv2d(ub + "gru.convz" + n, k);
      convr_[s] = nn::Conv2d(ub + "gru.convr" + n, k);
      convq_[s] = nn::Conv2d(ub + "gru.convq" + n, k);
    }
    fh1_ = nn::Conv2d(ub + "flow_head.conv1", cs(hd, 256, 3, 3, 1, 1));
    fh2_ = nn::Conv2d(ub + "flow_head.conv2", cs(256, 2, 3, 3, 1, 1));
    mask0_ = nn::Conv2d(ub + "mask.0", cs(hd, 256, 3, 3, 1, 1));
    mask2_ = nn::Conv2d(ub + "mask.2", cs(256, 64 * 9, 1, 1, 0, 0));
  }
}

template <class Self>
auto Raft::file_convs(Self& r) {
  using C = std::conditional_t<std::is_const_v<Self>, const nn::Conv2d, nn::Conv2d>;
  return std::vector<C*>{&r.convc1_,   &r.convc2_,   &r.convf1_, &r.convf2_, &r.conv_, &r.convz_[0], &r.convr_[0],
                         &r.convq_[0], &r.convz_[1], &r.convr_[1], &r.convq_[1], &r.fh1_, &r.fh2_, &r.mask0_, &r.mask2_};
}

std::vector<const nn::Conv2d*> Raft::run_convs() const {
  std::vector<const nn::Conv2d*> v = file_convs(*this);
  for (const nn::Conv2d* f : {&convzr_[0], &convzr_[1], &fh1_mask0_}) v.push_back(f);
  return v;
}

nn::Manifest Raft::layer_manifest(bool bn_aliases) const {
  nn::Manifest m;
  fnet_.manifest(m, bn_aliases);
  cnet_.manifest(m, bn_aliases);
  for (const nn::Conv2d* c : file_convs(*this))
    if (c->defined()) c->manifest(m);
  return m;
}

nn::Manifest Raft::manifest(const std::string& variant) {
  Raft r;
  r.cfg_ = RaftConfig::for_variant(variant);
  r.init_layers();
  return r.layer_manifest(true);
}

// ---------------------------------------------------------------------------
// Loading

Raft::Raft(const nn::WeightStore& ws, const FlowOptions& opt) : opt_(opt) {
  const std::string model = ws.attr("model");
  if (model != "raft")
    throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " is for model '" + model + "', expected 'raft'");
  const std::string variant = ws.attr("variant");
  if (variant != "small" && variant != "large")
    throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " has RAFT variant '" + variant +
                                           "', expected 'small' or 'large'");
  cfg_ = RaftConfig::for_variant(variant);
  // The hyper-parameters are implied by the variant; a file that states
  // others was made for a different network.
  const std::pair<const char*, int> hp[] = {{"corr_levels", cfg_.levels},
                                            {"corr_radius", cfg_.radius},
                                            {"hidden_dim", cfg_.hidden},
                                            {"context_dim", cfg_.context},
                                            {"fnet_dim", cfg_.fnet_dim}};
  for (const auto& [key, want] : hp)
    if (ws.has_attr(key) && ws.attr_int(key, want) != want)
      throw Error(ErrorKind::BadWeights, "weight file attribute " + std::string(key) + "=" + ws.attr(key) +
                                             " does not match RAFT-" + variant + " (" + std::to_string(want) + ")");
  init_layers();
  // torch's state_dict lists a BatchNorm that two attributes share (the
  // authors' norm3 is also downsample.1) under both names; converted files may
  // keep or drop the duplicate, and when kept the copies must agree.
  const bool aliases = ws.has("cnet.layer2.0.norm3.weight");
  ws.validate("raft", variant, layer_manifest(aliases));
  fnet_.load(ws);
  cnet_.load(ws);
  for (nn::Conv2d* c : file_convs(*this))
    if (c->defined() && c != &mask2_) c->load(ws);  // mask2: scaled below
  // GRU: z and r read the same [h | x], so one conv computes both.
  const int stages = cfg_.small ? 1 : 2;
  for (int s = 0; s < stages; ++s) convzr_[s] = nn::Conv2d::fused({&convz_[s], &convr_[s]}, ws);
  if (!cfg_.small) {
    mask2_.load(ws, 0.25f);  // the authors' `.25 * self.mask(net)`, exact (power of two)
    // flow_head.conv1 and mask.0 are both 3x3 hidden->256 + ReLU on net.
    fh1_mask0_ = nn::Conv2d::fused({&fh1_, &mask0_}, ws);
  }
}

// ---------------------------------------------------------------------------
// Planning: every buffer for one resolution, allocated once in the arena.

std::size_t Raft::pyramid_bytes(int h8, int w8, int levels) {
  std::size_t total = 0;
  for (int l = 0; l < levels; ++l) total += std::size_t(h8) * w8 * std::size_t(h8 >> l) * std::size_t(w8 >> l);
  return total * sizeof(float);
}

CorrMode Raft::corr_mode_for(int h, int w) const {
  if (opt_.corr != CorrMode::Auto) return opt_.corr;
  const RaftPadding p = RaftPadding::for_size(h, w);
  const int h8 = (h + p.top + p.bottom) / 8, w8 = (w + p.left + p.right) / 8;
  return pyramid_bytes(h8, w8, cfg_.levels) > opt_.corr_budget_bytes ? CorrMode::Alternate : CorrMode::AllPairs;
}

// The single list of per-resolution buffers: run once planning to size the
// arena, then carving it. Buffers that are
// never live at the same time share bytes (mark/release), which is what keeps
// RAFT-large at 1080p under 1 GB:
//   persistent     the feature maps, the pyramid, the GRU state and what the
//                  update loop carries from one iteration to the next;
//   encoder phase  the padded images and the encoders' activations, dead once
//                  fmap1/fmap2/[net | inp] exist;
//   update phase   reuses the encoder phase's bytes: the lookup and motion
//                  encoder outputs and the GRU temporaries, which are dead
//                  once the GRU has updated net, then share their bytes with
//                  the heads' outputs computed after it.
// Nothing in the update phase may be read before it is written in the same
// iteration: the encoders overwrite those bytes on every frame pair.
Raft::Bufs Raft::layout(nn::ArenaPass& al, int hp, int wp, CorrMode mode) const {
  const RaftConfig& c = cfg_;
  const int h = hp / 8, w = wp / 8, hd = c.hidden;
  const int gru_c = hd + c.context + c.motion_dim() + 2;
  Bufs b;
  // --- Persistent
  b.fmap1 = al.alloc(Shape{c.fnet_dim, h, w});
  b.fmap2 = al.alloc(Shape{c.fnet_dim, h, w});
  b.pyr_levels = 0;
  for (int l = 0; l < c.levels; ++l) {
    b.corr_lvl[l] = Tensor();
    b.f2_lvl[l] = Tensor();
    if ((h >> l) == 0 || (w >> l) == 0) continue;
    b.pyr_levels = l + 1;
    if (mode == CorrMode::AllPairs) b.corr_lvl[l] = al.alloc(Shape{h * w, h >> l, w >> l});
    if (mode == CorrMode::Alternate && l > 0) b.f2_lvl[l] = al.alloc(Shape{c.fnet_dim, h >> l, w >> l});
  }
  b.hx = al.alloc(Shape{gru_c, h, w});
  b.coords0 = al.alloc(Shape{2, h, w});
  b.coords1 = al.alloc(Shape{2, h, w});
  b.flow_init = al.alloc(Shape{2, h, w});
  b.delta = al.alloc(Shape{2, h, w});
  b.flow_lr = al.alloc(Shape{2, h, w});
  b.flow_up = al.alloc(Shape{2, hp, wp});
  const std::size_t phases = al.mark();

  // --- Encoder phase
  b.img1 = al.alloc(Shape{3, hp, wp});
  b.img2 = al.alloc(Shape{3, hp, wp});
  const std::size_t enc_s = std::max(fnet_.scratch_floats(hp, wp), cnet_.scratch_floats(hp, wp));
  b.enc_scratch = al.scratch(std::max<std::size_t>(enc_s, 1));
  al.release(phases);

  // --- Update phase: conv and lookup scratch, the largest need of any one
  // update-loop stage (they run one at a time).
  std::size_t s = 0;
  for (const nn::Conv2d* cv : run_convs())
    if (cv->defined()) s = std::max(s, cv->scratch_floats(h, w));
  if (mode == CorrMode::Alternate) s = std::max(s, kernels::corr_lookup_alt_scratch_floats(c.fnet_dim, h, w, c.radius));
  b.scratch = al.scratch(std::max<std::size_t>(s, 1));
  const std::size_t before_gru_end = al.mark();
  // Written and read between the lookup and the GRU's blend.
  b.corr = al.alloc(Shape{c.corr_planes(), h, w});
  b.c1 = c.small ? Tensor() : al.alloc(Shape{256, h, w});  // small writes convc1 straight into cor_flo
  b.f1 = al.alloc(Shape{c.small ? 64 : 128, h, w});
  b.cor_flo = al.alloc(Shape{c.small ? 128 : 256, h, w});
  b.rhx = al.alloc(Shape{gru_c, h, w});
  b.zr = al.alloc(Shape{2 * hd, h, w});
  b.q = al.alloc(Shape{hd, h, w});
  al.release(before_gru_end);
  // Written and read after the blend.
  b.head = al.alloc(Shape{c.small ? 128 : 512, h, w});
  b.mask = c.small ? Tensor() : al.alloc(Shape{64 * 9, h, w});
  return b;
}

void Raft::plan(int hp, int wp, CorrMode mode) {
  if (hp == hp_ && wp == wp_ && mode == planned_mode_) return;
  const std::size_t bytes = nn::planned_bytes([&](nn::ArenaPass& p) { layout(p, hp, wp, mode); });
  prev_fmap2_valid_ = false;  // a new layout: fmap2 is gone
  arena_.reset();
  arena_.reserve(bytes);
  nn::ArenaPass carving(arena_);
  b_ = layout(carving, hp, wp, mode);
  hp_ = hp;
  wp_ = wp;
  planned_mode_ = mode;
  // coords0 is the pixel grid of the 1/8 map: x plane then y plane.
  Tensor& c0 = b_.coords0;  // (2, h, w)
  for (int y = 0; y < c0.h(); ++y)
    for (int x = 0; x < c0.w(); ++x) {
      c0.at(0, y, x) = float(x);
      c0.at(1, y, x) = float(y);
    }
}

// ---------------------------------------------------------------------------
// FLOP accounting for the profiler (2 per multiply-add).

double Raft::flops(int h, int w, int iters) const {
  const RaftPadding p = RaftPadding::for_size(h, w);
  const int hp = h + p.top + p.bottom, wp = w + p.left + p.right, h8 = hp / 8, w8 = wp / 8;
  double f = 2 * fnet_.flops(hp, wp) + cnet_.flops(hp, wp);
  f += 2.0 * cfg_.fnet_dim * double(h8 * w8) * double(h8 * w8);
  double upd = 0;
  // Every iteration runs the update convs; the mask head runs once, at the end.
  for (const nn::Conv2d* cv : file_convs(*this))
    if (cv->defined() && cv != &mask0_ && cv != &mask2_) upd += cv->flops(h8, w8);
  f += iters * upd;
  if (!cfg_.small) f += mask0_.flops(h8, w8) + mask2_.flops(h8, w8);
  return f;
}

// ---------------------------------------------------------------------------
// One frame pair

// The authors pad the 0..255 image (replicate) and normalise 2*(x/255)-1;
// replicate padding commutes with the per-pixel map, so both happen here.
static void pad_normalise(const RgbImage& im, const RaftPadding& p, Tensor& out /* (3, Hp, Wp) */) {
  const int H = im.height, W = im.width, hp = out.h(), wp = out.w();
#pragma omp parallel for schedule(static)
  for (int y = 0; y < hp; ++y) {
    const int sy = std::clamp(y - p.top, 0, H - 1);
    for (int x = 0; x < wp; ++x) {
      const int sx = std::clamp(x - p.left, 0, W - 1);
      const uint8_t* px = &im.rgb[(std::size_t(sy) * W + sx) * 3];
      for (int c = 0; c < 3; ++c) out.at(c, y, x) = 2.f * (float(px[c]) / 255.f) - 1.f;
    }
  }
}

static void check_image(const RgbImage& im, const char* which) {
  if (im.width <= 0 || im.height <= 0 || im.rgb.size() != std::size_t(im.width) * im.height * 3)
    throw Error(ErrorKind::BadInput, std::string(which) + " image is empty or its buffer does not match its size");
  if (im.width < kMinSide || im.height < kMinSide)
    throw Error(ErrorKind::BadInput, std::string(which) + " image is " + std::to_string(im.width) + "x" +
                                         std::to_string(im.height) + ", RAFT needs at least " +
                                         std::to_string(kMinSide) + " px in each dimension");
}

nn::Tensor Raft::flow(const RgbImage& a, const RgbImage& b, const nn::Tensor& warm_start) {
  if (warm_start.empty()) return run(a, b, nullptr, opt_.iterations);
  check_image(a, "first");
  if (warm_start.c() != 2 || warm_start.h() != a.height || warm_start.w() != a.width)
    throw Error(ErrorKind::BadInput, "warm-start flow is " + warm_start.shape().str() + ", expected (2," +
                                         std::to_string(a.height) + "," + std::to_string(a.width) + ")");
  const RaftPadding p = RaftPadding::for_size(a.height, a.width);
  const int hp = a.height + p.top + p.bottom, wp = a.width + p.left + p.right;
  plan(hp, wp, corr_mode_for(a.height, a.width));
  // Box-average each 8x8 cell of the replicate-padded flow; /8 converts
  // full-resolution pixels to 1/8-grid pixels.
  Tensor& fi = b_.flow_init;  // (2, Hp/8, Wp/8)
  for (int c = 0; c < 2; ++c)
    for (int y = 0; y < fi.h(); ++y)
      for (int x = 0; x < fi.w(); ++x) {
        double s = 0;
        for (int dy = 0; dy < 8; ++dy)
          for (int dx = 0; dx < 8; ++dx) {
            const int sy = std::clamp(y * 8 + dy - p.top, 0, a.height - 1);
            const int sx = std::clamp(x * 8 + dx - p.left, 0, a.width - 1);
            s += warm_start.at(c, sy, sx);
          }
        fi.at(c, y, x) = float(s / 64.0 / 8.0);
      }
  return run(a, b, &fi, opt_.iterations);
}

nn::Tensor Raft::run(const RgbImage& a, const RgbImage& b2, const nn::Tensor* flow_init, int iters) {
  check_image(a, "first");
  check_image(b2, "second");
  if (a.width != b2.width || a.height != b2.height)
    throw Error(ErrorKind::BadInput, "the two images differ in size: " + std::to_string(a.width) + "x" +
                                         std::to_string(a.height) + " vs " + std::to_string(b2.width) + "x" +
                                         std::to_string(b2.height));
  if (iters < 1) throw Error(ErrorKind::Usage, "RAFT needs at least 1 iteration, got " + std::to_string(iters));
  const int H = a.height, W = a.width;
  const RaftPadding pad = RaftPadding::for_size(H, W);
  const int hp = H + pad.top + pad.bottom, wp = W + pad.left + pad.right;
  const int h = hp / 8, w = wp / 8;
  const CorrMode mode = corr_mode_for(H, W);
  // Copy the init before planning could move the arena under it.
  Tensor init_copy;  // (2, h, w)
  if (flow_init) {
    if (flow_init->shape() != Shape{2, h, w})
      throw Error(ErrorKind::BadInput, "flow_init is " + flow_init->shape().str() + ", expected (2," +
                                           std::to_string(h) + "," + std::to_string(w) + ")");
    if (flow_init->data() != b_.flow_init.data()) init_copy = flow_init->clone();
  }
  plan(hp, wp, mode);
  if (flow_init && !init_copy.empty())
    std::memcpy(b_.flow_init.data(), init_copy.data(), init_copy.numel() * sizeof(float));
  Bufs& b = b_;
  const RaftConfig& c = cfg_;
  const int hd = c.hidden, cd = c.context;

  // --- Encoders ------------------------------------------------------------
  {
    const bool reuse_fmap1 = prev_fmap2_valid_ && a.width == prev_w_ && a.height == prev_h_ &&
                             prev_isa_ == kernels::active_isa() && prev_reference_ == kernels::reference_mode() &&
                             a.rgb == prev_img2_;
    prev_fmap2_valid_ = false;
    last_reused_fmap1_ = reuse_fmap1;
    nn::ScopedStage st("encoders", (reuse_fmap1 ? 1 : 2) * fnet_.flops(hp, wp) + cnet_.flops(hp, wp));
    pad_normalise(a, pad, b.img1);   // (3, Hp, Wp)
    pad_normalise(b2, pad, b.img2);  // (3, Hp, Wp)
    if (trace_) {
      emit("image1_normalised", b.img1, "pad_normalise");
      emit("image2_normalised", b.img2, "pad_normalise");
    }
    // The trace names the feature encoder's layers as torch's batch of the
    // two images does: [0] image1, [1] image2.
    if (reuse_fmap1)
      std::memcpy(b.fmap1.data(), b.fmap2.data(), b.fmap2.numel() * sizeof(float));  // fmap1 = last fmap2
    else
      fnet_.forward(b.img1.data(), hp, wp, b.fmap1.data(), b.enc_scratch, trace_, "[0]");  // fmap1 (fnet_dim, h, w)
    fnet_.forward(b.img2.data(), hp, wp, b.fmap2.data(), b.enc_scratch, trace_, "[1]");  // fmap2 (fnet_dim, h, w)
    prev_img2_ = b2.rgb;  // same size as last time: no allocation
    prev_w_ = b2.width;
    prev_h_ = b2.height;
    prev_isa_ = kernels::active_isa();
    prev_reference_ = kernels::reference_mode();
    prev_fmap2_valid_ = true;
    // cnet writes straight into [net | inp] of the GRU input buffer.
    cnet_.forward(b.img1.data(), hp, wp, b.hx.data(), b.enc_scratch, trace_);  // (hidden + context, h, w)
    nn::tanh_inplace(b.hx.channel(0), std::size_t(hd) * h * w);
    nn::relu_inplace(b.hx.channel(hd), std::size_t(cd) * h * w);
  }
  Tensor net = b.hx.channels(0, hd);  // (hidden, h, w), updated in place by the GRU
  Tensor inp = b.hx.channels(hd, cd);  // (context, h, w)
  if (trace_) {
    emit("fmap1", b.fmap1, last_reused_fmap1_ ? "copy of the previous pair's fmap2" : "fnet.conv2[0]");
    emit("fmap2", b.fmap2, "fnet.conv2[1]");
    emit("net0", net, "tanh");
    emit("inp", inp, "relu");
  }

  // --- Correlation pyramid ---------------------------------------------------
  {
    nn::ScopedStage st("corr build", mode == CorrMode::AllPairs ? 2.0 * c.fnet_dim * double(h * w) * (h * w) : 0.0);
    if (mode == CorrMode::AllPairs) {
      // corr_level0 (h*w, h, w) / sqrt(C), then average-pooled per level.
      kernels::corr_all_pairs_f32(b.fmap1.data(), b.fmap2.data(), c.fnet_dim, h, w, b.corr_lvl[0].data());
      for (int l = 1; l < b.pyr_levels; ++l)
        kernels::avg_pool2x2_f32(b.corr_lvl[l - 1].data(), h * w, h >> (l - 1), w >> (l - 1), b.corr_lvl[l].data());
    } else {
      // Pooling is linear, so pooling fmap2 equals pooling the volume.
      b.f2_lvl[0] = b.fmap2;
      for (int l = 1; l < b.pyr_levels; ++l)
        kernels::avg_pool2x2_f32(b.f2_lvl[l - 1].data(), c.fnet_dim, h >> (l - 1), w >> (l - 1), b.f2_lvl[l].data());
    }
  }
  if (trace_ && mode == CorrMode::AllPairs)
    for (int l = 0; l < b.pyr_levels; ++l)
      emit("corr_level" + std::to_string(l), b.corr_lvl[l], nn::kernel_desc(l == 0 ? "corr_all_pairs" : "avg_pool2x2"));

  // --- Iterations ------------------------------------------------------------
  std::memcpy(b.coords1.data(), b.coords0.data(), b.coords0.numel() * sizeof(float));
  if (flow_init) {
    float* c1 = b.coords1.data();
    const float* fi = b.flow_init.data();
    for (std::size_t i = 0; i < b.coords1.numel(); ++i) c1[i] = c1[i] + fi[i];
  }
  for (int k = 0; k < iters; ++k) {
    if (iter_hook_) iter_hook_(k);
    update_step(k, /*last=*/k == iters - 1);
  }
  if (iter_hook_) iter_hook_(iters);

  // --- Unpad -----------------------------------------------------------------
  Tensor out = Tensor::zeros({2, H, W});  // (2, H, W)
  for (int ch = 0; ch < 2; ++ch)
    for (int y = 0; y < H; ++y)
      std::memcpy(&out.at(ch, y, 0), &b.flow_up.at(ch, y + pad.top, pad.left), sizeof(float) * W);
  if (trace_) emit("flow", out, "unpad");
  return out;
}

// r*h into rhx[0:hd], the GRU's reset-gated state.
static void gru_reset(const float* zr, const float* h, float* rh, std::size_t n /* hidden*h*w */) {
  const float* r = zr + n;
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) rh[i] = r[i] * h[i];
}

// h = (1-z)*h + z*q, in the authors' operation order.
static void gru_blend(const float* z, const float* q, float* h, std::size_t n) {
#pragma omp parallel for schedule(static)
  for (std::ptrdiff_t i = 0; i < std::ptrdiff_t(n); ++i) {
    const float a = (1.f - z[i]) * h[i];
    const float bq = z[i] * q[i];
    h[i] = a + bq;
  }
}

// One RAFT update: lookup at coords1, motion encoder, GRU, flow head,
// coords1 += delta, and (last iteration or tracing) mask + upsampling.
// Everything it touches is in the arena: no heap allocation here.
void Raft::update_step(int k, bool last) {
  Bufs& b = b_;
  const RaftConfig& c = cfg_;
  const int h = b.hx.h(), w = b.hx.w(), hd = c.hidden, cd = c.context, md = c.motion_dim();
  const std::size_t hw = std::size_t(h) * w;
  const bool need_up = last || bool(trace_);
  const nn::Scratch scratch = b.scratch;
  const auto name = [k](const char* what) { return "iter" + std::to_string(k) + "_" + what; };

  // --- Lookup ------------------------------------------------------------------
  {
    const int taps = (2 * c.radius + 1) * (2 * c.radius + 1);
    nn::ScopedStage st("lookups", 8.0 * c.levels * taps * double(hw) * (planned_mode_ == CorrMode::Alternate ? c.fnet_dim : 1));
    if (planned_mode_ == CorrMode::AllPairs) {
      kernels::CorrPyramid pyr;
      pyr.levels = b.pyr_levels;
      for (int l = 0; l < b.pyr_levels; ++l) {
        pyr.data[l] = b.corr_lvl[l].data();
        pyr.h[l] = b.corr_lvl[l].h();
        pyr.w[l] = b.corr_lvl[l].w();
      }
      kernels::corr_lookup_f32(pyr, h, w, b.coords1.data(), c.radius, b.corr.data());
    } else {
      kernels::FeaturePyramid f2;
      f2.levels = b.pyr_levels;
      for (int l = 0; l < b.pyr_levels; ++l) {
        f2.data[l] = b.f2_lvl[l].data();
        f2.h[l] = h >> l;
        f2.w[l] = w >> l;
      }
      kernels::corr_lookup_alt_f32(b.fmap1.data(), c.fnet_dim, h, w, f2, b.coords1.data(), c.radius, b.corr.data(),
                                   scratch.data);
    }
    // A level whose grid is empty has no taps inside: all its samples are 0.
    if (b.pyr_levels < c.levels)
      std::memset(b.corr.channel(b.pyr_levels * taps), 0, sizeof(float) * (c.levels - b.pyr_levels) * taps * hw);
  }
  if (trace_) emit(name("corr"), b.corr, nn::kernel_desc(planned_mode_ == CorrMode::AllPairs ? "corr_lookup" : "corr_lookup_alt"));

  // --- Update block ----------------------------------------------------------------
  {
    nn::ScopedStage st("update");
    double fl = 0;
    const auto conv = [&](const nn::Conv2d& cv, const float* in, Activation act, float* out) {
      cv.forward(in, h, w, act, out, scratch);
      fl += cv.flops(h, w);
    };
    // The trace of a conv's output (channels [c0, c0+n) of `out`) under
    // `named`'s module name; `ran` is the conv that computed it (a fused one).
    const auto traced = [&](const nn::Conv2d& named, const nn::Conv2d& ran, const float* out, int n, const char* act) {
      if (trace_) emit(name(named.name().c_str()), Tensor(const_cast<float*>(out), Shape{n, h, w}), ran.kernel_desc(), act);
    };
    Tensor flow = b.hx.channels(hd + cd + md, 2);  // (2, h, w) = coords1 - coords0, also the GRU input's tail
    {
      const float* c1 = b.coords1.data();
      const float* c0 = b.coords0.data();
      float* f = flow.data();
      for (std::size_t i = 0; i < 2 * hw; ++i) f[i] = c1[i] - c0[i];
    }
    float* motion = b.hx.channel(hd + cd);  // (motion_dim, h, w)
    // Motion encoder: correlation and flow features, concatenated in cor_flo.
    if (c.small) {
      conv(convc1_, b.corr.data(), Activation::ReLU, b.cor_flo.channel(0));  // (96, h, w)
      traced(convc1_, convc1_, b.cor_flo.channel(0), 96, "none");
      conv(convf1_, flow.data(), Activation::ReLU, b.f1.data());              // (64, h, w)
      traced(convf1_, convf1_, b.f1.data(), 64, "none");
      conv(convf2_, b.f1.data(), Activation::ReLU, b.cor_flo.channel(96));    // (32, h, w)
      traced(convf2_, convf2_, b.cor_flo.channel(96), 32, "none");
    } else {
      conv(convc1_, b.corr.data(), Activation::ReLU, b.c1.data());            // (256, h, w)
      traced(convc1_, convc1_, b.c1.data(), 256, "none");
      conv(convc2_, b.c1.data(), Activation::ReLU, b.cor_flo.channel(0));     // (192, h, w)
      traced(convc2_, convc2_, b.cor_flo.channel(0), 192, "none");
      conv(convf1_, flow.data(), Activation::ReLU, b.f1.data());              // (128, h, w)
      traced(convf1_, convf1_, b.f1.data(), 128, "none");
      conv(convf2_, b.f1.data(), Activation::ReLU, b.cor_flo.channel(192));   // (64, h, w)
      traced(convf2_, convf2_, b.cor_flo.channel(192), 64, "none");
    }
    conv(conv_, b.cor_flo.data(), Activation::ReLU, motion);  // (motion_dim, h, w); flow follows it in hx
    // The motion encoders' convs are torchvision Conv2dNormActivation
    // modules (ReLU inside: "none"); the module's output is [motion | flow].
    traced(conv_, conv_, motion, md, "none");
    if (trace_) emit(name("update_block.encoder"), b.hx.channels(hd + cd, md + 2), "concat");

    // GRU on hx = [net | inp | motion | flow]; rhx shares the x part.
    // Split over the threads: 4 MB per iteration at 440x1024 for RAFT-small,
    // 1% of its 2-thread time when one thread copied it alone.
#pragma omp parallel for schedule(static)
    for (int ci = hd; ci < b.hx.c(); ++ci) std::memcpy(b.rhx.channel(ci), b.hx.channel(ci), sizeof(float) * hw);
    const int stages = c.small ? 1 : 2;
    for (int s = 0; s < stages; ++s) {
      conv(convzr_[s], b.hx.data(), Activation::Sigmoid, b.zr.data());  // (2*hidden, h, w) = [z | r]
      traced(convz_[s], convzr_[s], b.zr.channel(0), hd, "sigmoid");
      traced(convr_[s], convzr_[s], b.zr.channel(hd), hd, "sigmoid");
      gru_reset(b.zr.data(), b.hx.data(), b.rhx.data(), hd * hw);         // rhx[0:hd] = r * net
      conv(convq_[s], b.rhx.data(), Activation::Tanh, b.q.data());       // (hidden, h, w)
      traced(convq_[s], convq_[s], b.q.data(), hd, "tanh");
      gru_blend(b.zr.data(), b.q.data(), b.hx.data(), hd * hw);          // net = (1-z) net + z q
    }
    const float* net = b.hx.data();  // (hidden, h, w)
    if (trace_) emit(name("net"), b.hx.channels(0, hd), "gru_blend");

    // Flow head (and, when the mask is needed, mask.0 in the same pass).
    const bool need_mask = !c.small && need_up;
    if (need_mask) {
      conv(fh1_mask0_, net, Activation::ReLU, b.head.data());  // (512, h, w) = [flow_head.conv1 | mask.0]
      traced(fh1_, fh1_mask0_, b.head.channel(0), 256, "relu");
    } else {
      conv(fh1_, net, Activation::ReLU, b.head.data());  // (256 | 128, h, w)
      traced(fh1_, fh1_, b.head.channel(0), fh1_.shape().out_c, "relu");
    }
    conv(fh2_, b.head.data(), Activation::None, b.delta.data());  // (2, h, w)
    if (trace_) emit(name("delta_flow"), b.delta, fh2_.kernel_desc());
    if (need_mask) {
      // torchvision's mask_predictor.convrelu holds its ReLU ("none").
      traced(mask0_, fh1_mask0_, b.head.channel(256), 256, "none");
      conv(mask2_, b.head.channel(256), Activation::None, b.mask.data());  // (576, h, w), x0.25 folded
      if (trace_) emit(name("mask"), b.mask, mask2_.kernel_desc());
    }
    st.add_flops(fl);

    float* c1 = b.coords1.data();
    const float* c0 = b.coords0.data();
    const float* d = b.delta.data();
    float* f = b.flow_lr.data();
    for (std::size_t i = 0; i < 2 * hw; ++i) {
      c1[i] = c1[i] + d[i];
      f[i] = c1[i] - c0[i];
    }
  }
  if (trace_) emit(name("flow_lowres"), b.flow_lr, "coords1 - coords0");

  // --- Upsampling --------------------------------------------------------------
  if (!need_up) return;
  {
    nn::ScopedStage st("upsample", double(b.flow_up.numel()) * (c.small ? 8.0 : 9 * 4.0));
    if (c.small)
      kernels::upsample_bilinear_ac_f32(b.flow_lr.data(), 2, h, w, 8 * h, 8 * w, 8.f, b.flow_up.data());
    else
      kernels::convex_upsample8_f32(b.flow_lr.data(), b.mask.data(), h, w, b.flow_up.data());
  }
  if (trace_)
    emit(name("flow_up"), b.flow_up, nn::kernel_desc(c.small ? "upsample_bilinear_ac" : "convex_upsample8"));
}

}  // namespace ss::models
