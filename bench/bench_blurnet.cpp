// Blur-net inference at 640x480: 1 and 2 threads, whole frame and tiled
// (256 px tiles: 128 px cores with 64 px overlap). Reports wall time per
// frame, CPU time, FLOP rate, the arena high-water mark (the planned peak of
// activations + scratch) and the process's getrusage max RSS so far (monotone
// over the run, so read it on the first benchmark of each process).
//   ss_bench --benchmark_filter=BM_BlurNet
// Weights: weights/blurnet.h5 (the committed project-slim net); speed does
// not depend on the values, only on the widths in the file.
#include <benchmark/benchmark.h>
#include <omp.h>
#include <sys/resource.h>

#include "bench_util.h"

#include "models/blurnet.h"
#include "nn/weights.h"

namespace {


void BM_BlurNet(benchmark::State& st) {
  const int threads = int(st.range(0)), tile = int(st.range(1));
  const std::string path = std::string(SS_SOURCE_DIR) + "/weights/blurnet.h5";
  const ss::nn::WeightStore ws = ss::nn::WeightStore::load(path);
  ss::models::BlurNet net(ws, {ss::models::BlurDecode::Subpixel, tile});
  const ss::RgbImage img = ss::bench::random_frame(640, 480, 3);
  const int saved = omp_get_max_threads();
  omp_set_num_threads(threads);
  net.blur(img);  // warm-up: first-touch of the arena
  for (auto _ : st) benchmark::DoNotOptimize(net.blur(img));
  omp_set_num_threads(saved);
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  st.counters["GFLOP/s"] = benchmark::Counter(net.flops(480, 640) / 1e9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["arena_MiB"] = double(net.arena_high_water()) / (1 << 20);
  st.counters["maxrss_MiB"] = double(ru.ru_maxrss) / 1024;
}

BENCHMARK(BM_BlurNet)
    ->ArgNames({"threads", "tile"})
    ->Args({1, 0})
    ->Args({2, 0})
    ->Args({1, 256})
    ->Args({2, 256})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->MeasureProcessCPUTime()
    ->Iterations(3);

}  // namespace
