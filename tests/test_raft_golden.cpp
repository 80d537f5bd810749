// RAFT against PyTorch, tensor by tensor, on the committed fixtures: seeded
// random weights (quantised, BatchNorm statistics randomised) run through
// torchvision's raft_small / raft_large by weights-tools/make_raft_fixtures.py,
// with every intermediate saved. No torch is needed here.
//
// Errors reached (this machine, AVX-512 build, 2 threads, 125x131 fixture,
// 4 iterations), max |ours - torch| / max(1, max |torch|), worst tensor over
// all names, over both kernel paths and both corr modes:
//   small: 4.2e-6 (net0); final flow max 3.9e-5..5.0e-5 px, mean 7.0e-6..7.5e-6 px
//   large: 1.05e-5 (net0); final flow max 1.6e-5..1.7e-5 px, mean 3.4e-6..3.5e-6 px
//   warm start (2 iters): small max 3.0e-5 px, large 1.3e-5 px
//   alternate vs all-pairs flow: small mean 4.6e-6 / max 2.7e-5 px, large 1.9e-6 / 1.0e-5 px
// The bounds below sit just above these (per variant).
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <iostream>
#include <map>
#include <set>

#include "core/error.h"
#include "kernels/kernel_path.h"
#include "models/raft.h"
#include "tests/golden.h"
#include "tests/test_env.h"

using namespace ss;
using ss::models::CorrMode;
using ss::models::Raft;

namespace {

struct Fixture {
  nn::WeightStore ws;
  test::GoldenFile g;
};

Fixture load_fixture(const std::string& variant) {
  const std::string d = test::fixture_dir();
  return {nn::WeightStore::load(d + "/raft_" + variant + "_random_weights.h5"),
          test::GoldenFile::load(d + "/raft_" + variant + "_random_golden.h5")};
}

// Per-tensor bound: |ours - torch| <= tol * max(1, max|torch|).
double tol_for(const std::string& variant) { return variant == "small" ? 1e-5 : 2e-5; }

struct Result {
  std::map<std::string, test::Diff> diffs;
};

Result run_traced(Raft& m, const test::GoldenFile& g, CorrMode mode) {
  Result r;
  m.options().corr = mode;
  nn::FnTrace trace([&](const std::string& name, const nn::Tensor& t, const nn::TraceMeta&) {
    if (g.has(name)) r.diffs[name] = test::compare(t, g.get(name).tensor());
  });
  m.set_trace(&trace);
  m.run(g.get("image1").rgb(), g.get("image2").rgb(), nullptr, int(g.attr_int("iters")));
  m.set_trace(nullptr);
  return r;
}

void check_all(const std::string& variant, kernels::KernelPath path, CorrMode mode) {
  Fixture f = load_fixture(variant);
  kernels::ScopedKernelPath kp(path);
  Raft m(f.ws);
  ASSERT_EQ(m.name(), "raft-" + variant);
  const Result r = run_traced(m, f.g, mode);
  // Every golden intermediate must have been produced (except the inputs, the
  // warm-start data checked separately, and the pyramid in alternate mode).
  std::set<std::string> expected;
  for (const std::string& n : f.g.names()) {
    if (n == "image1" || n == "image2" || n == "warm_init" || n == "flow_warm") continue;
    if (mode == CorrMode::Alternate && n.rfind("corr_level", 0) == 0) continue;
    expected.insert(n);
  }
  double worst = 0;
  std::string worst_name;
  for (const std::string& n : expected) {
    auto it = r.diffs.find(n);
    ASSERT_NE(it, r.diffs.end()) << "the model never produced " << n;
    const test::Diff& d = it->second;
    const double bound = tol_for(variant) * std::max(1.0, d.ref_max);
    EXPECT_LE(d.max_abs, bound) << variant << " " << n << ": max |d| " << d.max_abs << " mean " << d.mean_abs
                                << " (max |ref| " << d.ref_max << ")";
    const double rel = d.max_abs / std::max(1.0, d.ref_max);
    if (rel > worst) {
      worst = rel;
      worst_name = n;
    }
  }
  const test::Diff& fl = r.diffs.at("flow");
  std::cout << "[raft-" << variant << (path == kernels::KernelPath::Reference ? " reference" : " optimized")
            << (mode == CorrMode::Alternate ? " alternate" : " all-pairs") << "] worst tensor " << worst_name
            << " rel " << worst << "; flow max |d| " << fl.max_abs << " px, mean " << fl.mean_abs << " px\n";
  ::testing::Test::RecordProperty("worst_rel", std::to_string(worst));
  ::testing::Test::RecordProperty("flow_max_abs", std::to_string(fl.max_abs));
}

}  // namespace

