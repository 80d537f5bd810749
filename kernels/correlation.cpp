// Optimized RAFT correlation; each dispatches to its scalar reference
// (correlation_ref.cpp) in reference mode.
#include "kernels/correlation.h"

#include "kernels/kernel_path.h"

namespace ss::kernels {

void corr_all_pairs_f32(const float* f1, const float* f2, int C, int H, int W, float* corr) {
  corr_all_pairs_f32_ref(f1, f2, C, H, W, corr);
}
void corr_lookup_f32(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out) {
  corr_lookup_f32_ref(pyr, H1, W1, coords, radius, out);
}
void corr_lookup_alt_f32(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                         int radius, float* out, float* scratch) {
  corr_lookup_alt_f32_ref(f1, C, H1, W1, f2, coords, radius, out);
}
std::size_t corr_lookup_alt_scratch_floats(int C, int H1, int W1, int radius) { return 0; }

}  // namespace ss::kernels
