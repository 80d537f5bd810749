#include "models/blurnet.h"


#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>

#include "core/error.h"
#include "kernels/sampling.h"
#include "nn/profiler.h"

namespace ss::models {

namespace {

constexpr float kMeanB = 111.64f, kMeanG = 113.53f, kMeanR = 93.96f;
constexpr float kSkipScalePool3 = 0.01f, kSkipScalePool2 = 0.0001f;
constexpr int kCropPool3 = 2, kCropPool2 = 4, kCropOut = 9;

int pool_ceil(int n) { return (n + 1) / 2; }  // Caffe: ceil((n - 2) / 2) + 1

std::vector<int64_t> shp(std::initializer_list<int64_t> l) { return std::vector<int64_t>(l); }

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

nn::Manifest blurnet_manifest(const BlurNetConfig& c) {
  const int64_t n = c.classes();
  const int* w = c.widths;
  nn::Manifest m = {
      {"conv1.weight", shp({w[0], 3, 7, 7})},  {"conv1.bias", shp({w[0]})},
      {"conv2.weight", shp({w[1], w[0], 5, 5})}, {"conv2.bias", shp({w[1]})},
      {"conv3.weight", shp({w[2], w[1], 3, 3})}, {"conv3.bias", shp({w[2]})},
      {"conv4.weight", shp({w[3], w[2], 3, 3})}, {"conv4.bias", shp({w[3]})},
      {"conv5.weight", shp({w[4], w[3], 3, 3})}, {"conv5.bias", shp({w[4]})},
      {"score_fr.weight", shp({n, w[4], 1, 1})}, {"score_fr.bias", shp({n})},
      {"upscore2.weight", shp({n, n, 4, 4})},
      {"score_pool3.weight", shp({n, w[2], 1, 1})}, {"score_pool3.bias", shp({n})},
      {"upscore_pool3.weight", shp({n, n, 4, 4})},
      {"score_pool2.weight", shp({n, w[1], 1, 1})}, {"score_pool2.bias", shp({n})},
      {"upscore_pool2.weight", shp({n, n, 8, 8})},
      {"classes.u", shp({int64_t(c.u_classes.size())})},
      {"classes.v", shp({int64_t(c.v_classes.size())})},
  };
  return m;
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
  ws.validate("blurnet", "", blurnet_manifest(cfg_));
  name_ = "blurnet-" + ws.attr("variant", "unknown");

  const int n = cfg_.classes();
  const int* w = cfg_.widths;
  const int ks[5] = {7, 5, 3, 3, 3};
  const int in_c[5] = {3, w[0], w[1], w[2], w[3]};
  for (int i = 0; i < 5; ++i) {
    kernels::Conv2dShape s;
    s.in_c = in_c[i];
    s.out_c = w[i];
    s.kh = s.kw = ks[i];
    s.pad_h = s.pad_w = i == 0 ? 30 : 0;
    const std::string p = "conv" + std::to_string(i + 1);
    conv_[i] = kernels::conv2d_pack(s, ws.get(p + ".weight").data.data(), ws.get(p + ".bias").data.data());
  }
  auto score = [&](const std::string& p, int cin, float scale) {
    kernels::Conv2dShape s;
    s.in_c = cin;
    s.out_c = n;
    // Caffe scales the bottom blob; scaling the weights instead (bias untouched) is the same affine map.
    std::vector<float> wt = ws.get(p + ".weight").data;
    for (float& v : wt) v *= scale;
    return kernels::conv2d_pack(s, wt.data(), ws.get(p + ".bias").data.data());
  };
  score_fr_ = score("score_fr", w[4], 1.f);
  score_pool3_ = score("score_pool3", w[2], kSkipScalePool3);
  score_pool2_ = score("score_pool2", w[1], kSkipScalePool2);
  auto deconv = [&](const std::string& p, int k, int stride) {
    kernels::Deconv2dShape s;
    s.in_c = s.out_c = n;
    s.k = k;
    s.stride = stride;
    return kernels::deconv2d_pack(s, ws.get(p + ".weight").data.data());
  };
  upscore2_ = deconv("upscore2", 4, 2);
  upscore_pool3_ = deconv("upscore_pool3", 4, 2);
  upscore_pool2_ = deconv("upscore_pool2", 8, 4);
}

double BlurNet::flops(int H, int W) const {
  const BlurNetSizes a = blurnet_sizes(H), b = blurnet_sizes(W);
  if (!a.valid || !b.valid) return 0;
  double f = conv_[0].shape.macs(H, W) + conv_[1].shape.macs(a.pool1, b.pool1) +
             conv_[2].shape.macs(a.pool2, b.pool2) + conv_[3].shape.macs(a.pool3, b.pool3) +
             conv_[4].shape.macs(a.pool4, b.pool4) + score_fr_.shape.macs(a.conv5, b.conv5) +
             score_pool3_.shape.macs(a.pool3, b.pool3) + score_pool2_.shape.macs(a.pool2, b.pool2) +
             upscore2_.shape.macs(a.conv5, b.conv5) + upscore_pool3_.shape.macs(a.up2, b.up2) +
             upscore_pool2_.shape.macs(a.up3, b.up3);
  return 2 * f;
}

nn::Tensor BlurNet::forward(const RgbImage& img, int y0, int x0, int h, int w, nn::ArenaPass& mem,
                            std::map<std::string, nn::Tensor>* blobs) {
  const BlurNetSizes sh = blurnet_sizes(h), sw = blurnet_sizes(w);
  if (!sh.valid || !sw.valid) throw Error(ErrorKind::Internal, "blurnet forward on an invalid size");
  const int n = cfg_.classes();
  const int* c = cfg_.widths;
  auto keep = [&](const char* name, const nn::Tensor& t) {
    if (blobs && !mem.planning()) (*blobs)[name] = t.clone();
  };

  nn::Tensor x = mem.alloc_uninit({3, h, w});  // (3,h,w) BGR - mean
  if (!mem.planning()) {
    const std::size_t hw = std::size_t(h) * w;
#pragma omp parallel for schedule(static)
    for (int y = 0; y < h; ++y) {
      const uint8_t* row = img.rgb.data() + (std::size_t(y0 + y) * img.width + x0) * 3;
      for (int xx = 0; xx < w; ++xx) {
        const std::size_t i = std::size_t(y) * w + xx;
        x.data()[i] = float(row[3 * xx + 2]) - kMeanB;
        x.data()[hw + i] = float(row[3 * xx + 1]) - kMeanG;
        x.data()[2 * hw + i] = float(row[3 * xx + 0]) - kMeanR;
      }
    }
  }

  // conv(i) + ReLU, then ceil-mode max pooling into a tensor allocated below
  // the conv output, so the conv output and its scratch are released at once.
  auto conv_pool = [&](int i, const nn::Tensor& in, int ih, int iw, int oh, int ow, int ph, int pw,
                       const char* cname, const char* pname) {
    nn::Tensor pooled = mem.alloc_uninit({c[i], ph, pw});  // (c_i, ph, pw)
    const std::size_t m = mem.mark();
    nn::Tensor out = mem.alloc_uninit({c[i], oh, ow});  // (c_i, oh, ow)
    float* scr = mem.alloc_floats(kernels::conv2d_scratch_floats(conv_[i], ih, iw));
    if (!mem.planning()) {
      kernels::conv2d_f32(conv_[i], in.data(), ih, iw, kernels::Activation::ReLU, out.data(), scr);
      kernels::max_pool2x2_ceil_f32(out.data(), c[i], oh, ow, pooled.data());
    }
    keep(cname, out);
    keep(pname, pooled);
    mem.release(m);
    return pooled;
  };
  nn::Tensor pool1 = conv_pool(0, x, h, w, sh.conv1, sw.conv1, sh.pool1, sw.pool1, "conv1", "pool1");  // (c1, pool1 h, w)
  nn::Tensor pool2 = conv_pool(1, pool1, sh.pool1, sw.pool1, sh.conv2, sw.conv2, sh.pool2, sw.pool2, "conv2", "pool2");  // (c2, pool2 h, w)
  nn::Tensor pool3 = conv_pool(2, pool2, sh.pool2, sw.pool2, sh.conv3, sw.conv3, sh.pool3, sw.pool3, "conv3", "pool3");  // (c3, pool3 h, w)
  nn::Tensor pool4 = conv_pool(3, pool3, sh.pool3, sw.pool3, sh.conv4, sw.conv4, sh.pool4, sw.pool4, "conv4", "pool4");  // (c4, pool4 h, w)

  nn::Tensor score_fr = mem.alloc_uninit({n, sh.conv5, sw.conv5});  // (n, h5, w5)
  {
    const std::size_t m = mem.mark();
    nn::Tensor conv5 = mem.alloc_uninit({c[4], sh.conv5, sw.conv5});  // (c5, h5, w5)
    float* scr = mem.alloc_floats(std::max(kernels::conv2d_scratch_floats(conv_[4], sh.pool4, sw.pool4),
                                     kernels::conv2d_scratch_floats(score_fr_, sh.conv5, sw.conv5)));
    if (!mem.planning()) {
      kernels::conv2d_f32(conv_[4], pool4.data(), sh.pool4, sw.pool4, kernels::Activation::ReLU, conv5.data(), scr);
      kernels::conv2d_f32(score_fr_, conv5.data(), sh.conv5, sw.conv5, kernels::Activation::None, score_fr.data(),
                          scr);
    }
    keep("conv5", conv5);
    keep("score_fr", score_fr);
    mem.release(m);
  }

  auto deconv = [&](const kernels::PackedDeconv2d& p, const nn::Tensor& in, int ih, int iw, int oh, int ow,
                    const char* name) {
    nn::Tensor out = mem.alloc_uninit({n, oh, ow});  // (n, oh, ow)
    const std::size_t m = mem.mark();
    const std::size_t sf = kernels::deconv2d_scratch_floats(p, ih, iw);
    float* scr = mem.alloc_floats(sf);
    if (!mem.planning()) kernels::deconv2d_f32(p, in.data(), ih, iw, out.data(), scr, sf);
    keep(name, out);
    mem.release(m);
    return out;
  };
  // score(pool) cropped at `off` to the size of `acc`, added into acc.
  auto skip = [&](const kernels::PackedConv2d& p, const nn::Tensor& pool, int ph, int pw, nn::Tensor& acc, int off,
                  const char* sname, const char* cname, const char* fname) {
    const std::size_t m = mem.mark();
    nn::Tensor sc = mem.alloc_uninit({n, ph, pw});  // (n, ph, pw)
    float* scr = mem.alloc_floats(kernels::conv2d_scratch_floats(p, ph, pw));
    const int ah = acc.h(), aw = acc.w();
    if (!mem.planning()) {
      kernels::conv2d_f32(p, pool.data(), ph, pw, kernels::Activation::None, sc.data(), scr);
      if (blobs) {
        keep(sname, sc);
        nn::Tensor crop = nn::Tensor::zeros({n, ah, aw});  // (n, ah, aw)
        for (int ci = 0; ci < n; ++ci)
          for (int y = 0; y < ah; ++y)
            std::memcpy(&crop.at(ci, y, 0), &sc.at(ci, y + off, off), sizeof(float) * aw);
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
    }
    mem.release(m);
  };

  nn::Tensor up2 = deconv(upscore2_, score_fr, sh.conv5, sw.conv5, sh.up2, sw.up2, "upscore2");  // (n, up2 h, w)
  skip(score_pool3_, pool3, sh.pool3, sw.pool3, up2, kCropPool3, "score_pool3", "score_pool3c", "fuse_pool3");
  nn::Tensor up3 = deconv(upscore_pool3_, up2, sh.up2, sw.up2, sh.up3, sw.up3, "upscore_pool3");  // (n, up3 h, w)
  skip(score_pool2_, pool2, sh.pool2, sw.pool2, up3, kCropPool2, "score_pool2", "score_pool2c", "fuse_pool2");
  return deconv(upscore_pool2_, up3, sh.up3, sw.up3, sh.up4, sw.up4, "upscore_pool2");
}

std::size_t BlurNet::plan_bytes(int H, int W) const {
  nn::ArenaPass mem;
  RgbImage none;
  const_cast<BlurNet*>(this)->forward(none, 0, 0, H, W, mem, nullptr);
  return mem.planned_bytes();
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
  nn::ArenaPass mem(arena_);
  nn::Tensor up = forward(img, 0, 0, H, W, mem, blobs);  // (n, Hu, Wu)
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
    nn::ArenaPass mem(arena_);
    nn::Tensor up = forward(img, t.y0, t.x0, t.h, t.w, mem, nullptr);  // (n, Hu, Wu)
    decode(up.data(), up.h(), up.w(), kCropOut + (t.cy0 - t.y0), kCropOut + (t.cx0 - t.x0), cfg_.u_classes,
           cfg_.v_classes, opt_.decode, t.ch, t.cw, out.blur, out.confidence, t.cy0, t.cx0);
    arena_.release(0);
  }
  return out;
}

std::unique_ptr<BlurModel> load_blur_model(const std::string& weights_h5, const BlurOptions& opt) {
  const nn::WeightStore ws = nn::WeightStore::load(weights_h5);
  return std::make_unique<BlurNet>(ws, opt);
}

}  // namespace ss::models
