#include "nn/heap.h"

#include <cstdlib>  // defines __GLIBC__ where it applies

#if defined(__GLIBC__)
#include <malloc.h>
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

}  // namespace ss::nn
