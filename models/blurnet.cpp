// The blur FCN, read top to bottom: layers and manifest, loading, the arena
// layout of one window and the forward pass over it (models/blurnet.h draws
// the net), then the whole-frame logits, the decoder and the tiled blur().
#include "models/blurnet.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>

#include "core/error.h"
#include "kernels/sampling.h"
#include "nn/profiler.h"

namespace ss::models {

using kernels::Activation;
using kernels::Conv2dShape;
using kernels::Deconv2dShape;

namespace {

constexpr float kMeanB = 111.64f, kMeanG = 113.53f, kMeanR = 93.96f;
constexpr float kSkipScalePool3 = 0.01f, kSkipScalePool2 = 0.0001f;
constexpr int kCropPool3 = 2, kCropPool2 = 4, kCropOut = 9;

int pool_ceil(int n) { return (n + 1) / 2; }  // Caffe: ceil((n - 2) / 2) + 1

std::vector<int> parse_widths(const std::string& s) {
  std::vector<int> out;
  std::stringstream ss(s);
  std::string tok;
  while (std::getline(ss, tok, ',')) {
    try {
      std::size_t used = 0;
      const int v = std::stoi(tok, &used);
      if (used != tok.size() || v <= 0) return {};
      out.push_back(v);
    } catch (...) {
      return {};
    }
  }
  return out;
}

}  // namespace

BlurNetSizes blurnet_sizes(int side) {
  BlurNetSizes s{};
  s.conv1 = side + 2 * 30 - 7 + 1;
  s.pool1 = pool_ceil(s.conv1);
  s.conv2 = s.pool1 - 4;
  if (side < 1 || s.conv2 < 1) return s;
  s.pool2 = pool_ceil(s.conv2);
  s.conv3 = s.pool2 - 2;
  if (s.conv3 < 1) return s;
  s.pool3 = pool_ceil(s.conv3);
  s.conv4 = s.pool3 - 2;
  if (s.conv4 < 1) return s;
  s.pool4 = pool_ceil(s.conv4);
  s.conv5 = s.pool4 - 2;
  if (s.conv5 < 1) return s;
  s.up2 = (s.conv5 - 1) * 2 + 4;
  s.up3 = (s.up2 - 1) * 2 + 4;
  s.up4 = (s.up3 - 1) * 4 + 8;
  s.valid = s.pool3 >= s.up2 + kCropPool3 && s.pool2 >= s.up3 + kCropPool2 && s.up4 >= side + kCropOut;
  return s;
}

// Builds every layer from cfg_ (no weights yet); shared by manifest() and the
// constructor so the two can never disagree.
void BlurNet::init_layers() {
  const int n = cfg_.classes();
  const int* c = cfg_.widths;
  const int k[5] = {7, 5, 3, 3, 3};
  const int in_c[5] = {3, c[0], c[1], c[2], c[3]};
  for (int i = 0; i < 5; ++i) {
    const int pad = i == 0 ? 30 : 0;
    conv_[i] = nn::Conv2d("conv" + std::to_string(i + 1), Conv2dShape::of(in_c[i], c[i], k[i], k[i], 1, 1, pad, pad));
  }
  score_fr_ = nn::Conv2d("score_fr", Conv2dShape::of(c[4], n, 1, 1));
  score_pool3_ = nn::Conv2d("score_pool3", Conv2dShape::of(c[2], n, 1, 1));
  score_pool2_ = nn::Conv2d("score_pool2", Conv2dShape::of(c[1], n, 1, 1));
  upscore2_ = nn::Deconv2d("upscore2", Deconv2dShape{n, n, 4, 2});
  upscore_pool3_ = nn::Deconv2d("upscore_pool3", Deconv2dShape{n, n, 4, 2});
  upscore_pool2_ = nn::Deconv2d("upscore_pool2", Deconv2dShape{n, n, 8, 4});
}

// The layers' entries in the order they run, then the label tables (the
// decoder's class values: data, not a layer).
nn::Manifest BlurNet::layer_manifest() const {
  nn::Manifest m;
  for (const nn::Conv2d& c : conv_) c.manifest(m);
  score_fr_.manifest(m);
  upscore2_.manifest(m);
  score_pool3_.manifest(m);
  upscore_pool3_.manifest(m);
  score_pool2_.manifest(m);
  upscore_pool2_.manifest(m);
  m.push_back({"classes.u", {int64_t(cfg_.u_classes.size())}});
  m.push_back({"classes.v", {int64_t(cfg_.v_classes.size())}});
  return m;
}

nn::Manifest BlurNet::manifest(const BlurNetConfig& cfg) {
  BlurNet net;
  net.cfg_ = cfg;
  net.init_layers();
  return net.layer_manifest();
}

BlurNet::BlurNet(const nn::WeightStore& ws, const BlurOptions& opt) : opt_(opt) {
  if (ws.attr("model") != "blurnet")
    throw Error(ErrorKind::BadWeights,
                "weight file " + ws.path() + " holds model '" + ws.attr("model", "<none>") + "', expected 'blurnet'");
  const std::vector<int> widths = parse_widths(ws.attr("widths"));
  if (widths.size() != 5)
    throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " lacks a valid 'widths' attribute (c1,...,c5)");
  std::copy(widths.begin(), widths.end(), cfg_.widths);
  for (const char* name : {"classes.u", "classes.v"}) {
    if (!ws.has(name)) throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " lacks the label table " + name);
    const nn::WeightTensor& t = ws.get(name);
    if (t.shape.size() != 1 || t.shape[0] < 2 || t.dtype != "float32")
      throw Error(ErrorKind::BadWeights, std::string("label table ") + name + " must be a float32 vector of >= 2 classes");
    // The subpixel decoder interpolates between neighbouring classes: they must be ordered.
    for (std::size_t i = 1; i < t.data.size(); ++i)
      if (!(t.data[i] > t.data[i - 1]))
        throw Error(ErrorKind::BadWeights, std::string("label table ") + name + " is not strictly increasing");
    (name[8] == 'u' ? cfg_.u_classes : cfg_.v_classes) = t.data;
  }
  init_layers();
  ws.validate("blurnet", "", layer_manifest());
  name_ = "blurnet-" + ws.attr("variant", "unknown");
  for (nn::Conv2d& c : conv_) c.load(ws);
  score_fr_.load(ws);
  // Caffe scales the bottom blob of the skip scores; scaling the weights
  // instead (bias untouched) is the same affine map.
  score_pool3_.load_scaling_input(ws, kSkipScalePool3);
  score_pool2_.load_scaling_input(ws, kSkipScalePool2);
  upscore2_.load(ws);
  upscore_pool3_.load(ws);
  upscore_pool2_.load(ws);
}

