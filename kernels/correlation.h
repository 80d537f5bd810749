// RAFT correlation: the all-pairs volume with its pyramid, and the alternate
// on-the-fly lookup that never stores the (HW)^2 volume.
//
// Lookup channel order follows the authors' code exactly, including its quirk:
// channel level*(2r+1)^2 + i*(2r+1) + j samples at
//   x = cx/2^level + (i - r),  y = cy/2^level + (j - r)
// (the first grid index offsets x), sampled with bilinear_sample_zeros semantics.
#pragma once
#include <cstddef>

namespace ss::kernels {

// corr (H*W, H, W): corr[p][q] = <f1[:,p], f2[:,q]> / sqrt(C).
void corr_all_pairs_f32_ref(const float* f1, const float* f2, int C, int H, int W, float* corr);
void corr_all_pairs_f32(const float* f1, const float* f2, int C, int H, int W, float* corr);

// Up to 8 levels of planes, level l of spatial size h[l] x w[l]: the
// all-pairs correlation pyramid (level l: (H1*W1, h[l], w[l])) and the
// alternate path's pooled f2 features (level l: (C, h[l], w[l])).
struct LevelPyramid {
  int levels = 0;
  const float* data[8] = {};
  int h[8] = {}, w[8] = {};
};
using CorrPyramid = LevelPyramid;

// coords (2,H1,W1): x plane then y plane, in level-0 pixels of image 2.
// out (levels*(2r+1)^2, H1, W1).
void corr_lookup_f32_ref(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out);
void corr_lookup_f32(const CorrPyramid& pyr, int H1, int W1, const float* coords, int radius, float* out);

// Alternate correlation: level l correlates f1 with f2 average-pooled l times
// (pooling is linear, so this equals pooling the volume). f2_levels[l] is
// (C, h[l], w[l]). Same output as corr_lookup_f32 on the all-pairs pyramid.
using FeaturePyramid = LevelPyramid;
void corr_lookup_alt_f32_ref(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                             int radius, float* out);
void corr_lookup_alt_f32(const float* f1, int C, int H1, int W1, const FeaturePyramid& f2, const float* coords,
                         int radius, float* out, float* scratch);
// Scratch holds channels-last copies of f1 and of the f2 pyramid; it covers
// any pyramid no larger than H1 x W1 floor-pooled (up to 8 levels), which is
// what RAFT builds. A larger f2 pyramid, or null scratch, throws.
std::size_t corr_lookup_alt_scratch_floats(int C, int H1, int W1, int radius);

}  // namespace ss::kernels
