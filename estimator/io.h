// File I/O shared by the commands: images in, atomic file writes out.
#pragma once
#include <functional>
#include <nlohmann/json_fwd.hpp>
#include <string>

#include "models/interfaces.h"

namespace cv {
class Mat;
}

namespace ss::io {

// Reads an image as 8-bit RGB. Throws Error(InputMissing) if the file is
// absent, Error(BadInput) if it is not a decodable image.
models::RgbImage load_rgb(const std::string& path);
// Writes an RGB image (PNG by extension) atomically.
void save_rgb(const models::RgbImage& img, const std::string& path);

// An RgbImage as an 8-bit 3-channel Mat (a copy) and back. Both keep the
// channels in RGB order: the drawing code works in RGB throughout.
cv::Mat mat_from_rgb(const models::RgbImage& img);
models::RgbImage rgb_from_mat(const cv::Mat& m /* CV_8UC3 */);

// Writes `path` by calling write(tmp_path) and then renaming tmp over path,
// so a failure never leaves a partial file. Throws Error(OutputFailed).
void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write);
// A JSON document (indent 2, trailing newline) through write_atomically.
void write_json(const std::string& path, const nlohmann::json& j);

// Middlebury .flo: float32 tag 202021.25, int32 width, height, then (u,v) pairs.
void write_flo(const std::string& path, const nn::Tensor& flow /* (2,H,W) */);
nn::Tensor read_flo(const std::string& path);

}  // namespace ss::io
