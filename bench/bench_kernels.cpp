// Kernel benchmarks at the real layer shapes of RAFT (440x1024 input: 1/2,
// 1/4, 1/8 resolution) and the blur FCN (640x480 input). Convolutions report
// GFLOP/s and the share of this machine's FMA peak, measured here by an
// FMA-throughput loop.
//   ss_bench --benchmark_filter=Kernels
// The machine is shared, so rates are per CPU-second (process CPU time over
// all threads): "GFLOPs" is FLOPs per core-second and pct_peak compares it with
// one core's peak, which is what the kernel controls; "GFLOPs_wall" is the
// wall-clock rate of all threads together, which includes waiting for a core.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "kernels/conv2d.h"
#include "kernels/correlation.h"
#include "kernels/sampling.h"

#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

using namespace ss::kernels;

namespace {

std::vector<float> rnd(std::size_t n, unsigned seed, float lo = -1.f, float hi = 1.f) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n + 16);
  for (auto& x : v) x = u(g);
  return v;
}

double thread_cpu_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

// FLOPs per CPU-second of independent FMA chains in registers on one thread:
// 12 vector accumulators cover latency x throughput (4 x 2) of the FMA pipes.
double fma_peak_one_thread() {
  const long iters = 20'000'000;
  const double t0 = thread_cpu_seconds();
  float sink = 0.f;
#if defined(__AVX512F__)
  __m512 a[12];
  for (int i = 0; i < 12; ++i) a[i] = _mm512_set1_ps(1.f + i * 1e-3f);
  const __m512 m = _mm512_set1_ps(0.999999f), c = _mm512_set1_ps(1e-7f);
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 12; ++i) a[i] = _mm512_fmadd_ps(a[i], m, c);
  for (int i = 0; i < 12; ++i) sink += _mm512_reduce_add_ps(a[i]);
  const double flops = double(iters) * 12 * 16 * 2;
#elif defined(__AVX2__) && defined(__FMA__)
  __m256 a[12];
  for (int i = 0; i < 12; ++i) a[i] = _mm256_set1_ps(1.f + i * 1e-3f);
  const __m256 m = _mm256_set1_ps(0.999999f), c = _mm256_set1_ps(1e-7f);
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 12; ++i) a[i] = _mm256_fmadd_ps(a[i], m, c);
  float tmp[8];
  for (int i = 0; i < 12; ++i) {
    _mm256_storeu_ps(tmp, a[i]);
    for (float x : tmp) sink += x;
  }
  const double flops = double(iters) * 12 * 8 * 2;
#else
  float a[8][4];
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j) a[i][j] = 1.f + i * 1e-3f;
  for (long it = 0; it < iters; ++it)
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < 4; ++j) a[i][j] = std::fma(a[i][j], 0.999999f, 1e-7f);
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 4; ++j) sink += a[i][j];
  const double flops = double(iters) * 8 * 4 * 2;
#endif
  const double s = thread_cpu_seconds() - t0;
  benchmark::DoNotOptimize(sink);
  return flops / s;
}

// One core's FMA peak per CPU-second; the best of three runs, measured once.
double fma_peak() {
  static double peak = 0;
  if (peak == 0)
    for (int i = 0; i < 3; ++i) peak = std::max(peak, fma_peak_one_thread());
  return peak;
}

void BM_Kernels_FmaPeak(benchmark::State& st) {
  double p = 0;
  for (auto _ : st) p = fma_peak();
  st.counters["GFLOPs_per_core"] = p * 1e-9;
}
BENCHMARK(BM_Kernels_FmaPeak)->Iterations(1)->Unit(benchmark::kMillisecond);

