// This ISA copy's FMA peak loop: independent multiply-add chains held in
// registers, 12 vector accumulators to cover the FMA pipes' latency x
// throughput. It measures what the machine can do, so `--profile` and the
// benchmarks can say how close each stage gets.
#include "kernels/isa_kernels.h"
#include "kernels/simd_platform.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

double fma_peak_loop_opt(long iters, float* sink) {
#if SS_ISA_AVX512
  __m512 a[12];
  for (int i = 0; i < 12; ++i) a[i] = _mm512_set1_ps(1.f + i * 1e-3f);
  const __m512 m = _mm512_set1_ps(0.999999f), c = _mm512_set1_ps(1e-7f);
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 12; ++i) a[i] = _mm512_fmadd_ps(a[i], m, c);
  for (int i = 0; i < 12; ++i) *sink += _mm512_reduce_add_ps(a[i]);
  return double(iters) * 12 * 16 * 2;
#elif SS_ISA_AVX2
  __m256 a[12];
  for (int i = 0; i < 12; ++i) a[i] = _mm256_set1_ps(1.f + i * 1e-3f);
  const __m256 m = _mm256_set1_ps(0.999999f), c = _mm256_set1_ps(1e-7f);
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 12; ++i) a[i] = _mm256_fmadd_ps(a[i], m, c);
  alignas(32) float tmp[8];
  for (int i = 0; i < 12; ++i) {
    _mm256_store_ps(tmp, a[i]);
    for (float x : tmp) *sink += x;
  }
  return double(iters) * 12 * 8 * 2;
#elif SS_ISA_NEON
  float32x4_t a[12];
  for (int i = 0; i < 12; ++i) a[i] = vdupq_n_f32(1.f + i * 1e-3f);
  const float32x4_t m = vdupq_n_f32(0.999999f), c = vdupq_n_f32(1e-7f);
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 12; ++i) a[i] = vfmaq_f32(c, a[i], m);
  for (int i = 0; i < 12; ++i) *sink += vaddvq_f32(a[i]);
  return double(iters) * 12 * 4 * 2;
#else
  // Multiply then add: what the scalar copy's kernels compile to on baseline
  // x86-64 (no FMA unit to assume; std::fma would be a libm call there). The
  // compiler may pack the 32 chains into SSE2 vectors, as in those kernels.
  float a[8][4];
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j) a[i][j] = 1.f + i * 1e-3f;
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < 4; ++j) a[i][j] = a[i][j] * 0.999999f + 1e-7f;
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j) *sink += a[i][j];
  return double(iters) * 8 * 4 * 2;
#endif
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
