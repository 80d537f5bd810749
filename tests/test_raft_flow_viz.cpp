// The Middlebury colour wheel against values computed by hand from Baker et
// al.'s published construction (segments RY 15, YG 6, GC 4, CB 11, BM 13, MR 6).
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "estimator/viz/flow_viz.h"
#include "estimator/input/io.h"
#include "tests/test_env.h"

using namespace ss;

namespace {
std::array<int, 3> px(const ss::RgbImage& im, int x, int y) {
  const uint8_t* p = &im.rgb[(std::size_t(y) * im.width + x) * 3];
  return {p[0], p[1], p[2]};
}
}  // namespace

TEST(FlowViz, WheelHasTheMiddleburySegments) {
  const auto& w = viz::color_wheel();
  ASSERT_EQ(w.size(), 55u);
  EXPECT_EQ(w[0], (std::array<float, 3>{255, 0, 0}));      // red
  EXPECT_EQ(w[15], (std::array<float, 3>{255, 255, 0}));   // yellow
  EXPECT_EQ(w[21], (std::array<float, 3>{0, 255, 0}));     // green
  EXPECT_EQ(w[25], (std::array<float, 3>{0, 255, 255}));   // cyan
  EXPECT_EQ(w[36], (std::array<float, 3>{0, 0, 255}));     // blue
  EXPECT_EQ(w[49], (std::array<float, 3>{255, 0, 255}));   // magenta
  EXPECT_EQ(w[54], (std::array<float, 3>{255, 0, 255 - 212}));  // floor(255*5/6) = 212
}

TEST(FlowViz, DirectionsAndMagnitudesGetTheRightColours) {
  // Unit vectors sit on the wheel's rim; hand-computed from the construction:
  // right: angle -1 -> entry 0; down (+v): fk = 13.5 between (255,221,0) and
  // (255,238,0); left: fk = 27 -> (0, 255-46, 255); up: fk = 40.5 between
  // (78,0,255) and (98,0,255).
  EXPECT_EQ(viz::flow_color(1, 0), (std::array<uint8_t, 3>{255, 0, 0}));
  EXPECT_EQ(viz::flow_color(0, 1), (std::array<uint8_t, 3>{255, 229, 0}));
  EXPECT_EQ(viz::flow_color(-1, 0), (std::array<uint8_t, 3>{0, 209, 255}));
  const auto up = viz::flow_color(0, -1);  // 88 exactly in reals; float rounding may floor to 87
  EXPECT_NEAR(up[0], 88, 1);
  EXPECT_EQ(up[1], 0);
  EXPECT_EQ(up[2], 255);
  // Zero motion is white; half radius is halfway to white; outside is dimmed.
  EXPECT_EQ(viz::flow_color(0, 0), (std::array<uint8_t, 3>{255, 255, 255}));
  EXPECT_EQ(viz::flow_color(0.5f, 0), (std::array<uint8_t, 3>{255, 127, 127}));
  EXPECT_EQ(viz::flow_color(2, 0), (std::array<uint8_t, 3>{191, 0, 0}));
}

TEST(FlowViz, NormalisesByTheLargestRadiusAndBlanksUnknownFlow) {
  nn::Tensor f = nn::Tensor::zeros({2, 1, 4});  // (2, 1, 4)
  f.at(0, 0, 0) = 10;                            // the largest: full red
  f.at(0, 0, 1) = 5;                             // half: pink
  f.at(0, 0, 2) = NAN;                           // unknown: black
  f.at(1, 0, 3) = 2e9f;                          // Middlebury's "unknown" marker
  const ss::RgbImage im = viz::flow_to_rgb(f);
  EXPECT_EQ(px(im, 0, 0), (std::array<int, 3>{255, 0, 0}));
  EXPECT_EQ(px(im, 1, 0), (std::array<int, 3>{255, 127, 127}));
  EXPECT_EQ(px(im, 2, 0), (std::array<int, 3>{0, 0, 0}));
  EXPECT_EQ(px(im, 3, 0), (std::array<int, 3>{0, 0, 0}));
  const ss::RgbImage zero = viz::flow_to_rgb(nn::Tensor::zeros({2, 2, 2}));
  EXPECT_EQ(px(zero, 1, 1), (std::array<int, 3>{255, 255, 255}));
  EXPECT_THROW(viz::flow_to_rgb(nn::Tensor::zeros({3, 2, 2})), Error);
}

// Renders the FlyingChairs ground truth into the cache, for a person to compare
// with `shutterscope flow --png` on the same pair (not an assertion on looks).
TEST(FlowViz, RendersFlyingChairsGroundTruth) {
  const std::string sh = test::shared_dir();
  if (sh.empty() || !test::file_exists(sh + "/data/flyingchairs/11439_flow.flo"))
    GTEST_SKIP() << "../shared/data/flyingchairs is absent";
  const nn::Tensor gt = io::read_flo(sh + "/data/flyingchairs/11439_flow.flo");  // (2, 384, 512)
  const ss::RgbImage im = viz::flow_to_rgb(gt);
  ASSERT_EQ(im.width, 512);
  ASSERT_EQ(im.height, 384);
  io::save_rgb(im, test::cache_dir() + "/flyingchairs_11439_gt.png");
}
