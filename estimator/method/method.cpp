#include "estimator/method/method.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "core/error.h"
#include "estimator/report/format.h"

namespace ss::est {

namespace {

void check_fields(const nn::Tensor& flow, const nn::Tensor& blur) {
  if (flow.c() != 2 || blur.c() != 2 || flow.shape() != blur.shape())
    throw Error(ErrorKind::Internal, "method: flow " + flow.shape().str() + " and blur " + blur.shape().str() +
                                         " must both be (2,H,W) of one size");
}

// The 2-vector maths below is Eigen's, computed in double from the float
// fields, where every product of two floats is exact (48 of 53 bits) and so
// is a product with +-1: each squared norm, dot product or sum is rounded
// only by its additions, and comes out the same bits whatever the evaluation
// (Eigen's SSE2 packets or scalar code, FMA contraction in a -march=native
// build) as the plain expressions it replaced.
using Vec2 = Eigen::Vector2d;

// The (u, v) vector of a (2,H,W) field (flow or blur) at (y, x).
Vec2 vec_at(const nn::Tensor& field, int y, int x) { return Vec2(field.at(0, y, x), field.at(1, y, x)); }

// |v| as std::hypot computes it, not Eigen's norm(): that is sqrt(x^2 + y^2),
// rounded twice, and differs from hypot in the last bit for about 1 in 6
// vectors of general doubles (the patch sums) and 1 in 160 of float-valued
// ones (measured over a million each), so the reported magnitudes and ratios
// would change.
double length(const Vec2& v) { return std::hypot(v.x(), v.y()); }

}  // namespace

double quantile_sorted(const std::vector<double>& s, double q) {
  if (s.size() == 1) return s[0];
  const double pos = q * double(s.size() - 1);
  const size_t i = size_t(std::floor(pos));
  if (i + 1 >= s.size()) return s.back();
  const double t = pos - double(i);
  return s[i] * (1 - t) + s[i + 1] * t;
}

const char* pixel_test_name(PixelTest t) {
  switch (t) {
    case PixelTest::Valid: return "valid";
    case PixelTest::FlowTooSmall: return "flow<=1px";
    case PixelTest::BlurTooSmall: return "blur<=1px";
    case PixelTest::BlurLongerThanFlow: return "blur>flow";
    case PixelTest::AngleTooLarge: return "angle>phi";
    case PixelTest::NotFinite: return "not finite";
    case PixelTest::BlurNotMeasured: return "blur not measured";
    case PixelTest::InBorder: return "in border";
  }
  return "?";
}

std::vector<PixelTest> classify_pixels(const nn::Tensor& flow, const nn::Tensor& blur, double max_angle_deg,
                                       double min_blur_px) {
  check_fields(flow, blur);
  const size_t n = flow.plane();
  const float* fu = flow.channel(0);
  const float* fv = flow.channel(1);
  const float* ku = blur.channel(0);
  const float* kv = blur.channel(1);
  const double cos_phi = std::cos(max_angle_deg * M_PI / 180.0);
  const double min_k2 = min_blur_px * min_blur_px;
  std::vector<PixelTest> out(n);
  // Squared norms in double (rounded once, see Vec2): the boundaries (|f| = 1,
  // |K| = |f|) are then decided exactly for the values a test can write down.
  for (size_t i = 0; i < n; ++i) {
    const Vec2 f(fu[i], fv[i]), k(ku[i], kv[i]);
    if (f.allFinite() && k.hasNaN()) {
      out[i] = f.squaredNorm() <= 1.0 ? PixelTest::FlowTooSmall : PixelTest::BlurNotMeasured;
      continue;
    }
    if (!f.allFinite() || !k.allFinite()) {
      out[i] = PixelTest::NotFinite;
      continue;
    }
    const double f2 = f.squaredNorm(), k2 = k.squaredNorm();
    if (f2 <= 1.0) {
      out[i] = PixelTest::FlowTooSmall;
    } else if (k2 <= min_k2) {
      out[i] = PixelTest::BlurTooSmall;
    } else if (k2 > f2) {
      out[i] = PixelTest::BlurLongerThanFlow;
    } else if (std::abs(f.dot(k)) < cos_phi * std::sqrt(f2 * k2)) {
      out[i] = PixelTest::AngleTooLarge;
    } else {
      out[i] = PixelTest::Valid;
    }
  }
  return out;
}

Patch find_best_patch(const std::vector<uint8_t>& mask, int H, int W, int D, const std::vector<uint8_t>& exclude) {
  if (H <= 0 || W <= 0 || mask.size() != size_t(H) * W)
    throw Error(ErrorKind::Internal, "find_best_patch: mask size does not match the frame");
  if (!exclude.empty() && exclude.size() != mask.size())
    throw Error(ErrorKind::Internal, "find_best_patch: exclude size does not match the frame");
  D = std::max(1, std::min({D, H, W}));
  const int W1 = W + 1;
  // Integral images (H+1, W+1): S[y][x] = sum over rows < y, cols < x.
  std::vector<int64_t> S(size_t(H + 1) * W1, 0), E;
  if (!exclude.empty()) E.assign(S.size(), 0);
  for (int y = 0; y < H; ++y) {
    int64_t row = 0, erow = 0;
    for (int x = 0; x < W; ++x) {
      row += mask[size_t(y) * W + x] != 0;
      S[size_t(y + 1) * W1 + x + 1] = S[size_t(y) * W1 + x + 1] + row;
      if (!E.empty()) {
        erow += exclude[size_t(y) * W + x] != 0;
        E[size_t(y + 1) * W1 + x + 1] = E[size_t(y) * W1 + x + 1] + erow;
      }
    }
  }
  auto box = [&](const std::vector<int64_t>& I, int y, int x) {
    return I[size_t(y + D) * W1 + x + D] - I[size_t(y) * W1 + x + D] - I[size_t(y + D) * W1 + x] + I[size_t(y) * W1 + x];
  };
  Patch best;
  best.size = D;
  best.valid = 0;
  bool found = false;
  // Raster scan with a strict '>' keeps the first maximum: smallest y, then x.
  for (int y = 0; y + D <= H; ++y)
    for (int x = 0; x + D <= W; ++x) {
      if (!E.empty() && box(E, y, x) != 0) continue;
      const int64_t c = box(S, y, x);
      if (!found || c > best.valid) {
        best.x = x;
        best.y = y;
        best.valid = c;
        found = true;
      }
    }
  if (!found) best.valid = 0;
  return best;
}

std::optional<double> patch_alpha(const nn::Tensor& flow, const nn::Tensor& blur, const std::vector<uint8_t>& mask,
                                  const std::vector<Patch>& patches, PatchRatio ratio) {
  check_fields(flow, blur);
  const int W = flow.w();
  Vec2 sf = Vec2::Zero(), sk = Vec2::Zero();  // sums of f and of the aligned K
  int64_t n = 0;
  std::vector<double> ratios;
  for (const Patch& p : patches)
    for (int y = p.y; y < p.y + p.rows(); ++y)
      for (int x = p.x; x < p.x + p.size; ++x) {
        if (!mask[size_t(y) * W + x]) continue;
        const Vec2 f = vec_at(flow, y, x);
        Vec2 k = vec_at(blur, y, x);
        // K has no sign: align it with f so opposite-signed K do not cancel.
        if (f.dot(k) < 0) k = -k;
        sf += f;
        sk += k;
        if (ratio == PatchRatio::MedianRatios) ratios.push_back(length(k) / length(f));
        ++n;
      }
  if (n == 0) return std::nullopt;
  if (ratio == PatchRatio::MedianRatios) return median(ratios);
  const double nf = length(sf);
  if (!(nf > 0)) return std::nullopt;
  return length(sk) / nf;
}

BorderMargin border_margin(const nn::Tensor& flow, const MethodParams& p) {
  const int base = std::max(0, p.border_px);
  BorderMargin m{base, base, base, base};
  if (p.border_from_flow) {
    double left = 0, right = 0, up = 0, down = 0;  // largest displacement towards each side
    const float* fu = flow.channel(0);
    const float* fv = flow.channel(1);
    for (size_t i = 0; i < flow.plane(); ++i) {
      if (!std::isfinite(fu[i]) || !std::isfinite(fv[i])) continue;
      left = std::max(left, -double(fu[i]));
      right = std::max(right, double(fu[i]));
      up = std::max(up, -double(fv[i]));
      down = std::max(down, double(fv[i]));
    }
    m.left = std::max(base, int(std::ceil(left)));
    m.right = std::max(base, int(std::ceil(right)));
    m.top = std::max(base, int(std::ceil(up)));
    m.bottom = std::max(base, int(std::ceil(down)));
  }
  // Leave room for one DxD patch (or the frame's middle pixel) on each axis.
  const int D = std::max(1, std::min({p.patch, flow.h(), flow.w()}));
  const int need = p.whole_frame ? 1 : D;
  const int cap_x = std::max(0, (flow.w() - need) / 2), cap_y = std::max(0, (flow.h() - need) / 2);
  m.left = std::min(m.left, cap_x);
  m.right = std::min(m.right, cap_x);
  m.top = std::min(m.top, cap_y);
  m.bottom = std::min(m.bottom, cap_y);
  return m;
}

FrameRecord estimate_frame(const nn::Tensor& flow, const nn::Tensor& blur, const MethodParams& p, int frame_index,
                           const BlurEvidence& evidence) {
  check_fields(flow, blur);
  const int H = flow.h(), W = flow.w();
  FrameRecord r;
  r.frame = frame_index;
  r.evidence = evidence;
  std::vector<PixelTest> tests = classify_pixels(flow, blur, p.max_angle_deg, p.min_blur_px);
  r.border = border_margin(flow, p);
  // The band is excluded from the patch search as well, so that no selected
  // patch overlaps it (a patch there would be chosen for the few valid
  // pixels next to it and measured on them).
  std::vector<uint8_t> band;
  if (r.border.widest() > 0) {
    band.assign(tests.size(), 0);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        if (r.border.contains(x, y, W, H)) {
          band[size_t(y) * W + x] = 1;
          tests[size_t(y) * W + x] = PixelTest::InBorder;
        }
  }
  r.test_counts.assign(kPixelTests, 0);
  std::vector<uint8_t> mask(tests.size());
  std::vector<double> measured_flow;  // |f| where K was measured and |f| > 1
  for (size_t i = 0; i < tests.size(); ++i) {
    r.test_counts[size_t(tests[i])]++;
    mask[i] = tests[i] == PixelTest::Valid;
    if (tests[i] == PixelTest::Valid || tests[i] == PixelTest::BlurTooSmall ||
        tests[i] == PixelTest::BlurLongerThanFlow || tests[i] == PixelTest::AngleTooLarge)
      measured_flow.push_back(std::hypot(double(flow.channel(0)[i]), double(flow.channel(1)[i])));
  }
  r.measured_pixels = int64_t(measured_flow.size());
  if (!measured_flow.empty()) {
    std::sort(measured_flow.begin(), measured_flow.end());
    r.motion_q90_px = quantile_sorted(measured_flow, 0.9);
  }
  r.valid_pixels = r.test_counts[0];
  if (p.disagreement_rule && evidence.motion_points >= kMinMotionPoints &&
      evidence.unexplained_points >= kDisagreeShare * evidence.motion_points) {
    r.motion_disagrees = true;
    r.reason = "blur and motion disagree: " + std::to_string(evidence.unexplained_points) + " of " +
               std::to_string(evidence.motion_points) + " textured points show " +
               format_number("%.1f", evidence.directional_blur_px) + " px of directional blur where the flow is " +
               format_number("%.1f", evidence.directional_flow_px) + " px (median) or points elsewhere";
    return r;
  }
  const int64_t short_px = r.test_counts[size_t(PixelTest::BlurTooSmall)];
  if (p.short_blur_rule && short_px > 0 && short_px >= r.valid_pixels) {
    r.short_blur = true;
    r.reason = "insufficient blur: " + std::to_string(short_px) + " measured pixels have blur <= " +
               format_number("%.2f", p.min_blur_px) + " px, " + std::to_string(r.valid_pixels) + " pass";
    return r;
  }
  if (p.short_blur_rule && p.min_anisotropy_px > 0 && evidence.probes >= kMinAnisotropyProbes &&
      evidence.anisotropy_median_px <= p.min_anisotropy_px && evidence.along_median_px < kUnresolvedAlongMaxPx &&
      r.measured_pixels > 0) {
    r.short_blur = r.unresolved = true;
    r.reason = "insufficient blur: along the flow the blur reads " + format_number("%.2f", evidence.along_median_px) +
               " px and across it " + format_number("%.2f", evidence.across_median_px) +
               " px (median over " + std::to_string(evidence.probes) +
               " samples): no longer than the image's own softness";
    return r;
  }
  if (r.valid_pixels == 0) {
    std::ostringstream s;
    s << "no valid pixel (";
    bool first = true;
    for (int t = 1; t < kPixelTests; ++t)
      if (r.test_counts[t]) {
        s << (first ? "" : ", ") << r.test_counts[t] << " " << pixel_test_name(PixelTest(t));
        first = false;
      }
    s << ")";
    r.reason = s.str();
    return r;
  }
  std::vector<uint8_t> taken = band;
  if (p.whole_frame) {
    Patch whole;
    whole.size = W;
    whole.height = H;
    whole.valid = r.valid_pixels;
    r.patches.push_back(whole);
    r.patch_valid = r.valid_pixels;
  }
  for (int k = 0; !p.whole_frame && k < std::max(1, p.patches); ++k) {
    const Patch q = find_best_patch(mask, H, W, p.patch, taken);
    if (q.valid == 0) break;
    r.patches.push_back(q);
    r.patch_valid += q.valid;
    if (k + 1 < p.patches) {
      if (taken.empty()) taken.assign(mask.size(), 0);
      for (int y = q.y; y < q.y + q.size; ++y) std::fill_n(taken.begin() + size_t(y) * W + q.x, q.size, 1);
    }
  }
  // Over a whole frame the flow's direction varies (rotation, objects), so
  // mean vectors would cancel: the whole-frame pool takes the median ratio.
  r.alpha = patch_alpha(flow, blur, mask, r.patches, p.whole_frame ? PatchRatio::MedianRatios : p.ratio);
  if (!r.alpha) {
    r.reason = "mean flow over the patch is zero";
    return r;
  }
  // Magnitudes for the record (paper ratio's numerator and denominator).
  // In the same pass, the statistical error of the ratio: the spread of
  // |K|/|f| over the valid pixels, over the number of independent
  // measurements among them.
  Vec2 sf = Vec2::Zero(), sk = Vec2::Zero();  // sums of f and of K aligned with f
  double s1 = 0, s2 = 0;
  int64_t n = 0;
  for (const Patch& q : r.patches)
    for (int y = q.y; y < q.y + q.rows(); ++y)
      for (int x = q.x; x < q.x + q.size; ++x) {
        if (!mask[size_t(y) * W + x]) continue;
        const Vec2 f = vec_at(flow, y, x), k = vec_at(blur, y, x);
        const double sg = f.dot(k) < 0 ? -1 : 1;
        sf += f;
        sk += sg * k;
        const double ratio = length(k) / length(f);
        s1 += ratio;
        s2 += ratio * ratio;
        ++n;
      }
  r.mean_flow_px = length(sf) / double(r.patch_valid);
  r.mean_blur_px = length(sk) / double(r.patch_valid);
  const double mean = s1 / double(n), var = std::max(0.0, s2 / double(n) - mean * mean);
  const double independent = std::max(1.0, double(n) / std::max(1, p.pixels_per_sample));
  r.alpha_sd = std::sqrt(var / independent);
  if (p.short_blur_rule && !p.whole_frame && p.min_resolved_blur_px > 0 && r.mean_blur_px < p.min_resolved_blur_px) {
    r.alpha.reset();
    r.short_blur = r.unresolved = true;
    r.reason = "insufficient blur: the selected patch's blur reads " + format_number("%.2f", r.mean_blur_px) +
               " px, below the " + format_number("%.2f", p.min_resolved_blur_px) +
               " px the blur source resolves (its readings of shorter blur do not follow the length)";
  }
  return r;
}

std::optional<double> median(std::vector<double> v) {
  if (v.empty()) return std::nullopt;
  const size_t n = v.size(), m = n / 2;
  std::nth_element(v.begin(), v.begin() + m, v.end());
  const double hi = v[m];
  if (n % 2) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + m);
  return 0.5 * (lo + hi);
}