double BlurNet::flops(int H, int W) const {
  const BlurNetSizes a = blurnet_sizes(H), b = blurnet_sizes(W);
  if (!a.valid || !b.valid) return 0;
  return conv_[0].flops(H, W) + conv_[1].flops(a.pool1, b.pool1) + conv_[2].flops(a.pool2, b.pool2) +
         conv_[3].flops(a.pool3, b.pool3) + conv_[4].flops(a.pool4, b.pool4) + score_fr_.flops(a.conv5, b.conv5) +
         score_pool3_.flops(a.pool3, b.pool3) + score_pool2_.flops(a.pool2, b.pool2) +
         upscore2_.flops(a.conv5, b.conv5) + upscore_pool3_.flops(a.up2, b.up2) + upscore_pool2_.flops(a.up3, b.up3);
}

// ---------------------------------------------------------------------------
// The arena layout of one window, then the forward pass over it.

BlurNet::Bufs BlurNet::layout(nn::ArenaPass& al, int h, int w) const {
  const BlurNetSizes sh = blurnet_sizes(h), sw = blurnet_sizes(w);
  if (!sh.valid || !sw.valid) throw Error(ErrorKind::Internal, "blurnet forward on an invalid size");
  const int n = cfg_.classes();
  const int* c = cfg_.widths;
  Bufs b;
  b.x = al.alloc_uninit({3, h, w});
  // conv_i, then its pooling: the pool is allocated below the conv output
  // so the output and its scratch are released at once.
  const int in_h[4] = {h, sh.pool1, sh.pool2, sh.pool3}, in_w[4] = {w, sw.pool1, sw.pool2, sw.pool3};
  const int conv_h[4] = {sh.conv1, sh.conv2, sh.conv3, sh.conv4}, conv_w[4] = {sw.conv1, sw.conv2, sw.conv3, sw.conv4};
  const int pool_h[4] = {sh.pool1, sh.pool2, sh.pool3, sh.pool4}, pool_w[4] = {sw.pool1, sw.pool2, sw.pool3, sw.pool4};
  for (int i = 0; i < 4; ++i) {
    b.pool[i] = al.alloc_uninit({c[i], pool_h[i], pool_w[i]});
    const std::size_t m = al.mark();
    b.conv[i] = al.alloc_uninit({c[i], conv_h[i], conv_w[i]});
    b.conv_scratch[i] = al.scratch(conv_[i].scratch_floats(in_h[i], in_w[i]));
    al.release(m);
  }
  b.score_fr = al.alloc_uninit({n, sh.conv5, sw.conv5});
  {
    const std::size_t m = al.mark();
    b.conv[4] = al.alloc_uninit({c[4], sh.conv5, sw.conv5});
    b.conv_scratch[4] = al.scratch(
        std::max(conv_[4].scratch_floats(sh.pool4, sw.pool4), score_fr_.scratch_floats(sh.conv5, sw.conv5)));
    al.release(m);
  }
  // An upscore and, after it, the skip score added into it.
  const auto upscore = [&](const nn::Deconv2d& d, int ih, int iw, nn::Tensor& out, nn::Scratch& scratch) {
    out = al.alloc_uninit({n, d.out_h(ih), d.out_w(iw)});
    const std::size_t m = al.mark();
    scratch = al.scratch(d.scratch_floats(ih, iw));
    al.release(m);
  };
  const auto skip = [&](const nn::Conv2d& score, int ph, int pw, nn::Tensor& out, nn::Scratch& scratch) {
    const std::size_t m = al.mark();
    out = al.alloc_uninit({n, ph, pw});
    scratch = al.scratch(score.scratch_floats(ph, pw));
    al.release(m);
  };
  upscore(upscore2_, sh.conv5, sw.conv5, b.up2, b.up_scratch[0]);
  skip(score_pool3_, sh.pool3, sw.pool3, b.score_pool3, b.skip_scratch[0]);
  upscore(upscore_pool3_, sh.up2, sw.up2, b.up3, b.up_scratch[1]);
  skip(score_pool2_, sh.pool2, sw.pool2, b.score_pool2, b.skip_scratch[1]);
  upscore(upscore_pool2_, sh.up3, sw.up3, b.up4, b.up_scratch[2]);
  return b;
}

