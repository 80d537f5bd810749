// The method on hand-made flow/blur fields whose answer is known exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <random>

#include "estimator/method/method.h"

using namespace ss;
using namespace ss::est;

namespace {

nn::Tensor field(int H, int W, float u, float v) {
  nn::Tensor t = nn::Tensor::zeros({2, H, W});  // (2,H,W)
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      t.at(0, y, x) = u;
      t.at(1, y, x) = v;
    }
  return t;
}

void set(nn::Tensor& t, int y, int x, double u, double v) {
  t.at(0, y, x) = float(u);
  t.at(1, y, x) = float(v);
}

PixelTest one(double fu, double fv, double ku, double kv, double phi = 5) {
  nn::Tensor f = field(1, 1, float(fu), float(fv));  // (2,1,1)
  nn::Tensor k = field(1, 1, float(ku), float(kv));  // (2,1,1)
  return classify_pixels(f, k, phi)[0];
}

}  // namespace

TEST(EstimatorMethod, FlowAndBlurMagnitudeBoundaries) {
  // |f| <= 1 is excluded, exactly at 1 too.
  EXPECT_EQ(one(1.0, 0.0, 1.0, 0.0), PixelTest::FlowTooSmall);
  EXPECT_EQ(one(0.0, -1.0, 0.0, -1.0), PixelTest::FlowTooSmall);  // |f| = 1 pointing up
  EXPECT_EQ(one(1.01, 0.0, 0.5, 0.0), PixelTest::BlurTooSmall);
  // |K| <= 1 is excluded, exactly at 1 too.
  EXPECT_EQ(one(4.0, 0.0, 1.0, 0.0), PixelTest::BlurTooSmall);
  EXPECT_EQ(one(4.0, 0.0, 1.001, 0.0), PixelTest::Valid);
  // |K| > |f| is excluded; |K| == |f| is kept.
  EXPECT_EQ(one(3.0, 0.0, 3.0, 0.0), PixelTest::Valid);
  EXPECT_EQ(one(3.0, 0.0, 3.01, 0.0), PixelTest::BlurLongerThanFlow);
  EXPECT_EQ(one(0.0, 0.0, 0.0, 0.0), PixelTest::FlowTooSmall);
  EXPECT_EQ(one(NAN, 0.0, 2.0, 0.0), PixelTest::NotFinite);
}

TEST(EstimatorMethod, AngleTestUsesTheAbsoluteValue) {
  const double f = 10;
  auto at = [&](double deg, bool flip) {
    const double r = deg * M_PI / 180, s = flip ? -1 : 1;
    return one(f, 0, s * 5 * std::cos(r), s * 5 * std::sin(r));
  };
  EXPECT_EQ(at(4.9, false), PixelTest::Valid);
  EXPECT_EQ(at(5.1, false), PixelTest::AngleTooLarge);
  // A blur vector pointing backwards is the same blur: still valid.
  EXPECT_EQ(at(4.9, true), PixelTest::Valid);
  EXPECT_EQ(at(5.1, true), PixelTest::AngleTooLarge);
  EXPECT_EQ(at(90, false), PixelTest::AngleTooLarge);
  // phi is a parameter.
  EXPECT_EQ(one(f, 0, 5 * std::cos(6 * M_PI / 180), 5 * std::sin(6 * M_PI / 180), 7.0), PixelTest::Valid);
}

TEST(EstimatorMethod, PatchSearchFindsThePlantedPatch) {
  const int H = 60, W = 80;
  std::vector<uint8_t> mask(H * W, 0);
  std::mt19937 rng(3);
  // Sparse noise everywhere, a dense 10x10 block at (x=47, y=21).
  for (auto& m : mask) m = (rng() % 10) == 0;
  for (int y = 21; y < 31; ++y)
    for (int x = 47; x < 57; ++x) mask[y * W + x] = 1;
  const Patch p = find_best_patch(mask, H, W, 10);
  EXPECT_EQ(p.x, 47);
  EXPECT_EQ(p.y, 21);
  EXPECT_EQ(p.valid, 100);
  EXPECT_EQ(p.size, 10);
  // Brute force over every window agrees on the maximum.
  int64_t best = 0;
  for (int y = 0; y + 10 <= H; ++y)
    for (int x = 0; x + 10 <= W; ++x) {
      int64_t c = 0;
      for (int j = 0; j < 10; ++j)
        for (int i = 0; i < 10; ++i) c += mask[(y + j) * W + x + i];
      best = std::max(best, c);
    }
  EXPECT_EQ(p.valid, best);
}

