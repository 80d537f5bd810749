// The generator's frames move and blur as its ground truth says.
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "estimator/synth/synth.h"
#include "tests/synth_support.h"

using namespace ss;
using namespace ss::est;

namespace {

// Sum of squared differences of a and b shifted by (dx,dy), over the interior.
double ssd_shift(const nn::Tensor& a, const nn::Tensor& b, int dx, int dy, int margin) {
  double s = 0;
  for (int c = 0; c < 3; ++c)
    for (int y = margin; y < a.h() - margin; ++y)
      for (int x = margin; x < a.w() - margin; ++x) {
        const double d = a.at(c, y, x) - b.at(c, y + dy, x + dx);
        s += d * d;
      }
  return s;
}

// Independent plain bilinear lookup (no clamping needed in the interior).
double bilerp(const nn::Tensor& img, int c, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  return (img.at(c, y0, x0) * (1 - fx) + img.at(c, y0, x0 + 1) * fx) * (1 - fy) +
         (img.at(c, y0 + 1, x0) * (1 - fx) + img.at(c, y0 + 1, x0 + 1) * fx) * fy;
}

}  // namespace

TEST(Synth, PurePanMovesByTheClaimedIntegerShift) {
  SynthSpec s = ss::test::still_spec(160, 120);
  s.pan_x = 3;
  s.pan_y = -2;
  s.alpha = 0;
  const ss::RgbImage src = procedural_texture(200, 150, 5);
  SynthRenderer r(s, src);
  const nn::Tensor f0 = r.render_exposure_linear(0);  // (3,120,160)
  const nn::Tensor f1 = r.render_exposure_linear(1);  // (3,120,160)
  int bx = 99, by = 99;
  double best = 1e300;
  for (int dy = -6; dy <= 6; ++dy)
    for (int dx = -6; dx <= 6; ++dx) {
      const double e = ssd_shift(f0, f1, dx, dy, 8);
      if (e < best) best = e, bx = dx, by = dy;
    }
  EXPECT_EQ(bx, 3);
  EXPECT_EQ(by, -2);
  EXPECT_LT(best, 1e-6);  // an exact integer shift of a bilinear image
  double px, py;
  r.background_position(50, 60, 1, &px, &py);
  EXPECT_DOUBLE_EQ(px, 53);
  EXPECT_DOUBLE_EQ(py, 58);
}

TEST(Synth, ZoomRotationPanFollowTheClaimedMapping) {
  SynthSpec s = ss::test::still_spec(160, 120);
  s.pan_x = 2.5;
  s.pan_y = 1;
  s.zoom = 0.02;
  s.rotation_deg = 1.5;
  const SynthRenderer r(s, procedural_texture(240, 180, 9));
  const nn::Tensor a = r.render_sharp(0);  // (3,120,160)
  const nn::Tensor b = r.render_sharp(2);  // (3,120,160)
  double err = 0, err_still = 0;
  int n = 0;
  for (int y = 20; y < 100; y += 3)
    for (int x = 20; x < 140; x += 3) {
      double X, Y;
      r.background_position(x, y, 2, &X, &Y);
      for (int c = 0; c < 3; ++c) {
        err += std::abs(a.at(c, y, x) - bilerp(b, c, X, Y));
        err_still += std::abs(a.at(c, y, x) - b.at(c, y, x));
      }
      ++n;
    }
  err /= 3 * n;
  err_still /= 3 * n;
  EXPECT_LT(err, 0.02);
  EXPECT_GT(err_still, 5 * err);  // the test would see a wrong mapping
}

