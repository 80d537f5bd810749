// Process-wide heap policy for the tool's own executables.
#pragma once

#include <cstddef>

namespace ss::nn {

// Makes glibc's malloc keep freed memory for reuse instead of returning it to
// the kernel: large blocks come from the heap instead of fresh mmaps, and the
// heap top is not trimmed. Why: in the VMs we measure on, a page fault costs
// about 11 us, so a fresh 3.6 MB frame-sized tensor costs ~10 ms of faults
// every frame (the blur field alone was 10.4 ms of its 160 ms per 640x480
// frame; with this policy 0.2 ms). Peak RSS is unchanged (freed blocks are
// reused at the same sizes), only the release back to the kernel is deferred
// to exit. Call it once, before the first allocation that matters, from
// main(); libraries never call it. A no-op outside glibc.
void retain_freed_heap_memory();

// Grows glibc's heap by `reserve_bytes` of address space at once and asks
// for transparent huge pages on it (madvise MADV_HUGEPAGE), so that what is
// allocated there later is faulted in 2 MiB at a time instead of 4 KiB.
// Why: the first touch of memory is the same ~11 us fault per 4 KiB page;
// a 1-iteration `flow` took 7900 faults, 6600 of them after the images were
// read: RAFT-small's weights (the file's tensors, the OIHW copies the
// reference mode keeps, the packed and Winograd panels) and the first pass.
// That was half of the ~100 ms spent before the network. With the reserve:
// 1600 faults, 46 ms (BENCHMARKS.md, "Start-up").
// Only address space is reserved: memory is committed when it is touched,
// in 2 MiB pages inside the reserve (so RSS rounds up to them there), and
// where THP is "never" or absent the advice is ignored and the pages stay
// 4 KiB. Growth past the reserve is ordinary. Call it once from main(),
// after retain_freed_heap_memory() (without that policy large blocks would
// be mmaps outside the heap). Returns the bytes advised, from a 2 MiB probe
// block to the heap's end: the reserve and the probe when the heap grew,
// less when its top already had 2 MiB free (nothing is then reserved), 0
// outside glibc on Linux or where the heap could not grow (malloc then maps
// memory elsewhere, as usual).
std::size_t back_heap_with_huge_pages(std::size_t reserve_bytes = std::size_t(64) << 20);

// The memory this process can still take without swapping or being refused,
// in bytes: the least of the kernel's MemAvailable (/proc/meminfo), the
// room left under the address-space limit (RLIMIT_AS, `ulimit -v`) and
// under the cgroup's memory.max (cgroup v2; less its anonymous memory, since
// its page cache is reclaimed first). The largest size_t where none
// of them can be read (not Linux). Why: an arena is mapped lazily, so a
// frame too large for the machine was not refused up front; it ran until
// the kernel swapped or killed it (issue 15: 8000x8000 frames).
std::size_t available_memory_bytes();
// This process's address space (VmSize, /proc/self/statm) in bytes: what
// RLIMIT_AS counts. 0 where it cannot be read.
std::size_t address_space_bytes();

}  // namespace ss::nn