TEST(EstimatorMethod, PatchTiesGoToSmallestYThenSmallestX) {
  const int H = 40, W = 40;
  std::vector<uint8_t> mask(H * W, 0);
  auto block = [&](int x0, int y0) {
    for (int y = y0; y < y0 + 5; ++y)
      for (int x = x0; x < x0 + 5; ++x) mask[y * W + x] = 1;
  };
  block(30, 10);  // same count, smaller y: wins over both below
  block(2, 25);
  block(20, 25);
  Patch p = find_best_patch(mask, H, W, 5);
  EXPECT_EQ(p.y, 10);
  EXPECT_EQ(p.x, 30);
  std::fill(mask.begin(), mask.end(), 0);
  block(20, 25);
  block(2, 25);  // same y: smaller x wins
  p = find_best_patch(mask, H, W, 5);
  EXPECT_EQ(p.y, 25);
  EXPECT_EQ(p.x, 2);
  // A window larger than the frame is clamped to it.
  p = find_best_patch(mask, H, W, 100);
  EXPECT_EQ(p.size, 40);
  EXPECT_EQ(p.x, 0);
  EXPECT_EQ(p.valid, 50);
}

TEST(EstimatorMethod, KnownAlphaWithPlantedOutliers) {
  const int H = 50, W = 70;
  const double alpha = 0.37;
  nn::Tensor f = field(H, W, 0, 0);  // (2,H,W)
  nn::Tensor k = field(H, W, 0, 0);  // (2,H,W)
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-1, 1);
  // A 30x30 region at (x=33,y=12) of coherent motion, varying direction, K = +-alpha f
  // with random signs: sign alignment must make the random signs harmless.
  for (int y = 12; y < 42; ++y)
    for (int x = 33; x < 63; ++x) {
      const double u = 8 + 2 * U(rng), v = 3 + 2 * U(rng), s = (rng() & 1) ? 1 : -1;
      set(f, y, x, u, v);
      set(k, y, x, s * alpha * u, s * alpha * v);
    }
  // Outliers inside the patch that each test must drop: if one slipped in the ratio would move.
  set(f, 20, 40, 8, 0), set(k, 20, 40, 0, 8);     // perpendicular
  set(f, 21, 40, 8, 0), set(k, 21, 40, 9, 0);     // blur longer than flow
  set(f, 22, 40, 0.5, 0), set(k, 22, 40, 0.4, 0); // flow too small
  set(f, 23, 40, 8, 0), set(k, 23, 40, 0.9, 0);   // blur too small
  // A few stray valid pixels elsewhere with a wrong alpha, too few to win the patch.
  for (int i = 0; i < 5; ++i) set(f, 2, 2 + 3 * i, 10, 0), set(k, 2, 2 + 3 * i, 9, 0);
  MethodParams p;  // D = 30, phi = 5
  const FrameRecord r = estimate_frame(f, k, p, 4);
  ASSERT_TRUE(r.alpha.has_value()) << r.reason;
  EXPECT_EQ(r.frame, 4);
  ASSERT_EQ(r.patches.size(), 1u);
  EXPECT_EQ(r.patches[0].x, 33);
  EXPECT_EQ(r.patches[0].y, 12);
  EXPECT_EQ(r.patch_valid, 900 - 4);
  EXPECT_EQ(r.valid_pixels, 900 - 4 + 5);
  EXPECT_EQ(r.test_counts[size_t(PixelTest::AngleTooLarge)], 1);
  EXPECT_EQ(r.test_counts[size_t(PixelTest::BlurLongerThanFlow)], 1);
  EXPECT_EQ(r.test_counts[size_t(PixelTest::BlurTooSmall)], 1);
  EXPECT_NEAR(*r.alpha, alpha, 1e-5);
  // The median-of-ratios option sees the same pixels.
  p.ratio = PatchRatio::MedianRatios;
  EXPECT_NEAR(*estimate_frame(f, k, p, 4).alpha, alpha, 1e-5);
}

