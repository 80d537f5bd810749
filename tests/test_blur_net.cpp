// The C++ blur net against PyTorch (weights-tools/blurnet/make_fixtures.py:
// seeded random weights, float64 torch reference): every Caffe-specific
// step on its own, the logits, both decoders, tiling, bad input, bad weights,
// and the converted caffemodels.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "core/error.h"
#include "golden.h"
#include "kernels/deconv2d.h"
#include "kernels/kernel_path.h"
#include "kernels/sampling.h"
#include "models/blurnet.h"
#include "nn/weights.h"
#include "test_env.h"

namespace {

using ss::models::BlurNet;
using ss::test::GoldenFile;

std::string fixture(const std::string& f) { return ss::test::fixture_dir() + "/" + f; }

struct Fixture {
  ss::nn::WeightStore ws = ss::nn::WeightStore::load(fixture("blurnet_random_weights.h5"));
  GoldenFile g = GoldenFile::load(fixture("blurnet_golden.h5"));
};

Fixture& fx() {
  static Fixture f;
  return f;
}

void expect_close(const ss::nn::Tensor& got, const ss::nn::Tensor& ref, double tol, const std::string& what) {
  const ss::test::Diff d = ss::test::compare(got, ref);
  EXPECT_LT(d.max_abs, tol) << what << ": max |diff| " << d.max_abs << " (ref max " << d.ref_max << ", "
                            << got.shape().str() << " vs " << ref.shape().str() << ")";
}

TEST(BlurNet, SizesAndMinimumSide) {
  // Every side from the minimum up gives valid crops (model.py --check does
  // the same sweep in Python); below it the net is empty.
  for (int s = 1; s < BlurNet::kMinSide; ++s) EXPECT_FALSE(ss::models::blurnet_sizes(s).valid) << s;
  for (int s = BlurNet::kMinSide; s <= 2048; ++s) ASSERT_TRUE(ss::models::blurnet_sizes(s).valid) << s;
  const auto a = ss::models::blurnet_sizes(45);
  const auto& blob = fx().g.get("a.pool3");
  EXPECT_EQ(a.pool3, blob.shape[1]);
  EXPECT_EQ(a.up4, fx().g.get("a.upscore_pool2").shape[1]);
}

TEST(BlurNet, CeilModePoolingOnGoldenBlobs) {
  // Caffe ceil mode on the torch conv outputs (odd sides: 45+54 = 99 rows).
  for (const char* l : {"1", "2", "3", "4"}) {
    const ss::nn::Tensor conv = fx().g.get(std::string("a.conv") + l).tensor();  // (c, h, w) torch conv output
    const ss::nn::Tensor pool = fx().g.get(std::string("a.pool") + l).tensor();  // (c, ceil(h/2), ceil(w/2))
    ss::nn::Tensor got = ss::nn::Tensor::zeros(pool.shape());  // (c, ceil(h/2), ceil(w/2))
    ASSERT_EQ(pool.h(), (conv.h() + 1) / 2);
    ss::kernels::max_pool2x2_ceil_f32(conv.data(), conv.c(), conv.h(), conv.w(), got.data());
    expect_close(got, pool, 1e-6, std::string("pool") + l);
  }
}

TEST(BlurNet, DeconvolutionsOnGoldenBlobs) {
  // Each Deconvolution layer on its own torch input, with the file's weights.
  struct L {
    const char *name, *in, *out;
    int k, s;
  };
  for (L l : {L{"upscore2", "a.score_fr", "a.upscore2", 4, 2}, L{"upscore_pool3", "a.fuse_pool3", "a.upscore_pool3", 4, 2},
              L{"upscore_pool2", "a.fuse_pool2", "a.upscore_pool2", 8, 4}}) {
    const ss::nn::Tensor in = fx().g.get(l.in).tensor(), ref = fx().g.get(l.out).tensor();  // (n, h, w) in, (n, (h-1)s+k, (w-1)s+k) ref
    ss::kernels::Deconv2dShape s{in.c(), ref.c(), l.k, l.s};
    const auto p = ss::kernels::deconv2d_pack(s, fx().ws.get(std::string(l.name) + ".weight").data.data());
    ss::nn::Tensor got = ss::nn::Tensor::zeros(ref.shape());  // (n, (h-1)s+k, (w-1)s+k)
    const std::size_t sf = ss::kernels::deconv2d_scratch_floats(p, in.h(), in.w());
    std::vector<float> scratch(sf);
    ss::kernels::deconv2d_f32(p, in.data(), in.h(), in.w(), got.data(), scratch.data(), sf);
    expect_close(got, ref, 1e-4, l.name);
  }
}

TEST(BlurNet, EveryBlobMatchesTorch) {
  BlurNet net(fx().ws, {});
  std::map<std::string, ss::nn::Tensor> blobs;
  const ss::nn::Tensor lg = net.logits(fx().g.get("a.rgb").rgb(), &blobs);  // (12, 45, 61)
  for (const char* b : {"conv1", "pool1", "conv2", "pool2", "conv3", "pool3", "conv4", "pool4", "conv5", "score_fr",
                        "upscore2", "score_pool3", "score_pool3c", "fuse_pool3", "upscore_pool3", "score_pool2",
                        "score_pool2c", "fuse_pool2", "upscore_pool2"}) {
    ASSERT_TRUE(blobs.count(b)) << b;
    const ss::nn::Tensor ref = fx().g.get(std::string("a.") + b).tensor();  // (C, h, w) of blob b
    // Relative to the blob's scale: conv1 values are O(100) (0-255 input).
    const ss::test::Diff d = ss::test::compare(blobs[b], ref);
    EXPECT_LT(d.max_abs, 1e-5 * (1 + d.ref_max)) << b << " max |diff| " << d.max_abs << " ref max " << d.ref_max;
  }
  expect_close(lg, fx().g.get("a.logits").tensor(), 1e-3, "logits a");
}

int count_argmax_mismatches(const ss::nn::Tensor& got, const ss::nn::Tensor& ref, int c0, int nc, int* ties) {
  int bad = 0;
  *ties = 0;
  for (int y = 0; y < ref.h(); ++y)
    for (int x = 0; x < ref.w(); ++x) {
      int ag = 0, ar = 0;
      for (int k = 1; k < nc; ++k) {
        if (got.at(c0 + k, y, x) > got.at(c0 + ag, y, x)) ag = k;
        if (ref.at(c0 + k, y, x) > ref.at(c0 + ar, y, x)) ar = k;
      }
      if (ag == ar) continue;
      // A tie: the two classes are within 1e-4 in the reference.
      if (std::fabs(ref.at(c0 + ag, y, x) - ref.at(c0 + ar, y, x)) < 1e-4)
        ++*ties;
      else
        ++bad;
    }
  return bad;
}

TEST(BlurNet, LogitsAndArgmaxMatchTorchOnOddSizes) {
  BlurNet net(fx().ws, {});
  const int nu = int(net.config().u_classes.size()), nv = int(net.config().v_classes.size());
  for (const char* k : {"a", "b"}) {
    const ss::nn::Tensor ref = fx().g.get(std::string(k) + ".logits").tensor();  // (12, H, W)
    const ss::nn::Tensor lg = net.logits(fx().g.get(std::string(k) + ".rgb").rgb());  // (12, H, W)
    expect_close(lg, ref, 1e-3, std::string("logits ") + k);
    const ss::test::Diff d = ss::test::compare(lg, ref);
    std::printf("logits %s %s: max |C++ - torch| %.3g, mean %.3g, max |logit| %.3g\n", k, lg.shape().str().c_str(),
                d.max_abs, d.mean_abs, d.ref_max);
    int ties = 0;
    EXPECT_EQ(count_argmax_mismatches(lg, ref, 0, nu, &ties), 0) << k << " u";
    EXPECT_EQ(count_argmax_mismatches(lg, ref, nu, nv, &ties), 0) << k << " v";
  }
}

TEST(BlurNet, ReferenceKernelPathGivesTheSameLogits) {
  BlurNet net(fx().ws, {});
  const auto img = fx().g.get("b.rgb").rgb();
  const ss::nn::Tensor opt = net.logits(img);  // (12, 70, 53)
  ss::kernels::ScopedKernelPath rp(ss::kernels::KernelPath::Reference);
  expect_close(net.logits(img), opt, 1e-3, "reference vs optimized");
}

TEST(BlurNet, DecodersMatchPython) {
  // labels.decode (torch, float64) vs the C++ decoder; modes: argmax value, subpixel window mean.
  for (auto mode : {ss::models::BlurDecode::Argmax, ss::models::BlurDecode::Subpixel}) {
    const std::string m = mode == ss::models::BlurDecode::Argmax ? "argmax" : "subpixel";
    BlurNet net(fx().ws, {mode, 0});
    for (const char* k : {"a", "b"}) {
      const ss::models::BlurField f = net.blur(fx().g.get(std::string(k) + ".rgb").rgb());
      expect_close(f.blur, fx().g.get(std::string(k) + ".blur_" + m).tensor(), 2e-3, m + " blur " + k);
      expect_close(f.confidence, fx().g.get(std::string(k) + ".conf_" + m).tensor(), 1e-3, m + " conf " + k);
      for (std::size_t i = 0; i < f.blur.plane(); ++i) ASSERT_GE(f.blur.data()[i], 0.f) << "kx < 0";
    }
  }
}

ss::RgbImage synthetic(int w, int h, unsigned seed) {
  ss::RgbImage img;
  img.width = w;
  img.height = h;
  img.rgb.resize(std::size_t(w) * h * 3);
  unsigned s = seed;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        s = s * 1664525u + 1013904223u;
        const double v = 128 + 90 * std::sin(0.11 * x * (c + 1) + 0.07 * y) + ((s >> 24) % 40) - 20;
        img.rgb[(std::size_t(y) * w + x) * 3 + c] = uint8_t(std::clamp(v, 0.0, 255.0));
      }
  return img;
}

