// The end-to-end accuracy gate of `estimate` with its default blur source,
// in the default suite: a reduced BSD-like set (2 clips per exposure subset,
// 4 frames each, 640x480, photos of ../shared/data/images; the same seeded
// generator as the 60-clip benchmark, scripts/make_bsd_like.sh), scored by
// scripts/alpha_benchmark.py as the issue "Flow-guided blur length" asks:
// clips whose true blur is >= 1.5 px within the MAE target and inside their
// interval; clips with less blur given a right verdict ("insufficient blur"
// with a bound that holds, or an estimate within 0.02).
//
// Asserted: a REGRESSION gate at the shipped weights' measured figures on
// this set plus a margin (measured with the v3 weights and the whole-frame
// pool, estimate's defaults: MAE 0.0120 over the clips with >= 1.5 px of
// blur, worst subset 0.0241, every low-blur verdict right, every interval
// holding the truth; with the v2 weights and the best patch before them:
// MAE 0.016, worst subset 0.066, 7 of 7 verdicts, 4 of 5 intervals), that
// every frame is a whole-frame pool (the default), and that no selected
// patch overlaps its frame's border margin. Printed beside it: the issue's
// TARGETS (MAE <= 0.015, <= 0.025 per subset, >= 90% right verdicts, >= 90%
// coverage), which this reduced set meets (docs/RESULTS.md has the 60-clip
// figures, where H.264 misses two of them on fresh clips).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <nlohmann/json.hpp>

#include "test_env.h"

namespace {

namespace fs = std::filesystem;

TEST(AlphaGate, ReducedBsdLikeSetWithTheDefaultBlurSource) {
  const std::string shared = ss::test::shared_dir();
  if (shared.empty() || !fs::is_directory(shared + "/data/images/kodak24"))
    GTEST_SKIP() << "../shared/data/images (the clips' photos) is absent";
  std::string why;
  const std::string raft = ss::test::official_raft_small_h5(&why);
  if (raft.empty()) GTEST_SKIP() << why;
  const fs::path dir = ss::test::scratch_dir("alpha_gate");
  const std::string src = ss::test::source_dir();
  ASSERT_EQ(ss::test::run_command("cd " + src + " && CLIPS=2 FRAMES=4 EVAL=0 SHARED=" + shared + " BUILD_DIR=" +
                                  SS_BUILD_DIR + " bash scripts/make_bsd_like.sh " + (dir / "clips").string() +
                                  " >/dev/null"),
            0);
  const std::string out = (dir / "scores.json").string();
  ASSERT_EQ(ss::test::run_command("OMP_NUM_THREADS=2 /usr/bin/python3 " + src + "/scripts/alpha_benchmark.py " +
                                  (dir / "clips").string() + " --shutterscope " + ss::test::cli_path() + " --json " +
                                  out + " -- --weights " + raft),
            0);
  std::ifstream f(out);
  const nlohmann::json j = nlohmann::json::parse(f);
  const auto& all = j["summary"]["all"];
  ASSERT_GT(all["big"].get<int>(), 0);
  ASSERT_GT(all["low"].get<int>(), 0);
  // A clip with >= 1.5 px of blur gets a number, or (the resolution limit:
  // its patch reads below 2 px) "insufficient blur" with a bound that holds;
  // never a wrong bound, another verdict, or nothing.
  int big_verdicts = 0;
  for (const auto& r : j["rows"]) {
    if (r["blur_px"].get<double>() < 1.5 || !r["estimate"].is_null()) continue;
    ++big_verdicts;
    EXPECT_EQ(r["verdict"].get<std::string>(), "insufficient_blur") << r["clip"];
    EXPECT_TRUE(!r["bound"].is_null() && r["alpha"].get<double>() < r["bound"].get<double>())
        << r["clip"] << ": the bound does not hold";
  }
  EXPECT_LE(big_verdicts, 1) << "clips with >= 1.5 px of blur given no number";
  ASSERT_FALSE(all["mae"].is_null());
  const double mae = all["mae"].get<double>();
  const double right = double(all["right_low"].get<int>()) / all["low"].get<int>();
  const double coverage = double(all["covered"].get<int>()) / std::max(1, all["with_interval"].get<int>());
  double worst = 0;
  for (const auto& [name, sub] : j["summary"]["subsets"].items())
    if (!sub["mae"].is_null()) worst = std::max(worst, sub["mae"].get<double>());
  std::printf("reduced set: MAE %.4f (target 0.015), worst subset %.4f (0.025), right verdicts %.0f%% (90%%), "
              "coverage %.0f%% (90%%)\n",
              mae, worst, 100 * right, 100 * coverage);
  EXPECT_LE(mae, 0.02);
  EXPECT_LE(worst, 0.04);
  EXPECT_GE(right, 0.85);  // one clip fewer than measured
  EXPECT_GE(coverage, 0.75);
  int patches = 0, in_margin = 0, frame_pools = 0;
  for (const auto& r : j["rows"]) {
    patches += r["patches"].get<int>();
    frame_pools += r["frame_pools"].get<int>();
    in_margin += r["patches_in_margin"].get<int>();
  }
  EXPECT_GT(patches, 0);
  EXPECT_EQ(frame_pools, patches) << "estimate's default with the flow-guided source is the whole-frame pool";
  EXPECT_EQ(in_margin, 0) << "selected patches overlap the border margin";
  fs::remove_all(dir);
}

}  // namespace
