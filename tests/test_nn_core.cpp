#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "kernels/deconv2d.h"
#include "nn/arena.h"
#include "nn/layers.h"
#include "nn/tensor.h"
#include "nn/weights.h"
#include "test_env.h"
#include "test_kernels_util.h"

using namespace ss;
using namespace ss::nn;

TEST(Tensor, ChannelViewsShareStorageAndStayAligned) {
  Tensor t = Tensor::zeros({3, 5, 7});  // (3,5,7)
  EXPECT_EQ(reinterpret_cast<uintptr_t>(t.data()) % kTensorAlign, 0u);
  Tensor mid = t.channels(1, 2);  // (2,5,7)
  mid.at(0, 4, 6) = 42.f;
  EXPECT_EQ(t.at(1, 4, 6), 42.f);
  EXPECT_THROW(t.channels(2, 2), Error);
  EXPECT_THROW(t.reshaped({2, 5, 7}), Error);
  Tensor c = t.clone();
  c.at(1, 4, 6) = 0.f;
  EXPECT_EQ(t.at(1, 4, 6), 42.f);
}

TEST(Arena, BumpsAlignedAndRefusesToGrowPastItsPlan) {
  ArenaPlanner plan;
  plan.add({2, 3, 3});
  plan.add({1, 1, 1});
  Arena a;
  a.reserve(plan.bytes());
  Tensor x = a.alloc({2, 3, 3});  // (2,3,3)
  Tensor y = a.alloc({1, 1, 1});  // (1,1,1)
  EXPECT_EQ(reinterpret_cast<uintptr_t>(x.data()) % kTensorAlign, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(y.data()) % kTensorAlign, 0u);
  EXPECT_EQ(a.used(), plan.bytes());
  EXPECT_THROW(a.alloc({1, 1, 1}), Error);
  const size_t m = a.mark();
  a.release(0);
  EXPECT_NO_THROW(a.alloc({1, 1, 1}));
  EXPECT_EQ(a.high_water(), m);
}

// Phases released with mark()/release() reuse bytes: the plan is the
// high-water mark, and the arena laid out the same way fits it exactly.
TEST(Arena, PlannerCountsReleasedPhasesOnce) {
  ArenaPlanner plan;
  plan.add({4, 8, 8});  // persistent
  const size_t phase = plan.mark();
  plan.add({16, 8, 8});  // phase A
  plan.release(phase);
  plan.add({8, 8, 8});  // phase B, smaller than A
  plan.add({4, 8, 8});
  EXPECT_EQ(plan.bytes(), Arena::bytes_for({4, 8, 8}) + Arena::bytes_for({16, 8, 8}));
  Arena a;
  a.reserve(plan.bytes());
  a.alloc({4, 8, 8});
  const size_t m = a.mark();
  Tensor pa = a.alloc({16, 8, 8});  // (16,8,8)
  a.release(m);
  Tensor pb = a.alloc({8, 8, 8});  // (8,8,8): starts where phase A did
  EXPECT_EQ(pb.data(), pa.data());
  EXPECT_NO_THROW(a.alloc({4, 8, 8}));
  EXPECT_EQ(a.high_water(), plan.bytes());
}

