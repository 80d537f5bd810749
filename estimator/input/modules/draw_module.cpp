// libshutterscope_draw.so: OpenCV imgproc's lines, shapes and text behind
// estimator/input/media.h, for the pictures (estimator/viz/canvas.h). Loaded
// the first time a picture is drawn, so that a run that draws none (flow on
// images, estimate without --viz) maps no OpenCV library at all. The static
// build links this file into the executable instead.
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "estimator/input/media.h"

namespace {

using ss::media::Pixels;

// A header over the caller's pixels: OpenCV paints them in place.
cv::Mat mat(Pixels p) { return cv::Mat(p.height, p.width, CV_8UC3, p.data); }
cv::Scalar scalar(const double* c) { return cv::Scalar(c[0], c[1], c[2]); }

// OpenCV reports bad arguments by throwing cv::Exception; the executable
// knows only ss::Error.
template <class F>
void guarded(const char* what, F&& f) {
  try {
    f();
  } catch (const cv::Exception& e) {
    throw ss::Error(ss::ErrorKind::Internal, std::string("drawing (") + what + ") failed: " + e.what());
  }
}

void line(Pixels p, int x0, int y0, int x1, int y1, const double* c, int thickness, int type, int shift) {
  guarded("line", [&] {
    cv::Mat m = mat(p);
    cv::line(m, {x0, y0}, {x1, y1}, scalar(c), thickness, type, shift);
  });
}

void rectangle(Pixels p, int x0, int y0, int x1, int y1, const double* c, int thickness) {
  guarded("rectangle", [&] {
    cv::Mat m = mat(p);
    cv::rectangle(m, cv::Point(x0, y0), cv::Point(x1, y1), scalar(c), thickness);
  });
}

void circle(Pixels p, int x, int y, int r, const double* c, int thickness, int type) {
  guarded("circle", [&] {
    cv::Mat m = mat(p);
    cv::circle(m, {x, y}, r, scalar(c), thickness, type);
  });
}

void cross(Pixels p, int x, int y, const double* c, int size, int thickness) {
  guarded("marker", [&] {
    cv::Mat m = mat(p);
    cv::drawMarker(m, {x, y}, scalar(c), cv::MARKER_CROSS, size, thickness);
  });
}

void text(Pixels p, const char* s, int x, int y, double scale, const double* c) {
  guarded("text", [&] {
    cv::Mat m = mat(p);
    cv::putText(m, s, {x, y}, cv::FONT_HERSHEY_SIMPLEX, scale, scalar(c), 1, cv::LINE_AA);
  });
}

void text_size(const char* s, double scale, int* w, int* h, int* base) {
  guarded("text size", [&] {
    const cv::Size sz = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, base);
    *w = sz.width;
    *h = sz.height;
  });
}

void blend(Pixels over, double alpha, Pixels dst, double beta) {
  guarded("blend", [&] {
    cv::Mat d = mat(dst);
    cv::addWeighted(mat(over), alpha, d, beta, 0, d);
  });
}

void resize_nearest(Pixels src, Pixels dst) {
  guarded("resize", [&] {
    cv::Mat d = mat(dst);
    cv::resize(mat(src), d, d.size(), 0, 0, cv::INTER_NEAREST);
  });
}

const ss::media::DrawModuleApi kApi{ss::media::kModuleAbi, line, rectangle, circle, cross, text, text_size, blend,
                                    resize_nearest};

}  // namespace

extern "C" __attribute__((visibility("default"))) const void* ss_draw_module(int abi) {
  return abi == ss::media::kModuleAbi ? &kApi : nullptr;
}
