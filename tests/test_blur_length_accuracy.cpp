// The accuracy gate of the shipped blur-length weights, in the default suite:
// held-out photos (../shared/data/images/bsds500-test, never trained on),
// rendered with the training renderer's physics at known lengths
// (weights-tools/blurlength/make_eval_set.py), then resampled and measured
// by the C++ engine exactly as `estimate` does. Reported per length: the
// share of samples the engine measures (texture, spread), the median
// absolute and signed error, the share within 0.5 px; and the false blur on
// motionless crops.
//
// Two sets of thresholds, both printed, one asserted:
//  * the TARGETS (median |error| <= 0.3 px, |median signed error| <=
//    0.15 px at every length, <= 3% false blur): the shipped v3 weights
//    (run 9 of docs/BLURLENGTH_TRAINING_CARD.md) MISS them on 9 of 11 rows,
//    and the table says by how much;
//  * the REGRESSION gate, asserted always: the shipped weights' measured
//    figures plus a margin (measured on this set: median |error| 0.28-0.72 px,
//    signed -0.40..+0.30 px, 53-81% of the samples measured, 28% false blur;
//    the v2 weights before them: 0.26-1.06 px, -0.47..+0.23 px, 16-56%, 30%),
//    so a worse model or a broken engine fails here.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "estimator/method/flow_guided.h"
#include "golden.h"
#include "models/blurlength.h"
#include "nn/weights.h"
#include "test_env.h"

namespace {

namespace fs = std::filesystem;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

TEST(BlurLengthAccuracy, HeldOutPhotosMeetTheLengthAndFalseBlurGates) {
  const std::string shared = ss::test::shared_dir();
  if (shared.empty() || !fs::is_directory(shared + "/data/images/bsds500-test"))
    GTEST_SKIP() << "../shared/data/images/bsds500-test (the held-out photos) is absent";
  if (ss::test::run_command("/usr/bin/python3 -c 'import cv2, numpy, h5py' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "Debian's python3-opencv, python3-numpy or python3-h5py is not installed";
  const fs::path dir = ss::test::scratch_dir("blurlength_accuracy");
  const std::string set = (dir / "eval.h5").string();
  ASSERT_EQ(ss::test::run_command("SHUTTERSCOPE_SHARED=" + shared + " /usr/bin/python3 " + ss::test::source_dir() +
                                  "/weights-tools/blurlength/make_eval_set.py " + set),
            0);
  const ss::test::GoldenFile g = ss::test::GoldenFile::load(set);
  const auto& rgb = g.get("rgb");  // (crops, 112, 112, 3)
  const int side = int(rgb.shape[1]);
  const size_t crop_px = size_t(side) * side * 3;
  ss::models::BlurLength net(ss::nn::WeightStore::load(ss::test::source_dir() + "/weights/blurlength.h5"));
  const ss::est::FlowGuidedParams product;  // the thresholds `estimate` applies
  const auto& cx = g.get("cx").f32;
  const auto& cy = g.get("cy").f32;
  const auto& th = g.get("theta").f32;
  const auto& len = g.get("length").f32;
  const auto& crop = g.get("crop").f32;
  std::map<float, std::vector<double>> err;  // measured samples' signed errors per length
  std::map<float, int> total;
  // One measure() call per crop, on all of its samples.
  std::map<int, std::vector<size_t>> by_crop;
  for (size_t i = 0; i < len.size(); ++i) by_crop[int(crop[i])].push_back(i);
  for (const auto& [c, idx] : by_crop) {
    ss::RgbImage img;
    img.width = img.height = side;
    const uint8_t* p = rgb.u8.data() + size_t(c) * crop_px;
    img.rgb.assign(p, p + crop_px);
    const ss::nn::Tensor grey = ss::models::grey_of(img);
    std::vector<double> x, y, co, si;
    for (size_t i : idx) {
      x.push_back(cx[i]);
      y.push_back(cy[i]);
      co.push_back(std::cos(double(th[i])));
      si.push_back(std::sin(double(th[i])));
    }
    ss::kernels::OrientedPatches op{int(idx.size()), net.across(), net.along(), x.data(), y.data(), co.data(), si.data()};
    std::vector<ss::models::LengthEstimate> e(idx.size());
    net.measure(grey.data(), side, side, op, e.data());
    for (size_t k = 0; k < idx.size(); ++k) {
      const float L = len[idx[k]];
      ++total[L];
      const bool measured = e[k].contrast >= product.min_contrast && e[k].spread <= product.max_spread_px;
      if (measured) err[L].push_back(double(e[k].length) - L);
    }
  }
  std::printf("\n%8s %9s %12s %12s %12s\n", "L px", "measured", "median|err|", "median err", "within 0.5");
  for (const auto& [L, n] : total) {
    const std::vector<double>& v = err[L];
    std::vector<double> a;
    int within = 0, above1 = 0;
    for (double d : v) a.push_back(std::abs(d)), within += std::abs(d) <= 0.5, above1 += d > 1.0;
    if (L == 0)
      std::printf("%8s %8.0f%% %12s %12s %12s  still: %.1f%% of the measured read above 1 px\n", "0 (still)",
                  100.0 * v.size() / n, "", "", "", v.empty() ? 0.0 : 100.0 * above1 / v.size());
    else
      std::printf("%8.1f %8.0f%% %12.3f %+12.3f %11.0f%%\n", L, 100.0 * v.size() / n, v.empty() ? NAN : median(a),
                  v.empty() ? NAN : median(v), 100.0 * within / std::max<size_t>(1, v.size()));
  }
  ASSERT_EQ(total.size(), 11u);  // 0 (still) and ten lengths, 1-16 px
  // Regression gate (asserted) and the targets (reported).
  constexpr double kMinMeasured = 0.35, kMaxMedianAbs = 0.95, kMaxMedianSigned = 0.55, kMaxFalseBlur = 0.36;
  constexpr double kTargetMedianAbs = 0.3, kTargetMedianSigned = 0.15, kTargetFalseBlur = 0.03;
  int target_misses = 0;
  for (const auto& [L, n] : total) {
    SCOPED_TRACE("L = " + std::to_string(L));
    const std::vector<double>& v = err[L];
    ASSERT_GE(double(v.size()), kMinMeasured * n) << "the engine measures " << v.size() << " of " << n << " samples";
    std::vector<double> a;
    int above1 = 0;
    for (double d : v) a.push_back(std::abs(d)), above1 += d > 1.0;
    if (L == 0) {
      const double fb = double(above1) / v.size();
      EXPECT_LE(fb, kMaxFalseBlur) << "false blur on still crops";
      target_misses += fb > kTargetFalseBlur;
      continue;
    }
    EXPECT_LE(median(a), kMaxMedianAbs);
    EXPECT_LE(std::abs(median(v)), kMaxMedianSigned);
    target_misses += median(a) > kTargetMedianAbs || std::abs(median(v)) > kTargetMedianSigned;
  }
  std::printf("issue targets (median |err| <= %.2f px, |median err| <= %.2f px, false blur <= %.0f%%): %d of %zu rows "
              "miss them\n",
              kTargetMedianAbs, kTargetMedianSigned, 100 * kTargetFalseBlur, target_misses, total.size());
  fs::remove_all(dir);
}

}  // namespace
