// RAFT's update iterations must not touch the heap: everything they use was
// planned into the arena before the loop (models/raft.h). This test replaces
// the process-wide allocator entry points (operator new/delete in all their
// forms, and malloc/calloc/realloc/free/aligned_alloc/posix_memalign/memalign)
// with counting wrappers that forward to glibc's own implementation, and counts
// every call made by any thread (OpenMP workers included) between the
// iteration hook's k = 0 and k = iters, i.e. from the first iteration's start
// to the last one's end.
//
// Counting is off outside count_start()/count_stop(), so the rest of ss_tests
// (one process) is unaffected except for one relaxed atomic load per call.
//
// Result (GCC 12 libgomp, 125x131 fixture, 12 iterations): no heap call at
// all with 2 threads; with 1 thread none from our code, but libgomp memaligns
// and frees its team struct once per parallel region (133 pairs for
// RAFT-small, 194 for RAFT-large, 1568 bytes each), which the test reports
// and tolerates as balanced pairs (see the note in the loop test).
// Interposing malloc works because the executable's definitions take
// precedence over libc's for every shared library in the process; the
// __libc_* entry points are glibc's real allocator, so memory from either side
// can be freed by the other.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <new>
#include <sstream>
#include <string>

#include "models/raft.h"
#include "nn/profiler.h"
#include "tests/golden.h"
#include "tests/test_env.h"

#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
#define SS_COUNTING_ALLOCATOR 1
#endif

#ifdef SS_COUNTING_ALLOCATOR
#include <dlfcn.h>
#include <link.h>
#include <malloc.h>

extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void __libc_free(void*);
void* __libc_memalign(size_t, size_t);
}

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long> g_allocs{0}, g_frees{0};

// Distinct call sites (return addresses) with their counts, filled lock-free
// by any thread and resolved with dladdr after counting stops (resolving
// inside the allocator could itself allocate). A full table leaves the site
// unrecorded, which result() reports as a site outside every library.
constexpr int kSites = 64;
struct Site {
  std::atomic<void*> pc{nullptr};
  std::atomic<long> calls{0};
  std::atomic<size_t> bytes{0};
};
Site g_alloc_sites[kSites], g_free_sites[kSites];
std::atomic<long> g_alloc_overflow{0}, g_free_overflow{0};

inline void record(Site* table, std::atomic<long>& overflow, void* pc, size_t bytes) {
  for (int i = 0; i < kSites; ++i) {
    void* cur = table[i].pc.load(std::memory_order_acquire);
    if (cur == nullptr && table[i].pc.compare_exchange_strong(cur, pc, std::memory_order_acq_rel)) cur = pc;
    if (cur == pc) {
      table[i].calls.fetch_add(1, std::memory_order_relaxed);
      table[i].bytes.fetch_add(bytes, std::memory_order_relaxed);
      return;
    }
  }
  overflow.fetch_add(1, std::memory_order_relaxed);
}

// libgomp's text range, so that an allocation made by the OpenMP runtime is
// told apart from ours without calling dladdr inside the allocator.
std::atomic<uintptr_t> g_gomp_lo{0}, g_gomp_hi{0};
// Blocks libgomp allocated while counting: a free of one of them is the
// runtime's too, whoever the (tail-calling) caller of free() appears to be.
constexpr int kGompPtrs = 64;
std::atomic<void*> g_gomp_ptrs[kGompPtrs];
std::atomic<long> g_gomp_allocs{0}, g_gomp_frees{0};

inline bool pc_in_gomp(void* pc) {
  const uintptr_t x = reinterpret_cast<uintptr_t>(pc);
  return x >= g_gomp_lo.load(std::memory_order_relaxed) && x < g_gomp_hi.load(std::memory_order_relaxed);
}

