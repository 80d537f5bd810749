// Run-time choice of the kernels' ISA copy (isa.h) and the table of copies
// built into this binary (isa_table.h). CMake defines SS_BUILT_ISA_<NAME> for
// every copy it compiled (kernels/*_isa.cpp, one object library per ISA).
#include "kernels/isa.h"

#include <atomic>
#include <cstdlib>
#include <mutex>
#if defined(__x86_64__) && defined(__clang__) && __clang_major__ < 16
#include <cpuid.h>
#endif

#include "core/error.h"
#include "kernels/isa_table.h"

namespace ss::kernels {

#if SS_BUILT_ISA_AVX512
SS_DECLARE_KERNEL_TABLE(isa_avx512)
#endif
#if SS_BUILT_ISA_AVX2
SS_DECLARE_KERNEL_TABLE(isa_avx2)
#endif
#if SS_BUILT_ISA_NEON
SS_DECLARE_KERNEL_TABLE(isa_neon)
#endif
SS_DECLARE_KERNEL_TABLE(isa_scalar)

namespace {

// Testing aid: SHUTTERSCOPE_ISA_CPU_CAP=<isa> makes this process behave as if
// the CPU had nothing beyond <isa> (x86: avx2 -> no AVX-512; scalar -> no
// AVX), so the automatic fallback and the "CPU lacks" error can be exercised
// on any machine. It can only take features away.
int cpu_cap() {
  static const int cap = [] {
    const char* e = std::getenv("SHUTTERSCOPE_ISA_CPU_CAP");
    return (e && *e) ? int(parse_isa(e)) : int(Isa::Avx512);
  }();
  return cap;
}

bool cpu_has_uncapped(Isa isa);
bool cpu_has(Isa isa) { return int(isa) <= cpu_cap() && cpu_has_uncapped(isa); }

// What the CPU and the OS provide. On x86 the copies are compiled with
// -march=x86-64-v4 / -march=x86-64-v3, so the test is the same feature level:
// libgcc's __builtin_cpu_supports reads CPUID and reports AVX/AVX-512 only
// when XGETBV says the OS saves the ymm / zmm+opmask state.
#if defined(__x86_64__) && defined(__clang__) && __clang_major__ < 16
// clang before 16 (the fuzz build, docs/ROBUSTNESS.md) names no feature
// levels in __builtin_cpu_supports: the same levels feature by feature. Its
// runtime reports AVX/AVX2/FMA and AVX-512 only when XGETBV says the OS saves
// the state, as libgcc does; F16C, MOVBE and LZCNT, which it does not name,
// come from CPUID (leaf 1 ECX bits 29 and 22, leaf 0x80000001 ECX bit 5).
bool clang_feature_level(Isa isa) {
  __builtin_cpu_init();
  unsigned a = 0, b = 0, c1 = 0, d = 0, c81 = 0;
  if (!__get_cpuid(1, &a, &b, &c1, &d) || !__get_cpuid(0x80000001, &a, &b, &c81, &d)) return false;
  const bool v3 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi") &&
                  __builtin_cpu_supports("bmi2") && (c1 >> 29 & 1) && (c1 >> 22 & 1) && (c81 >> 5 & 1);
  if (isa == Isa::Avx2) return v3;
  return v3 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512cd");
}
#endif

bool cpu_has_uncapped(Isa isa) {
  switch (isa) {
    case Isa::Scalar: return true;
    case Isa::Neon:
#if defined(__aarch64__)
      return true;  // Advanced SIMD is mandatory in AArch64
#else
      return false;
#endif
    case Isa::Avx2:
    case Isa::Avx512:
#if defined(__x86_64__) && defined(__clang__) && __clang_major__ < 16
      return clang_feature_level(isa);
#elif defined(__x86_64__) && defined(__GNUC__)
      __builtin_cpu_init();  // may run before libgcc's constructor (static initialisers)
      return isa == Isa::Avx512 ? __builtin_cpu_supports("x86-64-v4") != 0 : __builtin_cpu_supports("x86-64-v3") != 0;
#else
      return false;
#endif
  }
  return false;
}

const char* isa_needs(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return "AVX-512 F/BW/DQ/VL/CD with AVX2+FMA (x86-64-v4) and OS support of the zmm state";
    case Isa::Avx2: return "AVX2+FMA with BMI1/2, F16C, LZCNT, MOVBE (x86-64-v3) and OS support of the ymm state";
    case Isa::Neon: return "an AArch64 CPU";
    case Isa::Scalar: break;
  }
  return "nothing";
}

bool compiled(Isa isa) {
  for (Isa i : compiled_isas())
    if (i == isa) return true;
  return false;
}

std::string names(const std::vector<Isa>& v) {
  std::string s;
  for (Isa i : v) s += (s.empty() ? "" : ", ") + std::string(isa_name(i));
  return s;
}

// One line naming what was asked, what is missing and what would work.
void check_supported(Isa isa, const char* what) {
  if (!compiled(isa))
    throw Error(ErrorKind::Usage, std::string(what) + isa_name(isa) + ": this binary has no " + isa_name(isa) +
                                      " kernels (built: " + names(compiled_isas()) + ")");
  if (!cpu_has(isa))
    throw Error(ErrorKind::Usage, std::string(what) + isa_name(isa) + ": this CPU lacks " + isa_needs(isa) +
                                      " (supported here: " + names(supported_isas()) + ")");
}

constexpr int kUnset = -1;
std::atomic<int> g_isa{kUnset};
std::mutex g_init;

}  // namespace