std::size_t BlurNet::plan_bytes(int H, int W) const {
  return nn::planned_bytes([&](nn::ArenaPass& p) { layout(p, H, W); });
}

nn::Tensor BlurNet::forward(const RgbImage& img, int y0, int x0, std::map<std::string, nn::Tensor>* blobs) const {
  const Bufs& b = b_;
  const int h = b.x.h(), w = b.x.w(), n = cfg_.classes();
  const auto keep = [&](const char* name, const nn::Tensor& t) {
    if (blobs) (*blobs)[name] = t.clone();
  };

  // x (3, h, w): the window's BGR minus the training mean.
  {
    float* x = b.x.data();
    const std::size_t hw = std::size_t(h) * w;
#pragma omp parallel for schedule(static)
    for (int y = 0; y < h; ++y) {
      const uint8_t* row = img.rgb.data() + (std::size_t(y0 + y) * img.width + x0) * 3;
      for (int xx = 0; xx < w; ++xx) {
        const std::size_t i = std::size_t(y) * w + xx;
        x[i] = float(row[3 * xx + 2]) - kMeanB;
        x[hw + i] = float(row[3 * xx + 1]) - kMeanG;
        x[2 * hw + i] = float(row[3 * xx + 0]) - kMeanR;
      }
    }
  }

  // conv1..conv4 + ReLU, each followed by ceil-mode 2x2/2 max pooling.
  static const char* const kConvName[4] = {"conv1", "conv2", "conv3", "conv4"};
  static const char* const kPoolName[4] = {"pool1", "pool2", "pool3", "pool4"};
  const nn::Tensor* in = &b.x;
  for (int i = 0; i < 4; ++i) {
    const nn::Tensor& conv = b.conv[i];  // (c_i, conv_i h, w)
    conv_[i].forward(in->data(), in->h(), in->w(), Activation::ReLU, conv.data(), b.conv_scratch[i]);
    kernels::max_pool2x2_ceil_f32(conv.data(), conv.c(), conv.h(), conv.w(), b.pool[i].data());  // (c_i, pool_i h, w)
    keep(kConvName[i], conv);
    keep(kPoolName[i], b.pool[i]);
    in = &b.pool[i];
  }
  // conv5 + ReLU, score_fr: the coarsest class scores.
  const nn::Tensor& conv5 = b.conv[4];  // (c5, h5, w5)
  conv_[4].forward(b.pool[3].data(), b.pool[3].h(), b.pool[3].w(), Activation::ReLU, conv5.data(), b.conv_scratch[4]);
  score_fr_.forward(conv5.data(), conv5.h(), conv5.w(), Activation::None, b.score_fr.data(),
                    b.conv_scratch[4]);  // (n, h5, w5)
  keep("conv5", conv5);
  keep("score_fr", b.score_fr);

  // acc += score(pool) cropped at `off` to acc's size: the FCN's skip join.
  const auto skip = [&](const nn::Conv2d& score, const nn::Tensor& pool, const nn::Tensor& sc, nn::Scratch scratch,
                        int off, const nn::Tensor& acc, const char* sname, const char* cname, const char* fname) {
    score.forward(pool.data(), pool.h(), pool.w(), Activation::None, sc.data(), scratch);  // sc (n, pool h, w)
    const int ah = acc.h(), aw = acc.w();
    if (blobs) {
      keep(sname, sc);
      nn::Tensor crop = nn::Tensor::zeros({n, ah, aw});  // (n, ah, aw)
      for (int ci = 0; ci < n; ++ci)
        for (int y = 0; y < ah; ++y) std::memcpy(&crop.at(ci, y, 0), &sc.at(ci, y + off, off), sizeof(float) * aw);
      (*blobs)[cname] = crop;
    }
#pragma omp parallel for schedule(static)
    for (int ci = 0; ci < n; ++ci)
      for (int y = 0; y < ah; ++y) {
        float* a = &acc.at(ci, y, 0);
        const float* s = &sc.at(ci, y + off, off);
        for (int xx = 0; xx < aw; ++xx) a[xx] += s[xx];
      }
    keep(fname, acc);
  };

  // Upsampling x2, x2, x4 with the pool3 and pool2 scores joined on the way.
  upscore2_.forward(b.score_fr.data(), b.score_fr.h(), b.score_fr.w(), b.up2.data(), b.up_scratch[0]);  // (n, up2 h, w)
  keep("upscore2", b.up2);
  skip(score_pool3_, b.pool[2], b.score_pool3, b.skip_scratch[0], kCropPool3, b.up2, "score_pool3", "score_pool3c",
       "fuse_pool3");
  upscore_pool3_.forward(b.up2.data(), b.up2.h(), b.up2.w(), b.up3.data(), b.up_scratch[1]);  // (n, up3 h, w)
  keep("upscore_pool3", b.up3);
  skip(score_pool2_, b.pool[1], b.score_pool2, b.skip_scratch[1], kCropPool2, b.up3, "score_pool2", "score_pool2c",
       "fuse_pool2");
  upscore_pool2_.forward(b.up3.data(), b.up3.h(), b.up3.w(), b.up4.data(), b.up_scratch[2]);  // (n, up4 h, w)
  keep("upscore_pool2", b.up4);
  return b.up4;
}

