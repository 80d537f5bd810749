// `shutterscope blur IMG --direction DEG | --along FLOW.flo`: the flow-guided
// length field written to HDF5 (length, blur, confidence), the direction
// convention (image axes, x right, y down), and each bad input with its own
// exit code, one stderr line and no output file.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "estimator/input/io.h"
#include "golden.h"
#include "test_env.h"

namespace {

namespace fs = std::filesystem;
using ss::ErrorKind;

class BlurCliGuided : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = ss::test::scratch_dir("blur_guided");
    // A photo (opencv-doc's fruits.jpg, installed by scripts/setup.sh)
    // blurred along x by a 6 px box in linear light: its only motion blur
    // is horizontal. (The photo is among the training photos: this checks
    // the direction convention and the file format, not accuracy, which
    // tests/test_blur_length_accuracy.cpp measures on held-out photos.)
    const std::string photo = "/usr/share/doc/opencv-doc/examples/data/fruits.jpg";
    ASSERT_TRUE(ss::test::file_exists(photo)) << photo << " is missing: run scripts/setup.sh";
    const ss::RgbImage full = ss::io::load_rgb(photo);
    const int W = 200, H = 160, x0 = (full.width - W) / 2, y0 = (full.height - H) / 2;
    auto lin = [](uint8_t v) { const double c = v / 255.0; return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4); };
    auto enc = [](double l) {
      l = std::clamp(l, 0.0, 1.0);
      return uint8_t(std::lround(255 * (l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1 / 2.4) - 0.055)));
    };
    ss::RgbImage img;
    img.width = W;
    img.height = H;
    img.rgb.resize(size_t(W) * H * 3);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        for (int c = 0; c < 3; ++c) {
          double s = 0;  // box of support 6: taps -3..3, half weights at the ends
          for (int k = -3; k <= 3; ++k)
            s += (std::abs(k) == 3 ? 0.5 : 1.0) *
                 lin(full.rgb[(size_t(y0 + y) * full.width + std::clamp(x0 + x + k, 0, full.width - 1)) * 3 + c]);
          img.rgb[(size_t(y) * W + x) * 3 + c] = enc(s / 6);
        }
    img_ = (dir_ / "img.png").string();
    ss::io::save_rgb(img, img_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  int cli(const std::string& args, std::string* err = nullptr) {
    const std::string e = (dir_ / "err.txt").string();
    const int rc = ss::test::run_command("OMP_NUM_THREADS=2 " + ss::test::cli_path() + " blur " + args + " >/dev/null 2>" + e);
    std::ifstream f(e);
    const std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    if (err) *err = text;
    return rc;
  }
  // Median of the measured (non-NaN) lengths, and their share.
  static double median_length(const ss::test::GoldenFile& g, double* share) {
    std::vector<float> v;
    for (float x : g.get("length").f32)
      if (!std::isnan(x)) v.push_back(x);
    *share = double(v.size()) / g.get("length").f32.size();
    if (v.empty()) return NAN;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  }
  void write_flo(const std::string& path, int W, int H, float u, float v, bool nan_at_centre = false) {
    ss::nn::Tensor f = ss::nn::Tensor::zeros({2, H, W});
    std::fill_n(f.channel(0), f.plane(), u);
    std::fill_n(f.channel(1), f.plane(), v);
    if (nan_at_centre) f.at(0, H / 2, W / 2) = std::nanf("");
    ss::io::write_flo(path, f);
  }
  fs::path dir_;
  std::string img_;
};

