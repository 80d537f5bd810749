// The blur-length model (models/blurlength.h) against its PyTorch twin
// (weights-tools/blurlength/make_fixtures.py on the shipped weights), tensor
// by tensor; the oriented-patch kernel against an analytic ground truth and
// its reference; the weight checks; and the flow-guided field's contract.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <random>

#include "core/error.h"
#include "estimator/method/flow_guided.h"
#include "golden.h"
#include "kernels/kernel_path.h"
#include "kernels/resample_along.h"
#include "models/blurlength.h"
#include "nn/weights.h"
#include "test_env.h"

namespace {

namespace fs = std::filesystem;
using ss::models::BlurLength;

std::string shipped_weights() { return ss::test::source_dir() + "/weights/blurlength.h5"; }

// Parity with PyTorch for the shipped weights, and for seeded-random
// weights of every variant (so a variant that is not shipped stays exact).
class BlurLengthGolden : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    std::string why;
    const std::string py = ss::test::torch_python(&why);
    if (py.empty()) GTEST_SKIP() << "no PyTorch reference: " << why;
    dir_ = ss::test::scratch_dir("blurlength");
    const std::string tool = py + " " + ss::test::source_dir() + "/weights-tools/blurlength/make_fixtures.py ";
    weights_ = shipped_weights();
    if (GetParam() != "shipped") {
      weights_ = (dir_ / "random.h5").string();
      ASSERT_EQ(ss::test::run_command(tool + "--random " + GetParam() + " " + weights_), 0);
    }
    const std::string out = (dir_ / "golden.h5").string();
    ASSERT_EQ(ss::test::run_command(tool + weights_ + " " + out), 0);
    g_ = ss::test::GoldenFile::load(out);
    across_ = BlurLength::across_of(ss::nn::WeightStore::load(weights_).attr("variant"));
    ASSERT_GT(across_, 0);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // The sample geometry as both sides compute it: double from the stored floats.
  struct Geometry {
    std::vector<double> cx, cy, c, s;
    ss::kernels::OrientedPatches p;
  };
  Geometry geometry() const {
    Geometry g;
    const auto& cx = g_.get("cx").f32;
    const auto& cy = g_.get("cy").f32;
    const auto& th = g_.get("theta").f32;
    for (size_t i = 0; i < cx.size(); ++i) {
      g.cx.push_back(cx[i]);
      g.cy.push_back(cy[i]);
      g.c.push_back(std::cos(double(th[i])));
      g.s.push_back(std::sin(double(th[i])));
    }
    g.p.n = int(cx.size());
    g.p.across = across_;
    g.p.along = BlurLength::kAlong;
    g.p.cx = g.cx.data();
    g.p.cy = g.cy.data();
    g.p.cos_t = g.c.data();
    g.p.sin_t = g.s.data();
    return g;
  }

  fs::path dir_;
  std::string weights_;
  int across_ = 0;
  ss::test::GoldenFile g_;
};

