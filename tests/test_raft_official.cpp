// RAFT-small with the official checkpoint (../shared/weights/raft-small.pth)
// against PyTorch (weights-tools/raft_reference.py: torchvision raft_small with
// the same tensors) on real frames. Everything derived from the checkpoint is
// generated into the cache directory at test time, never committed.
//
// Reached on this machine (2 threads, AVX-512 build), per-pixel end-point
// difference to PyTorch: Sintel 0016->0017 1024x436, 12 iters: mean 1.3e-5 px,
// max 1.6e-4 px. FlyingChairs 11439 EPE vs GT: ours 0.882048 px, PyTorch
// 0.882047 px; alternate vs all-pairs there: mean 6.7e-6 px, max 8.8e-5 px.
// The Sintel bounds are the product requirements (mean <= 1e-4 px, max <=
// 1e-2 px). FlyingChairs asserts what README.md's table claims: our EPE
// within 1e-5 px of PyTorch's (measured on an AVX2 machine, 2 threads: ours
// 0.882047902, PyTorch 0.882047377, difference 5.3e-7 px, per pixel
// |ours - torch| mean 9.5e-6 px; on the scalar path (SHUTTERSCOPE_ISA=scalar)
// 0.882048051, difference 6.7e-7 px, per pixel mean 1.03e-5 px), and
// PyTorch's own EPE within 1e-4 px of 0.882047.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "core/error.h"
#include "estimator/input/io.h"
#include "models/raft.h"
#include "tests/golden.h"
#include "tests/test_env.h"

using namespace ss;
using models::CorrMode;

namespace {

// Per-pixel end-point difference |a(x) - b(x)|.
struct Epe {
  double mean = 0, max = 0;
};
Epe epe(const nn::Tensor& a, const nn::Tensor& b) {
  Epe e;
  if (a.shape() != b.shape()) return {INFINITY, INFINITY};
  for (int y = 0; y < a.h(); ++y)
    for (int x = 0; x < a.w(); ++x) {
      const double d = std::hypot(double(a.at(0, y, x)) - b.at(0, y, x), double(a.at(1, y, x)) - b.at(1, y, x));
      e.mean += d;
      e.max = std::max(e.max, d);
    }
  e.mean /= double(a.plane());
  return e;
}

class RaftOfficial : public ::testing::Test {
 protected:
  void SetUp() override {
    shared_ = test::shared_dir();
    if (shared_.empty()) GTEST_SKIP() << "../shared is absent (set SHUTTERSCOPE_SHARED)";
    pth_ = shared_ + "/weights/raft-small.pth";
    if (!test::file_exists(pth_)) GTEST_SKIP() << pth_ << " is absent";
    for (const char* rel : {"raft-demo-frames/frame_0016.png", "raft-demo-frames/frame_0017.png",
                            "flyingchairs/11439_img1.ppm", "flyingchairs/11439_img2.ppm", "flyingchairs/11439_flow.flo"})
      if (!test::file_exists(shared_ + "/data/" + rel)) GTEST_SKIP() << shared_ << "/data/" << rel << " is absent";
    std::string why;
    py_ = test::torch_python(&why);
    if (py_.empty()) GTEST_SKIP() << "no PyTorch reference: " << why;
    cache_ = test::cache_dir();
    // Hash-checked against ../shared/weights/SHA256SUMS, reconverted when the
    // cached file is not what converting it records (tests/test_env.h).
    h5_ = test::official_raft_small_h5(&why);
    ASSERT_FALSE(h5_.empty()) << why;
    pth_sha_ = test::sha256_file(pth_);
    versions_ = test::torch_versions(py_);
    ASSERT_FALSE(versions_.empty()) << py_ << " cannot report its torch/torchvision/numpy/PIL versions";
  }

  // The input frames are the published ones (../shared/data/SHA256SUMS):
  // absent is skipped in SetUp, different is a failure.
  std::string data_sha(const std::string& rel) {
    const std::string want = test::published_sha256(shared_ + "/data/SHA256SUMS", rel);
    const std::string got = test::sha256_file(shared_ + "/data/" + rel);
    EXPECT_FALSE(want.empty()) << "../shared/data/SHA256SUMS has no entry for " << rel;
    EXPECT_EQ(got, want) << "../shared/data/" << rel << " is not the published file";
    return got;
  }

