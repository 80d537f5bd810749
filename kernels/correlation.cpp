// RAFT correlation: argument checks and dispatch to the reference
// (correlation_ref.cpp) or the active ISA's optimized copy (correlation_isa.cpp).
#include "kernels/correlation.h"

#include "core/error.h"
#include "kernels/correlation_internal.h"
#include "kernels/isa_table.h"
#include "kernels/kernel_path.h"

namespace ss::kernels {

namespace {
// The optimized lookups hold one (2r+2)-wide window row in a fixed buffer.
void check_radius(int radius) {
  if (radius < 0 || radius > kCorrMaxRadius)
    throw Error(ErrorKind::Internal, "corr lookup: radius must be in [0, " + std::to_string(kCorrMaxRadius) + "]");
}
}  // namespace

void corr_all_pairs_f32(const float* f1, const float* f2, int C, int H, int W, float* corr) {
  if (reference_mode()) {
    corr_all_pairs_f32_ref(f1, f2, C, H, W, corr);
    return;
  }
  if (std::size_t(H) * W == 0 || C <= 0) return;
  active_kernels().corr_all_pairs(f1, f2, C, H, W, corr);
}

void corr_lookup_f32(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out) {
  if (reference_mode()) {
    corr_lookup_f32_ref(pyr, H1, W1, coords, radius, out);
    return;
  }
  check_radius(radius);
  if (pyr.levels < 0 || pyr.levels > 8) throw Error(ErrorKind::Internal, "corr_lookup_f32: levels must be in [0, 8]");
  active_kernels().corr_lookup(pyr, H1, W1, coords, radius, out);
}

void corr_lookup_alt_f32(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                         int radius, float* out, float* scratch) {
  if (reference_mode()) {
    corr_lookup_alt_f32_ref(f1, C, H1, W1, f2, coords, radius, out);
    return;
  }
  check_radius(radius);
  const std::size_t HW1 = std::size_t(H1) * W1;
  if (HW1 == 0 || f2.levels <= 0) return;
  if (C <= 0) throw Error(ErrorKind::Internal, "corr_lookup_alt_f32: no feature channels");
  std::size_t f2_pixels = 0;
  for (int l = 0; l < f2.levels && l < 8; ++l) f2_pixels += std::size_t(f2.h[l]) * f2.w[l];
  if (f2.levels > 8 || f2_pixels > corr_pyramid_pixels(H1, W1))
    throw Error(ErrorKind::Internal, "corr_lookup_alt_f32: f2 pyramid larger than the planned scratch");
  if (!scratch) throw Error(ErrorKind::Internal, "corr_lookup_alt_f32: needs corr_lookup_alt_scratch_floats() of scratch");
  active_kernels().corr_lookup_alt(f1, C, H1, W1, f2, coords, radius, out, scratch);
}

// Channels-last copies of f1 and of the largest f2 pyramid an H1 x W1 map
// can have (8 floor-pooled levels), channels padded to a multiple of 16.
std::size_t corr_lookup_alt_scratch_floats(int C, int H1, int W1, int radius) {
  return corr_padded_channels(C) * (std::size_t(H1) * W1 + corr_pyramid_pixels(H1, W1));
}

}  // namespace ss::kernels
