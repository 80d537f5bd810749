// Frame input: generated videos and image folders, pair selection, failures.
#include "tests/video_support.h"
#if SS_TESTS_HAVE_VIDEO  // the whole file reads video files
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "core/error.h"
#include "estimator/input/video.h"
#include "tests/test_env.h"

using namespace ss;
using namespace ss::est;
namespace fs = std::filesystem;

namespace {

std::string scratch(const std::string& name) {
  const fs::path d = fs::path(test::cache_dir()) / "video_test";
  fs::create_directories(d);
  return (d / name).string();
}

// Frame i shows its index in binary as 8 black/white 8x16 blocks: survives
// lossy codecs, and reads back exactly.
cv::Mat numbered_frame(int i) {
  cv::Mat m(48, 64, CV_8UC3, cv::Scalar(128, 128, 128));
  for (int b = 0; b < 8; ++b) m(cv::Rect(8 * b, 16, 8, 16)).setTo(cv::Scalar::all((i >> b) & 1 ? 255 : 0));
  return m;
}

void write_numbered_video(const std::string& path, int fourcc, int n, double fps) {
  cv::VideoWriter w(path, cv::CAP_FFMPEG, fourcc, fps, cv::Size(64, 48));
  ASSERT_TRUE(w.isOpened()) << path;
  for (int i = 0; i < n; ++i) w.write(numbered_frame(i));
}

int level_of(const ss::RgbImage& f) {
  int v = 0;
  for (int b = 0; b < 8; ++b) v |= (f.rgb[(24 * 64 + 8 * b + 4) * 3] > 128) << b;
  return v;
}

ErrorKind kind_of(const std::function<void()>& f, std::string* msg) {
  try {
    f();
  } catch (const Error& e) {
    *msg = e.what();
    return e.kind();
  }
  return ErrorKind::Internal;
}

}  // namespace

TEST(Video, Mp4GivesEveryFrameInOrderWithFps) {
  const std::string p = scratch("numbered.mp4");
  write_numbered_video(p, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), 40, 25);
  auto src = FrameSource::open(p);
  ASSERT_TRUE(src->fps().has_value());
  EXPECT_NEAR(*src->fps(), 25, 1e-6);
  EXPECT_EQ(src->announced_frames(), 40);
  EXPECT_EQ(src->width(), 64);
  ss::RgbImage f;
  int n = 0;
  while (src->read(f)) {
    EXPECT_EQ(level_of(f), n) << "frame " << n;
    ++n;
  }
  EXPECT_EQ(n, 40);
}

TEST(Video, PairSelectionStartStrideMax) {
  const std::string p = scratch("pairs.avi");
  write_numbered_video(p, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 30, 15);
  {
    auto src = FrameSource::open(p);
    PairReader r(*src, {3, 4, 3});
    ss::RgbImage a, b;
    int64_t j;
    std::vector<int64_t> got;
    while (r.next(j, a, b)) {
      got.push_back(j);
      EXPECT_EQ(level_of(a), j);
      EXPECT_EQ(level_of(b), j + 1);
    }
    EXPECT_EQ(got, (std::vector<int64_t>{3, 7, 11}));
  }
  {
    auto src = FrameSource::open(p);
    PairReader r(*src, {0, 1, 0});
    ss::RgbImage a, b;
    int64_t j;
    int n = 0;
    while (r.next(j, a, b)) {
      EXPECT_EQ(j, n);
      EXPECT_EQ(level_of(a), n);
      EXPECT_EQ(level_of(b), n + 1);
      ++n;
    }
    EXPECT_EQ(n, 29);
  }
  {
    // Start past the end: no pair at all is an error, not an empty result.
    auto src = FrameSource::open(p);
    PairReader r(*src, {29, 1, 0});
    ss::RgbImage a, b;
    int64_t j;
    std::string msg;
    EXPECT_EQ(kind_of([&] { r.next(j, a, b); }, &msg), ErrorKind::BadInput);
    EXPECT_NE(msg.find("at least 2 frames"), std::string::npos) << msg;
  }
}

