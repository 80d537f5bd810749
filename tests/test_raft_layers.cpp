// nn/layers on small random cases against direct formulas: BatchNorm folding
// against conv-then-BN, instance norm against its definition, fused convs
// against the separate ones, and the manifest / alias rules.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "models/raft_encoder.h"
#include "nn/layers.h"

using namespace ss;
using namespace ss::nn;
using ss::models::BottleneckBlock;
using ss::models::Encoder;
using ss::models::ResidualBlock;

namespace {

std::vector<float> randv(std::size_t n, std::mt19937& rng, float lo = -1.f, float hi = 1.f) {
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n);
  for (float& x : v) x = u(rng);
  return v;
}

WeightTensor wt(std::vector<int64_t> shape, std::vector<float> data) { return {std::move(shape), "float32", std::move(data)}; }

kernels::Conv2dShape shape3x3(int in_c, int out_c, int stride) {
  kernels::Conv2dShape s;
  s.in_c = in_c;
  s.out_c = out_c;
  s.kh = s.kw = 3;
  s.stride_h = s.stride_w = stride;
  s.pad_h = s.pad_w = 1;
  return s;
}

}  // namespace

TEST(RaftLayers, BatchNormFoldEqualsConvThenBatchNorm) {
  std::mt19937 rng(7);
  const int ci = 5, co = 6, H = 9, W = 11;
  const auto s = shape3x3(ci, co, 2);
  const auto w = randv(std::size_t(co) * ci * 9, rng), b = randv(co, rng);
  const auto g = randv(co, rng, 0.5f, 2.f), beta = randv(co, rng), mean = randv(co, rng);
  const auto var = randv(co, rng, 0.01f, 3.f);
  std::map<std::string, WeightTensor> t;
  t["c.weight"] = wt({co, ci, 3, 3}, w);
  t["c.bias"] = wt({co}, b);
  t["n.weight"] = wt({co}, g);
  t["n.bias"] = wt({co}, beta);
  t["n.running_mean"] = wt({co}, mean);
  t["n.running_var"] = wt({co}, var);
  const WeightStore ws = WeightStore::from_tensors(t, {});
  Conv2d conv("c", s, Norm::Batch, "n");
  conv.load(ws);
  const auto x = randv(std::size_t(ci) * H * W, rng);
  const int Ho = s.out_h(H), Wo = s.out_w(W);
  std::vector<float> ref(std::size_t(co) * Ho * Wo), got(ref.size() + 16);
  kernels::conv2d_f32_ref(s, x.data(), H, W, w.data(), b.data(), kernels::Activation::None, ref.data());
  for (int o = 0; o < co; ++o)  // torch eval BN: (y - mean) / sqrt(var + eps) * g + beta, then ReLU
    for (int i = 0; i < Ho * Wo; ++i) {
      float& y = ref[std::size_t(o) * Ho * Wo + i];
      y = std::max(0.f, float((y - mean[o]) / std::sqrt(double(var[o]) + 1e-5) * g[o] + beta[o]));
    }
  std::vector<float> scratch(conv.scratch_floats(H, W) + 16);
  conv.forward(x.data(), H, W, kernels::Activation::ReLU, got.data(), {scratch.data(), scratch.size()});
  for (std::size_t i = 0; i < ref.size(); ++i) EXPECT_NEAR(got[i], ref[i], 1e-5 * std::max(1.f, std::fabs(ref[i]))) << i;
}

TEST(RaftLayers, InstanceNormMatchesItsDefinition) {
  std::mt19937 rng(3);
  const int C = 3, H = 5, W = 7;
  for (bool relu : {false, true}) {
    auto x = randv(std::size_t(C) * H * W, rng, -4.f, 9.f);
    const auto orig = x;
    instance_norm_inplace(x.data(), C, H, W, relu);
    for (int c = 0; c < C; ++c) {
      double m = 0, v = 0;
      for (int i = 0; i < H * W; ++i) m += orig[c * H * W + i];
      m /= H * W;
      for (int i = 0; i < H * W; ++i) v += (orig[c * H * W + i] - m) * (orig[c * H * W + i] - m);
      v /= H * W;  // biased
      for (int i = 0; i < H * W; ++i) {
        double y = (orig[c * H * W + i] - m) / std::sqrt(v + 1e-5);
        if (relu) y = std::max(0.0, y);
        EXPECT_NEAR(x[c * H * W + i], y, 1e-5);
      }
    }
  }
}