inline void* note_alloc(size_t bytes, void* site, void* p) {
  if (!p || !g_counting.load(std::memory_order_relaxed)) return p;
  g_allocs.fetch_add(1, std::memory_order_relaxed);
  record(g_alloc_sites, g_alloc_overflow, site, bytes);
  if (pc_in_gomp(site)) {
    g_gomp_allocs.fetch_add(1, std::memory_order_relaxed);
    for (int i = 0; i < kGompPtrs; ++i) {
      void* expected = nullptr;
      if (g_gomp_ptrs[i].compare_exchange_strong(expected, p)) break;
    }
  }
  return p;
}
inline void counted_free(void* p, void* site) {
  if (p && g_counting.load(std::memory_order_relaxed)) {
    g_frees.fetch_add(1, std::memory_order_relaxed);
    record(g_free_sites, g_free_overflow, site, 0);
    for (int i = 0; i < kGompPtrs; ++i) {
      void* expected = p;
      if (g_gomp_ptrs[i].compare_exchange_strong(expected, nullptr)) {
        g_gomp_frees.fetch_add(1, std::memory_order_relaxed);
        break;
      }
    }
  }
  __libc_free(p);
}

void* counted_new(size_t n, void* site) {
  if (void* p = note_alloc(n, site, __libc_malloc(n ? n : 1))) return p;
  throw std::bad_alloc();
}
void* counted_new_aligned(size_t n, std::align_val_t al, void* site) {
  if (void* p = note_alloc(n, site, __libc_memalign(static_cast<size_t>(al), n ? n : 1))) return p;
  throw std::bad_alloc();
}

}  // namespace

#define SS_SITE __builtin_return_address(0)

