#include "estimator/input/video.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "core/error.h"
#include "estimator/input/io.h"
#include "estimator/input/media.h"

namespace ss::est {

namespace fs = std::filesystem;

namespace {

bool is_image_file(const std::string& path) {
  const std::string e = io::lower_extension(path);
  static const char* exts[] = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp"};
  for (const char* x : exts)
    if (e == x) return true;
  return false;
}

class FolderSource : public FrameSource {
 public:
  explicit FolderSource(const std::string& dir) : dir_(dir), files_(list_image_files(dir)) {
    if (files_.empty()) throw Error(ErrorKind::BadInput, "no image files in folder: " + dir);
    const ss::RgbImage first = io::load_rgb(files_[0]);
    w_ = first.width;
    h_ = first.height;
  }
  bool read(ss::RgbImage& out) override {
    if (pos_ >= int64_t(files_.size())) return false;
    const std::string& f = files_[size_t(pos_)];
    out = io::load_rgb(f);
    if (out.width != w_ || out.height != h_)
      throw Error(ErrorKind::BadInput, "frame size differs: " + f + " is " + std::to_string(out.width) + "x" +
                                           std::to_string(out.height) + ", " + files_[0] + " is " + std::to_string(w_) +
                                           "x" + std::to_string(h_));
    ++pos_;
    return true;
  }
  bool skip() override {
    if (pos_ >= int64_t(files_.size())) return false;
    ++pos_;
    return true;
  }
  std::optional<double> fps() const override { return std::nullopt; }
  int64_t announced_frames() const override { return int64_t(files_.size()); }
  int width() const override { return w_; }
  int height() const override { return h_; }
  std::string description() const override { return "image folder (" + std::to_string(files_.size()) + " images)"; }

 private:
  std::string dir_;
  std::vector<std::string> files_;
  int w_ = 0, h_ = 0;
};

}  // namespace

std::vector<std::string> list_image_files(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file(ec)) continue;
    if (is_image_file(e.path().string())) files.push_back(e.path().string());
  }
  if (ec) throw Error(ErrorKind::InputMissing, "cannot list folder " + dir + ": " + ec.message());
  std::sort(files.begin(), files.end());
  return files;
}

std::unique_ptr<FrameSource> FrameSource::open(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(ErrorKind::InputMissing, "no such file or folder: " + path);
  if (fs::is_directory(path, ec)) return std::make_unique<FolderSource>(path);
  if (!fs::is_regular_file(path, ec)) throw Error(ErrorKind::BadInput, "not a regular file: " + path);
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw Error(ErrorKind::InputMissing, "cannot open " + path);
  std::fclose(f);
  return media::video_module().open(path);  // OpenCV's videoio, loaded now (media.h)
}

void FrameTimer::add(int64_t j, std::optional<double> interval_ms) {
  if (!interval_ms) return;
  const double dt = *interval_ms;
  dt_.push_back(dt);
  if (t_.pairs_timed == 0 || dt < t_.min_ms) t_.min_ms = dt, min_j_ = j;
  if (t_.pairs_timed == 0 || dt > t_.max_ms) t_.max_ms = dt, max_j_ = j;
  ++t_.pairs_timed;
  if (!t_.variable && t_.max_ms > t_.min_ms * (1 + kIntervalTolerance)) {
    t_.variable = true;
    t_.first_off_frame = j;
    t_.first_off_ref = j == min_j_ ? max_j_ : min_j_;
  }
}

FrameTiming FrameTimer::summary() const {
  FrameTiming t = t_;
  if (!dt_.empty()) {
    std::vector<double> s = dt_;
    std::sort(s.begin(), s.end());
    const size_t n = s.size();
    t.median_ms = n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
  }
  return t;
}

std::optional<double> pair_interval_ms(const FrameSource& src, int64_t j) {
  const auto a = src.timestamp_ms(j), b = src.timestamp_ms(j + 1);
  if (!a || !b) return std::nullopt;
  return *b - *a;
}

PairReader::PairReader(FrameSource& src, PairSelection sel) : src_(src), sel_(sel) {
  if (sel_.start < 0 || sel_.stride < 1 || sel_.max_pairs < 0)
    throw Error(ErrorKind::Usage, "need start >= 0, stride >= 1, max-frames >= 0");
}

bool PairReader::next(int64_t& index, ss::RgbImage& a, ss::RgbImage& b) {
  if (sel_.max_pairs > 0 && pairs_ >= sel_.max_pairs) return false;
  const int64_t j = sel_.start + pairs_ * sel_.stride;
  auto fail_if_first = [&](bool got) {
    if (!got && pairs_ == 0) {
      const int64_t n = src_.position();
      throw Error(ErrorKind::BadInput, "need at least 2 frames from frame " + std::to_string(sel_.start) +
                                           ", the input has " + std::to_string(n));
    }
    return got;
  };
  if (have_prev_ && src_.position() == j + 1) {
    a = std::move(prev_);
  } else {
    while (src_.position() < j)
      if (!fail_if_first(src_.skip())) return false;
    if (!fail_if_first(src_.read(a))) return false;
  }
  if (!fail_if_first(src_.read(b))) return false;
  prev_ = b;
  have_prev_ = true;
  index = j;
  ++pairs_;
  return true;
}

}  // namespace ss::est
