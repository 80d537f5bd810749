// The pictures' Canvas (estimator/viz/canvas.h) against OpenCV itself: each
// drawing call through the draw module paints exactly the pixels the same
// cv:: call paints on a cv::Mat, and the moves done without OpenCV (paste,
// quarter turn) equal cv::Mat::copyTo and cv::rotate. So moving the drawing
// out of the executable changed no picture.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>

#include "estimator/viz/canvas.h"

namespace {

using ss::viz::Canvas;
using ss::viz::Colour;
using ss::viz::Stroke;

// A canvas and a Mat with the same random pixels.
struct Pair {
  Canvas canvas;
  cv::Mat mat;
};
Pair random_pair(int w, int h, unsigned seed) {
  ss::RgbImage img;
  img.width = w;
  img.height = h;
  img.rgb.resize(size_t(w) * h * 3);
  std::mt19937 rng(seed);
  for (auto& v : img.rgb) v = uint8_t(rng() & 255);
  Pair p{Canvas(img), cv::Mat(h, w, CV_8UC3)};
  std::copy(img.rgb.begin(), img.rgb.end(), p.mat.data);
  return p;
}

void expect_same(const Canvas& c, const cv::Mat& m, const char* what) {
  ASSERT_EQ(c.width(), m.cols) << what;
  ASSERT_EQ(c.height(), m.rows) << what;
  const ss::RgbImage img = c.to_rgb();
  ASSERT_TRUE(m.isContinuous());
  size_t differ = 0;
  for (size_t i = 0; i < img.rgb.size(); ++i) differ += img.rgb[i] != m.data[i];
  EXPECT_EQ(differ, 0u) << what << ": " << differ << " channel values differ from OpenCV's";
}

}  // namespace

TEST(Canvas, DrawingEqualsOpenCv) {
  Pair p = random_pair(97, 61, 1);
  const cv::Scalar s(200, 60, 40);
  const Colour c{200, 60, 40};
  // Lines: plain and smooth, thick, sub-pixel (shift 4), partly outside.
  p.canvas.line({3, 5}, {90, 50}, c, 1);
  cv::line(p.mat, {3, 5}, {90, 50}, s, 1);
  p.canvas.line({-10, 40}, {120, 2}, c, 3, Stroke::Smooth);
  cv::line(p.mat, {-10, 40}, {120, 2}, s, 3, cv::LINE_AA);
  p.canvas.line({161, 33}, {1207, 900}, {0, 0, 0}, 3, Stroke::Smooth, 4);
  cv::line(p.mat, {161, 33}, {1207, 900}, cv::Scalar(0, 0, 0), 3, cv::LINE_AA, 4);
  // Rectangles: outlined, filled, past the edge.
  p.canvas.rectangle({10, 10}, {40, 30}, {70, 130, 200}, 2);
  cv::rectangle(p.mat, cv::Point(10, 10), cv::Point(40, 30), cv::Scalar(70, 130, 200), 2);
  p.canvas.rectangle({50, 20}, {200, 26}, {0, 0, 0}, ss::viz::kFilled);
  cv::rectangle(p.mat, cv::Point(50, 20), cv::Point(200, 26), cv::Scalar(0, 0, 0), cv::FILLED);
  // Circles, a cross marker, text.
  p.canvas.circle({30, 45}, 3, c, ss::viz::kFilled, Stroke::Smooth);
  cv::circle(p.mat, {30, 45}, 3, s, cv::FILLED, cv::LINE_AA);
  p.canvas.circle({70, 40}, 9, c, 1, Stroke::Smooth);
  cv::circle(p.mat, {70, 40}, 9, s, 1, cv::LINE_AA);
  p.canvas.cross({80, 12}, {120, 120, 120}, 7, 1);
  cv::drawMarker(p.mat, {80, 12}, cv::Scalar(120, 120, 120), cv::MARKER_CROSS, 7, 1);
  p.canvas.text("alpha 0.24 (x)", {4, 58}, 0.45, {30, 30, 30});
  cv::putText(p.mat, "alpha 0.24 (x)", {4, 58}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  expect_same(p.canvas, p.mat, "shapes and text");

  int base = 0;
  const cv::Size sz = cv::getTextSize("median 0.123", cv::FONT_HERSHEY_SIMPLEX, 0.65, 1, &base);
  const ss::viz::TextSize t = Canvas::text_size("median 0.123", 0.65);
  EXPECT_EQ(t.width, sz.width);
  EXPECT_EQ(t.height, sz.height);
  EXPECT_EQ(t.baseline, base);
}

TEST(Canvas, BlendUpscaleRotateAndPasteEqualOpenCv) {
  Pair a = random_pair(33, 20, 2), over = random_pair(33, 20, 3);
  a.canvas.blend(over.canvas, 0.45, 0.55);
  cv::addWeighted(over.mat, 0.45, a.mat, 0.55, 0, a.mat);
  expect_same(a.canvas, a.mat, "blend");

  for (int f : {1, 2, 3, 5, 7}) {
    cv::Mat big;
    cv::resize(a.mat, big, {}, f, f, cv::INTER_NEAREST);
    expect_same(a.canvas.upscaled(f), big, "upscaled");
  }

  cv::Mat rot;
  cv::rotate(a.mat, rot, cv::ROTATE_90_COUNTERCLOCKWISE);
  expect_same(a.canvas.rotated_ccw(), rot, "quarter turn");

  Pair dst = random_pair(50, 40, 4);
  dst.canvas.paste(a.canvas, 9, 13);
  a.mat.copyTo(dst.mat(cv::Rect(9, 13, a.mat.cols, a.mat.rows)));
  expect_same(dst.canvas, dst.mat, "paste");
  // Clipped at the right and bottom edges: only what fits is copied.
  dst.canvas.paste(a.canvas, 40, 30);
  a.mat(cv::Rect(0, 0, 10, 10)).copyTo(dst.mat(cv::Rect(40, 30, 10, 10)));
  expect_same(dst.canvas, dst.mat, "clipped paste");
}
