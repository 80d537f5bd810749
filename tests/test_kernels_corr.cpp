// RAFT correlation: the references against hand-computed cases and against
// each other (alternate == all-pairs by linearity), then the optimized paths
// of every ISA copy against the references at odd sizes, borders, NaN and
// far-outside coords.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>

#include "kernels/correlation.h"
#include "kernels/kernel_path.h"
#include "kernels/sampling.h"
#include "tests/test_kernels_util.h"

using namespace ss;
using namespace ss::kernels;

TEST(KernelsCorrRef, AllPairsHandComputed) {
  const float f1[4] = {1, 2, 3, 4};  // (C=2, H=1, W=2)
  const float f2[4] = {5, 6, 7, 8};  // (2,1,2)
  float corr[4];                     // (2,1,2)
  corr_all_pairs_f32_ref(f1, f2, 2, 1, 2, corr);
  const float s = std::sqrt(2.f);
  EXPECT_FLOAT_EQ(corr[0], (1 * 5 + 3 * 7) / s);
  EXPECT_FLOAT_EQ(corr[1], (1 * 6 + 3 * 8) / s);
  EXPECT_FLOAT_EQ(corr[2], (2 * 5 + 4 * 7) / s);
  EXPECT_FLOAT_EQ(corr[3], (2 * 6 + 4 * 8) / s);
}

TEST(KernelsCorrRef, LookupFirstGridIndexMovesXAndBordersReadZero) {
  // One source pixel (H1=W1=1) whose correlation plane is the linear ramp
  // v(y,x) = 100 y + x on 9x11 (level 0) and 4x5 (level 1, values 1000+...).
  const int h0 = 9, w0 = 11, h1 = 4, w1 = 5, r = 1, d = 3;
  std::vector<float> l0(h0 * w0), l1(h1 * w1);  // (1,9,11), (1,4,5)
  for (int y = 0; y < h0; ++y)
    for (int x = 0; x < w0; ++x) l0[y * w0 + x] = 100.f * y + x;
  for (int y = 0; y < h1; ++y)
    for (int x = 0; x < w1; ++x) l1[y * w1 + x] = 1000.f + 100.f * y + x;
  CorrPyramid pyr;
  pyr.levels = 2;
  pyr.data[0] = l0.data(), pyr.data[1] = l1.data();
  pyr.h[0] = h0, pyr.w[0] = w0, pyr.h[1] = h1, pyr.w[1] = w1;
  float coords[2] = {4.25f, 3.5f};  // (2,1,1): x then y
  float out[2 * d * d];             // (2*9,1,1)
  corr_lookup_f32_ref(pyr, 1, 1, coords, r, out);
  // Bilinear sampling reproduces a linear function exactly inside the plane.
  for (int i = 0; i < d; ++i)
    for (int j = 0; j < d; ++j) {
      EXPECT_NEAR(out[i * d + j], 100.f * (3.5f + j - r) + (4.25f + i - r), 1e-3f) << i << "," << j;
      EXPECT_NEAR(out[d * d + i * d + j], 1000.f + 100.f * (1.75f + j - r) + (2.125f + i - r), 1e-3f);
    }
  // x = -0.5: taps x=-1 (outside, zero) and x=0 with weight 0.5 each.
  coords[0] = 0.5f;  // level 0 sample i=0 is at x = -0.5
  coords[1] = 2.f;
  corr_lookup_f32_ref(pyr, 1, 1, coords, r, out);
  EXPECT_NEAR(out[0 * d + 1], 0.5f * (100.f * 2 + 0), 1e-4f);
  EXPECT_NEAR(out[1 * d + 1], 100.f * 2 + 0.5f, 1e-4f);
  // Exactly on the last column: full weight on it, nothing from outside.
  coords[0] = float(w0 - 1) - 1.f;  // i=2 samples x = w0-1
  corr_lookup_f32_ref(pyr, 1, 1, coords, r, out);
  EXPECT_NEAR(out[2 * d + 1], 100.f * 2 + (w0 - 1), 1e-4f);
  // Far outside and NaN read zero.
  coords[0] = 1e9f;
  corr_lookup_f32_ref(pyr, 1, 1, coords, r, out);
  for (int c = 0; c < 2 * d * d; ++c) EXPECT_EQ(out[c], 0.f);
  coords[0] = std::numeric_limits<float>::quiet_NaN();
  corr_lookup_f32_ref(pyr, 1, 1, coords, r, out);
  for (int c = 0; c < 2 * d * d; ++c) EXPECT_EQ(out[c], 0.f);
}