double max_abs_diff(const float* a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < b.size(); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

TEST_P(BlurLengthGolden, GreyAndOrientedPatchesMatchNumpy) {
  const ss::RgbImage img = g_.get("rgb").rgb();
  const ss::nn::Tensor grey = ss::models::grey_of(img);  // (1,100,120)
  EXPECT_LT(max_abs_diff(grey.data(), g_.get("grey").f32), 1e-6);
  Geometry geo = geometry();
  const auto& ref = g_.get("patches_raw").f32;  // (7,across,64)
  std::vector<float> got(ref.size());
  // The numpy grey, so this compares the resampling alone.
  const std::vector<float>& g = g_.get("grey").f32;
  ss::kernels::resample_along_f32(g.data(), img.height, img.width, geo.p, got.data());
  EXPECT_LT(max_abs_diff(got.data(), ref), 2e-6);
  std::vector<float> contrast(geo.p.n);
  ss::kernels::normalise_patches_f32(got.data(), geo.p.n, geo.p.across * 64, BlurLength::kNormEps, contrast.data());
  EXPECT_LT(max_abs_diff(got.data(), g_.get("patches").f32), 2e-4);
  EXPECT_LT(max_abs_diff(contrast.data(), g_.get("contrast").f32), 1e-6);
}

TEST_P(BlurLengthGolden, EveryLayerMatchesPyTorch) {
  BlurLength net(ss::nn::WeightStore::load(weights_));
  const auto& x = g_.get("patches").f32;  // (7,across,64), PyTorch's own input
  std::map<std::string, ss::nn::Tensor> blobs;  // the layers' traced outputs, by PyTorch name
  ss::nn::FnTrace trace([&](const std::string& name, const ss::nn::Tensor& t, const ss::nn::TraceMeta&) {
    const std::string layer = name.substr(name.find('_') + 1);  // "batch0_c1" -> "c1"
    if (layer != "input" && layer != "distribution") blobs[layer] = t.clone();
  });
  net.set_trace(&trace);
  const ss::nn::Tensor lg = net.logits(x.data(), 7);  // (41, 7, 1)
  net.set_trace(nullptr);
  int compared = 0;
  for (const std::string& key : g_.names()) {
    if (key.rfind("blob.", 0) != 0) continue;
    const std::string name = key.substr(5);
    SCOPED_TRACE(name);
    ++compared;
    const ss::test::GoldenArray& ref = g_.get(key);
    ASSERT_TRUE(blobs.count(name));
    const ss::nn::Tensor& got = blobs[name];
    ASSERT_EQ(int64_t(got.numel()), ref.numel());
    double m = 0, r = 0;
    for (size_t i = 0; i < ref.f32.size(); ++i) {
      m = std::max(m, std::abs(double(got.data()[i]) - ref.f32[i]));
      r = std::max(r, std::abs(double(ref.f32[i])));
    }
    EXPECT_LT(m, 1e-4 * std::max(1.0, r)) << "max |diff| " << m << ", max |ref| " << r;
  }
  EXPECT_EQ(compared, int(blobs.size()));  // every PyTorch layer, and no C++ layer without a twin
  const std::map<std::string, int> layers_of = {{"v2", 8}, {"v3", 9}, {"v4", 10}};  // model.py's LAYERS_V2 / V3 / V4
  EXPECT_EQ(compared, layers_of.at(net.variant()));
  // Logits (41, n) against PyTorch's (n, 41), then the decoder.
  const auto& ref = g_.get("logits").f32;
  for (int i = 0; i < 7; ++i) {
    for (int k = 0; k < BlurLength::kBins; ++k)
      EXPECT_NEAR(lg.data()[k * 7 + i], ref[i * BlurLength::kBins + k], 1e-4 * std::max(1.f, std::abs(ref[i * 41 + k])));
    ss::models::LengthEstimate e;
    BlurLength::decode(lg.data() + i, 7, e);
    EXPECT_NEAR(e.length, g_.get("length").f32[i], 1e-4);
    EXPECT_NEAR(e.spread, g_.get("spread").f32[i], 1e-4);
    EXPECT_NEAR(e.confidence, g_.get("confidence").f32[i], 1e-4);
  }
}

TEST_P(BlurLengthGolden, MeasureRunsTheWholeChainFromPixels) {
  // From the RGB image to decoded lengths, chunking included: the same
  // numbers as PyTorch's chain.
  BlurLength net(ss::nn::WeightStore::load(weights_));
  const ss::RgbImage img = g_.get("rgb").rgb();
  const ss::nn::Tensor grey = ss::models::grey_of(img);
  Geometry geo = geometry();
  std::vector<ss::models::LengthEstimate> e(7);
  net.measure(grey.data(), img.height, img.width, geo.p, e.data());
  for (int i = 0; i < 7; ++i) {
    EXPECT_NEAR(e[i].length, g_.get("length").f32[i], 2e-3) << i;
    EXPECT_NEAR(e[i].contrast, g_.get("contrast").f32[i], 1e-6) << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Weights, BlurLengthGolden, ::testing::Values("shipped", "v2", "v3", "v4"),
                         [](const ::testing::TestParamInfo<std::string>& i) { return i.param; });

TEST(BlurLengthKernel, OrientedPatchOfALinearRampIsTheRampAtTheRotatedPoints) {
  // Independent ground truth: bilinear interpolation reproduces a linear
  // function exactly, so every sample must equal the ramp at the rotated
  // coordinate (inside the image: no clamping).
  const int H = 90, W = 110;
  std::vector<float> img(size_t(H) * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) img[size_t(y) * W + x] = 0.01f * x - 0.007f * y + 0.5f;
  std::vector<double> cx{55.3, 54.0}, cy{44.7, 45.5}, c, s;
  for (double th : {0.4, -2.1}) c.push_back(std::cos(th)), s.push_back(std::sin(th));
  ss::kernels::OrientedPatches p{2, 16, 64, cx.data(), cy.data(), c.data(), s.data()};
  std::vector<float> out(2 * 16 * 64), ref(out.size());
  ss::kernels::resample_along_f32(img.data(), H, W, p, out.data());
  ss::kernels::resample_along_f32_ref(img.data(), H, W, p, ref.data());
  EXPECT_EQ(out, ref);  // same arithmetic, bit for bit
  for (int n = 0; n < 2; ++n)
    for (int j = 0; j < 16; ++j)
      for (int k = 0; k < 64; ++k) {
        const double a = k - 31.5, b = j - 7.5;
        const double x = cx[n] + a * c[n] - b * s[n], y = cy[n] + a * s[n] + b * c[n];
        ASSERT_NEAR(out[(size_t(n) * 16 + j) * 64 + k], 0.01 * x - 0.007 * y + 0.5, 2e-5) << n << " " << j << " " << k;
      }
}

TEST(BlurLengthKernel, NormaliseMatchesReferenceAndFlatPatchesHaveZeroContrast) {
  std::vector<float> a(3 * 64), b;
  for (size_t i = 0; i < a.size(); ++i) a[i] = i < 64 ? 0.25f : float(std::sin(0.3 * i));
  b = a;
  std::vector<float> ca(3), cb(3);
  ss::kernels::normalise_patches_f32(a.data(), 3, 64, 0.01f, ca.data());
  {
    ss::kernels::ScopedKernelPath ref(ss::kernels::KernelPath::Reference);
    ss::kernels::normalise_patches_f32(b.data(), 3, 64, 0.01f, cb.data());
  }
  EXPECT_EQ(a, b);
  EXPECT_EQ(ca, cb);
  EXPECT_EQ(ca[0], 0.f);  // flat: no contrast, all zeros
  for (int i = 0; i < 64; ++i) EXPECT_EQ(a[size_t(i)], 0.f);
  const double mean = std::accumulate(a.begin() + 64, a.begin() + 128, 0.0) / 64;
  EXPECT_NEAR(mean, 0.0, 1e-6);
}

TEST(BlurLengthWeights, WrongModelOrGeometryIsRefusedLoudly) {
  const ss::nn::WeightStore ws = ss::nn::WeightStore::load(shipped_weights());
  BlurLength ok(ws);  // the shipped file passes
  for (const auto& [key, value] :
       std::vector<std::pair<std::string, std::string>>{{"model", "blurnet"}, {"variant", "v9"}, {"along", "48"},
                                                        {"bins", "abc"}, {"l_max", "24"}}) {
    SCOPED_TRACE(key);
    auto attrs = ws.attrs();
    attrs[key] = value;
    const auto bad = ss::nn::WeightStore::from_tensors(ws.tensors(), attrs);
    try {
      BlurLength net(bad);
      ADD_FAILURE() << "accepted " << key << " = " << value;
    } catch (const ss::Error& e) {
      EXPECT_EQ(e.kind(), ss::ErrorKind::BadWeights);
      EXPECT_NE(std::string(e.what()).find(key == "model" ? "model" : key), std::string::npos) << e.what();
    }
  }
  // A file of one variant labelled as any other: its tensors are not the other's.
  for (const char* other : {"v2", "v3", "v4"}) {
    if (ws.attr("variant") == other) continue;
    auto relabelled = ws.attrs();
    relabelled["variant"] = other;
    EXPECT_THROW(BlurLength(ss::nn::WeightStore::from_tensors(ws.tensors(), relabelled)), ss::Error) << other;
  }
  auto attrs = ws.attrs();
  attrs.erase("norm_eps");
  try {
    BlurLength net(ss::nn::WeightStore::from_tensors(ws.tensors(), attrs));
    ADD_FAILURE() << "accepted a file without norm_eps";
  } catch (const ss::Error& e) {
    EXPECT_EQ(e.kind(), ss::ErrorKind::BadWeights);
  }
  // A NaN in a tensor.
  auto t = ws.tensors();
  t["c2.conv.weight"].data[5] = std::nanf("");
  EXPECT_THROW(BlurLength(ss::nn::WeightStore::from_tensors(t, ws.attrs())), ss::Error);
}

TEST(FlowGuided, FieldMarksWhatItCannotMeasure) {
  // A flat image: every sample inside the frame is "no texture", and every
  // pixel's blur is NaN (not measured), never a length.
  BlurLength net(ss::nn::WeightStore::load(shipped_weights()));
  ss::RgbImage img;
  img.width = 160;
  img.height = 120;
  img.rgb.assign(size_t(160) * 120 * 3, 128);
  ss::nn::Tensor flow = ss::nn::Tensor::zeros({2, 120, 160});
  std::fill_n(flow.channel(0), flow.plane(), 5.f);  // 5 px to the right
  ss::est::FlowGuidedParams p;
  const ss::est::FlowGuidedField f = ss::est::flow_guided_blur(img, flow, net, p);
  EXPECT_EQ(f.fate_counts[size_t(ss::est::SampleFate::Measured)], 0);
  EXPECT_GT(f.fate_counts[size_t(ss::est::SampleFate::Flat)], 0);
  EXPECT_GT(f.fate_counts[size_t(ss::est::SampleFate::OffFrame)], 0);  // the footprint is 64 px along x
  for (size_t i = 0; i < f.blur.numel(); ++i) ASSERT_TRUE(std::isnan(f.blur.data()[i]));
  // Flow under the cutoff: no sample is even resampled.
  std::fill_n(flow.channel(0), flow.plane(), 0.5f);
  const ss::est::FlowGuidedField g = ss::est::flow_guided_blur(img, flow, net, p);
  EXPECT_EQ(g.fate_counts[size_t(ss::est::SampleFate::FlowTooSmall)], int64_t(g.samples.size()));
  // A flow of another size is refused.
  EXPECT_THROW(ss::est::flow_guided_blur(img, ss::nn::Tensor::zeros({2, 60, 80}), net, p), ss::Error);
}

TEST(FlowGuided, IncoherentFlowIsNotMeasured) {
  // Flow that turns by 90 deg across a vertical line (a motion boundary):
  // the samples whose footprint straddles it are dropped as incoherent.
  BlurLength net(ss::nn::WeightStore::load(shipped_weights()));
  ss::RgbImage img;
  img.width = 200;
  img.height = 160;
  img.rgb.resize(size_t(200) * 160 * 3);
  for (size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = uint8_t((i * 2654435761u) >> 24);  // texture
  ss::nn::Tensor flow = ss::nn::Tensor::zeros({2, 160, 200});
  for (int y = 0; y < 160; ++y)
    for (int x = 0; x < 200; ++x) {
      flow.at(0, y, x) = x < 100 ? 6.f : 0.f;
      flow.at(1, y, x) = x < 100 ? 0.f : 6.f;
    }
  const ss::est::FlowGuidedField f = ss::est::flow_guided_blur(img, flow, net, {});
  int straddling = 0, dropped = 0;
  for (const auto& s : f.samples) {
    if (s.fate == ss::est::SampleFate::FlowTooSmall || s.fate == ss::est::SampleFate::OffFrame) continue;
    // A horizontal footprint (left half) reaching x >= 100 straddles the line.
    if (s.x < 100 && s.x + 32 >= 100) {
      ++straddling;
      dropped += s.fate == ss::est::SampleFate::Incoherent;
    }
  }
  EXPECT_GT(straddling, 0);
  EXPECT_EQ(dropped, straddling);
}

// Step 5 of the flow-guided source: the same soft, isotropic texture reads
// about as long across the flow as along it when nothing moves during the
// exposure (anisotropy near 0), and much longer along it under an 8 px box
// blur along the flow.
// A texture for the evidence tests: uniform noise (mt19937), softened by
// two 3x3 box passes (isotropic), then a horizontal box blur of `box` px
// (integer shifts: exact), grey in [40, 215].
struct SoftNoise {
  int W, H;
  std::vector<float> g;
  SoftNoise(int w, int h, unsigned seed) : W(w), H(h), g(size_t(w) * h) {
    std::vector<float> t(g.size());
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> U(0.f, 1.f);
    for (float& v : g) v = U(rng);
    for (int pass = 0; pass < 2; ++pass) {
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          float acc = 0;
          for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx)
              acc += g[size_t(std::clamp(y + dy, 0, H - 1)) * W + std::clamp(x + dx, 0, W - 1)];
          t[size_t(y) * W + x] = acc / 9;
        }
      g.swap(t);
    }
  }
  ss::RgbImage image(int box) const {
    ss::RgbImage img;
    img.width = W;
    img.height = H;
    img.rgb.resize(size_t(W) * H * 3);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        double acc = 0;
        for (int k = 0; k < box; ++k) acc += g[size_t(y) * W + std::clamp(x - box / 2 + k, 0, W - 1)];
        const uint8_t v = uint8_t(std::lround(std::clamp(40 + 175 * acc / box, 0.0, 255.0)));
        for (int c = 0; c < 3; ++c) img.rgb[3 * (size_t(y) * W + x) + c] = v;
      }
    return img;
  }
};