TEST(EstimatorMethod, NegatedBlurGivesAlphaNotGarbage) {
  const int H = 32, W = 32;
  nn::Tensor f = field(H, W, 6, -4);               // (2,H,W)
  nn::Tensor k = field(H, W, -0.3f * 6, 0.3f * 4); // (2,H,W): K = -0.3 f everywhere
  // Half the pixels with K = +0.3 f: without alignment the mean K would vanish.
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; x += 2) set(k, y, x, 0.3 * 6, -0.3 * 4);
  const FrameRecord r = estimate_frame(f, k, MethodParams{}, 0);
  ASSERT_TRUE(r.alpha.has_value());
  EXPECT_NEAR(*r.alpha, 0.3, 1e-5);
}

TEST(EstimatorMethod, ExtraPatchesDoNotOverlap) {
  const int H = 40, W = 100;
  nn::Tensor f = field(H, W, 10, 0);  // (2,H,W)
  nn::Tensor k = field(H, W, 0, 0);   // (2,H,W)
  for (int y = 0; y < 10; ++y)
    for (int x = 0; x < 10; ++x) {
      set(k, 5 + y, 5 + x, 2, 0);    // alpha 0.2
      set(k, 20 + y, 60 + x, 4, 0);  // alpha 0.4
    }
  MethodParams p;
  p.patch = 10;
  p.patches = 2;
  const FrameRecord r = estimate_frame(f, k, p, 0);
  ASSERT_EQ(r.patches.size(), 2u);
  EXPECT_EQ(r.patches[0].x, 5);
  EXPECT_EQ(r.patches[1].x, 60);
  EXPECT_NEAR(*r.alpha, 0.3, 1e-6);  // pooled pixels: (2+4)/2 / 10
}

TEST(EstimatorMethod, FrameWithoutValidPixelSaysWhy) {
  nn::Tensor f = field(20, 20, 0.2f, 0);  // (2,20,20): static scene
  nn::Tensor k = field(20, 20, 0, 0);     // (2,20,20)
  const FrameRecord r = estimate_frame(f, k, MethodParams{}, 9);
  EXPECT_FALSE(r.alpha.has_value());
  EXPECT_EQ(r.valid_pixels, 0);
  EXPECT_TRUE(r.patches.empty());
  EXPECT_NE(r.reason.find("no valid pixel"), std::string::npos) << r.reason;
  EXPECT_NE(r.reason.find("400 flow<=1px"), std::string::npos) << r.reason;
  const Aggregate a = aggregate({r});
  EXPECT_FALSE(a.alpha.has_value());
  EXPECT_EQ(a.frames_skipped, 1);
  EXPECT_EQ(a.frames_used, 0);
}

