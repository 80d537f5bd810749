// retain_freed_heap_memory(): a frame-sized block freed and allocated again is
// served from memory the process already has, without new page faults (the
// cost it exists to remove: ~11 us per fault in our VMs, BENCHMARKS.md).
// The block is 41 MB, the flow (2,H,W) plus blur field (3,H,W) of a 1080p
// frame: above the 32 MB up to which glibc's own dynamic threshold adapts,
// so without the policy every round is a fresh mmap. (Smaller blocks fault
// again only under the estimator's mix of sizes, which a unit test does not
// reproduce; BENCHMARKS.md has that measurement.)
// back_heap_with_huge_pages(): a block allocated in the reserve lies in a
// mapping advised for transparent huge pages.
#include <gtest/gtest.h>
#include <sys/mman.h>
#include <sys/resource.h>

#include <cstring>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "nn/heap.h"

namespace {

long minor_faults() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_minflt;
}

// Allocates, touches and frees the block `rounds` times; returns the page
// faults of the rounds after the first.
long faults_of_reallocations(int rounds) {
  constexpr std::size_t kBytes = std::size_t(5) * 1920 * 1080 * 4;
  long before = 0;
  for (int r = 0; r < rounds; ++r) {
    if (r == 1) before = minor_faults();
    std::vector<char> block(kBytes);  // value-initialised: every page is written
    block[kBytes - 1] = char(r);
    volatile char sink = block[kBytes / 2];
    (void)sink;
  }
  return minor_faults() - before;
}

TEST(HeapPolicy, FreedFrameSizedBlocksAreReusedWithoutPageFaults) {
#if !defined(__GLIBC__)
  GTEST_SKIP() << "the policy is glibc's mallopt; a no-op elsewhere";
#else
  ss::nn::retain_freed_heap_memory();
  const long faults = faults_of_reallocations(6);
  // Without the policy each round maps the block afresh: ~10000 faults a
  // round (4 KiB pages). With it, the heap keeps the pages.
  EXPECT_LT(faults, 500) << "freed 41 MB blocks come back as fresh pages: " << faults << " faults in 5 rounds";
#endif
}

// The kernel's THP mode, "always", "madvise" or "never" (the bracketed one),
// or "" where the kernel has no transparent huge pages.
std::string thp_mode() {
  std::ifstream f("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string line;
  if (!std::getline(f, line)) return "";
  const auto a = line.find('['), b = line.find(']');
  return a == std::string::npos || b == std::string::npos ? "" : line.substr(a + 1, b - a - 1);
}

// The VmFlags of the mapping that holds `p` (/proc/self/smaps), "" if none.
std::string vm_flags_of(const void* p) {
  std::ifstream f("/proc/self/smaps");
  std::string line;
  const auto a = reinterpret_cast<std::uintptr_t>(p);
  bool inside = false;
  while (std::getline(f, line)) {
    unsigned long lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (line.find(':') == std::string::npos || line.find('-') < line.find(':')) {
      if (head >> std::hex >> lo >> dash >> hi && dash == '-') inside = a >= lo && a < hi;
      continue;
    }
    if (inside && line.rfind("VmFlags:", 0) == 0) return line.substr(8);
  }
  return "";
}

// What the function controls is the advice: the mapping that holds a block
// allocated after it is marked for huge pages ("hg" in VmFlags). Whether
// the kernel then hands out 2 MiB pages depends on its free, unfragmented
// memory (a first version counted the faults and failed in one CI run that
// got 1028 for 16 MiB instead of ~10), so the count is only recorded.
TEST(HeapPolicy, BlocksAllocatedInTheReserveAreAdvisedForHugePages) {
#if !defined(__GLIBC__) || !defined(__linux__)
  GTEST_SKIP() << "the reserve is glibc's heap on Linux; a no-op elsewhere";
#else
  const std::string mode = thp_mode();
  if (mode != "always" && mode != "madvise")
    GTEST_SKIP() << "this kernel's transparent huge pages are '" << (mode.empty() ? "absent" : mode)
                 << "': the advice is ignored there by design";
  {
    // Where a plain madvise does not show in smaps either (qemu-user accepts
    // the call and drops it), the advice cannot be observed: skip.
    const std::size_t n = std::size_t(4) << 20;
    void* m = mmap(nullptr, n, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    ASSERT_NE(m, MAP_FAILED);
    const bool shown = madvise(m, n, MADV_HUGEPAGE) == 0 &&
                       (" " + vm_flags_of(static_cast<char*>(m) + n / 2) + " ").find(" hg ") != std::string::npos;
    munmap(m, n);
    if (!shown) GTEST_SKIP() << "madvise(MADV_HUGEPAGE) does not show in /proc/self/smaps here (an emulator?)";
  }
  ss::nn::retain_freed_heap_memory();
  constexpr std::size_t kBytes = std::size_t(16) << 20;  // RAFT-small's weights and their packed forms
  std::vector<char> before_reserve(kBytes / 4);
  const std::string flags_before = vm_flags_of(before_reserve.data());
  const std::size_t advised = ss::nn::back_heap_with_huge_pages(std::size_t(64) << 20);
  // Less than the reserve only where the heap already had that much free at
  // its top (an earlier test in this process freed a large block there).
  ASSERT_GE(advised, kBytes) << "the heap did not grow by the reserve, or madvise failed";
  const long faults_before = minor_faults();
  std::vector<char> block(kBytes);  // value-initialised: every page is written
  const long faults = minor_faults() - faults_before;
  const std::string flags = vm_flags_of(block.data() + kBytes / 2);
  ASSERT_FALSE(flags.empty()) << "no mapping holds the block";
  EXPECT_NE((" " + flags + " ").find(" hg "), std::string::npos) << "VmFlags:" << flags;
  EXPECT_EQ((" " + flags_before + " ").find(" hg "), std::string::npos)
      << "the heap was advised before the call: the test shows nothing (VmFlags:" << flags_before << ")";
  RecordProperty("faults_for_16_MiB", std::to_string(faults));  // 4096 with 4 KiB pages
#endif
}

}  // namespace
