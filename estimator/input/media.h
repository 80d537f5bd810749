// OpenCV's image codecs and video I/O, loaded the first time they are needed.
//
// Debian's libopencv_imgcodecs.so and libopencv_videoio.so pull in about 220
// shared libraries (GDAL, GDCM, OpenEXR, GStreamer, libavcodec, ...); linked
// into the executable they cost every run, `--version` included, about
// 0.3 s CPU of dynamic linking (BENCHMARKS.md, "Start-up"). So the executable
// links only opencv_core and opencv_imgproc, reads and writes PNG and binary
// PPM/PGM itself (image_codec.h), and reaches the rest of OpenCV through two
// small shared modules it dlopen()s on first use:
//   libshutterscope_imgcodecs.so  cv::imread / cv::imwrite: every other image format
//   libshutterscope_video.so      cv::VideoCapture / cv::VideoWriter: video files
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
constexpr int kModuleAbi = 2;  // 2: FrameSource gained timestamp_ms and rotation_metadata_deg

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

// The modules, loaded on the first call (thread-safe); they throw Error as
// described above.
const ImageModuleApi& image_module();
const VideoModuleApi& video_module();

// Whether this build has the module at all (not whether it loads).
bool built_with_video();
bool built_with_imgcodecs();

}  // namespace ss::media
