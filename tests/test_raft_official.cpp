// RAFT-small with the official checkpoint (../shared/weights/raft-small.pth)
// against PyTorch (weights-tools/raft_reference.py: torchvision raft_small with
// the same tensors) on real frames. Everything derived from the checkpoint is
// generated into the cache directory at test time, never committed.
//
// Reached on this machine (2 threads, AVX-512 build), per-pixel end-point
// difference to PyTorch: Sintel 0016->0017 1024x436, 12 iters: mean 1.3e-5 px,
// max 1.6e-4 px. FlyingChairs 11439 EPE vs GT: ours 0.882048 px, PyTorch
// 0.882047 px; alternate vs all-pairs there: mean 6.7e-6 px, max 8.8e-5 px.
// The bounds are the product requirements (Sintel mean <= 1e-4 px, max <=
// 1e-2 px; FlyingChairs EPE within 0.01 px of PyTorch's, which is 0.882 px).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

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
    std::string why;
    py_ = test::torch_python(&why);
    if (py_.empty()) GTEST_SKIP() << "no PyTorch reference: " << why;
    cache_ = test::cache_dir();
    h5_ = cache_ + "/raft-small.h5";
    if (!test::file_exists(h5_)) {
      const int rc = test::run_command(py_ + " " + test::source_dir() + "/weights-tools/convert.py " + pth_ + " " + h5_);
      ASSERT_EQ(rc, 0) << "weights-tools/convert.py failed on " << pth_;
    }
  }

  // PyTorch's flow for a pair, computed once into the cache.
  nn::Tensor torch_flow(const std::string& img1, const std::string& img2, const std::string& tag,
                        const std::string& gt = "") {
    const std::string out = cache_ + "/torch_raft-small_" + tag + ".flo";
    if (!test::file_exists(out)) {
      const std::string cmd = "nice -n 10 " + py_ + " " + test::source_dir() + "/weights-tools/raft_reference.py" +
                              " --checkpoint " + pth_ + " --img1 " + img1 + " --img2 " + img2 +
                              " --iters 12 --out " + out + (gt.empty() ? std::string() : " --gt " + gt);
      EXPECT_EQ(test::run_command(cmd), 0) << cmd;
    }
    return io::read_flo(out);
  }

  std::string shared_, pth_, py_, cache_, h5_;
};

}  // namespace

TEST_F(RaftOfficial, SintelFullResolutionMatchesPyTorch) {
  const std::string d = shared_ + "/data/raft-demo-frames/";
  const nn::Tensor ref = torch_flow(d + "frame_0016.png", d + "frame_0017.png", "sintel_0016_0017");  // (2,436,1024)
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
  const nn::Tensor ref = torch_flow(d + "11439_img1.ppm", d + "11439_img2.ppm", "chairs_11439", d + "11439_flow.flo");  // (2, 384, 512)
  const auto a = io::load_rgb(d + "11439_img1.ppm"), b = io::load_rgb(d + "11439_img2.ppm");
  models::Raft model(nn::WeightStore::load(h5_));
  model.options().corr = CorrMode::AllPairs;
  const nn::Tensor ours = model.flow(a, b);  // (2, 384, 512)
  const double epe_ours = epe(ours, gt).mean, epe_torch = epe(ref, gt).mean;
  std::cout << "[raft-small official, FlyingChairs 11439] EPE ours " << epe_ours << " px, PyTorch " << epe_torch
            << " px\n";
  RecordProperty("epe_ours", std::to_string(epe_ours));
  RecordProperty("epe_torch", std::to_string(epe_torch));
  EXPECT_NEAR(epe_torch, 0.882, 0.005) << "the PyTorch reference itself moved";
  EXPECT_NEAR(epe_ours, epe_torch, 0.01);

  // Alternate correlation on real features: the same flow.
  model.options().corr = CorrMode::Alternate;
  const nn::Tensor alt = model.flow(a, b);  // (2, 384, 512)
  const Epe e = epe(alt, ours);
  std::cout << "[raft-small official, FlyingChairs 11439] alternate vs all-pairs: mean " << e.mean << " px, max "
            << e.max << " px\n";
  EXPECT_LE(e.mean, 1e-4);
}