TEST(RaftGolden, SmallOptimizedAllPairs) { check_all("small", kernels::KernelPath::Optimized, CorrMode::AllPairs); }
TEST(RaftGolden, SmallOptimizedAlternate) { check_all("small", kernels::KernelPath::Optimized, CorrMode::Alternate); }
TEST(RaftGolden, SmallReferenceAllPairs) { check_all("small", kernels::KernelPath::Reference, CorrMode::AllPairs); }
TEST(RaftGolden, SmallReferenceAlternate) { check_all("small", kernels::KernelPath::Reference, CorrMode::Alternate); }
TEST(RaftGolden, LargeOptimizedAllPairs) { check_all("large", kernels::KernelPath::Optimized, CorrMode::AllPairs); }
TEST(RaftGolden, LargeOptimizedAlternate) { check_all("large", kernels::KernelPath::Optimized, CorrMode::Alternate); }
TEST(RaftGolden, LargeReferenceAllPairs) { check_all("large", kernels::KernelPath::Reference, CorrMode::AllPairs); }
TEST(RaftGolden, LargeReferenceAlternate) { check_all("large", kernels::KernelPath::Reference, CorrMode::Alternate); }

// Warm start: coords1 = coords0 + warm_init for warm_iters iterations.
TEST(RaftGolden, WarmStartMatchesTorch) {
  for (const std::string variant : {"small", "large"}) {
    Fixture f = load_fixture(variant);
    Raft m(f.ws);
    m.options().corr = CorrMode::AllPairs;
    const nn::Tensor init = f.g.get("warm_init").tensor();  // (2, Hp/8, Wp/8)
    const nn::Tensor out = m.run(f.g.get("image1").rgb(), f.g.get("image2").rgb(), &init, int(f.g.attr_int("warm_iters")));  // (2, H, W)
    const test::Diff d = test::compare(out, f.g.get("flow_warm").tensor());
    EXPECT_LE(d.max_abs, tol_for(variant) * std::max(1.0, d.ref_max)) << variant << " warm start: max |d| " << d.max_abs;
    std::cout << "[raft-" << variant << " warm] flow max |d| " << d.max_abs << " px, mean " << d.mean_abs << " px\n";
  }
}

// Alternate correlation computes the pyramid lookups on the fly; by linearity
// of pooling the final flow must equal the all-pairs one.
TEST(RaftGolden, AlternateEqualsAllPairsOnFixture) {
  for (const std::string variant : {"small", "large"}) {
    Fixture f = load_fixture(variant);
    Raft m(f.ws);
    const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
    m.options().corr = CorrMode::AllPairs;
    const nn::Tensor all = m.run(a, b, nullptr, 4);  // (2, H, W)
    m.options().corr = CorrMode::Alternate;
    const nn::Tensor alt = m.run(a, b, nullptr, 4);  // (2, H, W)
    const test::Diff d = test::compare(alt, all);
    EXPECT_LE(d.mean_abs, 1e-4) << variant;
    EXPECT_LE(d.max_abs, 1e-3) << variant;
    std::cout << "[raft-" << variant << "] alternate vs all-pairs: mean |d| " << d.mean_abs << " px, max " << d.max_abs
              << " px\n";
  }
}