TEST(EstimatorMethod, MedianOddEvenAndEmpty) {
  EXPECT_FALSE(median({}).has_value());
  EXPECT_DOUBLE_EQ(*median({3.0}), 3.0);
  EXPECT_DOUBLE_EQ(*median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_DOUBLE_EQ(*median({4.0, 1.0, 3.0, 2.0}), 2.5);
  EXPECT_DOUBLE_EQ(*median({0.1, 0.9}), 0.5);
}

TEST(EstimatorMethod, AggregateSkipsMissingFramesAndBootstrapIsSeededAndBrackets) {
  std::vector<FrameRecord> recs(7);
  const double vals[] = {0.2, 0.25, 0.22, 0.3, 0.21};
  for (int i = 0; i < 5; ++i) recs[i].alpha = vals[i];
  const Aggregate a = aggregate(recs);
  EXPECT_EQ(a.frames_used, 5);
  EXPECT_EQ(a.frames_skipped, 2);
  EXPECT_DOUBLE_EQ(*a.alpha, 0.22);
  EXPECT_LE(a.interval.lo, 0.22);
  EXPECT_GE(a.interval.hi, 0.22);
  EXPECT_GE(a.interval.lo, 0.2);
  EXPECT_LE(a.interval.hi, 0.3);
  const std::vector<double> v(vals, vals + 5);
  const Interval i1 = bootstrap_median_interval(v), i2 = bootstrap_median_interval(v);
  EXPECT_EQ(i1.lo, i2.lo);
  EXPECT_EQ(i1.hi, i2.hi);
  // More data from one distribution: the interval narrows.
  std::mt19937 rng(1);
  std::normal_distribution<double> N(0.24, 0.02);
  std::vector<double> small, big;
  for (int i = 0; i < 10; ++i) small.push_back(N(rng));
  for (int i = 0; i < 400; ++i) big.push_back(N(rng));
  const Interval is = bootstrap_median_interval(small), ib = bootstrap_median_interval(big);
  EXPECT_LT(ib.hi - ib.lo, is.hi - is.lo);
  EXPECT_LT(ib.lo, 0.24);
  EXPECT_GT(ib.hi, 0.24);

  // Coverage on planted data: kTrials clips of kFrames per-frame alphas drawn
  // (seeded) from a known skewed distribution, lognormal with median exactly
  // 0.24 (sd of log 0.25), each through aggregate(), whose interval is the
  // product's bootstrap_median_interval at its nominal 95%. The share of
  // clips whose interval holds the true median must be near 0.95, and the
  // share that misses on each side near 0.025.
  // Tolerance: a share of T = 2000 independent trials at p has binomial sd
  // sqrt(p (1 - p) / T), 0.0049 at p = 0.95 and 0.0035 at p = 0.025; we
  // allow 4 sd (chance < 1e-4 that a routine exactly at the centre fails).
  // The centre is the nominal level less kUnder = 0.01, the percentile
  // bootstrap of a median's own undercoverage, which is real: 10000 trials
  // each (sd 0.0024) measured 0.942, 0.940, 0.944 and 0.938 at n = 10, 20,
  // 40 and 41, with 0.027-0.032 missed on each side. Hence coverage in
  // 0.94 +- 0.0195 (the nominal 0.95 is inside) and each side's misses in
  // 0.030 +- 0.014. An interval 15% narrower (0.90 here) or 20% wider (0.97)
  // fails.
  constexpr int kTrials = 2000, kFrames = 20;
  constexpr double kLevel = 0.95, kTrue = 0.24, kUnder = 0.01;
  const double sd_cover = std::sqrt(kLevel * (1 - kLevel) / kTrials);
  const double tail = (1 - kLevel) / 2, sd_tail = std::sqrt(tail * (1 - tail) / kTrials);
  std::mt19937_64 gen(20261218);
  std::normal_distribution<double> log_alpha(std::log(kTrue), 0.25);
  int cover = 0, below = 0, above = 0;
  for (int t = 0; t < kTrials; ++t) {
    std::vector<FrameRecord> clip(kFrames);
    for (auto& r : clip) r.alpha = std::exp(log_alpha(gen));
    const Aggregate ag = aggregate(clip);
    ASSERT_TRUE(ag.alpha.has_value());
    if (kTrue < ag.interval.lo)
      ++above;  // the interval lies above the truth
    else if (kTrue > ag.interval.hi)
      ++below;
    else
      ++cover;
  }
  const double share = double(cover) / kTrials, share_above = double(above) / kTrials,
               share_below = double(below) / kTrials;
  std::cout << "[bootstrap coverage] " << kTrials << " trials of " << kFrames << " frames: " << share
            << " hold the true median (nominal " << kLevel << "), " << share_above << " above it, " << share_below
            << " below\n";
  EXPECT_NEAR(share, kLevel - kUnder, 4 * sd_cover);
  EXPECT_NEAR(share_above, tail + kUnder / 2, 4 * sd_tail);
  EXPECT_NEAR(share_below, tail + kUnder / 2, 4 * sd_tail);
}

TEST(EstimatorMethod, WarningsSayWhenTheEvidenceIsWeak) {
  // A well-supported clip: the whole 40x40 frame moves 10 px with 2.4 px of
  // blur along the flow. No warning.
  nn::Tensor f = field(40, 40, 10, 0);   // (2,40,40)
  nn::Tensor k = field(40, 40, 2.4f, 0);  // (2,40,40)
  std::vector<FrameRecord> good;
  for (int i = 0; i < 3; ++i) good.push_back(estimate_frame(f, k, MethodParams{}, i));
  const Aggregate ag = aggregate(good);
  ASSERT_TRUE(ag.alpha.has_value());
  EXPECT_NEAR(*ag.alpha, 0.24, 1e-6);
  EXPECT_TRUE(ag.warnings.empty()) << ag.warnings[0];

  // Blur of 1.5 px: still an estimate, but the blur sits near the cutoff.
  nn::Tensor k_short = field(40, 40, 1.5f, 0);  // (2,40,40)
  const Aggregate as = aggregate({estimate_frame(f, k_short, MethodParams{}, 0)});
  ASSERT_EQ(as.warnings.size(), 1u);
  EXPECT_NE(as.warnings[0].find("blur near the cutoff"), std::string::npos) << as.warnings[0];
  EXPECT_NE(as.warnings[0].find("1.50 px"), std::string::npos) << as.warnings[0];

  // Only 50 of the 900 pixels of the 30x30 patch are valid (5.6% < 10%),
  // and in two of three frames none is: both rules fire, the cutoff one not.
  nn::Tensor k_sparse = field(40, 40, 0, 0);  // (2,40,40)
  for (int i = 0; i < 50; ++i) set(k_sparse, 5 + i / 10, 5 + i % 10, 3.0, 0.0);
  const nn::Tensor k_none = field(40, 40, 0, 0);  // (2,40,40)
  const Aggregate aw = aggregate({estimate_frame(f, k_sparse, MethodParams{}, 0),
                                  estimate_frame(f, k_none, MethodParams{}, 1),
                                  estimate_frame(f, k_none, MethodParams{}, 2)});
  ASSERT_TRUE(aw.alpha.has_value());
  EXPECT_NEAR(*aw.alpha, 0.3, 1e-6);
  ASSERT_EQ(aw.warnings.size(), 2u);
  EXPECT_NE(aw.warnings[0].find("few pixels: a median 5.6%"), std::string::npos) << aw.warnings[0];
  EXPECT_NE(aw.warnings[1].find("2 of 3 frame pairs"), std::string::npos) << aw.warnings[1];

  // Pooled patches count their whole area: 3 patches of 10x10 at 40% valid each.
  MethodParams pooled;
  pooled.patch = 10;
  pooled.patches = 3;
  nn::Tensor k_blocks = field(40, 40, 0, 0);  // (2,40,40)
  for (int b = 0; b < 3; ++b)
    for (int i = 0; i < 40; ++i) set(k_blocks, 12 * b + i / 10, 12 * b + i % 10, 3.0, 0.0);
  const FrameRecord rp = estimate_frame(f, k_blocks, pooled, 0);
  ASSERT_EQ(rp.patches.size(), 3u);
  EXPECT_EQ(rp.patch_valid, 120);
  EXPECT_TRUE(aggregate({rp}).warnings.empty());
  // Without an estimate there is nothing to warn about: the CLI reports "no estimate".
  EXPECT_TRUE(aggregate({estimate_frame(f, k_none, MethodParams{}, 0)}).warnings.empty());
}

// A strip of wrong alpha at the frame's edge (as extrapolated flow and padded
// blur give) beside a smaller region of the true alpha inside: without a
// margin the edge strip wins the patch; with it no pixel of the band is valid
// and the selected patch does not overlap the band.
TEST(EstimatorMethod, BorderMarginKeepsPatchesOffTheEdge) {
  const int H = 60, W = 90, D = 10;
  nn::Tensor f = field(H, W, 10, 0);  // (2,H,W)
  nn::Tensor k = field(H, W, 0, 0);   // (2,H,W)
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < 12; ++x) set(k, y, x, 8, 0);  // alpha 0.8 along the left edge
  for (int y = 25; y < 25 + D; ++y)
    for (int x = 40; x < 40 + D; ++x) set(k, y, x, 3, 0);  // alpha 0.3 inside
  MethodParams p;
  p.patch = D;
  const FrameRecord paper = estimate_frame(f, k, p, 0);
  ASSERT_TRUE(paper.alpha.has_value());
  EXPECT_EQ(paper.patches[0].x, 0);  // the paper's search lands on the edge strip
  EXPECT_NEAR(*paper.alpha, 0.8, 1e-6);
  EXPECT_EQ(paper.border.widest(), 0);

  p.border_px = 12;
  const FrameRecord r = estimate_frame(f, k, p, 0);
  ASSERT_TRUE(r.alpha.has_value()) << r.reason;
  EXPECT_EQ(r.border.left, 12);
  EXPECT_EQ(r.border.right, 12);
  EXPECT_EQ(r.border.top, 12);
  EXPECT_EQ(r.border.bottom, 12);
  EXPECT_EQ(r.patches[0].x, 40);
  EXPECT_EQ(r.patches[0].y, 25);
  EXPECT_NEAR(*r.alpha, 0.3, 1e-6);
  // Every band pixel is counted as "in border", whatever its own tests say.
  EXPECT_EQ(r.test_counts[size_t(PixelTest::InBorder)], int64_t(H) * W - int64_t(H - 24) * (W - 24));
  EXPECT_EQ(r.valid_pixels, D * D);

  // Valid pixels only in a 4-column strip right next to the band: every
  // 10-wide window holding the strip ties, and the raster order alone would
  // take the first, which overlaps the band by 6 columns. The band is
  // excluded from the search, so the first window inside it is taken.
  for (int y = 25; y < 25 + D; ++y)
    for (int x = 40; x < 40 + D; ++x) set(k, y, x, 0, 0);
  for (int y = 12; y < 48; ++y)
    for (int x = 12; x < 16; ++x) set(k, y, x, 5, 0);  // alpha 0.5, 4 columns wide
  const FrameRecord r2 = estimate_frame(f, k, p, 0);
  ASSERT_FALSE(r2.patches.empty());
  EXPECT_EQ(r2.patches[0].x, 12);
  EXPECT_EQ(r2.patches[0].y, 12);
  EXPECT_NEAR(*r2.alpha, 0.5, 1e-6);
  EXPECT_GE(r2.patches[0].y, 12);
  EXPECT_LE(r2.patches[0].x + D, W - 12);
  EXPECT_LE(r2.patches[0].y + D, H - 12);
}

