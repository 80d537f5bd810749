// `shutterscope estimate` through the built executable: bad input gives one
// clear line, a distinct exit code and no output files; with the real networks
// a generated clip of known alpha is measured to within 0.03.
#include "tests/video_support.h"
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#if SS_TESTS_HAVE_VIDEO
#include <opencv2/videoio.hpp>
#endif
#include <sstream>
#include <utility>

#include "core/error.h"
#include "tests/test_env.h"

using namespace ss;
namespace fs = std::filesystem;

namespace {

using test::CliRun;


// The running test's own folder (ctest runs each test in a process of its
// own, in parallel under -j2: no two tests share one).
fs::path scratch() {
  static const fs::path d = test::scratch_dir("cli_estimate");
  return d;
}

CliRun run_cli(const std::string& args) { return test::run_cli(args, scratch().string()); }

// Seeded random weights committed by the network engineers: they load and run,
// which is all the bad-input paths need.
std::string random_nets() {
  return " --weights " + test::fixture_dir() + "/raft_small_random_weights.h5 --blur-weights " + test::fixture_dir() +
         "/blurnet_random_weights.h5 ";
}

int lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// Each bad input: the given exit code, one stderr line containing `needle`,
// and none of the requested outputs on disk.
void expect_failure(const std::string& input_and_flags, ErrorKind kind, const std::string& needle) {
  const fs::path d = scratch() / "out";
  fs::remove_all(d);
  fs::create_directories(d);
  const CliRun r = run_cli("estimate " + input_and_flags + random_nets() + " --quiet --json " + (d / "r.json").string() +
                        " --csv " + (d / "r.csv").string() + " --viz " + (d / "viz").string());
  EXPECT_EQ(r.rc, exit_code(kind)) << input_and_flags << "\n" << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
  EXPECT_TRUE(fs::is_empty(d)) << "outputs left behind for " << input_and_flags;
}

void write_video(const std::string& path, int frames, int w, int h) {
#if SS_TESTS_HAVE_VIDEO
  cv::VideoWriter vw(path, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 15, cv::Size(w, h));
  ASSERT_TRUE(vw.isOpened());
  for (int i = 0; i < frames; ++i) {
    cv::Mat m(h, w, CV_8UC3);
    cv::randu(m, 0, 255);
    vw.write(m);
  }
#endif
}

// The committed weights of the default blur source (flow-guided length).
std::string blur_weights(std::string* why) {
  const std::string p = test::source_dir() + "/weights/blurlength.h5";
  if (!test::file_exists(p)) *why = "weights/blurlength.h5 is missing from the checkout";
  return test::file_exists(p) ? p : "";
}

}  // namespace

TEST(CliEstimate, MissingInput) {
  expect_failure((scratch() / "no_such.mp4").string(), ErrorKind::InputMissing, "no such file");
}

TEST(CliEstimate, FileThatIsNotAVideo) {
  SS_REQUIRE_VIDEO();
  const std::string p = (scratch() / "notes.mp4").string();
  std::ofstream(p) << "hello, I am text\n";
  expect_failure(p, ErrorKind::BadInput, "video");
}

TEST(CliEstimate, VideoOfOneFrame) {
  SS_REQUIRE_VIDEO();
  const std::string p = (scratch() / "one.avi").string();
  write_video(p, 1, 64, 48);
  expect_failure(p, ErrorKind::BadInput, "at least 2 frames");
}

TEST(CliEstimate, FolderWithFramesOfDifferentSizes) {
  const fs::path d = scratch() / "mixed";
  fs::remove_all(d);
  fs::create_directories(d);
  cv::Mat a(48, 64, CV_8UC3), b(50, 64, CV_8UC3);
  cv::randu(a, 0, 255);
  cv::randu(b, 0, 255);
  cv::imwrite((d / "f000.png").string(), a);
  cv::imwrite((d / "f001.png").string(), a);
  cv::imwrite((d / "f002.png").string(), b);
  expect_failure(d.string(), ErrorKind::BadInput, "f002.png is 64x50");
}

