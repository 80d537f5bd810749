// The argument contract the convolution and the deconvolution share
// (kernels/conv2d.h, kernels/deconv2d.h): both check at their public entry,
// in both kernel paths, with the same error kinds: an input too small for
// the kernel is BadInput; an unpacked layer, too little scratch or a bad
// pack request is Internal.
#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "kernels/deconv2d.h"
#include "kernels/kernel_path.h"
#include "test_kernels_util.h"

namespace {

using ss::Error;
using ss::ErrorKind;
using ss::kernels::Activation;
using ss::kernels::Conv2dShape;
using ss::kernels::Deconv2dShape;
using ss::kernels::KernelPath;
using ss::kernels::ScopedKernelPath;

// The message of the last error error_of caught, for the failure report.
std::string g_last_error;

// The kind of ss::Error f throws, as its exit code; 0 when it throws none.
int error_of(const std::function<void()>& f) {
  g_last_error.clear();
  try {
    f();
  } catch (const Error& e) {
    g_last_error = e.what();
    return ss::exit_code(e.kind());
  }
  return 0;
}
constexpr int kNone = 0;
const int kBadInput = ss::exit_code(ErrorKind::BadInput), kInternal = ss::exit_code(ErrorKind::Internal);

// The scratch need is exact: it suffices, and one float less, or none, is
// refused (an Internal error, never a write past the end), as deconv2d_f32
// refuses it (BlurKernels.DeconvOptimizedNeedsExactlyItsScratch).
TEST(KernelsContract, ConvOptimizedNeedsExactlyItsScratch) {
  const Conv2dShape s = Conv2dShape::of(20, 24, 3, 3, 1, 1, 1, 1);
  const int H = 17, W = 29;
  const auto in = ss::test::random_buffer(std::size_t(20) * H * W, 1), w = ss::test::random_buffer(24 * 20 * 9, 2);
  for (ss::kernels::ConvAlgo algo : {ss::kernels::ConvAlgo::Auto, ss::kernels::ConvAlgo::Direct}) {
    ss::kernels::ScopedConvAlgo scoped(algo);
    const auto p = ss::kernels::conv2d_pack(s, w.data(), nullptr);
    const std::size_t need = ss::kernels::conv2d_scratch_floats(p, H, W);
    ASSERT_GT(need, 0u);
    std::vector<float> scratch(need), ref(std::size_t(24) * H * W), opt(ref.size());
    ss::kernels::conv2d_f32_ref(s, in.data(), H, W, w.data(), nullptr, Activation::None, ref.data());
    ss::kernels::conv2d_f32(p, in.data(), H, W, Activation::None, opt.data(), scratch.data(), need);
    for (std::size_t i = 0; i < ref.size(); ++i) ASSERT_NEAR(opt[i], ref[i], 1e-4) << i;
    EXPECT_EQ(error_of([&] {
                ss::kernels::conv2d_f32(p, in.data(), H, W, Activation::None, opt.data(), scratch.data(), need - 1);
              }),
              kInternal);
    EXPECT_EQ(
        error_of([&] { ss::kernels::conv2d_f32(p, in.data(), H, W, Activation::None, opt.data(), nullptr, need); }),
        kInternal);
    // The reference path needs none.
    ScopedKernelPath rp(KernelPath::Reference);
    std::vector<float> got(ref.size());
    ss::kernels::conv2d_f32(p, in.data(), H, W, Activation::None, got.data(), nullptr, 0);
    EXPECT_EQ(got, ref);
  }
}

// The deconvolution runs its GEMM band by band, and the convolution's
// scratch is not monotonic in the input size (its chunking balances pixel
// columns over the threads): at 196 px wide, the shorter last of the 8/4
// phase form's bands needs more than a full band. deconv2d_scratch_floats()
// covers it (the size check of conv2d_f32 found it in the blur net's 200 px
// tiles; before, the last band wrote past its scratch with enough threads).
TEST(KernelsContract, DeconvScratchCoversItsShorterLastBand) {
  const Deconv2dShape s{80, 80, 8, 4};
  const int H = 11, W = 196;
  const auto in = ss::test::random_buffer(std::size_t(80) * H * W, 7), w = ss::test::random_buffer(80 * 80 * 64, 8);
  const auto p = ss::kernels::deconv2d_pack(s, w.data());
  const std::size_t need = ss::kernels::deconv2d_scratch_floats(p, H, W);
  std::vector<float> scratch(need), ref(std::size_t(80) * s.out_h(H) * s.out_w(W)), opt(ref.size());
  ss::kernels::deconv2d_f32(p, in.data(), H, W, opt.data(), scratch.data(), need);
  ss::kernels::deconv2d_f32_ref(s, in.data(), H, W, w.data(), ref.data());
  for (std::size_t i = 0; i < ref.size(); ++i) ASSERT_NEAR(opt[i], ref[i], 1e-4) << i;
}

// Sizes and packs are checked in the reference path too: the two paths
// accept exactly the same calls.
TEST(KernelsContract, BothPathsCheckTheInputAndThePack) {
  const Conv2dShape s = Conv2dShape::of(3, 4, 5, 5);  // 'valid' 5x5: a 4x4 input has no output
  const auto in = ss::test::random_buffer(3 * 5 * 5, 3), w = ss::test::random_buffer(4 * 3 * 25, 4);
  const auto conv = ss::kernels::conv2d_pack(s, w.data(), nullptr);
  const Deconv2dShape ds{3, 4, 4, 2};
  const auto dw = ss::test::random_buffer(3 * 4 * 16, 5);
  const auto deconv = ss::kernels::deconv2d_pack(ds, dw.data());
  // As much scratch as the valid calls below need: the need depends on the
  // ISA's tiles and packing panels (131,432 floats for this 2x2 deconvolution
  // on NEON, fewer on AVX2), so it is asked for, not guessed.
  std::vector<float> scratch(
      std::max(ss::kernels::conv2d_scratch_floats(conv, 5, 5), ss::kernels::deconv2d_scratch_floats(deconv, 2, 2))),
      out(1 << 12);
  for (KernelPath path : {KernelPath::Optimized, KernelPath::Reference}) {
    SCOPED_TRACE(path == KernelPath::Reference ? "reference" : "optimized");
    ScopedKernelPath scoped(path);
    EXPECT_EQ(error_of([&] {
                ss::kernels::conv2d_f32(conv, in.data(), 4, 4, Activation::None, out.data(), scratch.data(),
                                        scratch.size());
              }),
              kBadInput);
    EXPECT_EQ(error_of([&] {
                ss::kernels::conv2d_f32(conv, in.data(), 5, 0, Activation::None, out.data(), scratch.data(),
                                        scratch.size());
              }),
              kBadInput);
    EXPECT_EQ(error_of([&] {
                ss::kernels::deconv2d_f32(deconv, in.data(), 0, 4, out.data(), scratch.data(), scratch.size());
              }),
              kBadInput);
    EXPECT_EQ(error_of([&] {
                ss::kernels::conv2d_f32({}, in.data(), 5, 5, Activation::None, out.data(), scratch.data(),
                                        scratch.size());
              }),
              kInternal);
    EXPECT_EQ(
        error_of([&] { ss::kernels::deconv2d_f32({}, in.data(), 2, 2, out.data(), scratch.data(), scratch.size()); }),
        kInternal);
    // The same packs run on a valid size.
    EXPECT_EQ(error_of([&] {
                ss::kernels::conv2d_f32(conv, in.data(), 5, 5, Activation::None, out.data(), scratch.data(),
                                        scratch.size());
              }),
              kNone)
        << g_last_error;
    EXPECT_EQ(error_of([&] {
                ss::kernels::deconv2d_f32(deconv, in.data(), 2, 2, out.data(), scratch.data(), scratch.size());
              }),
              kNone)
        << g_last_error;
  }
  EXPECT_EQ(ss::kernels::conv2d_scratch_floats(conv, 4, 4), 0u);
  EXPECT_EQ(ss::kernels::deconv2d_scratch_floats(deconv, 0, 4), 0u);
}

TEST(KernelsContract, PackingRefusesBadShapesAndMissingWeights) {
  const auto w = ss::test::random_buffer(64, 6);
  EXPECT_EQ(error_of([&] { ss::kernels::conv2d_pack(Conv2dShape::of(2, 2, 1, 1), nullptr, nullptr); }), kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::conv2d_pack(Conv2dShape::of(2, 2, 1, 1, 0, 1), w.data(), nullptr); }),
            kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::conv2d_pack(Conv2dShape::of(2, 2, 1, 1, 1, 1, -1, 0), w.data(), nullptr); }),
            kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::deconv2d_pack(Deconv2dShape{2, 2, 2, 1}, nullptr); }), kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::deconv2d_pack(Deconv2dShape{2, 2, 2, 0}, w.data()); }), kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::deconv2d_pack(Deconv2dShape{2, 0, 2, 1}, w.data()); }), kInternal);
  EXPECT_EQ(error_of([&] { ss::kernels::conv2d_pack(Conv2dShape::of(2, 2, 1, 1), w.data(), nullptr); }), kNone);
  EXPECT_EQ(error_of([&] { ss::kernels::deconv2d_pack(Deconv2dShape{2, 2, 2, 1}, w.data()); }), kNone);
}

}  // namespace
