// Which implementation every kernel runs: the plain scalar reference (for
// auditing and as the ground truth of the kernel tests) or the optimized path.
// One process-wide switch, so a whole model can be run in reference mode.
#pragma once

namespace ss::kernels {

enum class KernelPath { Reference, Optimized };

void set_kernel_path(KernelPath p);
KernelPath kernel_path();
inline bool reference_mode() { return kernel_path() == KernelPath::Reference; }

// Restores the previous path when it goes out of scope (tests, --reference).
class ScopedKernelPath {
 public:
  explicit ScopedKernelPath(KernelPath p) : saved_(kernel_path()) { set_kernel_path(p); }
  ~ScopedKernelPath() { set_kernel_path(saved_); }

 private:
  KernelPath saved_;
};

}  // namespace ss::kernels