TEST(CliEstimate, UnwritableOutputFailsBeforeCompute) {
  SS_REQUIRE_VIDEO();
  const std::string v = (scratch() / "ok.avi").string();
  write_video(v, 3, 64, 48);
  // A parent that does not exist, and a parent that is a file.
  CliRun r = run_cli("estimate " + v + random_nets() + "--quiet --json " + (scratch() / "nodir" / "r.json").string());
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("output directory does not exist"), std::string::npos) << r.err;
  std::ofstream(scratch() / "afile") << "x";
  r = run_cli("estimate " + v + random_nets() + "--quiet --viz " + (scratch() / "afile" / "viz").string());
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(scratch() / "nodir"));
}

TEST(CliEstimate, BadOptionsAreUsageErrors) {
  SS_REQUIRE_VIDEO();
  const std::string v = (scratch() / "ok2.avi").string();
  write_video(v, 3, 64, 48);
  for (const std::string bad : {"--max-angle 95", "--border nope", "--border -3", "--border 4px"}) {
    const CliRun r = run_cli("estimate " + v + random_nets() + "--quiet " + bad);
    EXPECT_EQ(r.rc, exit_code(ErrorKind::Usage)) << bad << "\n" << r.err;
    EXPECT_EQ(lines(r.err), 1) << r.err;
  }
}

TEST(CliEstimate, StaticSceneGivesNoEstimate) {
  SS_REQUIRE_VIDEO();
  std::string why;
  const std::string raft = test::official_raft_small_h5(&why);
  if (raft.empty()) GTEST_SKIP() << why;
  // The same textured frame four times: the real RAFT sees no motion.
  const fs::path d = scratch() / "static";
  fs::remove_all(d);
  fs::create_directories(d);
  cv::Mat m(96, 128, CV_8UC3);
  cv::randu(m, 0, 255);
  for (int i = 0; i < 4; ++i) cv::imwrite((d / ("f" + std::to_string(i) + ".png")).string(), m);
  const fs::path o = scratch() / "static_out";
  fs::remove_all(o);
  fs::create_directories(o);
  const CliRun r = run_cli("estimate " + d.string() + " --weights " + raft + " --blur-weights " + test::fixture_dir() +
                        "/blurnet_random_weights.h5 --quiet --json " + (o / "r.json").string());
  EXPECT_EQ(r.rc, exit_code(ErrorKind::NoEstimate)) << r.err;
  // A verdict is a finding, on stdout, not an error.
  EXPECT_EQ(lines(r.err), 0) << r.err;
  EXPECT_NE(r.out.find("shutterscope: finding: no estimate"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("flow<=1px"), std::string::npos) << r.out;
  // The verdict, not an estimate, is the report: no alpha in it.
  ASSERT_TRUE(fs::exists(o / "r.json"));
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(o / "r.json"));
  EXPECT_EQ(j["verdict"], "too_little_motion");
  EXPECT_TRUE(j["alpha"].is_null());
  EXPECT_EQ(j["frames"].size(), 3u);
  EXPECT_EQ(std::distance(fs::directory_iterator(o), fs::directory_iterator()), 1);
}

