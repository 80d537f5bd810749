#include "estimator/input/video.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <opencv2/videoio/registry.hpp>

#include "core/error.h"

namespace ss::est {

namespace fs = std::filesystem;

namespace {

void bgr_to_rgb(const cv::Mat& bgr, ss::RgbImage& out) {
  out.width = bgr.cols;
  out.height = bgr.rows;
  out.rgb.resize(size_t(out.width) * out.height * 3);
  cv::Mat rgb(out.height, out.width, CV_8UC3, out.rgb.data());
  if (bgr.type() == CV_8UC3) {
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  } else if (bgr.type() == CV_8UC1) {
    cv::cvtColor(bgr, rgb, cv::COLOR_GRAY2RGB);
  } else if (bgr.type() == CV_8UC4) {
    cv::cvtColor(bgr, rgb, cv::COLOR_BGRA2RGB);
  } else {
    throw Error(ErrorKind::BadInput, "unsupported frame pixel format (OpenCV type " + std::to_string(bgr.type()) + ")");
  }
}

bool is_image_ext(std::string e) {
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  static const char* exts[] = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp"};
  for (const char* x : exts)
    if (e == x) return true;
  return false;
}

class FolderSource : public FrameSource {
 public:
  explicit FolderSource(const std::string& dir) : dir_(dir), files_(list_image_files(dir)) {
    if (files_.empty()) throw Error(ErrorKind::BadInput, "no image files in folder: " + dir);
    cv::Mat first = decode(files_[0]);
    w_ = first.cols;
    h_ = first.rows;
  }
  bool read(ss::RgbImage& out) override {
    if (pos_ >= int64_t(files_.size())) return false;
    const std::string& f = files_[size_t(pos_)];
    cv::Mat m = decode(f);
    if (m.cols != w_ || m.rows != h_)
      throw Error(ErrorKind::BadInput, "frame size differs: " + f + " is " + std::to_string(m.cols) + "x" +
                                           std::to_string(m.rows) + ", " + files_[0] + " is " + std::to_string(w_) +
                                           "x" + std::to_string(h_));
    bgr_to_rgb(m, out);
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
  static cv::Mat decode(const std::string& f) {
    cv::Mat m;
    try {
      m = cv::imread(f, cv::IMREAD_COLOR);
    } catch (const cv::Exception&) {
    }
    if (m.empty()) throw Error(ErrorKind::BadInput, "cannot decode image: " + f);
    return m;
  }
  std::string dir_;
  std::vector<std::string> files_;
  int w_ = 0, h_ = 0;
};

class VideoSource : public FrameSource {
 public:
  explicit VideoSource(const std::string& path) : path_(path) {
    // OpenCV's default choice first (what a user's other tools see), then every
    // stream backend by name as fallbacks for files that stop early.
    backends_.push_back(cv::CAP_ANY);
    for (int b : {int(cv::CAP_FFMPEG), int(cv::CAP_GSTREAMER)})
      if (cv::videoio_registry::hasBackend(cv::VideoCaptureAPIs(b))) backends_.push_back(b);
    if (!open_backend(0))
      throw Error(ErrorKind::BadInput, "not a readable video or image folder: " + path);
    cv::Mat probe;
    if (!cap_.read(probe) || probe.empty())
      throw Error(ErrorKind::BadInput, "no decodable frame in video: " + path);
    w_ = probe.cols;
    h_ = probe.rows;
    pending_ = probe;
    const double rot = cap_.get(cv::CAP_PROP_ORIENTATION_META);
    if (std::isfinite(rot)) rotation_ = int(std::lround(rot)) % 360;
    record_timestamp(0);
    const double n = cap_.get(cv::CAP_PROP_FRAME_COUNT);
    announced_ = (std::isfinite(n) && n > 0 && n < 1e9) ? int64_t(std::llround(n)) : -1;
    const double f = cap_.get(cv::CAP_PROP_FPS);
    if (std::isfinite(f) && f > 0.5 && f < 10000) fps_ = f;
  }

  bool read(ss::RgbImage& out) override {
    cv::Mat m;
    if (!next_mat(m, true)) return false;
    bgr_to_rgb(m, out);
    return true;
  }
  bool skip() override {
    cv::Mat m;
    return next_mat(m, false);
  }
  std::optional<double> fps() const override { return fps_; }
  int64_t announced_frames() const override { return announced_; }
  int width() const override { return w_; }
  int height() const override { return h_; }
  std::string description() const override { return "video (" + backend_name_ + ")"; }
  std::optional<double> timestamp_ms(int64_t frame) const override {
    if (frame < 0 || frame >= int64_t(ts_.size()) || !std::isfinite(ts_[size_t(frame)])) return std::nullopt;
    return ts_[size_t(frame)];
  }
  int rotation_metadata_deg() const override { return rotation_; }

