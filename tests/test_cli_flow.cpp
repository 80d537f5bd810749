// `shutterscope flow` as a user runs it: the built executable on bad inputs
// (exit code, one line on stderr, nothing written) and on a good pair.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <vector>

#include "core/error.h"
#include "estimator/input/io.h"
#include "nn/hdf5_util.h"
#include "tests/golden.h"
#include "tests/test_env.h"

using namespace ss;
namespace fs = std::filesystem;

namespace {

using test::CliRun;


class CliFlow : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratch_dir("cli_flow");
    const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
    img1_ = (dir_ / "a.png").string();
    img2_ = (dir_ / "b.png").string();
    io::save_rgb(g.get("image1").rgb(), img1_);
    io::save_rgb(g.get("image2").rgb(), img2_);
    weights_ = test::fixture_dir() + "/raft_small_random_weights.h5";
    out_ = (dir_ / "out.flo").string();
    png_ = (dir_ / "out.png").string();
  }
  void TearDown() override { fs::remove_all(dir_); }

  CliRun run(const std::string& args) { return test::run_cli("flow " + args, dir_.string(), "OMP_NUM_THREADS=2"); }

  // A bad run: the documented exit code, exactly one stderr line naming the
  // problem, and no output (nor a temporary) left in the folder.
  void expect_failure(const std::string& args, ErrorKind kind, const std::string& needle) {
    const std::set<std::string> before = listing();
    const CliRun r = run(args);
    EXPECT_EQ(r.rc, exit_code(kind)) << args << "\nstderr: " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_EQ(r.err.rfind("shutterscope: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << "stderr: " << r.err;
    EXPECT_EQ(listing(), before) << "a failed run left files behind";
  }

  std::set<std::string> listing() const { return test::file_names_in(dir_.string()); }

  std::string write_image(const std::string& name, int w, int h) {
    ss::RgbImage im;
    im.width = w;
    im.height = h;
    im.rgb.assign(std::size_t(w) * h * 3, 90);
    const std::string p = (dir_ / name).string();
    io::save_rgb(im, p);
    return p;
  }

  // A well-formed shutterscope weight file that is not RAFT's.
  std::string write_foreign_weights() {
    const std::string p = (dir_ / "blurnet.h5").string();
    hid_t f = H5Fcreate(p.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    hid_t space = H5Screate(H5S_SCALAR);
    const auto str_attr = [&](const char* k, const char* v) {
      hid_t t = H5Tcopy(H5T_C_S1);
      H5Tset_size(t, std::strlen(v));
      hid_t a = H5Acreate2(f, k, t, space, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(a, t, v);
      H5Aclose(a);
      H5Tclose(t);
    };
    str_attr("format", "shutterscope-weights");
    str_attr("model", "blurnet");
    str_attr("variant", "gong2017");
    const long long one = 1;
    hid_t a = H5Acreate2(f, "format_version", H5T_NATIVE_LLONG, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_LLONG, &one);
    H5Aclose(a);
    H5Sclose(space);
    H5Fclose(f);
    return p;
  }

  fs::path dir_;
  std::string img1_, img2_, weights_, out_, png_;
};

}  // namespace

TEST_F(CliFlow, GoodRunWritesFloAndPngMatchingTorch) {
  const CliRun r = run(img1_ + " " + img2_ + " -o " + out_ + " --png " + png_ + " --weights " + weights_ +
                       " --iters 4 --corr all-pairs --threads 2");
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.out.find("raft-small 131x125, 4 iterations"), std::string::npos) << r.out;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  const nn::Tensor flow = io::read_flo(out_);  // (2, 125, 131)
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  // PNG round trip of the inputs is lossless, so this is the golden flow.
  const test::Diff d = test::compare(flow, g.get("flow").tensor());
  EXPECT_LE(d.max_abs, 1e-4) << "mean " << d.mean_abs;
  const ss::RgbImage viz = io::load_rgb(png_);
  EXPECT_EQ(viz.width, 131);
  EXPECT_EQ(viz.height, 125);
  EXPECT_EQ(listing(), (std::set<std::string>{"a.png", "b.png", "out.flo", "out.png"}));
}

// The audit switches reach the model: scalar reference kernels with the
// alternate correlation give the same golden flow, and --profile adds the
// per-stage table on stderr without touching stdout's one line.
TEST_F(CliFlow, ReferenceAlternateAndProfileGiveTheSameFlow) {
  const CliRun r = run(img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ +
                       " --iters 4 --corr alternate --reference --profile --threads 1");
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  for (const char* stage : {"encoders", "corr build", "lookups", "update", "upsample"})
    EXPECT_NE(r.err.find(stage), std::string::npos) << "profile table lacks " << stage << ":\n" << r.err;
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  const test::Diff d = test::compare(io::read_flo(out_), g.get("flow").tensor());
  EXPECT_LE(d.max_abs, 1e-4) << "mean " << d.mean_abs;
}

TEST_F(CliFlow, MissingWeightFile) {
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --png " + png_ + " --weights " + (dir_ / "nope.h5").string(),
                 ErrorKind::InputMissing, "nope.h5");
}

