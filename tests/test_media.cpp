// Image and video I/O without OpenCV's imgcodecs/videoio in the executable
// (estimator/input/image_codec.h, media.h): the built-in PNG/PPM codec gives
// what OpenCV gives (pixels read, bytes written), other formats and videos
// go through the modules loaded on first use, an absent module or a build
// without video support fails in one line with its exit code, and a run on
// images maps neither imgcodecs nor videoio.
#include "tests/video_support.h"
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#if SS_TESTS_HAVE_VIDEO
#include <opencv2/videoio.hpp>
#endif

#include "core/error.h"
#include "estimator/input/image_codec.h"
#include "estimator/input/io.h"
#include "tests/golden.h"
#include "tests/test_env.h"

using namespace ss;
namespace fs = std::filesystem;

namespace {

cv::Mat random_bgr(int h, int w, int type, uint64_t seed) {
  cv::Mat m(h, w, type);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0, CV_MAT_DEPTH(type) == CV_16U ? 65536 : 256);
  // flat and ramp regions too, so the encoder's filters and runs all matter
  m.rowRange(0, h / 3).setTo(cv::Scalar(17, 200, 90, 255));
  return m;
}

// An 8-bit 3-channel Mat's pixels as an RgbImage (channels kept in order).
ss::RgbImage image_of(const cv::Mat& m) {
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  ss::RgbImage img;
  img.width = c.cols;
  img.height = c.rows;
  img.rgb.assign(c.data, c.data + size_t(c.cols) * c.rows * 3);
  return img;
}

// The RGB that cv::imread(path, IMREAD_COLOR) gives, as an RgbImage.
ss::RgbImage opencv_rgb(const std::string& path) {
  const cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  EXPECT_FALSE(bgr.empty()) << path;
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return image_of(rgb);
}

void expect_same_pixels(const ss::RgbImage& a, const ss::RgbImage& b, const std::string& what) {
  ASSERT_EQ(a.width, b.width) << what;
  ASSERT_EQ(a.height, b.height) << what;
  EXPECT_TRUE(a.rgb == b.rgb) << what << ": pixels differ from cv::imread's";
}

int lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

}  // namespace

// Every PNG layout OpenCV writes (8/16 bit, grey, RGB, RGBA) and binary
// PPM/PGM (with a header comment) decode to cv::imread's pixels without it.
TEST(ImageCodec, BuiltinDecodeEqualsOpenCv) {
  const fs::path d = test::scratch_dir("media");
  struct Case {
    std::string name;
    int type;
  };
  const Case cases[] = {{"rgb8.png", CV_8UC3},  {"grey8.png", CV_8UC1}, {"rgba8.png", CV_8UC4},
                        {"rgb16.png", CV_16UC3}, {"grey16.png", CV_16UC1}, {"rgba16.png", CV_16UC4},
                        {"rgb.ppm", CV_8UC3},   {"grey.pgm", CV_8UC1}};
  uint64_t seed = 1;
  for (const auto& c : cases) {
    const std::string p = (d / c.name).string();
    ASSERT_TRUE(cv::imwrite(p, random_bgr(37, 53, c.type, seed++))) << p;
    io::BgrPixels px;
    ASSERT_EQ(io::decode_builtin(p, px), io::CodecResult::Ok) << p;
    expect_same_pixels(io::load_rgb(p), opencv_rgb(p), c.name);
  }
  // A comment in a PNM header, as other tools write it.
  const cv::Mat m = random_bgr(9, 11, CV_8UC3, 99);
  {
    std::ofstream f(d / "commented.ppm", std::ios::binary);
    f << "P6\n# written by hand\n11 9\n# another\n255\n";
    for (int y = 0; y < 9; ++y)
      for (int x = 0; x < 11; ++x)
        for (int ch = 2; ch >= 0; --ch) f.put(char(m.at<cv::Vec3b>(y, x)[ch]));
  }
  expect_same_pixels(io::load_rgb((d / "commented.ppm").string()), opencv_rgb((d / "commented.ppm").string()),
                     "commented.ppm");
}

