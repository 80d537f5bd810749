// Dataset discovery (synth and Beam-Splitter layouts) and the MAE table.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "estimator/eval/evaluation.h"
#include "estimator/report/report.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::est;
namespace fs = std::filesystem;

TEST(EstimatorEval, BsdFolderNamesGiveExposureAndAlpha) {
  auto b = parse_bsd_folder("/data/BSD/BSD_2ms16ms/test/024/Blur/RGB");
  ASSERT_TRUE(b.has_value());
  EXPECT_DOUBLE_EQ(b->alpha, 0.24);
  EXPECT_EQ(b->subset, "16ms");
  EXPECT_DOUBLE_EQ(*b->fps, 15.0);
  auto s = parse_bsd_folder("BSD_3ms24ms/train/7/Sharp/RGB/");
  ASSERT_TRUE(s.has_value());
  EXPECT_NEAR(s->alpha, 0.045, 1e-12);
  EXPECT_EQ(s->subset, "3ms");
  EXPECT_NEAR(parse_bsd_folder("x/BSD_1ms8ms/valid/3/Blur/RGB")->alpha, 0.12, 1e-12);
  EXPECT_FALSE(parse_bsd_folder("/data/BSD_2ms16ms/test/024/Blur").has_value());
  EXPECT_FALSE(parse_bsd_folder("/data/BSD_2ms16ms/test/024/Blur/RAW").has_value());
  EXPECT_FALSE(parse_bsd_folder("/data/GOPRO/test/024/Blur/RGB").has_value());
}

TEST(EstimatorEval, DiscoversSynthAndBsdClips) {
  const fs::path root = fs::path(test::cache_dir()) / "eval_discovery";
  fs::remove_all(root);
  for (const char* d : {"BSD_2ms16ms/test/001/Blur/RGB", "BSD_2ms16ms/test/001/Sharp/RGB", "synth/clip_a"})
    fs::create_directories(root / d);
  std::ofstream(root / "synth/clip_a/ground_truth.json") << R"({"alpha": 0.36, "fps": 15})";
  std::ofstream(root / "synth/v.json") << R"({"alpha": 0.12, "fps": 30})";
  std::ofstream(root / "synth/v.mkv") << "x";
  std::ofstream(root / "synth/orphan.mp4") << "x";  // no truth: not a clip
  const auto clips = discover_clips(root.string());
  ASSERT_EQ(clips.size(), 4u);
  EXPECT_EQ(clips[0].name, "BSD_2ms16ms/test/001/Blur/RGB");
  EXPECT_DOUBLE_EQ(clips[0].alpha, 0.24);
  EXPECT_DOUBLE_EQ(clips[1].alpha, 0.03);
  EXPECT_EQ(clips[2].name, "synth/clip_a");
  EXPECT_DOUBLE_EQ(clips[2].alpha, 0.36);
  EXPECT_EQ(clips[3].name, "synth/v.mkv");
  EXPECT_DOUBLE_EQ(*clips[3].fps, 30.0);
  const fs::path empty = root / "nothing";
  fs::create_directories(empty);
  try {
    discover_clips(empty.string());
    FAIL() << "an empty dataset was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadInput);
  }
}

TEST(EstimatorEval, TableIsTheMaePerSubsetAndGridCell) {
  // Uniform fields: every cell sees alpha_hat = |K|/|f| exactly.
  auto fields = [](double alpha_hat, nn::Tensor* f, nn::Tensor* k) {
    *f = nn::Tensor::zeros({2, 40, 40});  // (2,40,40)
    *k = nn::Tensor::zeros({2, 40, 40});  // (2,40,40)
    for (size_t i = 0; i < f->plane(); ++i) {
      f->channel(0)[i] = 10;
      k->channel(0)[i] = float(10 * alpha_hat);
    }
  };
  const std::vector<GridCell> cells = paper_grid({10, 30}, {5});
  ASSERT_EQ(cells.size(), 2u);
  EXPECT_EQ(cells[1].label, "D=30 phi=5");
  std::vector<ClipResult> res;
  const double truth[] = {0.12, 0.12, 0.24};
  const double hat[] = {0.14, 0.11, 0.30};
  for (int c = 0; c < 3; ++c) {
    ClipAccumulator acc(cells);
    nn::Tensor f, k;  // (2,40,40) each, filled by fields()
    fields(hat[c], &f, &k);
    acc.add(f, k, cells, 0);
    acc.add(f, k, cells, 1);
    ClipSpec s;
    s.alpha = truth[c];
    s.subset = c < 2 ? "8ms" : "16ms";
    s.subset_key = truth[c];
    res.push_back(acc.finish(s));
  }
  // A clip without any estimate is counted, not averaged.
  ClipAccumulator none(cells);
  nn::Tensor f = nn::Tensor::zeros({2, 40, 40}), k = nn::Tensor::zeros({2, 40, 40});  // (2,40,40) each: static
  none.add(f, k, cells, 0);
  ClipSpec s;
  s.alpha = 0.24;
  s.subset = "16ms";
  s.subset_key = 0.24;
  res.push_back(none.finish(s));
  const Table t = make_table(cells, res);
  ASSERT_EQ(t.subsets, (std::vector<std::string>{"8ms", "16ms"}));
  for (size_t r = 0; r < 2; ++r) {
    EXPECT_NEAR(*t.mae[r][0], 0.015, 1e-6);  // (0.02 + 0.01) / 2
    EXPECT_NEAR(*t.mae[r][1], 0.06, 1e-6);
    EXPECT_NEAR(*t.mae[r][2], 0.0375, 1e-6);  // mean over subsets
    EXPECT_EQ(t.clips[r].back(), 3);
    EXPECT_EQ(t.failed[r].back(), 1);
  }
  const std::string csv = ss::report::csv_text(ss::report::mae_table(t));
  EXPECT_NE(csv.find("config,8ms,16ms,avg,clips,no_estimate"), std::string::npos) << csv;
  EXPECT_NE(csv.find("D=30 phi=5,0.015000,0.060000,0.037500,3,1"), std::string::npos) << csv;
}
