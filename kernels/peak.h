// The measured floating-point peak of this machine for the active kernel ISA,
// the yardstick of `--profile`'s "% peak" column and of the benchmarks.
#pragma once

namespace ss::kernels {

// FLOPs per CPU-second of one thread running the active ISA's FMA loop
// (kernels/peak_isa.cpp): the best of three runs of 15-20 ms each, measured
// on first use for each ISA and then remembered. GFLOP/s, > 0.
double fma_peak_gflops_per_core();

}  // namespace ss::kernels