// PNGs are written with cv::imwrite's defaults, byte for byte: the output
// pins fingerprint files, and they must not depend on the writer.
TEST(ImageCodec, BuiltinPngBytesEqualOpenCv) {
  const fs::path d = test::scratch_dir("media");
  for (const auto& [h, w] : {std::pair{1, 1}, std::pair{48, 64}, std::pair{121, 257}}) {
    const cv::Mat bgr = random_bgr(h, w, CV_8UC3, uint64_t(h * 1000 + w));
    ASSERT_TRUE(cv::imwrite((d / "cv.png").string(), bgr));
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    io::save_rgb(image_of(rgb), (d / "ours.png").string());
    EXPECT_EQ(test::read_file((d / "ours.png").string()), test::read_file((d / "cv.png").string()))
        << w << "x" << h << ": PNG bytes differ from cv::imwrite's";
  }
  // PPM: what OpenCV reads back is what was written.
  const cv::Mat bgr = random_bgr(20, 30, CV_8UC3, 5);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  io::save_rgb(image_of(rgb), (d / "ours.ppm").string());
  EXPECT_EQ(cv::norm(cv::imread((d / "ours.ppm").string()), bgr, cv::NORM_INF), 0.0);
}

// Formats the codec leaves to OpenCV reach it through the imgcodecs module;
// broken files are BadInput either way.
TEST(ImageCodec, OtherFormatsGoThroughTheModule) {
  const fs::path d = test::scratch_dir("media");
  const cv::Mat bgr = random_bgr(30, 40, CV_8UC3, 3);
  for (const char* name : {"a.jpg", "a.bmp", "a.tif"}) {
    const std::string p = (d / name).string();
    ASSERT_TRUE(cv::imwrite(p, bgr)) << p;
    io::BgrPixels px;
    EXPECT_EQ(io::decode_builtin(p, px), io::CodecResult::NotHandled) << p;
    expect_same_pixels(io::load_rgb(p), opencv_rgb(p), name);
  }
  // A PNG named .jpg and a JPEG named .png: imread goes by content, so must we.
  fs::copy_file(d / "a.jpg", d / "jpeg_named.png");
  expect_same_pixels(io::load_rgb((d / "jpeg_named.png").string()), opencv_rgb((d / "a.jpg").string()), "jpeg_named.png");
  std::ofstream(d / "broken.png", std::ios::binary) << "\x89PNG\r\n\x1a\n truncated";
  std::ofstream(d / "broken.ppm", std::ios::binary) << "P6\n10 10\n255\nabc";
  for (const char* name : {"broken.png", "broken.ppm"}) {
    try {
      io::load_rgb((d / name).string());
      ADD_FAILURE() << name << " decoded";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::BadInput) << name << ": " << e.what();
    }
  }
}

namespace {

// The flow CLI on two small PNGs with the seeded random RAFT, under a
// given executable and environment; LD_DEBUG=files names every shared
// object the run loads.
struct FlowRun {
  int rc;
  std::string err;
};
FlowRun flow_run(const std::string& exe, const fs::path& d, const std::string& env) {
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  io::save_rgb(g.get("image1").rgb(), (d / "a.png").string());
  io::save_rgb(g.get("image2").rgb(), (d / "b.png").string());
  const std::string err = (d / "err.txt").string();
  const int rc = test::run_command(env + " OMP_NUM_THREADS=2 " + exe + " flow " + (d / "a.png").string() + " " +
                                   (d / "b.png").string() + " -o " + (d / "o.flo").string() + " --png " +
                                   (d / "o.png").string() + " --iters 2 --weights " + test::fixture_dir() +
                                   "/raft_small_random_weights.h5 >/dev/null 2>" + err);
  return {rc, test::read_file(err)};
}

}  // namespace

// The point of the modules: `flow` on PNGs (its colour-wheel PNG included)
// and --version load no OpenCV library at all, nor what OpenCV pulls in
// (TBB, BLAS, X11, GStreamer, libavcodec, ...).
TEST(MediaModules, FlowOnPngsLoadsNoOpenCv) {
  const fs::path d = test::scratch_dir("media");
  const FlowRun r = flow_run(test::cli_path(), d, "LD_DEBUG=files");
  ASSERT_EQ(r.rc, 0) << r.err;
  ASSERT_NE(r.err.find("libpng16"), std::string::npos) << "LD_DEBUG=files gave no listing:\n" << r.err.substr(0, 2000);
  for (const char* lib : {"libopencv", "libtbb", "libblas", "libX11", "libavcodec", "libgstreamer", "libgdal",
                          "libshutterscope_"})
    EXPECT_EQ(r.err.find(lib), std::string::npos) << "flow on PNGs loaded " << lib;
  EXPECT_TRUE(fs::exists(d / "o.png"));
  const std::string ver = (d / "ver.txt").string();
  ASSERT_EQ(test::run_command("LD_DEBUG=files " + test::cli_path() + " --version >/dev/null 2>" + ver), 0);
  EXPECT_EQ(test::read_file(ver).find("libopencv"), std::string::npos) << test::read_file(ver).substr(0, 2000);
}

