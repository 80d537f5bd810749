// The camera-real synth options (shake, rolling shutter, tone curve, in-camera
// processing, H.264/H.265 CRF) against references computed here.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "estimator/synth/synth.h"
#include "tests/synth_support.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::est;
namespace fs = std::filesystem;

namespace {

// A black photo with one bright Gaussian spot (sigma 1.5 px) at its centre.
ss::RgbImage spot_photo(int W, int H) {
  ss::RgbImage img;
  img.width = W;
  img.height = H;
  img.rgb.assign(size_t(W) * H * 3, 0);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double r2 = std::pow(x - 0.5 * (W - 1), 2) + std::pow(y - 0.5 * (H - 1), 2);
      const auto v = uint8_t(std::lround(255 * std::exp(-r2 / (2 * 1.5 * 1.5))));
      for (int c = 0; c < 3; ++c) img.rgb[(size_t(y) * W + x) * 3 + c] = v;
    }
  return img;
}

// Intensity-weighted centroid and second moments (channel 0) of a (3,H,W) image.
struct Moments {
  double x = 0, y = 0, xx = 0, yy = 0;
};
Moments moments(const nn::Tensor& img) {
  Moments m;
  double w = 0;
  for (int y = 0; y < img.h(); ++y)
    for (int x = 0; x < img.w(); ++x) {
      const double v = img.at(0, y, x);
      w += v, m.x += v * x, m.y += v * y, m.xx += v * x * x, m.yy += v * y * y;
    }
  m.x /= w, m.y /= w, m.xx = m.xx / w - m.x * m.x, m.yy = m.yy / w - m.y * m.y;
  return m;
}

}  // namespace

// With shake, the spot's sharp positions over one exposure trace a curved
// path; the rendered exposure must be that path's average (centroid and
// spread), and the truth's blur_path_px its length.
TEST(SynthCamera, ShakeBlurFollowsTheCurvedPath) {
  SynthSpec s = ss::test::still_spec(160, 120);
  s.pan_x = 2;
  s.shake = 8;
  s.fps = 24;
  s.alpha = 1.0;
  s.seed = 7;
  const SynthRenderer r(s, spot_photo(160, 120));
  constexpr int kN = 200;
  double most_bent = 0, most_off_mid = 0;  // over the exposures: how far from a straight, even blur
  for (int t = 0; t < 6; ++t) {
    std::vector<Moments> path;
    for (int j = 0; j < kN; ++j) path.push_back(moments(r.render_sharp(t + s.alpha * (j + 0.5) / kN)));
    double mx = 0, my = 0, len = 0;
    for (int j = 0; j < kN; ++j) {
      mx += path[j].x / kN, my += path[j].y / kN;
      if (j) len += std::hypot(path[j].x - path[j - 1].x, path[j].y - path[j - 1].y);
    }
    double sx = 0, sy = 0;  // spread of the path plus the spot's own
    for (const auto& p : path) sx += (std::pow(p.x - mx, 2) + p.xx) / kN, sy += (std::pow(p.y - my, 2) + p.yy) / kN;
    const double chord = std::hypot(path.back().x - path.front().x, path.back().y - path.front().y);
    most_bent = std::max(most_bent, len / chord);
    most_off_mid = std::max(most_off_mid, std::hypot(mx - 0.5 * (path.front().x + path.back().x),
                                                     my - 0.5 * (path.front().y + path.back().y)));
    const Moments e = moments(r.render_exposure_linear(t));
    EXPECT_NEAR(e.x, mx, 0.1) << t;
    EXPECT_NEAR(e.y, my, 0.1) << t;
    EXPECT_NEAR(std::sqrt(e.xx), std::sqrt(sx), 0.05 * std::sqrt(sx)) << t;
    EXPECT_NEAR(std::sqrt(e.yy), std::sqrt(sy), 0.05 * std::sqrt(sy)) << t;
    // A pure translation moves every grid point alike: the truth's mean path
    // is the spot's (the sampled path misses 1/kN of the exposure).
    EXPECT_NEAR(r.mean_blur_path(t), len * kN / (kN - 1), 0.02 * len + 0.05) << t;
  }
  // The references above would not tell a straight, evenly sampled blur from
  // the curved one unless the motion bends and changes speed in an exposure.
  std::printf("shake: path / chord up to %.3f, path mean off the chord's middle by up to %.2f px\n", most_bent,
              most_off_mid);
  EXPECT_GT(most_bent, 1.05);
  EXPECT_GT(most_off_mid, 0.4);
  // The shake stays within its amplitude (per axis) around the pan.
  for (int j = 0; j < 200; ++j) {
    double dx, dy;
    r.camera_shift(0.1 * j, &dx, &dy);
    EXPECT_LE(std::abs(dx - s.pan_x * 0.1 * j), 2 * s.shake + 1e-9);
    EXPECT_LE(std::abs(dy), 2 * s.shake + 1e-9);
  }
}