TEST(BlurNet, TiledEqualsWholeFrame) {
  // Tiles keep the pooling lattice (origins on multiples of 16) and 64 px of
  // context, so every pixel must match the whole-frame result.
  const auto img = synthetic(397, 263, 5);
  BlurNet whole(fx().ws, {ss::models::BlurDecode::Subpixel, 0});
  const ss::models::BlurField a = whole.blur(img);
  for (int tile : {200, 256}) {
    BlurNet tiled(fx().ws, {ss::models::BlurDecode::Subpixel, tile});
    const ss::models::BlurField b = tiled.blur(img);
    expect_close(b.blur, a.blur, 1e-3, "tile " + std::to_string(tile));
    expect_close(b.confidence, a.confidence, 1e-4, "confidence, tile " + std::to_string(tile));
    // The point of tiling: a smaller arena.
    EXPECT_LT(tiled.arena_high_water(), whole.arena_high_water()) << tile;
  }
  BlurNet bad(fx().ws, {ss::models::BlurDecode::Subpixel, 100});
  try {
    bad.blur(img);
    ADD_FAILURE() << "tile 100 accepted";
  } catch (const ss::Error& e) {
    EXPECT_EQ(e.kind(), ss::ErrorKind::Usage);
  }
}

TEST(BlurNet, TooSmallOrEmptyImageIsBadInput) {
  BlurNet net(fx().ws, {});
  for (auto wh : {std::pair{10, 40}, std::pair{40, 10}, std::pair{0, 0}}) {
    ss::RgbImage img = synthetic(std::max(wh.first, 1), std::max(wh.second, 1), 1);
    img.width = wh.first;
    img.height = wh.second;
    if (wh.first == 0) img.rgb.clear();
    try {
      net.blur(img);
      ADD_FAILURE() << wh.first << "x" << wh.second << " accepted";
    } catch (const ss::Error& e) {
      EXPECT_EQ(e.kind(), ss::ErrorKind::BadInput) << e.what();
    }
  }
  EXPECT_NO_THROW(net.blur(synthetic(11, 11, 2)));
}

