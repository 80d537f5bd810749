#include "nn/heap.h"

#include <cstdint>
#include <cstdlib>  // defines __GLIBC__ where it applies
#include <fstream>
#include <limits>
#include <string>

#if defined(__GLIBC__)
#include <malloc.h>
#endif
#if defined(__linux__)
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>
#endif

namespace ss::nn {

void retain_freed_heap_memory() {
#if defined(__GLIBC__)
  // 1 GiB: above every tensor the models allocate outside their arenas, so
  // none of them is an mmap of its own; the same bound for trimming.
  constexpr int kThreshold = 1 << 30;
  mallopt(M_MMAP_THRESHOLD, kThreshold);
  mallopt(M_TRIM_THRESHOLD, kThreshold);
#endif
}

std::size_t back_heap_with_huge_pages(std::size_t reserve_bytes) {
#if defined(__GLIBC__) && defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr std::size_t kHugePage = std::size_t(2) << 20;
  constexpr int kGlibcDefaultTopPad = 128 * 1024;
  if (reserve_bytes < kHugePage || reserve_bytes > (std::size_t(1) << 30)) return 0;
  // M_TOP_PAD is what malloc adds to every sbrk: with the reserve there, the
  // probe's allocation grows the heap by the probe plus the reserve in one
  // step. The default comes back at once, so later growth is ordinary.
  mallopt(M_TOP_PAD, int(reserve_bytes));
  void* probe = std::malloc(kHugePage);
  mallopt(M_TOP_PAD, kGlibcDefaultTopPad);
  if (!probe) return 0;
  const std::uintptr_t page = std::uintptr_t(sysconf(_SC_PAGESIZE));
  const std::uintptr_t lo = std::uintptr_t(probe) / page * page;
  const std::uintptr_t hi = reinterpret_cast<std::uintptr_t>(sbrk(0));
  std::size_t advised = 0;
  // The probe lies below the heap's end only when it came from the heap;
  // where sbrk failed malloc mapped it elsewhere, and there is nothing to advise.
  if (hi > lo && hi - lo <= reserve_bytes + 2 * kHugePage &&
      madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE) == 0)
    advised = hi - lo;
  std::free(probe);  // stays in the heap: retain_freed_heap_memory() keeps the top untrimmed
  return advised;
#else
  (void)reserve_bytes;
  return 0;
#endif
}

namespace {

// The first number in a file (cgroup files hold "max" when unlimited).
bool read_number(const char* path, std::size_t& v) {
  std::ifstream f(path);
  std::string word;
  if (!(f >> word) || word.empty() || word[0] < '0' || word[0] > '9') return false;
  v = std::stoull(word);
  return true;
}

}  // namespace

std::size_t available_memory_bytes() {
  std::size_t avail = std::numeric_limits<std::size_t>::max();
#if defined(__linux__)
  {
    std::ifstream f("/proc/meminfo");
    std::string key;
    std::size_t kib = 0;
    while (f >> key >> kib) {
      if (key == "MemAvailable:") {
        avail = std::min(avail, kib * 1024);
        break;
      }
      f.ignore(std::numeric_limits<std::streamsize>::max(), '\n');
    }
  }
  rlimit as{};
  if (getrlimit(RLIMIT_AS, &as) == 0 && as.rlim_cur != RLIM_INFINITY) {
    const std::size_t used = address_space_bytes();
    avail = std::min(avail, std::size_t(as.rlim_cur) > used ? std::size_t(as.rlim_cur) - used : 0);
  }
  // The cgroup's charge includes its page cache, which the kernel reclaims
  // before it refuses memory: what counts is the anonymous part
  // (memory.stat's "anon"), else the whole charge.
  std::size_t max = 0, used = 0;
  if (read_number("/sys/fs/cgroup/memory.max", max)) {
    std::ifstream stat("/sys/fs/cgroup/memory.stat");
    std::string key;
    std::size_t value = 0;
    bool anon = false;
    while (stat >> key >> value)
      if (key == "anon") {
        used = value;
        anon = true;
        break;
      }
    if (anon || read_number("/sys/fs/cgroup/memory.current", used)) avail = std::min(avail, max > used ? max - used : 0);
  }
#endif
  return avail;
}

std::size_t address_space_bytes() {
#if defined(__linux__)
  std::ifstream statm("/proc/self/statm");  // first field: the address space in pages
  std::size_t pages = 0;
  if (statm >> pages) return pages * std::size_t(sysconf(_SC_PAGESIZE));
#endif
  return 0;
}

}  // namespace ss::nn
