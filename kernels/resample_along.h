// Oriented patch extraction for the blur-length model: a grey image resampled
// on a rotated grid around each sample point, then normalised per patch.
//
// Patch n, sample (j, k) (j across, k along, j < across, k < along) reads the
// image at
//   x = cx[n] + a_k cos[n] - b_j sin[n],  y = cy[n] + a_k sin[n] + b_j cos[n]
//   a_k = k - (along - 1) / 2,  b_j = j - (across - 1) / 2          (px)
// with bilinear interpolation, coordinates clamped to [0, W-1] x [0, H-1]
// (the border pixel repeats). Coordinates are computed in double and the
// interpolation in float, in the order of weights-tools/blurlength/patches.py,
// which defines the same patch in numpy (the parity test compares them).
#pragma once
#include <cstddef>

namespace ss::kernels {

struct OrientedPatches {
  int n = 0, across = 0, along = 0;
  const double* cx = nullptr;  // (n) px
  const double* cy = nullptr;  // (n)
  const double* cos_t = nullptr;  // (n) direction of the along axis
  const double* sin_t = nullptr;  // (n)
};

// out (n, across, along). The reference is the plain loop; the optimized path
// splits the patches over the OpenMP threads and hoists the per-row terms,
// with the same arithmetic, so both give identical floats.
void resample_along_f32_ref(const float* img /* (H,W) */, int H, int W, const OrientedPatches& p, float* out);
void resample_along_f32(const float* img /* (H,W) */, int H, int W, const OrientedPatches& p, float* out);

// In place over n patches of `size` floats: x = (x - mean) / (std + eps), the
// population std, accumulated in double; contrast[n] receives the std.
void normalise_patches_f32_ref(float* x, int n, int size, float eps, float* contrast);
void normalise_patches_f32(float* x, int n, int size, float eps, float* contrast);

}  // namespace ss::kernels
