#include "estimator/method/tamper.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace ss::est {

const char* segment_kind_name(SegmentKind k) {
  switch (k) {
    case SegmentKind::Consistent: return "consistent";
    case SegmentKind::Deletion: return "deletion";
    case SegmentKind::Interpolation: return "interpolation";
    case SegmentKind::Duplication: return "duplication";
    case SegmentKind::MotionMismatch: return "blur_motion_disagree";
    case SegmentKind::Unexplained: return "unexplained";
    case SegmentKind::Undecided: return "undecided";
  }
  return "?";
}

namespace {

double median_of(const std::vector<double>& v) { return *median(v); }  // v non-empty

// The standard error of a median of n points of noise sigma (normal: sqrt(pi/2)).
double median_se(double sigma, size_t n) { return 1.2533 * sigma / std::sqrt(double(std::max<size_t>(1, n))); }

// A change point's step seen from half windows must be at least this share
// of the step seen from full ones (a linear ramp gives 0.5, a step 1).
constexpr double kSharpStep = 0.8;

// The step at t: the medians of the (up to) w estimates on either side.
struct Step {
  double diff = 0;  // median right - median left
  double size = 0;  // |diff|
  double z = 0;     // size in standard errors of the difference of the two medians
  double cost = 0;  // absolute deviation of the two windows from their medians (where in a plateau)
};

Step step_at(const std::vector<double>& y, size_t t, size_t w, double sigma) {
  const std::vector<double> l(y.begin() + long(t - w), y.begin() + long(t)), r(y.begin() + long(t), y.begin() + long(t + w));
  const double ml = median_of(l), mr = median_of(r);
  Step s;
  s.diff = mr - ml;
  s.size = std::abs(s.diff);
  s.z = s.size / std::hypot(median_se(sigma, w), median_se(sigma, w));
  for (double v : l) s.cost += std::abs(v - ml);
  for (double v : r) s.cost += std::abs(v - mr);
  return s;
}

// Floor of the per-point noise of log |f|: RAFT's mean flow over a frame's
// measured pixels varies by about 1% between the pairs of a steady pan.
constexpr double kMinMotionNoise = 0.01;

// Labels of pairs that belong to no estimate segment.
constexpr int kStillLabel = -1, kMismatchLabel = -2, kExceedLabel = -3;

// fn(i, j) for every maximal run [i, j) of points whose `flag` is set.
// With gap = 1, flagged points separated by one unflagged point are one run
// (fn then gets the run's extent and how many of its points are flagged):
// a 2x blend alternates a pair that sees the two copies of every edge with
// one that does not.
template <class Fn>
void for_each_run(const std::vector<TrackPoint>& t, bool TrackPoint::*flag, Fn fn, size_t gap = 0) {
  for (size_t i = 0; i < t.size();) {
    if (!(t[i].*flag)) {
      ++i;
      continue;
    }
    size_t j = i + 1, flagged = 1;
    for (;;) {
      size_t k = j;
      while (k < t.size() && k - j < gap && !(t[k].*flag)) ++k;
      if (k < t.size() && t[k].*flag) {
        flagged += 1;
        j = k + 1;
      } else {
        break;
      }
    }
    fn(i, j, flagged);
    i = j;
  }
}

// The alpha estimates of the pairs whose frames lie in [first, last].
std::vector<double> alphas_in(const std::vector<TrackPoint>& t, int first, int last) {
  std::vector<double> v;
  for (const auto& q : t)
    if (q.frame >= first && q.frame <= last && q.alpha && *q.alpha > 0) v.push_back(*q.alpha);
  return v;
}

// The motion per frame (flow_px) of the same pairs.
std::vector<double> flows_in(const std::vector<TrackPoint>& t, int first, int last) {
  std::vector<double> v;
  for (const auto& q : t)
    if (q.frame >= first && q.frame <= last && q.alpha && *q.alpha > 0 && q.flow_px > 0) v.push_back(q.flow_px);
  return v;
}

// The robust noise of a track per point: the MAD of its first differences
// (a step between segments is one difference among many), over sqrt(2),
// at least `floor`.
double noise_of(const std::vector<double>& y, double floor) {
  std::vector<double> d;
  for (size_t i = 1; i < y.size(); ++i) d.push_back(y[i] - y[i - 1]);
  if (d.size() < 2) return floor;
  const double m = median_of(d);
  std::vector<double> dev;
  for (double v : d) dev.push_back(std::abs(v - m));
  return std::max(floor, 1.4826 * median_of(dev) / std::sqrt(2.0));
}

// Change points of the motion (log flow yf) that the blur does not follow:
// at each, the step of log alpha (ya) is opposite to the motion's and at
// least half its size. Indices into the estimate points, as segment_points.
// Windows of half the alpha track's: the motion is several times less
// noisy, and a 4x interpolation by blending leaves only a handful of
// estimates between its two ends (blend4_03 of the benchmark: 5), which
// windows of min_points could not both find.
int motion_min_points(const TamperParams& p) { return std::max(2, p.min_points / 2); }

std::vector<size_t> motion_points(const std::vector<double>& yf, const std::vector<double>& ya, const TamperParams& p) {
  const double sigma_f = noise_of(yf, kMinMotionNoise);
  const int min_points = motion_min_points(p);
  std::vector<size_t> out;
  for (size_t t : segment_points(yf, sigma_f, p.threshold, min_points, p.consistent_tol)) {
    const size_t w = std::min({2 * size_t(min_points), t, yf.size() - t});
    const double df = step_at(yf, t, w, sigma_f).diff, da = step_at(ya, t, w, sigma_f).diff;
    if (da * df < 0 && std::abs(da) >= 0.5 * std::abs(df)) out.push_back(t);
  }
  return out;
}

std::string mismatch_why(int pairs) {
  return std::to_string(pairs) +
         " frame pairs whose blur the motion does not explain: blended or interpolated frames (two copies of every "
         "edge), or stabilised or edited footage";
}

std::string num(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

}  // namespace

bool blur_exceeds_motion(const FrameRecord& r) {
  if (r.alpha || r.test_counts.size() < size_t(kPixelTests)) return false;
  const int64_t longer = r.test_counts[size_t(PixelTest::BlurLongerThanFlow)];
  const int64_t rest = r.test_counts[size_t(PixelTest::Valid)] + r.test_counts[size_t(PixelTest::AngleTooLarge)];
  return longer > 0 && longer >= rest;
}

std::vector<size_t> segment_points(const std::vector<double>& y, double sigma, double threshold, int min_points,
                                   double min_step) {
  sigma = std::max(sigma, 1e-12);
  const size_t n = y.size(), mp = size_t(std::max(1, min_points)), wmax = 2 * mp;
  // Every candidate position: a window of at least min_points on each side.
  std::vector<size_t> cand;
  std::vector<Step> steps;
  for (size_t t = mp; t + mp <= n; ++t) {
    const size_t w = std::min({wmax, t, n - t});
    const Step st = step_at(y, t, w, sigma);
    if (!(st.z > threshold && st.size > min_step)) continue;
    // Sharp, not a ramp: the step seen from windows half as long is nearly
    // as large. A step between neighbours is the same size from any window;
    // a slope gives a step proportional to the window (half of it).
    const Step half = step_at(y, t, std::max<size_t>(2, w / 2), sigma);
    if (half.size < kSharpStep * st.size) continue;
    cand.push_back(t), steps.push_back(st);
  }
  // Greedy, the largest step first. A step is seen from every window that
  // straddles it (a plateau about min_points wide), so the change point is
  // placed where the two windows fit their medians best among the
  // candidates within min_points of the largest, and no other change point
  // is taken within 2 min_points of it.
  std::vector<bool> used(cand.size(), false);
  std::vector<size_t> out;
  for (;;) {
    size_t best = cand.size();
    for (size_t i = 0; i < cand.size(); ++i)
      if (!used[i] && (best == cand.size() || steps[i].size > steps[best].size)) best = i;
    if (best == cand.size()) break;
    size_t at = best;
    for (size_t i = 0; i < cand.size(); ++i)
      if (!used[i] && (cand[i] > cand[best] ? cand[i] - cand[best] : cand[best] - cand[i]) < mp &&
          steps[i].cost < steps[at].cost)
        at = i;
    out.push_back(cand[at]);
    for (size_t i = 0; i < cand.size(); ++i)
      if ((cand[i] > cand[at] ? cand[i] - cand[at] : cand[at] - cand[i]) < wmax) used[i] = true;
    used[best] = true;
  }
  std::sort(out.begin(), out.end());
  return out;
}

TamperReport analyse_track(const std::vector<TrackPoint>& track, const TamperParams& p,
                           std::optional<double> expected_alpha) {
  TamperReport rep;
  // Log alpha of the points with an estimate, and where they sit in the track.
  std::vector<double> y;
  std::vector<size_t> pos;
  for (size_t i = 0; i < track.size(); ++i)
    if (track[i].alpha && *track[i].alpha > 0) {
      y.push_back(std::log(*track[i].alpha));
      pos.push_back(i);
    }
  if (int(y.size()) < p.min_points) {
    rep.why = "cannot decide: " + std::to_string(y.size()) + " of " + std::to_string(track.size()) +
              " frame pairs have an alpha estimate; at least " + std::to_string(p.min_points) + " are needed";
    // Without alphas, pairs where blur and motion disagree are evidence on
    // their own (a blended clip gives no alpha at all): at least min_points
    // of them in a row make the clip suspicious, with no reference needed.
    int disagree = 0;
    for (size_t i = 0; i < track.size();) {
      size_t j = i;
      while (j < track.size() && track[j].disagrees == track[i].disagrees) ++j;
      Segment s;
      s.first = track[i].frame;
      s.last = track[j - 1].frame;
      s.points = int(j - i);
      s.estimates = int(alphas_in(track, s.first, s.last).size());
      if (track[i].disagrees && s.points >= std::max(p.min_points, p.min_mismatch_run)) {
        s.kind = SegmentKind::MotionMismatch;
        s.score = s.points;
        s.why = mismatch_why(s.points);
        disagree += s.points;
      } else {
        s.why = "too few estimates to compare";
      }
      rep.segments.push_back(s);
      i = j;
    }
    if (disagree > 0) {
      rep.decided = rep.suspicious = true;
      rep.why = "blur and motion disagree on " + std::to_string(disagree) + " of " + std::to_string(track.size()) +
                " frame pairs (too few alpha estimates for a reference)";
    } else {
      rep.segments.clear();
    }
    return rep;
  }
  const double sigma = noise_of(y, p.min_noise);
  rep.noise_log = sigma;
  std::vector<size_t> cuts = segment_points(y, sigma, p.threshold, p.min_points, p.consistent_tol);
  // The motion per frame of the same points, where the track has it (a
  // track file of an earlier version does not).
  std::vector<double> yf;
  for (size_t i : pos)
    if (track[i].flow_px > 0) yf.push_back(std::log(track[i].flow_px));
  const bool with_motion = p.use_motion && yf.size() == y.size();
  if (with_motion) {
    // A motion step replaces the alpha steps near it: the flow places it.
    const size_t mp = size_t(motion_min_points(p));
    for (size_t m : motion_points(yf, y, p)) {
      cuts.erase(std::remove_if(cuts.begin(), cuts.end(), [&](size_t c) { return (c > m ? c - m : m - c) < mp; }),
                 cuts.end());
      cuts.push_back(m);
    }
    std::sort(cuts.begin(), cuts.end());
  }
  // Label every track point: the estimate segment it belongs to (points
  // without an estimate go with the preceding estimate; leading ones with
  // the first), or -1 for a still pair (a duplicated frame).
  std::vector<int> seg_of_estimate(y.size());
  for (size_t i = 0, s = 0; i < y.size(); ++i) {
    while (s < cuts.size() && i >= cuts[s]) ++s;
    seg_of_estimate[i] = int(s);
  }
  std::vector<int> label(track.size());
  bool moving_somewhere = false;
  for (size_t i = 0, e = 0; i < track.size(); ++i) {
    while (e + 1 < pos.size() && pos[e + 1] <= i) ++e;
    label[i] = seg_of_estimate[e];
    moving_somewhere = moving_somewhere || !track[i].still;
  }
  // Still runs between moving pairs (not at the very ends: a clip may start
  // or stop with the camera at rest).
  for_each_run(track, &TrackPoint::still, [&](size_t i, size_t j, size_t) {
    if (moving_somewhere && i > 0 && j < track.size() && int(j - i) >= p.min_still_run)
      std::fill(label.begin() + long(i), label.begin() + long(j), kStillLabel);
  });
  // Runs of pairs where blur and motion disagree, anywhere.
  for_each_run(
      track, &TrackPoint::disagrees,
      [&](size_t i, size_t j, size_t flagged) {
        if (int(flagged) >= p.min_mismatch_run) std::fill(label.begin() + long(i), label.begin() + long(j), kMismatchLabel);
      },
      1);
  // Runs of pairs whose blur is longer than their motion.
  for_each_run(
      track, &TrackPoint::blur_exceeds_motion,
      [&](size_t i, size_t j, size_t flagged) {
        if (int(flagged) >= p.min_mismatch_run) std::fill(label.begin() + long(i), label.begin() + long(j), kExceedLabel);
      },
      1);
  // Runs of equal labels are the segments.
  for (size_t i = 0; i < track.size();) {
    size_t j = i;
    while (j < track.size() && label[j] == label[i]) ++j;
    Segment s;
    s.first = track[i].frame;
    s.last = track[j - 1].frame;
    s.points = int(j - i);
    const std::vector<double> v = alphas_in(track, s.first, s.last), f = flows_in(track, s.first, s.last);
    s.estimates = int(v.size());
    if (!f.empty()) s.flow_px = median_of(f);
    if (label[i] == kStillLabel) {
      s.kind = SegmentKind::Duplication;
      s.why = std::to_string(s.points) + " frame pair(s) without any motion between moving ones: a repeated frame";
    } else if (label[i] == kMismatchLabel) {
      s.kind = SegmentKind::MotionMismatch;
      s.why = mismatch_why(s.points);
    } else if (label[i] == kExceedLabel) {
      s.kind = SegmentKind::Interpolation;  // alpha' > 1: no alpha to state
      s.why = std::to_string(s.points) +
              " frame pairs whose blur is longer than their motion: alpha' above 1, impossible for a camera; frames "
              "interpolated or inserted";
    } else if (!v.empty()) {
      s.alpha = median_of(v);
      s.interval = bootstrap_median_interval(v);
    }
    rep.segments.push_back(s);
    i = j;
  }
  // The reference: the user's, else the segment with the most estimates.
  double reference_flow = 0;  // its motion per frame (0: unknown, as for the user's)
  if (expected_alpha && *expected_alpha > 0) {
    rep.reference_alpha = expected_alpha;
    rep.reference_source = "expected";
  } else {
    // The majority: the segments that agree with one another (within
    // consistent_tol) and hold the most estimates together; a tampered
    // middle can be longer than either untampered side.
    // With the motion, agreeing means in motion per frame too: a tampered
    // segment's alpha can drift to the untampered one's (the blur reading
    // moves with the texture), its motion cannot.
    const auto agree = [&](const Segment& a, const Segment& b) {
      if (!a.alpha || !b.alpha || std::abs(std::log(*b.alpha / *a.alpha)) > p.consistent_tol) return false;
      return !with_motion || a.flow_px <= 0 || b.flow_px <= 0 ||
             std::abs(std::log(b.flow_px / a.flow_px)) <= p.consistent_tol;
    };
    size_t best_n = 0;
    std::vector<double> pooled, pooled_flow;
    for (const auto& s : rep.segments) {
      if (!s.alpha) continue;
      size_t n = 0;
      for (const auto& o : rep.segments)
        if (agree(s, o)) n += size_t(o.estimates);
      if (n > best_n) {
        best_n = n;
        pooled.clear();
        pooled_flow.clear();
        for (const auto& o : rep.segments)
          if (agree(s, o)) {
            const std::vector<double> v = alphas_in(track, o.first, o.last), f = flows_in(track, o.first, o.last);
            pooled.insert(pooled.end(), v.begin(), v.end());
            pooled_flow.insert(pooled_flow.end(), f.begin(), f.end());
          }
      }
    }
    if (pooled.empty()) {
      rep.why = "cannot decide: no segment holds an alpha estimate";
      return rep;
    }
    rep.reference_alpha = median_of(pooled);
    if (with_motion && !pooled_flow.empty()) rep.reference_motion_px = reference_flow = median_of(pooled_flow);
    rep.reference_source = "majority segment";
  }
  const double ref = *rep.reference_alpha;
  // The reference's own uncertainty: none for the user's value.
  size_t ref_n = 0;
  if (rep.reference_source != "expected")
    for (const auto& s : rep.segments)
      if (s.alpha && std::abs(std::log(*s.alpha / ref)) <= p.consistent_tol) ref_n += size_t(s.estimates);
  const double ref_se = ref_n ? median_se(sigma, ref_n) : 0.0;
  rep.decided = true;
  for (auto& s : rep.segments) {
    if (s.kind == SegmentKind::Duplication || s.kind == SegmentKind::MotionMismatch ||
        (s.kind == SegmentKind::Interpolation && !s.alpha)) {
      s.score = double(s.points);
      continue;
    }
    if (!s.alpha) {
      s.kind = SegmentKind::Undecided;
      s.why = "no estimate: nothing to compare with the reference";
      continue;
    }
    s.ratio = *s.alpha / ref;
    const double lr = std::log(s.ratio);
    // The motion per frame against the reference's: the second witness.
    // Deleting frames multiplies it by k and interpolating divides it,
    // while the blur stays; the blur model's reading drifts with the
    // texture by up to 2x (docs/RESULTS.md, "Forensics"), the motion does
    // not. It confirms alpha where both moved, in opposite directions,
    // beyond the tolerance, and alpha by at least half as much (the blur did
    // not follow the motion, as it does where a camera changes speed).
    const bool motion_known = reference_flow > 0 && s.flow_px > 0;
    const double lf = motion_known ? std::log(s.flow_px / reference_flow) : 0.0;
    const bool motion_confirms = motion_known && lr * lf < 0 && std::abs(lf) > p.consistent_tol &&
                                 std::abs(lr) >= 0.5 * std::abs(lf);
    if (s.estimates < p.min_points && !motion_confirms) {
      s.kind = SegmentKind::Undecided;
      s.why = std::to_string(s.estimates) + " estimate(s): too few to compare with the reference";
      continue;
    }
    const double se = std::hypot(median_se(sigma, size_t(s.estimates)), ref_se);
    s.score = std::abs(lr) / se;
    const double tol = std::max(p.consistent_tol, 2 * se);
    const std::string cmp = "alpha " + num("%.3f", *s.alpha) + " is " + num("%.2f", s.ratio) + " x the reference " +
                            num("%.3f", ref) + " (" + num("%.1f", s.score) + " standard errors" +
                            (motion_known ? "; motion " + num("%.1f", s.flow_px) + " px per frame, the reference's " +
                                                num("%.1f", reference_flow) + " px"
                                          : std::string()) +
                            ")";
    if (std::abs(lr) <= tol) {
      s.kind = SegmentKind::Consistent;
      s.why = cmp + ": consistent";
      continue;
    }
    // Alpha moved, at the reference's own motion per frame (and not above
    // 1, which no reading of the blur explains): the blur reading differs,
    // not the frame rate.
    if (motion_known && std::abs(lf) <= p.consistent_tol && *s.alpha <= 1) {
      s.kind = SegmentKind::Consistent;
      s.why = cmp + (lr > 0 ? ": higher, but interpolating or inserting frames divides the motion per frame"
                            : ": lower, but deleting frames multiplies the motion per frame") +
              ", and it is the reference's: the blur reading differs here, not the frame rate";
      continue;
    }
    if (lr > 0) {
      s.kind = SegmentKind::Interpolation;
      s.factor = s.ratio >= 1.5 ? int(std::lround(s.ratio)) : 1;
      s.why = cmp + ": less motion per frame for the same blur, as frame interpolation or insertion gives" +
              (s.factor >= 2 ? " (about " + std::to_string(s.factor) + "x)" : std::string()) +
              (s.estimates < p.min_points ? " (" + std::to_string(s.estimates) + " estimates, with the motion)"
                                          : std::string()) +
              (*s.alpha > 1 ? "; alpha above 1 is impossible for a camera"
               : *s.alpha > 0.85
                   ? "; near 1, alpha' is a floor: only pixels whose blur is shorter than their motion count, so the "
                     "factor may be larger"
                   : "");
      continue;
    }
    int k_best = 0;
    double miss = 1e9;
    for (int k = 2; k <= p.max_factor; ++k)
      if (std::abs(std::log(s.ratio * k)) < miss) miss = std::abs(std::log(s.ratio * k)), k_best = k;
    if (miss <= std::max(p.deletion_tol, 2 * se)) {
      s.kind = SegmentKind::Deletion;
      s.factor = k_best;
      s.why = cmp + ": close to 1/" + std::to_string(k_best) + ", as deleting " + std::to_string(k_best - 1) +
              " of every " + std::to_string(k_best) + " frames gives";
    } else {
      s.kind = SegmentKind::Unexplained;
      s.why = cmp + ": lower, but not close to 1/k for any integer k";
    }
  }
  // Neighbours that both agree with the reference are one segment: the
  // scene's own drift can split a clip where nothing was done to it.
  std::vector<Segment> merged;
  for (const auto& s : rep.segments) {
    if (!merged.empty() && merged.back().kind == SegmentKind::Consistent && s.kind == SegmentKind::Consistent) {
      Segment& m = merged.back();
      m.last = s.last;
      m.points += s.points;
      const std::vector<double> v = alphas_in(track, m.first, m.last);
      m.estimates = int(v.size());
      m.alpha = median_of(v);
      m.interval = bootstrap_median_interval(v);
      m.ratio = *m.alpha / ref;
      const double se = std::hypot(median_se(sigma, v.size()), ref_se);
      m.score = std::abs(std::log(m.ratio)) / se;
      const std::vector<double> f = flows_in(track, m.first, m.last);
      m.flow_px = f.empty() ? 0.0 : median_of(f);
      const bool by_motion = std::abs(std::log(m.ratio)) > std::max(p.consistent_tol, 2 * se) && reference_flow > 0 &&
                             m.flow_px > 0 && std::abs(std::log(m.flow_px / reference_flow)) <= p.consistent_tol;
      m.why = "alpha " + num("%.3f", *m.alpha) + " is " + num("%.2f", m.ratio) + " x the reference " +
              num("%.3f", ref) + ": consistent (" + std::to_string(m.estimates) + " estimates" +
              (by_motion ? "; alpha is off, but the motion per frame (" + num("%.1f", m.flow_px) +
                               " px) is the reference's: the blur reading differs, not the frame rate"
                         : std::string()) +
              ")";
      continue;
    }
    merged.push_back(s);
  }
  rep.segments = merged;
  int flagged = 0;
  for (const auto& s : rep.segments) flagged += s.kind != SegmentKind::Consistent && s.kind != SegmentKind::Undecided;
  rep.suspicious = flagged > 0;
  rep.why = rep.suspicious ? std::to_string(flagged) + " of " + std::to_string(rep.segments.size()) +
                                 " segments disagree with the reference alpha " + num("%.3f", ref) + " (" +
                                 rep.reference_source + ")"
                           : "every segment agrees with the reference alpha " + num("%.3f", ref) + " (" +
                                 rep.reference_source + ")";
  return rep;
}

}  // namespace ss::est
