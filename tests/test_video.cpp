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

// ---------------------------------------------------------------------------
// Real-world layouts (issue 15, "Real-world video"): small files ffmpeg makes
// the way camera and phone files differ from a plain MP4.

namespace {

bool have_ffmpeg() { return test::run_command("ffmpeg -version >/dev/null 2>&1") == 0; }

// The numbered frames as a near-lossless H.264 MP4 (no B-frames, so every
// frame carries its own timestamp), made by ffmpeg from an FFV1 AVI that
// OpenCV writes; `vf` is an extra filter chain, `out_opts` extra output
// options.
std::string numbered_h264(const std::string& dir, const std::string& name, int n, double fps,
                          const std::string& vf = "", const std::string& out_opts = "") {
  const std::string avi = dir + "/" + name + "_src.avi", mp4 = dir + "/" + name;
  write_numbered_video(avi, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), n, fps);
  const std::string cmd = "ffmpeg -loglevel error -y -i " + avi + (vf.empty() ? "" : " -vf \"" + vf + "\"") +
                          " -c:v libx264 -preset ultrafast -crf 12 -bf 0 -pix_fmt yuv420p " + out_opts + " " + mp4;
  EXPECT_EQ(test::run_command(cmd), 0) << cmd;
  return mp4;
}

// The codec tags of a file's streams in order ("avc1,mp4a,gpmd,tmcd").
std::string stream_tags(const std::string& dir, const std::string& file) {
  const std::string out = dir + "/tags.txt";
  test::run_command("ffprobe -v error -show_entries stream=codec_tag_string -of csv=p=0 " + file + " > " + out);
  std::string s = test::read_file(out), r;
  for (char c : s) r += c == '\n' ? ',' : c;
  if (!r.empty() && r.back() == ',') r.pop_back();
  return r;
}

int read_all_checking_order(FrameSource& src) {
  ss::RgbImage f;
  int n = 0;
  while (src.read(f)) {
    EXPECT_EQ(level_of(f), n) << "frame " << n;
    ++n;
  }
  return n;
}

}  // namespace

// The layout of a GoPro MP4 (HERO5 Karma, MAX): H.264 video, AAC audio, a
// GPMF-like data track ('gpmd') and a tmcd timecode track. What stopped
// OpenCV's reader on the real files is a run of hundreds of packets of other
// streams between two video frames (867 fdsc packets after frame 28 of the
// Karma sample): here 900 data packets share one timestamp at 0.5 s.
// FFmpeg's MP4 muxer refuses a data stream without a codec ("Could not find
// tag for codec none"), so the data track goes through a MOV first, which
// writes ffmpeg's raw data demuxer output as 'gpmd'; ffmpeg writes no
// 'fdsc' track at all, so the layout has one data track, not two.
TEST(Video, GoProLikeLayoutGivesEveryFrame) {
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  const std::string d = test::scratch_dir("video");
  const std::string v = numbered_h264(d, "v.mp4", 60, 30);
  {
    std::ofstream bytes(d + "/gpmf.bin", std::ios::binary);
    for (int i = 0; i < 4000; ++i) bytes.put(char(i * 37));
  }
  const std::string mov = d + "/layout.mov", mp4 = d + "/gopro_like.mp4";
  const std::string a = "ffmpeg -loglevel error -y -i " + v +
                        " -f lavfi -i sine=frequency=440:duration=2 -f data -raw_packet_size 4 -i " + d +
                        "/gpmf.bin -map 0:v -map 1:a -map 2:0 -c:v copy -c:a aac -c:d copy"
                        " -bsf:d \"setts=ts=if(lt(N\\,900)\\,125\\,125+N-900):time_base=1/250\" -tag:d gpmd -f mov " +
                        mov;
  ASSERT_EQ(test::run_command(a), 0) << a;
  const std::string b = "ffmpeg -loglevel error -y -i " + mov +
                        " -map 0:0 -map 0:1 -map 0:2 -c copy -timecode 00:00:00:00 -write_tmcd 1 " + mp4;
  ASSERT_EQ(test::run_command(b), 0) << b;
  ASSERT_EQ(stream_tags(d, mp4), "avc1,mp4a,gpmd,tmcd");
  {
    // The layout does what the camera files did: a plain read loop stops early.
    cv::VideoCapture cap(mp4, cv::CAP_FFMPEG);
    cv::Mat m;
    int naive = 0;
    while (cap.read(m)) ++naive;
    EXPECT_LT(naive, 60) << "OpenCV's reader no longer stops early on this layout: the test no longer "
                            "exercises the retry in VideoSource::next_mat";
  }
  auto src = FrameSource::open(mp4);
  EXPECT_EQ(src->announced_frames(), 60);
  ASSERT_TRUE(src->fps().has_value());
  EXPECT_NEAR(*src->fps(), 30, 1e-6);
  EXPECT_EQ(read_all_checking_order(*src), 60);
}

