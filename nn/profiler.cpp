#include "nn/profiler.h"

#include <cstdio>

#include "kernels/conv2d.h"
#include "kernels/isa.h"
#include "kernels/kernel_path.h"

namespace ss::nn {

Profiler& Profiler::instance() {
  static Profiler p;
  return p;
}

void Profiler::add(const char* stage, double seconds, double flops) {
  for (auto& s : stages_)
    if (s.name == stage) {
      s.seconds += seconds;
      s.flops += flops;
      ++s.calls;
      return;
    }
  stages_.push_back({stage, seconds, flops, 1});
}

std::string Profiler::table(double peak_gflops) const {
  double total = 0;
  for (const auto& s : stages_) total += s.seconds;
  std::string out;
  char line[256];
  // Which kernels produced these times: the scalar references, or an ISA copy.
  std::snprintf(line, sizeof line, "kernels: %s\n",
                kernels::reference_mode() ? "scalar reference" : kernels::isa_name(kernels::active_isa()));
  out += line;
  std::snprintf(line, sizeof line, "%-18s %10s %7s %9s %8s %7s\n", "stage", "time [ms]", "share", "GFLOP/s",
                "% peak", "calls");
  out += line;
  for (const auto& s : stages_) {
    const double gf = s.seconds > 0 ? s.flops / s.seconds * 1e-9 : 0;
    std::snprintf(line, sizeof line, "%-18s %10.1f %6.1f%% %9.1f %7s %7lld\n", s.name.c_str(), s.seconds * 1e3,
                  total > 0 ? 100 * s.seconds / total : 0, gf,
                  (peak_gflops > 0 && s.flops > 0) ? (std::to_string(int(100 * gf / peak_gflops + 0.5)) + "%").c_str()
                                                   : "-",
                  static_cast<long long>(s.calls));
    out += line;
  }
  std::snprintf(line, sizeof line, "%-18s %10.1f\n", "total", total * 1e3);
  out += line;
  if (!kernels::reference_mode() && kernels::conv_algo() == kernels::ConvAlgo::Auto)
    out += "GFLOP/s counts direct-convolution FLOPs; Winograd layers (3x3, 1x5, 5x1) do 4/9 or 3/5 of the\n"
           "multiplies, so their stages can show more than 100% of the FMA peak\n";
  return out;
}

}  // namespace ss::nn
