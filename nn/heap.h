// Process-wide heap policy for the tool's own executables.
#pragma once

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

}  // namespace ss::nn