TEST(CliEstimate, EndToEndKnownAlphaWithRealNetworks) {
  std::string why;
  const std::string raft = test::official_raft_small_h5(&why);
  if (raft.empty()) GTEST_SKIP() << why;
  const std::string blur = blur_weights(&why);
  ASSERT_FALSE(blur.empty()) << why;  // committed: its absence is a defect, not a skip
  const fs::path clip = scratch() / "clip024";
  // A photo (installed by scripts/setup.sh) panned 20.6 px per frame: 4.9 px of blur.
  const std::string photo = "/usr/share/doc/opencv-doc/examples/data/fruits.jpg";
  ASSERT_TRUE(test::file_exists(photo)) << photo << " is missing: run scripts/setup.sh";
  const CliRun s = run_cli("synth " + clip.string() + " --source " + photo +
                           " --width 320 --height 240 --frames 7 --alpha 0.24 --pan-x 20 --pan-y 5 --objects 1 --seed 3 "
                           "--quiet");
  ASSERT_EQ(s.rc, 0) << s.err;
  // estimate on the clip with `extra` options; its exit status and the JSON it wrote.
  const auto estimate = [&](const std::string& name, const std::string& extra) {
    const fs::path j = scratch() / name;
    fs::remove(j);
    const CliRun r = run_cli("estimate " + clip.string() + " --weights " + raft + " --blur-weights " + blur +
                             " --fps 15 --quiet --json " + j.string() + extra);
    return std::make_pair(r, r.rc == 0 ? nlohmann::json::parse(ss::test::read_file(j.string())) : nlohmann::json());
  };
  // The default blur source (flow-guided): always asserted.
  const auto [r, res] = estimate("clip024.json", "");
  ASSERT_EQ(r.rc, 0) << r.err;
  const double alpha = res["alpha"];
  EXPECT_NEAR(alpha, 0.24, 0.03) << r.out;
  EXPECT_NEAR(double(res["shutter_angle_deg"]), 360 * alpha, 1e-9);
  EXPECT_NEAR(double(res["exposure_s"]), alpha / 15, 1e-12);
  EXPECT_EQ(res["frames"].size(), 6u);
  EXPECT_EQ(res["weights"]["flow"]["variant"], "small");
  // The default pool of the flow-guided source: each frame's valid pixels,
  // the whole frame.
  EXPECT_EQ(res["settings"]["aggregate"], "frame");
  for (const auto& fr : res["frames"]) {
    if (fr["patch"].is_null()) continue;
    EXPECT_EQ(int(fr["patch"]["size"]), 320);
    EXPECT_EQ(int(fr["patch"]["height"]), 240);
  }
  // The default border margin: on the sides the content leaves by, at least
  // the pan (20 px right, 5 px down per frame), and no selected patch of the
  // paper's pool (`--aggregate patch`) overlaps it.
  const auto [rp, resp] = estimate("clip024_patch.json", " --aggregate patch");
  ASSERT_EQ(rp.rc, 0) << rp.err;
  EXPECT_EQ(resp["settings"]["border"], "auto");
  EXPECT_EQ(resp["settings"]["aggregate"], "patch");
  for (const auto& fr : resp["frames"]) {
    const auto& b = fr["border"];
    if (fr["patch"].is_null()) continue;
    const int x = fr["patch"]["x"], y = fr["patch"]["y"], D = fr["patch"]["size"];
    EXPECT_GE(int(b["right"]), 20) << fr.dump();
    EXPECT_GE(int(b["bottom"]), 5) << fr.dump();
    EXPECT_EQ(int(fr["border_px"]), std::max({int(b["left"]), int(b["top"]), int(b["right"]), int(b["bottom"])}));
    EXPECT_GE(x, int(b["left"])) << fr.dump();
    EXPECT_GE(y, int(b["top"])) << fr.dump();
    EXPECT_LE(x + D, 320 - int(b["right"])) << fr.dump();
    EXPECT_LE(y + D, 240 - int(b["bottom"])) << fr.dump();
  }
}

TEST(CliEstimate, OpenCvSampleVideosRunToCompletion) {
  std::string why;
  const std::string raft = test::official_raft_small_h5(&why);
  if (raft.empty()) GTEST_SKIP() << why;
  const std::string blur = blur_weights(&why);
  ASSERT_FALSE(blur.empty()) << why;  // committed: its absence is a defect, not a skip
  const std::string dir = "/usr/share/doc/opencv-doc/examples/data";
  int ran = 0;
  for (const char* name : {"vtest.avi", "Megamind.avi"}) {
    const std::string v = dir + "/" + name;
    if (!test::file_exists(v)) continue;
    const fs::path o = scratch() / (std::string(name) + "_out");
    fs::remove_all(o);
    fs::create_directories(o);
    // A few pairs spread over the clip keep this inside a test's time.
    const CliRun r = run_cli("estimate " + v + " --weights " + raft + " --blur-weights " + blur +
                          " --stride 60 --max-frames 2 --quiet --json " + (o / "r.json").string() + " --viz " +
                          (o / "viz").string());
    ++ran;
    if (r.rc == exit_code(ErrorKind::NoEstimate)) {
      EXPECT_NE(r.out.find("shutterscope: finding: no estimate"), std::string::npos) << r.out;
      continue;
    }
    ASSERT_EQ(r.rc, 0) << name << ": " << r.err;
    const auto res = nlohmann::json::parse(ss::test::read_file((o / "r.json").string()));
    const double a = res["alpha"];
    EXPECT_GT(a, 0.0) << name;
    EXPECT_LE(a, 1.0) << name;
    EXPECT_TRUE(res["fps"].is_number()) << name << ": the container has a frame rate";
    EXPECT_NE(r.out.find("exposure time"), std::string::npos);
    // Every warning of the report is printed once, and the JSON holds the same list.
    ASSERT_TRUE(res["warnings"].is_array()) << name;
    std::size_t printed = 0;
    for (std::size_t p = r.out.find("warning: "); p != std::string::npos; p = r.out.find("warning: ", p + 1)) ++printed;
    EXPECT_EQ(printed, res["warnings"].size()) << name << ": " << r.out;
    for (const char* png : {"alpha_histogram.png", "alpha_boxplot.png", "alpha_timeline.png", "patch_on_frame.png",
                            "patch_fields.png", "flow.png", "blur.png"})
      EXPECT_TRUE(fs::exists(o / "viz" / png)) << name << " " << png;
  }
  if (!ran) GTEST_SKIP() << "opencv-doc sample videos are not installed in " << dir;
}

