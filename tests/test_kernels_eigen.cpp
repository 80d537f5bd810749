// Our convolution and all-pairs correlation against the independent Eigen
// references (tests/eigen_reference.h): first the references themselves on
// hand-computed cases, then our scalar reference (conv2d_f32_ref) and the
// optimized path of every ISA copy (both the direct and the Winograd forms)
// over a sweep of shapes: every kernel size the models use and others, strides
// 1-3, padding from none to wider than the kernel, channel counts off every
// tile width, 1-pixel to 40-pixel images.
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "kernels/conv2d.h"
#include "kernels/correlation.h"
#include "tests/eigen_reference.h"
#include "tests/test_kernels_util.h"

using namespace ss;
using namespace ss::kernels;
namespace eref = ss::test::eigen_ref;

namespace {

struct ConvCase {
  std::string name;
  Conv2dShape s;
  int H, W;
};

ConvCase conv_case(const std::string& name, int ic, int oc, int kh, int kw, int sh, int sw, int ph, int pw, int H,
                   int W) {
  return {name, Conv2dShape::of(ic, oc, kh, kw, sh, sw, ph, pw), H, W};
}

// Hand-picked shapes (the models' layers, Winograd-eligible ones of both
// forms, extremes), then 48 drawn from a fixed seed (raw mt19937 output, which
// the standard fixes, so every platform draws the same shapes).
std::vector<ConvCase> sweep_shapes() {
  std::vector<ConvCase> v = {
      conv_case("enc7x7s2", 3, 16, 7, 7, 2, 2, 3, 3, 37, 41),
      conv_case("c3x3", 64, 48, 3, 3, 1, 1, 1, 1, 13, 17),
      conv_case("c3x3p0", 24, 40, 3, 3, 1, 1, 0, 0, 9, 9),
      conv_case("c3x3s2", 17, 30, 3, 3, 2, 2, 1, 1, 9, 11),
      conv_case("pw1x1", 130, 33, 1, 1, 1, 1, 0, 0, 7, 9),
      conv_case("pw1x1s2", 32, 20, 1, 1, 2, 2, 0, 0, 10, 15),
      conv_case("gru1x5", 48, 20, 1, 5, 1, 1, 0, 2, 6, 40),
      conv_case("gru5x1", 48, 20, 5, 1, 1, 1, 2, 0, 40, 6),
      conv_case("wino1x5p1", 10, 16, 1, 5, 1, 1, 0, 1, 4, 20),
      conv_case("wino5x1p0", 10, 16, 5, 1, 1, 1, 0, 0, 21, 6),
      conv_case("wino3x3kblocks", 270, 12, 3, 3, 1, 1, 1, 1, 5, 7),
      conv_case("blur7x7p30", 3, 8, 7, 7, 1, 1, 30, 30, 4, 5),
      conv_case("pad_wider_than_kernel", 2, 3, 2, 3, 3, 2, 4, 5, 3, 4),
      conv_case("onepixel", 5, 7, 3, 3, 1, 1, 1, 1, 1, 1),
      conv_case("scalar", 1, 1, 1, 1, 1, 1, 0, 0, 1, 1),
      conv_case("row", 4, 5, 3, 3, 1, 1, 1, 1, 1, 70),
      conv_case("column", 4, 5, 3, 3, 1, 1, 1, 1, 70, 1),
      conv_case("kernel_is_image", 6, 9, 5, 4, 1, 1, 0, 0, 5, 4),
  };
  std::mt19937 rng(7151);
  auto pick = [&](int n) { return int(rng() % unsigned(n)); };
  const int ks[] = {1, 2, 3, 5, 7}, chans[] = {1, 2, 3, 8, 9, 16, 33}, outs[] = {1, 3, 8, 13, 17, 40};
  while (v.size() < 18 + 48) {
    const int kh = ks[pick(5)], kw = pick(3) ? kh : ks[pick(5)];
    const int sh = 1 + pick(3), sw = pick(2) ? sh : 1 + pick(3);
    const int ph = pick(kh + 2), pw = pick(kw + 2);  // 0 .. kernel + 1
    const int H = 1 + pick(23), W = 1 + pick(23);
    const Conv2dShape s = Conv2dShape::of(chans[pick(7)], outs[pick(6)], kh, kw, sh, sw, ph, pw);
    if (s.out_h(H) < 1 || s.out_w(W) < 1) continue;
    v.push_back({"drawn" + std::to_string(v.size()), s, H, W});
  }
  return v;
}

std::string describe(const ConvCase& c) {
  const Conv2dShape& s = c.s;
  return c.name + " (" + std::to_string(s.in_c) + "->" + std::to_string(s.out_c) + ", " + std::to_string(s.kh) + "x" +
         std::to_string(s.kw) + " s" + std::to_string(s.stride_h) + "," + std::to_string(s.stride_w) + " p" +
         std::to_string(s.pad_h) + "," + std::to_string(s.pad_w) + " on " + std::to_string(c.H) + "x" +
         std::to_string(c.W) + ")";
}

const Activation kActs[4] = {Activation::None, Activation::ReLU, Activation::Sigmoid, Activation::Tanh};

// |got - want| within the kernel's fp32 error. The Eigen reference is exact
// to ~1e-16 (double, rounded once), so the budget is all the kernel's: a sum
// of K = in_c*kh*kw products (plus the bias) accumulated in fp32 in whatever
// order the path takes (the direct loop in (c, ky, kx) order, K blocks of the
// GEMM with FMA, the Winograd transforms' few extra roundings per term) errs
// by at most ~K*eps*abs_sum and, the rounding errors being independent,
// typically ~sqrt(K)*eps*abs_sum; test::reduction_tol allows 4x that, plus 8
// ulps of the output and 1e-7 absolute for the fused sigmoid/tanh (the same
// bound the kernel tests use against conv2d_f32_ref).
int count_mismatches(const ConvCase& c, const std::string& what, const float* got, const eref::Conv2dResult& want,
                     int report = 3) {
  const std::size_t K = std::size_t(c.s.in_c) * c.s.kh * c.s.kw, P = std::size_t(c.s.out_h(c.H)) * c.s.out_w(c.W);
  int bad = 0;
  for (std::size_t i = 0; i < want.out.size(); ++i) {
    const float tol = test::reduction_tol(K, want.abs_sum[i], want.out[i]);
    if (std::fabs(got[i] - want.out[i]) <= tol) continue;  // false for NaN too
    if (bad++ < report)
      ADD_FAILURE() << describe(c) << " " << what << ": o=" << i / P << " p=" << i % P << " got " << got[i]
                    << ", Eigen " << want.out[i] << " (tol " << tol << ")";
  }
  return bad;
}

}  // namespace