TEST_F(CliFlow, CorruptWeightFile) {
  const std::string w = (dir_ / "corrupt.h5").string();
  std::ofstream(w) << "this is not HDF5";
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + w, ErrorKind::BadWeights, "corrupt.h5");
}

TEST_F(CliFlow, TruncatedWeightFile) {
  const std::string w = (dir_ / "trunc.h5").string();
  {
    std::ifstream in(weights_, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(w, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + w, ErrorKind::BadWeights, "trunc.h5");
}

TEST_F(CliFlow, WeightsForAnotherModel) {
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + write_foreign_weights(), ErrorKind::BadWeights,
                 "expected 'raft'");
}

TEST_F(CliFlow, ImagesOfDifferentSizes) {
  const std::string c = write_image("c.png", 130, 125);
  expect_failure(img1_ + " " + c + " -o " + out_ + " --weights " + weights_, ErrorKind::BadInput, "differ in size");
}

TEST_F(CliFlow, UnreadableAndMissingImages) {
  const std::string bad = (dir_ / "bad.png").string();
  std::ofstream(bad) << "not a png";
  expect_failure(img1_ + " " + bad + " -o " + out_ + " --weights " + weights_, ErrorKind::BadInput, "bad.png");
  expect_failure((dir_ / "absent.png").string() + " " + img2_ + " -o " + out_ + " --weights " + weights_,
                 ErrorKind::InputMissing, "absent.png");
}

TEST_F(CliFlow, ImagesBelowSixteenPixels) {
  const std::string s1 = write_image("s1.png", 15, 64), s2 = write_image("s2.png", 15, 64);
  expect_failure(s1 + " " + s2 + " -o " + out_ + " --weights " + weights_, ErrorKind::BadInput, "at least 16 px");
  const std::string t1 = write_image("t1.png", 64, 8), t2 = write_image("t2.png", 64, 8);
  expect_failure(t1 + " " + t2 + " -o " + out_ + " --weights " + weights_, ErrorKind::BadInput, "at least 16 px");
  // The catalogue's 1x1 and 7x7 frames (issue 15).
  for (int side : {1, 7}) {
    const std::string n = std::to_string(side);
    const std::string u1 = write_image("u1_" + n + ".png", side, side), u2 = write_image("u2_" + n + ".png", side, side);
    expect_failure(u1 + " " + u2 + " -o " + out_ + " --weights " + weights_, ErrorKind::BadInput,
                   "images are " + n + "x" + n + ", RAFT needs at least 16 px");
  }
}

TEST_F(CliFlow, UnwritableOutputAndBadOptions) {
  expect_failure(img1_ + " " + img2_ + " -o " + (dir_ / "no_such_dir" / "x.flo").string() + " --weights " + weights_,
                 ErrorKind::OutputFailed, "does not exist");
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ + " --corr sideways", ErrorKind::Usage,
                 "sideways");
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ + " --iters 0", ErrorKind::Usage,
                 "iters");
  expect_failure(img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ + " --corr-budget 0",
                 ErrorKind::Usage, "corr-budget");
}

// --corr auto with a budget below this pair's pyramid switches to the
// alternate lookup: the same golden flow, and the profile shows no volume
// build FLOPs (corr build is only the pooling of fmap2 then).
TEST_F(CliFlow, CorrBudgetSwitchesAutoToAlternate) {
  const CliRun r = run(img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ +
                       " --iters 4 --corr auto --corr-budget 0.001 --profile --threads 1");
  ASSERT_EQ(r.rc, 0) << r.err;
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  EXPECT_LE(test::compare(io::read_flo(out_), g.get("flow").tensor()).max_abs, 1e-4);
  // A profile row "<stage>  <ms>  <share>%  <GFLOP/s>  <% peak>  <calls>",
  // as its columns after the stage name (empty when the stage is missing).
  const auto columns = [&](const std::string& stage) {
    std::vector<std::string> cols;
    const std::size_t at = r.err.find("\n" + stage + " ");
    if (at == std::string::npos) return cols;
    std::istringstream line(r.err.substr(at + 1 + stage.size(), r.err.find('\n', at + 1) - at - 1 - stage.size()));
    for (std::string c; line >> c;) cols.push_back(c);
    return cols;
  };
  const auto corr = columns("corr build");
  ASSERT_GE(corr.size(), 3u) << r.err;
  EXPECT_EQ(corr[2], "0.0") << r.err;  // GFLOP/s: no volume is built
  // The update stage has FLOPs, so its "% peak" (of the measured FMA peak of
  // the threads in use) is a positive percentage. It counts direct-convolution
  // FLOPs while its 3x3 layers run as Winograd F(2,3), which does 4/9 of the
  // multiplies, so the physical ceiling is 9/4 of the peak, not 100%: CI saw
  // 101% on a quiet machine.
  const auto update = columns("update");
  ASSERT_GE(update.size(), 4u) << r.err;
  const std::string& pct = update[3];
  EXPECT_EQ(pct.back(), '%') << r.err;
  const double v = std::atof(pct.c_str());
  EXPECT_GT(v, 0.0) << r.err;
  EXPECT_LE(v, 100.0 * 9.0 / 4.0) << r.err;
}