// Rolling shutter under a horizontal pan: row y is seen R*y/H frames later,
// so a vertical edge leans by R*v px from the top row to the bottom one.
TEST(SynthCamera, RollingShutterShearsAVerticalEdge) {
  const int W = 200, H = 120;
  ss::RgbImage photo;
  photo.width = W;
  photo.height = H;
  photo.rgb.assign(size_t(W) * H * 3, 20);
  for (int y = 0; y < H; ++y)
    for (int x = W / 2; x < W; ++x)
      for (int c = 0; c < 3; ++c) photo.rgb[(size_t(y) * W + x) * 3 + c] = 230;
  for (double R : {0.0, 0.5, 1.0}) {
    SynthSpec s = ss::test::still_spec(W, H);
    s.pan_x = 10;
    s.rolling_shutter = R;
    s.alpha = 0;
    const SynthRenderer r(s, photo);
    const nn::Tensor img = r.render_sharp(1);
    auto edge = [&](int y) {  // sub-pixel position of the half-way crossing
      const double lo = img.at(0, y, 5), hi = img.at(0, y, W - 5), mid = 0.5 * (lo + hi);
      for (int x = 5; x + 1 < W - 5; ++x) {
        const double a = img.at(0, y, x), b = img.at(0, y, x + 1);
        if (a < mid && b >= mid) return x + (mid - a) / (b - a);
      }
      return -1.0;
    };
    const double top = edge(0), bottom = edge(H - 1);
    ASSERT_GT(top, 0);
    EXPECT_NEAR(bottom - top, R * s.pan_x * (H - 1) / H, 0.05) << "R " << R;
  }
}

TEST(SynthCamera, ToneCurvesAreMonotoneAndKeepTheEnds) {
  for (auto tone : {SynthSpec::Tone::Srgb, SynthSpec::Tone::Filmic}) {
    EXPECT_NEAR(tone_curve(0, tone), 0, 1e-12);
    EXPECT_NEAR(tone_curve(1, tone), 1, 1e-12);
    double prev = -1;
    for (int i = 0; i <= 10000; ++i) {
      const double v = tone_curve(i / 10000.0, tone);
      EXPECT_GT(v, prev) << i;
      prev = v;
    }
  }
  // Filmic is its own curve: darker shadows, brighter highlights than sRGB.
  EXPECT_LT(tone_curve(0.02, SynthSpec::Tone::Filmic), tone_curve(0.02, SynthSpec::Tone::Srgb) - 0.02);
  EXPECT_GT(tone_curve(0.5, SynthSpec::Tone::Filmic), tone_curve(0.5, SynthSpec::Tone::Srgb) + 0.02);
}

// On a flat grey photo in a dim room, denoising lowers the noise's standard
// deviation and keeps the mean; sharpening raises it.
TEST(SynthCamera, DenoiseAndSharpenChangeTheNoiseOfAFlatPatch) {
  ss::RgbImage grey;
  grey.width = 96;
  grey.height = 96;
  grey.rgb.assign(size_t(96) * 96 * 3, 110);
  auto stats = [&](double denoise, double sharpen, double* mean) {
    SynthSpec s = ss::test::still_spec(96, 96);
    s.noise = true;
    s.full_well = 300;
    s.read_noise = 6;
    s.denoise = denoise;
    s.sharpen = sharpen;
    const SynthRenderer r(s, grey);
    const ss::RgbImage f = r.finish(r.render_exposure_linear(0), 99);
    double m = 0, q = 0;
    for (uint8_t v : f.rgb) m += v, q += double(v) * v;
    m /= f.rgb.size();
    *mean = m;
    return std::sqrt(q / f.rgb.size() - m * m);
  };
  double m0, m1, m2;
  const double sd0 = stats(0, 0, &m0), sd1 = stats(1, 0, &m1), sd2 = stats(0, 1, &m2);
  ASSERT_GT(sd0, 5.0) << "the dim-room noise must be visible";
  EXPECT_LT(sd1, 0.6 * sd0);
  EXPECT_NEAR(m1, m0, 1.0);
  EXPECT_GT(sd2, 1.3 * sd0);
  EXPECT_NEAR(m2, m0, 1.0);
}