namespace {

struct Problem {
  int C, H, W, levels, radius;
  std::vector<float> f1, f2, coords;           // (C,H,W), (C,H,W), (2,H,W)
  std::vector<std::vector<float>> vol, feat;   // all-pairs pyramid, pooled f2 pyramid
  CorrPyramid pyr;
  FeaturePyramid fp;
};

// Coordinates: the pixel's own position plus flow in [-6,6], with some exact
// integers, border values, far-outside values and NaNs mixed in.
Problem make_problem(int C, int H, int W, int levels, int radius, unsigned seed) {
  Problem pb;
  pb.C = C, pb.H = H, pb.W = W, pb.levels = levels, pb.radius = radius;
  pb.f1 = test::random_buffer(std::size_t(C) * H * W, seed);
  pb.f2 = test::random_buffer(std::size_t(C) * H * W, seed + 1);
  auto flow = test::random_buffer(2 * H * W, seed + 2, -6.f, 6.f);
  const std::size_t HW = std::size_t(H) * W;
  pb.coords.resize(2 * HW + 16);
  for (std::size_t p = 0; p < HW; ++p) {
    float x = float(p % W) + flow[p], y = float(p / W) + flow[HW + p];
    switch (p % 11) {
      case 3: x = std::round(x), y = std::round(y); break;
      case 5: x = float(W - 1); break;
      case 7: x = -1.f, y = 0.f; break;
      case 8: y = 1e7f; break;
      case 9: if (p % 2) x = std::numeric_limits<float>::quiet_NaN(); break;
      default: break;
    }
    pb.coords[p] = x;
    pb.coords[HW + p] = y;
  }
  // All-pairs pyramid with the reference kernels.
  pb.vol.resize(levels);
  pb.vol[0].resize(HW * HW + 16);
  corr_all_pairs_f32_ref(pb.f1.data(), pb.f2.data(), C, H, W, pb.vol[0].data());
  pb.feat.resize(levels);
  pb.feat[0] = pb.f2;
  int h = H, w = W;
  pb.pyr.levels = pb.fp.levels = levels;
  for (int l = 0; l < levels; ++l) {
    if (l > 0) {
      pb.vol[l].resize(HW * (h / 2) * (w / 2) + 16);
      avg_pool2x2_f32_ref(pb.vol[l - 1].data(), int(HW), h, w, pb.vol[l].data());
      pb.feat[l].resize(std::size_t(C) * (h / 2) * (w / 2) + 16);
      avg_pool2x2_f32_ref(pb.feat[l - 1].data(), C, h, w, pb.feat[l].data());
      h /= 2, w /= 2;
    }
    pb.pyr.data[l] = pb.vol[l].data(), pb.pyr.h[l] = h, pb.pyr.w[l] = w;
    pb.fp.data[l] = pb.feat[l].data(), pb.fp.h[l] = h, pb.fp.w[l] = w;
  }
  return pb;
}

// Lookup tolerance. A sample position x + (i - r) is rounded to float, an
// absolute error of at most eps (|x| + r + 1); each bilinear weight moves by
// at most the x plus y error, so a sample of 4 taps (each |v| <= vmax) moves by
// 4 vmax (dx + dy). We allow twice that plus a few ulps of the arithmetic; the
// alternate path adds the C-long dot's own bound (abs_max = max sum|f1 f2|/sqrt C).
float lookup_tol(const Problem& pb, std::size_t p, bool alt, float vmax, float abs_max) {
  const std::size_t HW = std::size_t(pb.H) * pb.W;
  float cx = std::fabs(pb.coords[p]), cy = std::fabs(pb.coords[HW + p]);
  if (!std::isfinite(cx) || cx > 1e4f) cx = 0;
  if (!std::isfinite(cy) || cy > 1e4f) cy = 0;
  const float eps = 1.2e-7f;
  float tol = 8.f * vmax * eps * (cx + cy + 2.f * pb.radius + 4.f);
  if (alt) tol += test::reduction_tol(pb.C, abs_max, 0.f);
  return tol;
}

float max_abs(const std::vector<float>& v, std::size_t n) {
  float m = 0;
  for (std::size_t i = 0; i < n; ++i) m = std::max(m, std::fabs(v[i]));
  return m;
}

}  // namespace