// Rewrites the fixture with one change, through the HDF5 C API.
std::string mutated(const std::string& name, void (*mutate)(hid_t)) {
  const std::string out = ss::test::cache_dir() + "/blurnet_mut_" + name + ".h5";
  {
    std::ifstream src(fixture("blurnet_random_weights.h5"), std::ios::binary);
    std::ofstream dst(out, std::ios::binary);
    dst << src.rdbuf();
  }
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  mutate(f);
  H5Fclose(f);
  return out;
}

ss::ErrorKind load_error(const std::string& path, std::string* msg) {
  try {
    ss::models::load_blur_model(path);
  } catch (const ss::Error& e) {
    *msg = e.what();
    return e.kind();
  }
  return ss::ErrorKind::Internal;
}

TEST(BlurNet, BadWeightFilesAreRefused) {
  std::string msg;
  EXPECT_EQ(load_error(ss::test::cache_dir() + "/no_such_blurnet.h5", &msg), ss::ErrorKind::InputMissing);
  const std::string drop = mutated("drop", [](hid_t f) { H5Ldelete(f, "upscore2.weight", H5P_DEFAULT); });
  EXPECT_EQ(load_error(drop, &msg), ss::ErrorKind::BadWeights);
  EXPECT_NE(msg.find("upscore2.weight"), std::string::npos) << msg;
  const std::string notable = mutated("notable", [](hid_t f) { H5Ldelete(f, "classes.v", H5P_DEFAULT); });
  EXPECT_EQ(load_error(notable, &msg), ss::ErrorKind::BadWeights);
  const std::string widths = mutated("widths", [](hid_t f) { H5Adelete(f, "widths"); });
  EXPECT_EQ(load_error(widths, &msg), ss::ErrorKind::BadWeights);
  // Truncated file.
  const std::string trunc = ss::test::cache_dir() + "/blurnet_truncated.h5";
  {
    std::ifstream src(fixture("blurnet_random_weights.h5"), std::ios::binary);
    std::string all((std::istreambuf_iterator<char>(src)), std::istreambuf_iterator<char>());
    std::ofstream(trunc, std::ios::binary) << all.substr(0, all.size() / 2);
  }
  EXPECT_EQ(load_error(trunc, &msg), ss::ErrorKind::BadWeights) << msg;
}

