#include <gtest/gtest.h>

#include <cstdint>

#include "core/error.h"
#include "nn/arena.h"
#include "nn/tensor.h"
#include "nn/weights.h"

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
  const std::string p = ::testing::TempDir() + "/not_hdf5.h5";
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