TEST_F(BlurCliGuided, DirectionGivesTheLengthAlongItInImageAxes) {
  const std::string o0 = (dir_ / "d0.h5").string(), o90 = (dir_ / "d90.h5").string(), o180 = (dir_ / "d180.h5").string();
  std::string err;
  ASSERT_EQ(cli(img_ + " --direction 0 -o " + o0, &err), 0) << err;
  ASSERT_EQ(cli(img_ + " --direction 90 -o " + o90, &err), 0) << err;
  ASSERT_EQ(cli(img_ + " --direction 180 -o " + o180, &err), 0) << err;
  const auto g0 = ss::test::GoldenFile::load(o0), g90 = ss::test::GoldenFile::load(o90),
             g180 = ss::test::GoldenFile::load(o180);
  ASSERT_EQ(g0.get("length").shape, (std::vector<int64_t>{160, 200}));
  ASSERT_EQ(g0.get("blur").shape, (std::vector<int64_t>{160, 200, 2}));
  ASSERT_EQ(g0.get("confidence").shape, (std::vector<int64_t>{160, 200}));
  EXPECT_EQ(g0.attr("source"), "flow-guided");
  double s0, s90, s180;
  const double l0 = median_length(g0, &s0), l90 = median_length(g90, &s90), l180 = median_length(g180, &s180);
  EXPECT_GT(s0, 0.1);  // the inner part of the frame is measured (the footprint needs 32 px of margin)
  // The blur is along x: measured there, about 6 px; across it, short.
  EXPECT_NEAR(l0, 6.0, 1.0);
  EXPECT_LT(l90, 2.5);
  EXPECT_NEAR(l180, l0, 0.6);  // a blur has no sign (the model is symmetric only as far as training made it)
  // blur = length x (cos, sin) of the direction: along +x, no y part.
  const auto& b = g0.get("blur").f32;
  const auto& len = g0.get("length").f32;
  for (size_t i = 0; i < len.size(); ++i)
    if (!std::isnan(len[i])) {
      ASSERT_NEAR(b[2 * i], len[i], 1e-5);
      ASSERT_NEAR(b[2 * i + 1], 0.0, 1e-5);
    }
}

TEST_F(BlurCliGuided, AlongAFlowFileEqualsTheSameDirection) {
  const std::string flo = (dir_ / "f.flo").string(), oa = (dir_ / "a.h5").string(), od = (dir_ / "d.h5").string();
  write_flo(flo, 200, 160, 7.f, 0.f);
  std::string err;
  ASSERT_EQ(cli(img_ + " --along " + flo + " -o " + oa, &err), 0) << err;
  ASSERT_EQ(cli(img_ + " --direction 0 -o " + od, &err), 0) << err;
  // The files stay loaded while their arrays are read (a reference into a
  // temporary GoldenFile was a use-after-free that ASan found).
  const ss::test::GoldenFile fa = ss::test::GoldenFile::load(oa), fd = ss::test::GoldenFile::load(od);
  const auto& a = fa.get("length").f32;
  const auto& d = fd.get("length").f32;
  ASSERT_EQ(a.size(), d.size());
  ASSERT_EQ(a.size(), size_t(200) * 160);
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(std::isnan(a[i]), std::isnan(d[i])) << i;
    if (!std::isnan(a[i])) {
      ASSERT_NEAR(a[i], d[i], 1e-5) << i;
    }
  }
}

TEST_F(BlurCliGuided, BadInputsGetTheirExitCodeAndNoOutput) {
  const std::string out = (dir_ / "out.h5").string();
  struct Case {
    std::string args;
    ErrorKind kind;
    std::string needle;
  };
  const std::string wrong = (dir_ / "wrong.flo").string(), nan = (dir_ / "nan.flo").string();
  write_flo(wrong, 100, 80, 5.f, 0.f);
  write_flo(nan, 200, 160, 5.f, 0.f, true);
  for (const Case& c : {Case{"--along " + wrong, ErrorKind::BadInput, "the image is 200x160"},
                        Case{"--along " + nan, ErrorKind::BadInput, "NaN"},
                        Case{"--direction abc", ErrorKind::Usage, "--direction: 'abc' is not a number"},
                        Case{"--direction 1e999", ErrorKind::Usage, "--direction: 1e999 is not finite"},
                        Case{"--direction 0 --along " + wrong, ErrorKind::Usage, "not both"},
                        Case{"--along " + (dir_ / "missing.flo").string(), ErrorKind::InputMissing, "missing.flo"}}) {
    SCOPED_TRACE(c.args);
    std::string err;
    EXPECT_EQ(cli(img_ + " " + c.args + " -o " + out, &err), ss::exit_code(c.kind));
    EXPECT_NE(err.find(c.needle), std::string::npos) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;  // one line
    EXPECT_FALSE(fs::exists(out));
    int files = 0;  // img.png, wrong.flo, nan.flo, err.txt: no temporary left behind
    for (const auto& e : fs::directory_iterator(dir_)) files += e.is_regular_file();
    EXPECT_EQ(files, 4);
  }
}

