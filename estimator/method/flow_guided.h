// The flow-guided blur source: the method keeps only blur parallel to the
// flow (|cos(f,K)| >= cos phi), so the blur's direction is the flow's and
// only its LENGTH along the flow has to be measured. On a regular grid of
// sample points (every `stride` px) this
//   1. reads the flow over the footprint of the oriented patch (16 x 64 px,
//      along the flow) and drops samples whose flow is too small, whose
//      footprint leaves the frame, or whose flow is not coherent there
//      (direction spread or magnitude range too large: motion boundaries,
//      rotation centres, unreliable flow);
//   2. resamples the frame along the footprint's mean flow direction and
//      runs the blur-length model (models/blurlength.h) on all surviving
//      samples at once;
//   3. drops samples the model cannot measure: a flat patch (grey std below
//      min_contrast), a broad length distribution (spread above
//      max_spread_px), or a length at the top of the model's range;
//   4. writes K = L f/|f| to every pixel of the sample's grid cell (the
//      pixel's own flow direction, the sample's length). Pixels of cells
//      without a measurement get NaN, which the method counts as "blur not
//      measured" (est::PixelTest::BlurNotMeasured), apart from short blur;
//   5. measures up to `across_probes` of the measured samples again with the
//      patch turned 90 degrees: across the flow there is no motion blur, so
//      that reading is the image's own softness (upscaling, focus, codec) as
//      the model sees it. The frame's median of along - across (the
//      anisotropy) says whether the blur along the flow is resolved at all:
//      the model reads a soft photo as 1-1.5 px of blur in every direction;
//   6. the motion check: on a grid of up to `motion_points` points, whatever
//      the flow, reads the model in four directions (0, 45, 90, 135 deg),
//      fits a + b cos 2(theta - theta0) to the four lengths and compares the
//      blur it finds (2b along theta0) with the flow at the point
//      (method.h, kDirectionalBlurPx and after). Electronic stabilisation
//      moves the frame after the exposure: the blur stays and the flow goes,
//      and steps 1-5 would only see "nothing moves".
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "estimator/method/method.h"
#include "models/interfaces.h"
#include "nn/tensor.h"

namespace ss::est {

// The resampler's support: a footprint stays this far inside the frame.
inline constexpr int kFootprintBorderPx = 2;

struct FlowGuidedParams {
  int stride = 8;                        // px between sample points (at least; see max_samples)
  // The grid is coarsened until it has at most this many points, so the
  // cost per frame is bounded whatever the resolution (640x480: stride 18).
  int max_samples = 1024;
  double min_flow_px = 1.0;              // centre |f| at or below: skipped (the method needs |f| > 1)
  double max_direction_spread_deg = 4.0; // circular std of the flow direction over the footprint
  double max_magnitude_ratio = 1.5;      // max |f| / min |f| over the footprint
  int border_px = kFootprintBorderPx;    // the footprint stays this far inside the frame
  float min_contrast = 0.02f;            // grey std (0..1) below: flat, not measurable
  float max_spread_px = 1.5f;            // length distribution std above: ambiguous
  float top_margin_px = 1.0f;            // lengths within this of the model's maximum: out of range
  // Step 5: measured samples also read across the flow (0: none). With the
  // defaults the model runs 972 + 128 = 1100 patches per 640x480 frame.
  int across_probes = 128;
  // Step 6: grid points read in four directions (0: no check); 48 points
  // cost 192 patches per frame.
  int motion_points = 48;
};

enum class SampleFate : uint8_t {
  Measured = 0,
  FlowTooSmall = 1,
  OffFrame = 2,
  Incoherent = 3,
  Flat = 4,
  Ambiguous = 5,
  OutOfRange = 6,
};
inline constexpr int kSampleFates = 7;
const char* sample_fate_name(SampleFate f);

struct LengthSample {
  float x = 0, y = 0;        // centre, px
  float dir_x = 0, dir_y = 0;  // unit direction of the footprint's mean flow
  float flow_px = 0;         // |mean f| over the footprint
  models::LengthEstimate est;
  SampleFate fate = SampleFate::Measured;
};

// The grid spacing flow_guided_blur uses on a W x H frame.
int effective_stride(int W, int H, const FlowGuidedParams& p);

struct FlowGuidedField {
  int stride = 0;         // px between samples (effective_stride)
  nn::Tensor blur;        // (2,H,W) K = L f/|f|; NaN where not measured
  nn::Tensor length;      // (1,H,W) L px; NaN where not measured
  nn::Tensor confidence;  // (1,H,W) the model's mass within 1 px; 0 where not measured
  std::vector<LengthSample> samples;
  std::vector<int64_t> fate_counts;  // (kSampleFates)
  BlurEvidence evidence;             // step 5's summary for the method
};

// flow (2,H,W) gives the direction (and, for the tests, the magnitude) at
// every pixel of img. For a direction-only use (shutterscope blur
// --direction / --along) pass min_flow_px = 0 and a unit field.
FlowGuidedField flow_guided_blur(const ss::RgbImage& img, const nn::Tensor& flow, models::BlurLengthModel& model,
                                 const FlowGuidedParams& p);

}  // namespace ss::est
