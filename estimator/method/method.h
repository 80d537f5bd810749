// The exposure-fraction method of Korcak & Matas (CVWW 2024), as pure functions
// on a flow field f (RAFT, F_i -> F_{i+1}) and a blur field K (blur net on F_i),
// both (2,H,W) in pixels.
//
//   1. valid pixel: |f| > 1, |K| > c, |K| <= |f| and |<f,K>| / (|f||K|) >= cos(phi),
//      with the paper's cutoff c = 1 px (MethodParams::min_blur_px).
//      The absolute value is there because a blur vector has no sign. A blur
//      source marks a pixel it could not measure with K = NaN (the
//      flow-guided source does: flat texture, incoherent flow...), which is
//      counted apart from blur that was measured and found short.
//   2. the DxD patch with the most valid pixels (integral image). Ties go to the
//      smallest top-left y, then the smallest top-left x (raster order), so the
//      result does not depend on threads or on the order of a scan.
//   3. alpha_patch = ||mean K'|| / ||mean f|| over that patch's valid pixels,
//      where K' = K flipped where <f,K> < 0 (sign aligned with the flow).
//   4. alpha = median of alpha_patch over the frames that have one; a frame
//      without any valid pixel gives no estimate and says why.
//
// Options beyond the paper are off by default (MethodParams{} is the paper).
#pragma once
#include <algorithm>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "nn/tensor.h"

