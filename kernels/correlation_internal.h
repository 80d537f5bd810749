// Scratch geometry of the alternate lookup, shared by its planner
// (correlation.cpp) and every ISA copy of the kernel (private to kernels/).
#pragma once
#include <cstddef>

#include "kernels/isa_config.h"

namespace ss::kernels {
inline namespace SS_KERNEL_NS {

// The alternate path works on channels-last copies (HWC, channels padded
// with zeros to a multiple of 16, whatever the ISA) in caller scratch: a
// window tap is then one contiguous C-vector, dotted with the pixel's f1
// vector at full SIMD width.
// The largest lookup radius: a window side 2r+2 <= 16 is one zmm per window
// row in the ISA copies; the dispatcher (correlation.cpp) rejects larger.
constexpr int kCorrMaxRadius = 7;

inline std::size_t corr_padded_channels(int C) { return (std::size_t(C) + 15) / 16 * 16; }

// Sum over the 8 pyramid levels a pooled H1 x W1 map can have: the largest
// f2 pyramid the scratch is planned for.
inline std::size_t corr_pyramid_pixels(int H1, int W1) {
  std::size_t n = 0;
  for (int l = 0; l < 8; ++l) n += std::size_t(H1 >> l) * std::size_t(W1 >> l);
  return n;
}

}  // namespace SS_KERNEL_NS
}  // namespace ss::kernels