  // PyTorch's flow for a pair, computed once into the cache. The cache entry
  // is named after a hash of everything the flow depends on: both frames'
  // sha256, the checkpoint's, the reference script and the modules it
  // imports, the iterations and the torch/torchvision/numpy/PIL/python
  // versions (the manifest is written beside it as .key); a change of any
  // gives a new entry. The .flo's own sha256, recorded when it was made, is
  // checked on every reuse. (--gt only adds an EPE to the script's log, not to
  // the flow, so it is not part of the key.)
  nn::Tensor torch_flow(const std::string& rel1, const std::string& rel2, const std::string& tag,
                        const std::string& gt = "") {
    const std::string tools = test::source_dir() + "/weights-tools/";
    std::string manifest = "raft_reference flow cache v1\n";
    manifest += "img1 " + data_sha(rel1) + " " + rel1 + "\n";
    manifest += "img2 " + data_sha(rel2) + " " + rel2 + "\n";
    manifest += "checkpoint " + pth_sha_ + "\n";
    for (const char* s : {"raft_reference.py", "convert.py", "torch_reader.py"})
      manifest += std::string(s) + " " + test::sha256_file(tools + s) + "\n";
    manifest += "iters 12\n" + versions_ + "\n";
    const std::string key_file = cache_ + "/torch_raft-small_" + tag + ".key.tmp" + std::to_string(::getpid());
    std::ofstream(key_file) << manifest;
    const std::string key = test::sha256_file(key_file);
    std::remove(key_file.c_str());
    EXPECT_EQ(key.size(), 64u);
    const std::string out = cache_ + "/torch_raft-small_" + tag + "_" + key.substr(0, 16) + ".flo";
    const std::string recorded = ss::test::read_file(out + ".sha256");
    const bool reuse = test::file_exists(out) && ss::test::read_file(out + ".key") == manifest && recorded.size() >= 64 &&
                       recorded.substr(0, 64) == test::sha256_file(out);
    if (!reuse) {
      const std::string d = shared_ + "/data/";
      const std::string cmd = "nice -n 10 " + py_ + " " + test::shell_quote(tools + "raft_reference.py") +
                              " --checkpoint " + test::shell_quote(pth_) + " --img1 " + test::shell_quote(d + rel1) +
                              " --img2 " + test::shell_quote(d + rel2) + " --iters 12 --out " + test::shell_quote(out) +
                              (gt.empty() ? std::string() : " --gt " + test::shell_quote(d + gt));
      const int rc = test::run_command(cmd);
      EXPECT_EQ(rc, 0) << cmd;
      if (rc == 0) {
        std::ofstream(out + ".key") << manifest;
        std::ofstream(out + ".sha256") << test::sha256_file(out) << "\n";
      }
    }
    return io::read_flo(out);
  }


  std::string shared_, pth_, py_, cache_, h5_, pth_sha_, versions_;
};

}  // namespace

TEST_F(RaftOfficial, SintelFullResolutionMatchesPyTorch) {
  const std::string d = shared_ + "/data/raft-demo-frames/";
  const nn::Tensor ref =
      torch_flow("raft-demo-frames/frame_0016.png", "raft-demo-frames/frame_0017.png", "sintel_0016_0017");  // (2,436,1024)
  auto model = models::load_flow_model(h5_);
  model->options().iterations = 12;
  const nn::Tensor ours = model->flow(io::load_rgb(d + "frame_0016.png"), io::load_rgb(d + "frame_0017.png"));  // (2, 436, 1024)
  ASSERT_EQ(ours.shape(), (nn::Shape{2, 436, 1024}));
  const Epe e = epe(ours, ref);
  std::cout << "[raft-small official, Sintel 0016->0017 1024x436, 12 iters] |ours - torch| mean " << e.mean
            << " px, max " << e.max << " px\n";
  RecordProperty("mean_abs_px", std::to_string(e.mean));
  RecordProperty("max_abs_px", std::to_string(e.max));
  EXPECT_LE(e.mean, 1e-4);
  EXPECT_LE(e.max, 1e-2);
}

