// Sampling, pooling, upsampling: references against hand-computed values and
// an independent brute-force formula, every ISA copy's optimized paths
// against references.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>

#include "kernels/kernel_path.h"
#include "kernels/sampling.h"
#include "tests/test_kernels_util.h"

using namespace ss;
using namespace ss::kernels;

namespace {
const float kNaN = std::numeric_limits<float>::quiet_NaN();

float sample1(const float* img, int H, int W, float x, float y) {
  float o;
  bilinear_sample_zeros_f32_ref(img, 1, H, W, &x, &y, 1, &o);
  return o;
}

// grid_sample(align_corners=True, zeros) as a sum of tent functions over every
// pixel: independent of the floor/weight bookkeeping of the kernels.
float tent_sample(const float* plane, int H, int W, float x, float y) {
  if (!std::isfinite(x) || !std::isfinite(y)) return 0.f;
  double v = 0;
  for (int j = 0; j < H; ++j)
    for (int i = 0; i < W; ++i)
      v += double(plane[j * W + i]) * std::max(0.0, 1.0 - std::fabs(double(x) - i)) *
           std::max(0.0, 1.0 - std::fabs(double(y) - j));
  return float(v);
}
}  // namespace

TEST(KernelsSamplingRef, BilinearZerosHandValuesAndEdges) {
  const float img[6] = {1, 2, 3, 4, 5, 6};  // (1,2,3)
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 0.f, 0.f), 1.f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 0.5f, 0.f), 1.5f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 2.f, 1.f), 6.f);      // exactly on the last pixel
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 2.5f, 1.f), 3.f);     // half the tap is outside
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, -0.5f, 0.f), 0.5f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, -1.f, 0.f), 0.f);     // tap at x=-1 only
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 1.f, 1.5f), 2.5f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 0.5f, 0.5f), 3.f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 3.f, 0.f), 0.f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, 1e9f, 0.f), 0.f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, -1e9f, -1e9f), 0.f);
  EXPECT_FLOAT_EQ(sample1(img, 2, 3, kNaN, 0.f), 0.f);
  const float one[1] = {7.f};  // W == 1 and H == 1
  EXPECT_FLOAT_EQ(sample1(one, 1, 1, 0.f, 0.f), 7.f);
  EXPECT_FLOAT_EQ(sample1(one, 1, 1, 0.25f, 0.f), 0.75f * 7.f);
  EXPECT_FLOAT_EQ(sample1(one, 1, 1, -0.25f, 0.5f), 0.75f * 0.5f * 7.f);
  // Against the tent-function formula over a grid of positions straddling
  // every border.
  auto im = test::random_buffer(5 * 7, 3);
  for (float y = -1.75f; y <= 5.5f; y += 0.37f)
    for (float x = -1.5f; x <= 7.5f; x += 0.29f)
      EXPECT_NEAR(sample1(im.data(), 5, 7, x, y), tent_sample(im.data(), 5, 7, x, y), 1e-6f) << x << "," << y;
}

TEST(KernelsSamplingRef, PoolingHandValues) {
  float in[15];  // (1,3,5)
  for (int i = 0; i < 15; ++i) in[i] = float(i);
  float avg[2];  // floor: (1,1,2)
  avg_pool2x2_f32_ref(in, 1, 3, 5, avg);
  EXPECT_FLOAT_EQ(avg[0], (0 + 1 + 5 + 6) / 4.f);
  EXPECT_FLOAT_EQ(avg[1], (2 + 3 + 7 + 8) / 4.f);
  float mx[6];  // ceil: (1,2,3), last row and column clipped
  max_pool2x2_ceil_f32_ref(in, 1, 3, 5, mx);
  EXPECT_FLOAT_EQ(mx[0], 6.f);
  EXPECT_FLOAT_EQ(mx[1], 8.f);
  EXPECT_FLOAT_EQ(mx[2], 9.f);   // window {4, 9}
  EXPECT_FLOAT_EQ(mx[3], 11.f);  // window {10, 11}
  EXPECT_FLOAT_EQ(mx[4], 13.f);
  EXPECT_FLOAT_EQ(mx[5], 14.f);  // window {14}
  const float neg[1] = {-3.f};
  float o;
  max_pool2x2_ceil_f32_ref(neg, 1, 1, 1, &o);
  EXPECT_FLOAT_EQ(o, -3.f);
}

