// retain_freed_heap_memory(): a frame-sized block freed and allocated again is
// served from memory the process already has, without new page faults (the
// cost it exists to remove: ~11 us per fault in our VMs, BENCHMARKS.md).
// The block is 41 MB, the flow (2,H,W) plus blur field (3,H,W) of a 1080p
// frame: above the 32 MB up to which glibc's own dynamic threshold adapts,
// so without the policy every round is a fresh mmap. (Smaller blocks fault
// again only under the estimator's mix of sizes, which a unit test does not
// reproduce; BENCHMARKS.md has that measurement.)
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstring>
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

}  // namespace