Interval bootstrap_median_interval(const std::vector<double>& values, double level, int resamples, uint64_t seed) {
  Interval iv;
  if (values.empty()) return iv;
  if (values.size() == 1 || resamples <= 0) {
    iv.lo = iv.hi = *median(values);
    return iv;
  }
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, values.size() - 1);
  std::vector<double> meds(static_cast<size_t>(resamples));
  std::vector<double> sample(values.size());
  for (int b = 0; b < resamples; ++b) {
    for (auto& s : sample) s = values[pick(rng)];
    meds[size_t(b)] = *median(sample);
  }
  std::sort(meds.begin(), meds.end());
  iv.lo = quantile_sorted(meds, (1 - level) / 2);
  iv.hi = quantile_sorted(meds, (1 + level) / 2);
  return iv;
}

Interval error_model_interval(const std::vector<double>& values, const std::vector<double>& sd, double rel_bias,
                              double level, int resamples, uint64_t seed) {
  Interval iv;
  if (values.empty()) return iv;
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, values.size() - 1);
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::vector<double> meds(static_cast<size_t>(resamples)), sample(values.size());
  for (int b = 0; b < resamples; ++b) {
    const double scale = 1.0 + rel_bias * gauss(rng);  // one length error for the whole clip
    for (auto& s : sample) {
      const size_t i = values.size() > 1 ? pick(rng) : 0;
      s = (values[i] + sd[i] * gauss(rng)) * scale;
    }
    meds[size_t(b)] = *median(sample);
  }
  std::sort(meds.begin(), meds.end());
  iv.lo = std::max(0.0, quantile_sorted(meds, (1 - level) / 2));
  iv.hi = quantile_sorted(meds, (1 + level) / 2);
  return iv;
}