TEST(BlurNet, ConvertedCaffemodelsGiveTheFixtureLogits) {
  std::string why;
  if (ss::test::torch_python(&why).empty()) GTEST_SKIP() << "convert_caffe.py needs numpy + h5py: " << why;
  const ss::nn::Tensor ref = fx().g.get("a.logits").tensor();  // (12, 45, 61)
  for (const char* v : {"v2", "v1"}) {
    const std::string out = ss::test::cache_dir() + "/blurnet_from_" + v + ".h5";
    std::remove(out.c_str());
    const std::string cmd = "/usr/bin/python3 " + ss::test::source_dir() +
                            "/weights-tools/blurnet/convert_caffe.py " + fixture(std::string("blurnet_random_") + v +
                                                                                 ".caffemodel") +
                            " " + out + " --n-u 5 > /dev/null";
    ASSERT_EQ(ss::test::run_command(cmd), 0) << cmd;
    const ss::nn::WeightStore ws = ss::nn::WeightStore::load(out);
    EXPECT_EQ(ws.attr("source_format"), std::string("caffemodel-") + v);
    BlurNet net(ws, {});
    expect_close(net.logits(fx().g.get("a.rgb").rgb()), ref, 1e-3, std::string("caffemodel ") + v);
  }
  // A truncated caffemodel: one-line error, non-zero exit, no output.
  const std::string cut = ss::test::cache_dir() + "/blurnet_cut.caffemodel";
  {
    std::ifstream src(fixture("blurnet_random_v2.caffemodel"), std::ios::binary);
    std::string all((std::istreambuf_iterator<char>(src)), std::istreambuf_iterator<char>());
    std::ofstream(cut, std::ios::binary) << all.substr(0, all.size() - 1000);
  }
  const std::string out = ss::test::cache_dir() + "/blurnet_cut.h5";
  std::remove(out.c_str());
  EXPECT_NE(ss::test::run_command("/usr/bin/python3 " + ss::test::source_dir() +
                                  "/weights-tools/blurnet/convert_caffe.py " + cut + " " + out + " --n-u 5 2>/dev/null"),
            0);
  EXPECT_FALSE(ss::test::file_exists(out));
}

TEST(BlurNet, TrainCheckpointConvertsToTheSameNet) {
  // train.py keeps the skip scales folded into score_pool3/2; convert_ckpt.py
  // must unfold them so the Caffe-form C++ net computes what torch computed.
  std::string why;
  const std::string py = ss::test::torch_python(&why);
  if (py.empty()) GTEST_SKIP() << why;
  const std::string dir = ss::test::cache_dir() + "/blurnet_ckpt_roundtrip";
  const std::string cmd = py + " " + ss::test::source_dir() + "/weights-tools/blurnet/ckpt_roundtrip.py " + dir + " > /dev/null";
  ASSERT_EQ(ss::test::run_command(cmd), 0) << cmd;
  const GoldenFile g = GoldenFile::load(dir + "/ckpt_roundtrip_golden.h5");
  BlurNet net(ss::nn::WeightStore::load(dir + "/ckpt_roundtrip.h5"), {});
  expect_close(net.logits(g.get("rgb").rgb()), g.get("logits").tensor(), 1e-3, "converted checkpoint");
}

TEST(BlurNetTraining, ResumesBitExactAndContinuesFromShippedWeights) {
  // A session can end at any time: train.py stopped halfway and resumed must
  // equal the uninterrupted run (weights and Adam state, bit for bit), and a
  // run whose checkpoint folder is lost continues from the exported HDF5.
  // The script also checks that another seed changes the result, so the
  // comparison is able to fail.
  std::string why;
  const std::string py = ss::test::torch_python(&why);
  if (py.empty()) GTEST_SKIP() << why;
  if (ss::test::run_command(py + " -c 'import cv2' 2> /dev/null") != 0)
    GTEST_SKIP() << "needs python3-opencv for the training data (scripts/setup.sh installs it)";
  const std::string shared = ss::test::shared_dir();
  if (shared.empty() || !ss::test::file_exists(shared + "/data/images"))
    GTEST_SKIP() << "needs ../shared/data/images (the training photos)";
  const std::string cmd = "SHUTTERSCOPE_SHARED=" + shared + " OMP_WAIT_POLICY=PASSIVE " + py + " " +
                          ss::test::source_dir() + "/weights-tools/blurnet/train_resume_check.py " +
                          ss::test::cache_dir() + "/blurnet_train_resume";
  EXPECT_EQ(ss::test::run_command(cmd), 0) << cmd;
}

}  // namespace