TEST(Synth, ExposureBlurMatchesDirectIntegration) {
  SynthSpec s = ss::test::still_spec(160, 100);
  s.pan_x = 8;
  s.pan_y = 0;
  s.alpha = 0.5;
  const ss::RgbImage src = procedural_texture(200, 120, 3);
  const SynthRenderer r(s, src);
  // Sub-frames close enough that none moves 0.5 px or more.
  EXPECT_LT(s.alpha * r.max_speed() / r.subframes(), 0.5);
  const nn::Tensor got = r.render_exposure_linear(0);  // (3,100,160)
  // Direct integration of the source along the pan, 2000 samples, with the
  // inverse camera written out independently: q = c_src + (p - c_out - v t) / b.
  const nn::Tensor lin = srgb_to_linear(src);  // (3,120,200)
  const double b = std::max({1.0, 1.1 * 160 / 200.0, 1.1 * 100 / 120.0});
  auto integrate = [&](double alpha, int c, int x, int y) {
    const int N = 2000;
    double acc = 0;
    for (int k = 0; k < N; ++k) {
      const double t = alpha * (k + 0.5) / N;
      acc += bilerp(lin, c, 99.5 + (x - 79.5 - 8 * t) / b, 59.5 + (y - 49.5) / b);
    }
    return acc / N;
  };
  double err = 0, err_wrong = 0, maxerr = 0;
  int n = 0;
  for (int y = 10; y < 90; y += 2)
    for (int x = 10; x < 150; x += 2)
      for (int c = 0; c < 3; ++c) {
        const double e = std::abs(got.at(c, y, x) - integrate(0.5, c, x, y));
        err += e;
        maxerr = std::max(maxerr, e);
        err_wrong += std::abs(got.at(c, y, x) - integrate(0.35, c, x, y));
        ++n;
      }
  err /= n;
  err_wrong /= n;
  EXPECT_LT(err, 2e-3);
  EXPECT_LT(maxerr, 0.04);
  EXPECT_GT(err_wrong, 3 * err);  // a 30% shorter exposure is clearly told apart
}

TEST(Synth, NoiseAndQuantisationAreSeededAndUnbiased) {
  SynthSpec s = ss::test::still_spec(64, 48);
  s.noise = true;
  const ss::RgbImage src = procedural_texture(64, 48, 2);
  const SynthRenderer r(s, src);
  nn::Tensor flat = nn::Tensor::zeros({3, 48, 64});  // (3,48,64): mid-grey in linear light
  for (size_t i = 0; i < flat.numel(); ++i) flat.data()[i] = 0.2f;
  const ss::RgbImage a = r.finish(flat, 7), b = r.finish(flat, 7), c = r.finish(flat, 8);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_NE(a.rgb, c.rgb);
  double mean = 0, var = 0;
  for (uint8_t v : a.rgb) mean += srgb_decode(v / 255.0);
  mean /= a.rgb.size();
  for (uint8_t v : a.rgb) var += std::pow(srgb_decode(v / 255.0) - mean, 2);
  var /= a.rgb.size();
  EXPECT_NEAR(mean, 0.2, 0.003);
  // Shot noise: variance of e/full_well is 0.2/full_well (+ read noise), quantisation adds a little.
  const double expect = 0.2 / s.full_well + std::pow(s.read_noise / s.full_well, 2);
  EXPECT_GT(var, 0.7 * expect);
  EXPECT_LT(var, 1.6 * expect);
}

TEST(Synth, TamperingChangesTheClaimedAlphaAndFrames) {
  SynthSpec s = ss::test::still_spec(48, 32);
  s.pan_x = 4;
  s.frames = 6;
  s.alpha = 0.3;
  s.drop = 3;
  s.duplicate = 2;
  const SynthRenderer r(s, procedural_texture(64, 48, 4));
  nlohmann::json t;
  const auto frames = r.render_clip(&t);
  EXPECT_DOUBLE_EQ(double(t["alpha"]), 0.1);
  EXPECT_DOUBLE_EQ(double(t["fps"]), 5.0);
  ASSERT_EQ(frames.size(), 9u);  // 6 rendered + 3 duplicates
  EXPECT_EQ(frames[1].rgb, frames[2].rgb);
  EXPECT_EQ(std::string(t["frames"][2]["kind"]), "duplicate");
  EXPECT_DOUBLE_EQ(double(t["frames"][3]["t_open"]), 6.0);  // rendered frame 2 of the 3x faster clip
  EXPECT_DOUBLE_EQ(double(t["frames"][0]["center_motion_px"][0]), 12.0);
  s.drop = 1;
  s.duplicate = 0;
  s.insert_blended = 2;
  const SynthRenderer rb(s, procedural_texture(64, 48, 4));
  const auto fb = rb.render_clip(&t);
  ASSERT_EQ(fb.size(), 8u);  // blends after frames 2 and 4 (and none after the last)
  EXPECT_EQ(std::string(t["frames"][2]["kind"]), "blend");
  for (size_t i = 0; i < fb[2].rgb.size(); ++i)
    ASSERT_EQ(int(fb[2].rgb[i]), (int(fb[1].rgb[i]) + fb[3].rgb[i] + 1) / 2);
}

