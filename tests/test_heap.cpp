// retain_freed_heap_memory(): a frame-sized block freed and allocated again is
// served from memory the process already has, without new page faults (the
// cost it exists to remove: ~11 us per fault in our VMs, BENCHMARKS.md).
// The block is 41 MB, the flow (2,H,W) plus blur field (3,H,W) of a 1080p
// frame: above the 32 MB up to which glibc's own dynamic threshold adapts,
// so without the policy every round is a fresh mmap. (Smaller blocks fault
// again only under the estimator's mix of sizes, which a unit test does not
// reproduce; BENCHMARKS.md has that measurement.)
// back_heap_with_huge_pages(): the first touch of a block allocated in the
// reserve is faulted in 2 MiB pages, not 4 KiB ones.
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstring>
#include <fstream>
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

TEST(HeapPolicy, BlocksInTheHugePageReserveFaultIn2MiBPages) {
#if !defined(__GLIBC__) || !defined(__linux__)
  GTEST_SKIP() << "the reserve is glibc's heap on Linux; a no-op elsewhere";
#else
  const std::string mode = thp_mode();
  if (mode != "always" && mode != "madvise")
    GTEST_SKIP() << "this kernel's transparent huge pages are '" << (mode.empty() ? "absent" : mode)
                 << "': the advice is ignored there by design";
  ss::nn::retain_freed_heap_memory();
  const std::size_t advised = ss::nn::back_heap_with_huge_pages(std::size_t(64) << 20);
  constexpr std::size_t kBytes = std::size_t(16) << 20;  // RAFT-small's weights and their packed forms
  // Less than the reserve only where the heap already had that much free at
  // its top (an earlier test in this process freed a large block there).
  ASSERT_GE(advised, kBytes) << "the heap did not grow by the reserve, or madvise failed";
  const long before = minor_faults();
  std::vector<char> block(kBytes);  // value-initialised: every page is written
  volatile char sink = block[kBytes / 2];
  (void)sink;
  const long faults = minor_faults() - before;
  // 4 KiB pages: 4096 faults; 2 MiB pages: 8 or 9, plus a few for the
  // 4 KiB ends of the reserve that are not whole aligned huge pages.
  EXPECT_LT(faults, 1024) << "a 16 MiB block in the reserve took " << faults << " page faults";
#endif
}

}  // namespace
