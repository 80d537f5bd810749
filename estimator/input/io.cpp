#include "estimator/input/io.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "estimator/input/image_codec.h"
#include "estimator/input/media.h"

namespace ss::io {

ss::RgbImage load_rgb(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error(ErrorKind::InputMissing, "no such file: " + path);
  if (std::filesystem::is_directory(path)) throw Error(ErrorKind::BadInput, "expected an image, got a directory: " + path);
  BgrPixels px;
  bool ok = decode_builtin(path, px) == CodecResult::Ok;
  if (!ok) ok = media::image_module().imread(path, px);  // any other format, or a variant ours leaves to OpenCV
  if (!ok) throw Error(ErrorKind::BadInput, "cannot decode image (unsupported or corrupt): " + path);
  ss::RgbImage img;
  img.width = px.width;
  img.height = px.height;
  img.rgb = std::move(px.bgr);
  for (size_t i = 0; i + 2 < img.rgb.size(); i += 3) std::swap(img.rgb[i], img.rgb[i + 2]);
  return img;
}

bool write_image_file(const ss::RgbImage& img, const std::string& path) {
  std::vector<uint8_t> bgr(img.rgb);
  for (size_t i = 0; i + 2 < bgr.size(); i += 3) std::swap(bgr[i], bgr[i + 2]);
  switch (encode_builtin(path, bgr.data(), img.width, img.height)) {
    case CodecResult::Ok:
      return true;
    case CodecResult::Corrupt:
      return false;
    case CodecResult::NotHandled:
      break;
  }
  return media::image_module().imwrite(path, bgr.data(), img.width, img.height);
}

namespace {

std::filesystem::path writable_parent(const std::filesystem::path& p) {
  namespace fs = std::filesystem;
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  if (!fs::is_directory(dir)) throw Error(ErrorKind::OutputFailed, "output directory does not exist: " + dir.string());
  if (access(dir.c_str(), W_OK) != 0) throw Error(ErrorKind::OutputFailed, "output directory is not writable: " + dir.string());
  return dir;
}

}  // namespace

void check_output_file(const std::string& path) {
  writable_parent(path);
  if (std::filesystem::is_directory(path)) throw Error(ErrorKind::OutputFailed, "output path is a directory: " + path);
}

void check_output_folder(const std::string& path) {
  namespace fs = std::filesystem;
  if (!fs::exists(path)) {
    writable_parent(path);
    return;
  }
  if (!fs::is_directory(path)) throw Error(ErrorKind::OutputFailed, "output folder path exists and is not a folder: " + path);
  if (access(path.c_str(), W_OK) != 0) throw Error(ErrorKind::OutputFailed, "output folder is not writable: " + path);
}

std::string lower_extension(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

std::string temp_path_for(const std::string& path) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  const fs::path dir = writable_parent(target);
  // Keep the extension last so format-by-extension writers (OpenCV) still work.
  return (dir / ("." + target.stem().string() + ".tmp" + std::to_string(getpid()) + target.extension().string())).string();
}

void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write) {
  const std::string tmp = temp_path_for(path);
  try {
    write(tmp);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw Error(ErrorKind::OutputFailed, "cannot write " + path + ": " + std::strerror(errno));
  }
}

void write_stream_atomically(const std::string& path, const std::function<void(std::ostream&)>& body) {
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream f(tmp, std::ios::binary);
    if (!f) throw Error(ErrorKind::OutputFailed, "cannot create " + path + ": " + std::strerror(errno));
    body(f);
    // The stream buffers: what is left is written by close(), and a full
    // disk shows there (a small JSON file is nothing but that last write).
    if (f) {
      errno = 0;
      f.close();
    }
    if (f.fail())
      throw Error(ErrorKind::OutputFailed, "cannot write " + path + ": " +
                                               (errno ? std::strerror(errno) : "write error") + " (disk full?)");
  });
}

void write_json(const std::string& path, const nlohmann::json& j) {
  write_stream_atomically(path, [&](std::ostream& f) { f << j.dump(2) << "\n"; });
}

void save_rgb(const ss::RgbImage& img, const std::string& path) {
  write_atomically(path, [&](const std::string& tmp) {
    if (!write_image_file(img, tmp)) throw Error(ErrorKind::OutputFailed, "cannot write image " + path);
  });
}

void write_flo(const std::string& path, const nn::Tensor& flow) {
  if (flow.c() != 2) throw Error(ErrorKind::Internal, "write_flo expects (2,H,W), got " + flow.shape().str());
  write_stream_atomically(path, [&](std::ostream& f) {
    const float tag = 202021.25f;
    const int32_t w = flow.w(), h = flow.h();
    f.write(reinterpret_cast<const char*>(&tag), 4);
    f.write(reinterpret_cast<const char*>(&w), 4);
    f.write(reinterpret_cast<const char*>(&h), 4);
    std::vector<float> row(size_t(w) * 2);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        row[2 * x] = flow.at(0, y, x);
        row[2 * x + 1] = flow.at(1, y, x);
      }
      f.write(reinterpret_cast<const char*>(row.data()), std::streamsize(row.size() * 4));
      if (!f) return;  // the failure is reported once the stream is closed
    }
  });
}

nn::Tensor read_flo(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(ErrorKind::InputMissing, "cannot open flow file: " + path);
  float tag = 0;
  int32_t w = 0, h = 0;
  f.read(reinterpret_cast<char*>(&tag), 4);
  f.read(reinterpret_cast<char*>(&w), 4);
  f.read(reinterpret_cast<char*>(&h), 4);
  if (!f || tag != 202021.25f || w <= 0 || h <= 0 || w > 100000 || h > 100000)
    throw Error(ErrorKind::BadInput, "not a Middlebury .flo file: " + path);
  // The header's size against the file's before anything is allocated: a
  // 12-byte file whose header says 100000 x 100000 would otherwise allocate
  // 80 GB (and fail with an internal out-of-memory error, or take the
  // machine's memory) before the first row is found missing.
  const int64_t need = int64_t(w) * int64_t(h) * 8;
  f.seekg(0, std::ios::end);
  const int64_t have = int64_t(f.tellg()) - 12;
  f.seekg(12);
  if (!f || have < need)
    throw Error(ErrorKind::BadInput, "truncated .flo file: " + path + " (its header says " + std::to_string(w) + "x" +
                                         std::to_string(h) + ", " + std::to_string(need) + " bytes of flow; it has " +
                                         std::to_string(std::max<int64_t>(have, 0)) + ")");
  nn::Tensor t = nn::Tensor::zeros({2, h, w});
  std::vector<float> row(size_t(w) * 2);
  for (int y = 0; y < h; ++y) {
    f.read(reinterpret_cast<char*>(row.data()), std::streamsize(row.size() * 4));
    if (!f) throw Error(ErrorKind::BadInput, "truncated .flo file: " + path);
    for (int x = 0; x < w; ++x) {
      t.at(0, y, x) = row[2 * x];
      t.at(1, y, x) = row[2 * x + 1];
    }
  }
  return t;
}

}  // namespace ss::io