// `estimate --trace T.h5 --trace-pairs 2`: one group per traced pair (its
// frames and RAFT's tensors, the blur model's under pair{k}/blur), no group
// for the pairs after them, the report the same bytes as without a trace,
// and (with PyTorch) pair 0's RAFT tensors as torchvision computes them.
TEST(CliEstimate, TraceHoldsTheFirstPairsAndChangesNoResult) {
  std::string why;
  const std::string blur = blur_weights(&why);
  ASSERT_FALSE(blur.empty()) << why;
  const std::string raft = test::fixture_dir() + "/raft_small_random_weights.h5";
  const fs::path clip = scratch() / "clip";
  const std::string photo = "/usr/share/doc/opencv-doc/examples/data/fruits.jpg";
  ASSERT_TRUE(test::file_exists(photo)) << photo << " is missing: run scripts/setup.sh";
  ASSERT_EQ(run_cli("synth " + clip.string() + " --source " + photo +
                    " --width 160 --height 128 --frames 4 --alpha 0.5 --pan-x 8 --seed 5 --quiet")
                .rc,
            0);
  const std::string args = "estimate " + clip.string() + " --weights " + raft + " --blur-weights " + blur +
                           " --fps 15 --iters 3 --quiet --threads 2 --json ";
  const fs::path plain = scratch() / "plain.json", traced = scratch() / "traced.json", trace = scratch() / "t.h5";
  const CliRun a = run_cli(args + plain.string());
  const CliRun b = run_cli(args + traced.string() + " --trace " + trace.string() + " --trace-pairs 2");
  EXPECT_EQ(b.rc, a.rc) << b.err;
  EXPECT_EQ(test::read_file(traced.string()), test::read_file(plain.string())) << "--trace changed the report";
  ASSERT_TRUE(fs::exists(trace)) << b.err;

  const auto groups = [&] {  // the root's groups, and the datasets of pair0/blur
    std::vector<std::string> g;
    const std::string py = "import h5py, sys\nf = h5py.File(sys.argv[1], 'r')\n"
                           "print(' '.join(sorted(k for k in f if isinstance(f[k], h5py.Group))))\n"
                           "print(f.attrs['pairs_traced'], f.attrs['trace_pairs'], f.attrs['blur_model'].decode())\n"
                           "print(' '.join(k for k in ('image1', 'image2', 'fmap1', 'iter2_net', 'flow') if k not in f['pair0']))\n";
    const std::string out = (scratch() / "groups.txt").string();
    if (test::run_command("/usr/bin/python3 -c " + test::shell_quote(py) + " " + trace.string() + " > " + out) != 0)
      return std::string();
    return test::read_file(out);
  };
  const std::string g = groups();
  if (g.empty()) GTEST_SKIP() << "/usr/bin/python3 with h5py is needed to read the trace's groups";
  EXPECT_EQ(g.substr(0, g.find('\n')), "pair0 pair1") << g;
  EXPECT_NE(g.find("\n2 2 blurlength-"), std::string::npos) << g;
  EXPECT_EQ(g.substr(g.rfind('\n', g.size() - 2) + 1), "\n") << "pair0 lacks: " << g;

  const std::string py = test::torch_python(&why);
  if (py.empty()) GTEST_SKIP() << "no PyTorch reference: " << why;
  const std::string log = (scratch() / "cmp.txt").string();
  const int rc = test::run_command("nice -n 10 " + py + " " + test::source_dir() + "/weights-tools/compare_trace.py " +
                                   trace.string() + " --group pair0 > " + log + " 2>&1");
  EXPECT_EQ(rc, 0) << test::read_file(log);
}
