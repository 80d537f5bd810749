// The GEMM micro-kernels (kernels/gemm.h) on their own, XNNPACK-tester style:
// each ISA copy's f32_gemm_tile and the same copy's f32_gemm_tile_scalar,
// reached through the copy's KernelTable (isa_table.h), against a plain
// triple loop in double over every partial tile (mr in 1..MR, nr in 1..NR),
// several reduction lengths, strided B and C, the first/last flags, bias or
// none, and every fused activation. Convolution and correlation reach the
// kernel only through the shapes their plans make; a corner of the contract
// those shapes miss (one row, kc = 1, C strides wider than the tile) would go
// unseen by their tests.
#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <ostream>
#include <random>
#include <string>
#include <vector>

#include "kernels/conv2d.h"
#include "kernels/isa_table.h"
#include "tests/test_kernels_util.h"

using namespace ss;
using namespace ss::kernels;

namespace {

// Which function of the copy: its f32_gemm_tile or its f32_gemm_tile_scalar
// (the portable code, compiled with the copy's flags: NEON's partial-tile
// fallback, and the whole kernel of the scalar copy).
enum class GemmFn { Tile, TileScalar };

struct GemmVariant {
  Isa isa;
  GemmFn fn;
};

std::vector<GemmVariant> gemm_variants() {
  std::vector<GemmVariant> v;
  for (Isa isa : test::test_isas()) {
    v.push_back({isa, GemmFn::Tile});
    // In the scalar copy f32_gemm_tile is f32_gemm_tile_scalar.
    if (isa != Isa::Scalar) v.push_back({isa, GemmFn::TileScalar});
  }
  return v;
}

std::string variant_name(const GemmVariant& v) {
  return std::string(isa_name(v.isa)) + (v.fn == GemmFn::Tile ? "_tile" : "_tile_scalar");
}
// GoogleTest prints the parameter of a failed test with this.
void PrintTo(const GemmVariant& v, std::ostream* os) { *os << variant_name(v); }

// Floats that end exactly where an inaccessible page begins, so that a read
// one float past the end faults (the test binary then dies in this test)
// instead of passing unseen: the contract lets the kernel read A's kc x MR
// floats and B only in [0, nr) of each row, so the last B row ends at the
// guard page.
class GuardedFloats {
 public:
  explicit GuardedFloats(std::size_t max_floats) {
    page_ = std::size_t(sysconf(_SC_PAGESIZE));
    data_bytes_ = (max_floats * sizeof(float) + page_ - 1) / page_ * page_;
    void* p = mmap(nullptr, data_bytes_ + page_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) return;
    base_ = static_cast<char*>(p);
    if (mprotect(base_ + data_bytes_, page_, PROT_NONE) != 0) {
      munmap(base_, data_bytes_ + page_);
      base_ = nullptr;
    }
  }
  ~GuardedFloats() {
    if (base_) munmap(base_, data_bytes_ + page_);
  }
  GuardedFloats(const GuardedFloats&) = delete;
  GuardedFloats& operator=(const GuardedFloats&) = delete;
  bool ok() const { return base_ != nullptr; }
  // n floats whose last one is the last before the guard page.
  float* last(std::size_t n) { return reinterpret_cast<float*>(base_ + data_bytes_) - n; }

 private:
  char* base_ = nullptr;
  std::size_t page_ = 0, data_bytes_ = 0;
};

double activate(Activation act, double v) {
  switch (act) {
    case Activation::ReLU: return v > 0 ? v : 0;
    case Activation::Sigmoid: return 1 / (1 + std::exp(-v));
    case Activation::Tanh: return std::tanh(v);
    case Activation::None: break;
  }
  return v;
}

bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

const Activation kActs[4] = {Activation::None, Activation::ReLU, Activation::Sigmoid, Activation::Tanh};

}  // namespace

class KernelsGemmTile : public ::testing::TestWithParam<GemmVariant> {
 protected:
  const KernelTable& table() const { return kernel_table(GetParam().isa); }
  GemmTileFn fn() const { return GetParam().fn == GemmFn::Tile ? table().gemm_tile : table().gemm_tile_scalar; }
};

