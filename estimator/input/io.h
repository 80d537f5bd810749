// File I/O shared by the commands: images in, atomic file writes out.
#pragma once
#include <functional>
#include <iosfwd>
#include <nlohmann/json_fwd.hpp>
#include <string>

#include "core/image.h"
#include "nn/tensor.h"

namespace ss::io {

// Reads an image as 8-bit RGB: the pixels cv::imread(IMREAD_COLOR) gives.
// PNG and binary PPM/PGM are decoded without OpenCV's imgcodecs
// (image_codec.h); other formats load it (media.h). Throws
// Error(InputMissing) if the file is absent, Error(BadInput) if it is not a
// decodable image.
ss::RgbImage load_rgb(const std::string& path);
// Writes an RGB image atomically, in the format of the extension (.png and
// .ppm without imgcodecs, the same bytes cv::imwrite writes).
void save_rgb(const ss::RgbImage& img, const std::string& path);
// The same, written in place (for a file inside a temporary folder).
// Returns false when the image cannot be written.
bool write_image_file(const ss::RgbImage& img, const std::string& path);

// Every command checks its outputs with these before any compute, so a bad
// path fails at once and leaves nothing behind. Error(OutputFailed) names
// the problem: a missing or read-only directory, a file path that is a
// directory, a folder path that is a file.
void check_output_file(const std::string& path);
void check_output_folder(const std::string& path);  // an existing writable folder, or one a writable parent can hold

// A path's extension with its dot, lower-cased (".png"; "" when it has
// none): what the readers and writers choose a format by.
std::string lower_extension(const std::string& path);
// Writes `path` by calling write(tmp_path) and then renaming tmp over path,
// so a failure never leaves a partial file. Throws Error(OutputFailed).
void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write);
// The temporary name write_atomically writes `path` under (a hidden file in
// the same directory, so the rename is atomic), for writers that must keep
// their file open across a computation (the audit trace). Checks the
// directory as check_output_file does.
std::string temp_path_for(const std::string& path);
// write_atomically for stream writers: body(stream) writes into the
// temporary file, which is then closed and checked before the rename, so
// a write that fails at the last flush (a disk that fills up, a file-size
// limit) is an error too, never a short file under the final name.
void write_stream_atomically(const std::string& path, const std::function<void(std::ostream&)>& body);
// A JSON document (indent 2, trailing newline) through write_atomically.
void write_json(const std::string& path, const nlohmann::json& j);

// Middlebury .flo: float32 tag 202021.25, int32 width, height, then (u,v) pairs.
void write_flo(const std::string& path, const nn::Tensor& flow /* (2,H,W) */);
nn::Tensor read_flo(const std::string& path);

}  // namespace ss::io