// A phone-style clip: the frames are stored landscape and the container asks
// for a 90 degree display rotation. Frames are delivered as stored (video.h
// says why), the rotation is reported.
TEST(Video, RotationMetadataIsReportedAndFramesStayAsStored) {
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  const std::string d = test::scratch_dir("video");
  const std::string v = numbered_h264(d, "v.mp4", 20, 30);
  const std::string rot = d + "/rotated.mp4";
  const std::string cmd = "ffmpeg -loglevel error -y -i " + v + " -c copy -metadata:s:v:0 rotate=90 " + rot;
  ASSERT_EQ(test::run_command(cmd), 0) << cmd;
  {
    // OpenCV itself would turn them (its default), and the other way from
    // ffmpeg: what the source must not do.
    cv::VideoCapture cap(rot, cv::CAP_FFMPEG);
    cv::Mat m;
    ASSERT_TRUE(cap.read(m));
    EXPECT_EQ(m.cols, 48) << "OpenCV's auto-orientation is off by default now: update video.h's reasoning";
  }
  auto src = FrameSource::open(rot);
  EXPECT_EQ(src->rotation_metadata_deg(), 90);
  EXPECT_EQ(src->width(), 64);
  EXPECT_EQ(src->height(), 48);
  EXPECT_EQ(read_all_checking_order(*src), 20);
  auto plain = FrameSource::open(v);
  EXPECT_EQ(plain->rotation_metadata_deg(), 0);
}

// Variable frame rate: frames 0-10 1/30 s apart, the rest 2/30 s apart.
// The timestamps read back are the ones written, and the timer calls the
// rate variable at the first pair with the longer interval; a constant-rate
// clip is constant.
TEST(Video, TimestampsShowAVariableFrameRate) {
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  const std::string d = test::scratch_dir("video");
  const std::string vfr = numbered_h264(d, "vfr.mp4", 20, 30, "setpts='(N+if(gte(N,10),N-10,0))/30/TB'",
                                        "-fps_mode vfr -video_track_timescale 90000");
  auto src = FrameSource::open(vfr);
  EXPECT_EQ(read_all_checking_order(*src), 20);
  FrameTimer timer;
  for (int j = 0; j + 1 < 20; ++j) {
    const auto dt = pair_interval_ms(*src, j);
    ASSERT_TRUE(dt.has_value()) << "pair " << j;
    EXPECT_NEAR(*dt, j < 10 ? 1000.0 / 30 : 2000.0 / 30, 0.05) << "pair " << j;
    timer.add(j, dt);
    EXPECT_EQ(timer.variable(), j >= 10) << "pair " << j;
  }
  const FrameTiming t = timer.summary();
  EXPECT_EQ(t.pairs_timed, 19);
  EXPECT_EQ(t.first_off_frame, 10);
  EXPECT_LT(t.first_off_ref, 10);  // the shortest pair so far, one of 0-9
  EXPECT_NEAR(t.min_ms, 1000.0 / 30, 0.05);
  EXPECT_NEAR(t.max_ms, 2000.0 / 30, 0.05);

  const std::string cfr = numbered_h264(d, "cfr.mp4", 20, 30);
  auto c = FrameSource::open(cfr);
  EXPECT_EQ(read_all_checking_order(*c), 20);
  FrameTimer ct;
  for (int j = 0; j + 1 < 20; ++j) ct.add(j, pair_interval_ms(*c, j));
  EXPECT_FALSE(ct.variable());
  EXPECT_EQ(ct.summary().pairs_timed, 19);
  EXPECT_NEAR(ct.summary().median_ms, 1000.0 / 30, 0.05);
  // A folder has no timestamps.
  const fs::path folder = fs::path(d) / "frames";
  fs::create_directories(folder);
  for (int i = 0; i < 2; ++i) cv::imwrite((folder / ("f" + std::to_string(i) + ".png")).string(), numbered_frame(i));
  auto f = FrameSource::open(folder.string());
  ss::RgbImage img;
  while (f->read(img)) {
  }
  EXPECT_FALSE(pair_interval_ms(*f, 0).has_value());
}

// 10-bit H.265 (yuv420p10le), as phones and cameras record HDR/log footage:
// every frame decodes to 8-bit RGB with its content.
TEST(Video, TenBitHevcDecodes) {
  if (!have_ffmpeg()) GTEST_SKIP() << "ffmpeg not installed (scripts/setup.sh installs it)";
  if (test::run_command("ffmpeg -hide_banner -encoders 2>/dev/null | grep -q libx265") != 0)
    GTEST_SKIP() << "this ffmpeg has no libx265 encoder";
  const std::string d = test::scratch_dir("video");
  const std::string avi = d + "/src.avi", mkv = d + "/hevc10.mp4";
  write_numbered_video(avi, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 24, 24);
  const std::string cmd = "ffmpeg -loglevel error -y -i " + avi +
                          " -c:v libx265 -preset ultrafast -x265-params log-level=error:crf=8 -pix_fmt yuv420p10le "
                          "-tag:v hvc1 " + mkv;
  ASSERT_EQ(test::run_command(cmd), 0) << cmd;
  const std::string probe = d + "/pix.txt";
  test::run_command("ffprobe -v error -select_streams v -show_entries stream=codec_name,pix_fmt -of csv=p=0 " + mkv +
                    " > " + probe);
  ASSERT_EQ(test::read_file(probe), "hevc,yuv420p10le\n");
  auto src = FrameSource::open(mkv);
  EXPECT_EQ(src->announced_frames(), 24);
  ASSERT_TRUE(src->fps().has_value());
  EXPECT_NEAR(*src->fps(), 24, 1e-6);
  EXPECT_EQ(read_all_checking_order(*src), 24);
}
#endif  // SS_TESTS_HAVE_VIDEO