// The tile the table reports is the one gemm.h documents for the copy (the
// sweep below covers exactly [1, MR] x [1, NR], so a wrong report would
// shrink it), and the convolution packs with the same MR.
TEST_P(KernelsGemmTile, ReportsTheTileOfItsCopy) {
  SS_SCOPED_ISA_OR_SKIP(GetParam().isa);
  const KernelTable& t = table();
  EXPECT_EQ(t.isa, GetParam().isa);
  EXPECT_EQ(t.gemm_mr, t.conv_mr);
  int mr = 4, nr = 8;  // scalar
  if (t.isa == Isa::Avx512) mr = 12, nr = 32;
  if (t.isa == Isa::Avx2) mr = 6, nr = 16;
  if (t.isa == Isa::Neon) mr = 8, nr = 8;
  EXPECT_EQ(t.gemm_mr, mr);
  EXPECT_EQ(t.gemm_nr, nr);
  ASSERT_NE(fn(), nullptr);
}

// Every (mr, nr), kc in {1, 2, 3, 5, 8, 17} (one step; multiples and
// non-multiples of a 2-, 4- or 8-step k unroll, should one be added),
// B rows at ldb = NR + 3 and C rows at ldc = nr + 5 (both strides wider than
// the tile) and densely packed (ldb = NR, as the convolution's panels; ldc =
// nr), all four first/last combinations, bias or null, all four
// activations: C must equal the triple loop in [mr x nr] and be untouched
// elsewhere. Inputs that must not reach the valid tile are NaN, so that a
// leak shows: A rows past mr (zero in the packs, but rows never mix, so any
// value must do), bias values past mr, B columns in [nr, ldb), and when
// `first`, C's old contents (the kernel must start from the bias, not load C).
TEST_P(KernelsGemmTile, EveryPartialTileMatchesTripleLoop) {
  SS_SCOPED_ISA_OR_SKIP(GetParam().isa);
  const KernelTable& t = table();
  const int MR = t.gemm_mr, NR = t.gemm_nr;
  const GemmTileFn gemm = fn();
  ASSERT_NE(gemm, nullptr);
  const int kcs[] = {1, 2, 3, 5, 8, 17};
  const int kc_max = 17;
  GuardedFloats a_mem(std::size_t(kc_max) * MR), b_mem(std::size_t(kc_max) * (NR + 3));
  ASSERT_TRUE(a_mem.ok() && b_mem.ok()) << "mmap/mprotect of the guard pages failed";
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float guard = -31415.926f;  // C outside [mr x nr]; compared bit for bit
  const std::size_t c_pre = 7;      // guard floats before C's first row
  std::mt19937 rng(20240611);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> bias(MR), c_old, c;
  // Raw products per output, in double: dot = sum_k A[k][r] B[k][n], abs = sum_k |A B|.
  std::vector<double> dot(std::size_t(MR) * NR), abs_dot(std::size_t(MR) * NR);
  int failures = 0;
  for (const bool padded : {true, false})
    for (int kc : kcs)
      for (int mr = 1; mr <= MR; ++mr)
        for (int nr = 1; nr <= NR; ++nr) {
          const std::size_t ldb = std::size_t(NR) + (padded ? 3 : 0), ldc = std::size_t(nr) + (padded ? 5 : 0);
          float* A = a_mem.last(std::size_t(kc) * MR);
          for (int k = 0; k < kc; ++k)
            for (int r = 0; r < MR; ++r) A[k * MR + r] = r < mr ? u(rng) : nan;
          // The last row holds only its nr floats: the guard page follows.
          float* B = b_mem.last((kc - 1) * ldb + nr);
          for (int k = 0; k < kc; ++k) {
            const int row_floats = k + 1 < kc ? int(ldb) : nr;
            for (int n = 0; n < row_floats; ++n) B[k * ldb + n] = n < nr ? u(rng) : nan;
          }
          for (int r = 0; r < MR; ++r) bias[r] = r < mr ? u(rng) : nan;
          for (int r = 0; r < mr; ++r)
            for (int n = 0; n < nr; ++n) {
              double d = 0, ad = 0;
              for (int k = 0; k < kc; ++k) {
                const double p = double(A[k * MR + r]) * double(B[k * ldb + n]);
                d += p;
                ad += std::fabs(p);
              }
              dot[r * NR + n] = d;
              abs_dot[r * NR + n] = ad;
            }
          // C: c_pre guards, then MR + 1 rows of ldc (rows past mr all guard).
          const std::size_t c_floats = c_pre + (std::size_t(MR) + 1) * ldc;
          for (int flags = 0; flags < 4; ++flags)
            for (int with_bias = 0; with_bias <= 1; ++with_bias)
              for (Activation act : kActs) {
                const bool first = flags & 1, last = flags & 2;
                c_old.assign(c_floats, guard);
                for (int r = 0; r < mr; ++r)
                  for (int n = 0; n < nr; ++n) c_old[c_pre + r * ldc + n] = first ? nan : 4.f * u(rng);
                c = c_old;
                GemmTileArgs args;
                args.ldb = ldb;
                args.ldc = ldc;
                args.mr = mr;
                args.nr = nr;
                args.bias = with_bias ? bias.data() : nullptr;
                args.first = first;
                args.last = last;
                args.act = act;
                gemm(kc, A, B, c.data() + c_pre, args);
                for (std::size_t i = 0; i < c_floats && failures < 5; ++i) {
                  const long at = long(i) - long(c_pre);  // offset from C
                  const int r = at < 0 ? -1 : int(at / long(ldc)), n = at < 0 ? -1 : int(at % long(ldc));
                  const bool inside = at >= 0 && r < mr && n < nr;
                  std::string what;
                  if (!inside) {
                    if (!same_bits(c[i], guard)) what = "wrote outside the tile at C[" + std::to_string(at) + "]";
                  } else {
                    const double start = first ? (with_bias ? double(bias[r]) : 0.0) : double(c_old[i]);
                    const double raw = start + dot[r * NR + n];
                    const double want = last ? activate(act, raw) : raw;
                    // Worst case of fp32 accumulation in k order from `start`:
                    // each step rounds once (FMA) or twice (multiply, then add:
                    // the portable copy without FMA), each rounding <= eps/2 of
                    // at most abs_sum, so |err| <= kc * eps * abs_sum to first
                    // order; (kc + 1) covers the second. Sigmoid and tanh have
                    // slopes <= 1, so they pass that error on unamplified, and
                    // add their own: 8 ulps of the value, 1e-7 absolute near 0
                    // (the vector exp-based forms, test_kernels_util.h).
                    const double abs_sum = std::fabs(start) + abs_dot[r * NR + n];
                    const double tol = (kc + 1) * double(FLT_EPSILON) * abs_sum +
                                       (last && (act == Activation::Sigmoid || act == Activation::Tanh)
                                            ? 8 * double(FLT_EPSILON) * std::fabs(want) + 1e-7
                                            : 0.0);
                    if (!(std::fabs(double(c[i]) - want) <= tol))
                      what = "C[" + std::to_string(r) + "][" + std::to_string(n) + "] = " + std::to_string(c[i]) +
                             ", the triple loop gives " + std::to_string(want) + " (tol " + std::to_string(tol) + ")";
                  }
                  if (!what.empty()) {
                    ++failures;
                    ADD_FAILURE() << variant_name(GetParam()) << " mr=" << mr << " nr=" << nr << " kc=" << kc
                                  << " ldb=" << ldb << " ldc=" << ldc << " first=" << first << " last=" << last
                                  << " bias=" << with_bias << " act=" << int(act) << ": " << what;
                  }
                }
                if (failures >= 5) return;
              }
        }
}

INSTANTIATE_TEST_SUITE_P(Isas, KernelsGemmTile, ::testing::ValuesIn(gemm_variants()),
                         [](const auto& info) { return variant_name(info.param); });