// Segment tampering: every kind lands where it was asked for, and the
// truth's tampered_segments name exactly those output pairs.
TEST(Synth, SegmentTamperingIsWhereTheTruthSaysIt) {
  SynthSpec s = ss::test::still_spec(48, 32);
  s.pan_x = 4;
  s.frames = 10;
  s.alpha = 0.3;
  // 3x blending of rendered frames 2..4: two frames after each of 2, 3, 4.
  s.interp_factor = 3;
  s.interp_from = 2;
  s.interp_to = 5;
  const SynthRenderer r(s, procedural_texture(64, 48, 4));
  nlohmann::json t;
  const auto f = r.render_clip(&t);
  ASSERT_EQ(f.size(), 16u);
  // Output 2 is rendered frame 2, outputs 3, 4 its blends with rendered 3 (output 5).
  EXPECT_EQ(std::string(t["frames"][3]["kind"]), "blend");
  EXPECT_EQ(std::string(t["frames"][5]["kind"]), "rendered");
  EXPECT_DOUBLE_EQ(double(t["frames"][4]["t_open"]), 2.0 + 2.0 / 3);
  for (size_t i = 0; i < f[3].rgb.size(); ++i)
    ASSERT_EQ(int(f[3].rgb[i]), int(std::lround((2.0 * f[2].rgb[i] + f[5].rgb[i]) / 3))) << i;
  ASSERT_EQ(t["tampered_segments"].size(), 1u) << t["tampered_segments"].dump();
  const auto& seg = t["tampered_segments"][0];
  EXPECT_EQ(seg["kind"], "interpolation");
  EXPECT_EQ(seg["factor"], 3);
  EXPECT_EQ(seg["method"], "blend");
  EXPECT_EQ(seg["first"], 2);
  EXPECT_EQ(seg["last"], 10);  // 3 rendered pairs x 3 = 9 output pairs: 2..10
  // Warping needs a flow model: a clear error, not a crash.
  s.interp_method = SynthSpec::Interp::Warp;
  const SynthRenderer rw(s, procedural_texture(64, 48, 4));
  EXPECT_THROW(rw.render_clip(&t), ss::Error);

  // Duplicates only inside rendered frames 4..7, deletion by 3 over outputs 1..3.
  SynthSpec d = ss::test::still_spec(48, 32);
  d.pan_x = 4;
  d.frames = 10;
  d.duplicate = 2;
  d.duplicate_from = 4;
  d.duplicate_to = 8;
  d.delete_factor = 3;
  d.delete_from = 1;
  d.delete_to = 3;
  const SynthRenderer rd(d, procedural_texture(64, 48, 4));
  const auto fd = rd.render_clip(&t);
  ASSERT_EQ(fd.size(), 12u);  // rendered 5 and 7 are repeated
  const auto& segs = t["tampered_segments"];
  ASSERT_EQ(segs.size(), 3u) << segs.dump();
  EXPECT_EQ(segs[0]["kind"], "deletion");
  EXPECT_EQ(segs[0]["factor"], 3);
  EXPECT_EQ(segs[0]["first"], 1);
  EXPECT_EQ(segs[0]["last"], 2);
  EXPECT_EQ(segs[1]["kind"], "duplicate");
  EXPECT_EQ(segs[1]["first"], 5);  // output 5 is rendered 5, output 6 its copy
  EXPECT_EQ(segs[1]["last"], 5);
  EXPECT_EQ(fd[5].rgb, fd[6].rgb);
  EXPECT_EQ(segs[2]["first"], 8);
}

// Warping interpolation with the exact flow reproduces the frame the camera
// would have taken in between: the blur moves with the pixels. A 50/50 blend
// of the same two frames (two copies of every edge) is far off.
TEST(Synth, WarpWithTheExactFlowGivesTheFrameInBetween) {
  SynthSpec s = ss::test::still_spec(120, 90);
  s.pan_x = 5.5;
  s.pan_y = -2.25;
  s.alpha = 0.3;
  s.frames = 3;
  const SynthRenderer r(s, procedural_texture(160, 120, 9));
  const ss::RgbImage a = r.finish(r.render_exposure_linear(0), 1);
  const ss::RgbImage b = r.finish(r.render_exposure_linear(1), 2);
  const ss::RgbImage mid = r.finish(r.render_exposure_linear(0.5), 3);  // the reference
  const nn::Tensor f_ab = r.true_motion(0, 1), f_ba = r.true_motion(1, -1);  // (2,90,120) each
  const ss::RgbImage w = warp_interpolate(a, b, f_ab, f_ba, 0.5);
  ss::RgbImage blend = a;
  for (size_t i = 0; i < blend.rgb.size(); ++i) blend.rgb[i] = uint8_t((a.rgb[i] + b.rgb[i] + 1) / 2);
  auto mean_abs = [&](const ss::RgbImage& img) {  // over the interior (the pan brings new content in)
    double sum = 0;
    int n = 0;
    for (int y = 10; y < 80; ++y)
      for (int x = 10; x < 110; ++x)
        for (int c = 0; c < 3; ++c, ++n) {
          const size_t i = (size_t(y) * 120 + x) * 3 + c;
          sum += std::abs(int(img.rgb[i]) - int(mid.rgb[i]));
        }
    return sum / n;
  };
  const double e_warp = mean_abs(w), e_blend = mean_abs(blend);
  std::printf("mean |difference| from the rendered middle frame: warp %.2f, blend %.2f levels\n", e_warp, e_blend);
  EXPECT_LT(e_warp, 1.0) << "warp " << e_warp << ", blend " << e_blend;
  EXPECT_GT(e_blend, 4 * e_warp) << "warp " << e_warp << ", blend " << e_blend;
  // tau 0 and 1 give the two frames back.
  EXPECT_EQ(warp_interpolate(a, b, f_ab, f_ba, 0).rgb, a.rgb);
  EXPECT_EQ(warp_interpolate(a, b, f_ab, f_ba, 1).rgb, b.rgb);
}