// `--trace`: the trace holds the run's tensors under the golden files' names
// with the values PyTorch computed (the committed fixture), its attributes
// say what ran (the weights' sha256, the settings, a kernel per tensor, the
// execution order), and the flow is the same bytes as without it.
TEST_F(CliFlow, TraceHoldsTheTorchTensorsAndLeavesTheFlowUnchanged) {
  const std::string args = img1_ + " " + img2_ + " --weights " + weights_ + " --iters 4 --corr all-pairs --threads 2";
  const std::string plain = (dir_ / "plain.flo").string(), trace = (dir_ / "trace.h5").string();
  ASSERT_EQ(run(args + " -o " + plain).rc, 0);
  const CliRun r = run(args + " -o " + out_ + " --trace " + trace);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(test::read_file(out_), test::read_file(plain)) << "--trace changed the flow";
  EXPECT_EQ(listing(), (std::set<std::string>{"a.png", "b.png", "plain.flo", "out.flo", "trace.h5"}));

  const test::GoldenFile t = test::GoldenFile::load(trace);
  const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_small_random_golden.h5");
  EXPECT_EQ(t.attr("format"), "shutterscope-trace");
  EXPECT_EQ(t.attr("model"), "raft-small");
  EXPECT_EQ(t.attr("weights_sha256"), test::sha256_file(weights_));
  EXPECT_EQ(t.attr_int("iters"), 4);
  EXPECT_EQ(t.attr("corr"), "all-pairs");
  EXPECT_EQ(t.attr_int("threads"), 2);
  EXPECT_EQ(t.get("image1").u8, g.get("image1").u8);
  int compared = 0;
  for (const std::string& n : g.names()) {
    if (n == "image1" || n == "image2" || n == "warm_init" || n == "flow_warm") continue;
    ASSERT_TRUE(t.has(n)) << "the trace lacks " << n;
    const test::Diff d = test::compare(t.get(n).tensor(), g.get(n).tensor());
    EXPECT_LE(d.max_abs, 1e-5 * std::max(1.0, d.ref_max)) << n;  // test_raft_golden's bound for RAFT-small
    ++compared;
  }
  EXPECT_GE(compared, 4 * 6);
  // Layer outputs by module name, as many as the fixture run has layers:
  // 3 + 6 x 4 + 1 per encoder run (stem, each block's layers, projected skip
  // and output, head; blocks 0 of layers 2 and 3 have a projection).
  int fnet0 = 0;
  for (const std::string& n : t.names()) fnet0 += n.rfind("fnet.", 0) == 0 && n.size() > 3 && n.substr(n.size() - 3) == "[0]";
  EXPECT_EQ(fnet0, 1 + 6 * 4 + 2 + 1);
  // Per-dataset attributes: execution order and the kernel that ran.
  const auto dattrs = [&](const std::string& name) {
    hid_t f = H5Fopen(trace.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    hid_t d = H5Dopen2(f, name.c_str(), H5P_DEFAULT);
    auto a = nn::h5::read_attrs(d);
    H5Dclose(d);
    H5Fclose(f);
    return a;
  };
  const auto idx = [&](const std::string& n) { return std::stol(dattrs(n).at("index")); };
  EXPECT_EQ(idx("image1_normalised"), 0);
  EXPECT_LT(idx("fnet.conv1[0]"), idx("fnet.conv1[1]"));
  EXPECT_LT(idx("fmap1"), idx("iter0_corr"));
  EXPECT_LT(idx("iter0_update_block.gru.convz"), idx("iter0_net"));
  EXPECT_EQ(idx("flow"), t.attr_int("datasets") - 1);
  const auto convz = dattrs("iter0_update_block.gru.convz");
  EXPECT_EQ(convz.at("activation"), "sigmoid");
  EXPECT_EQ(convz.at("kernel").rfind("conv2d ", 0), 0u) << convz.at("kernel");
  EXPECT_NE(convz.at("kernel").find(t.attr("isa")), std::string::npos) << convz.at("kernel");
}

// A trace that cannot be written fails before any compute, with the
// output-file exit code, and leaves neither the flow nor a partial trace.
TEST_F(CliFlow, TraceToABadPathWritesNothing) {
  const std::string args = img1_ + " " + img2_ + " -o " + out_ + " --weights " + weights_ + " --iters 1";
  expect_failure(args + " --trace " + (dir_ / "no_such_dir" / "t.h5").string(), ErrorKind::OutputFailed,
                 "output directory does not exist");
  fs::create_directory(dir_ / "adir");
  expect_failure(args + " --trace " + (dir_ / "adir").string(), ErrorKind::OutputFailed, "is a directory");
}