TEST(FlowGuided, AcrossProbesTellBlurFromTheImagesOwnSoftness) {
  BlurLength net(ss::nn::WeightStore::load(shipped_weights()));
  const int W = 240, H = 180;
  const SoftNoise noise(W, H, 11);
  auto image = [&](int box) { return noise.image(box); };
  ss::nn::Tensor flow = ss::nn::Tensor::zeros({2, H, W});
  std::fill_n(flow.channel(0), flow.plane(), 10.f);  // 10 px to the right
  ss::est::FlowGuidedParams p;
  p.stride = 6;
  p.max_samples = 0;
  p.across_probes = 128;  // the default; some turned patches are not measurable
  const ss::est::FlowGuidedField fs = ss::est::flow_guided_blur(image(1), flow, net, p);
  const ss::est::BlurEvidence sharp = fs.evidence;
  const ss::est::BlurEvidence blurred = ss::est::flow_guided_blur(image(8), flow, net, p).evidence;
  ASSERT_GE(sharp.probes, 64);
  ASSERT_GE(blurred.probes, 64);
  EXPECT_LE(sharp.probes, p.across_probes);
  EXPECT_LE(std::abs(sharp.anisotropy_median_px), 0.3) << sharp.along_median_px << " " << sharp.across_median_px;
  EXPECT_GT(blurred.anisotropy_median_px, 4.0) << blurred.along_median_px << " " << blurred.across_median_px;
  EXPECT_NEAR(blurred.along_median_px, 8.0, 1.5);
  // No probes asked for: no evidence.
  p.across_probes = 0;
  EXPECT_EQ(ss::est::flow_guided_blur(image(8), flow, net, p).evidence.probes, 0);
}

