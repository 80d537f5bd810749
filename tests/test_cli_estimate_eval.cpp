// `shutterscope eval` and `synth` through the built executable: bad input and
// bad output give one line and their exit code; a tiny dataset runs end to end.
#include "tests/video_support.h"
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "tests/test_env.h"

using namespace ss;
namespace fs = std::filesystem;

namespace {

struct Res {
  int rc;
  std::string out, err;
};

Res run(const std::string& args) {
  const fs::path d = fs::path(test::cache_dir()) / "cli_eval_test";
  fs::create_directories(d);
  const std::string o = (d / "o.txt").string(), e = (d / "e.txt").string();
  Res r;
  r.rc = test::run_command(test::cli_path() + " " + args + " >" + o + " 2>" + e);
  std::stringstream so, se;
  so << std::ifstream(o).rdbuf();
  se << std::ifstream(e).rdbuf();
  r.out = so.str();
  r.err = se.str();
  return r;
}

int lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

fs::path dir(const std::string& name) {
  const fs::path d = fs::path(test::cache_dir()) / "cli_eval_test" / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

const std::string kNets = " --weights " + test::fixture_dir() + "/raft_small_random_weights.h5 --blur-weights " +
                          test::fixture_dir() + "/blurnet_random_weights.h5 ";

}  // namespace

TEST(CliEval, MissingAndEmptyDatasets) {
  Res r = run("eval /nonexistent/dataset" + kNets);
  EXPECT_EQ(r.rc, exit_code(ErrorKind::InputMissing)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  r = run("eval " + dir("empty").string() + kNets);
  EXPECT_EQ(r.rc, exit_code(ErrorKind::BadInput)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("no clips"), std::string::npos) << r.err;
}

TEST(CliEval, SynthBadArgumentsAndUnwritableOutput) {
  Res r = run("synth " + dir("s").string() + "/c --alpha 1.5");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::Usage)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  r = run("synth /nonexistent/dir/clip --frames 2 --width 32 --height 32");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  // A folder that is not a synth clip is never overwritten.
  const fs::path keep = dir("keep");
  std::ofstream(keep / "precious.txt") << "x";
  r = run("synth " + keep.string() + " --frames 2 --width 32 --height 32");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_TRUE(fs::exists(keep / "precious.txt"));
}

TEST(CliEval, TinyDatasetWithTheBlurOracleGivesTheTable) {
  SS_REQUIRE_VIDEO();  // one of its clips is an .mkv
  // The oracle gives exact blur, and the random-weight RAFT some flow: this
  // checks the plumbing (discovery, grid, CSV, cache), not accuracy.
  const fs::path d = dir("tiny");
  ASSERT_EQ(run("synth " + (d / "a").string() + " --frames 3 --width 64 --height 48 --alpha 0.24 --pan-x 12 --quiet").rc, 0);
  ASSERT_EQ(run("synth " + (d / "b.mkv").string() + " --frames 3 --width 64 --height 48 --alpha 0.12 --pan-x 12 --quiet").rc, 0);
  const fs::path csv = d / "table.csv";
  Res r = run("eval " + d.string() + kNets + "--blur-oracle --quiet --patch-grid 10,20 --angle-grid 5 --csv " +
              csv.string() + " --cache " + (d / "cache").string());
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.out.find("a=0.120"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("D=20 phi=5"), std::string::npos) << r.out;
  std::stringstream s;
  s << std::ifstream(csv).rdbuf();
  EXPECT_EQ(lines(s.str()), 3) << s.str();  // header + 2 grid rows
  EXPECT_EQ(std::distance(fs::directory_iterator(d / "cache"), fs::directory_iterator()), 2);
  // The rerun reads the cache and prints the same table.
  const Res again = run("eval " + d.string() + kNets + "--blur-oracle --quiet --patch-grid 10,20 --angle-grid 5 --cache " +
                        (d / "cache").string());
  ASSERT_EQ(again.rc, 0) << again.err;
  EXPECT_EQ(again.out, r.out);
}
