#include "kernels/kernel_path.h"

#include <atomic>
#include <cstdlib>
#include <cstring>

namespace ss::kernels {

namespace {
KernelPath initial_path() {
  const char* e = std::getenv("SHUTTERSCOPE_REFERENCE");
  return (e && std::strcmp(e, "0") != 0 && *e) ? KernelPath::Reference : KernelPath::Optimized;
}
std::atomic<KernelPath> g_path{initial_path()};
}  // namespace

void set_kernel_path(KernelPath p) { g_path.store(p, std::memory_order_relaxed); }
KernelPath kernel_path() { return g_path.load(std::memory_order_relaxed); }

}  // namespace ss::kernels
