// libshutterscope_imgcodecs.so: cv::imread / cv::imwrite behind
// estimator/input/media.h, for the image formats estimator/input/image_codec.h
// does not handle itself (JPEG, TIFF, WebP, BMP, ASCII or 16-bit PNM, PNGs
// with an EXIF orientation). Loaded on first use, so that runs on PNG or PPM
// frames never map imgcodecs' GDAL, GDCM and OpenEXR dependencies.
#include <opencv2/imgcodecs.hpp>

#include "estimator/input/media.h"

namespace {

bool imread(const std::string& path, ss::io::BgrPixels& out) {
  cv::Mat m;
  try {
    m = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    return false;
  }
  if (m.empty() || m.type() != CV_8UC3) return false;
  if (!m.isContinuous()) m = m.clone();
  out.width = m.cols;
  out.height = m.rows;
  out.bgr.assign(m.data, m.data + size_t(m.cols) * m.rows * 3);
  return true;
}

bool imwrite(const std::string& path, const uint8_t* bgr, int width, int height) {
  try {
    return cv::imwrite(path, cv::Mat(height, width, CV_8UC3, const_cast<uint8_t*>(bgr)));
  } catch (const cv::Exception&) {
    return false;
  }
}

const ss::media::ImageModuleApi kApi{ss::media::kModuleAbi, imread, imwrite};

}  // namespace

extern "C" __attribute__((visibility("default"))) const void* ss_imgcodecs_module(int abi) {
  return abi == ss::media::kModuleAbi ? &kApi : nullptr;
}
