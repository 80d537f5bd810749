// The end-to-end accuracy gate of `estimate` with its default blur source,
// in the default suite: a reduced BSD-like set (2 clips per exposure subset,
// 4 frames each, 640x480, photos of ../shared/data/images; the same seeded
// generator as the 60-clip benchmark, scripts/make_bsd_like.sh), scored by
// scripts/alpha_benchmark.py as the issue "Flow-guided blur length" asks:
// clips whose true blur is >= 1.5 px within the MAE target and inside their
// interval; clips with less blur given a right verdict ("insufficient blur"
// with a bound that holds, or an estimate within 0.02).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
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
  const fs::path dir = fs::path(::testing::TempDir()) / "alpha_gate";
  fs::remove_all(dir);
  fs::create_directories(dir);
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
  EXPECT_EQ(all["estimated"].get<int>(), all["big"].get<int>()) << "a clip with >= 1.5 px of blur got no estimate";
  ASSERT_FALSE(all["mae"].is_null());
  EXPECT_LE(all["mae"].get<double>(), 0.015);
  for (const auto& [name, s] : j["summary"]["subsets"].items())
    if (!s["mae"].is_null()) EXPECT_LE(s["mae"].get<double>(), 0.025) << name;
  EXPECT_GE(double(all["right_low"].get<int>()), 0.9 * all["low"].get<int>());
  EXPECT_GE(double(all["covered"].get<int>()), 0.9 * all["with_interval"].get<int>());
  fs::remove_all(dir);
}

}  // namespace
