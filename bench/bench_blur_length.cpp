// The flow-guided blur source at 640x480 (the budget: <= 150 ms per
// frame on 2 threads, resampling included): flow probe, oriented resampling,
// the blur-length model and the per-pixel field, for a uniform 12 px pan
// (every sample inside the frame is measured): the default (at most 1024
// samples along the flow, 128 of them also read across it), the same
// without the across probes, 768 + 256, more samples, and stride 8. Reports wall time
// per frame and the patches the model ran on (along + across).
//   ss_bench --benchmark_filter=BM_FlowGuided
// Weights: weights/blurlength.h5 (speed does not depend on their values).
#include <benchmark/benchmark.h>
#include <omp.h>

#include <algorithm>

#include "bench_util.h"

#include "estimator/method/flow_guided.h"
#include "models/blurlength.h"
#include "nn/weights.h"

namespace {


void BM_FlowGuided(benchmark::State& st) {
  const int threads = int(st.range(0)), max_samples = int(st.range(1)), across = int(st.range(2)),
            motion_points = int(st.range(3));
  ss::models::BlurLength net(ss::nn::WeightStore::load(std::string(SS_SOURCE_DIR) + "/weights/blurlength.h5"));
  const ss::RgbImage img = ss::bench::random_frame(640, 480, 5);
  ss::nn::Tensor flow = ss::nn::Tensor::zeros({2, 480, 640});
  std::fill_n(flow.channel(0), flow.plane(), 12.f);
  ss::est::FlowGuidedParams p;
  p.max_samples = max_samples;
  p.across_probes = across;
  p.motion_points = motion_points;
  const int saved = omp_get_max_threads();
  omp_set_num_threads(threads);
  ss::est::FlowGuidedField f = ss::est::flow_guided_blur(img, flow, net, p);  // warm-up
  for (auto _ : st) benchmark::DoNotOptimize(f = ss::est::flow_guided_blur(img, flow, net, p));
  omp_set_num_threads(saved);
  int64_t run = 0;
  for (const auto& s : f.samples) run += s.fate != ss::est::SampleFate::FlowTooSmall && s.fate != ss::est::SampleFate::OffFrame &&
                                         s.fate != ss::est::SampleFate::Incoherent;
  st.counters["stride"] = f.stride;
  run += std::min<int64_t>(run, across);  // the across probes (all measurable here)
  run += 4 * int64_t(f.evidence.motion_points > 0 ? motion_points : 0);  // the motion check (at most)
  st.counters["patches_run"] = double(run);
  st.counters["GFLOP/s"] = benchmark::Counter(net.flops_per_patch() * double(run) / 1e9,
                                              benchmark::Counter::kIsIterationInvariantRate);
}

BENCHMARK(BM_FlowGuided)
    ->ArgNames({"threads", "max_samples", "across_probes", "motion_points"})
    ->Args({1, 1024, 128, 48})
    ->Args({2, 1024, 128, 48})
    ->Args({2, 1024, 0, 48})
    ->Args({2, 1024, 128, 0})
    ->Args({2, 768, 256, 48})
    ->Args({2, 2048, 128, 48})
    ->Args({2, 0, 128, 48})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(5);

}  // namespace