namespace {

std::vector<std::string> evidence_warnings(const std::vector<FrameRecord>& records, const Aggregate& a) {
  std::vector<double> valid_share, blur_px;  // per frame with an estimate
  for (const auto& r : records) {
    if (!r.alpha) continue;
    int64_t area = 0;
    for (const auto& p : r.patches) area += int64_t(p.size) * p.rows();
    valid_share.push_back(area ? double(r.patch_valid) / double(area) : 0.0);
    blur_px.push_back(r.mean_blur_px);
  }
  std::vector<std::string> w;
  if (valid_share.empty()) return w;
  const double share = *median(valid_share), blur = *median(blur_px);
  if (share < kFewValidFraction)
    w.push_back("few pixels: a median " + format_number("%.1f", 100 * share) +
                "% of the selected patch passes the method's tests, so each frame's ratio rests on a handful of pixels");
  if (blur < kNearCutoffBlurPx)
    w.push_back("blur near the cutoff: the selected patches' blur is " + format_number("%.2f", blur) +
                " px (median), close to the 1 px below which the method drops pixels; alpha is unreliable "
                "(more motion per frame would be measured better)");
  if (a.frames_disagree > 0)
    w.push_back("blur and motion disagree in " + std::to_string(a.frames_disagree) + " of " +
                std::to_string(a.frames_skipped + a.frames_used) +
                " frame pairs (blur the flow does not explain: stabilised or edited footage?); those frames give no "
                "estimate");
  if (a.frames_skipped > a.frames_used)
    w.push_back("most frames without estimate: " + std::to_string(a.frames_skipped) + " of " +
                std::to_string(a.frames_skipped + a.frames_used) + " frame pairs had no valid pixel");
  return w;
}

}  // namespace