TEST(KernelsCorrRef, AlternateEqualsAllPairsPyramidByLinearity) {
  Problem pb = make_problem(7, 9, 13, 3, 2, 10);
  const std::size_t HW = 9 * 13, nch = 3 * 25;
  std::vector<float> a(nch * HW), b(nch * HW);
  corr_lookup_f32_ref(pb.pyr, pb.H, pb.W, pb.coords.data(), pb.radius, a.data());
  corr_lookup_alt_f32_ref(pb.f1.data(), pb.C, pb.H, pb.W, pb.fp, pb.coords.data(), pb.radius, b.data());
  const float vmax = max_abs(pb.vol[0], HW * HW);
  for (std::size_t i = 0; i < a.size(); ++i)
    ASSERT_NEAR(a[i], b[i], lookup_tol(pb, i % HW, true, vmax, float(pb.C) / std::sqrt(float(pb.C))))
        << "channel " << i / HW << " pixel " << i % HW;
}

struct CorrCase {
  int C, H, W, levels, radius;
};

class KernelsCorrOpt : public ::testing::TestWithParam<std::tuple<CorrCase, Isa>> {};

TEST_P(KernelsCorrOpt, AllPairsAndBothLookupsMatchReferenceOnOneAndTwoThreads) {
  const CorrCase c = std::get<0>(GetParam());
  SS_SCOPED_ISA_OR_SKIP(std::get<1>(GetParam()));
  Problem pb = make_problem(c.C, c.H, c.W, c.levels, c.radius, 20 + c.C);
  const std::size_t HW = std::size_t(c.H) * c.W;
  const int d = 2 * c.radius + 1;
  const std::size_t nch = std::size_t(c.levels) * d * d;
  // |terms| sums of the all-pairs volume: the reference on absolute values.
  std::vector<float> a1(pb.f1.size()), a2(pb.f2.size()), abs_vol(HW * HW);
  for (std::size_t i = 0; i < a1.size(); ++i) a1[i] = std::fabs(pb.f1[i]), a2[i] = std::fabs(pb.f2[i]);
  corr_all_pairs_f32_ref(a1.data(), a2.data(), c.C, c.H, c.W, abs_vol.data());
  const float vmax = max_abs(pb.vol[0], HW * HW), abs_max = max_abs(abs_vol, HW * HW);
  std::vector<float> ref(nch * HW), ref_alt(nch * HW);
  corr_lookup_f32_ref(pb.pyr, c.H, c.W, pb.coords.data(), c.radius, ref.data());
  corr_lookup_alt_f32_ref(pb.f1.data(), c.C, c.H, c.W, pb.fp, pb.coords.data(), c.radius, ref_alt.data());
  for (int threads = 1; threads <= 2; ++threads) {
    test::ScopedThreads th(threads);
    std::vector<float> vol(HW * HW + 16, 777.f);
    corr_all_pairs_f32(pb.f1.data(), pb.f2.data(), c.C, c.H, c.W, vol.data());
    for (std::size_t i = 0; i < HW * HW; ++i)
      ASSERT_NEAR(vol[i], pb.vol[0][i], test::reduction_tol(c.C, abs_vol[i], pb.vol[0][i])) << "all-pairs " << i;
    for (std::size_t i = HW * HW; i < vol.size(); ++i) ASSERT_EQ(vol[i], 777.f) << "wrote past the volume";

    std::vector<float> out(nch * HW + 16, 777.f), alt(nch * HW + 16, 777.f);
    corr_lookup_f32(pb.pyr, c.H, c.W, pb.coords.data(), c.radius, out.data());
    const std::size_t sf = corr_lookup_alt_scratch_floats(c.C, c.H, c.W, c.radius);
    std::vector<float> scratch(sf + 64, 777.f);
    corr_lookup_alt_f32(pb.f1.data(), c.C, c.H, c.W, pb.fp, pb.coords.data(), c.radius, alt.data(), scratch.data());
    for (std::size_t i = sf; i < sf + 64; ++i) ASSERT_EQ(scratch[i], 777.f) << "scratch overrun";
    for (std::size_t i = 0; i < nch * HW; ++i) {
      ASSERT_NEAR(out[i], ref[i], lookup_tol(pb, i % HW, false, vmax, abs_max)) << "lookup ch " << i / HW << " px " << i % HW;
      ASSERT_NEAR(alt[i], ref_alt[i], lookup_tol(pb, i % HW, true, vmax, abs_max)) << "alt ch " << i / HW << " px " << i % HW;
    }
    for (std::size_t i = nch * HW; i < out.size(); ++i) ASSERT_TRUE(out[i] == 777.f && alt[i] == 777.f);
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, KernelsCorrOpt,
                         ::testing::Combine(::testing::Values(CorrCase{1, 1, 1, 1, 0}, CorrCase{3, 1, 7, 1, 1},
                                                              CorrCase{17, 7, 1, 1, 3}, CorrCase{17, 9, 13, 3, 3},
                                                              CorrCase{32, 16, 20, 4, 3}, CorrCase{130, 11, 15, 2, 4},
                                                              CorrCase{300, 6, 9, 2, 4}, CorrCase{8, 12, 40, 2, 7}),
                                            ::testing::ValuesIn(test::test_isas())),
                         [](const auto& info) {
                           const CorrCase& c = std::get<0>(info.param);
                           return "C" + std::to_string(c.C) + "_" + std::to_string(c.H) + "x" + std::to_string(c.W) +
                                  "_L" + std::to_string(c.levels) + "_r" + std::to_string(c.radius) +
                                  test::isa_suffix(std::get<1>(info.param));
                         });

TEST(KernelsCorr, ReferenceModeAndRadiusLimit) {
  Problem pb = make_problem(5, 4, 6, 2, 1, 40);
  const std::size_t HW = 24, nch = 2 * 9;
  std::vector<float> a(nch * HW), b(nch * HW);
  corr_lookup_f32_ref(pb.pyr, 4, 6, pb.coords.data(), 1, a.data());
  {
    ScopedKernelPath ref(KernelPath::Reference);
    corr_lookup_f32(pb.pyr, 4, 6, pb.coords.data(), 1, b.data());
  }
  EXPECT_EQ(a, b);
  std::vector<float> big(2 * 17 * 17 * HW);
  EXPECT_ANY_THROW(corr_lookup_f32(pb.pyr, 4, 6, pb.coords.data(), 8, big.data()));
  // An f2 pyramid bigger than the scratch was planned for is refused, not overrun.
  std::vector<float> scratch(corr_lookup_alt_scratch_floats(5, 4, 6, 1));
  FeaturePyramid wide = pb.fp;
  std::vector<float> f2big(5 * 8 * 12);
  wide.data[0] = f2big.data(), wide.h[0] = 8, wide.w[0] = 12;
  EXPECT_ANY_THROW(corr_lookup_alt_f32(pb.f1.data(), 5, 4, 6, wide, pb.coords.data(), 1, big.data(), scratch.data()));
  EXPECT_ANY_THROW(corr_lookup_alt_f32(pb.f1.data(), 5, 4, 6, pb.fp, pb.coords.data(), 1, big.data(), nullptr));
}