TEST(KernelsSamplingRef, UpsampleAlignCornersHandValues) {
  const float in[4] = {0, 1, 2, 3};  // (1,2,2)
  float out[9];                      // (1,3,3)
  upsample_bilinear_ac_f32_ref(in, 1, 2, 2, 3, 3, 8.f, out);
  const float want[9] = {0, 0.5f, 1, 1, 1.5f, 2, 2, 2.5f, 3};
  for (int i = 0; i < 9; ++i) EXPECT_FLOAT_EQ(out[i], 8.f * want[i]);
  const float row[3] = {1, 2, 4};  // H == 1: every output row is the interpolated row
  float o2[4 * 5];
  upsample_bilinear_ac_f32_ref(row, 1, 1, 3, 4, 5, 1.f, o2);
  for (int y = 0; y < 4; ++y) {
    EXPECT_FLOAT_EQ(o2[y * 5 + 0], 1.f);
    EXPECT_FLOAT_EQ(o2[y * 5 + 1], 1.5f);
    EXPECT_FLOAT_EQ(o2[y * 5 + 3], 3.f);
    EXPECT_FLOAT_EQ(o2[y * 5 + 4], 4.f);
  }
  float o3[1];  // Ho == Wo == 1 samples the first pixel (PyTorch's ratio 0)
  upsample_bilinear_ac_f32_ref(in, 1, 2, 2, 1, 1, 2.f, o3);
  EXPECT_FLOAT_EQ(o3[0], 0.f);
}

TEST(KernelsSamplingRef, ConvexUpsampleLayoutAndSoftmax) {
  const int H = 2, W = 3;
  const std::size_t HW = H * W;
  std::vector<float> flow(2 * HW);  // (2,2,3)
  for (std::size_t i = 0; i < HW; ++i) flow[i] = float(i + 1), flow[HW + i] = -float(i + 1);
  std::vector<float> mask(576 * HW, 0.f);  // (576,2,3)
  std::vector<float> out(2 * 64 * HW);     // (2,16,24)
  // Uniform mask: every sub-pixel is 8 * the zero-padded 3x3 mean.
  convex_upsample8_f32_ref(flow.data(), mask.data(), H, W, out.data());
  const float mean00 = 8.f * (1 + 2 + 4 + 5) / 9.f;  // pixel (0,0): neighbours (0,0),(0,1),(1,0),(1,1)
  EXPECT_NEAR(out[0], mean00, 1e-5f);
  EXPECT_NEAR(out[7 * 24 + 7], mean00, 1e-5f);
  EXPECT_NEAR(out[64 * HW + 3 * 24 + 5], -mean00, 1e-5f);
  // Sub-pixel (sy=2, sx=5) of coarse pixel (1,2) picks neighbour k=0 (up-left)
  // through mask channel 0*64 + 2*8 + 5; sub-pixel (6,1) picks k=5 (right, outside: 0).
  const std::size_t px = 1 * W + 2;
  mask[(0 * 64 + 2 * 8 + 5) * HW + px] = 50.f;
  mask[(5 * 64 + 6 * 8 + 1) * HW + px] = 50.f;
  convex_upsample8_f32_ref(flow.data(), mask.data(), H, W, out.data());
  EXPECT_NEAR(out[(8 * 1 + 2) * 24 + 8 * 2 + 5], 8.f * flow[0 * W + 1], 1e-4f);
  EXPECT_NEAR(out[64 * HW + (8 * 1 + 2) * 24 + 8 * 2 + 5], -8.f * flow[0 * W + 1], 1e-4f);
  EXPECT_NEAR(out[(8 * 1 + 6) * 24 + 8 * 2 + 1], 0.f, 1e-4f);
}