// Auto picks alternate exactly when the pyramid exceeds the budget, with the
// same flow either way.
TEST(RaftGolden, AutoCorrModeFollowsTheBudget) {
  Fixture f = load_fixture("small");
  Raft m(f.ws);
  const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
  const auto p = models::RaftPadding::for_size(a.height, a.width);
  const int h8 = (a.height + p.top + p.bottom) / 8, w8 = (a.width + p.left + p.right) / 8;
  std::size_t want = 0;  // sum over the 4 levels of (h8*w8) x (h8>>l) x (w8>>l) floats
  for (int l = 0; l < 4; ++l) want += std::size_t(h8) * w8 * (h8 >> l) * (w8 >> l) * 4;
  const std::size_t need = Raft::pyramid_bytes(h8, w8, 4);
  EXPECT_EQ(need, want);
  m.options().corr = CorrMode::Auto;
  m.options().corr_budget_bytes = need;
  EXPECT_EQ(m.corr_mode_for(a.height, a.width), CorrMode::AllPairs);
  m.options().corr_budget_bytes = need - 1;
  EXPECT_EQ(m.corr_mode_for(a.height, a.width), CorrMode::Alternate);
}

// The interface's full-resolution warm start: a constant flow (u, v) must
// become the constant low-res init (u/8, v/8).
TEST(RaftGolden, FullResWarmStartIsBoxDownsampled) {
  Fixture f = load_fixture("small");
  Raft m(f.ws);
  m.options().iterations = 2;
  const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
  nn::Tensor warm = nn::Tensor::zeros({2, a.height, a.width});  // (2, H, W)
  for (int y = 0; y < a.height; ++y)
    for (int x = 0; x < a.width; ++x) {
      warm.at(0, y, x) = 4.f;
      warm.at(1, y, x) = -2.f;
    }
  const models::RaftPadding p = models::RaftPadding::for_size(a.height, a.width);
  const int h8 = (a.height + p.top + p.bottom) / 8, w8 = (a.width + p.left + p.right) / 8;
  nn::Tensor low = nn::Tensor::zeros({2, h8, w8});  // (2, Hp/8, Wp/8)
  for (int y = 0; y < h8; ++y)
    for (int x = 0; x < w8; ++x) {
      low.at(0, y, x) = 0.5f;
      low.at(1, y, x) = -0.25f;
    }
  const nn::Tensor via_iface = m.flow(a, b, warm);  // (2, H, W)
  const nn::Tensor direct = m.run(a, b, &low, 2);  // (2, H, W)
  const test::Diff d = test::compare(via_iface, direct);
  EXPECT_EQ(d.max_abs, 0.0);
}

TEST(RaftGolden, PaddingIsTheAuthorsSintelMode) {
  const auto p = models::RaftPadding::for_size(436, 1024);  // Sintel: 436 -> 440
  EXPECT_EQ(p.top, 2);
  EXPECT_EQ(p.bottom, 2);
  EXPECT_EQ(p.left + p.right, 0);
  const auto q = models::RaftPadding::for_size(69, 94);  // 69 -> 72 (1 + 2), 94 -> 96 (1 + 1)
  EXPECT_EQ(q.top, 1);
  EXPECT_EQ(q.bottom, 2);
  EXPECT_EQ(q.left, 1);
  EXPECT_EQ(q.right, 1);
  for (const std::string v : {"small", "large"}) {
    const test::GoldenFile g = load_fixture(v).g;
    const auto r = models::RaftPadding::for_size(int(g.attr_int("height")), int(g.attr_int("width")));
    EXPECT_EQ(r.left, g.attr_int("pad_left"));
    EXPECT_EQ(r.right, g.attr_int("pad_right"));
    EXPECT_EQ(r.top, g.attr_int("pad_top"));
    EXPECT_EQ(r.bottom, g.attr_int("pad_bottom"));
  }
}

