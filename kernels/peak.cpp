#include "kernels/peak.h"

#include <time.h>

#include <algorithm>
#include <atomic>

#include "kernels/isa.h"
#include "kernels/isa_table.h"

namespace ss::kernels {

namespace {

volatile float g_sink = 0.f;

double thread_cpu_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

}  // namespace

double fma_peak_gflops_per_core() {
  // One slot per Isa value; a race only measures twice.
  static std::atomic<double> cached[4] = {0.0, 0.0, 0.0, 0.0};
  const Isa isa = active_isa();
  std::atomic<double>& slot = cached[int(isa)];
  if (slot.load() > 0) return slot.load();
  const KernelTable& t = kernel_table(isa);
  // 15-20 ms per run on the development machine, whatever the ISA.
  const long iters = isa == Isa::Scalar ? 8'000'000 : 10'000'000;
  double best = 0;
  float sink = 0.f;
  for (int run = 0; run < 3; ++run) {
    const double t0 = thread_cpu_seconds();
    const double flops = t.fma_peak_loop(iters, &sink);
    const double s = thread_cpu_seconds() - t0;
    if (s > 0) best = std::max(best, flops / s);
  }
  g_sink = sink;  // keeps the chains' results alive
  slot.store(best * 1e-9);
  return slot.load();
}

}  // namespace ss::kernels