TEST(RaftLayers, FusedConvEqualsTheSeparateOnes) {
  std::mt19937 rng(11);
  const int ci = 4, H = 6, W = 5;
  std::map<std::string, WeightTensor> t;
  t["z.weight"] = wt({3, ci, 3, 3}, randv(3 * ci * 9, rng));
  t["z.bias"] = wt({3}, randv(3, rng));
  t["r.weight"] = wt({2, ci, 3, 3}, randv(2 * ci * 9, rng));
  t["r.bias"] = wt({2}, randv(2, rng));
  const WeightStore ws = WeightStore::from_tensors(t, {});
  Conv2d z("z", shape3x3(ci, 3, 1)), r("r", shape3x3(ci, 2, 1));
  z.load(ws);
  r.load(ws);
  const Conv2d zr = Conv2d::fused({&z, &r}, ws);
  EXPECT_EQ(zr.shape().out_c, 5);
  const auto x = randv(std::size_t(ci) * H * W, rng);
  std::vector<float> sep(5 * H * W + 16), fus(5 * H * W + 16);
  std::vector<float> scratch(std::max(zr.scratch_floats(H, W), z.scratch_floats(H, W)) + 16);
  z.forward(x.data(), H, W, kernels::Activation::Sigmoid, sep.data(), {scratch.data(), scratch.size()});
  r.forward(x.data(), H, W, kernels::Activation::Sigmoid, sep.data() + 3 * H * W, {scratch.data(), scratch.size()});
  zr.forward(x.data(), H, W, kernels::Activation::Sigmoid, fus.data(), {scratch.data(), scratch.size()});
  for (int i = 0; i < 5 * H * W; ++i) EXPECT_NEAR(fus[i], sep[i], 1e-6) << i;
}

TEST(RaftLayers, ResidualBlockManifestListsTheSharedBatchNormTwice) {
  ResidualBlock blk("cnet.layer2.0", 64, 96, Norm::Batch, 2);
  Manifest with, without;
  blk.manifest(with, true);
  blk.manifest(without, false);
  const auto has = [](const Manifest& m, const std::string& n) {
    for (const auto& e : m)
      if (e.name == n) return true;
    return false;
  };
  EXPECT_TRUE(has(with, "cnet.layer2.0.downsample.1.running_var"));
  EXPECT_TRUE(has(with, "cnet.layer2.0.norm3.running_var"));
  EXPECT_FALSE(has(without, "cnet.layer2.0.norm3.running_var"));
  EXPECT_EQ(with.size(), without.size() + 4);
  // conv1, conv2 (3x3, weight+bias + 4 BN each) + downsample (1x1 + 4 BN) + norm3 alias
  EXPECT_EQ(with.size(), std::size_t(3 * 6 + 4));
  ResidualBlock same("fnet.layer1.0", 64, 64, Norm::Instance, 1);
  Manifest m;
  same.manifest(m);
  EXPECT_EQ(m.size(), 4u);  // instance norm has no parameters, stride 1 has no downsample
  EXPECT_THROW(ResidualBlock("x", 32, 64, Norm::None, 1), Error);
}

TEST(RaftLayers, DisagreeingBatchNormAliasesAreRejected) {
  std::mt19937 rng(5);
  const int co = 4, ci = 2;
  kernels::Conv2dShape s;
  s.in_c = ci;
  s.out_c = co;
  std::map<std::string, WeightTensor> t;
  t["d.0.weight"] = wt({co, ci, 1, 1}, randv(co * ci, rng));
  t["d.0.bias"] = wt({co}, randv(co, rng));
  for (const char* p : {"d.1", "norm3"}) {
    t[std::string(p) + ".weight"] = wt({co}, {1, 1, 1, 1});
    t[std::string(p) + ".bias"] = wt({co}, {0, 0, 0, 0});
    t[std::string(p) + ".running_mean"] = wt({co}, {0, 0, 0, 0});
    t[std::string(p) + ".running_var"] = wt({co}, {1, 1, 1, 1});
  }
  Conv2d ok("d.0", s, Norm::Batch, "d.1", {"norm3"});
  EXPECT_NO_THROW(ok.load(WeightStore::from_tensors(t, {})));
  t["norm3.running_var"].data[2] = 2.f;
  Conv2d bad("d.0", s, Norm::Batch, "d.1", {"norm3"});
  try {
    bad.load(WeightStore::from_tensors(t, {}));
    FAIL() << "accepted disagreeing BN copies";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
    EXPECT_NE(std::string(e.what()).find("norm3.running_var"), std::string::npos) << e.what();
  }
}
