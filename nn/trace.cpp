#include "nn/trace.h"

#include "kernels/isa.h"
#include "kernels/kernel_path.h"

namespace ss::nn {

std::string kernel_desc(const char* op) {
  return std::string(op) + " " + (kernels::reference_mode() ? "reference" : kernels::isa_name(kernels::active_isa()));
}

}  // namespace ss::nn
