// The Middlebury colour wheel against values computed by hand from Baker et
// al.'s published construction (segments RY 15, YG 6, GC 4, CB 11, BM 13, MR 6).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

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

// The test's own Middlebury wheel and colour coding, written from Baker et
// al.'s construction (their computeColor / makeColorwheel), in double, not
// by calling viz::: six ramps of 15, 6, 4, 11, 13 and 6 hues, each step
// floor(255 i / n); the angle atan2(-v, -u) / pi in [-1, 1] maps linearly to
// the wheel's 55 - 1 steps, two neighbouring hues are mixed linearly, a
// vector of radius r <= 1 is mixed with white as 1 - r (1 - colour), a longer
// one is dimmed by 0.75, and each channel is floor(255 colour).
std::vector<std::array<double, 3>> reference_wheel() {
  std::vector<std::array<double, 3>> w;
  const int RY = 15, YG = 6, GC = 4, CB = 11, BM = 13, MR = 6;
  const auto step = [](int i, int n) { return std::floor(255.0 * i / n); };
  for (int i = 0; i < RY; ++i) w.push_back({255, step(i, RY), 0});
  for (int i = 0; i < YG; ++i) w.push_back({255 - step(i, YG), 255, 0});
  for (int i = 0; i < GC; ++i) w.push_back({0, 255, step(i, GC)});
  for (int i = 0; i < CB; ++i) w.push_back({0, 255 - step(i, CB), 255});
  for (int i = 0; i < BM; ++i) w.push_back({step(i, BM), 0, 255});
  for (int i = 0; i < MR; ++i) w.push_back({255, 0, 255 - step(i, MR)});
  return w;
}

std::array<int, 3> reference_color(double u, double v) {
  static const std::vector<std::array<double, 3>> wheel = reference_wheel();
  const int n = int(wheel.size());
  const double rad = std::hypot(u, v);
  const double fk = (std::atan2(-v, -u) / M_PI + 1) / 2 * (n - 1);
  const int k0 = std::min(n - 1, std::max(0, int(std::floor(fk))));
  const int k1 = (k0 + 1) % n;
  const double f = fk - k0;
  std::array<int, 3> out{};
  for (int c = 0; c < 3; ++c) {
    double col = ((1 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255;
    col = rad <= 1 ? 1 - rad * (1 - col) : col * 0.75;
    out[c] = int(std::floor(255 * col));
  }
  return out;
}

// The product computes in float and floors: where 255 colour lies within
// float rounding of an integer the floor can land one level lower or higher.
// Nothing else may differ.
constexpr int kLevelTolerance = 1;

int max_level_difference(const std::array<int, 3>& a, const std::array<int, 3>& b) {
  int d = 0;
  for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(a[c] - b[c]));
  return d;
}

// A Middlebury .flo read here byte by byte (tag 202021.25, int32 width and
// height, then u, v float32 pairs row by row), not with io::read_flo.
bool read_flo_here(const std::string& path, int* w, int* h, std::vector<float>* uv) {
  std::ifstream f(path, std::ios::binary);
  float tag = 0;
  int32_t ww = 0, hh = 0;
  f.read(reinterpret_cast<char*>(&tag), 4);
  f.read(reinterpret_cast<char*>(&ww), 4);
  f.read(reinterpret_cast<char*>(&hh), 4);
  if (!f || tag != 202021.25f || ww <= 0 || hh <= 0) return false;
  uv->resize(std::size_t(ww) * hh * 2);
  f.read(reinterpret_cast<char*>(uv->data()), std::streamsize(uv->size() * 4));
  *w = ww;
  *h = hh;
  return bool(f);
}
}  // namespace

TEST(FlowViz, WheelEqualsAnIndependentConstruction) {
  const auto& w = viz::color_wheel();
  const auto ref = reference_wheel();
  ASSERT_EQ(ref.size(), 55u);
  ASSERT_EQ(w.size(), ref.size());
  for (std::size_t i = 0; i < ref.size(); ++i)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(double(w[i][c]), ref[i][c]) << "hue " << i << " channel " << c;
}

TEST(FlowViz, SyntheticFlowsGetTheWheelsColours) {
  // One field with vectors of known direction and length; the largest has
  // length 8, so it sets the normalising radius: (8, 0) is on the rim.
  struct Case {
    const char* what;
    float u, v;
    std::array<int, 3> hand;  // worked by hand from the construction (-1: not stated); 88 is 88.0 in
                              // reals, so floor may give 87 in either program: same tolerance
  };
  const std::vector<Case> cases = {
      {"+x, rim", 8, 0, {255, 0, 0}},                 // fk 0: hue 0, red
      {"+y (down), rim", 0, 8, {255, 229, 0}},        // fk 13.5: between 221 and 238
      {"-x, rim", -8, 0, {0, 209, 255}},              // fk 27: hue 27 = 255 - floor(255 * 2 / 11)
      {"-y (up), rim", 0, -8, {88, 0, 255}},          // fk 40.5: between 78 and 98
      {"+x+y, rim", 8 / std::sqrt(2.f), 8 / std::sqrt(2.f), {-1, -1, -1}},
      {"-x-y, rim", -8 / std::sqrt(2.f), -8 / std::sqrt(2.f), {-1, -1, -1}},
      {"+x, half", 4, 0, {255, 127, 127}},            // halfway to white
      {"-x, quarter", -2, 0, {191, 243, 255}},        // 255 - 0.25 (255 - c): 191.25, 243.5, 255
      {"zero", 0, 0, {255, 255, 255}},
  };
  nn::Tensor f = nn::Tensor::zeros({2, 1, int(cases.size())});  // (2, 1, N)
  for (std::size_t i = 0; i < cases.size(); ++i) {
    f.at(0, 0, int(i)) = cases[i].u;
    f.at(1, 0, int(i)) = cases[i].v;
  }
  const ss::RgbImage im = viz::flow_to_rgb(f);
  for (std::size_t i = 0; i < cases.size(); ++i) {
    SCOPED_TRACE(cases[i].what);
    const auto got = px(im, int(i), 0);
    const auto want = reference_color(cases[i].u / 8.0, cases[i].v / 8.0);
    EXPECT_LE(max_level_difference(got, want), kLevelTolerance)
        << "got " << got[0] << "," << got[1] << "," << got[2] << " want " << want[0] << "," << want[1] << ","
        << want[2];
    if (cases[i].hand[0] >= 0) {
      EXPECT_LE(max_level_difference(want, cases[i].hand), kLevelTolerance)
          << "the test's own wheel disagrees with the hand values";
      EXPECT_LE(max_level_difference(got, cases[i].hand), kLevelTolerance);
    }
  }
  // Past the normalising radius (max_radius 4 here): dimmed by 0.75.
  const ss::RgbImage far = viz::flow_to_rgb(f, 4.f);
  EXPECT_LE(max_level_difference(px(far, 0, 0), {191, 0, 0}), kLevelTolerance);
  EXPECT_LE(max_level_difference(px(far, 2, 0), reference_color(-2, 0)), kLevelTolerance);
}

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