TEST(WeightStore, ValidateListsEveryMismatchInOneMessage) {
  std::map<std::string, WeightTensor> t;
  t["a.weight"] = {{2, 3}, "float32", std::vector<float>(6, 1.f)};
  t["b.bias"] = {{4}, "float32", {1.f, 0.f / 0.f, 2.f, 3.f}};
  t["extra"] = {{1}, "float32", {0.f}};
  WeightStore ws = WeightStore::from_tensors(t, {{"model", "raft"}, {"variant", "large"}});
  Manifest m = {{"a.weight", {3, 2}}, {"b.bias", {4}}, {"missing.weight", {1}}};
  try {
    ws.validate("raft", "small", m);
    FAIL() << "validate accepted a mismatching store";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
    EXPECT_NE(msg.find("variant is 'large', expected 'small'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("a.weight has shape (2,3), expected (3,2)"), std::string::npos) << msg;
    EXPECT_NE(msg.find("b.bias has 1 NaN/Inf"), std::string::npos) << msg;
    EXPECT_NE(msg.find("missing tensor missing.weight"), std::string::npos) << msg;
    EXPECT_NE(msg.find("extra tensor extra"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "must be one line";
  }
}

TEST(WeightStore, MissingAndNonHdf5FilesGetDistinctErrors) {
  try {
    WeightStore::load("/nonexistent/x.h5");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::InputMissing);
  }
  const std::string p = ss::test::scratch_dir("nn_core") + "/not_hdf5.h5";
  FILE* f = std::fopen(p.c_str(), "wb");
  std::fputs("definitely not hdf5", f);
  std::fclose(f);
  try {
    WeightStore::load(p);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
  }
}

// ---------------------------------------------------------------------------
// Layers (nn/layers.h) and the arena pattern every model follows (nn/arena.h)

namespace {

WeightTensor f32(std::vector<int64_t> shape, std::vector<float> values) {
  return {std::move(shape), "float32", std::move(values)};
}

std::vector<float> seeded(std::size_t n, unsigned seed) {
  std::vector<float> v = test::random_buffer(n, seed);
  v.resize(n);  // exactly the tensor, without the SIMD slack
  return v;
}

}  // namespace

TEST(NnLayers, Deconv2dListsLoadsAndRunsItsWeight) {
  const kernels::Deconv2dShape s{3, 2, 4, 2};
  Deconv2d d("up", s);
  Manifest m;
  d.manifest(m);
  ASSERT_EQ(m.size(), 1u);  // no bias: the FCN's deconvolutions have none
  EXPECT_EQ(m[0].name, "up.weight");
  EXPECT_EQ(m[0].shape, (std::vector<int64_t>{3, 2, 4, 4}));  // (in_c, out_c, k, k)
  const int H = 5, W = 7;
  const std::vector<float> w = seeded(3 * 2 * 16, 1), in = test::random_buffer(3 * H * W, 2);
  std::vector<float> ref(std::size_t(2) * d.out_h(H) * d.out_w(W)), got(ref.size());  // (2, 12, 16)
  EXPECT_THROW(d.forward(in.data(), H, W, got.data(), {}), Error);  // before load()
  const WeightStore ws = WeightStore::from_tensors({{"up.weight", f32({3, 2, 4, 4}, w)}}, {});
  d.load(ws);
  kernels::deconv2d_f32_ref(s, in.data(), H, W, w.data(), ref.data());
  std::vector<float> scratch(d.scratch_floats(H, W));
  d.forward(in.data(), H, W, got.data(), {scratch.data(), scratch.size()});
  for (std::size_t i = 0; i < ref.size(); ++i) ASSERT_NEAR(got[i], ref[i], 1e-5) << i;
  // The size travels with the block, so the kernel refuses one float less.
  EXPECT_THROW(d.forward(in.data(), H, W, got.data(), {scratch.data(), scratch.size() - 1}), Error);
  EXPECT_EQ(d.flops(H, W), 2.0 * 3 * 2 * 16 * H * W);
  // A file whose tensor does not fit the layer is the file's fault.
  Deconv2d smaller("up", {3, 2, 2, 2});
  try {
    smaller.load(ws);
    FAIL() << "a (3,2,4,4) weight loaded into a (3,2,2,2) layer";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
  }
}

// conv(s * x) = (s * w) conv x + b: scaling the input (the blur net's Caffe
// Scale layers) keeps the bias, scaling the output (RAFT's mask) does not.
TEST(NnLayers, Conv2dInputScaleKeepsTheBiasOutputScaleScalesIt) {
  const kernels::Conv2dShape s = kernels::Conv2dShape::of(2, 3, 3, 3, 1, 1, 1, 1);
  const int H = 6, W = 5;
  const std::vector<float> w = seeded(3 * 2 * 9, 3), b = {1.f, -2.f, 3.f};
  const std::vector<float> x = test::random_buffer(2 * H * W, 4);
  const WeightStore ws = WeightStore::from_tensors({{"c.weight", f32({3, 2, 3, 3}, w)}, {"c.bias", f32({3}, b)}}, {});
  Conv2d in_scaled("c", s), out_scaled("c", s);
  in_scaled.load_scaling_input(ws, 0.25f);
  out_scaled.load(ws, 0.25f);
  std::vector<float> x4(x.size()), want_in(3 * H * W), want_out(3 * H * W);
  for (std::size_t i = 0; i < x.size(); ++i) x4[i] = 0.25f * x[i];
  kernels::conv2d_f32_ref(s, x4.data(), H, W, w.data(), b.data(), kernels::Activation::None, want_in.data());
  kernels::conv2d_f32_ref(s, x.data(), H, W, w.data(), b.data(), kernels::Activation::None, want_out.data());
  std::vector<float> scratch(std::max(in_scaled.scratch_floats(H, W), out_scaled.scratch_floats(H, W)));
  std::vector<float> got_in(3 * H * W), got_out(3 * H * W);
  in_scaled.forward(x.data(), H, W, kernels::Activation::None, got_in.data(), {scratch.data(), scratch.size()});
  out_scaled.forward(x.data(), H, W, kernels::Activation::None, got_out.data(), {scratch.data(), scratch.size()});
  for (std::size_t i = 0; i < want_in.size(); ++i) {
    ASSERT_NEAR(got_in[i], want_in[i], 1e-5) << i;
    ASSERT_NEAR(got_out[i], 0.25f * want_out[i], 1e-5) << i;
  }
}

TEST(NnLayers, BumpRefusesToCarvePastItsBlock) {
  std::vector<float> block(100);
  Bump b{Scratch{block.data(), block.size()}};
  EXPECT_EQ(b.take(10), block.data());
  const Scratch rest = b.rest();
  EXPECT_EQ(rest.data, block.data() + padded_floats(10));
  EXPECT_EQ(rest.floats, block.size() - padded_floats(10));
  EXPECT_THROW(b.take(60), Error);  // 32 + 80 floats of a 100-float block
  Bump counting;  // no block: counts only
  EXPECT_EQ(counting.take(10), nullptr);
  EXPECT_EQ(counting.used, padded_floats(10));
  EXPECT_EQ(counting.rest().data, nullptr);
}

namespace {

struct TwoPhaseBufs {
  Tensor persistent;  // (2, 4, 4)
  Scratch scratch;    // 100 floats, released
  Tensor later;       // (1, 8, 8), in the scratch's bytes
};

TwoPhaseBufs two_phase_layout(ArenaPass& al) {
  TwoPhaseBufs b;
  b.persistent = al.alloc({2, 4, 4});
  const std::size_t m = al.mark();
  b.scratch = al.scratch(100);
  al.release(m);
  b.later = al.alloc({1, 8, 8});
  return b;
}

}  // namespace

// The models' pattern: one layout run on a planning pass sizes the arena,
// the same layout on a carving pass fills it exactly.
TEST(NnArena, PlannedBytesSizeTheSameLayoutExactly) {
  const std::size_t bytes = planned_bytes(two_phase_layout);
  EXPECT_EQ(bytes, Arena::bytes_for({2, 4, 4}) + std::max(Arena::bytes_for_floats(100), Arena::bytes_for({1, 8, 8})));
  Arena a;
  a.reserve(bytes);
  ArenaPass carving(a);
  const TwoPhaseBufs b = two_phase_layout(carving);
  EXPECT_EQ(b.scratch.floats, 100u);
  EXPECT_EQ(b.later.data(), b.scratch.data);  // the released phase's bytes
  EXPECT_EQ(a.high_water(), bytes);
  ArenaPass planning;
  const Scratch planned = planning.scratch(7);
  EXPECT_EQ(planned.data, nullptr);
  EXPECT_EQ(planned.floats, 7u);
}
