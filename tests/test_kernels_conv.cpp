// conv2d: the reference against hand-computed cases, then the packed GEMM
// path of every ISA copy against the reference over every layer shape the
// models use plus edge shapes (1-pixel images, channel counts off the SIMD
// width, K > one block).
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <string>
#include <tuple>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "kernels/kernel_path.h"
#include "tests/test_kernels_util.h"

using namespace ss;
using namespace ss::kernels;

namespace {

Conv2dShape shape(int ic, int oc, int kh, int kw, int sh, int sw, int ph, int pw) {
  Conv2dShape s;
  s.in_c = ic, s.out_c = oc, s.kh = kh, s.kw = kw, s.stride_h = sh, s.stride_w = sw, s.pad_h = ph, s.pad_w = pw;
  return s;
}

}  // namespace

TEST(KernelsConvRef, HandComputedCrossCorrelationPaddingBias) {
  const float in[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};  // (1,3,3)
  const float w[9] = {0, 1, 0, 1, 2, 1, 0, 1, 0};   // (1,1,3,3)
  const float b = 0.5f;
  float out[9];  // (1,3,3)
  conv2d_f32_ref(shape(1, 1, 3, 3, 1, 1, 1, 1), in, 3, 3, w, &b, Activation::None, out);
  EXPECT_FLOAT_EQ(out[0], 2 * 1 + 2 + 4 + 0.5f);
  EXPECT_FLOAT_EQ(out[2], 2 * 3 + 2 + 6 + 0.5f);
  EXPECT_FLOAT_EQ(out[4], 2 * 5 + 2 + 4 + 6 + 8 + 0.5f);
  EXPECT_FLOAT_EQ(out[8], 2 * 9 + 6 + 8 + 0.5f);
  // Only the top-right tap set: cross-correlation reads in[y-1][x+1] (a true
  // convolution would read in[y+1][x-1]).
  const float tr[9] = {0, 0, 1, 0, 0, 0, 0, 0, 0};
  conv2d_f32_ref(shape(1, 1, 3, 3, 1, 1, 1, 1), in, 3, 3, tr, nullptr, Activation::None, out);
  EXPECT_FLOAT_EQ(out[3], 2.f);  // (1,0) <- in(0,1)
  EXPECT_FLOAT_EQ(out[4], 3.f);  // (1,1) <- in(0,2)
  EXPECT_FLOAT_EQ(out[5], 0.f);  // (1,2) <- in(0,3): padding
  EXPECT_FLOAT_EQ(out[0], 0.f);
}