Aggregate aggregate(const std::vector<FrameRecord>& records, const MethodParams& p) {
  const double min_blur_px = p.min_blur_px;
  Aggregate a;
  std::vector<double> v, short_motion;
  for (const auto& r : records) {
    if (r.alpha) {
      v.push_back(*r.alpha);
      ++a.frames_used;
    } else {
      ++a.frames_skipped;
      a.frames_disagree += r.motion_disagrees;
      // (With the rule on, a frame with short blur and no valid pixel is a short_blur frame too.)
      if (p.short_blur_rule && r.short_blur) {
        ++a.frames_short_blur;
        a.frames_unresolved += r.unresolved;
        if (r.motion_q90_px > 0) short_motion.push_back(r.motion_q90_px);
      }
    }
  }
  // At least as many frames whose blur the flow cannot explain as frames
  // that measure anything: the flow is not the motion during the exposure.
  if (p.disagreement_rule && a.frames_disagree > 0 && a.frames_disagree >= a.frames_used &&
      a.frames_disagree >= a.frames_short_blur) {
    a.motion_disagrees = true;
    return a;
  }
  // More frames with too little blur than frames with an estimate: the
  // estimates are the exceptions (blur read long by error), not the rule.
  if (a.frames_short_blur > 0 && a.frames_short_blur >= a.frames_used && !short_motion.empty()) {
    a.insufficient_blur = true;
    a.motion_px = *median(short_motion);
    a.cutoff_px = min_blur_px;
    a.length_margin_px = kShortBlurMarginPx;
    if (a.frames_unresolved > 0)
      a.length_margin_px = std::max(kShortBlurMarginPx, kUnresolvedBlurPx - min_blur_px);
    a.alpha_upper_bound = (min_blur_px + a.length_margin_px) / a.motion_px;
    return a;
  }
  a.alpha = median(v);
  if (a.alpha && p.length_bias_px > 0) {
    std::vector<double> sd, blur;
    for (const auto& r : records)
      if (r.alpha) sd.push_back(r.alpha_sd), blur.push_back(r.mean_blur_px);
    const double rel_bias = p.length_bias_px / std::max(0.5, *median(blur));
    a.interval = error_model_interval(v, sd, rel_bias);
  } else if (a.alpha) {
    a.interval = bootstrap_median_interval(v);
  }
  a.warnings = evidence_warnings(records, a);
  return a;
}

}  // namespace ss::est
