// Frame input for the estimator: a video file (OpenCV VideoCapture, in the
// video module that estimator/input/media.h loads on first use) or a folder
// of images, delivered as 8-bit RGB in order.
//
// Video files are checked against the frame count the container announces.
// Some real files (a GoPro MP4 with its GPMF/timecode data tracks, for one) make
// OpenCV's first-choice backend stop early; when decoding ends more than a few
// frames before the announced count, the source reopens the file with the next
// backend (FFMPEG, GSTREAMER, then OpenCV's own choice), skips the frames it has
// already delivered, and goes on. When no backend gets further it throws
// Error(BadInput) saying how many frames were decoded of how many announced,
// rather than silently measuring the first second of a clip.
//
// Frames are delivered as stored (coded), not turned by the container's
// display rotation: OpenCV's auto-orientation (CAP_PROP_ORIENTATION_AUTO) is
// switched off, because OpenCV 4.6 on Debian's FFmpeg 5.1 turns a 90 or 270
// degree display matrix the opposite way from FFmpeg itself (measured:
// docs/METHOD.md, "Input") and the fallback backends do not turn at all, so
// the geometry would depend on the backend. The rotation the container asks
// for is reported (rotation_metadata_deg); alpha, a ratio of two lengths in
// the same frame, does not depend on it.
//
// Every delivered frame's presentation time (CAP_PROP_POS_MSEC) is kept, so
// that the frame interval of each measured pair is known (FrameTimer).
//
// A folder is every file with an image extension (png jpg jpeg ppm pgm bmp tif
// tiff webp), sorted by file name (byte order, so number frames with leading
// zeros); every image must have the first one's size.
#pragma once
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/image.h"

namespace ss::est {

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Opens `path` (a video file or a folder of images). Throws
  // Error(InputMissing) when absent, Error(BadInput) when it is neither.
  static std::unique_ptr<FrameSource> open(const std::string& path);

  // The next frame; false at the end. Throws Error(BadInput) for an
  // undecodable or differently sized image, or a video that ends early.
  virtual bool read(ss::RgbImage& out) = 0;
  // Moves past the next frame without converting it; false at the end.
  virtual bool skip() = 0;

  // Frames per second from the container; nullopt for folders or when the
  // container has none (0, NaN or absurd values).
  virtual std::optional<double> fps() const = 0;
  // Frame count from the container or the folder listing; -1 when unknown.
  virtual int64_t announced_frames() const = 0;
  virtual int width() const = 0;
  virtual int height() const = 0;
  // "video (FFMPEG)", "image folder", ...
  virtual std::string description() const = 0;
  // Presentation time of an already delivered frame (read or skipped), ms;
  // nullopt for folders, for frames not delivered yet, and where the
  // container gives none (OpenCV reports 0 for the frames a decoder flushes
  // at the end: a time not after the previous frame's counts as none).
  virtual std::optional<double> timestamp_ms(int64_t) const { return std::nullopt; }
  // The display rotation the container asks for, degrees, as OpenCV reads
  // it (CAP_PROP_ORIENTATION_META); frames are delivered unturned.
  virtual int rotation_metadata_deg() const { return 0; }
  // Index of the frame read()/skip() delivers next.
  int64_t position() const { return pos_; }

 protected:
  int64_t pos_ = 0;
};

// Which pairs to estimate: pair k is (F_j, F_{j+1}) with j = start + k*stride,
// at most max_pairs of them (0: all). stride > 1 thins the pairs; each pair
// stays two consecutive frames, since alpha is relative to one frame interval.
struct PairSelection {
  int64_t start = 0;
  int64_t stride = 1;
  int64_t max_pairs = 0;
};

class PairReader {
 public:
  PairReader(FrameSource& src, PairSelection sel);
  // The next pair; false when there is none. `index` is j (F_j's index in the
  // input). Throws Error(BadInput) when the input has fewer than 2 frames
  // after `start` (no pair at all).
  bool next(int64_t& index, ss::RgbImage& a, ss::RgbImage& b);
  int64_t pairs_read() const { return pairs_; }

 private:
  FrameSource& src_;
  PairSelection sel_;
  int64_t pairs_ = 0;
  bool have_prev_ = false;  // prev_ is F_{position-1}, reusable as the next pair's first frame
  ss::RgbImage prev_;
};

// The frame intervals of the measured pairs, from the container's timestamps.
// alpha is a fraction of ONE frame interval, so it has a single value only
// when every measured pair spans the same interval: the rate counts as
// variable when the longest interval exceeds the shortest by more than
// kIntervalTolerance of it (timestamps on a 1 ms grid jitter by 1 ms in 33,
// 3%; a dropped frame doubles one interval).
inline constexpr double kIntervalTolerance = 0.1;
struct FrameTiming {
  int64_t pairs_timed = 0;  // pairs whose two frames both have a timestamp
  double min_ms = 0, median_ms = 0, max_ms = 0;
  bool variable = false;
  int64_t first_off_frame = -1;  // j of the first pair that made the rate variable
  int64_t first_off_ref = -1;    // ... and of the earlier pair it differs from
};
class FrameTimer {
 public:
  // The interval of pair (F_j, F_{j+1}); nullopt (no timestamp) is ignored.
  void add(int64_t j, std::optional<double> interval_ms);
  bool variable() const { return t_.variable; }
  FrameTiming summary() const;

 private:
  std::vector<double> dt_;
  int64_t min_j_ = -1, max_j_ = -1;
  FrameTiming t_;
};
// Interval of pair (F_j, F_{j+1}) of a source that has delivered both.
std::optional<double> pair_interval_ms(const FrameSource& src, int64_t j);

// Lists a folder's image files as FrameSource::open would use them.
std::vector<std::string> list_image_files(const std::string& dir);

}  // namespace ss::est
