// Accuracy of the committed blur weights (weights/blurnet.h5) on uniform
// linear blur rendered here in C++, independently of the Python synthesis:
// crops of held-out bsds500-test photos (../shared; skipped when absent),
// blurred in linear light by averaging ceil(1.5 d) + 1 bilinear samples along
// the motion, back to 8-bit sRGB, no noise. For d in {1,2,4,8,12,16} px at
// 0/45/90/135 deg: median and mean absolute |K| error, the median signed
// |K| error (a bias and a scatter call for different fixes) and the
// direction error (modulo 180 deg), both decoders, printed as a table.
//
// Always asserted: a regression gate at the shipped net's measured figures
// plus a margin (d >= 4: median |K| error <= 3.5 px, direction <= 25 deg).
// Its accuracy target (1 px, 10 deg) is not met by the CPU-trained weights
// (docs/BLURNET_TRAINING_CARD.md); the default blur source is flow-guided.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "estimator/input/io.h"
#include "models/interfaces.h"
#include "test_env.h"

namespace {

using ss::RgbImage;

float srgb_to_lin(float c) { return c <= 0.04045f ? c / 12.92f : std::pow((c + 0.055f) / 1.055f, 2.4f); }
float lin_to_srgb(float c) {
  c = std::clamp(c, 0.f, 1.f);
  return c <= 0.0031308f ? 12.92f * c : 1.055f * std::pow(c, 1 / 2.4f) - 0.055f;
}

// Blurred crop (S x S) of `src` at (x0, y0): the exposure integral of a scene
// translating by K = d (cos a, sin a) px. The crop stays >= d px inside src.
RgbImage render(const RgbImage& src, int x0, int y0, int S, float d, float a) {
  std::vector<float> lin(src.rgb.size());
  for (std::size_t i = 0; i < lin.size(); ++i) lin[i] = srgb_to_lin(src.rgb[i] / 255.f);
  const int n = int(std::ceil(1.5f * d)) + 1;
  const float kx = d * std::cos(a), ky = d * std::sin(a);
  RgbImage out;
  out.width = out.height = S;
  out.rgb.resize(std::size_t(S) * S * 3);
  for (int y = 0; y < S; ++y)
    for (int x = 0; x < S; ++x) {
      float acc[3] = {0, 0, 0};
      for (int i = 0; i < n; ++i) {
        const float t = n > 1 ? (i + 0.5f) / n - 0.5f : 0.f;
        const float sx = x0 + x - t * kx, sy = y0 + y - t * ky;
        const int ix = int(std::floor(sx)), iy = int(std::floor(sy));
        const float fx = sx - ix, fy = sy - iy;
        for (int c = 0; c < 3; ++c) {
          auto at = [&](int yy, int xx) { return lin[(std::size_t(yy) * src.width + xx) * 3 + c]; };
          acc[c] += (1 - fy) * ((1 - fx) * at(iy, ix) + fx * at(iy, ix + 1)) +
                    fy * ((1 - fx) * at(iy + 1, ix) + fx * at(iy + 1, ix + 1));
        }
      }
      for (int c = 0; c < 3; ++c)
        out.rgb[(std::size_t(y) * S + x) * 3 + c] = uint8_t(std::lround(lin_to_srgb(acc[c] / n) * 255.f));
    }
  return out;
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s / double(v.size());
}

TEST(BlurAccuracy, RendererIsIdentityWithoutMotion) {
  RgbImage img;
  img.width = img.height = 20;
  img.rgb.resize(20 * 20 * 3);
  for (std::size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = uint8_t((i * 37) % 256);
  const RgbImage r = render(img, 2, 3, 12, 0.f, 0.f);
  for (int y = 0; y < 12; ++y)
    for (int x = 0; x < 12; ++x)
      for (int c = 0; c < 3; ++c)
        ASSERT_EQ(r.rgb[(y * 12 + x) * 3 + c], img.rgb[((y + 3) * 20 + x + 2) * 3 + c]) << x << "," << y;
  // A 2 px horizontal blur of a vertical step edge is a linear-light ramp.
  for (std::size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = (i / 3) % 20 >= 10 ? 255 : 0;
  const RgbImage e = render(img, 4, 4, 12, 2.f, 0.f);
  EXPECT_EQ(e.rgb[(5 * 12 + 2) * 3], 0);     // x = 6: 1 px left of the edge's blur
  EXPECT_EQ(e.rgb[(5 * 12 + 7) * 3], 255);   // x = 11
  // x = 5 reads source x 9 +- {0.25, 0.75}: bilinear taps 0, 0, 0.25, 0.75 of
  // white, mean 0.25 in LINEAR light (an sRGB-space average would give 64).
  EXPECT_EQ(int(e.rgb[(5 * 12 + 5) * 3]), int(std::lround(lin_to_srgb(0.25f) * 255)));
}

TEST(BlurAccuracy, UniformBlurTable) {
  const std::string shared = ss::test::shared_dir();
  const std::string weights = ss::test::source_dir() + "/weights/blurnet.h5";
  if (shared.empty()) GTEST_SKIP() << "../shared (bsds500-test photos) is absent";
  if (!ss::test::file_exists(weights)) GTEST_SKIP() << "weights/blurnet.h5 is absent";
  std::vector<std::string> paths;
  for (const auto& e : std::filesystem::directory_iterator(shared + "/data/images/bsds500-test"))
    paths.push_back(e.path().string());
  std::sort(paths.begin(), paths.end());
  if (paths.size() < 3) GTEST_SKIP() << "fewer than 3 bsds500-test photos";
  const int S = 128, margin = 16;
  std::vector<RgbImage> photos;
  for (std::size_t i = 0; i < 3; ++i) photos.push_back(ss::io::load_rgb(paths[i * paths.size() / 3]));

  std::printf("| d (px) | decoder | median abs length err (px) | mean abs length err (px) | median signed length err (px) "
              "| median dir err (deg) | mean dir err (deg) |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  for (auto mode : {ss::models::BlurDecode::Argmax, ss::models::BlurDecode::Subpixel}) {
    auto model = ss::models::load_blur_model(weights, {mode, 0});
    for (float d : {1.f, 2.f, 4.f, 8.f, 12.f, 16.f}) {
      std::vector<double> mag, signed_mag, dir;  // per scored pixel
      for (float deg : {0.f, 45.f, 90.f, 135.f}) {
        const float a = deg * float(M_PI) / 180;
        for (const RgbImage& p : photos) {
          const RgbImage img = render(p, (p.width - S) / 2, (p.height - S) / 2, S, d, a);
          const ss::models::BlurField f = model->blur(img);
          for (int y = margin; y < S - margin; ++y)
            for (int x = margin; x < S - margin; ++x) {
              const float kx = f.blur.at(0, y, x), ky = f.blur.at(1, y, x), c = f.confidence.at(0, y, x);
              ASSERT_TRUE(std::isfinite(kx) && std::isfinite(ky) && kx >= 0 && c >= 0 && c <= 1.0001f);
              signed_mag.push_back(std::hypot(kx, ky) - d);
              mag.push_back(std::fabs(signed_mag.back()));
              double e = std::fmod(std::atan2(ky, kx) - a + 4 * M_PI, M_PI);
              dir.push_back(std::min(e, M_PI - e) * 180 / M_PI);
            }
        }
      }
      const char* m = mode == ss::models::BlurDecode::Argmax ? "argmax" : "subpixel";
      std::printf("| %2.0f | %-8s | %6.2f | %6.2f | %+6.2f | %6.1f | %6.1f |\n", d, m, median(mag), mean(mag),
                  median(signed_mag), median(dir), mean(dir));
      // A regression gate on the shipped paper-mode net, not its accuracy
      // target (median length error <= 1 px, direction <= 10 deg, which the
      // CPU-trained weights miss: docs/BLURNET_TRAINING_CARD.md). Measured at
      // step 57600: length 1.6-3.0 px, direction 2.4-20.6 deg for d >= 4.
      if (d >= 4) {
        EXPECT_LE(median(mag), 3.5) << m << " d=" << d;
        EXPECT_LE(median(dir), 25.0) << m << " d=" << d;
      }
    }
  }
}

}  // namespace
