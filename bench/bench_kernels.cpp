// Kernel benchmarks at the real layer shapes of RAFT (440x1024 input: 1/2,
// 1/4, 1/8 resolution) and the blur FCN (640x480 input). Convolutions report
// GFLOP/s and the share of this machine's FMA peak, measured here by an
// FMA-throughput loop.
//   ss_bench --benchmark_filter=Kernels
// The machine is shared, so rates are per CPU-second (process CPU time over
// all threads): "GFLOPs" is FLOPs per core-second and pct_peak compares it with
// one core's peak, which is what the kernel controls; "GFLOPs_wall" is the
// wall-clock rate of all threads together, which includes waiting for a core.
// Everything runs on the kernels' active ISA (SHUTTERSCOPE_ISA lowers it), and
// the peak is measured with that ISA's vectors; the first benchmark's label
// names it.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "kernels/conv2d.h"
#include "kernels/correlation.h"
#include "kernels/isa.h"
#include "kernels/peak.h"
#include "kernels/sampling.h"

using namespace ss::kernels;

namespace {

std::vector<float> rnd(std::size_t n, unsigned seed, float lo = -1.f, float hi = 1.f) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n + 16);
  for (auto& x : v) x = u(g);
  return v;
}

// One core's FMA peak per CPU-second for the active ISA (kernels/peak.h: the
// same measurement `--profile` divides by).
double fma_peak() { return ss::kernels::fma_peak_gflops_per_core() * 1e9; }

void BM_Kernels_FmaPeak(benchmark::State& st) {
  double p = 0;
  for (auto _ : st) p = fma_peak();
  st.counters["GFLOPs_per_core"] = p * 1e-9;
  st.SetLabel(std::string("kernels: ") + isa_name(active_isa()));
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
  // algo 0: the product's choice (Winograd for eligible 3x3 shapes), 1: the direct form.
  const ss::kernels::ScopedConvAlgo algo(st.range(11) ? ss::kernels::ConvAlgo::Direct : ss::kernels::ConvAlgo::Auto);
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
    conv2d_f32(p, in.data(), H, W, Activation::ReLU, out.data(), scratch.data(), scratch.size());
    benchmark::ClobberMemory();
    wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  // FLOPs of the direct form in every case: for the Winograd form these are
  // effective FLOPs (it does 4/9 of the multiplies), so pct_peak can pass 100.
  const double flops = 2.0 * s.macs(H, W);
  st.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pct_peak"] = benchmark::Counter(flops * 100.0 / peak, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["GFLOPs_wall"] = flops * 1e-9 * double(st.iterations()) / wall;
  st.counters["scratch_MiB"] = double(scratch.size() * 4) / (1 << 20);
  st.counters["winograd"] = p.winograd ? 1 : 0;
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
  for (const auto& s : shapes) {
    Conv2dShape cs;
    cs.in_c = int(s[0]), cs.out_c = int(s[1]), cs.kh = int(s[2]), cs.kw = int(s[3]);
    cs.stride_h = cs.stride_w = int(s[4]), cs.pad_h = int(s[5]), cs.pad_w = int(s[6]);
    const bool wino = ss::kernels::conv2d_winograd_eligible(cs);
    for (int threads : {1, 2})
      for (int direct : {1, 0}) {
        if (!direct && !wino) continue;  // Auto is the direct form there: no second row
        auto a = s;
        a.push_back(threads);
        a.push_back(0);
        a.push_back(direct);
        b->Args(a);
      }
  }
  // Cold-cache variants of two RAFT update-block layers.
  b->Args({256, 192, 3, 3, 1, 1, 1, 55, 128, 1, 1, 1});
  b->Args({256, 192, 3, 3, 1, 1, 1, 55, 128, 1, 1, 0});
  b->Args({384, 128, 1, 5, 1, 0, 2, 55, 128, 1, 1, 1});
  b->ArgNames({"ic", "oc", "kh", "kw", "s", "ph", "pw", "H", "W", "thr", "cold", "direct"});
}
// RAFT-small's fused GRU gate convolutions at 1/8 resolution, with their
// real activations (the epilogue's vector sigmoid/tanh): convz|convr -> Sigmoid
// and convq -> Tanh. args: out_c, activation (2 Sigmoid, 3 Tanh), threads.
void BM_Kernels_ConvGate(benchmark::State& st) {
  Conv2dShape s;
  s.in_c = 242;
  s.out_c = int(st.range(0));
  s.kh = s.kw = 3;
  s.pad_h = s.pad_w = 1;
  const Activation act = st.range(1) == 2 ? Activation::Sigmoid : Activation::Tanh;
  omp_set_num_threads(int(st.range(2)));
  const int H = 55, W = 128;
  auto in = rnd(std::size_t(s.in_c) * H * W, 1);
  auto w = rnd(std::size_t(s.out_c) * s.in_c * 9, 2, -0.1f, 0.1f);
  PackedConv2d p = conv2d_pack(s, w.data(), nullptr);
  std::vector<float> out(std::size_t(s.out_c) * H * W + 16), scratch(conv2d_scratch_floats(p, H, W) + 16);
  for (auto _ : st) {
    conv2d_f32(p, in.data(), H, W, act, out.data(), scratch.data(), scratch.size());
    benchmark::ClobberMemory();
  }
  const double flops = 2.0 * s.macs(H, W);
  st.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pct_peak"] = benchmark::Counter(flops * 100.0 / fma_peak(), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_ConvGate)->Args({192, 2, 1})->Args({96, 3, 1})->ArgNames({"oc", "act", "thr"})
    ->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

BENCHMARK(BM_Kernels_Conv)->Apply(ConvShapes)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(0.2);

}  // namespace

