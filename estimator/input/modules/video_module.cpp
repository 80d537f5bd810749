// libshutterscope_video.so: OpenCV's videoio behind estimator/input/media.h,
// loaded by the executable the first time a video is opened or written, so
// that runs on images never map GStreamer, libavcodec and the rest. Built
// only with SHUTTERSCOPE_VIDEO=ON (the default) and without
// SHUTTERSCOPE_STATIC. The reading logic (backend fallbacks, early-end
// detection) is the one estimator/input/video.h describes.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <opencv2/videoio/registry.hpp>

#include "core/error.h"
#include "estimator/input/media.h"
#include "estimator/input/video.h"

namespace ss::est {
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

std::unique_ptr<FrameSource> open_video(const std::string& path) {
  // FFmpeg's own log lines ("moov atom not found") would precede our one-line
  // error; a user who wants them sets OPENCV_FFMPEG_LOGLEVEL, which wins.
  setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0);
  return std::make_unique<VideoSource>(path);
}

void write_video(const std::string& tmp, const std::string& ext, const std::vector<ss::RgbImage>& frames, double fps,
                 const std::string& out) {
  // .mp4: H.264 (libx264, what cameras write), else MPEG-4 part 2 where this
  // OpenCV/FFmpeg build has no H.264 encoder; .avi/.mkv: lossless FFV1.
  std::vector<int> fourccs;
  if (ext == ".mp4")
    fourccs = {cv::VideoWriter::fourcc('a', 'v', 'c', '1'), cv::VideoWriter::fourcc('m', 'p', '4', 'v')};
  else
    fourccs = {cv::VideoWriter::fourcc('F', 'F', 'V', '1')};
  cv::VideoWriter w;
  for (const int fourcc : fourccs) {
    try {
      w.open(tmp, cv::CAP_FFMPEG, fourcc, fps, cv::Size(frames[0].width, frames[0].height));
    } catch (const cv::Exception&) {
    }
    if (w.isOpened()) break;
  }
  if (!w.isOpened()) throw Error(ErrorKind::OutputFailed, "cannot open a video writer for " + out);
  cv::Mat bgr;
  for (const auto& f : frames) {
    cv::Mat rgb(f.height, f.width, CV_8UC3, const_cast<uint8_t*>(f.rgb.data()));
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    w.write(bgr);
  }
  w.release();
  std::error_code ec;
  if (!std::filesystem::exists(tmp, ec) || std::filesystem::file_size(tmp, ec) == 0)
    throw Error(ErrorKind::OutputFailed, "video writer produced nothing for " + out);
}

const ss::media::VideoModuleApi kApi{ss::media::kModuleAbi, open_video, write_video};

}  // namespace
}  // namespace ss::est

// The module's one entry point: its table, if the caller's ABI is ours.
extern "C" __attribute__((visibility("default"))) const void* ss_video_module(int abi) {
  return abi == ss::media::kModuleAbi ? &ss::est::kApi : nullptr;
}