// Convolution args: in_c, out_c, kh, kw, stride, pad_h, pad_w, H, W, threads, cold.
// cold=1 flushes the caches between iterations (a 64 MiB sweep, not timed),
// as in a real network where each layer's weights and input arrive from DRAM.
void BM_Kernels_Conv(benchmark::State& st) {
  Conv2dShape s;
  s.in_c = int(st.range(0));
  s.out_c = int(st.range(1));
  s.kh = int(st.range(2));
  s.kw = int(st.range(3));
  s.stride_h = s.stride_w = int(st.range(4));
  s.pad_h = int(st.range(5));
  s.pad_w = int(st.range(6));
  const int H = int(st.range(7)), W = int(st.range(8)), threads = int(st.range(9));
  const bool cold = st.range(10) != 0;
  omp_set_num_threads(threads);
  auto in = rnd(std::size_t(s.in_c) * H * W, 1);
  auto w = rnd(std::size_t(s.out_c) * s.in_c * s.kh * s.kw, 2, -0.1f, 0.1f);
  auto b = rnd(s.out_c, 3);
  PackedConv2d p = conv2d_pack(s, w.data(), b.data());
  std::vector<float> out(std::size_t(s.out_c) * s.out_h(H) * s.out_w(W) + 16);
  std::vector<float> scratch(conv2d_scratch_floats(p, H, W) + 16);
  std::vector<char> flush(cold ? (64 << 20) : 0);
  const double peak = fma_peak();
  double wall = 0;
  for (auto _ : st) {
    if (cold) {
      st.PauseTiming();
      for (std::size_t i = 0; i < flush.size(); i += 64) flush[i] += 1;
      benchmark::ClobberMemory();
      st.ResumeTiming();
    }
    const auto t0 = std::chrono::steady_clock::now();
    conv2d_f32(p, in.data(), H, W, Activation::ReLU, out.data(), scratch.data());
    benchmark::ClobberMemory();
    wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  const double flops = 2.0 * s.macs(H, W);
  st.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pct_peak"] = benchmark::Counter(flops * 100.0 / peak, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["GFLOPs_wall"] = flops * 1e-9 * double(st.iterations()) / wall;
  st.counters["scratch_MiB"] = double(scratch.size() * 4) / (1 << 20);
}

void ConvShapes(benchmark::internal::Benchmark* b) {
  // {in_c, out_c, kh, kw, stride, pad_h, pad_w, H, W}
  const std::vector<std::vector<int64_t>> shapes = {
      {3, 32, 7, 7, 2, 3, 3, 440, 1024},   // RAFT-small fnet conv1 -> 1/2
      {3, 64, 7, 7, 2, 3, 3, 440, 1024},   // RAFT-large fnet conv1 -> 1/2
      {64, 64, 3, 3, 1, 1, 1, 220, 512},   // RAFT-large layer1 3x3 at 1/2
      {128, 128, 3, 3, 1, 1, 1, 110, 256}, // RAFT-large layer3 3x3 at 1/4
      {256, 192, 3, 3, 1, 1, 1, 55, 128},  // RAFT-large convc2 at 1/8
      {384, 128, 1, 5, 1, 0, 2, 55, 128},  // RAFT-large SepConvGRU 1x5 at 1/8
      {384, 128, 5, 1, 1, 2, 0, 55, 128},  // RAFT-large SepConvGRU 5x1 at 1/8
      {242, 96, 3, 3, 1, 1, 1, 55, 128},   // RAFT-small ConvGRU 3x3 at 1/8
      {324, 256, 1, 1, 1, 0, 0, 55, 128},  // RAFT-large convc1 1x1 at 1/8
      {128, 256, 3, 3, 1, 1, 1, 55, 128},  // RAFT-large flow head / mask 3x3
      {64, 96, 3, 3, 2, 1, 1, 110, 256},   // stride-2 3x3 (layer3 of large) 1/4 -> 1/8
      {3, 96, 7, 7, 1, 30, 30, 480, 640},  // blur conv1 7x7 pad 30
      {96, 256, 5, 5, 1, 0, 0, 267, 347},  // blur conv2 5x5 (after pool1)
      {256, 512, 3, 3, 1, 0, 0, 132, 172}, // blur conv3
      {512, 1024, 3, 3, 1, 0, 0, 32, 42},  // blur conv5
      {1024, 112, 1, 1, 1, 0, 0, 30, 40},  // blur score_fr 1x1
  };
  for (const auto& s : shapes)
    for (int threads : {1, 2}) {
      auto a = s;
      a.push_back(threads);
      a.push_back(0);
      b->Args(a);
    }
  // Cold-cache variants of two RAFT update-block layers.
  b->Args({256, 192, 3, 3, 1, 1, 1, 55, 128, 1, 1});
  b->Args({384, 128, 1, 5, 1, 0, 2, 55, 128, 1, 1});
  b->ArgNames({"ic", "oc", "kh", "kw", "s", "ph", "pw", "H", "W", "thr", "cold"});
}
BENCHMARK(BM_Kernels_Conv)->Apply(ConvShapes)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(0.2);

}  // namespace
