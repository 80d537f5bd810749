// The real-footage regression set of the issue "Real footage": clips that the
// test generates from the synthetic renderer's frames with ffmpeg, the way
// real files differ from the renderer's output, each with its known right
// answer (a number within 0.02 of the truth, or no number at all):
//   * scaled and cropped (a 0.75x rescale after a crop): alpha is a ratio of
//     lengths in the same frame, so it must not change;
//   * H.264 at a low bitrate (300 kbit/s at 320x240, 15 fps);
//   * electronically stabilised (synth --stabilise: frames translated after
//     the exposure, so the blur stays and the motion between frames goes):
//     no alpha can be measured, and none may be printed;
//   * motion under 1 px per frame: nothing the method can measure;
//   * a display rotation in the container (phone clips): the same numbers;
//   * a variable frame rate: no alpha, and the verdict says why.
// One photo with real texture (opencv-doc's fruits.jpg, installed by
// scripts/setup.sh), alpha 0.36, a 22.8 px/frame pan (8.2 px of blur).
// Measured on the shipped weights: 0.350 (scaled and cropped), 0.355
// (300 kbit/s). Not in the set because it fails: at 150 kbit/s the blur
// reads short (0.307, interval 0.277-0.345, truth 0.36; docs/RESULTS.md).
#include "tests/video_support.h"
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "core/error.h"
#include "test_env.h"