// The FlyingChairs ground truth (a real field: most directions, lengths from
// under 1 px to 65 px) rendered by the product, against the test's own reading of
// the .flo and its own colour coding, at every pixel: normalised by the
// largest radius, each pixel's colour is fixed by its flow's direction and
// length. The image is also written into the cache for a person
// to compare with `shutterscope flow --png` on the same pair.
TEST(FlowViz, RendersFlyingChairsGroundTruth) {
  const std::string sh = test::shared_dir();
  if (sh.empty()) GTEST_SKIP() << "../shared is absent (set SHUTTERSCOPE_SHARED): no FlyingChairs ground truth";
  const std::string flo = sh + "/data/flyingchairs/11439_flow.flo";
  if (!test::file_exists(flo)) GTEST_SKIP() << flo << " is absent";
  int W = 0, H = 0;
  std::vector<float> uv;  // (H, W, 2)
  ASSERT_TRUE(read_flo_here(flo, &W, &H, &uv)) << flo;
  ASSERT_EQ(W, 512);
  ASSERT_EQ(H, 384);
  const nn::Tensor gt = io::read_flo(flo);  // (2, 384, 512)
  const ss::RgbImage im = viz::flow_to_rgb(gt);
  ASSERT_EQ(im.width, W);
  ASSERT_EQ(im.height, H);

  double maxr = 0;
  for (std::size_t i = 0; i < uv.size(); i += 2) maxr = std::max(maxr, std::hypot(double(uv[i]), double(uv[i + 1])));
  ASSERT_GT(maxr, 1.0) << "a ground truth with motion";
  // Pixels of note: the longest vector (on the rim), the shortest (nearest
  // white) and those closest to the four axis directions.
  struct Pick {
    const char* what;
    int idx = -1;
    double score = INFINITY;
  };
  Pick longest{"longest vector"}, shortest{"shortest vector"}, right{"closest to +x"}, down{"closest to +y"},
      left{"closest to -x"}, up{"closest to -y"};
  int off = 0, worst = 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const int i = y * W + x;
      const double u = uv[2 * std::size_t(i)], v = uv[2 * std::size_t(i) + 1], r = std::hypot(u, v);
      const int d = max_level_difference(px(im, x, y), reference_color(u / maxr, v / maxr));
      worst = std::max(worst, d);
      if (d > kLevelTolerance && ++off <= 5)
        ADD_FAILURE() << "pixel (" << x << "," << y << ") flow (" << u << "," << v << ") is " << d << " levels off";
      const auto keep = [&](Pick& p, double score) {
        if (score < p.score) p.score = score, p.idx = i;
      };
      keep(longest, -r);
      keep(shortest, r);
      if (r > 2) {  // a clear direction: the angle off each axis
        keep(right, std::atan2(std::fabs(v), u));
        keep(down, std::atan2(std::fabs(u), v));
        keep(left, std::atan2(std::fabs(v), -u));
        keep(up, std::atan2(std::fabs(u), -v));
      }
    }
  EXPECT_EQ(off, 0) << off << " of " << W * H << " pixels differ from the wheel by more than " << kLevelTolerance
                    << " level";
  std::cout << "[flow viz, FlyingChairs 11439 ground truth] max radius " << maxr << " px, largest difference "
            << worst << " level(s)\n";
  for (const Pick* p : {&longest, &shortest, &right, &down, &left, &up}) {
    ASSERT_GE(p->idx, 0) << p->what;
    const int x = p->idx % W, y = p->idx / W;
    const double u = uv[2 * std::size_t(p->idx)], v = uv[2 * std::size_t(p->idx) + 1];
    const auto got = px(im, x, y), want = reference_color(u / maxr, v / maxr);
    std::cout << "  " << p->what << " (" << p->score << "): (" << x << "," << y << ") flow (" << u << "," << v << ") rgb " << got[0] << ","
              << got[1] << "," << got[2] << ", wheel " << want[0] << "," << want[1] << "," << want[2] << "\n";
    EXPECT_LE(max_level_difference(got, want), kLevelTolerance) << p->what;
  }
  io::save_rgb(im, test::cache_dir() + "/flyingchairs_11439_gt.png");
}
