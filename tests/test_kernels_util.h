// Shared helpers of the kernel tests: seeded random buffers with SIMD tail
// slack, a thread-count scope, the reduction-length tolerance, and the ISA
// parameter every optimized-kernel test runs over.
#pragma once
#include <gtest/gtest.h>
#include <omp.h>

#include <cfloat>
#include <cmath>
#include <cstddef>
#include <random>
#include <string>
#include <vector>

#include "kernels/isa.h"

namespace ss::test {

// A vector with 16 floats of slack past the end, like nn::Tensor storage.
inline std::vector<float> random_buffer(std::size_t n, unsigned seed, float lo = -1.f, float hi = 1.f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n + 16);
  for (auto& x : v) x = u(rng);
  return v;
}

// Bound on |fast - reference| for a sum of K products whose magnitudes add up
// to abs_sum: each ordering of a float sum (blocked, FMA, pairwise) errs by at
// most ~K*eps*abs_sum in the worst case and ~sqrt(K)*eps*abs_sum typically; we
// use 4*sqrt(K)*eps*abs_sum, plus 8 ulps of the output and 1e-7 absolute for
// the fused activation's own error (vector exp-based sigmoid/tanh are within
// a few ulps; tanh near 0 within ~1e-7 absolute).
inline float reduction_tol(std::size_t K, float abs_sum, float ref) {
  return 4.f * FLT_EPSILON * std::sqrt(float(K)) * abs_sum + 8.f * FLT_EPSILON * std::fabs(ref) + 1e-7f;
}

class ScopedThreads {
 public:
  explicit ScopedThreads(int n) : saved_(omp_get_max_threads()) { omp_set_num_threads(n); }
  ~ScopedThreads() { omp_set_num_threads(saved_); }

 private:
  int saved_;
};

// Every ISA copy built into this binary (x86-64: avx512, avx2, scalar), so
// the test names are the same on every machine; a test body starts with
// SS_SCOPED_ISA_OR_SKIP, which skips the copies this CPU cannot run and makes
// the parameter the active ISA for the rest of the body.
inline const std::vector<kernels::Isa>& test_isas() { return kernels::compiled_isas(); }
inline std::string isa_suffix(kernels::Isa isa) { return std::string("_") + kernels::isa_name(isa); }

#define SS_SCOPED_ISA_OR_SKIP(isa)                                                                              \
  if (!::ss::kernels::isa_supported(isa))                                                                      \
    GTEST_SKIP() << "this CPU cannot run the " << ::ss::kernels::isa_name(isa) << " kernels";                  \
  ::ss::kernels::ScopedIsa scoped_isa_(isa)

}  // namespace ss::test
