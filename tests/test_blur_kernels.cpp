// Transposed convolution: the scalar reference against hand-computed values
// and a gather-form brute force, then the optimized GEMM + col2im path
// against the reference on odd shapes and thread counts.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <random>
#include <vector>

#include "kernels/deconv2d.h"
#include "kernels/isa.h"
#include "kernels/kernel_path.h"
#include "tests/test_kernels_util.h"

namespace {

using ss::kernels::Deconv2dShape;

std::vector<float> randv(std::size_t n, unsigned seed) {
  std::mt19937 g(seed);
  std::normal_distribution<float> d(0.f, 1.f);
  std::vector<float> v(n);
  for (float& x : v) x = d(g);
  return v;
}

// The gather form: every output pixel sums the taps that reach it. An
// independent formulation of the same definition as the scatter reference.
std::vector<float> deconv_gather(const Deconv2dShape& s, const std::vector<float>& in, int H, int W,
                                 const std::vector<float>& w) {
  const int Ho = s.out_h(H), Wo = s.out_w(W);
  std::vector<float> out(std::size_t(s.out_c) * Ho * Wo, 0.f);
  for (int o = 0; o < s.out_c; ++o)
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        double acc = 0;
        for (int ky = 0; ky < s.k; ++ky)
          for (int kx = 0; kx < s.k; ++kx) {
            if ((y - ky) % s.stride || (x - kx) % s.stride) continue;
            const int iy = (y - ky) / s.stride, ix = (x - kx) / s.stride;
            if (y < ky || x < kx || iy >= H || ix >= W) continue;
            for (int i = 0; i < s.in_c; ++i)
              acc += double(in[(std::size_t(i) * H + iy) * W + ix]) *
                     w[((std::size_t(i) * s.out_c + o) * s.k + ky) * s.k + kx];
          }
        out[(std::size_t(o) * Ho + y) * Wo + x] = float(acc);
      }
  return out;
}

TEST(BlurKernels, DeconvReferenceHandComputed) {
  // 1 -> 1 channel, 1x2 input [1, 2], 2x2 kernel [[1, 2], [3, 4]], stride 2:
  // each input pixel stamps a scaled copy of the kernel, no overlap.
  Deconv2dShape s;
  s.in_c = s.out_c = 1;
  s.k = 2;
  s.stride = 2;
  const float in[2] = {1, 2}, w[4] = {1, 2, 3, 4};
  std::vector<float> out(s.out_h(1) * s.out_w(2));
  ss::kernels::deconv2d_f32_ref(s, in, 1, 2, w, out.data());
  const std::vector<float> want = {1, 2, 2, 4, 3, 4, 6, 8};
  EXPECT_EQ(out, want);
  // Stride 1 with overlap: [1, 2] * [1, 1] (1x2 kernel as 2x2 with a zero row)
  s.stride = 1;
  const float w2[4] = {1, 1, 0, 0};
  std::vector<float> out2(s.out_h(1) * s.out_w(2));
  ss::kernels::deconv2d_f32_ref(s, in, 1, 2, w2, out2.data());
  const std::vector<float> want2 = {1, 3, 2, 0, 0, 0};
  EXPECT_EQ(out2, want2);
}

struct Case {
  int in_c, out_c, k, stride, H, W;
};

TEST(BlurKernels, DeconvReferenceMatchesGather) {
  for (Case c : {Case{3, 5, 4, 2, 5, 7}, Case{2, 3, 8, 4, 3, 4}, Case{4, 2, 3, 1, 6, 5}, Case{3, 3, 5, 3, 4, 3}}) {
    Deconv2dShape s{c.in_c, c.out_c, c.k, c.stride};
    const auto in = randv(std::size_t(c.in_c) * c.H * c.W, 1), w = randv(std::size_t(c.in_c) * c.out_c * c.k * c.k, 2);
    std::vector<float> out(std::size_t(c.out_c) * s.out_h(c.H) * s.out_w(c.W));
    ss::kernels::deconv2d_f32_ref(s, in.data(), c.H, c.W, w.data(), out.data());
    const auto want = deconv_gather(s, in, c.H, c.W, w);
    for (std::size_t i = 0; i < out.size(); ++i) ASSERT_NEAR(out[i], want[i], 1e-4) << "case k" << c.k << " i " << i;
  }
}