// Each side's band is the largest displacement towards that side: content
// that moves d px towards an edge leaves the frame within d px of it, while
// the opposite side's content stays in view and keeps the base margin.
TEST(EstimatorMethod, BorderFromFlowIsTheLargestDisplacementTowardsEachSideCappedToFitAPatch) {
  nn::Tensor f = field(60, 90, 3, 4);  // (2,60,90): 3 px right, 4 px down everywhere
  set(f, 30, 30, 12.2, 0);             // the largest displacement to the right: 12.2 px
  set(f, 10, 10, -1.5, -6.3);          // to the left 1.5 px, upwards 6.3 px
  f.at(0, 31, 31) = std::nanf("");     // NaN flow is ignored
  f.at(1, 31, 31) = 100.f;             // (and so is the finite half of that vector)
  MethodParams p;
  p.patch = 10;
  auto sides = [&] {
    const BorderMargin m = border_margin(f, p);
    return std::vector<int>{m.left, m.top, m.right, m.bottom};
  };
  EXPECT_EQ(sides(), (std::vector<int>{0, 0, 0, 0}));  // the paper: no margin
  p.border_px = 1;
  EXPECT_EQ(sides(), (std::vector<int>{1, 1, 1, 1}));
  p.border_from_flow = true;
  EXPECT_EQ(sides(), (std::vector<int>{2, 7, 13, 4}));  // ceil(1.5), ceil(6.3), ceil(12.2), 4
  EXPECT_EQ(border_margin(f, p).widest(), 13);
  p.border_px = 20;
  EXPECT_EQ(sides(), (std::vector<int>{20, 20, 20, 20}));
  p.border_px = 40;  // a 10x10 patch still fits: (90 - 10) / 2 = 40 across, (60 - 10) / 2 = 25 down
  EXPECT_EQ(sides(), (std::vector<int>{40, 25, 40, 25}));
  EXPECT_TRUE(estimate_frame(f, field(60, 90, 0.6f * 3, 0.6f * 4), p, 0).alpha.has_value());
  // Pixels in the band: exactly those within each side's width of that edge.
  p.border_px = 0;
  const BorderMargin m = border_margin(f, p);
  EXPECT_TRUE(m.contains(1, 30, 90, 60));
  EXPECT_FALSE(m.contains(2, 30, 90, 60));
  EXPECT_TRUE(m.contains(90 - 13, 30, 90, 60));
  EXPECT_FALSE(m.contains(90 - 14, 30, 90, 60));
  EXPECT_TRUE(m.contains(45, 6, 90, 60));
  EXPECT_FALSE(m.contains(45, 7, 90, 60));
  EXPECT_TRUE(m.contains(45, 60 - 4, 90, 60));
  EXPECT_FALSE(m.contains(45, 60 - 5, 90, 60));
}