TEST(RaftModel, RejectsBadWeightsAndInputsWithOneLineErrors) {
  Fixture f = load_fixture("small");
  // A missing tensor and a wrong shape are both named in one message.
  std::map<std::string, nn::WeightTensor> t = f.ws.tensors();
  t.erase("update_block.gru.convq.bias");
  t["fnet.conv2.bias"].shape = {7};
  t["fnet.conv2.bias"].data.resize(7);
  const nn::WeightStore broken = nn::WeightStore::from_tensors(t, f.ws.attrs());
  try {
    Raft m(broken);
    FAIL() << "accepted a broken weight file";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
    EXPECT_NE(msg.find("missing tensor update_block.gru.convq.bias"), std::string::npos) << msg;
    EXPECT_NE(msg.find("fnet.conv2.bias has shape (7)"), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos);
  }
  // The small file declared as large: hundreds of mismatches, still one error.
  auto attrs = f.ws.attrs();
  attrs["variant"] = "large";
  attrs.erase("corr_radius");
  attrs.erase("hidden_dim");
  attrs.erase("context_dim");
  attrs.erase("fnet_dim");
  EXPECT_THROW(Raft(nn::WeightStore::from_tensors(f.ws.tensors(), attrs)), Error);
  // A corrupt hyper-parameter attribute fails loudly: it is not read as
  // "absent" (which would let the variant's value stand in for it).
  attrs = f.ws.attrs();
  attrs["corr_radius"] = "4x";
  try {
    Raft m(nn::WeightStore::from_tensors(f.ws.tensors(), attrs));
    FAIL() << "accepted corr_radius='4x'";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
    EXPECT_NE(std::string(e.what()).find("corr_radius='4x' is not an integer"), std::string::npos) << e.what();
  }
  attrs = f.ws.attrs();
  attrs["model"] = "blurnet";
  try {
    Raft m(nn::WeightStore::from_tensors(f.ws.tensors(), attrs));
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights);
    EXPECT_NE(std::string(e.what()).find("expected 'raft'"), std::string::npos) << e.what();
  }

  Raft m(f.ws);
  const auto a = f.g.get("image1").rgb();
  ss::RgbImage small;
  small.width = 15;
  small.height = 40;
  small.rgb.assign(15 * 40 * 3, 128);
  ss::RgbImage other = a;
  other.width = a.width - 1;
  other.rgb.resize(std::size_t(other.width) * other.height * 3);
  const auto kind_of = [](auto&& fn) {
    try {
      fn();
    } catch (const Error& e) {
      return e.kind();
    }
    return ErrorKind::Internal;
  };
  EXPECT_EQ(kind_of([&] { m.flow(a, other); }), ErrorKind::BadInput);
  EXPECT_EQ(kind_of([&] { m.flow(small, small); }), ErrorKind::BadInput);
  EXPECT_EQ(kind_of([&] { m.flow(a, a, nn::Tensor::zeros({2, 3, 3})); }), ErrorKind::BadInput);
}

// Changing resolution replans the arena; going back gives the same numbers.
TEST(RaftModel, ReplansPerResolutionAndStaysDeterministic) {
  Fixture f = load_fixture("small");
  Raft m(f.ws);
  m.options().iterations = 2;
  const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
  const nn::Tensor first = m.flow(a, b);  // (2, H, W)
  // A 40x33 crop of the same frames.
  ss::RgbImage ca, cb;
  ca.width = cb.width = 33;
  ca.height = cb.height = 40;
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 33 * 3; ++x) {
      ca.rgb.push_back(a.rgb[std::size_t(y) * a.width * 3 + x]);
      cb.rgb.push_back(b.rgb[std::size_t(y) * b.width * 3 + x]);
    }
  const nn::Tensor crop = m.flow(ca, cb);  // (2, 40, 33)
  EXPECT_EQ(crop.shape(), (nn::Shape{2, 40, 33}));
  const nn::Tensor again = m.flow(a, b);  // (2, H, W)
  EXPECT_EQ(test::compare(again, first).max_abs, 0.0);
}

// The update-phase buffers share their bytes with the encoders' activations
// (Raft::layout), so every frame pair overwrites them: a pair must give the
// same flow whatever pair ran before it at the same resolution.
TEST(RaftModel, FlowDoesNotDependOnThePreviousPair) {
  for (const std::string variant : {"small", "large"})
    for (const CorrMode mode : {CorrMode::AllPairs, CorrMode::Alternate}) {
      Fixture f = load_fixture(variant);
      Raft m(f.ws);
      m.options().iterations = 3;
      m.options().corr = mode;
      const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
      const nn::Tensor first = m.flow(a, b);  // (2, H, W)
      const nn::Tensor other = m.flow(b, a);  // (2, H, W), fills every buffer with other values
      EXPECT_GT(test::compare(other, first).max_abs, 0.0);
      const nn::Tensor again = m.flow(a, b);  // (2, H, W)
      EXPECT_EQ(test::compare(again, first).max_abs, 0.0) << variant << (mode == CorrMode::AllPairs ? " all-pairs" : " alternate");
    }
}

