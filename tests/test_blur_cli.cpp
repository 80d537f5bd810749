// `shutterscope blur`: the output file against the in-process model, the
// colour key, and each bad input giving its own exit code, one stderr line
// and no output file.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <fstream>

#include "core/error.h"
#include "estimator/viz/blur_viz.h"
#include "estimator/input/io.h"
#include "golden.h"
#include "models/interfaces.h"
#include "test_env.h"

namespace {

std::string weights() { return ss::test::fixture_dir() + "/blurnet_random_weights.h5"; }

std::string input_png() {
  // The fixture's 53x70 (w x h) test image, as a PNG the CLI can read.
  const std::string p = ss::test::cache_dir() + "/blur_cli_in.png";
  if (!ss::test::file_exists(p))
    ss::io::save_rgb(ss::test::GoldenFile::load(ss::test::fixture_dir() + "/blurnet_golden.h5").get("b.rgb").rgb(), p);
  return p;
}

int cli(const std::string& args, std::string* err = nullptr) {
  const std::string errf = ss::test::cache_dir() + "/blur_cli_err.txt";
  const int rc = ss::test::run_command(ss::test::cli_path() + " blur " + args + " > /dev/null 2> " + errf);
  if (err) {
    std::ifstream f(errf);
    *err = std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  }
  return rc;
}

TEST(BlurCli, WritesTheModelsFieldAndAttributes) {
  const std::string out = ss::test::cache_dir() + "/blur_cli_out.h5", png = ss::test::cache_dir() + "/blur_cli.png";
  std::remove(out.c_str());
  std::remove(png.c_str());
  ASSERT_EQ(cli(input_png() + " -o " + out + " --png " + png + " --arrows --decode argmax --weights " + weights()), 0);
  const ss::test::GoldenFile g = ss::test::GoldenFile::load(out);
  const auto& b = g.get("blur");
  ASSERT_EQ(b.shape, (std::vector<int64_t>{70, 53, 2}));
  ASSERT_EQ(g.get("confidence").shape, (std::vector<int64_t>{70, 53}));
  EXPECT_EQ(g.attr("decoder"), "argmax");
  EXPECT_EQ(g.attr("weights_variant"), "fixture-random");
  // Same numbers as the torch-checked decoder (fixture b.blur_argmax is (2,H,W)).
  const ss::nn::Tensor ref = ss::test::GoldenFile::load(ss::test::fixture_dir() + "/blurnet_golden.h5")
                                 .get("b.blur_argmax")
                                 .tensor();  // (2, 70, 53)
  double worst = 0;
  for (int y = 0; y < 70; ++y)
    for (int x = 0; x < 53; ++x)
      for (int c = 0; c < 2; ++c)
        worst = std::max(worst, std::fabs(double(b.f32[(std::size_t(y) * 53 + x) * 2 + c]) - ref.at(c, y, x)));
  EXPECT_LT(worst, 1e-3);
  const ss::RgbImage vis = ss::io::load_rgb(png);
  EXPECT_EQ(vis.height, 150);  // at least the key's height
  EXPECT_EQ(vis.width, 53 + 120);
}

TEST(BlurCli, FindsTheCommittedWeightsByDefault) {
  if (!ss::test::file_exists(ss::test::source_dir() + "/weights/blurnet.h5")) GTEST_SKIP() << "weights/blurnet.h5 absent";
  const std::string out = ss::test::cache_dir() + "/blur_cli_default.h5";
  std::remove(out.c_str());
  // An empty search path except the source tree's weights/ (step 4 of the order).
  const std::string env = "SHUTTERSCOPE_WEIGHTS_DIR=/nonexistent XDG_CACHE_HOME=/nonexistent ";
  ASSERT_EQ(ss::test::run_command(env + ss::test::cli_path() + " blur " + input_png() + " -o " + out + " --tile 144 > /dev/null"), 0);
  const ss::test::GoldenFile g = ss::test::GoldenFile::load(out);
  EXPECT_EQ(g.attr("weights_variant"), "project-slim");
  EXPECT_EQ(g.attr("tile"), "144");
}

TEST(BlurCli, ColourKeyIsModuloPi) {
  const float L = 10;
  for (float deg = 0; deg < 360; deg += 7.5f) {
    const float a = deg * float(M_PI) / 180;
    const auto c1 = ss::viz::blur_color(5 * std::cos(a), 5 * std::sin(a), L);
    const auto c2 = ss::viz::blur_color(-5 * std::cos(a), -5 * std::sin(a), L);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(int(c1[k]), int(c2[k]), 1) << deg;
  }
  // Hue: horizontal red, vertical (90 deg) cyan; length: black when sharp, full at L.
  EXPECT_EQ(ss::viz::blur_color(10, 0, L), (std::array<uint8_t, 3>{255, 0, 0}));
  EXPECT_EQ(ss::viz::blur_color(0, 10, L), (std::array<uint8_t, 3>{0, 255, 255}));
  EXPECT_EQ(ss::viz::blur_color(0, 0, L), (std::array<uint8_t, 3>{0, 0, 0}));
  EXPECT_EQ(ss::viz::blur_color(2.5f, 0, L), (std::array<uint8_t, 3>{64, 0, 0}));
}

TEST(BlurCli, BadInputsFailCleanly) {
  const std::string out = ss::test::cache_dir() + "/blur_cli_bad.h5";
  struct Case {
    std::string args;
    int code;
  };
  const std::string tiny = ss::test::cache_dir() + "/blur_cli_tiny.png";
  {
    ss::RgbImage t;
    t.width = 9;
    t.height = 30;
    t.rgb.assign(9 * 30 * 3, 100);
    ss::io::save_rgb(t, tiny);
  }
  const std::string notimg = ss::test::cache_dir() + "/blur_cli_notimg.png";
  std::ofstream(notimg) << "not an image";
  const std::string trunc = ss::test::cache_dir() + "/blur_cli_trunc.h5";
  {
    std::ifstream src(weights(), std::ios::binary);
    std::string all((std::istreambuf_iterator<char>(src)), std::istreambuf_iterator<char>());
    std::ofstream(trunc, std::ios::binary) << all.substr(0, all.size() / 3);
  }
  const std::string w = " --weights " + weights();
  for (const Case& c : {Case{ss::test::cache_dir() + "/missing.png -o " + out + w, 3}, Case{notimg + " -o " + out + w, 5},
                        Case{tiny + " -o " + out + w, 5}, Case{input_png() + " -o " + out + " --weights " + trunc, 4},
                        Case{input_png() + " -o " + out + " --weights " + ss::test::source_dir() + "/CMakeLists.txt", 4},
                        Case{input_png() + " -o " + out + w + " --tile 50", 2},
                        Case{input_png() + " -o /nonexistent_dir/x.h5" + w, 7},
                        Case{input_png() + " -o " + out + w + " --decode nearest", 2}}) {
    std::remove(out.c_str());
    std::string err;
    EXPECT_EQ(cli(c.args, &err), c.code) << c.args << "\n" << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << c.args << ": " << err;
    EXPECT_FALSE(ss::test::file_exists(out)) << c.args;
  }
}

}  // namespace