// The anisotropy rule (flow-guided): a frame whose blur along the flow is no
// longer than across it is "insufficient blur", and the clip's bound then
// uses kUnresolvedBlurPx, not the 1 px cutoff.
TEST(EstimatorMethod, UnresolvedBlurIsInsufficientWithTheWiderBound) {
  nn::Tensor f = field(40, 40, 10, 0);   // (2,40,40): 10 px per frame
  nn::Tensor k = field(40, 40, 1.6f, 0); // (2,40,40): reads 1.6 px along the flow everywhere
  MethodParams p;
  p.patch = 10;
  p.short_blur_rule = true;
  p.min_anisotropy_px = kFlowGuidedMinAnisotropyPx;
  BlurEvidence soft;  // the texture reads 1.5 px across the flow too
  soft.probes = 64;
  soft.along_median_px = 1.6;
  soft.across_median_px = 1.5;
  soft.anisotropy_median_px = 0.1;
  const FrameRecord r = estimate_frame(f, k, p, 0, soft);
  EXPECT_FALSE(r.alpha.has_value());
  EXPECT_TRUE(r.short_blur);
  EXPECT_TRUE(r.unresolved);
  EXPECT_NE(r.reason.find("own softness"), std::string::npos) << r.reason;
  const Aggregate a = aggregate({r, r, r}, p);
  ASSERT_TRUE(a.insufficient_blur);
  EXPECT_EQ(a.frames_unresolved, 3);
  EXPECT_NEAR(a.alpha_upper_bound, kUnresolvedBlurPx / 10.0, 1e-9);
  EXPECT_NEAR(a.cutoff_px + a.length_margin_px, kUnresolvedBlurPx, 1e-12);

  // Each condition matters: clear anisotropy, too few probes, a long
  // along-reading, the rule off, or no evidence at all give the estimate.
  auto estimates = [&](BlurEvidence e, double min_aniso) {
    MethodParams q = p;
    q.min_anisotropy_px = min_aniso;
    const FrameRecord s = estimate_frame(f, k, q, 0, e);
    return s.alpha.has_value() && !s.unresolved;
  };
  BlurEvidence clear = soft;
  clear.anisotropy_median_px = 0.5;
  EXPECT_TRUE(estimates(clear, kFlowGuidedMinAnisotropyPx));
  BlurEvidence few = soft;
  few.probes = kMinAnisotropyProbes - 1;
  EXPECT_TRUE(estimates(few, kFlowGuidedMinAnisotropyPx));
  BlurEvidence longer = soft;
  longer.along_median_px = kUnresolvedAlongMaxPx;
  longer.anisotropy_median_px = -3;
  EXPECT_TRUE(estimates(longer, kFlowGuidedMinAnisotropyPx));
  EXPECT_TRUE(estimates(soft, 0));
  EXPECT_TRUE(estimates(BlurEvidence{}, kFlowGuidedMinAnisotropyPx));
  EXPECT_NEAR(*estimate_frame(f, k, p, 0, clear).alpha, 0.16, 1e-6);

  // Frames stopped by the 1 px cutoff alone keep the narrower bound.
  nn::Tensor short_k = field(40, 40, 0.5f, 0);  // (2,40,40)
  const Aggregate b = aggregate({estimate_frame(f, short_k, p, 0), estimate_frame(f, short_k, p, 1)}, p);
  ASSERT_TRUE(b.insufficient_blur);
  EXPECT_EQ(b.frames_unresolved, 0);
  EXPECT_NEAR(b.alpha_upper_bound, (1.0 + kShortBlurMarginPx) / 10.0, 1e-9);
}