 private:
  // The presentation time of the frame just read or grabbed, as frame k's.
  void record_timestamp(int64_t k) {
    if (int64_t(ts_.size()) <= k) ts_.resize(size_t(k) + 1, NAN);
    double t = NAN;
    try {
      t = cap_.get(cv::CAP_PROP_POS_MSEC);
    } catch (const cv::Exception&) {
    }
    const bool after_last = !std::isfinite(last_ts_) || t > last_ts_;
    if (std::isfinite(t) && t >= 0 && after_last) {
      ts_[size_t(k)] = t;
      last_ts_ = t;
    }
  }
  bool open_backend(size_t i) {
    // A backend that cannot handle the file logs its own failure on stderr;
    // ours is the one message the user should see.
    const auto level = cv::utils::logging::getLogLevel();
    cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
    bool ok = false;
    try {
      cap_.release();
      ok = cap_.open(path_, backends_[i]) && cap_.isOpened();
      // Frames as stored (see video.h); a backend without the property ignores it.
      if (ok) cap_.set(cv::CAP_PROP_ORIENTATION_AUTO, 0);
    } catch (const cv::Exception&) {
      ok = false;
    }
    cv::utils::logging::setLogLevel(level);
    if (!ok) return false;
    backend_index_ = i;
    backend_name_ = cap_.getBackendName();
    return true;
  }

  // Container frame counts are estimates (duration x fps); a shortfall of a
  // couple of frames at the end is normal and not worth a retry.
  bool ended_early() const {
    if (announced_ <= 0) return false;
    const int64_t slack = std::max<int64_t>(2, announced_ / 100);
    return pos_ + slack < announced_;
  }

  bool next_mat(cv::Mat& m, bool decode) {
    if (!pending_.empty()) {
      m = pending_;
      pending_.release();
      ++pos_;
      return true;
    }
    for (;;) {
      bool ok = false;
      try {
        ok = decode ? (cap_.read(m) && !m.empty()) : cap_.grab();
      } catch (const cv::Exception&) {
        ok = false;
      }
      if (ok) {
        if (decode && (m.cols != w_ || m.rows != h_))
          throw Error(ErrorKind::BadInput, "video frame " + std::to_string(pos_) + " changes size: " + path_);
        record_timestamp(pos_);
        ++pos_;
        failed_reads_ = 0;
        return true;
      }
      if (!ended_early()) return false;
      // OpenCV's FFmpeg reader gives up on a frame after a fixed number of
      // packets of other streams: camera files (GoPro: audio, timecode, GPMF
      // telemetry, fdsc; measured on the HERO5 Karma and MAX samples) fail
      // one read at frame 28-29 and then decode every remaining frame. So
      // the same reader is asked again before it is declared stopped.
      if (++failed_reads_ <= kReadRetries) continue;
      failed_reads_ = 0;
      if (!reopen_further()) {
        std::string tried;
        for (const auto& n : tried_) tried += (tried.empty() ? "" : ", ") + n;
        throw Error(ErrorKind::BadInput, "decoding stopped early: " + std::to_string(pos_) + " of " +
                                             std::to_string(announced_) + " announced frames decoded from " + path_ +
                                             " (backends tried: " + tried + ")");
      }
    }
  }

  // Tries the remaining backends; a backend qualifies when it can skip the
  // frames already delivered and has at least one more.
  bool reopen_further() {
    if (tried_.empty()) tried_.push_back(backend_name_);
    for (size_t next = backend_index_ + 1; next < backends_.size(); ++next) {
      if (!open_backend(next)) continue;
      // CAP_ANY usually resolves to FFMPEG: the same backend again cannot help.
      if (std::find(tried_.begin(), tried_.end(), backend_name_) != tried_.end()) continue;
      tried_.push_back(backend_name_);
      int64_t k = 0;
      try {
        while (k < pos_ && cap_.grab()) ++k;
      } catch (const cv::Exception&) {
      }
      if (k == pos_) return true;
    }
    return false;
  }

  std::string path_;
  cv::VideoCapture cap_;
  std::vector<int> backends_;
  size_t backend_index_ = 0;
  std::string backend_name_;
  std::vector<std::string> tried_;
  static constexpr int kReadRetries = 8;  // consecutive failed reads before the reader counts as stopped
  int failed_reads_ = 0;
  cv::Mat pending_;  // the probe frame, delivered first
  int w_ = 0, h_ = 0;
  int64_t announced_ = -1;
  std::optional<double> fps_;
  int rotation_ = 0;
  std::vector<double> ts_;  // per delivered frame, ms; NaN: none
  double last_ts_ = NAN;
};

}  // namespace

std::vector<std::string> list_image_files(const std::string& dir) {
  std::vector<std::string> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file(ec)) continue;
    if (is_image_ext(e.path().extension().string())) files.push_back(e.path().string());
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
  // FFmpeg's own log lines ("moov atom not found") would precede our one-line
  // error; a user who wants them sets OPENCV_FFMPEG_LOGLEVEL, which wins.
  setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0);
  return std::make_unique<VideoSource>(path);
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
