// Image files without OpenCV's imgcodecs: PNG through libpng and binary
// PPM/PGM (P6/P5, maxval 255) through a parser of our own.
//
// Why: Debian's libopencv_imgcodecs.so pulls GDAL, GDCM, OpenEXR, ... (139
// shared libraries, about 0.2 s of dynamic linking per process), while the
// frames shutterscope reads and the pictures it writes are PNG. These two
// formats are decoded and encoded here; every other extension (jpg, tif,
// webp, bmp, ASCII or 16-bit PNM) goes to OpenCV's imgcodecs, loaded only
// then (estimator/input/media.h). What this reader delivers is what
// cv::imread(path, IMREAD_COLOR) delivers, pixel for pixel, and the PNG
// encoder writes the bytes cv::imwrite writes with its default parameters
// (tests/test_image_codec.cpp checks both against OpenCV), so outputs and
// their pins do not depend on which path wrote them.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace ss::io {

// 8-bit, 3-channel, BGR rows (OpenCV's order), as cv::imread delivers them.
struct BgrPixels {
  int width = 0, height = 0;
  std::vector<uint8_t> bgr;
};

enum class CodecResult { Ok, NotHandled, Corrupt };

// Ok: decoded. NotHandled: not a format (or a variant) this file handles;
// the caller asks OpenCV. Corrupt: the file claims the format but is broken
// (the caller may still ask OpenCV, which will say the same).
CodecResult decode_builtin(const std::string& path, BgrPixels& out);
// Ok: written. NotHandled: the extension is not .png/.ppm/.pgm... (only
// .png and .ppm are written here). Corrupt: the write failed.
CodecResult encode_builtin(const std::string& path, const uint8_t* bgr, int width, int height);

}  // namespace ss::io