// A video's next pair starts with this pair's second image: its features are
// copied from fmap2 instead of being encoded again. That must give the flow a
// fresh model gives, bit for bit, and must not happen when one byte differs.
TEST(RaftModel, ConsecutivePairsReuseTheSecondImagesFeaturesExactly) {
  for (const std::string variant : {"small", "large"}) {
    Fixture f = load_fixture(variant);
    const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
    Raft fresh(f.ws);
    fresh.options().iterations = 2;
    const nn::Tensor ba = fresh.flow(b, a);  // (2, H, W)
    EXPECT_FALSE(fresh.reused_fmap1());
    Raft video(f.ws);
    video.options().iterations = 2;
    video.flow(a, b);
    const nn::Tensor reused = video.flow(b, a);  // (2, H, W), first image = the last pair's second
    EXPECT_TRUE(video.reused_fmap1()) << variant;
    EXPECT_EQ(test::compare(reused, ba).max_abs, 0.0) << variant;
    ss::RgbImage b1 = b;
    b1.rgb[b1.rgb.size() / 2] ^= 1;  // one byte off: not the same image
    video.flow(a, b);
    const nn::Tensor changed = video.flow(b1, a);
    EXPECT_FALSE(video.reused_fmap1()) << variant;
    EXPECT_EQ(test::compare(changed, fresh.flow(b1, a)).max_abs, 0.0) << variant;
  }
}

// The smallest accepted inputs leave the coarse pyramid levels empty (16 px ->
// a 2x2 grid -> levels 2x2, 1x1, none, none); those levels must read as zeros
// in both corr modes, never as garbage or NaN.
TEST(RaftModel, SmallestInputsGiveFiniteEqualFlowInBothCorrModes) {
  for (const std::string variant : {"small", "large"}) {
    Fixture f = load_fixture(variant);
    Raft m(f.ws);
    m.options().iterations = 3;
    const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
    for (const auto& [cw, ch] : {std::pair{16, 16}, std::pair{23, 17}}) {
      ss::RgbImage ca, cb;
      ca.width = cb.width = cw;
      ca.height = cb.height = ch;
      for (int y = 0; y < ch; ++y)
        for (int x = 0; x < cw * 3; ++x) {
          ca.rgb.push_back(a.rgb[std::size_t(y + 40) * a.width * 3 + 60 * 3 + x]);
          cb.rgb.push_back(b.rgb[std::size_t(y + 40) * b.width * 3 + 60 * 3 + x]);
        }
      m.options().corr = CorrMode::AllPairs;
      const nn::Tensor all = m.flow(ca, cb);  // (2, ch, cw)
      m.options().corr = CorrMode::Alternate;
      const nn::Tensor alt = m.flow(ca, cb);  // (2, ch, cw)
      ASSERT_EQ(all.shape(), (nn::Shape{2, ch, cw}));
      for (std::size_t i = 0; i < all.numel(); ++i) ASSERT_TRUE(std::isfinite(all.data()[i])) << variant;
      EXPECT_LE(test::compare(alt, all).max_abs, 1e-4) << variant << " " << cw << "x" << ch;
    }
  }
}

// The thread count changes only how work is split, not the result (within
// float reassociation; bit-identical with the kernels of 2026-12-12), so
// --threads never changes a measurement.
TEST(RaftModel, OneAndTwoThreadsAgree) {
  Fixture f = load_fixture("large");
  Raft m(f.ws);
  m.options().iterations = 4;
  const auto a = f.g.get("image1").rgb(), b = f.g.get("image2").rgb();
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const nn::Tensor one = m.flow(a, b);  // (2, H, W)
  omp_set_num_threads(2);
  const nn::Tensor two = m.flow(a, b);  // (2, H, W)
  omp_set_num_threads(saved);
  const test::Diff d = test::compare(two, one);
  std::cout << "[raft-large] 1 vs 2 threads: max |d| " << d.max_abs << " px\n";
  EXPECT_LE(d.max_abs, 1e-5);
}