TEST_F(RaftOfficial, FlyingChairsEpeEqualsPyTorch) {
  const std::string d = shared_ + "/data/flyingchairs/";
  const nn::Tensor gt = io::read_flo(d + "11439_flow.flo");  // (2, 384, 512)
  data_sha("flyingchairs/11439_flow.flo");
  const nn::Tensor ref = torch_flow("flyingchairs/11439_img1.ppm", "flyingchairs/11439_img2.ppm", "chairs_11439",
                                    "flyingchairs/11439_flow.flo");  // (2, 384, 512)
  const auto a = io::load_rgb(d + "11439_img1.ppm"), b = io::load_rgb(d + "11439_img2.ppm");
  models::Raft model(nn::WeightStore::load(h5_));
  model.options().corr = CorrMode::AllPairs;
  const nn::Tensor ours = model.flow(a, b);  // (2, 384, 512)
  const double epe_ours = epe(ours, gt).mean, epe_torch = epe(ref, gt).mean;
  const Epe diff = epe(ours, ref);  // per pixel |ours - torch|
  std::cout.precision(9);
  std::cout << "[raft-small official, FlyingChairs 11439] EPE ours " << epe_ours << " px, PyTorch " << epe_torch
            << " px, |ours - torch| " << std::fabs(epe_ours - epe_torch) << " px; per pixel |ours - torch| mean "
            << diff.mean << " px, max " << diff.max << " px\n";
  RecordProperty("epe_ours", std::to_string(epe_ours));
  RecordProperty("epe_torch", std::to_string(epe_torch));
  EXPECT_NEAR(epe_torch, 0.882047, 1e-4) << "the PyTorch reference itself moved";
  // What README.md's table claims (0.882048 vs 0.882047 px): the two EPEs
  // agree to 1e-5 px. By the triangle inequality |EPE_ours - EPE_torch| is at
  // most the mean per-pixel |ours - torch| (about 1e-5 px here, held to
  // Sintel's 1e-4 px just below), and in practice it is far smaller: 1e-5 px
  // is 15-19x the difference measured on the AVX2 and scalar paths (header).
  EXPECT_LE(std::fabs(epe_ours - epe_torch), 1e-5);
  EXPECT_LE(diff.mean, 1e-4);

  // Alternate correlation on real features: the same flow.
  model.options().corr = CorrMode::Alternate;
  const nn::Tensor alt = model.flow(a, b);  // (2, 384, 512)
  const Epe e = epe(alt, ours);
  std::cout << "[raft-small official, FlyingChairs 11439] alternate vs all-pairs: mean " << e.mean << " px, max "
            << e.max << " px\n";
  EXPECT_LE(e.mean, 1e-4);
}

// The audit trace (`flow --trace`) on FlyingChairs 11439 with the official
// weights, compared with PyTorch tensor by tensor by
// weights-tools/compare_trace.py (torchvision with forward hooks on the same
// module names); then the same trace with one tensor perturbed must be
// named as the first and only divergence, so the comparison can fail.
TEST_F(RaftOfficial, TraceAgreesWithPyTorchAndNamesAPerturbedTensor) {
  const std::string dir = test::scratch_dir("raft_trace");
  const std::string d = shared_ + "/data/flyingchairs/";
  const std::string trace = dir + "/trace.h5", flo = dir + "/flow.flo";
  const test::CliRun r = test::run_cli("flow " + test::shell_quote(d + "11439_img1.ppm") + " " +
                                           test::shell_quote(d + "11439_img2.ppm") + " -o " + test::shell_quote(flo) +
                                           " --weights " + test::shell_quote(h5_) + " --trace " + test::shell_quote(trace),
                                       dir, "OMP_NUM_THREADS=2");
  ASSERT_EQ(r.rc, 0) << r.err;
  ASSERT_TRUE(test::file_exists(trace));
  const std::string compare = "nice -n 10 " + py_ + " " + test::shell_quote(test::source_dir() + "/weights-tools/compare_trace.py");
  const auto run_compare = [&](const std::string& file, const std::string& log) {
    return test::run_command(compare + " " + test::shell_quote(file) + " > " + test::shell_quote(log) + " 2>&1");
  };
  const int rc = run_compare(trace, dir + "/good.txt");
  const std::string good = test::read_file(dir + "/good.txt");
  std::cout << good.substr(good.rfind("compared "));
  ASSERT_EQ(rc, 0) << good;
  EXPECT_NE(good.find("agree"), std::string::npos) << good;
  // Every layer is there: the three encoder runs' layers, 12 iterations of
  // the update block's, the heads.
  for (const char* name : {"fnet.layer1.0.conv1[0] ", "fnet.layer3.1[1] ", "cnet.conv2 ", "iter11_corr ",
                           "iter0_update_block.gru.convq ", "iter11_update_block.flow_head.conv1 ", "flow "})
    EXPECT_NE(good.find(name), std::string::npos) << "the comparison has no row for " << name << "\n" << good;

  // Edited in place: a trace of this pair is 445 MB.
  const std::string& perturbed = trace;
  const std::string victim = "iter3_update_block.encoder.convf2";
  const std::string edit = py_ + " -c " +
                           test::shell_quote("import h5py, sys\n"
                                             "with h5py.File(sys.argv[1], 'r+') as f:\n"
                                             "    d = f[sys.argv[2]]; a = d[()]\n"
                                             "    a.flat[a.size // 2] += 0.01 * float(abs(a).max()) + 0.5\n"
                                             "    d[...] = a\n") +
                           " " + test::shell_quote(perturbed) + " " + victim;
  ASSERT_EQ(test::run_command(edit), 0) << edit;
  EXPECT_EQ(run_compare(perturbed, dir + "/bad.txt"), 1);
  const std::string bad = test::read_file(dir + "/bad.txt");
  EXPECT_NE(bad.find("first divergence: " + victim + " "), std::string::npos) << bad;
  EXPECT_NE(bad.find("; 1 tensors diverge"), std::string::npos) << bad;
  std::filesystem::remove_all(dir);
}