struct SampCase {
  int C, H, W;
};
class KernelsSamplingOpt : public ::testing::TestWithParam<std::tuple<SampCase, Isa>> {};

TEST_P(KernelsSamplingOpt, AllMatchReferenceOnOneAndTwoThreads) {
  const SampCase c = std::get<0>(GetParam());
  SS_SCOPED_ISA_OR_SKIP(std::get<1>(GetParam()));
  const std::size_t HW = std::size_t(c.H) * c.W;
  auto img = test::random_buffer(c.C * HW, 7, -2.f, 2.f);  // (C,H,W)
  // Sample points over and beyond the image, with borders, NaN and far values.
  const int N = 3 * int(HW) + 37;
  auto xs = test::random_buffer(N, 8, -2.f, float(c.W) + 1.f), ys = test::random_buffer(N, 9, -2.f, float(c.H) + 1.f);
  for (int n = 0; n < N; n += 7) xs[n] = std::round(xs[n]);
  for (int n = 3; n < N; n += 13) ys[n] = float(c.H - 1);
  for (int n = 5; n < N; n += 17) xs[n] = -1.f;
  for (int n = 6; n < N; n += 19) xs[n] = kNaN;
  for (int n = 9; n < N; n += 23) ys[n] = 1e8f;
  const int Ho = 2 * c.H + 3, Wo = 3 * c.W + 1;
  std::vector<float> flow = test::random_buffer(2 * HW, 10, -3.f, 3.f);
  std::vector<float> mask = test::random_buffer(576 * HW, 11, -6.f, 6.f);

  std::vector<float> r_bs(c.C * N), r_avg(c.C * (c.H / 2) * (c.W / 2) + 1), r_max(c.C * ((c.H + 1) / 2) * ((c.W + 1) / 2));
  std::vector<float> r_up(c.C * Ho * Wo), r_cx(2 * 64 * HW);
  bilinear_sample_zeros_f32_ref(img.data(), c.C, c.H, c.W, xs.data(), ys.data(), N, r_bs.data());
  avg_pool2x2_f32_ref(img.data(), c.C, c.H, c.W, r_avg.data());
  max_pool2x2_ceil_f32_ref(img.data(), c.C, c.H, c.W, r_max.data());
  upsample_bilinear_ac_f32_ref(img.data(), c.C, c.H, c.W, Ho, Wo, 8.f, r_up.data());
  convex_upsample8_f32_ref(flow.data(), mask.data(), c.H, c.W, r_cx.data());
  for (int threads = 1; threads <= 2; ++threads) {
    test::ScopedThreads th(threads);
    const float guard = 555.f;
    auto run = [&](std::size_t n, auto fn) {
      std::vector<float> o(n + 16, guard);
      fn(o.data());
      for (std::size_t i = n; i < o.size(); ++i) EXPECT_EQ(o[i], guard) << "wrote past the output";
      o.resize(n);
      return o;
    };
    auto bs = run(r_bs.size(), [&](float* o) {
      bilinear_sample_zeros_f32(img.data(), c.C, c.H, c.W, xs.data(), ys.data(), N, o);
    });
    for (std::size_t i = 0; i < bs.size(); ++i)  // 4 weighted taps of |v| <= 2
      ASSERT_NEAR(bs[i], r_bs[i], 8 * 2.f * 1.2e-7f * (c.W + c.H + 4)) << "bilinear " << i;
    auto avg = run(c.C * (c.H / 2) * (c.W / 2), [&](float* o) { avg_pool2x2_f32(img.data(), c.C, c.H, c.W, o); });
    for (std::size_t i = 0; i < avg.size(); ++i) ASSERT_EQ(avg[i], r_avg[i]) << "avg pool is bit-exact, " << i;
    auto mx = run(r_max.size(), [&](float* o) { max_pool2x2_ceil_f32(img.data(), c.C, c.H, c.W, o); });
    for (std::size_t i = 0; i < mx.size(); ++i) ASSERT_EQ(mx[i], r_max[i]) << "max pool " << i;
    auto up = run(r_up.size(), [&](float* o) { upsample_bilinear_ac_f32(img.data(), c.C, c.H, c.W, Ho, Wo, 8.f, o); });
    for (std::size_t i = 0; i < up.size(); ++i) ASSERT_NEAR(up[i], r_up[i], 8.f * 2.f * 8 * 1.2e-7f) << "upsample " << i;
    auto cx = run(r_cx.size(), [&](float* o) { convex_upsample8_f32(flow.data(), mask.data(), c.H, c.W, o); });
    // |8 flow| <= 24; exp to a few ulp, then a 9-term convex combination.
    for (std::size_t i = 0; i < cx.size(); ++i) ASSERT_NEAR(cx[i], r_cx[i], 24.f * 16 * 1.2e-7f) << "convex " << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, KernelsSamplingOpt,
                         ::testing::Combine(::testing::Values(SampCase{1, 1, 1}, SampCase{3, 1, 17}, SampCase{2, 19, 1},
                                                              SampCase{17, 5, 7}, SampCase{3, 12, 33}, SampCase{2, 9, 70},
                                                              SampCase{4, 32, 48}, SampCase{1, 3, 100}),
                                            ::testing::ValuesIn(test::test_isas())),
                         [](const auto& info) {
                           const SampCase& c = std::get<0>(info.param);
                           return "C" + std::to_string(c.C) + "_" + std::to_string(c.H) + "x" + std::to_string(c.W) +
                                  test::isa_suffix(std::get<1>(info.param));
                         });

TEST(KernelsSamplingRef, SoftmaxPeakTiesWindowAndMass) {
  // 3 classes, 3 pixels in one row: a tie (first maximum wins), a peak at the
  // table's first class (window clipped), and a clear peak in the middle.
  const std::size_t plane = 3;
  const float s[9] = {1.f, 5.f, 0.f,   // class 0
                      3.f, 0.f, 4.f,   // class 1
                      3.f, 1.f, 0.f};  // class 2
  const float values[3] = {-2.f, 0.5f, 7.f};
  float v[3], m[3];
  softmax_peak_f32_ref(s, plane, 3, 1, 3, 3, values, 0, v, m, 3);
  const double e1 = std::exp(1.0), e3 = std::exp(3.0);
  EXPECT_EQ(v[0], 0.5f) << "first of equal maxima, as torch.argmax";
  EXPECT_NEAR(m[0], e3 / (e1 + 2 * e3), 1e-6);
  EXPECT_EQ(v[1], -2.f);
  EXPECT_EQ(v[2], 0.5f);
  EXPECT_NEAR(m[2], std::exp(4.0) / (2 + std::exp(4.0)), 1e-6);
  softmax_peak_f32_ref(s, plane, 3, 1, 3, 3, values, 1, v, m, 3);
  EXPECT_NEAR(v[0], (-2 * e1 + 0.5 * e3 + 7 * e3) / (e1 + 2 * e3), 1e-5);
  EXPECT_NEAR(m[0], 1.0, 1e-6) << "the window covers the whole 3-class table";
  const double e5 = std::exp(5.0);
  EXPECT_NEAR(v[1], (-2 * e5 + 0.5 * 1) / (e5 + 1), 1e-5) << "window clipped to classes 0..1";
  EXPECT_NEAR(m[1], (e5 + 1) / (e5 + 1 + std::exp(1.0)), 1e-6);
}

struct PeakCase {
  int classes, rows, cols;
};
class KernelsSoftmaxPeakOpt : public ::testing::TestWithParam<std::tuple<PeakCase, Isa>> {};

TEST_P(KernelsSoftmaxPeakOpt, MatchesReferenceOnOneAndTwoThreads) {
  const PeakCase c = std::get<0>(GetParam());
  SS_SCOPED_ISA_OR_SKIP(std::get<1>(GetParam()));
  // Scores inside a larger frame (row stride and plane stride > the block),
  // quantised to quarters so that equal maxima are common.
  const std::size_t row_stride = c.cols + 5, plane = row_stride * (c.rows + 2) + 3;
  auto scores = test::random_buffer(plane * c.classes, 21, -6.f, 6.f);
  for (auto& x : scores) x = std::round(x * 4.f) / 4.f;
  const float* block = scores.data() + row_stride + 2;
  std::vector<float> values(c.classes);
  for (int k = 0; k < c.classes; ++k) values[k] = float(k - c.classes / 2);
  const std::size_t out_stride = c.cols + 3, n = out_stride * c.rows;
  for (int window = 0; window <= 1; ++window) {
    std::vector<float> rv(n, 0.f), rm(n, 0.f);
    softmax_peak_f32_ref(block, plane, c.classes, c.rows, c.cols, row_stride, values.data(), window, rv.data(),
                         rm.data(), out_stride);
    for (int threads = 1; threads <= 2; ++threads) {
      test::ScopedThreads th(threads);
      const float guard = 555.f;
      std::vector<float> v(n + 16, guard), m(n + 16, guard);
      softmax_peak_f32(block, plane, c.classes, c.rows, c.cols, row_stride, values.data(), window, v.data(), m.data(),
                       out_stride);
      for (std::size_t i = n; i < n + 16; ++i) ASSERT_TRUE(v[i] == guard && m[i] == guard) << "wrote past the output";
      for (int r = 0; r < c.rows; ++r)
        for (int x = 0; x < c.cols; ++x) {
          const std::size_t i = r * out_stride + x;
          if (window == 0)
            ASSERT_EQ(v[i], rv[i]) << "argmax value, window 0, pixel " << r << "," << x;
          else  // a 3-term weighted mean of |values| <= classes/2
            ASSERT_NEAR(v[i], rv[i], 1e-5f * c.classes) << "window 1, pixel " << r << "," << x;
          ASSERT_NEAR(m[i], rm[i], 1e-5f * std::max(1.f, rm[i])) << "mass, window " << window << ", " << r << "," << x;
        }
      for (int r = 0; r < c.rows; ++r)  // the gaps between output rows are untouched
        for (std::size_t x = c.cols; x < out_stride; ++x) ASSERT_EQ(v[r * out_stride + x], guard);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Shapes, KernelsSoftmaxPeakOpt,
                         ::testing::Combine(::testing::Values(PeakCase{1, 1, 1}, PeakCase{2, 3, 7}, PeakCase{27, 4, 37},
                                                              PeakCase{53, 3, 64}, PeakCase{39, 2, 17},
                                                              PeakCase{73, 5, 100}),
                                            ::testing::ValuesIn(test::test_isas())),
                         [](const auto& info) {
                           const PeakCase& c = std::get<0>(info.param);
                           return "K" + std::to_string(c.classes) + "_" + std::to_string(c.rows) + "x" +
                                  std::to_string(c.cols) + test::isa_suffix(std::get<1>(info.param));
                         });

TEST(KernelsSampling, ReferenceModeRunsTheReference) {
  auto img = test::random_buffer(2 * 9 * 11, 12);
  std::vector<float> a(2 * 5 * 6), b(2 * 5 * 6);
  max_pool2x2_ceil_f32_ref(img.data(), 2, 9, 11, a.data());
  ScopedKernelPath ref(KernelPath::Reference);
  max_pool2x2_ceil_f32(img.data(), 2, 9, 11, b.data());
  EXPECT_EQ(a, b);
}