TEST(Video, TruncatedVideoFailsLoudlyWithCounts) {
  // An MJPG AVI whose header announces 50 frames, cut to 60% of its bytes.
  const std::string full = scratch("full.avi"), cut = scratch("cut.avi");
  write_numbered_video(full, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 50, 25);
  {
    std::ifstream in(full, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(cut, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size() * 6 / 10));
  }
  auto src = FrameSource::open(cut);
  ASSERT_EQ(src->announced_frames(), 50);
  ss::RgbImage f;
  int n = 0;
  std::string msg;
  EXPECT_EQ(kind_of([&] {
              while (src->read(f)) ++n;
            },
            &msg),
            ErrorKind::BadInput);
  EXPECT_GT(n, 5);
  EXPECT_LT(n, 45);
  EXPECT_NE(msg.find(std::to_string(n) + " of 50 announced frames"), std::string::npos) << msg;
  EXPECT_NE(msg.find("backends tried"), std::string::npos) << msg;
}

TEST(Video, Mp4WithAudioAndTimecodeTracksGivesAllFrames) {
  // GoPro files carry audio, timecode and telemetry tracks beside the video;
  // here ffmpeg adds audio and a tmcd data track to a generated clip.
  if (test::run_command("ffmpeg -version >/dev/null 2>&1") != 0) GTEST_SKIP() << "ffmpeg not installed";
  const std::string plain = scratch("plain.mp4"), tracks = scratch("tracks.mp4");
  write_numbered_video(plain, cv::VideoWriter::fourcc('m', 'p', '4', 'v'), 60, 30);
  const std::string cmd = "ffmpeg -loglevel error -y -i " + plain +
                          " -f lavfi -i sine=frequency=440:duration=2 -map 0:v -map 1:a -c:v copy -c:a aac"
                          " -timecode 00:00:00:00 " + tracks;
  ASSERT_EQ(test::run_command(cmd), 0) << cmd;
  auto src = FrameSource::open(tracks);
  ss::RgbImage f;
  int n = 0;
  while (src->read(f)) {
    EXPECT_EQ(level_of(f), n);
    ++n;
  }
  EXPECT_EQ(n, 60);
}

TEST(Video, FolderIsSortedByNameAndSizesMustAgree) {
  const fs::path d = scratch("folder");
  fs::remove_all(d);
  fs::create_directories(d);
  for (int i : {2, 0, 1}) {
    cv::Mat m(10, 12, CV_8UC3, cv::Scalar(5 * i, 5 * i, 5 * i));
    cv::imwrite((d / ("f" + std::to_string(i) + ".png")).string(), m);
  }
  std::ofstream(d / "notes.txt") << "not a frame";
  auto src = FrameSource::open(d.string());
  EXPECT_FALSE(src->fps().has_value());
  EXPECT_EQ(src->announced_frames(), 3);
  ss::RgbImage f;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(src->read(f));
    EXPECT_EQ(f.rgb[0], 5 * i);
  }
  EXPECT_FALSE(src->read(f));
  cv::imwrite((d / "f3.png").string(), cv::Mat(11, 12, CV_8UC3, cv::Scalar(0, 0, 0)));
  auto src2 = FrameSource::open(d.string());
  std::string msg;
  EXPECT_EQ(kind_of([&] {
              while (src2->read(f)) {
              }
            },
            &msg),
            ErrorKind::BadInput);
  EXPECT_NE(msg.find("f3.png"), std::string::npos) << msg;
}

TEST(Video, MissingAndNonVideoInputs) {
  std::string msg;
  EXPECT_EQ(kind_of([&] { FrameSource::open(scratch("absent.mp4")); }, &msg), ErrorKind::InputMissing);
  const std::string txt = scratch("text.mp4");
  std::ofstream(txt) << "this is not a video\n";
  EXPECT_EQ(kind_of([&] { FrameSource::open(txt); }, &msg), ErrorKind::BadInput);
  EXPECT_NE(msg.find(txt), std::string::npos) << msg;
  const fs::path empty = scratch("empty_dir");
  fs::create_directories(empty);
  EXPECT_EQ(kind_of([&] { FrameSource::open(empty.string()); }, &msg), ErrorKind::BadInput);
}
#endif  // SS_TESTS_HAVE_VIDEO
