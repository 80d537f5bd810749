// Which instruction set the optimized kernels run on, chosen at run time.
//
// The optimized kernel sources (kernels/*_isa.cpp) are compiled once per ISA
// with that ISA's compiler flags, each copy in its own namespace
// (ss::kernels::isa_avx512, isa_avx2, isa_neon, isa_scalar), and a table of
// entry points per copy (kernels/isa_table.h). The public kernels dispatch
// through the table of the active ISA: by default the best one this CPU and
// OS support (CPUID + XGETBV through __builtin_cpu_supports on x86), lowered
// by SHUTTERSCOPE_ISA=avx512|avx2|scalar|neon or set_isa() for tests and
// audits. This is independent of the reference mode (kernel_path.h), which
// bypasses the optimized kernels altogether.
#pragma once
#include <string>
#include <vector>

namespace ss::kernels {

// Ordered from the most portable up; a path needs everything its name says:
//   Avx512: AVX-512 F+BW+DQ+VL+CD with AVX2/FMA/BMI2 (x86-64-v4) and the OS
//           saving the zmm/opmask state,
//   Avx2:   AVX2+FMA with BMI1/2, F16C, LZCNT, MOVBE (x86-64-v3) and the OS
//           saving the ymm state,
//   Neon:   AArch64 Advanced SIMD (always present there),
//   Scalar: no vector extension beyond the architecture's baseline.
enum class Isa { Scalar, Neon, Avx2, Avx512 };

const char* isa_name(Isa isa);
// "avx512" | "avx2" | "neon" | "scalar"; anything else throws ss::Error (Usage).
Isa parse_isa(const std::string& name);

// Built into this binary for its architecture (x86-64: avx512, avx2, scalar;
// aarch64: neon, scalar; others: scalar), best first.
const std::vector<Isa>& compiled_isas();
// Built in and usable on this CPU and OS.
bool isa_supported(Isa isa);
// compiled_isas() filtered by isa_supported(), best first.
std::vector<Isa> supported_isas();
// The first of supported_isas().
Isa best_isa();

// The ISA new kernels calls and new weight packs use. On first use it is
// SHUTTERSCOPE_ISA if set (an ISA this CPU lacks, or an unknown name, throws
// ss::Error with one line), else best_isa().
Isa active_isa();
// Throws ss::Error (Usage) for an ISA that is not in supported_isas().
// Weights packed earlier keep the ISA they were packed for (conv2d.h).
void set_isa(Isa isa);

// Restores the previous ISA when it goes out of scope (tests, audits).
class ScopedIsa {
 public:
  explicit ScopedIsa(Isa isa) : saved_(active_isa()) { set_isa(isa); }
  ~ScopedIsa() { set_isa(saved_); }
  ScopedIsa(const ScopedIsa&) = delete;
  ScopedIsa& operator=(const ScopedIsa&) = delete;

 private:
  Isa saved_;
};

}  // namespace ss::kernels