static void check_image(const RgbImage& img) {
  if (img.width <= 0 || img.height <= 0 || img.rgb.size() != std::size_t(img.width) * img.height * 3)
    throw Error(ErrorKind::BadInput, "blur net: empty or malformed image");
  if (img.width < BlurNet::kMinSide || img.height < BlurNet::kMinSide)
    throw Error(ErrorKind::BadInput, "blur net: image " + std::to_string(img.width) + "x" +
                                         std::to_string(img.height) + " is smaller than the minimum " +
                                         std::to_string(BlurNet::kMinSide) + "x" + std::to_string(BlurNet::kMinSide));
}

nn::Tensor BlurNet::logits(const RgbImage& img, std::map<std::string, nn::Tensor>* blobs) {
  check_image(img);
  const int H = img.height, W = img.width, n = cfg_.classes();
  arena_.reset();
  arena_.reserve(plan_bytes(H, W));
  nn::ArenaPass carving(arena_);
  b_ = layout(carving, H, W);
  nn::Tensor up = forward(img, 0, 0, blobs);  // (n, Hu, Wu)
  nn::Tensor out = nn::Tensor::zeros({n, H, W});         // (n, H, W)
  for (int c = 0; c < n; ++c)
    for (int y = 0; y < H; ++y) std::memcpy(&out.at(c, y, 0), &up.at(c, y + kCropOut, kCropOut), sizeof(float) * W);
  arena_.release(0);
  return out;
}