namespace {

// RAFT's 1/8 feature maps of a 440x1024 frame: 55x128.
constexpr int kH8 = 55, kW8 = 128;

// args: C, threads
void BM_Kernels_CorrAllPairs(benchmark::State& st) {
  const int C = int(st.range(0));
  omp_set_num_threads(int(st.range(1)));
  const std::size_t HW = std::size_t(kH8) * kW8;
  auto f1 = rnd(C * HW, 1), f2 = rnd(C * HW, 2);
  std::vector<float> corr(HW * HW + 16);
  for (auto _ : st) {
    corr_all_pairs_f32(f1.data(), f2.data(), C, kH8, kW8, corr.data());
    benchmark::ClobberMemory();
  }
  const double flops = 2.0 * HW * HW * C;
  st.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pct_peak"] = benchmark::Counter(flops * 100.0 / fma_peak(), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_CorrAllPairs)->ArgsProduct({{128, 256}, {1, 2}})->ArgNames({"C", "thr"})
    ->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

// Flow of a few pixels with sub-pixel parts, as in RAFT's later iterations.
std::vector<float> coords_for(int H, int W) {
  const std::size_t HW = std::size_t(H) * W;
  auto f = rnd(2 * HW, 5, -4.f, 4.f);
  std::vector<float> c(2 * HW + 16);
  for (std::size_t p = 0; p < HW; ++p) {
    c[p] = float(p % W) + f[p];
    c[HW + p] = float(p / W) + f[HW + p];
  }
  return c;
}

// args: levels, radius, threads. The all-pairs pyramid of a 440x1024 frame
// (RAFT-small: 4 levels, r=3; RAFT-large: 4 levels, r=4).
void BM_Kernels_CorrLookup(benchmark::State& st) {
  const int levels = int(st.range(0)), r = int(st.range(1));
  omp_set_num_threads(int(st.range(2)));
  const std::size_t HW = std::size_t(kH8) * kW8;
  std::vector<std::vector<float>> vol(levels);
  CorrPyramid pyr;
  pyr.levels = levels;
  int h = kH8, w = kW8;
  for (int l = 0; l < levels; ++l) {
    vol[l] = rnd(HW * h * w, 10 + l);
    pyr.data[l] = vol[l].data(), pyr.h[l] = h, pyr.w[l] = w;
    h /= 2, w /= 2;
  }
  auto coords = coords_for(kH8, kW8);
  const int d = 2 * r + 1;
  std::vector<float> out(std::size_t(levels) * d * d * HW + 16);
  for (auto _ : st) {
    corr_lookup_f32(pyr, kH8, kW8, coords.data(), r, out.data());
    benchmark::ClobberMemory();
  }
  st.counters["Msamples"] = benchmark::Counter(double(out.size() - 16) * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_CorrLookup)->Args({4, 3, 1})->Args({4, 3, 2})->Args({4, 4, 1})->Args({4, 4, 2})
    ->ArgNames({"L", "r", "thr"})->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

// args: C, levels, radius, threads: the alternate lookup on the pooled f2 pyramid.
void BM_Kernels_CorrLookupAlt(benchmark::State& st) {
  const int C = int(st.range(0)), levels = int(st.range(1)), r = int(st.range(2));
  omp_set_num_threads(int(st.range(3)));
  const std::size_t HW = std::size_t(kH8) * kW8;
  auto f1 = rnd(C * HW, 1);
  std::vector<std::vector<float>> f2(levels);
  FeaturePyramid fp;
  fp.levels = levels;
  int h = kH8, w = kW8;
  for (int l = 0; l < levels; ++l) {
    f2[l] = rnd(std::size_t(C) * h * w, 20 + l);
    fp.data[l] = f2[l].data(), fp.h[l] = h, fp.w[l] = w;
    h /= 2, w /= 2;
  }
  auto coords = coords_for(kH8, kW8);
  const int d = 2 * r + 1;
  std::vector<float> out(std::size_t(levels) * d * d * HW + 16);
  std::vector<float> scratch(corr_lookup_alt_scratch_floats(C, kH8, kW8, r) + 16);
  for (auto _ : st) {
    corr_lookup_alt_f32(f1.data(), C, kH8, kW8, fp, coords.data(), r, out.data(), scratch.data());
    benchmark::ClobberMemory();
  }
  // Useful work: one C-long dot per window tap, (2r+2)^2 taps per pixel and level.
  const double flops = 2.0 * C * (2 * r + 2) * (2 * r + 2) * double(HW) * levels;
  st.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pct_peak"] = benchmark::Counter(flops * 100.0 / fma_peak(), benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_CorrLookupAlt)->Args({128, 4, 3, 1})->Args({128, 4, 3, 2})->Args({256, 4, 4, 1})
    ->Args({256, 4, 4, 2})->ArgNames({"C", "L", "r", "thr"})->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

// The first pyramid pooling of the all-pairs volume: 7040 planes of 55x128.
void BM_Kernels_AvgPoolCorrVolume(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  const std::size_t HW = std::size_t(kH8) * kW8;
  auto in = rnd(HW * HW, 1);
  std::vector<float> out(HW * (kH8 / 2) * (kW8 / 2) + 16);
  for (auto _ : st) {
    avg_pool2x2_f32(in.data(), int(HW), kH8, kW8, out.data());
    benchmark::ClobberMemory();
  }
  st.SetBytesProcessed(int64_t(st.iterations()) * int64_t((HW * HW + out.size()) * 4));
}
BENCHMARK(BM_Kernels_AvgPoolCorrVolume)->Arg(1)->Arg(2)->ArgName("thr")->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

// Blur net pool1: 96 channels of conv1's 534x694 output (640x480 input, pad 30).
void BM_Kernels_MaxPoolCeilBlur(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  const int C = 96, H = 534, W = 694;
  auto in = rnd(std::size_t(C) * H * W, 1);
  std::vector<float> out(std::size_t(C) * ((H + 1) / 2) * ((W + 1) / 2) + 16);
  for (auto _ : st) {
    max_pool2x2_ceil_f32(in.data(), C, H, W, out.data());
    benchmark::ClobberMemory();
  }
  st.SetBytesProcessed(int64_t(st.iterations()) * int64_t((in.size() + out.size()) * 4));
}
BENCHMARK(BM_Kernels_MaxPoolCeilBlur)->Arg(1)->Arg(2)->ArgName("thr")->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

// RAFT-small's final flow upsampling 55x128 -> 440x1024 (x8).
void BM_Kernels_UpsampleBilinear8(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  auto in = rnd(2 * kH8 * kW8, 1);
  std::vector<float> out(2 * 64 * kH8 * kW8 + 16);
  for (auto _ : st) {
    upsample_bilinear_ac_f32(in.data(), 2, kH8, kW8, 8 * kH8, 8 * kW8, 8.f, out.data());
    benchmark::ClobberMemory();
  }
  st.SetBytesProcessed(int64_t(st.iterations()) * int64_t(out.size() * 4));
}
BENCHMARK(BM_Kernels_UpsampleBilinear8)->Arg(1)->Arg(2)->ArgName("thr")->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

// RAFT-large's convex upsampling at 55x128 (mask 576 channels).
void BM_Kernels_ConvexUpsample8(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  const std::size_t HW = std::size_t(kH8) * kW8;
  auto flow = rnd(2 * HW, 1), mask = rnd(576 * HW, 2, -4.f, 4.f);
  std::vector<float> out(2 * 64 * HW + 16);
  for (auto _ : st) {
    convex_upsample8_f32(flow.data(), mask.data(), kH8, kW8, out.data());
    benchmark::ClobberMemory();
  }
  st.counters["Mpix_out"] = benchmark::Counter(64e-6 * HW, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_ConvexUpsample8)->Arg(1)->Arg(2)->ArgName("thr")->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

// The blur net's decoder at 640x480: softmax over the 27 u and 53 v classes
// of the project weights, peak with the +-1 window (the subpixel decoder).
void BM_Kernels_SoftmaxPeak(benchmark::State& st) {
  omp_set_num_threads(int(st.range(1)));
  const int H = 480, W = 640, classes = int(st.range(0));
  const std::size_t plane = std::size_t(H) * W;
  auto scores = rnd(classes * plane, 1, -8.f, 8.f);
  std::vector<float> values(classes), value(plane + 16), mass(plane + 16);
  for (int k = 0; k < classes; ++k) values[k] = float(k);
  for (auto _ : st) {
    softmax_peak_f32(scores.data(), plane, classes, H, W, W, values.data(), 1, value.data(), mass.data(), W);
    benchmark::ClobberMemory();
  }
  st.counters["Mpix"] = benchmark::Counter(1e-6 * plane, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_SoftmaxPeak)->ArgsProduct({{27, 53}, {1, 2}})->ArgNames({"K", "thr"})->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

// Bilinear sampling of a 128-channel 1/8 map at one point per pixel (a warp).
void BM_Kernels_BilinearSample(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  const int C = 128;
  const std::size_t HW = std::size_t(kH8) * kW8;
  auto img = rnd(C * HW, 1);
  auto coords = coords_for(kH8, kW8);
  std::vector<float> out(C * HW + 16);
  for (auto _ : st) {
    bilinear_sample_zeros_f32(img.data(), C, kH8, kW8, coords.data(), coords.data() + HW, int(HW), out.data());
    benchmark::ClobberMemory();
  }
  st.counters["Msamples"] = benchmark::Counter(1e-6 * C * HW, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Kernels_BilinearSample)->Arg(1)->Arg(2)->ArgName("thr")->MeasureProcessCPUTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