// A picture loads the draw module (and OpenCV's imgproc with it); without
// the module, a command asked for one fails at once in one line, exit 3,
// before its work and with nothing written, and the same command without
// the picture still works.
TEST(MediaModules, MissingDrawModuleFailsBeforeTheWork) {
  const fs::path d = test::scratch_dir("media");
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  const std::string img = (d / "a.png").string();
  io::save_rgb(g.get("image1").rgb(), img);
  const std::string blur = "blur " + img + " --direction 30 --weights " + test::source_dir() + "/weights/blurlength.h5 -o " +
                           (d / "b.h5").string();
  const test::CliRun drawn = test::run_cli(blur + " --png " + (d / "b.png").string(), d.string(), "LD_DEBUG=files");
  ASSERT_EQ(drawn.rc, 0) << drawn.err.substr(0, 2000);
  EXPECT_NE(drawn.err.find("libshutterscope_draw.so"), std::string::npos) << "the picture did not load the draw module";
  EXPECT_TRUE(fs::exists(d / "b.png"));
  fs::remove(d / "b.h5");
  fs::remove(d / "b.png");

  fs::create_directories(d / "empty");
  const std::string env = "SHUTTERSCOPE_MODULE_DIR=" + (d / "empty").string();
  const test::CliRun r = test::run_cli(blur + " --png " + (d / "b.png").string(), d.string(), env);
  EXPECT_EQ(r.rc, exit_code(ErrorKind::InputMissing)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("drawing (OpenCV imgproc) is unavailable: libshutterscope_draw.so not found"), std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(d / "b.h5"));
  EXPECT_FALSE(fs::exists(d / "b.png"));
  const test::CliRun plain = test::run_cli(blur, d.string(), env);
  EXPECT_EQ(plain.rc, 0) << plain.err;
  EXPECT_TRUE(fs::exists(d / "b.h5"));
}

#if SS_TESTS_HAVE_VIDEO
namespace {
std::string small_video(const fs::path& d) {
  const std::string p = (d / "v.avi").string();
  cv::VideoWriter vw(p, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 15, cv::Size(64, 48));
  EXPECT_TRUE(vw.isOpened());
  for (int i = 0; i < 3; ++i) vw.write(random_bgr(48, 64, CV_8UC3, uint64_t(i)));
  return p;
}
std::string random_nets() {
  return " --weights " + test::fixture_dir() + "/raft_small_random_weights.h5 --blur-weights " + test::fixture_dir() +
         "/blurnet_random_weights.h5 ";
}
}  // namespace

// Without the video module (removed, or its OpenCV libraries missing): one
// line naming the module, exit 3 (an input that cannot be opened), nothing
// written. Images still work.
TEST(MediaModules, MissingVideoModuleIsOneLineExit3) {
  const fs::path d = test::scratch_dir("media");
  const std::string v = small_video(d);
  fs::create_directories(d / "empty");
  const std::string env = "SHUTTERSCOPE_MODULE_DIR=" + (d / "empty").string();
  const test::CliRun r =
      test::run_cli("estimate " + v + random_nets() + " --quiet --json " + (d / "r.json").string(), d.string(), env);
  EXPECT_EQ(r.rc, exit_code(ErrorKind::InputMissing)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("video support is unavailable: libshutterscope_video.so not found"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "r.json"));
  const FlowRun f = flow_run(test::cli_path(), d, env);
  EXPECT_EQ(f.rc, 0) << f.err;
}

// The SHUTTERSCOPE_VIDEO=OFF executable: a video is "built without video
// support" (exit 10, one line); frame folders and PNG pairs work, and it
// does not even name libopencv_videoio.
TEST(MediaModules, NoVideoBuildRefusesVideoInOneLine) {
  const fs::path d = test::scratch_dir("media");
  const std::string exe = SS_CLI_NOVIDEO_PATH;
  const std::string v = small_video(d);
  const std::string err = (d / "err.txt").string();
  const int rc = test::run_command(exe + " estimate " + v + random_nets() + " --quiet --json " +
                                   (d / "r.json").string() + " 2>" + err);
  const std::string e = test::read_file(err);
  EXPECT_EQ(rc, exit_code(ErrorKind::Unsupported)) << e;
  EXPECT_EQ(lines(e), 1) << e;
  EXPECT_NE(e.find("built without video support"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(d / "r.json"));
  const FlowRun f = flow_run(exe, d, "");
  EXPECT_EQ(f.rc, 0) << f.err;
  const std::string needed = (d / "needed.txt").string();
  ASSERT_EQ(test::run_command("LD_TRACE_LOADED_OBJECTS=1 " + exe + " >" + needed), 0);
  EXPECT_EQ(test::read_file(needed).find("videoio"), std::string::npos) << test::read_file(needed);
}
#endif