// The motion check (step 6) reads blur whatever the flow says: an 8 px blur
// along x is explained by a 10 px flow along x, and not by no flow (a
// stabilised frame) or by a flow along y; a sharp texture has little
// directional blur at all.
TEST(FlowGuided, MotionCheckFindsBlurTheFlowDoesNotExplain) {
  BlurLength net(ss::nn::WeightStore::load(shipped_weights()));
  const int W = 240, H = 180;
  const SoftNoise noise(W, H, 12);
  auto flow_of = [&](float u, float v) {
    ss::nn::Tensor f = ss::nn::Tensor::zeros({2, H, W});  // (2,H,W)
    std::fill_n(f.channel(0), f.plane(), u);
    std::fill_n(f.channel(1), f.plane(), v);
    return f;
  };
  ss::est::FlowGuidedParams p;
  p.across_probes = 0;
  auto check = [&](int box, float u, float v) { return ss::est::flow_guided_blur(noise.image(box), flow_of(u, v), net, p).evidence; };
  const ss::est::BlurEvidence matching = check(8, 10, 0), still = check(8, 0, 0), crossing = check(8, 0, 10),
                              sharp = check(1, 0, 0);
  for (const auto* e : {&matching, &still, &crossing, &sharp}) {
    ASSERT_GE(e->motion_points, 32) << "the grid should fit 48 points, textured everywhere";
    EXPECT_LE(e->motion_points, p.motion_points);
  }
  EXPECT_GE(matching.directional_points, 0.75 * matching.motion_points);
  EXPECT_NEAR(matching.directional_blur_px, 8.0, 2.5);
  EXPECT_LE(matching.unexplained_points, 0.25 * matching.motion_points);
  EXPECT_GE(still.unexplained_points, 0.75 * still.motion_points);
  EXPECT_GE(crossing.unexplained_points, 0.75 * crossing.motion_points);
  EXPECT_LE(sharp.directional_points, 0.25 * sharp.motion_points);
  // The method: most points unexplained -> no alpha, "blur and motion disagree".
  ss::est::MethodParams mp;
  mp.disagreement_rule = true;
  const ss::est::FrameRecord r = ss::est::estimate_frame(flow_of(0, 0), flow_of(0, 0), mp, 0, still);
  EXPECT_TRUE(r.motion_disagrees);
  EXPECT_FALSE(r.alpha);
  EXPECT_NE(r.reason.find("blur and motion disagree"), std::string::npos) << r.reason;
  p.motion_points = 0;
  EXPECT_EQ(check(8, 0, 0).motion_points, 0);
}

}  // namespace