TEST(KernelsConvRef, StrideChannelsAndActivations) {
  float in[2 * 16];  // (2,4,4)
  for (int i = 0; i < 32; ++i) in[i] = float(i);
  const float w[2 * 2] = {1.f, -1.f, 0.5f, 0.f};  // (2,2,1,1)
  const float b[2] = {-20.f, 0.f};
  float out[2 * 4];  // (2,2,2)
  conv2d_f32_ref(shape(2, 2, 1, 1, 2, 2, 0, 0), in, 4, 4, w, b, Activation::ReLU, out);
  // o0 = in0 - in1 - 20 = -36 everywhere -> ReLU 0; o1 = 0.5*in0 at (0,0),(0,2),(2,0),(2,2).
  for (int i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(out[i], 0.f);
  EXPECT_FLOAT_EQ(out[4], 0.f);
  EXPECT_FLOAT_EQ(out[5], 1.f);
  EXPECT_FLOAT_EQ(out[6], 4.f);
  EXPECT_FLOAT_EQ(out[7], 5.f);
  const float one = 1.f, zero = 0.f;
  float o;
  conv2d_f32_ref(shape(1, 1, 1, 1, 1, 1, 0, 0), &zero, 1, 1, &one, nullptr, Activation::Sigmoid, &o);
  EXPECT_FLOAT_EQ(o, 0.5f);
  conv2d_f32_ref(shape(1, 1, 1, 1, 1, 1, 0, 0), &one, 1, 1, &one, nullptr, Activation::Tanh, &o);
  EXPECT_FLOAT_EQ(o, std::tanh(1.f));
  // 7x7 with pad 30 on a 1x1 image: output 55x55, nonzero only where the
  // single pixel falls under the kernel: out(y,x) = 2*w(30-y, 30-x) for y,x in 24..30.
  std::vector<float> w7(49);
  for (int i = 0; i < 49; ++i) w7[i] = float(i + 1);
  std::vector<float> big(55 * 55);
  const float two = 2.f;
  conv2d_f32_ref(shape(1, 1, 7, 7, 1, 1, 30, 30), &two, 1, 1, w7.data(), nullptr, Activation::None, big.data());
  EXPECT_FLOAT_EQ(big[24 * 55 + 24], 2.f * 49.f);  // pixel under tap (6,6)
  EXPECT_FLOAT_EQ(big[30 * 55 + 30], 2.f * 1.f);   // pixel under tap (0,0)
  EXPECT_FLOAT_EQ(big[26 * 55 + 30], 2.f * 29.f);  // tap (4,0)
  EXPECT_FLOAT_EQ(big[23 * 55 + 27], 0.f);
  EXPECT_FLOAT_EQ(big[31 * 55 + 27], 0.f);
}

struct ConvCase {
  const char* name;
  int ic, oc, kh, kw, sh, sw, ph, pw, H, W;
};

class KernelsConvOpt : public ::testing::TestWithParam<std::tuple<ConvCase, Isa>> {};

TEST_P(KernelsConvOpt, MatchesReferenceIntoChannelSliceOnOneAndTwoThreads) {
  const ConvCase& c = std::get<0>(GetParam());
  SS_SCOPED_ISA_OR_SKIP(std::get<1>(GetParam()));
  const Conv2dShape s = shape(c.ic, c.oc, c.kh, c.kw, c.sh, c.sw, c.ph, c.pw);
  const int Ho = s.out_h(c.H), Wo = s.out_w(c.W);
  ASSERT_GT(Ho, 0);
  ASSERT_GT(Wo, 0);
  const std::size_t K = std::size_t(c.ic) * c.kh * c.kw, P = std::size_t(Ho) * Wo;
  auto in = test::random_buffer(std::size_t(c.ic) * c.H * c.W, 1);  // (ic,H,W)
  auto w = test::random_buffer(K * c.oc, 2);                          // (oc,ic,kh,kw)
  auto b = test::random_buffer(c.oc, 3);                              // (oc)
  // Sum of |terms| per output: the reference on absolute values.
  std::vector<float> ain(in.size()), aw(w.size()), ab(b.size());
  for (std::size_t i = 0; i < in.size(); ++i) ain[i] = std::fabs(in[i]);
  for (std::size_t i = 0; i < w.size(); ++i) aw[i] = std::fabs(w[i]);
  for (std::size_t i = 0; i < b.size(); ++i) ab[i] = std::fabs(b[i]);
  std::vector<float> abs_sum(c.oc * P);  // (oc,Ho,Wo)
  conv2d_f32_ref(s, ain.data(), c.H, c.W, aw.data(), ab.data(), Activation::None, abs_sum.data());

  const Activation acts[4] = {Activation::None, Activation::ReLU, Activation::Sigmoid, Activation::Tanh};
  // Both forms an eligible shape can take: Auto packs the Winograd form
  // (3x3 stride 1), Direct the im2col + GEMM form.
  for (const ss::kernels::ConvAlgo algo : {ss::kernels::ConvAlgo::Auto, ss::kernels::ConvAlgo::Direct})
  for (int threads = 1; threads <= 2; ++threads)
    for (int ai = 0; ai < 4; ++ai)
      for (int with_bias = 0; with_bias <= 1; ++with_bias) {
        if ((ai + with_bias + threads) % 2 && ai != 1) continue;  // a spread of combinations, ReLU always
        if (algo == ss::kernels::ConvAlgo::Direct && !ss::kernels::conv2d_winograd_eligible(s)) continue;
        test::ScopedThreads th(threads);
        const Activation act = acts[ai];
        ss::kernels::ScopedConvAlgo scoped_algo(algo);
        PackedConv2d pk = conv2d_pack(s, w.data(), with_bias ? b.data() : nullptr);
        ASSERT_EQ(pk.isa, std::get<1>(GetParam()));
        ASSERT_EQ(bool(pk.winograd), algo == ss::kernels::ConvAlgo::Auto && ss::kernels::conv2d_winograd_eligible(s))
            << c.name;
        std::vector<float> ref(c.oc * P);  // (oc,Ho,Wo)
        conv2d_f32_ref(s, in.data(), c.H, c.W, w.data(), with_bias ? b.data() : nullptr, act, ref.data());
        // Output into channels [2, 2+oc) of a larger tensor; the rest must stay untouched.
        const float sentinel = 12345.f;
        std::vector<float> big((c.oc + 4) * P + 16, sentinel);  // (oc+4,Ho,Wo)
        const std::size_t sf = conv2d_scratch_floats(pk, c.H, c.W);
        std::vector<float> scratch(sf + 64, sentinel);
        conv2d_f32(pk, in.data(), c.H, c.W, act, big.data() + 2 * P, scratch.data(), sf);
        for (std::size_t i = sf; i < sf + 64; ++i) ASSERT_EQ(scratch[i], sentinel) << "scratch overrun";
        for (std::size_t i = 0; i < 2 * P; ++i) ASSERT_EQ(big[i], sentinel) << "wrote before the slice";
        for (std::size_t i = (c.oc + 2) * P; i < big.size(); ++i) ASSERT_EQ(big[i], sentinel) << "wrote past the slice";
        const float* got = big.data() + 2 * P;
        int bad = 0;
        for (std::size_t i = 0; i < ref.size() && bad < 5; ++i) {
          // abs_sum includes |bias| even without one: a slightly looser bound, never tighter.
          const float tol = test::reduction_tol(K, abs_sum[i], ref[i]);
          if (!(std::fabs(got[i] - ref[i]) <= tol)) {
            ++bad;
            ADD_FAILURE() << c.name << (pk.winograd ? " winograd" : " direct") << " threads=" << threads << " act=" << ai << " bias=" << with_bias << " o="
                          << i / P << " p=" << i % P << " got " << got[i] << " ref " << ref[i] << " tol " << tol;
          }
        }
      }
}

INSTANTIATE_TEST_SUITE_P(
    Shapes, KernelsConvOpt,
    ::testing::Combine(::testing::Values(
        ConvCase{"enc7x7s2", 3, 16, 7, 7, 2, 2, 3, 3, 37, 53}, ConvCase{"c3x3", 64, 64, 3, 3, 1, 1, 1, 1, 13, 17},
        ConvCase{"c3x3s2_odd", 17, 130, 3, 3, 2, 2, 1, 1, 9, 11},
        ConvCase{"down1x1s2", 32, 48, 1, 1, 2, 2, 0, 0, 10, 15}, ConvCase{"pw130", 130, 33, 1, 1, 1, 1, 0, 0, 7, 9},
        ConvCase{"gru1x5", 96, 20, 1, 5, 1, 1, 0, 2, 6, 40}, ConvCase{"gru5x1", 96, 20, 5, 1, 1, 1, 2, 0, 40, 6},
        ConvCase{"blur7x7p30", 3, 8, 7, 7, 1, 1, 30, 30, 10, 12},
        ConvCase{"blur5x5", 16, 24, 5, 5, 1, 1, 0, 0, 12, 14}, ConvCase{"c3x3p0", 24, 40, 3, 3, 1, 1, 0, 0, 9, 9},
        ConvCase{"pw1024", 1024, 13, 1, 1, 1, 1, 0, 0, 5, 7},
        ConvCase{"kblocks3x3", 300, 12, 3, 3, 1, 1, 1, 1, 6, 7}, ConvCase{"onepixel", 5, 7, 3, 3, 1, 1, 1, 1, 1, 1},
        ConvCase{"scalar", 1, 1, 1, 1, 1, 1, 0, 0, 1, 1}, ConvCase{"row", 4, 5, 3, 3, 1, 1, 1, 1, 1, 70},
        ConvCase{"column", 4, 5, 3, 3, 1, 1, 1, 1, 70, 1}, ConvCase{"chunks", 8, 16, 3, 3, 1, 1, 1, 1, 64, 80},
        ConvCase{"oc1", 9, 1, 3, 3, 2, 2, 1, 1, 15, 16},
        // Output rows wider than a register tile: interior/border fast paths of the packing.
        ConvCase{"enc7x7s2_wide", 3, 20, 7, 7, 2, 2, 3, 3, 21, 150},
        ConvCase{"c3x3s2_wide", 16, 24, 3, 3, 2, 2, 1, 1, 9, 140},
        ConvCase{"gru1x5_wide", 40, 13, 1, 5, 1, 1, 0, 2, 3, 130},
        ConvCase{"c3x3_wide", 10, 14, 3, 3, 1, 1, 1, 1, 4, 97}, ConvCase{"pw_wide", 20, 14, 1, 1, 1, 1, 0, 0, 3, 100},
        // Winograd F(2x2,3x3): odd output sizes (partial 2x2 tiles), chunks
        // that start mid tile row, several K blocks, RAFT's GRU width.
        ConvCase{"wino_odd", 9, 13, 3, 3, 1, 1, 1, 1, 11, 37}, ConvCase{"wino_p0_odd", 16, 8, 3, 3, 1, 1, 0, 0, 14, 21},
        ConvCase{"wino_kblocks", 270, 20, 3, 3, 1, 1, 1, 1, 7, 9},
        ConvCase{"wino_gru", 242, 192, 3, 3, 1, 1, 1, 1, 12, 16},
        // F(2,5): odd lengths along the kernel, pads 0 and 1, RAFT-large's z|r width.
        ConvCase{"wino1x5_odd", 12, 9, 1, 5, 1, 1, 0, 2, 5, 31}, ConvCase{"wino5x1_odd", 12, 9, 5, 1, 1, 1, 2, 0, 31, 5},
        ConvCase{"wino1x5_p1", 10, 16, 1, 5, 1, 1, 0, 1, 4, 20}, ConvCase{"wino5x1_p0", 10, 16, 5, 1, 1, 1, 0, 0, 21, 6},
        ConvCase{"wino1x5_sepgru", 384, 256, 1, 5, 1, 1, 0, 2, 6, 17}),
                       ::testing::ValuesIn(test::test_isas())),
    [](const auto& info) {
      return std::string(std::get<0>(info.param).name) + test::isa_suffix(std::get<1>(info.param));
    });

class KernelsConvIsa : public ::testing::TestWithParam<Isa> {};

// The fused activations on their own: a 1x1 identity convolution over values
// spanning every branch of each ISA's vector sigmoid/tanh (tiny, the
// |x| = 0.25 switch, saturation, overflow range, infinities, NaN) against std::.
TEST_P(KernelsConvIsa, FusedActivationsMatchStdFunctions) {
  SS_SCOPED_ISA_OR_SKIP(GetParam());
  std::vector<float> x = {0.f, -0.f, 1e-30f, -1e-8f, 1e-4f, 0.1f, -0.2499f, 0.25f, 0.2501f, -0.5f, 1.f, -3.f, 8.f,
                          -15.f, 20.f, 40.f, -60.f, 88.f, -90.f, 100.f, -200.f, INFINITY, -INFINITY};
  for (float v = -12.f; v <= 12.f; v += 0.0137f) x.push_back(v);
  const int N = int(x.size());
  x.resize(N + 16);
  const float one = 1.f;
  PackedConv2d pk = conv2d_pack(shape(1, 1, 1, 1, 1, 1, 0, 0), &one, nullptr);
  std::vector<float> scratch(conv2d_scratch_floats(pk, 1, N) + 16), out(N + 16);
  for (Activation act : {Activation::Sigmoid, Activation::Tanh, Activation::ReLU}) {
    conv2d_f32(pk, x.data(), 1, N, act, out.data(), scratch.data(), scratch.size());
    for (int i = 0; i < N; ++i) {
      const double want = act == Activation::Sigmoid ? 1.0 / (1.0 + std::exp(-double(x[i])))
                          : act == Activation::Tanh  ? std::tanh(double(x[i]))
                                                     : std::max(0.0, double(x[i]));
      if (std::isinf(want))
        EXPECT_EQ(out[i], want) << "act " << int(act) << " x=" << x[i];
      else
        EXPECT_NEAR(out[i], want, 4 * FLT_EPSILON * std::fabs(want) + 1.5e-7) << "act " << int(act) << " x=" << x[i];
    }
  }
  // NaN stays NaN through sigmoid and tanh, as in std::.
  std::vector<float> nan_in(16 + 16, NAN), nan_out(32);
  std::vector<float> s2(conv2d_scratch_floats(pk, 1, 16) + 16);
  for (Activation act : {Activation::Sigmoid, Activation::Tanh}) {
    conv2d_f32(pk, nan_in.data(), 1, 16, act, nan_out.data(), s2.data(), s2.size());
    for (int i = 0; i < 16; ++i) EXPECT_TRUE(std::isnan(nan_out[i])) << int(act);
  }
}

TEST(KernelsConv, ReferenceModeRunsTheReferenceAndBadSizesThrow) {
  const Conv2dShape s = shape(3, 5, 3, 3, 1, 1, 1, 1);
  auto in = test::random_buffer(3 * 6 * 7, 4);
  auto w = test::random_buffer(5 * 27, 5);
  PackedConv2d pk = conv2d_pack(s, w.data(), nullptr);
  std::vector<float> a(5 * 42), r(5 * 42);
  conv2d_f32_ref(s, in.data(), 6, 7, w.data(), nullptr, Activation::None, r.data());
  {
    ScopedKernelPath ref(KernelPath::Reference);
    conv2d_f32(pk, in.data(), 6, 7, Activation::None, a.data(), nullptr, 0);
  }
  EXPECT_EQ(a, r);
  const Conv2dShape s5 = shape(3, 5, 5, 5, 1, 1, 0, 0);
  auto w5 = test::random_buffer(5 * 75, 6);
  PackedConv2d p5 = conv2d_pack(s5, w5.data(), nullptr);
  std::vector<float> scratch(1024);
  EXPECT_THROW(conv2d_f32(p5, in.data(), 3, 3, Activation::None, a.data(), scratch.data(), scratch.size()), Error);
  EXPECT_THROW(conv2d_f32(pk, in.data(), 6, 7, Activation::None, a.data(), nullptr, 0), Error);
  EXPECT_THROW(conv2d_pack(shape(0, 5, 3, 3, 1, 1, 1, 1), w.data(), nullptr), Error);
}

// Every output is computed by one thread with the same blocking whatever the
// thread count, so results are bit-identical on 1 and 2 threads (runs are
// reproducible across OMP settings), on every ISA.
TEST_P(KernelsConvIsa, ResultsDoNotDependOnTheThreadCount) {
  SS_SCOPED_ISA_OR_SKIP(GetParam());
  const Conv2dShape s = shape(37, 29, 3, 3, 1, 1, 1, 1);
  const int H = 23, W = 71;
  auto in = test::random_buffer(37 * H * W, 31);
  auto w = test::random_buffer(29 * 37 * 9, 32);
  auto b = test::random_buffer(29, 33);
  PackedConv2d pk = conv2d_pack(s, w.data(), b.data());
  std::vector<float> scratch(conv2d_scratch_floats(pk, H, W) + 16);
  std::vector<float> o1(29 * H * W), o2(29 * H * W);  // (29,23,71) each
  {
    test::ScopedThreads th(1);
    conv2d_f32(pk, in.data(), H, W, Activation::Tanh, o1.data(), scratch.data(), scratch.size());
  }
  {
    test::ScopedThreads th(2);
    conv2d_f32(pk, in.data(), H, W, Activation::Tanh, o2.data(), scratch.data(), scratch.size());
  }
  EXPECT_EQ(o1, o2);
}

INSTANTIATE_TEST_SUITE_P(Isas, KernelsConvIsa, ::testing::ValuesIn(test::test_isas()),
                         [](const auto& info) { return std::string(isa_name(info.param)); });

// A pack is laid out for one ISA's tile; running it after the active ISA
// changed must fail loudly, not read the layout with another kernel.
TEST(KernelsConv, PackRecordsItsIsaAndRefusesAnother) {
  const std::vector<Isa> isas = supported_isas();
  if (isas.size() < 2) GTEST_SKIP() << "only one ISA runs on this CPU";
  const Conv2dShape s = shape(6, 13, 3, 3, 1, 1, 1, 1);
  auto in = test::random_buffer(6 * 5 * 9, 41);
  auto w = test::random_buffer(13 * 54, 42);
  std::vector<float> out(13 * 45);
  for (Isa packed_for : isas) {
    PackedConv2d pk;
    {
      ScopedIsa si(packed_for);
      pk = conv2d_pack(s, w.data(), nullptr);
    }
    EXPECT_EQ(pk.isa, packed_for);
    std::vector<float> scratch(conv2d_scratch_floats(pk, 5, 9) + 16);
    for (Isa run_on : isas) {
      ScopedIsa si(run_on);
      if (run_on == packed_for) {
        EXPECT_NO_THROW(conv2d_f32(pk, in.data(), 5, 9, Activation::None, out.data(), scratch.data(), scratch.size()));
        continue;
      }
      try {
        conv2d_f32(pk, in.data(), 5, 9, Activation::None, out.data(), scratch.data(), scratch.size());
        ADD_FAILURE() << "a " << isa_name(packed_for) << " pack ran under " << isa_name(run_on);
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(std::string("packed for ") + isa_name(packed_for)), std::string::npos)
            << e.what();
      }
      // The reference path reads the OIHW copy, so it runs from any pack.
      ScopedKernelPath ref(KernelPath::Reference);
      EXPECT_NO_THROW(conv2d_f32(pk, in.data(), 5, 9, Activation::None, out.data(), nullptr, 0));
    }
  }
}