void BlurNet::decode(const float* scores, int sh, int sw, int oy, int ox, const std::vector<float>& u_cls,
                     const std::vector<float>& v_cls, BlurDecode mode, int rows, int cols, nn::Tensor& blur,
                     nn::Tensor& conf, int y0, int x0) {
  const int nu = int(u_cls.size()), nv = int(v_cls.size());
  const std::size_t plane = std::size_t(sh) * sw, W = std::size_t(blur.w());
  const float* s = scores + std::size_t(oy) * sw + ox;
  // argmax: the class value; subpixel: the expectation over the argmax bin and
  // its neighbours only, so a bimodal v (the modulo-pi wrap at near-vertical
  // motion) keeps one mode. Confidence = product of the two masses used.
  const int window = mode == BlurDecode::Argmax ? 0 : 1;
  float* ku = &blur.at(0, y0, x0);  // rows x cols at row stride W
  float* kv = &blur.at(1, y0, x0);
  float* cf = &conf.at(0, y0, x0);
  std::vector<float> mass_v(std::size_t(rows) * W);  // (rows, W): the kernel writes both outputs at one stride
  kernels::softmax_peak_f32(s, plane, nu, rows, cols, sw, u_cls.data(), window, ku, cf, W);
  kernels::softmax_peak_f32(s + std::size_t(nu) * plane, plane, nv, rows, cols, sw, v_cls.data(), window, kv,
                            mass_v.data(), W);
#pragma omp parallel for schedule(static)
  for (int r = 0; r < rows; ++r)
    for (int cc = 0; cc < cols; ++cc) {
      const std::size_t i = std::size_t(r) * W + cc;
      if (ku[i] < 0) ku[i] = -ku[i], kv[i] = -kv[i];  // kx >= 0 (K is defined modulo pi)
      cf[i] *= mass_v[i];
    }
}

BlurField BlurNet::blur(const RgbImage& img) {
  check_image(img);
  const int H = img.height, W = img.width;
  nn::ScopedStage stage("blur net");
  BlurField out;
  out.blur = nn::Tensor::zeros({2, H, W});        // (2,H,W) kx, ky px
  out.confidence = nn::Tensor::zeros({1, H, W});  // (1,H,W)

  // Tiles: cores on a grid of side `core` (a multiple of the net's stride),
  // each run with kTileMargin px of context on every side that has image.
  // Tile origins stay multiples of 16, so every pooling window of a tile is a
  // window of the whole frame and pixels >= kTileMargin from a tile edge get
  // exactly the whole-frame computation.
  int core_h = H, core_w = W;
  if (opt_.tile > 0 && (opt_.tile < H || opt_.tile < W)) {
    const int min_tile = 2 * kTileMargin + kStride;
    if (opt_.tile < min_tile)
      throw Error(ErrorKind::Usage, "blur net: tile side " + std::to_string(opt_.tile) + " is below the minimum " +
                                        std::to_string(min_tile) + " (2 x " + std::to_string(kTileMargin) +
                                        " px overlap + 16)");
    const int core = (opt_.tile - 2 * kTileMargin) / kStride * kStride;
    core_h = std::min(H, core);
    core_w = std::min(W, core);
  }
  struct Tile {
    int y0, x0, h, w, cy0, cx0, ch, cw;
  };
  std::vector<Tile> tiles;
  for (int cy = 0; cy < H; cy += core_h)
    for (int cx = 0; cx < W; cx += core_w) {
      Tile t;
      t.cy0 = cy;
      t.cx0 = cx;
      t.ch = std::min(core_h, H - cy);
      t.cw = std::min(core_w, W - cx);
      t.y0 = core_h == H ? 0 : std::max(0, cy - kTileMargin);
      t.x0 = core_w == W ? 0 : std::max(0, cx - kTileMargin);
      t.h = (core_h == H ? H : std::min(H, cy + t.ch + kTileMargin)) - t.y0;
      t.w = (core_w == W ? W : std::min(W, cx + t.cw + kTileMargin)) - t.x0;
      tiles.push_back(t);
    }
  std::size_t need = 0;
  for (const Tile& t : tiles) need = std::max(need, plan_bytes(t.h, t.w));
  arena_.reset();
  arena_.reserve(need);
  for (const Tile& t : tiles) {
    stage.add_flops(flops(t.h, t.w));
    nn::ArenaPass carving(arena_);
    b_ = layout(carving, t.h, t.w);
    nn::Tensor up = forward(img, t.y0, t.x0, nullptr);  // (n, Hu, Wu)
    decode(up.data(), up.h(), up.w(), kCropOut + (t.cy0 - t.y0), kCropOut + (t.cx0 - t.x0), cfg_.u_classes,
           cfg_.v_classes, opt_.decode, t.ch, t.cw, out.blur, out.confidence, t.cy0, t.cx0);
    arena_.release(0);
  }
  return out;
}

}  // namespace ss::models
