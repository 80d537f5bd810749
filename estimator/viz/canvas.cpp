#include "estimator/viz/canvas.h"

#include <algorithm>

#include "core/error.h"
#include "estimator/input/media.h"

namespace ss::viz {

namespace {

// The draw module paints through the pointer only for the canvas whose
// non-const method took the view (blend's `over` is read only).
media::Pixels view(const ss::RgbImage& img) { return {const_cast<uint8_t*>(img.rgb.data()), img.width, img.height}; }
const media::DrawModuleApi& draw() { return media::draw_module(); }

}  // namespace

void check_drawing_available() { (void)draw(); }

Canvas::Canvas(int width, int height, Colour fill) {
  if (width <= 0 || height <= 0) throw Error(ErrorKind::Internal, "a canvas needs a positive size");
  img_.width = width;
  img_.height = height;
  img_.rgb.resize(size_t(width) * size_t(height) * 3);
  const uint8_t c[3] = {uint8_t(fill.c[0]), uint8_t(fill.c[1]), uint8_t(fill.c[2])};
  for (size_t i = 0; i < img_.rgb.size(); i += 3) std::copy_n(c, 3, img_.rgb.begin() + long(i));
}

Canvas::Canvas(const ss::RgbImage& img) : img_(img) {
  if (img.width <= 0 || img.height <= 0 || img.rgb.size() != size_t(img.width) * size_t(img.height) * 3)
    throw Error(ErrorKind::Internal, "a canvas from an image with no pixels");
}

void Canvas::line(Point a, Point b, Colour c, int thickness, Stroke s, int shift) {
  draw().line(view(img_), a.x, a.y, b.x, b.y, c.c, thickness, int(s), shift);
}

void Canvas::rectangle(Point a, Point b, Colour c, int thickness) {
  draw().rectangle(view(img_), a.x, a.y, b.x, b.y, c.c, thickness);
}

void Canvas::circle(Point centre, int radius, Colour c, int thickness, Stroke s) {
  draw().circle(view(img_), centre.x, centre.y, radius, c.c, thickness, int(s));
}

void Canvas::cross(Point p, Colour c, int size, int thickness) { draw().cross(view(img_), p.x, p.y, c.c, size, thickness); }

void Canvas::text(const std::string& s, Point origin, double scale, Colour c) {
  draw().text(view(img_), s.c_str(), origin.x, origin.y, scale, c.c);
}

TextSize Canvas::text_size(const std::string& s, double scale) {
  TextSize t;
  draw().text_size(s.c_str(), scale, &t.width, &t.height, &t.baseline);
  return t;
}

void Canvas::blend(const Canvas& over, double alpha, double beta) {
  if (over.width() != width() || over.height() != height())
    throw Error(ErrorKind::Internal, "blend: canvases differ in size");
  draw().blend(view(over.img_), alpha, view(img_), beta);
}

void Canvas::paste(const Canvas& src, int x, int y) {
  const int x0 = std::max(0, x), x1 = std::min(width(), x + src.width());
  const int y0 = std::max(0, y), y1 = std::min(height(), y + src.height());
  if (x0 >= x1) return;
  for (int yy = y0; yy < y1; ++yy)
    std::copy_n(src.img_.rgb.begin() + long((size_t(yy - y) * size_t(src.width()) + size_t(x0 - x)) * 3),
                size_t(x1 - x0) * 3, img_.rgb.begin() + long((size_t(yy) * size_t(width()) + size_t(x0)) * 3));
}

Canvas Canvas::rotated_ccw() const {
  // out(r, c) = in(c, width - 1 - r): the top row becomes the left column, read bottom-up.
  const int W = width(), H = height();
  Canvas out(H, W, {});
  for (int r = 0; r < W; ++r)
    for (int c = 0; c < H; ++c)
      std::copy_n(img_.rgb.begin() + long((size_t(c) * size_t(W) + size_t(W - 1 - r)) * 3), 3,
                  out.img_.rgb.begin() + long((size_t(r) * size_t(H) + size_t(c)) * 3));
  return out;
}

Canvas Canvas::upscaled(int factor) const {
  if (factor < 1) throw Error(ErrorKind::Internal, "upscaled: factor below 1");
  Canvas out(width() * factor, height() * factor, {});
  draw().resize_nearest(view(img_), view(out.img_));
  return out;
}

}  // namespace ss::viz