// Gong's convention (donggong1/motion-flow-syn; docs/WEIGHTS.md, "Gong's v
// axis"): label (mu, mv) is rendered through mfuv2mo(-mv, mu), i.e. the
// orientation ori = atan(mu / -mv) moved into [0, 180) degrees, and
// motionBlurConv.cc draws a line along (dx, dy) = (sin ori, -cos ori) with
// dy counting image rows downwards. This is that rule, written from the
// formulas, as the reference the converted net must agree with.
std::pair<double, double> gong_rendered_direction(double mu, double mv) {
  const double u = -mv == 0 ? 1e-16 : -mv;  // mfuv2mo guards u = 0 the same way
  double ori = std::atan(mu / u) * 180 / M_PI;
  if (ori < 0) ori += 180;
  const double phi = std::fmod(ori, 180) / 180 * M_PI;
  return {std::sin(phi), -std::cos(phi)};
}

TEST(BlurNet, GongLabelsKeepTheirDirection) {
  // A caffemodel whose every pixel names one (u, v) class pair by Gong's
  // labels, converted by convert_caffe.py and decoded by the C++ net, must
  // give a K (y down) along the blur Gong's renderer drew for that label;
  // with --v-axis up (a net whose v counts upwards) the v classes mirror.
  // No torch here: the converter needs numpy + h5py, the fixture protobuf.
  if (ss::test::run_command("/usr/bin/python3 -c 'import numpy, h5py, google.protobuf' 2>/dev/null") != 0)
    GTEST_SKIP() << "needs /usr/bin/python3 with numpy, h5py and protobuf (scripts/setup.sh)";
  const std::string dir = ss::test::scratch_dir("blur_net");
  const std::string tools = ss::test::source_dir() + "/weights-tools/blurnet/";
  const ss::RgbImage img = synthetic(40, 36, 3);
  for (const auto& uv : std::vector<std::pair<int, int>>{{3, 2}, {2, -3}}) {  // both signs of v
    const std::string caffe = dir + "/gong.caffemodel";
    const std::string gen = "/usr/bin/python3 " + tools + "make_gong_label_fixture.py " + caffe + " " +
                            std::to_string(uv.first) + " " + std::to_string(uv.second);
    ASSERT_EQ(ss::test::run_command(gen), 0) << gen;
    const auto dir_ref = gong_rendered_direction(uv.first, uv.second);
    for (const char* axis : {"down", "up"}) {
      const std::string out = dir + "/gong_" + axis + ".h5";
      const std::string conv = "/usr/bin/python3 " + tools + "convert_caffe.py " + caffe + " " + out +
                               " --n-u 5 --v-axis " + axis + " > /dev/null";
      ASSERT_EQ(ss::test::run_command(conv), 0) << conv;
      const ss::nn::WeightStore ws = ss::nn::WeightStore::load(out);
      EXPECT_EQ(ws.attr("source_v_axis"), axis);
      BlurNet net(ws, {ss::models::BlurDecode::Subpixel, 0});
      const ss::models::BlurField f = net.blur(img);
      const std::size_t at = std::size_t(18) * 40 + 20;  // centre pixel
      const double kx = f.blur.data()[at], ky = f.blur.data()[f.blur.plane() + at];
      const std::string what = std::string("label (") + std::to_string(uv.first) + ", " +
                               std::to_string(uv.second) + "), --v-axis " + axis;
      if (std::string(axis) == "down") {
        EXPECT_NEAR(kx, uv.first, 1e-4) << what;
        EXPECT_NEAR(ky, uv.second, 1e-4) << what;
        // Parallel to Gong's rendered line (mod pi): the cross product vanishes.
        EXPECT_NEAR(kx * dir_ref.second - ky * dir_ref.first, 0.0, 1e-4 * std::hypot(kx, ky)) << what;
      } else {
        EXPECT_NEAR(kx, uv.first, 1e-4) << what;
        EXPECT_NEAR(ky, -uv.second, 1e-4) << what;
      }
    }
  }
}