// --mirror-photo: beyond the photo's edge the scene is its mirror image, so a
// pan off the photo still sees texture (clamping repeats the edge pixel).
TEST(Synth, MirroredPhotoContinuesBeyondItsEdges) {
  nn::Tensor img = nn::Tensor::zeros({1, 4, 5});  // (1,4,5)
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 5; ++x) img.at(0, y, x) = float(10 * y + x);
  float v;
  sample_mirrored(img, -1, 0, &v);
  EXPECT_FLOAT_EQ(v, 1);  // x = -1 mirrors to 1
  sample_mirrored(img, 5, 2, &v);
  EXPECT_FLOAT_EQ(v, 23);  // x = 5 mirrors to 3
  sample_mirrored(img, 6.5, 0, &v);
  EXPECT_FLOAT_EQ(v, 1.5);  // 6.5 mirrors to 8 - 6.5
  sample_mirrored(img, 9.5, 0, &v);
  EXPECT_FLOAT_EQ(v, 1.5);  // the period is 2 (5 - 1) = 8
  sample_clamped(img, -1, 0, &v);
  EXPECT_FLOAT_EQ(v, 0);
}

TEST(Synth, TrueMotionMatchesTheRenderedImages) {
  SynthSpec s = ss::test::still_spec(160, 120);
  s.pan_x = 3.5;
  s.pan_y = -1.25;
  s.zoom = 0.01;
  s.rotation_deg = 0.8;
  SynthObject o;
  o.x0 = 60;
  o.y0 = 60;
  o.vx = -4;
  o.vy = 2.5;
  o.radius = 25;
  o.tex_x = 40;
  o.tex_y = 30;
  s.objects.push_back(o);
  const SynthRenderer r(s, procedural_texture(240, 180, 11));
  const nn::Tensor flow = r.true_motion(0, 1);  // (2,120,160)
  // Background pixel: the camera model; object pixel: the object's velocity.
  double X, Y;
  r.background_position(130, 20, 1, &X, &Y);
  EXPECT_NEAR(flow.at(0, 20, 130), X - 130, 1e-4);
  EXPECT_NEAR(flow.at(1, 20, 130), Y - 20, 1e-4);
  EXPECT_NEAR(flow.at(0, 60, 60), -4, 1e-5);
  EXPECT_NEAR(flow.at(1, 60, 60), 2.5, 1e-5);
  // Blur over a fraction of the interval of a constant-velocity object is that fraction of its flow.
  const nn::Tensor blur = r.true_motion(0, 0.3);  // (2,120,160)
  EXPECT_NEAR(blur.at(0, 60, 60), -1.2, 1e-5);
  // The images agree: what is at p at t = 0 is at p + flow at t = 1 (away from the object's rim).
  const nn::Tensor a = r.render_sharp(0), b = r.render_sharp(1);  // (3,120,160) each
  double err = 0, err_zero = 0;
  int n = 0;
  for (int y = 10; y < 110; y += 2)
    for (int x = 10; x < 150; x += 2) {
      const double d = std::hypot(x - 60.0, y - 60.0);
      if (std::abs(d - 25) < 3 || std::hypot(x - 56.0, y - 62.5) < 28) continue;  // rim, or uncovered at t = 1
      const double fx = x + flow.at(0, y, x), fy = y + flow.at(1, y, x);
      if (fx < 1 || fy < 1 || fx > 158 || fy > 118) continue;
      for (int c = 0; c < 3; ++c) {
        err += std::abs(a.at(c, y, x) - bilerp(b, c, fx, fy));
        err_zero += std::abs(a.at(c, y, x) - b.at(c, y, x));
      }
      ++n;
    }
  ASSERT_GT(n, 500);
  EXPECT_LT(err / (3 * n), 0.02);
  EXPECT_GT(err_zero, 5 * err);
  // Object interior alone.
  double eo = 0;
  int no = 0;
  for (int y = 50; y < 70; ++y)
    for (int x = 50; x < 70; ++x) {
      for (int c = 0; c < 3; ++c) eo += std::abs(a.at(c, y, x) - bilerp(b, c, x + flow.at(0, y, x), y + flow.at(1, y, x)));
      ++no;
    }
  EXPECT_LT(eo / (3 * no), 0.02);
}