// The resolution limit (flow-guided): a selected patch whose blur reads below
// min_resolved_blur_px is "insufficient blur" with the wider bound, because
// the length model's readings below it do not follow the true length.
TEST(EstimatorMethod, PatchBlurBelowTheResolutionLimitIsInsufficientNotANumber) {
  nn::Tensor f = field(40, 40, 10, 0);     // (2,40,40): 10 px per frame
  nn::Tensor k = field(40, 40, 1.6f, 0);   // (2,40,40): 1.6 px along the flow
  nn::Tensor k2 = field(40, 40, 2.4f, 0);  // (2,40,40): 2.4 px along the flow
  MethodParams p;
  p.patch = 10;
  p.short_blur_rule = true;
  p.min_resolved_blur_px = kFlowGuidedMinResolvedBlurPx;
  const FrameRecord r = estimate_frame(f, k, p, 0);
  EXPECT_FALSE(r.alpha.has_value());
  EXPECT_TRUE(r.short_blur);
  EXPECT_TRUE(r.unresolved);
  EXPECT_NEAR(r.mean_blur_px, 1.6, 1e-5);  // the record still says what was read
  EXPECT_NE(r.reason.find("resolves"), std::string::npos) << r.reason;
  const Aggregate a = aggregate({r, r}, p);
  ASSERT_TRUE(a.insufficient_blur);
  EXPECT_NEAR(a.alpha_upper_bound, kUnresolvedBlurPx / 10.0, 1e-9);

  // Above the limit the frame measures; the rule off, the paper's rules
  // (no short_blur_rule) and the whole-frame pool keep the number.
  EXPECT_NEAR(*estimate_frame(f, k2, p, 0).alpha, 0.24, 1e-6);
  MethodParams off = p;
  off.min_resolved_blur_px = 0;
  EXPECT_NEAR(*estimate_frame(f, k, off, 0).alpha, 0.16, 1e-6);
  MethodParams paper = p;
  paper.short_blur_rule = false;
  EXPECT_NEAR(*estimate_frame(f, k, paper, 0).alpha, 0.16, 1e-6);
  MethodParams frame = p;
  frame.whole_frame = true;
  EXPECT_NEAR(*estimate_frame(f, k, frame, 0).alpha, 0.16, 1e-6);

  // More resolved frames than unresolved ones: alpha from the resolved ones.
  const FrameRecord r2 = estimate_frame(f, k2, p, 1);
  const Aggregate b = aggregate({r, r2, r2}, p);
  ASSERT_FALSE(b.insufficient_blur);
  ASSERT_TRUE(b.alpha.has_value());
  EXPECT_NEAR(*b.alpha, 0.24, 1e-6);
  EXPECT_EQ(b.frames_short_blur, 1);
}