const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return "avx512";
    case Isa::Avx2: return "avx2";
    case Isa::Neon: return "neon";
    case Isa::Scalar: return "scalar";
  }
  return "?";
}

Isa parse_isa(const std::string& name) {
  for (Isa i : {Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Scalar})
    if (name == isa_name(i)) return i;
  throw Error(ErrorKind::Usage, "unknown kernel ISA '" + name + "' (one of avx512, avx2, neon, scalar)");
}

const std::vector<Isa>& compiled_isas() {
  static const std::vector<Isa> v = {
#if SS_BUILT_ISA_AVX512
      Isa::Avx512,
#endif
#if SS_BUILT_ISA_AVX2
      Isa::Avx2,
#endif
#if SS_BUILT_ISA_NEON
      Isa::Neon,
#endif
      Isa::Scalar};
  return v;
}

bool isa_supported(Isa isa) { return compiled(isa) && cpu_has(isa); }

std::vector<Isa> supported_isas() {
  std::vector<Isa> v;
  for (Isa i : compiled_isas())
    if (cpu_has(i)) v.push_back(i);
  return v;
}

Isa best_isa() { return supported_isas().front(); }

Isa active_isa() {
  const int cur = g_isa.load(std::memory_order_acquire);
  if (cur != kUnset) return Isa(cur);
  std::lock_guard<std::mutex> lock(g_init);
  if (g_isa.load(std::memory_order_relaxed) == kUnset) {
    // Throws (and stays unset, so every later call throws the same line) for
    // a bad SHUTTERSCOPE_ISA.
    Isa isa = best_isa();
    const char* e = std::getenv("SHUTTERSCOPE_ISA");
    if (e && *e) {
      isa = parse_isa(e);
      check_supported(isa, "SHUTTERSCOPE_ISA=");
    }
    g_isa.store(int(isa), std::memory_order_release);
  }
  return Isa(g_isa.load(std::memory_order_relaxed));
}

void set_isa(Isa isa) {
  check_supported(isa, "kernel ISA ");
  std::lock_guard<std::mutex> lock(g_init);
  g_isa.store(int(isa), std::memory_order_release);
}

const KernelTable& kernel_table(Isa isa) {
  switch (isa) {
#if SS_BUILT_ISA_AVX512
    case Isa::Avx512: return isa_avx512::kTable;
#endif
#if SS_BUILT_ISA_AVX2
    case Isa::Avx2: return isa_avx2::kTable;
#endif
#if SS_BUILT_ISA_NEON
    case Isa::Neon: return isa_neon::kTable;
#endif
    case Isa::Scalar: return isa_scalar::kTable;
    default: break;
  }
  throw Error(ErrorKind::Internal, std::string("kernel_table: no ") + isa_name(isa) + " kernels in this binary");
}

}  // namespace ss::kernels
