// OpenCV, loaded the first time it is needed: image codecs, video I/O and
// the drawing of the pictures.
//
// Debian's libopencv_imgcodecs.so and libopencv_videoio.so pull in about 220
// shared libraries (GDAL, GDCM, OpenEXR, GStreamer, libavcodec, ...); linked
// into the executable they cost every run, `--version` included, about
// 0.3 s CPU of dynamic linking (BENCHMARKS.md, "Start-up"). Even
// opencv_core and opencv_imgproc bring 15 libraries (TBB, LAPACK, BLAS,
// gfortran, GLX, X11, ...) and about 6 ms of linking to every start. So the
// executable links no OpenCV at all: it reads and writes PNG and binary
// PPM/PGM itself (image_codec.h), and reaches OpenCV through three small
// shared modules it dlopen()s on first use:
//   libshutterscope_imgcodecs.so  cv::imread / cv::imwrite: every other image format
//   libshutterscope_video.so      cv::VideoCapture / cv::VideoWriter: video files
//   libshutterscope_draw.so       imgproc's lines, shapes and text: the pictures (estimator/viz/canvas.h)
// They are looked up in $SHUTTERSCOPE_MODULE_DIR when it is set (only there),
// else beside the executable, then in <executable>/../lib/shutterscope (the
// installed layout). A module that is absent, or whose OpenCV libraries are,
// is Error(InputMissing) (exit 3) with the loader's reason; a build without
// the module (SHUTTERSCOPE_VIDEO=OFF, SHUTTERSCOPE_STATIC=ON) says so with
// Error(Unsupported) (exit 10).
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/image.h"
#include "estimator/input/image_codec.h"

namespace ss::est {
class FrameSource;
}

namespace ss::media {

// Bumped whenever the structs below change: a module from another build is
// refused rather than called through a different layout.
constexpr int kModuleAbi = 3;  // 2: FrameSource gained timestamp_ms and rotation_metadata_deg; 3: the draw module

struct ImageModuleApi {
  int abi;
  // cv::imread(path, IMREAD_COLOR); false when OpenCV cannot decode it.
  bool (*imread)(const std::string& path, io::BgrPixels& out);
  // cv::imwrite(path, bgr) with the format from path's extension.
  bool (*imwrite)(const std::string& path, const uint8_t* bgr, int width, int height);
};

struct VideoModuleApi {
  int abi;
  // A FrameSource over a video file (estimator/input/video.h); throws Error.
  std::unique_ptr<est::FrameSource> (*open)(const std::string& path);
  // Writes frames to `tmp` as a video whose codec follows `ext` (".mp4":
  // H.264, else MPEG-4 part 2; ".avi"/".mkv": FFV1); throws
  // Error(OutputFailed) naming `out`.
  void (*write)(const std::string& tmp, const std::string& ext, const std::vector<ss::RgbImage>& frames, double fps,
                const std::string& out);
};

// An 8-bit, 3-channel, row-contiguous image the draw module paints in
// place (the channel order is the caller's: the pictures are RGB).
struct Pixels {
  uint8_t* data;
  int width, height;
};

// OpenCV's imgproc drawing, one function each, with OpenCV's own argument
// meanings: `colour` is 3 doubles (cv::Scalar's first three), `thickness` -1
// fills, `line_type` is cv::LINE_8 (8) or cv::LINE_AA (16), `shift` the
// fractional bits of the coordinates. Text is cv::FONT_HERSHEY_SIMPLEX,
// thickness 1, anti-aliased. An OpenCV exception becomes Error(Internal).
struct DrawModuleApi {
  int abi;
  void (*line)(Pixels img, int x0, int y0, int x1, int y1, const double* colour, int thickness, int line_type,
               int shift);
  void (*rectangle)(Pixels img, int x0, int y0, int x1, int y1, const double* colour, int thickness);
  void (*circle)(Pixels img, int x, int y, int radius, const double* colour, int thickness, int line_type);
  void (*cross)(Pixels img, int x, int y, const double* colour, int size, int thickness);  // cv::drawMarker, MARKER_CROSS
  void (*text)(Pixels img, const char* s, int x, int y, double scale, const double* colour);
  void (*text_size)(const char* s, double scale, int* width, int* height, int* baseline);
  // dst = cv::addWeighted(over, alpha, dst, beta, 0): same sizes.
  void (*blend)(Pixels over, double alpha, Pixels dst, double beta);
  // dst = cv::resize(src, dst's size, INTER_NEAREST).
  void (*resize_nearest)(Pixels src, Pixels dst);
};

// The modules, loaded on the first call (thread-safe); they throw Error as
// described above.
const ImageModuleApi& image_module();
const VideoModuleApi& video_module();
const DrawModuleApi& draw_module();

// Whether this build has the module at all (not whether it loads).
bool built_with_video();
bool built_with_imgcodecs();

}  // namespace ss::media