namespace ss::est {

// Why a pixel is excluded; the tests run in this order and the first that
// fails is recorded.
enum class PixelTest : uint8_t {
  Valid = 0,
  FlowTooSmall = 1,   // |f| <= 1
  BlurTooSmall = 2,   // |K| <= 1
  BlurLongerThanFlow = 3,  // |K| > |f|
  AngleTooLarge = 4,  // |cos(f,K)| < cos(phi)
  NotFinite = 5,      // NaN/Inf in f (or in K where f is fine and K is +-Inf)
  BlurNotMeasured = 6,  // K is NaN: the blur source could not measure this pixel
  InBorder = 7,         // within the frame's border margin (MethodParams::border_px), whatever f and K say
};
inline constexpr int kPixelTests = 8;

enum class PatchRatio {
  MeanVectors,   // the paper: ||mean K'|| / ||mean f||
  MedianRatios,  // median over valid pixels of |K| / |f| (robust to a few wrong pixels)
};

struct MethodParams {
  int patch = 30;                // D: side of the square patch, px (clamped to the frame)
  double max_angle_deg = 5.0;    // phi
  // Improvement: pool the valid pixels of the best `patches` non-overlapping
  // patches (greedy, best first; each later patch must not overlap an earlier
  // one). 1 is the paper.
  int patches = 1;
  PatchRatio ratio = PatchRatio::MeanVectors;
  // |K| must exceed this (px); the paper's 1 px. A sub-pixel blur estimate
  // may support less (docs/RESULTS.md measures it).
  double min_blur_px = 1.0;
  // Pool every valid pixel of the frame (median of |K|/|f|) instead of the
  // DxD patch(es): not the paper; measured in docs/RESULTS.md.
  bool whole_frame = false;
  // Not the paper: a frame where more measured pixels have blur at or below
  // the cutoff than pass every test gives no alpha_patch but the verdict
  // "insufficient blur". Without it, the few pixels that read long by
  // error are the ones kept, and alpha comes out too high.
  bool short_blur_rule = false;
  // The interval's model of the blur source's own error (0: the paper's
  // plain bootstrap over frames). Pixels that share one blur measurement
  // (the flow-guided source: stride^2) count once in a frame's statistical
  // error, and length_bias_px is the sd of a length error common to the
  // whole clip (a calibration error of the source).
  int pixels_per_sample = 1;
  double length_bias_px = 0;
  // Not the paper (which uses the whole frame): no pixel within this many px
  // of the frame's edge is valid, and no selected patch overlaps that band.
  // At the border RAFT extrapolates the flow of content leaving the frame,
  // the paper's blur net pads by 30 px, and a flow-guided sample would read
  // outside the image. With border_from_flow each side's band of a pair is
  // widened to the largest displacement towards that side, ceil(max(0, -f_x))
  // on the left, ceil(max(0, f_x)) on the right, and likewise with f_y at the
  // top and bottom: content of F_i that moves d px towards an edge leaves the
  // frame within d px of it, so F_i+1 does not show it. Content near the
  // opposite edge stays in view (what enters F_i+1 there has no pixel in F_i),
  // so that side keeps border_px. Each band is capped so that a DxD patch
  // still fits (FrameRecord::border says what was used).
  int border_px = 0;
  bool border_from_flow = false;
  // Not the paper (with short_blur_rule and a source that gives
  // BlurEvidence): a frame whose median anisotropy (along - across the flow)
  // is at or below this has no blur the source can tell from the image's own
  // softness, and gives the verdict "insufficient blur" instead of an
  // alpha_patch, provided its median length along the flow is itself below
  // kUnresolvedAlongMaxPx (a long blur across the patch is outside what the
  // model was trained on, so a long along-reading is trusted as it is).
  // 0: off. The flow-guided default is kFlowGuidedMinAnisotropyPx.
  double min_anisotropy_px = 0;
  // Not the paper (with short_blur_rule, on the DxD patch path): a frame
  // whose selected patch's blur ||mean K'|| reads below this gives
  // "insufficient blur" (unresolved) instead of an alpha_patch. Below about
  // 2 px the flow-guided model's mean reading no longer follows the true
  // length (docs/RESULTS.md, "Resolution limit": a true 0, 1 and 2 px read
  // 1.65, 1.53 and 1.89 px on average above the 1 px cutoff), so such a
  // patch cannot tell 0.5 px of blur from 2 px. Not applied to the
  // whole-frame pool, whose ||mean K'|| cancels over varying directions.
  // 0: off. The flow-guided default is kFlowGuidedMinResolvedBlurPx.
  double min_resolved_blur_px = 0;
  // Not the paper (with a source that gives BlurEvidence's motion check): a
  // frame where most textured points show a directional blur that their
  // flow does not explain (BlurEvidence::unexplained_points) gives no
  // alpha_patch but "blur and motion disagree". The method's premise is that
  // the flow between F_i and F_i+1 is the motion during F_i's exposure;
  // electronic stabilisation (the frame moved after the exposure) and edits
  // break it, and alpha would then be a ratio of unrelated numbers.
  bool disagreement_rule = false;
};

// At least this many across-flow probes before the anisotropy rule speaks.
inline constexpr int kMinAnisotropyProbes = 16;

// The border band of one pair, per side, in px (MethodParams::border_px).
struct BorderMargin {
  int left = 0, top = 0, right = 0, bottom = 0;
  int widest() const { return std::max(std::max(left, right), std::max(top, bottom)); }
  // Whether pixel (x, y) of a W x H frame lies in the band.
  bool contains(int x, int y, int W, int H) const {
    return x < left || y < top || x >= W - right || y >= H - bottom;
  }
};
// The margin estimate_frame uses for one pair: see MethodParams::border_px.
BorderMargin border_margin(const nn::Tensor& flow, const MethodParams& p);

// What a blur source knows about a frame beyond its per-pixel K. The
// flow-guided source measures some samples across the flow as well as along
// it (flow_guided.h, step 5); `probes` == 0 means no such evidence.
struct BlurEvidence {
  int probes = 0;                // samples read both along and across the flow
  double along_median_px = 0;    // median length along the flow over them
  double across_median_px = 0;   // median length across the flow (the image's own softness)
  double anisotropy_median_px = 0;  // median of along - across
  // The motion check (flow_guided.h, step 6): points on a grid read in four
  // directions whatever the flow, so that blur is seen where the flow says
  // nothing moves, or moves another way. `motion_points` == 0: no check.
  int motion_points = 0;          // points measurable in all four directions
  int directional_points = 0;     // of those, blur with a direction: fitted anisotropy >= kDirectionalBlurPx
  int unexplained_points = 0;     // of those, blur their flow cannot explain (see kMotionAngleTolDeg)
  double directional_blur_px = 0; // median fitted anisotropy (px) of the directional points
  double directional_flow_px = 0; // median |f| (px) at the directional points
};

// The motion check's rules. A point's four readings L(theta) are fitted by
// a + b cos 2(theta - theta0); 2b (the anisotropy: along minus across the
// blur, i.e. the blur beyond the image's own softness) is its blur length.
// A point is directional when 2b >= kDirectionalBlurPx, its longest reading
// is confident (spread <= kDirectionalMaxSpreadPx) and its shortest is sharp
// (<= kDirectionalMaxAcrossPx): motion blur leaves the image sharp across
// it, while the smooth gradients of sky or of a soft photo read long, with a
// broad distribution, in more than one direction. A directional point's blur
// is unexplained when its flow |f| is below 2b - kMotionLengthTolPx (a blur
// longer than the motion: alpha > 1) or its direction is more than
// kMotionAngleTolDeg from theta0. A frame disagrees when at least
// kMinMotionPoints points are measurable and at least kDisagreeShare of them
// are unexplained. Measured (docs/RESULTS.md, "Blur and motion disagree"):
// 0.41-0.55 of the points on a stabilised 8 px blur, at most 0.19 on the
// GoPro Karma drone clip and 0.15 on the GoPro MAX clip (real, sub-pixel
// blur) and on a clip moving 0.6 px per frame, 0 on the same clip unstabilised.
inline constexpr double kDirectionalBlurPx = 2.0;
inline constexpr double kDirectionalMaxSpreadPx = 3.0;
inline constexpr double kDirectionalMaxAcrossPx = 2.0;
inline constexpr double kMotionLengthTolPx = 1.5;
inline constexpr double kMotionAngleTolDeg = 30.0;
inline constexpr int kMinMotionPoints = 16;
inline constexpr double kDisagreeShare = 0.3;

// Per-pixel classification, row-major (H*W). flow, blur: (2,H,W), same shape.
std::vector<PixelTest> classify_pixels(const nn::Tensor& flow, const nn::Tensor& blur, double max_angle_deg,
                                       double min_blur_px = 1.0);

struct Patch {
  int x = 0, y = 0;   // top-left corner
  int size = 0;       // side (D clamped to min(H, W)); the width of a whole-frame patch
  int64_t valid = 0;  // valid pixels inside
  int height = 0;     // 0: a square; else the height (MethodParams::whole_frame: size W, height H)
  int rows() const { return height ? height : size; }
};

// The DxD window with the most set pixels of mask (H*W); ties: smallest y, then
// smallest x. `exclude` (H*W, may be empty) marks pixels a window must not
// cover (used for the non-overlapping extra patches). Returns valid == 0 when
// no window holds a set pixel.
Patch find_best_patch(const std::vector<uint8_t>& mask, int H, int W, int D,
                      const std::vector<uint8_t>& exclude = {});

// The ratio over the valid pixels of the given patches. nullopt when they
// hold no valid pixel or the mean flow vanishes.
std::optional<double> patch_alpha(const nn::Tensor& flow, const nn::Tensor& blur, const std::vector<uint8_t>& mask,
                                  const std::vector<Patch>& patches, PatchRatio ratio = PatchRatio::MeanVectors);

struct FrameRecord {
  int frame = 0;                   // index of F_i in the input
  std::optional<double> alpha;     // alpha_patch; nullopt: no estimate
  std::string reason;              // why there is no estimate ("" when there is one)
  std::vector<Patch> patches;      // the selected patch(es); first is the best
  int64_t valid_pixels = 0;        // valid pixels in the whole frame
  int64_t patch_valid = 0;         // valid pixels inside the selected patch(es)
  // Pixels excluded by each test, indexed by PixelTest (0 = valid count).
  std::vector<int64_t> test_counts;
  double mean_flow_px = 0;         // ||mean f|| over the patch (0 without estimate)
  double mean_blur_px = 0;         // ||mean K'|| over the patch
  // The 90th percentile of |f| over the pixels whose blur was measured and
  // whose flow passes (|f| > 1): the motion that an "insufficient blur"
  // bound divides by. 0 when no such pixel.
  double motion_q90_px = 0;
  int64_t measured_pixels = 0;     // pixels with |f| > 1 and a measured K
  bool short_blur = false;         // no alpha: the short-blur rule fired (MethodParams::short_blur_rule)
  // Statistical sd of alpha_patch from the spread of |K|/|f| over the
  // patch's valid pixels, counted per independent blur measurement.
  double alpha_sd = 0;
  BorderMargin border;             // the border margin of this pair (MethodParams::border_px)
  BlurEvidence evidence;           // the blur source's (probes == 0: none)
  bool unresolved = false;         // short_blur because the anisotropy rule fired
  bool motion_disagrees = false;   // no alpha: the disagreement rule fired (MethodParams::disagreement_rule)
};

FrameRecord estimate_frame(const nn::Tensor& flow, const nn::Tensor& blur, const MethodParams& p, int frame_index,
                           const BlurEvidence& evidence = {});

// Median; for an even count the mean of the two middle values. nullopt if empty.
std::optional<double> median(std::vector<double> v);
// Linear-interpolated quantile of ascending values, q in [0,1]; s non-empty.
double quantile_sorted(const std::vector<double>& s, double q);

struct Interval {
  double lo = 0, hi = 0;
};
// Percentile bootstrap of the median: `resamples` resamplings with replacement
// of the per-frame values, each's median, then the (1-level)/2 and
// (1+level)/2 quantiles (linear interpolation) of those medians. Seeded
// std::mt19937_64 so the same input always gives the same interval. With one
// value the interval is that value.
Interval bootstrap_median_interval(const std::vector<double>& values, double level = 0.95, int resamples = 2000,
                                   uint64_t seed = 12345);

// The interval of the median under an error model: resamples of the frames
// with replacement, each value drawn with its own sd, times one common
// factor (1 + rel_bias N(0,1)); the quantiles of the resampled medians.
Interval error_model_interval(const std::vector<double>& values, const std::vector<double>& sd, double rel_bias,
                              double level = 0.95, int resamples = 2000, uint64_t seed = 12345);

// When an estimate exists but rests on evidence the method reads badly, the
// aggregate says so in plain words (the CLI prints them and writes them to
// the JSON report). Each rule looks at the medians over the frames with an
// estimate:
//  * few pixels: fewer than kFewValidFraction of the selected patch area is
//    valid, so alpha_patch is the ratio of a handful of pixels;
//  * blur near the cutoff: the patches' ||mean K'|| is below kNearCutoffBlurPx.
//    The |K| > 1 px test drops every pixel whose blur reads below 1 px, so
//    with true blur of 1-2 px only the pixels that happen to read long
//    survive, or only those just above 1 px: alpha is biased either way;
//  * most frames without an estimate: more frame pairs were skipped than used.
inline constexpr double kFewValidFraction = 0.10;
inline constexpr double kNearCutoffBlurPx = 2.0;

// Length error allowed for the "insufficient blur" bound: a blur the source
// measured at or below the cutoff c is taken to be shorter than c + this
// (the flow-guided length model's median error is 0.1-0.3 px, docs/RESULTS.md).
inline constexpr double kShortBlurMarginPx = 0.5;
// The flow-guided anisotropy threshold and the blur it leaves unresolved.
// On held-out photos (docs/RESULTS.md, "Anisotropy") the median of
// along - across stays at or below 0.3 px up to about 1.5 px of blur and is
// above 0.4 px from 2 px, on sharp and on 1.64x-upscaled photos; but on the
// H.264 BSD-like clips one clip with 2.45 px of true blur (whose texture the
// model under-reads) was called unresolved on 3 of 5 frames. A frame the
// rule calls unresolved is therefore taken to have less than
// kUnresolvedBlurPx = 3 px of blur: alpha < 3 / N. The rule also needs the
// median along-reading below kUnresolvedAlongMaxPx.
inline constexpr double kFlowGuidedMinAnisotropyPx = 0.3;
// The same rule on the whole-frame pool (estimate's default with the
// flow-guided source), whose median over every valid pixel follows the
// length down to about 1.5 px: there the frame's anisotropy separates the
// clips with less than 1.5 px of true blur (0.33-0.65 px; one oriented
// texture 1.31) from those with more (0.67 and up) on the 60-clip BSD-like
// set (docs/RESULTS.md, "Alpha on the 60-clip BSD-like set").
inline constexpr double kFlowGuidedFrameMinAnisotropyPx = 0.7;
inline constexpr double kUnresolvedBlurPx = 3.0;
inline constexpr double kUnresolvedAlongMaxPx = 2.0;
// The flow-guided resolution limit (MethodParams::min_resolved_blur_px):
// the same 2 px as the "blur near the cutoff" warning, which it turns from a
// warning beside a number into a verdict with a bound (kUnresolvedBlurPx / N).
inline constexpr double kFlowGuidedMinResolvedBlurPx = kNearCutoffBlurPx;

struct Aggregate {
  std::optional<double> alpha;  // median of the frames' alpha_patch
  Interval interval;            // 95% interval (valid when alpha)
  int frames_used = 0;
  int frames_skipped = 0;
  int frames_short_blur = 0;    // frames whose measured blur was mostly at or below the cutoff, or unresolved
  int frames_unresolved = 0;    // of those, the frames the anisotropy rule stopped
  int frames_disagree = 0;      // frames whose blur the motion does not explain (disagreement rule)
  // "Blur and motion disagree" (only with MethodParams::disagreement_rule): at
  // least as many frames disagree as give an estimate or short blur. No
  // alpha then: the flow is not the motion during the exposure (stabilised
  // or edited footage). With fewer such frames a warning says how many.
  bool motion_disagrees = false;
  // "Insufficient blur" (only with MethodParams::short_blur_rule; the
  // paper's path is unchanged): no alpha, but the evidence bounds it. When the
  // motion is N px per frame (motion_px: the median over those frames of
  // their 90th-percentile |f|) and the blur reads below the cutoff c, then
  // alpha < (c + kShortBlurMarginPx) / N. When any of those frames was
  // unresolved (the anisotropy rule), the blur is only known to be below
  // kUnresolvedBlurPx, and the bound is max(c + margin, kUnresolvedBlurPx) / N
  // (cutoff_px + length_margin_px is then that length).
  bool insufficient_blur = false;
  double length_margin_px = 0;  // what the bound adds to cutoff_px
  double alpha_upper_bound = 0, motion_px = 0, cutoff_px = 0;
  std::vector<std::string> warnings;  // the rules above that fired (empty without an estimate)
};
// p: the parameters the records were made with (the cutoff for the bound,
// the error model for the interval). With p.length_bias_px == 0 the interval
// is the plain bootstrap of the median over frames (the paper has none);
// otherwise each resample also draws every frame's statistical error
// (alpha_sd) and one clip-wide length error of sd length_bias_px, relative
// to the median blur length, so the interval holds the blur source's own
// uncertainty and not only the spread over frames.
Aggregate aggregate(const std::vector<FrameRecord>& records, const MethodParams& p = {});

const char* pixel_test_name(PixelTest t);

}  // namespace ss::est
