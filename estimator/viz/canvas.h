// The pictures' drawing surface: an 8-bit, 3-channel image with OpenCV
// imgproc's lines, shapes and text (through the draw module that
// estimator/input/media.h loads on first use, so that a run drawing nothing
// links no OpenCV), and the plain pixel moves (paste, rotate) done here.
// Channels are in the order the caller fills them: every picture is RGB.
#pragma once
#include <cstdint>
#include <string>

#include "core/image.h"

namespace ss::viz {

struct Point {
  int x = 0, y = 0;
};

// Three channel values, 0-255, in the canvas's channel order (the draw
// module's `colour` argument as it is).
struct Colour {
  double c[3] = {0, 0, 0};
};

// How a line or circle edge is drawn (OpenCV's LINE_8 and LINE_AA).
enum class Stroke { Plain = 8, Smooth = 16 };
// A thickness that fills the shape.
constexpr int kFilled = -1;

struct TextSize {
  int width = 0, height = 0, baseline = 0;
};

// Loads the draw module now, so that a command asked for pictures fails
// before its work, not after it (Error(InputMissing) when it is absent).
void check_drawing_available();

class Canvas {
 public:
  Canvas(int width, int height, Colour fill);  // (height, width, 3)
  explicit Canvas(const ss::RgbImage& img);    // a copy of img's pixels
  int width() const { return img_.width; }
  int height() const { return img_.height; }
  uint8_t* pixel(int x, int y) { return img_.rgb.data() + (size_t(y) * size_t(img_.width) + size_t(x)) * 3; }
  void set(int x, int y, uint8_t c0, uint8_t c1, uint8_t c2) {
    uint8_t* p = pixel(x, y);
    p[0] = c0, p[1] = c1, p[2] = c2;
  }

  // `shift`: a and b carry that many fractional bits (sub-pixel end points).
  void line(Point a, Point b, Colour c, int thickness = 1, Stroke s = Stroke::Plain, int shift = 0);
  // Corners a and b inclusive; kFilled fills.
  void rectangle(Point a, Point b, Colour c, int thickness = 1);
  void circle(Point centre, int radius, Colour c, int thickness = 1, Stroke s = Stroke::Plain);
  void cross(Point p, Colour c, int size, int thickness = 1);
  // Hershey simplex, thickness 1, anti-aliased; `origin` is the baseline's left end.
  void text(const std::string& s, Point origin, double scale, Colour c);
  static TextSize text_size(const std::string& s, double scale);
  // this = over * alpha + this * beta, per channel, rounded and saturated.
  void blend(const Canvas& over, double alpha, double beta);
  // src's pixels with their top-left corner at (x, y), clipped to this canvas.
  void paste(const Canvas& src, int x, int y);
  Canvas rotated_ccw() const;           // a quarter turn anticlockwise
  Canvas upscaled(int factor) const;    // nearest neighbour, factor x factor pixels each
  const ss::RgbImage& to_rgb() const { return img_; }

 private:
  ss::RgbImage img_;  // (height, width, 3)
};

}  // namespace ss::viz
