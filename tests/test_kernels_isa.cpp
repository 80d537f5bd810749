// Run-time ISA dispatch (kernels/isa.h): what is built and detected, the
// overrides and their errors. That each ISA copy computes the right thing is
// in the per-kernel tests, which run over every copy.
#include <gtest/gtest.h>

#include <cmath>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include "core/error.h"
#include "kernels/conv2d.h"
#include "kernels/isa.h"
#include "kernels/peak.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::kernels;

namespace {

struct CliRun {
  int rc = -1;
  std::string out;  // stdout and stderr together
};

CliRun run_cli(const std::string& env_and_args) {
  CliRun r;
  const std::string cmd = "env -u SHUTTERSCOPE_ISA -u SHUTTERSCOPE_ISA_CPU_CAP " + env_and_args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[512];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int st = pclose(p);
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

int lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

}  // namespace

TEST(KernelsIsa, NamesRoundTripAndUnknownNamesAreOneLineUsageErrors) {
  for (Isa i : {Isa::Avx512, Isa::Avx2, Isa::Neon, Isa::Scalar}) EXPECT_EQ(parse_isa(isa_name(i)), i);
  try {
    parse_isa("sse4");
    FAIL() << "parsed an unknown ISA";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::Usage);
    EXPECT_NE(std::string(e.what()).find("sse4"), std::string::npos);
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
  }
}

TEST(KernelsIsa, BuiltCopiesMatchTheArchitecture) {
  const std::vector<Isa>& c = compiled_isas();
  ASSERT_FALSE(c.empty());
  EXPECT_EQ(c.back(), Isa::Scalar) << "the scalar copy is always built, last";
#if defined(__x86_64__)
  EXPECT_EQ(c, (std::vector<Isa>{Isa::Avx512, Isa::Avx2, Isa::Scalar}));
#elif defined(__aarch64__)
  EXPECT_EQ(c, (std::vector<Isa>{Isa::Neon, Isa::Scalar}));
#endif
  const std::vector<Isa> s = supported_isas();
  ASSERT_FALSE(s.empty());
  EXPECT_EQ(best_isa(), s.front());
  EXPECT_TRUE(isa_supported(Isa::Scalar));
}

#if defined(__x86_64__) && defined(__linux__)
// CPUID + XGETBV detection against the kernel's view: Linux lists a vector
// extension in /proc/cpuinfo only when the CPU has it and the OS saves its
// register state, which is exactly what a copy needs.
TEST(KernelsIsa, DetectionAgreesWithProcCpuinfo) {
  std::ifstream f("/proc/cpuinfo");
  if (!f) GTEST_SKIP() << "no /proc/cpuinfo";
  std::string line;
  std::set<std::string> flags;
  while (std::getline(f, line))
    if (line.rfind("flags", 0) == 0) {
      std::istringstream is(line.substr(line.find(':') + 1));
      for (std::string w; is >> w;) flags.insert(w);
      break;
    }
  ASSERT_FALSE(flags.empty());
  auto all = [&](std::initializer_list<const char*> names) {
    for (const char* n : names)
      if (!flags.count(n)) return false;
    return true;
  };
  // x86-64-v3 and v4 as GCC defines them, less LZCNT: Linux lists it as
  // "abm", which some hypervisors' CPU models omit although CPUID reports it.
  const bool v3 = all({"avx", "avx2", "fma", "bmi1", "bmi2", "f16c", "movbe", "xsave", "sse4_2", "popcnt"});
  const bool v4 = v3 && all({"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"});
  EXPECT_EQ(isa_supported(Isa::Avx2), v3);
  EXPECT_EQ(isa_supported(Isa::Avx512), v4);
  EXPECT_FALSE(isa_supported(Isa::Neon));
}
#endif

TEST(KernelsIsa, SetIsaSwitchesAndScopedIsaRestores) {
  const Isa before = active_isa();
  for (Isa i : supported_isas()) {
    {
      ScopedIsa s(i);
      EXPECT_EQ(active_isa(), i);
      const float w = 2.f;
      Conv2dShape sh;
      sh.in_c = sh.out_c = 1;
      EXPECT_EQ(conv2d_pack(sh, &w, nullptr).isa, i) << "packs follow the active ISA";
    }
    EXPECT_EQ(active_isa(), before);
  }
}