TEST(Synth, SpecRoundTripsThroughTheGroundTruth) {
  SynthSpec s = ss::test::still_spec(48, 32);
  s.pan_x = 2;
  s.zoom = 0.01;
  s.frames = 3;
  s.alpha = 0.4;
  SynthObject o;
  o.vx = 1.5;
  s.objects.push_back(o);
  const SynthRenderer r(s, procedural_texture(64, 48, 1));
  nlohmann::json t;
  r.render_clip(&t);
  const SynthSpec back = spec_from_truth(t);
  EXPECT_EQ(back.width, 48);
  EXPECT_DOUBLE_EQ(back.alpha, 0.4);
  EXPECT_DOUBLE_EQ(back.zoom, 0.01);
  ASSERT_EQ(back.objects.size(), 1u);
  EXPECT_DOUBLE_EQ(back.objects[0].vx, 1.5);
  const SynthRenderer r2(back, procedural_texture(8, 8, 1));
  const nn::Tensor m1 = r.true_motion(1, 0.4), m2 = r2.true_motion(1, 0.4);  // (2,32,48) each
  for (size_t i = 0; i < m1.numel(); ++i) ASSERT_FLOAT_EQ(m1.data()[i], m2.data()[i]);
}

// --stabilise: every frame translated after its exposure by the camera pan at
// mid-exposure. For a pure pan all frames then show the same, blurred image
// (no motion between frames, the blur of the pan during the exposure), and
// the ground truth says so.
TEST(Synth, StabilisedPanKeepsTheBlurAndRemovesTheMotion) {
  SynthSpec s = ss::test::still_spec(160, 120);
  s.pan_x = 8;
  s.pan_y = 4;
  s.alpha = 0.5;
  s.frames = 3;
  const ss::RgbImage src = procedural_texture(200, 150, 5);
  SynthSpec plain_spec = s;
  s.stabilise = true;
  const SynthRenderer stab(s, src), plain(plain_spec, src);
  const nn::Tensor a0 = stab.render_exposure_linear(0), a2 = stab.render_exposure_linear(2);  // (3,120,160) each
  const nn::Tensor p0 = plain.render_exposure_linear(0), p2 = plain.render_exposure_linear(2);  // (3,120,160) each
  double stab_diff = 0, plain_diff = 0, blur_diff = 0;
  for (size_t i = 0; i < a0.numel(); ++i) {
    stab_diff = std::max(stab_diff, double(std::abs(a0.data()[i] - a2.data()[i])));
    plain_diff = std::max(plain_diff, double(std::abs(p0.data()[i] - p2.data()[i])));
  }
  EXPECT_LT(stab_diff, 1e-5);   // the same image in every frame
  EXPECT_GT(plain_diff, 0.05);  // while the unstabilised clip moves
  // The blur is the same as without stabilisation: frame 0 stabilised is the
  // plain frame 0 moved by the pan at mid-exposure, (8, 4) x 0.25 = (2, 1) px.
  for (int y = 10; y < 110; ++y)
    for (int x = 10; x < 150; ++x)
      for (int c = 0; c < 3; ++c)
        blur_diff = std::max(blur_diff, double(std::abs(a0.at(c, y, x) - p0.at(c, y + 1, x + 2))));
  EXPECT_LT(blur_diff, 1e-5);
  nlohmann::json t;
  stab.render_clip(&t);
  EXPECT_TRUE(t["stabilised"].get<bool>());
  EXPECT_NEAR(double(t["frames"][1]["center_motion_px"][0]), 0, 1e-9);
  EXPECT_NEAR(double(t["frames"][1]["center_motion_px"][1]), 0, 1e-9);
  EXPECT_TRUE(spec_from_truth(t).stabilise);
}