// The disagreement rule: a frame where most textured points show blur their
// flow cannot explain gives no alpha; the clip gives the verdict when such
// frames are at least as many as those that measure anything, and a warning
// otherwise.
TEST(EstimatorMethod, BlurTheMotionDoesNotExplainIsAVerdictNotAnAlpha) {
  nn::Tensor f = field(40, 40, 10, 0);  // (2,40,40): 10 px per frame
  nn::Tensor k = field(40, 40, 3, 0);   // (2,40,40): 3 px along the flow: alpha 0.3
  MethodParams p;
  p.patch = 10;
  p.disagreement_rule = true;
  BlurEvidence stabilised;
  stabilised.motion_points = 40;
  stabilised.directional_points = 36;
  stabilised.unexplained_points = 30;
  stabilised.directional_blur_px = 6;
  stabilised.directional_flow_px = 0.1;
  const FrameRecord bad = estimate_frame(f, k, p, 0, stabilised);
  EXPECT_TRUE(bad.motion_disagrees);
  EXPECT_FALSE(bad.alpha.has_value());
  EXPECT_NE(bad.reason.find("30 of 40"), std::string::npos) << bad.reason;
  // Each condition matters: fewer than kDisagreeShare unexplained, too few points, the rule off.
  BlurEvidence half = stabilised;  // just under kDisagreeShare of the points
  half.unexplained_points = 11;
  EXPECT_NEAR(*estimate_frame(f, k, p, 0, half).alpha, 0.3, 1e-6);
  BlurEvidence few = stabilised;
  few.motion_points = kMinMotionPoints - 1;
  few.unexplained_points = few.motion_points;
  EXPECT_TRUE(estimate_frame(f, k, p, 0, few).alpha.has_value());
  MethodParams off = p;
  off.disagreement_rule = false;
  EXPECT_TRUE(estimate_frame(f, k, off, 0, stabilised).alpha.has_value());

  const FrameRecord good = estimate_frame(f, k, p, 1, half);
  const Aggregate verdict = aggregate({bad, bad, good}, p);
  EXPECT_TRUE(verdict.motion_disagrees);
  EXPECT_FALSE(verdict.alpha.has_value());
  EXPECT_EQ(verdict.frames_disagree, 2);
  const Aggregate tie = aggregate({bad, good}, p);
  EXPECT_TRUE(tie.motion_disagrees);
  const Aggregate warned = aggregate({bad, good, good}, p);
  EXPECT_FALSE(warned.motion_disagrees);
  ASSERT_TRUE(warned.alpha.has_value());
  EXPECT_NEAR(*warned.alpha, 0.3, 1e-9);
  bool said = false;
  for (const auto& w : warned.warnings) said = said || w.find("blur and motion disagree in 1 of 3") != std::string::npos;
  EXPECT_TRUE(said);
  EXPECT_FALSE(aggregate({bad, bad}, off).motion_disagrees);
}