namespace {

namespace fs = std::filesystem;

constexpr double kAlpha = 0.36;
const char* const kPhoto = "/usr/share/doc/opencv-doc/examples/data/fruits.jpg";

class RealFootage : public ::testing::Test {
 protected:
  void SetUp() override {
    raft_ = ss::test::official_raft_small_h5(&why_);
    if (raft_.empty()) GTEST_SKIP() << why_;
    ASSERT_TRUE(ss::test::file_exists(kPhoto)) << kPhoto << " is missing: run scripts/setup.sh";
    ASSERT_EQ(ss::test::run_command("ffmpeg -version >/dev/null 2>&1"), 0) << "ffmpeg is missing: run scripts/setup.sh";
    dir_ = ss::test::scratch_dir("real_footage");
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  // synth's clip (PNG folder) of the photo with the given pan and options.
  std::string synth(const std::string& name, double pan_x, double pan_y, const std::string& extra = "") {
    const std::string out = (dir_ / name).string();
    const std::string cmd = ss::test::cli_path() + " synth " + out + " --source " + kPhoto +
                            " --width 320 --height 240 --frames 6 --fps 15 --alpha " + std::to_string(kAlpha) +
                            " --pan-x " + std::to_string(pan_x) + " --pan-y " + std::to_string(pan_y) +
                            " --seed 3 --quiet " + extra;
    EXPECT_EQ(ss::test::run_command(cmd), 0) << cmd;
    return out;
  }
  std::string ffmpeg(const std::string& args) {
    const std::string cmd = "ffmpeg -loglevel error -y " + args;
    EXPECT_EQ(ss::test::run_command(cmd), 0) << cmd;
    return cmd;
  }
  struct Result {
    int rc = -1;
    nlohmann::json json;
    std::string err;  // what the command printed, stdout and stderr
  };
  // fps: "--fps 15" (the synth clip's rate), or "" for the container's.
  Result estimate(const std::string& input, const std::string& fps = "--fps 15") {
    const std::string js = (dir_ / "r.json").string(), err = (dir_ / "err.txt").string();
    fs::remove(js);
    Result r;
    r.rc = ss::test::run_command(ss::test::cli_path() + " estimate " + input + " " + fps + " --weights " + raft_ +
                                 " --quiet --json " + js + " >" + err + " 2>&1");  // a finding is on stdout
    std::ifstream e(err);
    std::stringstream s;
    s << e.rdbuf();
    r.err = s.str();
    if (fs::exists(js)) r.json = nlohmann::json::parse(std::ifstream(js));
    return r;
  }

  std::string raft_, why_;
  fs::path dir_;
};

TEST_F(RealFootage, ScaledAndCroppedKeepsAlpha) {
  const std::string base = synth("base", 22, 6);
  const std::string sc = (dir_ / "scaled").string();
  fs::create_directories(sc);
  ffmpeg("-i " + base + "/frame_%05d.png -vf crop=288:208:16:16,scale=216:156 " + sc + "/f_%03d.png");
  const Result r = estimate(sc);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(r.json["input"]["width"], 216);
  EXPECT_NEAR(r.json["alpha"].get<double>(), kAlpha, 0.02);
}

TEST_F(RealFootage, LowBitrateH264KeepsAlpha) {
  SS_REQUIRE_VIDEO();
  const std::string base = synth("base", 22, 6);
  const std::string mp4 = (dir_ / "low.mp4").string();
  ffmpeg("-framerate 15 -i " + base + "/frame_%05d.png -c:v libx264 -b:v 300k -pix_fmt yuv420p " + mp4);
  const Result r = estimate(mp4);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NEAR(r.json["alpha"].get<double>(), kAlpha, 0.02);
  EXPECT_EQ(r.json["frame_timing"]["constant"], true);
  // x264's B-frames: the frames the decoder flushes at the end come without a
  // time (OpenCV reports 0), so their pairs are not timed.
  EXPECT_GE(r.json["frame_timing"]["pairs_timed"].get<int>(), 3);
  EXPECT_LE(r.json["frame_timing"]["pairs_timed"].get<int>(), 5);
  EXPECT_NEAR(r.json["frame_timing"]["interval_ms"]["median"].get<double>(), 1000.0 / 15, 0.01);
  EXPECT_EQ(r.json["input"]["rotation_metadata_deg"], 0);

  // The same stream with a phone's 90 degree display rotation: frames are
  // measured as stored, so every number is the same, and the frame rate
  // now comes from the container.
  const std::string rot = (dir_ / "rotated.mp4").string();
  ffmpeg("-i " + mp4 + " -c copy -metadata:s:v:0 rotate=90 " + rot);
  const Result q = estimate(rot, "");
  ASSERT_EQ(q.rc, 0) << q.err;
  EXPECT_EQ(q.json["input"]["rotation_metadata_deg"], 90);
  EXPECT_EQ(q.json["input"]["width"], 320);
  EXPECT_EQ(q.json["alpha"], r.json["alpha"]);
  EXPECT_EQ(q.json["frames"], r.json["frames"]);
  EXPECT_EQ(q.json["fps_source"], "container");
  EXPECT_NEAR(q.json["fps"].get<double>(), 15, 1e-6);
  EXPECT_NEAR(q.json["input"]["container_fps"].get<double>(), 15, 1e-6);
}

// Variable frame rate: frames 0-3 1/15 s apart, the rest 2/15 s. alpha is a
// fraction of one interval, so there is none to give: the verdict says so
// (exit 6), names the pair, and the measuring stops there.
TEST_F(RealFootage, VariableFrameRateGivesNoAlpha) {
  const std::string base = synth("base", 22, 6);
  const std::string mp4 = (dir_ / "vfr.mp4").string();
  ffmpeg("-framerate 15 -i " + base + "/frame_%05d.png -vf \"setpts='(N+if(gte(N,3),N-3,0))/15/TB'\" -fps_mode vfr "
         "-video_track_timescale 90000 -c:v libx264 -bf 0 -crf 12 -pix_fmt yuv420p " + mp4);
  const Result r = estimate(mp4, "");
  EXPECT_EQ(r.rc, ss::exit_code(ss::ErrorKind::NoEstimate)) << r.err;
  EXPECT_NE(r.err.find("variable frame rate"), std::string::npos) << r.err;
  ASSERT_TRUE(fs::exists(dir_ / "r.json"));
  EXPECT_EQ(r.json["verdict"], "variable_frame_rate");
  EXPECT_TRUE(r.json["alpha"].is_null());
  EXPECT_EQ(r.json["frame_timing"]["constant"], false);
  // [the shortest pair before it, the pair that made the rate variable]
  EXPECT_LT(r.json["frame_timing"]["first_variable_pair"][0].get<int>(), 3);
  EXPECT_EQ(r.json["frame_timing"]["first_variable_pair"][1], 3);
  EXPECT_NEAR(r.json["frame_timing"]["interval_ms"]["max"].get<double>(), 2000.0 / 15, 0.01);
  EXPECT_EQ(r.json["frames"].size(), 3u);  // pairs 0-2; pair 3 stopped the run
}

// The blur of a 22.8 px pan is in every frame, the motion between frames is
// gone: the verdict is "blur and motion disagree", with its own exit code,
// and no alpha.
TEST_F(RealFootage, StabilisedClipIsBlurAndMotionDisagree) {
  const std::string stab = synth("stab", 22, 6, "--stabilise");
  const Result r = estimate(stab);
  EXPECT_EQ(r.rc, ss::exit_code(ss::ErrorKind::Inconsistent)) << r.err;
  EXPECT_NE(r.err.find("blur and motion disagree"), std::string::npos) << r.err;
  ASSERT_TRUE(fs::exists(dir_ / "r.json"));
  EXPECT_EQ(r.json["verdict"], "blur_motion_disagree");
  EXPECT_TRUE(r.json["alpha"].is_null());
  EXPECT_GE(r.json["frames_disagree"].get<int>(), 3);
  EXPECT_GT(r.json["directional_blur_px"].get<double>(), 4.0);  // 8.2 px of true blur
  EXPECT_LT(r.json["flow_at_blur_px"].get<double>(), 1.0);
}

TEST_F(RealFootage, MotionUnderOnePixelGivesNoAlpha) {
  const std::string slow = synth("slow", 0.6, 0.3);
  const Result r = estimate(slow);
  EXPECT_EQ(r.rc, ss::exit_code(ss::ErrorKind::NoEstimate)) << r.err;
  EXPECT_NE(r.err.find("flow<=1px"), std::string::npos) << r.err;
  ASSERT_TRUE(fs::exists(dir_ / "r.json"));
  EXPECT_EQ(r.json["verdict"], "too_little_motion");
  EXPECT_TRUE(r.json["alpha"].is_null());
  EXPECT_EQ(r.json["frames_disagree"], 0);
}

}  // namespace