TEST(KernelsIsa, AnIsaThisBinaryOrCpuLacksIsAOneLineErrorAndChangesNothing) {
  const Isa before = active_isa();
  std::vector<Isa> missing;
  for (Isa i : {Isa::Avx512, Isa::Avx2, Isa::Neon})
    if (!isa_supported(i)) missing.push_back(i);
  ASSERT_FALSE(missing.empty()) << "no CPU has both NEON and AVX";
  for (Isa i : missing) {
    try {
      set_isa(i);
      FAIL() << "set_isa(" << isa_name(i) << ") succeeded";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::Usage);
      const std::string m = e.what();
      EXPECT_NE(m.find(isa_name(i)), std::string::npos) << m;
      EXPECT_NE(m.find("scalar"), std::string::npos) << "names what would work: " << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
    EXPECT_EQ(active_isa(), before);
  }
}

// The environment variables end to end, through the CLI's --version line.
TEST(KernelsIsa, EnvironmentChoosesLowersAndRejects) {
  const std::string cli = test::cli_path();
  CliRun r = run_cli(cli + " --version");
  ASSERT_EQ(r.rc, 0) << r.out;
  EXPECT_NE(r.out.find(std::string("(kernels: ") + isa_name(best_isa()) + ")"), std::string::npos) << r.out;
  for (Isa i : supported_isas()) {
    r = run_cli(std::string("SHUTTERSCOPE_ISA=") + isa_name(i) + " " + cli + " --version");
    EXPECT_EQ(r.rc, 0) << r.out;
    EXPECT_NE(r.out.find(std::string("(kernels: ") + isa_name(i) + ")"), std::string::npos) << r.out;
  }
  r = run_cli("SHUTTERSCOPE_ISA=sse4 " + cli + " --version");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::Usage)) << r.out;
  EXPECT_EQ(lines(r.out), 1) << r.out;
  EXPECT_EQ(r.out.rfind("shutterscope: error: unknown kernel ISA 'sse4'", 0), 0u) << r.out;
#if defined(__x86_64__)
  r = run_cli("SHUTTERSCOPE_ISA=neon " + cli + " --version");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::Usage)) << r.out;
  EXPECT_EQ(lines(r.out), 1) << r.out;
  EXPECT_NE(r.out.find("SHUTTERSCOPE_ISA=neon: this binary has no neon kernels"), std::string::npos) << r.out;
  if (!isa_supported(Isa::Avx2)) GTEST_SKIP() << "the CPU-cap checks below need an AVX2 machine";
  // A CPU capped at AVX2 (as an older one would be): the default falls back,
  // asking for AVX-512 fails with one line instead of SIGILL.
  r = run_cli("SHUTTERSCOPE_ISA_CPU_CAP=avx2 " + cli + " --version");
  EXPECT_EQ(r.rc, 0) << r.out;
  EXPECT_NE(r.out.find("(kernels: avx2)"), std::string::npos) << r.out;
  r = run_cli("SHUTTERSCOPE_ISA_CPU_CAP=scalar " + cli + " --version");
  EXPECT_NE(r.out.find("(kernels: scalar)"), std::string::npos) << r.out;
  r = run_cli("SHUTTERSCOPE_ISA_CPU_CAP=avx2 SHUTTERSCOPE_ISA=avx512 " + cli + " --version");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::Usage)) << r.out;
  EXPECT_EQ(lines(r.out), 1) << r.out;
  EXPECT_EQ(r.out.rfind("shutterscope: error: SHUTTERSCOPE_ISA=avx512: this CPU lacks AVX-512", 0), 0u) << r.out;
  EXPECT_NE(r.out.find("(supported here: avx2, scalar)"), std::string::npos) << r.out;
#endif
}

// The yardstick of --profile's "% peak": a positive, finite rate for every ISA
// this machine runs, measured once per ISA and then the same value.
TEST(KernelIsa, FmaPeakIsMeasuredOncePerIsa) {
  for (const Isa isa : supported_isas()) {
    ScopedIsa scoped(isa);
    const double p = fma_peak_gflops_per_core();
    EXPECT_GT(p, 0.0) << isa_name(isa);
    EXPECT_TRUE(std::isfinite(p)) << isa_name(isa);
    EXPECT_EQ(fma_peak_gflops_per_core(), p) << isa_name(isa);
  }
}