// The truth's per-frame blur and motion for a plain pan are alpha |v| and |v|
// (rolling shutter changes neither), and the new fields round-trip.
TEST(SynthCamera, TruthRecordsBlurMotionAndConditions) {
  SynthSpec s = ss::test::still_spec(64, 48);
  s.pan_x = 6;
  s.pan_y = -8;
  s.alpha = 0.5;
  s.rolling_shutter = 0.7;
  s.frames = 3;
  const SynthRenderer r(s, procedural_texture(64, 48, 3));
  nlohmann::json truth;
  r.render_clip(&truth);
  for (const auto& f : truth["frames"]) {
    EXPECT_NEAR(double(f["blur_path_px"]), 5.0, 1e-6);
    EXPECT_NEAR(double(f["motion_px"]), 10.0, 1e-6);
  }
  EXPECT_EQ(truth["rolling_shutter"], 0.7);
  EXPECT_EQ(truth["processing"]["tone"], "srgb");
  SynthSpec shaken = s;
  shaken.shake = 4;
  shaken.seed = 11;
  nlohmann::json t2;
  SynthRenderer(shaken, procedural_texture(64, 48, 3)).render_clip(&t2);
  const SynthSpec back = spec_from_truth(t2);
  EXPECT_EQ(back.shake, 4);
  EXPECT_EQ(back.seed, 11u);
  EXPECT_EQ(back.rolling_shutter, 0.7);
  // The same shake again from the truth: the same motion.
  const SynthRenderer a(shaken, procedural_texture(64, 48, 3)), b(back, procedural_texture(64, 48, 3));
  EXPECT_NEAR(a.mean_blur_path(1.3), b.mean_blur_path(1.3), 1e-9);
  EXPECT_GT(std::abs(a.mean_blur_path(1.3) - 5.0), 0.05) << "shake must change the blur";
}

TEST(SynthCamera, CrfChangesTheFileSizeMonotonically) {
  const std::string d = test::scratch_dir("synth_camera");
  for (const char* codec : {"h264", "h265"}) {
    uintmax_t prev = 0;
    for (int crf : {34, 26, 18}) {
      const std::string out = d + "/" + codec + "_" + std::to_string(crf) + ".mp4";
      const auto r = test::run_cli("synth " + out + " --width 160 --height 120 --frames 6 --seed 3 --codec " + codec +
                                       " --crf " + std::to_string(crf) + " --quiet",
                                   d);
      ASSERT_EQ(r.rc, 0) << r.err;
      const uintmax_t size = fs::file_size(out);
      EXPECT_GT(size, prev) << codec << " crf " << crf;
      prev = size;
      std::ifstream j(d + "/" + codec + "_" + std::to_string(crf) + ".json");
      const auto truth = nlohmann::json::parse(j);
      EXPECT_EQ(truth["encoding"]["codec"], codec);
      EXPECT_EQ(truth["encoding"]["crf"], crf);
    }
  }
}

TEST(SynthCamera, OutOfRangeOptionsExit2) {
  const std::string d = test::scratch_dir("synth_camera");
  for (const char* bad : {"--rolling-shutter 1.5", "--rolling-shutter -0.1", "--shake -1", "--shake nan",
                          "--denoise 2", "--sharpen -1", "--sharpen 11", "--crf 60 --codec h264",
                          "--crf 20", "--codec vp9", "--tone linear", "--fps 0"}) {
    const auto r = test::run_cli("synth " + d + "/c.mp4 --width 32 --height 32 --frames 2 " + bad, d);
    EXPECT_EQ(r.rc, 2) << bad << ": " << r.err;
    EXPECT_FALSE(fs::exists(d + "/c.mp4")) << bad;
  }
  // In range: the same command works (so the refusals above are the options').
  const auto ok = test::run_cli("synth " + d + "/c.mp4 --width 32 --height 32 --frames 2 --rolling-shutter 1 "
                                "--shake 3 --denoise 1 --sharpen 10 --tone filmic --fps 120 --alpha 1 --quiet",
                                d);
  EXPECT_EQ(ok.rc, 0) << ok.err;
}