// `--trace`: the blur-length model's input patches, every layer and its
// length distribution, compared with model.py by
// weights-tools/compare_trace.py; the length field is the same with and
// without it; a perturbed layer is named as the first divergence (so the
// comparison can fail); the paper's classifier refuses --trace.
TEST_F(BlurCliGuided, TraceAgreesWithPyTorchAndNamesAPerturbedLayer) {
  std::string why;
  const std::string py = ss::test::torch_python(&why);
  if (py.empty()) GTEST_SKIP() << "no PyTorch reference: " << why;
  const std::string plain = (dir_ / "plain.h5").string(), out = (dir_ / "out.h5").string(),
                    trace = (dir_ / "trace.h5").string();
  std::string err;
  ASSERT_EQ(cli(img_ + " --direction 0 -o " + plain, &err), 0) << err;
  ASSERT_EQ(cli(img_ + " --direction 0 -o " + out + " --trace " + trace, &err), 0) << err;
  const auto bytes = [](const std::vector<float>& v) {  // NaN (not measured) compares unequal as a float
    return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
  };
  EXPECT_EQ(bytes(ss::test::GoldenFile::load(out).get("length").f32),
            bytes(ss::test::GoldenFile::load(plain).get("length").f32));
  const ss::test::GoldenFile t = ss::test::GoldenFile::load(trace);
  EXPECT_EQ(t.attr("model").rfind("blurlength-", 0), 0u) << t.attr("model");
  EXPECT_EQ(t.attr("direction"), "0 deg");
  EXPECT_EQ(bytes(t.get("length").f32), bytes(ss::test::GoldenFile::load(out).get("length").f32));
  const std::string compare = "nice -n 10 " + py + " " +
                              ss::test::shell_quote(ss::test::source_dir() + "/weights-tools/compare_trace.py") + " ";
  const std::string log = (dir_ / "cmp.txt").string();
  const int rc = ss::test::run_command(compare + trace + " > " + log + " 2>&1");
  const std::string good = ss::test::read_file(log);
  ASSERT_EQ(rc, 0) << good;
  for (const char* name : {"batch0_c1 ", "batch0_fc2 ", "batch0_distribution "})
    EXPECT_NE(good.find(name), std::string::npos) << name << "\n" << good;
  const std::string edit = py + " -c " +
                           ss::test::shell_quote("import h5py, sys\n"
                                                 "with h5py.File(sys.argv[1], 'r+') as f:\n"
                                                 "    d = f['batch0_c3']; a = d[()]\n"
                                                 "    a.flat[a.size // 3] += 0.01 * float(abs(a).max()) + 0.5\n"
                                                 "    d[...] = a\n") +
                           " " + trace;
  ASSERT_EQ(ss::test::run_command(edit), 0) << edit;
  EXPECT_EQ(ss::test::run_command(compare + trace + " > " + log + " 2>&1"), 1);
  const std::string bad = ss::test::read_file(log);
  EXPECT_NE(bad.find("first divergence: batch0_c3 "), std::string::npos) << bad;
  EXPECT_NE(bad.find("; 1 tensors diverge"), std::string::npos) << bad;
  EXPECT_EQ(cli(img_ + " -o " + (dir_ / "paper.h5").string() + " --trace " + (dir_ / "t2.h5").string(), &err),
            ss::exit_code(ErrorKind::Usage));
  EXPECT_NE(err.find("--trace needs --direction or --along"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(dir_ / "t2.h5"));
}

}  // namespace
