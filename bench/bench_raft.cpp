// RAFT-small and RAFT-large at 440x1024 (Sintel padded), 12 iterations, on 1
// and 2 threads: the whole model per frame pair, plus the Profiler's per-stage
// seconds as counters. Weights are seeded random values shaped by the model's
// manifest (speed does not depend on their values), so no files are needed.
//
//   ss_bench --benchmark_filter=Raft --benchmark_repetitions=3
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cmath>
#include <random>

#include "bench/textured_frame.h"
#include "models/raft.h"
#include "nn/profiler.h"

using namespace ss;

namespace {

nn::WeightStore random_store(const std::string& variant, uint32_t seed) {
  std::mt19937 rng(seed);
  std::map<std::string, nn::WeightTensor> t;
  for (const nn::ManifestEntry& e : models::Raft::manifest(variant)) {
    nn::WeightTensor w;
    w.shape = e.shape;
    w.dtype = "float32";
    w.data.resize(std::size_t(w.numel()));
    const auto ends = [&](const char* s) {
      const std::string suf(s);
      return e.name.size() >= suf.size() && e.name.compare(e.name.size() - suf.size(), suf.size(), suf) == 0;
    };
    // Kaiming-like conv weights keep activations in range through 12 iterations.
    const double fan_in = e.shape.size() == 4 ? double(e.shape[1] * e.shape[2] * e.shape[3]) : 1.0;
    std::uniform_real_distribution<float> u(-1.f, 1.f);
    for (float& v : w.data) {
      if (ends(".running_var")) v = 1.f + 0.5f * std::fabs(u(rng));
      else if (ends(".running_mean") || ends(".bias")) v = 0.05f * u(rng);
      else if (e.shape.size() == 1) v = 1.f + 0.1f * u(rng);  // BN gamma
      else v = float(std::sqrt(3.0 / fan_in)) * u(rng);
    }
    t[e.name] = std::move(w);
  }
  // The alias BN copies must equal their originals, as in a real file.
  for (auto& [name, w] : t) {
    const auto pos = name.find(".norm3.");
    if (pos == std::string::npos || name.rfind("cnet.", 0) != 0) continue;
    const std::string orig = name.substr(0, pos) + ".downsample.1." + name.substr(pos + 7);
    if (t.count(orig)) w.data = t[orig].data;
  }
  return nn::WeightStore::from_tensors(std::move(t), {{"format", "shutterscope-weights"},
                                                      {"format_version", "1"},
                                                      {"model", "raft"},
                                                      {"variant", variant}});
}

ss::RgbImage frame(int w, int h, int dx, int dy) { return ss::bench::textured_frame(w, h, dx, dy); }

void BM_Raft(benchmark::State& st, const std::string& variant) {
  const int threads = int(st.range(0));
  omp_set_num_threads(threads);
  const int W = 1024, H = 440, iters = 12;
  models::Raft model(random_store(variant, 1234));
  model.options().iterations = iters;
  const ss::RgbImage a = frame(W, H, 0, 0), b = frame(W, H, 3, 2);
  model.flow(a, b);  // plans the arena and warms caches
  nn::Profiler& prof = nn::Profiler::instance();
  prof.reset();
  prof.enable(true);
  for (auto _ : st) benchmark::DoNotOptimize(model.flow(a, b).data());
  prof.enable(false);
  const double n = double(st.iterations());
  for (const nn::StageStats& s : prof.stages()) st.counters[s.name + " [s]"] = s.seconds / n;
  st.counters["GFLOP/s"] = benchmark::Counter(model.flops(H, W, iters) * n / 1e9, benchmark::Counter::kIsRate);
  st.counters["arena MiB"] = double(model.arena_bytes()) / (1 << 20);
  st.counters["threads"] = threads;
  st.SetLabel(model.name() + " 440x1024 12 iters");
  prof.reset();
}

}  // namespace

BENCHMARK_CAPTURE(BM_Raft, small, std::string("small"))
    ->Arg(1)
    ->Arg(2)
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Raft, large, std::string("large"))
    ->Arg(1)
    ->Arg(2)
    ->Iterations(1)
    ->Unit(benchmark::kSecond)
    ->UseRealTime();
