// Weight loading: WeightStore::load in a forked child (the default: a
// corrupt file that crashes or hangs libhdf5 ends the child, not the tool;
// nn/child_process.h) against the same read in this process
// (SHUTTERSCOPE_HDF5_IN_PROCESS=1). Wall time per load, which is start-up
// time for every command.
//   ss_bench --benchmark_filter=BM_WeightStoreLoad
// Files: weights/blurlength.h5 (committed) and weights/raft-small.h5 when
// scripts/get-weights.sh has converted it (skipped otherwise).
#include <benchmark/benchmark.h>
#include <stdlib.h>

#include <fstream>

#include "nn/weights.h"

namespace {

void BM_WeightStoreLoad(benchmark::State& st, const char* file) {
  const std::string path = std::string(SS_SOURCE_DIR) + "/weights/" + file;
  if (!std::ifstream(path)) {
    st.SkipWithError(("absent: " + path).c_str());
    return;
  }
  const bool in_child = st.range(0) != 0;
  if (in_child)
    unsetenv("SHUTTERSCOPE_HDF5_IN_PROCESS");
  else
    setenv("SHUTTERSCOPE_HDF5_IN_PROCESS", "1", 1);
  size_t values = 0;
  for (auto _ : st) {
    const ss::nn::WeightStore ws = ss::nn::WeightStore::load(path);
    values = 0;
    for (const auto& kv : ws.tensors()) values += kv.second.data.size();
    benchmark::DoNotOptimize(values);
  }
  unsetenv("SHUTTERSCOPE_HDF5_IN_PROCESS");
  st.counters["MB"] = double(values) * 4 / 1e6;
}

BENCHMARK_CAPTURE(BM_WeightStoreLoad, blurlength, "blurlength.h5")->ArgName("in_child")->Arg(0)->Arg(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_WeightStoreLoad, raft_small, "raft-small.h5")->ArgName("in_child")->Arg(0)->Arg(1)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace
