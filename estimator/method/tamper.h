// Forensics on the per-frame exposure-fraction track (the issue "Forensics").
// The physics: deleting frames by a factor k multiplies the motion between
// frames by k and leaves the blur alone, so the apparent alpha' = alpha / k;
// interpolating or inserting frames shrinks the motion and raises alpha'
// (possibly above 1, which no camera can expose); a duplicated frame gives a
// pair with no motion at all next to pairs with normal blur. Because these
// change |f| and not the blur, the RATIO of alpha between parts of a clip
// moves even where the absolute alpha is biased.
//
//   1. the track: one point per frame pair, alpha_patch (or none) and its
//      statistical sd (FrameRecord::alpha_sd), plus whether the pair is
//      "still" (a repeated frame: no pixel moves);
//   2. change points: steps of log alpha over the points with an estimate.
//      At every position the medians of the (up to) 2 min_points estimates
//      on either side are compared; a step is kept when they differ by more
//      than `threshold` standard errors (the noise scale is the MAD of the
//      first differences, so a step does not inflate it) and by more than
//      `consistent_tol`, largest first, one per 2 min_points. Tampering is a
//      step from one pair to the next; the blur model's bias drifting with
//      the scene moves alpha slowly, with no step between neighbours, and a
//      tampered middle segment is two steps (a global split into two sides
//      can miss it: both sides' medians may equal the untampered alpha);
//   3. runs of still pairs between moving ones are segments of their own, and
//      so are runs of pairs where blur and motion disagree (a blended frame
//      holds two copies of every edge: docs/RESULTS.md, "Forensics") and
//      runs of pairs without alpha whose blur is longer than their motion
//      (alpha' > 1: 4x interpolation of alpha 0.36 reads so; the method
//      keeps |K| <= |f| only, so it has no alpha there to compare);
//      Steps of the motion are change points too: a sharp step of log |f|
//      that the blur does not follow (the alpha step is at least half the
//      motion step). The flow is far less noisy than the blur reading, so
//      it places a deletion's or an interpolation's ends where the drifting
//      alpha hides one; a camera that really changes speed moves its blur
//      with it, and is not one;
//   4. each segment is compared with the reference alpha (the user's, or the
//      majority's: the segments that agree with one another in alpha and in
//      motion per frame, with the most estimates) and classified. A segment
//      below the reference whose motion per frame is the reference's is
//      consistent: deleting frames multiplies the motion, so there the
//      lower alpha is the blur model's reading of the texture.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "estimator/method/method.h"

namespace ss::est {

struct TrackPoint {
  int frame = 0;                 // index of F_i
  std::optional<double> alpha;   // alpha_patch; nullopt: no estimate
  double sd = 0;                 // its statistical sd (0: unknown)
  bool still = false;            // the pair does not move at all (a repeated frame)
  bool disagrees = false;        // blur and motion disagree (FrameRecord::motion_disagrees)
  bool blur_exceeds_motion = false;  // no alpha: the blur is longer than the motion (blur_exceeds_motion())
  double flow_px = 0;            // ||mean f|| of the pixels alpha was measured on (0 without alpha)
  double blur_px = 0;            // ||mean K|| of the same pixels
};

// A pair without alpha whose blur is longer than its motion: of its pixels
// with |f| > 1 and |K| > 1, at least half fail only |K| <= |f|.
bool blur_exceeds_motion(const FrameRecord& r);

enum class SegmentKind {
  Consistent,     // alpha' agrees with the reference
  Deletion,       // alpha' / alpha close to 1/k, k >= 2 (frames deleted)
  Interpolation,  // alpha' > alpha: frames interpolated or inserted (above 1: impossible for a camera)
  Duplication,    // a run of pairs without motion between moving pairs
  MotionMismatch, // a run of pairs whose blur the motion does not explain: blended or
                  // interpolated frames (two copies of every edge), stabilised or edited footage
  Unexplained,    // alpha' differs from the reference in a way none of the above explains
  Undecided,      // too few estimates to say
};
const char* segment_kind_name(SegmentKind k);

struct Segment {
  int first = 0, last = 0;       // frame indices (inclusive) of its first and last pair
  int points = 0;                // pairs in it
  int estimates = 0;             // pairs with an alpha
  std::optional<double> alpha;   // median alpha (nullopt: no estimate)
  Interval interval;             // 95% bootstrap interval of that median
  SegmentKind kind = SegmentKind::Undecided;
  int factor = 1;                // Deletion: k; Interpolation: round(alpha'/alpha) when it is >= 2, else 1
  double ratio = 0;              // alpha' / reference alpha (0: no estimate)
  double flow_px = 0;            // median motion per frame of its estimates (0: none)
  double score = 0;              // |log ratio| in robust standard errors of the segment's median
  std::string why;               // how it was decided, in words
};

struct TamperParams {
  double threshold = 5.0;        // split: median difference in robust standard errors
  int min_points = 4;            // estimates on each side of a split (and in a segment to classify it)
  double min_noise = 0.03;       // floor of the per-point noise of log alpha
  // |log ratio| within which a segment is consistent, and the smallest step
  // a change point needs: half of log 2, so a segment is consistent when
  // its alpha is nearer the reference than half or twice it (deletion or
  // interpolation by 2, the nearest tampering). The flow-guided blur
  // model's bias moves with the texture, by up to 0.6 in log alpha within
  // one untampered pan (docs/RESULTS.md, "Forensics"), so a smaller
  // tolerance calls texture tampering.
  double consistent_tol = 0.35;
  double deletion_tol = 0.18;    // |log(ratio k)| within which a segment is deletion by k
  int max_factor = 8;
  int min_still_run = 1;         // still pairs in a row that make a duplication segment
  int min_mismatch_run = 2;      // disagreeing pairs in a row that make a motion-mismatch segment
  bool use_motion = true;        // motion steps as change points, and the motion as a witness (step 2, 4)
};

struct TamperReport {
  std::vector<Segment> segments;  // in frame order
  std::optional<double> reference_alpha;
  std::string reference_source;   // "expected" (the user's), "majority segment", or "" (none)
  std::optional<double> reference_motion_px;  // the majority's median motion per frame (the witness's reference)
  double noise_log = 0;           // the robust noise scale of log alpha per point
  bool decided = false;           // false: too few estimates to say anything
  bool suspicious = false;        // some segment is not consistent
  std::string why;                // a sentence for the summary
};

// The track of one clip. `expected_alpha` (> 0) is the reference when given.
TamperReport analyse_track(const std::vector<TrackPoint>& track, const TamperParams& p = {},
                           std::optional<double> expected_alpha = std::nullopt);

// The change points (indices into `y`, each the first index of a new part)
// of step 2 on y with per-point noise sigma: exposed for tests.
// min_step: the smallest step (in y) between the estimates next to a split.
std::vector<size_t> segment_points(const std::vector<double>& y, double sigma, double threshold, int min_points,
                                   double min_step = 0);

}  // namespace ss::est