// The references first: they are the ground truth below, so they are checked
// against values worked out by hand.
TEST(EigenReference, GemmOnStridedRowsIsHandComputed) {
  const float A[2 * 4] = {1, 2, 3, 99, 4, 5, 6, 99};       // (2 x 3), rows 4 apart
  const float B[3 * 3] = {1, 0, 99, 0, 1, 99, 2, -1, 99};  // (3 x 2), rows 3 apart
  const eref::MatrixXdR C = eref::gemm(A, 2, 3, 4, B, 2, 3);
  ASSERT_EQ(C.rows(), 2);
  ASSERT_EQ(C.cols(), 2);
  EXPECT_EQ(C(0, 0), 1 + 3 * 2);
  EXPECT_EQ(C(0, 1), 2 - 3);
  EXPECT_EQ(C(1, 0), 4 + 6 * 2);
  EXPECT_EQ(C(1, 1), 5 - 6);
}

TEST(EigenReference, ConvolutionIsHandComputed) {
  // Cross-correlation with padding and bias on a 3x3 ramp.
  const float in[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};  // (1,3,3)
  const float w[9] = {0, 1, 0, 1, 2, 1, 0, 1, 0};   // (1,1,3,3)
  const float b = 0.5f;
  eref::Conv2dResult r = eref::conv2d(Conv2dShape::of(1, 1, 3, 3, 1, 1, 1, 1), in, 3, 3, w, &b, Activation::None);
  ASSERT_EQ(r.out.size(), 9u);
  EXPECT_EQ(r.out[0], 2 * 1 + 2 + 4 + 0.5f);
  EXPECT_EQ(r.out[2], 2 * 3 + 2 + 6 + 0.5f);
  EXPECT_EQ(r.out[4], 2 * 5 + 2 + 4 + 6 + 8 + 0.5f);
  EXPECT_EQ(r.out[8], 2 * 9 + 6 + 8 + 0.5f);
  EXPECT_EQ(r.abs_sum[4], r.out[4]);  // all terms positive
  // Only the top-right tap set: out(y,x) = in(y-1, x+1) (a true convolution
  // would read in(y+1, x-1)).
  const float tr[9] = {0, 0, 1, 0, 0, 0, 0, 0, 0};
  r = eref::conv2d(Conv2dShape::of(1, 1, 3, 3, 1, 1, 1, 1), in, 3, 3, tr, nullptr, Activation::None);
  EXPECT_EQ(r.out[3], 2.f);
  EXPECT_EQ(r.out[4], 3.f);
  EXPECT_EQ(r.out[5], 0.f);  // in(0, 3): padding
  EXPECT_EQ(r.out[0], 0.f);
  // Two channels, stride 2 on both axes, OIHW order, ReLU: 1x1 weights
  // (o0: c0 - c1, o1: 0.5 c0), bias (-20, 0), 4x4 input -> 2x2.
  float in2[2 * 16];  // (2,4,4)
  for (int i = 0; i < 32; ++i) in2[i] = float(i);
  const float w2[4] = {1.f, -1.f, 0.5f, 0.f};
  const float b2[2] = {-20.f, 0.f};
  r = eref::conv2d(Conv2dShape::of(2, 2, 1, 1, 2, 2, 0, 0), in2, 4, 4, w2, b2, Activation::ReLU);
  ASSERT_EQ(r.out.size(), 8u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(r.out[i], 0.f);  // -16 - 20 < 0
  EXPECT_EQ(r.out[4], 0.f);
  EXPECT_EQ(r.out[5], 1.f);  // 0.5 * in(0, 2)
  EXPECT_EQ(r.out[6], 4.f);  // 0.5 * in(2, 0)
  EXPECT_EQ(r.out[7], 5.f);
  EXPECT_EQ(r.abs_sum[0], 0 + 16 + 20.f);
  // Stride 3, padding 2, 2x2 kernel on a 1x5 row: a 2x3 output whose taps
  // read rows 3y - 2 + ky, that is -2, -1 (y = 0) and 1, 2 (y = 1), none of
  // them inside the 1-row image: every output is the bias alone.
  const float row[5] = {1, 2, 3, 4, 5};
  const float w3[4] = {1, 1, 1, 1};
  const float b3 = 7.f;
  r = eref::conv2d(Conv2dShape::of(1, 1, 2, 2, 3, 3, 2, 2), row, 1, 5, w3, &b3, Activation::None);
  ASSERT_EQ(r.out.size(), std::size_t(Conv2dShape::of(1, 1, 2, 2, 3, 3, 2, 2).out_h(1) * 3));
  for (float o : r.out) EXPECT_EQ(o, 7.f);
  // Stride 2, padding 1, 2x2 kernel on the same row: Ho = 1, Wo = 3; the
  // output reads rows -1 (padding) and 0, columns 2x - 1 and 2x.
  r = eref::conv2d(Conv2dShape::of(1, 1, 2, 2, 2, 2, 1, 1), row, 1, 5, w3, nullptr, Activation::None);
  ASSERT_EQ(r.out.size(), 3u);
  EXPECT_EQ(r.out[0], 1.f);      // columns -1, 0
  EXPECT_EQ(r.out[1], 2 + 3.f);  // columns 1, 2
  EXPECT_EQ(r.out[2], 4 + 5.f);  // columns 3, 4
  // The activations, in double.
  const float zero = 0.f, one = 1.f;
  EXPECT_EQ(eref::conv2d(Conv2dShape::of(1, 1, 1, 1), &zero, 1, 1, &one, nullptr, Activation::Sigmoid).out[0], 0.5f);
  EXPECT_EQ(eref::conv2d(Conv2dShape::of(1, 1, 1, 1), &one, 1, 1, &one, nullptr, Activation::Tanh).out[0],
            float(std::tanh(1.0)));
}

// Our scalar reference, the ground truth of the other kernel tests, against
// Eigen over the whole sweep, every activation, with and without bias.
TEST(KernelsConvRefVsEigen, ScalarReferenceMatchesEigenOverTheSweep) {
  for (const ConvCase& c : sweep_shapes()) {
    const Conv2dShape& s = c.s;
    const std::size_t K = std::size_t(s.in_c) * s.kh * s.kw;
    auto in = test::random_buffer(std::size_t(s.in_c) * c.H * c.W, 11);
    auto w = test::random_buffer(K * s.out_c, 12);
    auto b = test::random_buffer(s.out_c, 13);
    std::vector<float> got(std::size_t(s.out_c) * s.out_h(c.H) * s.out_w(c.W));
    for (Activation act : kActs)
      for (int with_bias = 0; with_bias <= 1; ++with_bias) {
        const float* bias = with_bias ? b.data() : nullptr;
        const eref::Conv2dResult want = eref::conv2d(s, in.data(), c.H, c.W, w.data(), bias, act);
        conv2d_f32_ref(s, in.data(), c.H, c.W, w.data(), bias, act, got.data());
        const std::string what =
            "conv2d_f32_ref act=" + std::to_string(int(act)) + " bias=" + std::to_string(with_bias);
        ASSERT_EQ(count_mismatches(c, what, got.data(), want), 0);
      }
  }
}

class KernelsVsEigen : public ::testing::TestWithParam<Isa> {};

// The optimized path of one ISA copy against Eigen over the sweep: Auto
// (Winograd where eligible) and, where that differs, Direct; the activations
// and bias/no-bias spread over the shapes so that every shape runs ReLU and
// every combination runs on many shapes; on 1 and 2 threads by turns; the
// output goes into a channel slice of a larger tensor that must stay
// untouched around it.
TEST_P(KernelsVsEigen, ConvolutionMatchesEigenOverTheSweep) {
  SS_SCOPED_ISA_OR_SKIP(GetParam());
  const std::vector<ConvCase> shapes = sweep_shapes();
  int winograd_runs = 0;
  for (std::size_t ci = 0; ci < shapes.size(); ++ci) {
    const ConvCase& c = shapes[ci];
    const Conv2dShape& s = c.s;
    const std::size_t K = std::size_t(s.in_c) * s.kh * s.kw, P = std::size_t(s.out_h(c.H)) * s.out_w(c.W);
    auto in = test::random_buffer(std::size_t(s.in_c) * c.H * c.W, 21);
    auto w = test::random_buffer(K * s.out_c, 22);
    auto b = test::random_buffer(s.out_c, 23);
    test::ScopedThreads threads(1 + int(ci % 2));
    for (ConvAlgo algo : {ConvAlgo::Auto, ConvAlgo::Direct}) {
      if (algo == ConvAlgo::Direct && !conv2d_winograd_eligible(s)) continue;  // Auto was already direct
      const Activation acts[2] = {Activation::ReLU, kActs[(ci + int(algo)) % 4]};
      for (int ai = 0; ai < 2; ++ai) {
        const bool with_bias = (ci + ai) % 2 == 0;
        const float* bias = with_bias ? b.data() : nullptr;
        const eref::Conv2dResult want = eref::conv2d(s, in.data(), c.H, c.W, w.data(), bias, acts[ai]);
        ScopedConvAlgo scoped_algo(algo);
        const PackedConv2d pk = conv2d_pack(s, w.data(), bias);
        ASSERT_EQ(pk.isa, GetParam());
        winograd_runs += bool(pk.winograd);
        const std::size_t sf = conv2d_scratch_floats(pk, c.H, c.W);
        std::vector<float> scratch(sf + 16);
        const float sentinel = -777.f;
        // (out_c+2, Ho, Wo): the output is the channel slice [1, out_c+1).
        std::vector<float> big((std::size_t(s.out_c) + 2) * P, sentinel);
        conv2d_f32(pk, in.data(), c.H, c.W, acts[ai], big.data() + P, scratch.data(), sf);
        for (std::size_t i = 0; i < P; ++i) ASSERT_EQ(big[i], sentinel) << describe(c) << ": wrote before the slice";
        for (std::size_t i = (s.out_c + 1) * P; i < big.size(); ++i)
          ASSERT_EQ(big[i], sentinel) << describe(c) << ": wrote past the slice";
        const std::string what = std::string(isa_name(GetParam())) + (pk.winograd ? " winograd" : " direct") +
                                 " act=" + std::to_string(int(acts[ai])) + " bias=" + std::to_string(with_bias);
        ASSERT_EQ(count_mismatches(c, what, big.data() + P, want), 0);
      }
    }
  }
  EXPECT_GT(winograd_runs, 0) << "the sweep ran no Winograd form";
}

// The all-pairs correlation is one GEMM, f1^T f2 / sqrt(C) with f1, f2 as
// (C x HW) matrices: our scalar reference and the ISA copy against Eigen.
TEST_P(KernelsVsEigen, AllPairsCorrelationMatchesEigenGemm) {
  SS_SCOPED_ISA_OR_SKIP(GetParam());
  struct CorrCase {
    int C, H, W;
  };
  for (const CorrCase& cc : {CorrCase{1, 1, 1}, CorrCase{7, 3, 5}, CorrCase{64, 9, 13}, CorrCase{130, 4, 7},
                             CorrCase{256, 6, 8}, CorrCase{33, 1, 37}}) {
    const int C = cc.C, HW = cc.H * cc.W;
    auto f1 = test::random_buffer(std::size_t(C) * HW, 31);
    auto f2 = test::random_buffer(std::size_t(C) * HW, 32);
    const double scale = 1 / std::sqrt(double(C));
    const auto m1 = eref::rows_view(f1.data(), C, HW, HW).cast<double>();  // (C x HW)
    const auto m2 = eref::rows_view(f2.data(), C, HW, HW).cast<double>();
    const eref::MatrixXdR want = m1.transpose() * m2 * scale;
    const eref::MatrixXdR abs_sum = m1.cwiseAbs().transpose() * m2.cwiseAbs() * scale;
    std::vector<float> got(std::size_t(HW) * HW + 16), ref(got.size());
    corr_all_pairs_f32(f1.data(), f2.data(), C, cc.H, cc.W, got.data());
    corr_all_pairs_f32_ref(f1.data(), f2.data(), C, cc.H, cc.W, ref.data());
    int bad = 0;
    for (int p = 0; p < HW; ++p)
      for (int q = 0; q < HW; ++q) {
        // As for the convolution, plus the 1/sqrt(C) scale: one more rounding per term.
        const float tol = test::reduction_tol(std::size_t(C) + 1, float(abs_sum(p, q)), float(want(p, q)));
        auto check = [&](const char* name, float v) {
          if (!(std::fabs(v - float(want(p, q))) <= tol) && bad++ < 3)
            ADD_FAILURE() << name << " C=" << C << " " << cc.H << "x" << cc.W << " corr[" << p << "][" << q
                          << "] = " << v << ", Eigen " << want(p, q) << " (tol " << tol << ")";
        };
        check("optimized", got[std::size_t(p) * HW + q]);
        check("corr_all_pairs_f32_ref", ref[std::size_t(p) * HW + q]);
      }
    ASSERT_EQ(bad, 0);
  }
}

INSTANTIATE_TEST_SUITE_P(Isas, KernelsVsEigen, ::testing::ValuesIn(test::test_isas()),
                         [](const auto& info) { return std::string(isa_name(info.param)); });