extern "C" {
void* malloc(size_t n) { return note_alloc(n, SS_SITE, __libc_malloc(n)); }
void* calloc(size_t n, size_t m) { return note_alloc(n * m, SS_SITE, __libc_calloc(n, m)); }
void* realloc(void* p, size_t n) {
  // A realloc is a free of the old block and an allocation of the new one.
  if (p && g_counting.load(std::memory_order_relaxed)) {
    g_frees.fetch_add(1, std::memory_order_relaxed);
    record(g_free_sites, g_free_overflow, SS_SITE, 0);
  }
  return note_alloc(n, SS_SITE, __libc_realloc(p, n));
}
void free(void* p) { counted_free(p, SS_SITE); }
void* memalign(size_t al, size_t n) { return note_alloc(n, SS_SITE, __libc_memalign(al, n)); }
void* aligned_alloc(size_t al, size_t n) { return note_alloc(n, SS_SITE, __libc_memalign(al, n)); }
int posix_memalign(void** out, size_t al, size_t n) {
  if (al < sizeof(void*) || (al & (al - 1)) != 0) return EINVAL;
  void* p = note_alloc(n, SS_SITE, __libc_memalign(al, n));
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
}  // extern "C"

void* operator new(size_t n) { return counted_new(n, SS_SITE); }
void* operator new[](size_t n) { return counted_new(n, SS_SITE); }
void* operator new(size_t n, const std::nothrow_t&) noexcept {
  return note_alloc(n, SS_SITE, __libc_malloc(n ? n : 1));
}
void* operator new[](size_t n, const std::nothrow_t&) noexcept {
  return note_alloc(n, SS_SITE, __libc_malloc(n ? n : 1));
}
void* operator new(size_t n, std::align_val_t al) { return counted_new_aligned(n, al, SS_SITE); }
void* operator new[](size_t n, std::align_val_t al) { return counted_new_aligned(n, al, SS_SITE); }
void* operator new(size_t n, std::align_val_t al, const std::nothrow_t&) noexcept {
  return note_alloc(n, SS_SITE, __libc_memalign(static_cast<size_t>(al), n ? n : 1));
}
void* operator new[](size_t n, std::align_val_t al, const std::nothrow_t&) noexcept {
  return note_alloc(n, SS_SITE, __libc_memalign(static_cast<size_t>(al), n ? n : 1));
}
void operator delete(void* p) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p) noexcept { counted_free(p, SS_SITE); }
void operator delete(void* p, size_t) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p, size_t) noexcept { counted_free(p, SS_SITE); }
void operator delete(void* p, const std::nothrow_t&) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { counted_free(p, SS_SITE); }
void operator delete(void* p, std::align_val_t) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p, std::align_val_t) noexcept { counted_free(p, SS_SITE); }
void operator delete(void* p, size_t, std::align_val_t) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p, size_t, std::align_val_t) noexcept { counted_free(p, SS_SITE); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { counted_free(p, SS_SITE); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { counted_free(p, SS_SITE); }

namespace {

// Heap calls seen in a counting scope, split by the library that made them:
// libgomp's are the OpenMP runtime's own (see the 1-thread note below).
struct Counts {
  long allocs = 0, frees = 0;
  long gomp_allocs = 0, gomp_frees = 0;  // made from inside libgomp
  std::string sites;                     // one line per call site: calls, bytes, library+offset (symbol)
  long other_allocs() const { return allocs - gomp_allocs; }
  long other_frees() const { return frees - gomp_frees; }
};

// Finds libgomp's mapped range once (before any counting starts).
void find_libgomp() {
  if (g_gomp_hi.load()) return;
  void* sym = dlsym(RTLD_DEFAULT, "omp_get_num_threads");
  Dl_info info{};
  if (!sym || !dladdr(sym, &info) || !info.dli_fname) return;
  struct Range {
    const char* name;
    uintptr_t lo = UINTPTR_MAX, hi = 0;
  } r{info.dli_fname};
  dl_iterate_phdr(
      [](dl_phdr_info* pi, size_t, void* data) {
        Range* rr = static_cast<Range*>(data);
        if (!pi->dlpi_name || std::string(pi->dlpi_name) != rr->name) return 0;
        for (int i = 0; i < pi->dlpi_phnum; ++i)
          if (pi->dlpi_phdr[i].p_type == PT_LOAD) {
            rr->lo = std::min<uintptr_t>(rr->lo, pi->dlpi_addr + pi->dlpi_phdr[i].p_vaddr);
            rr->hi = std::max<uintptr_t>(rr->hi, pi->dlpi_addr + pi->dlpi_phdr[i].p_vaddr + pi->dlpi_phdr[i].p_memsz);
          }
        return 1;
      },
      &r);
  if (r.hi > r.lo) {
    g_gomp_lo = r.lo;
    g_gomp_hi = r.hi;
  }
}

void count_start() {
  find_libgomp();
  for (auto& q : g_gomp_ptrs) q = nullptr;
  g_gomp_allocs = 0;
  g_gomp_frees = 0;
  for (Site* t : {g_alloc_sites, g_free_sites})
    for (int i = 0; i < kSites; ++i) {
      t[i].pc = nullptr;
      t[i].calls = 0;
      t[i].bytes = 0;
    }
  g_alloc_overflow = 0;
  g_free_overflow = 0;
  g_allocs = 0;
  g_frees = 0;
  g_counting.store(true, std::memory_order_seq_cst);
}
void count_stop() { g_counting.store(false, std::memory_order_seq_cst); }

// "library+offset (symbol)" of a code address; true when it is in libgomp.
bool in_libgomp(void* pc, std::string* where) {
  Dl_info info{};
  std::ostringstream os;
  bool gomp = false;
  if (dladdr(pc, &info) && info.dli_fname) {
    os << info.dli_fname << "+0x" << std::hex
       << (reinterpret_cast<const char*>(pc) - static_cast<const char*>(info.dli_fbase)) << std::dec;
    if (info.dli_sname) os << " (" << info.dli_sname << ")";
    gomp = std::string(info.dli_fname).find("libgomp") != std::string::npos;
  } else {
    os << pc;
  }
  *where = os.str();
  return gomp;
}

// Counts heap calls of every thread while alive (or until stop()).
class CountScope {
 public:
  CountScope() { count_start(); }
  ~CountScope() { stop(); }
  void stop() { count_stop(); }
  static Counts result() {
    Counts c;
    c.allocs = g_allocs.load();
    c.frees = g_frees.load();
    c.gomp_allocs = g_gomp_allocs.load();
    c.gomp_frees = g_gomp_frees.load();
    std::ostringstream os;
    for (int which = 0; which < 2; ++which) {
      const Site* t = which == 0 ? g_alloc_sites : g_free_sites;
      for (int i = 0; i < kSites && t[i].pc.load(); ++i) {
        std::string where;
        in_libgomp(t[i].pc.load(), &where);
        const long n = t[i].calls.load();
        os << "\n  " << (which == 0 ? "alloc " : "free  ") << n << " call(s)";
        if (which == 0) os << ", " << t[i].bytes.load() << " bytes";
        os << " from " << where;
      }
    }
    if (g_alloc_overflow || g_free_overflow)
      os << "\n  and " << g_alloc_overflow << " alloc / " << g_free_overflow << " free calls from unrecorded sites";
    c.sites = os.str();
    return c;
  }
};

bool counter_works() {
  CountScope s;
  void* volatile p = std::malloc(24);
  std::free(p);
  int* volatile q = new int(3);
  delete q;
  s.stop();
  const Counts c = CountScope::result();
  return c.allocs == 2 && c.frees == 2;
}

}  // namespace
#endif  // SS_COUNTING_ALLOCATOR

namespace {

using ss::models::CorrMode;
using ss::models::Raft;

#ifdef SS_COUNTING_ALLOCATOR
// Runs the model twice on the fixture frames (the first call plans the arena
// and starts the OpenMP pool) and returns the heap calls of the second call's
// update loop.
// `inside`, when given, runs at every iteration boundary inside the counted
// window (the negative control below allocates there).
Counts update_loop_heap_calls(const std::string& variant, CorrMode mode, int threads, bool profile,
                              const std::function<void(int)>& inside = {}) {
  const std::string d = ss::test::fixture_dir();
  const ss::nn::WeightStore ws = ss::nn::WeightStore::load(d + "/raft_" + variant + "_random_weights.h5");
  const ss::test::GoldenFile g = ss::test::GoldenFile::load(d + "/raft_" + variant + "_random_golden.h5");
  const ss::RgbImage a = g.get("image1").rgb(), b = g.get("image2").rgb();  // (H, W, 3), 125x131
  const int prev_threads = omp_get_max_threads();
  omp_set_num_threads(threads);
  ss::nn::Profiler& prof = ss::nn::Profiler::instance();
  prof.reset();
  prof.enable(profile);

  Raft m(ws);
  m.options().corr = mode;
  const int iters = 12;
  m.run(a, b, nullptr, 1);  // plans the arena for this size and mode (independent of iters)
  int begins = 0, ends = 0;
  // Starting and stopping only flips an atomic: the hook itself never allocates.
  m.set_iteration_hook([&](int k) {
    if (k == 0) {
      ++begins;
      count_start();
    }
    if (inside && k < iters) inside(k);
    if (k == iters) {
      count_stop();
      ++ends;
    }
  });
  const ss::nn::Tensor flow = m.run(a, b, nullptr, iters);  // (2, H, W)
  m.set_iteration_hook({});
  prof.enable(false);
  prof.reset();
  omp_set_num_threads(prev_threads);
  EXPECT_EQ(begins, 1);
  EXPECT_EQ(ends, 1);
  EXPECT_EQ(flow.h(), a.height);
  EXPECT_EQ(flow.w(), a.width);
  return CountScope::result();
}
#endif

}  // namespace

TEST(AllocRaft, CounterSeesMallocAndNewOnEveryThread) {
#ifndef SS_COUNTING_ALLOCATOR
  GTEST_SKIP() << "the counting allocator needs glibc and no sanitizer";
#else
  ASSERT_TRUE(counter_works());
  // OpenMP workers' allocations must be counted too, or a kernel allocating
  // per thread would go unnoticed.
  omp_set_num_threads(2);
  {
    CountScope s;
#pragma omp parallel num_threads(2)
    {
      void* volatile p = std::malloc(100);
      std::free(p);
    }
    s.stop();
    const Counts c = CountScope::result();
    EXPECT_GE(c.allocs, 2);
    EXPECT_GE(c.frees, 2);
  }
  // Nothing is counted outside a scope.
  count_start();
  count_stop();
  void* volatile p = std::malloc(8);
  std::free(p);
  EXPECT_EQ(CountScope::result().allocs, 0);
  // A std::string large enough to leave the small-string buffer is seen.
  {
    CountScope s;
    std::string big(100, 'x');
    s.stop();
    EXPECT_EQ(CountScope::result().allocs, 1) << big.size();
  }
#endif
}

#ifdef SS_COUNTING_ALLOCATOR
class AllocRaftLoop : public ::testing::TestWithParam<std::tuple<std::string, CorrMode, int>> {};

TEST_P(AllocRaftLoop, NoHeapCallsBetweenFirstAndLastIteration) {
  const auto [variant, mode, threads] = GetParam();
  const Counts c = update_loop_heap_calls(variant, mode, threads, /*profile=*/false);
  std::cout << "[ heap     ] " << c.allocs << " allocs / " << c.frees << " frees in 12 iterations, of them "
            << c.gomp_allocs << " / " << c.gomp_frees << " by libgomp" << c.sites << "\n";
  // Neither our code nor any library but the OpenMP runtime touches the heap.
  EXPECT_EQ(c.other_allocs(), 0) << "heap calls inside the update loop:" << c.sites;
  EXPECT_EQ(c.other_frees(), 0) << "heap calls inside the update loop:" << c.sites;
  if (threads > 1) {
    EXPECT_EQ(c.allocs, 0) << c.sites;
    EXPECT_EQ(c.frees, 0) << c.sites;
  } else {
    // libgomp keeps a finished team for reuse only when it had more than one
    // thread; a 1-thread team is freed at the end of its parallel region and
    // the next region memaligns a new one (GCC 12 libgomp team.c,
    // gomp_team_end / gomp_new_team). That is one balanced alloc/free pair
    // per parallel region, made by the runtime, which no code of ours can
    // avoid short of not entering parallel regions at 1 thread. What we can
    // assert: none of it outlives the loop.
    EXPECT_EQ(c.gomp_allocs, c.gomp_frees) << c.sites;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Variants, AllocRaftLoop,
    ::testing::Combine(::testing::Values(std::string("small"), std::string("large")),
                       ::testing::Values(CorrMode::AllPairs, CorrMode::Alternate), ::testing::Values(1, 2)),
    [](const auto& info) {
      return std::get<0>(info.param) + (std::get<1>(info.param) == CorrMode::AllPairs ? "_allpairs_" : "_alternate_") +
             std::to_string(std::get<2>(info.param)) + "thr";
    });

// `--profile` runs the same loop with the profiler on; its stage table already
// has every stage after the first call, so it must not allocate either.
TEST(AllocRaft, NoHeapCallsInUpdateLoopWithProfiler) {
  const Counts c = update_loop_heap_calls("large", CorrMode::AllPairs, 2, /*profile=*/true);
  EXPECT_EQ(c.allocs, 0) << "heap calls inside the profiled update loop:" << c.sites;
  EXPECT_EQ(c.frees, 0) << "heap calls inside the profiled update loop:" << c.sites;
}
#endif

#ifdef SS_COUNTING_ALLOCATOR
// Negative control: a heap string made inside the loop window is seen (two
// allocations: the string object and its 101-byte buffer) and attributed
// outside libgomp, so the zero counts above are not vacuous.
TEST(AllocRaft, AllocationInsideTheLoopIsCounted) {
  // Kept across two hook calls through a global, so the compiler cannot elide
  // the new/delete pair.
  static std::string* sink = nullptr;
  const Counts c = update_loop_heap_calls("small", CorrMode::AllPairs, 2, false, [](int k) {
    if (k == 5) sink = new std::string(100, 'x');
    if (k == 6) {
      delete sink;
      sink = nullptr;
    }
  });
  EXPECT_EQ(c.other_allocs(), 2) << c.sites;
  EXPECT_EQ(c.other_frees(), 2) << c.sites;
}
#endif