// On every ISA copy this machine runs, and with 1-3 threads, in both forms:
// kernel = 2 x stride (4/2, 8/4: the phase form) and other shapes (the taps
// form). The 80->80 k8 s4 cases (the blur net's last layer at small sizes)
// run as one band (33x41) and as three bands of block rows, the last one
// short (60x61), so the band copy with its zero rows and the per-band GEMM
// are covered; 13x11 k4 s2 at 9x13 is one band of the 4/2 phase form.
TEST(BlurKernels, DeconvOptimizedMatchesReference) {
  const int saved = omp_get_max_threads();
  // The reference once per case, outside the ISA and thread loops: it is
  // the costly part (minutes under qemu-aarch64), and it does not change.
  for (Case c : {Case{13, 11, 4, 2, 9, 13}, Case{12, 12, 8, 4, 17, 23}, Case{7, 5, 3, 1, 11, 6},
                 Case{5, 9, 5, 3, 7, 10}, Case{80, 80, 8, 4, 33, 41}, Case{80, 80, 8, 4, 60, 61},
                 Case{3, 4, 4, 2, 1, 1}, Case{6, 5, 6, 3, 4, 5}}) {
    Deconv2dShape s{c.in_c, c.out_c, c.k, c.stride};
    const auto in = randv(std::size_t(c.in_c) * c.H * c.W, 3 + c.k),
               w = randv(std::size_t(c.in_c) * c.out_c * c.k * c.k, 4 + c.k);
    const std::size_t n = std::size_t(c.out_c) * s.out_h(c.H) * s.out_w(c.W);
    std::vector<float> ref(n);
    ss::kernels::deconv2d_f32_ref(s, in.data(), c.H, c.W, w.data(), ref.data());
    double max_ref = 0;
    for (float v : ref) max_ref = std::max(max_ref, double(std::fabs(v)));
    for (const ss::kernels::Isa isa : ss::test::test_isas()) {
      if (!ss::kernels::isa_supported(isa)) continue;
      ss::kernels::ScopedIsa scoped(isa);
      const auto p = ss::kernels::deconv2d_pack(s, w.data());
      const std::size_t sf = ss::kernels::deconv2d_scratch_floats(p, c.H, c.W);
      for (int threads : {1, 2, 3}) {
        omp_set_num_threads(threads);
        std::vector<float> opt(n, 12345.f), scratch(sf);
        ss::kernels::deconv2d_f32(p, in.data(), c.H, c.W, opt.data(), scratch.data(), sf);
        for (std::size_t i = 0; i < n; ++i)
          ASSERT_NEAR(opt[i], ref[i], 1e-5 * (1 + max_ref))
              << ss::kernels::isa_name(isa) << " threads " << threads << " shape " << c.in_c << "->" << c.out_c
              << " k" << c.k << " s" << c.stride << " " << c.H << "x" << c.W << " at " << i;
      }
    }
  }
  omp_set_num_threads(saved);
}

// The scratch need is exact: it suffices, and one float less is refused
// (an Internal error, never a write past the end).
TEST(BlurKernels, DeconvOptimizedNeedsExactlyItsScratch) {
  Deconv2dShape s{80, 80, 8, 4};
  const int H = 33, W = 41;
  const auto in = randv(std::size_t(80) * H * W, 7), w = randv(std::size_t(80) * 80 * 64, 8);
  const auto p = ss::kernels::deconv2d_pack(s, w.data());
  const int saved = omp_get_max_threads();
  omp_set_num_threads(7);
  const std::size_t need_at_7 = ss::kernels::deconv2d_scratch_floats(p, H, W);
  omp_set_num_threads(saved);
  const std::size_t need = ss::kernels::deconv2d_scratch_floats(p, H, W);
  EXPECT_EQ(need, need_at_7) << "the need depends on the thread count";
  std::vector<float> scratch(need), ref(std::size_t(80) * s.out_h(H) * s.out_w(W)), opt(ref.size());
  ss::kernels::deconv2d_f32_ref(s, in.data(), H, W, w.data(), ref.data());
  ss::kernels::deconv2d_f32(p, in.data(), H, W, opt.data(), scratch.data(), need);
  double max_ref = 0;
  for (float v : ref) max_ref = std::max(max_ref, double(std::fabs(v)));
  for (std::size_t i = 0; i < ref.size(); ++i) ASSERT_NEAR(opt[i], ref[i], 1e-5 * (1 + max_ref));
  EXPECT_ANY_THROW(ss::kernels::deconv2d_f32(p, in.data(), H, W, opt.data(), scratch.data(), need - 1));
}

TEST(BlurKernels, DeconvReferenceModeDispatch) {
  Deconv2dShape s{2, 2, 4, 2};
  const auto in = randv(2 * 3 * 3, 9), w = randv(2 * 2 * 16, 10);
  const auto p = ss::kernels::deconv2d_pack(s, w.data());
  std::vector<float> ref(2 * 8 * 8), got(ref.size());
  ss::kernels::deconv2d_f32_ref(s, in.data(), 3, 3, w.data(), ref.data());
  ss::kernels::ScopedKernelPath rp(ss::kernels::KernelPath::Reference);
  ss::kernels::deconv2d_f32(p, in.data(), 3, 3, got.data(), nullptr, 0);  // the reference needs no scratch
  EXPECT_EQ(got, ref);
}

}  // namespace
