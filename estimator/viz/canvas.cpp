#include "estimator/viz/canvas.h"

#include <algorithm>

#include "core/error.h"
#include "estimator/input/media.h"

namespace ss::viz {

namespace {

media::Pixels pixels(const std::vector<uint8_t>& px, int w, int h) {
  // The module paints through this pointer only for the canvas it was taken from.
  return {const_cast<uint8_t*>(px.data()), w, h};
}
const media::DrawModuleApi& draw() { return media::draw_module(); }

}  // namespace

void check_drawing_available() { (void)draw(); }

Canvas::Canvas(int width, int height, Colour fill) : width_(width), height_(height) {
  if (width <= 0 || height <= 0) throw Error(ErrorKind::Internal, "a canvas needs a positive size");
  px_.resize(size_t(width) * size_t(height) * 3);
  const uint8_t c[3] = {uint8_t(fill.c0), uint8_t(fill.c1), uint8_t(fill.c2)};
  for (size_t i = 0; i < px_.size(); i += 3) px_[i] = c[0], px_[i + 1] = c[1], px_[i + 2] = c[2];
}

Canvas::Canvas(const ss::RgbImage& img) : width_(img.width), height_(img.height), px_(img.rgb) {
  if (width_ <= 0 || height_ <= 0 || px_.size() != size_t(width_) * size_t(height_) * 3)
    throw Error(ErrorKind::Internal, "a canvas from an image with no pixels");
}

void Canvas::line(Point a, Point b, Colour c, int thickness, Stroke s, int shift) {
  const double col[3] = {c.c0, c.c1, c.c2};
  draw().line(pixels(px_, width_, height_), a.x, a.y, b.x, b.y, col, thickness, int(s), shift);
}

void Canvas::rectangle(Point a, Point b, Colour c, int thickness) {
  const double col[3] = {c.c0, c.c1, c.c2};
  draw().rectangle(pixels(px_, width_, height_), a.x, a.y, b.x, b.y, col, thickness);
}

void Canvas::circle(Point centre, int radius, Colour c, int thickness, Stroke s) {
  const double col[3] = {c.c0, c.c1, c.c2};
  draw().circle(pixels(px_, width_, height_), centre.x, centre.y, radius, col, thickness, int(s));
}

void Canvas::cross(Point p, Colour c, int size, int thickness) {
  const double col[3] = {c.c0, c.c1, c.c2};
  draw().cross(pixels(px_, width_, height_), p.x, p.y, col, size, thickness);
}

void Canvas::text(const std::string& s, Point origin, double scale, Colour c) {
  const double col[3] = {c.c0, c.c1, c.c2};
  draw().text(pixels(px_, width_, height_), s.c_str(), origin.x, origin.y, scale, col);
}

TextSize Canvas::text_size(const std::string& s, double scale) {
  TextSize t;
  draw().text_size(s.c_str(), scale, &t.width, &t.height, &t.baseline);
  return t;
}

void Canvas::blend(const Canvas& over, double alpha, double beta) {
  if (over.width_ != width_ || over.height_ != height_) throw Error(ErrorKind::Internal, "blend: canvases differ in size");
  draw().blend(pixels(over.px_, width_, height_), alpha, pixels(px_, width_, height_), beta);
}

void Canvas::paste(const Canvas& src, int x, int y) {
  const int x0 = std::max(0, x), x1 = std::min(width_, x + src.width_);
  const int y0 = std::max(0, y), y1 = std::min(height_, y + src.height_);
  if (x0 >= x1) return;
  for (int yy = y0; yy < y1; ++yy)
    std::copy_n(src.px_.begin() + long((size_t(yy - y) * size_t(src.width_) + size_t(x0 - x)) * 3), size_t(x1 - x0) * 3,
                px_.begin() + long((size_t(yy) * size_t(width_) + size_t(x0)) * 3));
}

Canvas Canvas::rotated_ccw() const {
  // out(r, c) = in(c, width - 1 - r): the top row becomes the left column, read bottom-up.
  Canvas out(height_, width_, {});
  for (int r = 0; r < width_; ++r)
    for (int c = 0; c < height_; ++c)
      std::copy_n(px_.begin() + long((size_t(c) * size_t(width_) + size_t(width_ - 1 - r)) * 3), 3,
                  out.px_.begin() + long((size_t(r) * size_t(height_) + size_t(c)) * 3));
  return out;
}

Canvas Canvas::upscaled(int factor) const {
  if (factor < 1) throw Error(ErrorKind::Internal, "upscaled: factor below 1");
  Canvas out(width_ * factor, height_ * factor, {});
  draw().resize_nearest(pixels(px_, width_, height_), pixels(out.px_, out.width_, out.height_));
  return out;
}

ss::RgbImage Canvas::to_rgb() const {
  ss::RgbImage img;
  img.width = width_;
  img.height = height_;
  img.rgb = px_;
  return img;
}

}  // namespace ss::viz
