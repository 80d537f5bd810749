// weights-tools/convert.py end to end: checkpoints written by torch itself
// (weights-tools/make_test_checkpoints.py) in both torch.save containers, with
// and without DataParallel's "module." prefix, are converted and read back with
// nn::WeightStore; every tensor must equal torch's value bit for bit. Broken
// inputs must fail with one line on stderr and leave no output file. The
// official RAFT-small checkpoint, when ../shared has it, must convert to the
// 106 tensors / 990,162 parameters recorded in raft-small_tensors.txt.
// Needs Debian's python3 with torch; skips with the reason otherwise.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <cstring>
#include <functional>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "core/error.h"
#include "estimator/input/io.h"
#include "nn/weights.h"
#include "tests/golden.h"
#include "tests/test_env.h"

using namespace ss;
using ss::nn::WeightStore;
using ss::nn::WeightTensor;

namespace {

std::string tools() { return test::source_dir() + "/weights-tools"; }


std::string shell_quote(const std::string& s) { return "'" + s + "'"; }

// test::torch_python imports torch to decide (seconds each time): ask once.
const std::string& python(std::string* why) {
  static std::string py, reason;
  static bool asked = false;
  if (!asked) {
    asked = true;
    py = test::torch_python(&reason);
  }
  if (why) *why = reason;
  return py;
}

// The checkpoints live in a cache folder named after a hash of the generator's
// source, so a changed generator never reuses old files, while the separate
// processes ctest starts per test case share one generation. Generated into a
// private folder and renamed, so concurrent test processes cannot see half a set.
const std::string& checkpoint_dir(std::string* skip) {
  static std::string dir, why;
  static bool done = false;
  if (!done) {
    done = true;
    const std::string py = python(&why);
    if (!py.empty()) {
      const std::string gen = tools() + "/make_test_checkpoints.py";
      const std::string d =
          test::cache_dir() + "/convert_test_" + std::to_string(std::hash<std::string>{}(ss::test::read_file(gen)));
      if (!test::file_exists(d + "/complete")) {
        const std::string tmp = d + ".tmp" + std::to_string(::getpid());
        std::filesystem::remove_all(tmp);
        const int rc = test::run_command(py + " " + shell_quote(gen) + " " + shell_quote(tmp) + " >/dev/null");
        if (rc == 0) {
          std::ofstream(tmp + "/complete") << "ok\n";
          std::error_code ec;
          std::filesystem::rename(tmp, d, ec);  // fails harmlessly if another process won
        } else {
          why = "make_test_checkpoints.py failed with status " + std::to_string(rc);
        }
        std::filesystem::remove_all(tmp);
      }
      if (test::file_exists(d + "/complete")) dir = d;
    }
  }
  if (skip) *skip = why;
  return dir;
}

struct RunResult {
  int status;
  std::string out, err;
};

RunResult run_convert(const std::string& in, const std::string& out) {
  std::string why;
  const std::string py = python(&why);
  const std::string log = out + ".log";
  const std::string errf = out + ".err";
  RunResult r;
  r.status = test::run_command(py + " " + shell_quote(tools() + "/convert.py") + " " + shell_quote(in) + " " +
                               shell_quote(out) + " >" + shell_quote(log) + " 2>" + shell_quote(errf));
  r.out = ss::test::read_file(log);
  r.err = ss::test::read_file(errf);
  std::remove(log.c_str());
  std::remove(errf.c_str());
  return r;
}

std::string sha256_of(const std::string& path) {
  const std::string tmp = path + ".sha";
  test::run_command("sha256sum " + shell_quote(path) + " >" + shell_quote(tmp));
  std::string s = ss::test::read_file(tmp);
  std::remove(tmp.c_str());
  return s.substr(0, 64);
}

bool bit_equal(const WeightTensor& a, const WeightTensor& b) {
  return a.shape == b.shape && a.data.size() == b.data.size() &&
         std::memcmp(a.data.data(), b.data.data(), a.data.size() * sizeof(float)) == 0;
}

#define REQUIRE_CHECKPOINTS(dir)                                  \
  std::string skip_reason_;                                       \
  const std::string dir = checkpoint_dir(&skip_reason_);          \
  if (dir.empty()) GTEST_SKIP() << "needs Debian torch: " << skip_reason_

void expect_small_attrs(const WeightStore& ws) {
  EXPECT_EQ(ws.attr("format"), "shutterscope-weights");
  EXPECT_EQ(ws.attr_int("format_version", -1), 1);
  EXPECT_EQ(ws.attr("model"), "raft");
  EXPECT_EQ(ws.attr("variant"), "small");
  EXPECT_EQ(ws.attr_int("corr_levels", -1), 4);
  EXPECT_EQ(ws.attr_int("corr_radius", -1), 3);
  EXPECT_EQ(ws.attr_int("hidden_dim", -1), 96);
  EXPECT_EQ(ws.attr_int("context_dim", -1), 64);
  EXPECT_EQ(ws.attr_int("fnet_dim", -1), 128);
  EXPECT_FALSE(ws.attr("converter_version").empty());
}

}  // namespace

TEST(ConvertPy, SmallInBothContainersWithAndWithoutModulePrefixAndAsViewsEqualsTorch) {
  REQUIRE_CHECKPOINTS(dir);
  // The reference holds torch's own values under the authors' names, assigned
  // by position (not through convert.py's rules).
  // The views files store the same kind of dict as strided / offset views and
  // float64 / float16 storages; their reference is torch's float32 cast.
  const WeightStore plain_ref = WeightStore::load(dir + "/small_reference.h5");
  const WeightStore views_ref = WeightStore::load(dir + "/small_views_reference.h5");
  ASSERT_EQ(plain_ref.tensors().size(), 106u);
  ASSERT_EQ(views_ref.tensors().size(), 106u);
  for (const char* name :
       {"small_zip", "small_legacy", "small_zip_module", "small_legacy_module", "small_views_zip", "small_views_legacy"}) {
    SCOPED_TRACE(name);
    const WeightStore& ref = std::string(name).find("views") != std::string::npos ? views_ref : plain_ref;
    const std::string in = dir + "/" + name + ".pth", out = dir + "/" + name + ".h5";
    const RunResult r = run_convert(in, out);
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.out.find("raft-small"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("106 tensors, 990162 parameters"), std::string::npos) << r.out;
    const WeightStore ws = WeightStore::load(out);
    expect_small_attrs(ws);
    EXPECT_EQ(ws.attr("source_sha256"), sha256_of(in));
    EXPECT_EQ(ws.attr("source_format"), std::string(name).find("zip") != std::string::npos ? "torch-zip"
                                                                                          : "torch-legacy");
    EXPECT_EQ(ws.attr("source_naming"), "torchvision");
    ASSERT_EQ(ws.tensors().size(), ref.tensors().size());
    int64_t params = 0;
    for (const auto& kv : ref.tensors()) {
      ASSERT_TRUE(ws.has(kv.first)) << kv.first;
      const WeightTensor& t = ws.get(kv.first);
      EXPECT_EQ(t.dtype, "float32");
      EXPECT_TRUE(bit_equal(t, kv.second)) << kv.first << " differs from torch's value";
      params += t.numel();
    }
    EXPECT_EQ(params, 990162);
  }
}

TEST(ConvertPy, LargeTorchvisionNamesMapOntoTheAuthorsNames) {
  REQUIRE_CHECKPOINTS(dir);
  const std::string out = dir + "/large.h5";
  const RunResult r = run_convert(dir + "/large_zip_module.pth", out);
  ASSERT_EQ(r.status, 0) << r.err;
  const WeightStore ws = WeightStore::load(out);
  const WeightStore tv = WeightStore::load(dir + "/large_reference.h5");  // torchvision names
  EXPECT_EQ(ws.attr("variant"), "large");
  EXPECT_EQ(ws.attr_int("corr_radius", -1), 4);
  EXPECT_EQ(ws.attr_int("hidden_dim", -1), 128);
  EXPECT_EQ(ws.attr_int("context_dim", -1), 128);
  EXPECT_EQ(ws.attr_int("fnet_dim", -1), 256);
  // 154 torchvision tensors; the two strided cnet blocks' BatchNorms appear
  // twice in the authors' state dict (norm3 and downsample.1): 154 + 8.
  EXPECT_EQ(ws.tensors().size(), 162u);
  // One hand-checked pair per kind of rule (written here independently of convert.py).
  const std::vector<std::pair<std::string, std::string>> pairs = {
      {"fnet.conv1.weight", "feature_encoder.convnormrelu.0.weight"},
      {"fnet.conv2.bias", "feature_encoder.conv.bias"},
      {"fnet.layer1.1.conv2.weight", "feature_encoder.layer1.1.convnormrelu2.0.weight"},
      {"fnet.layer3.0.downsample.0.weight", "feature_encoder.layer3.0.downsample.0.weight"},
      {"cnet.norm1.running_var", "context_encoder.convnormrelu.1.running_var"},
      {"cnet.layer2.1.norm2.running_mean", "context_encoder.layer2.1.convnormrelu2.1.running_mean"},
      {"cnet.layer2.0.norm3.weight", "context_encoder.layer2.0.downsample.1.weight"},
      {"cnet.layer2.0.downsample.1.weight", "context_encoder.layer2.0.downsample.1.weight"},
      {"cnet.layer3.0.norm3.bias", "context_encoder.layer3.0.downsample.1.bias"},
      {"update_block.encoder.convc2.weight", "update_block.motion_encoder.convcorr2.0.weight"},
      {"update_block.encoder.convf1.bias", "update_block.motion_encoder.convflow1.0.bias"},
      {"update_block.encoder.conv.weight", "update_block.motion_encoder.conv.0.weight"},
      {"update_block.gru.convz1.weight", "update_block.recurrent_block.convgru1.convz.weight"},
      {"update_block.gru.convq2.weight", "update_block.recurrent_block.convgru2.convq.weight"},
      {"update_block.gru.convr2.bias", "update_block.recurrent_block.convgru2.convr.bias"},
      {"update_block.flow_head.conv2.weight", "update_block.flow_head.conv2.weight"},
      {"update_block.mask.0.weight", "mask_predictor.convrelu.0.weight"},
      {"update_block.mask.2.bias", "mask_predictor.conv.bias"},
  };
  for (const auto& p : pairs) {
    ASSERT_TRUE(ws.has(p.first)) << p.first;
    EXPECT_TRUE(bit_equal(ws.get(p.first), tv.get(p.second))) << p.first << " != torchvision " << p.second;
  }
  EXPECT_FALSE(ws.has("cnet.norm1.num_batches_tracked"));
}

TEST(ConvertPy, MappingAgreesWithTorchvisionsModuleTree) {
  std::string why;
  const std::string py = python(&why);
  if (py.empty()) GTEST_SKIP() << "needs Debian torch: " << why;
  std::string cmd = py + " " + shell_quote(tools() + "/check_mapping.py");
  const std::string official = test::shared_dir().empty() ? "" : test::shared_dir() + "/weights/raft-small.pth";
  if (!official.empty() && test::file_exists(official)) cmd += " " + shell_quote(official);
  EXPECT_EQ(test::run_command(cmd), 0) << "check_mapping.py reported a mismatch (see log)";
}

TEST(ConvertPy, BrokenInputsFailWithOneLineAndNoOutput) {
  REQUIRE_CHECKPOINTS(dir);
  const std::map<std::string, std::string> cases = {
      {"not_a_checkpoint", "not a torch checkpoint"},
      {"truncated_legacy", "truncated"},
      {"truncated_zip", "truncated"},
      {"truncated_legacy_pickle", "truncated checkpoint: file ends inside the state dict pickle"},
      {"bfloat16", "unsupported storage type torch.BFloat16Storage"},
      {"nan", "NaN/Inf"},
      {"incomplete", "unknown key set for RAFT-small"},
      {"does_not_exist", "not found"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.first);
    const std::string out = dir + "/" + c.first + ".h5";
    std::remove(out.c_str());
    const RunResult r = run_convert(dir + "/" + c.first + ".pth", out);
    EXPECT_NE(r.status, 0);
    EXPECT_EQ(r.err.rfind("convert.py: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(c.second), std::string::npos) << r.err;
    ASSERT_FALSE(r.err.empty());
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "stderr must be one line: " << r.err;
    EXPECT_FALSE(test::file_exists(out)) << "left an output file";
    EXPECT_FALSE(test::file_exists(out + ".tmp")) << "left a temporary file";
  }
}

TEST(ConvertPy, OfficialRaftSmallCheckpoint) {
  const std::string shared = test::shared_dir();
  const std::string pth = shared + "/weights/raft-small.pth";
  if (shared.empty() || !test::file_exists(pth)) GTEST_SKIP() << "../shared/weights/raft-small.pth is absent";
  std::string why;
  if (python(&why).empty()) GTEST_SKIP() << "needs Debian python3 with numpy/h5py: " << why;
  const std::string out = test::cache_dir() + "/convert_test_official_raft-small.h5";
  std::remove(out.c_str());
  const RunResult r = run_convert(pth, out);
  ASSERT_EQ(r.status, 0) << r.err;
  const WeightStore ws = WeightStore::load(out);
  expect_small_attrs(ws);
  EXPECT_EQ(ws.attr("source_naming"), "authors");
  EXPECT_EQ(ws.attr("source_format"), "torch-legacy");
  const std::string sums = ss::test::read_file(shared + "/weights/SHA256SUMS");
  EXPECT_EQ(ws.attr("source_sha256"), sums.substr(0, 64));

  // raft-small_tensors.txt: "('module.NAME', 'FloatStorage', (d0, d1, ...), offset)" per tensor,
  // "n_entries N total_params P", then "module.NAME (v0, v1, ...)" sample lines.
  std::ifstream txt(shared + "/weights/raft-small_tensors.txt");
  ASSERT_TRUE(txt) << "raft-small_tensors.txt missing";
  const std::regex entry(R"(^\('module\.([^']+)', 'FloatStorage', \(([0-9, ]*)\), \d+\)$)");
  const std::regex sample(R"(^module\.(\S+) \(([-0-9eE+., ]+)\)$)");
  std::string line;
  size_t entries = 0, samples = 0;
  int64_t params = 0;
  while (std::getline(txt, line)) {
    std::smatch m;
    if (std::regex_match(line, m, entry)) {
      ++entries;
      std::vector<int64_t> shape;
      std::stringstream dims(m[2].str());
      std::string d;
      while (std::getline(dims, d, ','))
        if (d.find_first_not_of(' ') != std::string::npos) shape.push_back(std::stoll(d));
      ASSERT_TRUE(ws.has(m[1].str())) << m[1].str();
      EXPECT_EQ(ws.get(m[1].str()).shape, shape) << m[1].str();
      params += ws.get(m[1].str()).numel();
    } else if (std::regex_match(line, m, sample)) {
      const WeightTensor& t = ws.get(m[1].str());
      std::stringstream vals(m[2].str());
      std::string v;
      size_t i = 0;
      while (std::getline(vals, v, ',')) {
        ASSERT_LT(i, t.data.size());
        // The list prints float32 values widened to double: exact after narrowing.
        EXPECT_EQ(t.data[i], static_cast<float>(std::stod(v))) << m[1].str() << "[" << i << "]";
        ++i;
      }
      samples += i;
    }
  }
  EXPECT_EQ(entries, 106u);
  EXPECT_EQ(ws.tensors().size(), 106u);
  EXPECT_EQ(params, 990162);
  EXPECT_GE(samples, 8u);
}

TEST(ConvertPy, DispatchesCaffeModelsToTheBlurConverterWithItsOptions) {
  // The converter and its fixtures are committed: missing from the checkout
  // is a failure, not a skip. Only an absent Debian python3 with torch skips.
  const std::string caffe = test::fixture_dir() + "/blurnet_random_v2.caffemodel";
  const std::string ref_h5 = test::fixture_dir() + "/blurnet_random_weights.h5";
  for (const std::string& f : {tools() + "/blurnet/convert_caffe.py", caffe, ref_h5})
    ASSERT_TRUE(test::file_exists(f)) << f << " is missing from the checkout";
  std::string why;
  const std::string& py = python(&why);
  if (py.empty()) GTEST_SKIP() << "needs Debian python3: " << why;
  const WeightStore ref = WeightStore::load(ref_h5);
  const std::string out = test::cache_dir() + "/convert_test_dispatch_blurnet.h5";
  std::remove(out.c_str());
  // --n-u belongs to convert_caffe.py: convert.py must pass it through untouched.
  const std::string cmd = py + " " + shell_quote(tools() + "/convert.py") + " " + shell_quote(caffe) + " " +
                          shell_quote(out) + " --n-u " + ref.attr("n_u");
  ASSERT_EQ(test::run_command(cmd), 0);
  const WeightStore ws = WeightStore::load(out);
  EXPECT_EQ(ws.attr("model"), "blurnet");
  EXPECT_EQ(ws.attr("n_u"), ref.attr("n_u"));
  EXPECT_EQ(ws.attr("source_sha256"), sha256_of(caffe));
}

// scripts/get-weights.sh: the local copy in ../shared comes first, is
// sha256-checked, converted once, and a second run leaves the file alone.
// --offline keeps the test off the network; a bad copy must never be converted.
TEST(GetWeights, SharedRaftSmallFirstCheckedAndIdempotent) {
  const std::string shared = test::shared_dir();
  const std::string pth = shared + "/weights/raft-small.pth";
  if (shared.empty() || !test::file_exists(pth)) GTEST_SKIP() << "../shared/weights/raft-small.pth is absent";
  std::string why;
  if (python(&why).empty()) GTEST_SKIP() << "needs Debian python3 with numpy/h5py: " << why;
  const std::string script = test::source_dir() + "/scripts/get-weights.sh";
  const std::string dest = test::cache_dir() + "/get_weights_test";
  std::filesystem::remove_all(dest);
  const std::string log = dest + ".log";
  auto run = [&](const std::string& shared_arg, const std::string& to) {
    return test::run_command("bash " + shell_quote(script) + " --offline --shared " + shell_quote(shared_arg) +
                             " --dest " + shell_quote(to) + " >" + shell_quote(log) + " 2>&1");
  };
  ASSERT_EQ(run(shared, dest), 0) << ss::test::read_file(log);
  const std::string out = dest + "/raft-small.h5";
  ASSERT_TRUE(test::file_exists(out)) << ss::test::read_file(log);
  {
    const WeightStore ws = WeightStore::load(out);
    EXPECT_EQ(ws.attr("source_sha256"), ss::test::read_file(shared + "/weights/SHA256SUMS").substr(0, 64));
    EXPECT_EQ(ws.tensors().size(), 106u);
  }
  const auto first_write = std::filesystem::last_write_time(out);
  ASSERT_EQ(run(shared, dest), 0) << ss::test::read_file(log);
  EXPECT_NE(ss::test::read_file(log).find("raft-small.h5 is up to date"), std::string::npos) << ss::test::read_file(log);
  EXPECT_EQ(std::filesystem::last_write_time(out), first_write) << "an up-to-date file was rewritten";

  // A damaged copy next to the genuine SHA256SUMS: refused, nothing written, non-zero exit.
  const std::string bad_shared = test::cache_dir() + "/get_weights_bad_shared";
  std::filesystem::remove_all(bad_shared);
  std::filesystem::create_directories(bad_shared + "/weights");
  std::string bytes = ss::test::read_file(pth);
  bytes[bytes.size() / 2] ^= 0x01;
  std::ofstream(bad_shared + "/weights/raft-small.pth", std::ios::binary) << bytes;
  std::filesystem::copy_file(shared + "/weights/SHA256SUMS", bad_shared + "/weights/SHA256SUMS");
  const std::string bad_dest = test::cache_dir() + "/get_weights_bad_dest";
  std::filesystem::remove_all(bad_dest);
  EXPECT_NE(run(bad_shared, bad_dest), 0) << ss::test::read_file(log);
  EXPECT_NE(ss::test::read_file(log).find("does not match the published"), std::string::npos) << ss::test::read_file(log);
  EXPECT_FALSE(test::file_exists(bad_dest + "/raft-small.h5"));
  std::filesystem::remove_all(bad_shared);
}

// The committed RAFT fixtures are what weights-tools/make_raft_fixtures.py
// makes (the generator itself asserts its step-by-step run equals torchvision's
// forward). Skips when this torch is not the one the fixtures were made with.
TEST(RaftFixtures, CommittedFilesAreWhatTheGeneratorMakes) {
  std::string why;
  const std::string& py = python(&why);
  if (py.empty()) GTEST_SKIP() << "needs Debian torch: " << why;
  const std::string log = test::cache_dir() + "/raft_fixtures_verify.log";
  const int rc = test::run_command(py + " " + shell_quote(tools() + "/make_raft_fixtures.py") + " --verify --out-dir " +
                                   shell_quote(test::fixture_dir()) + " >" + shell_quote(log) + " 2>&1");
  if (rc == 4) GTEST_SKIP() << "fixtures were made with another torch/torchvision version";
  EXPECT_EQ(rc, 0) << ss::test::read_file(log);
}

// weights-tools/raft_reference.py on the committed fixtures, repackaged as the
// official files are (legacy torch.save, authors' names, "module."), must give
// the golden flow: this covers its padding/unpadding and, for RAFT-large, the
// name-mapping load path that the official raft-small never takes.
TEST(RaftReferencePy, ReproducesTheGoldenFlowFromAnAuthorsStyleCheckpoint) {
  std::string why;
  const std::string& py = python(&why);
  if (py.empty()) GTEST_SKIP() << "needs Debian torch: " << why;
  for (const std::string v : {"small", "large"}) {
    SCOPED_TRACE(v);
    const std::string d = test::cache_dir() + "/reference_on_fixture_" + v;
    std::filesystem::remove_all(d);
    ASSERT_EQ(test::run_command(py + " " + shell_quote(tools() + "/fixture_to_checkpoint.py") + " " + v + " " +
                                shell_quote(d)),
              0);
    const std::string flo = d + "/flow.flo";
    ASSERT_EQ(test::run_command(py + " " + shell_quote(tools() + "/raft_reference.py") + " --checkpoint " +
                                shell_quote(d + "/raft_" + v + ".pth") + " --img1 " + shell_quote(d + "/image1.png") +
                                " --img2 " + shell_quote(d + "/image2.png") + " --iters 4 --out " + shell_quote(flo) +
                                " >/dev/null"),
              0);
    const test::GoldenFile g = test::GoldenFile::load(test::fixture_dir() + "/raft_" + v + "_random_golden.h5");
    ASSERT_EQ(g.attr_int("iters"), 4);
    const nn::Tensor want = g.get("flow").tensor();  // (2, H, W)
    const nn::Tensor got = io::read_flo(flo);         // (2, H, W)
    ASSERT_EQ(got.c(), 2);
    ASSERT_EQ(got.h(), want.h());
    ASSERT_EQ(got.w(), want.w());
    double max_d = 0;
    for (int c = 0; c < 2; ++c)
      for (int y = 0; y < want.h(); ++y)
        for (int x = 0; x < want.w(); ++x) max_d = std::max(max_d, double(std::fabs(got.at(c, y, x) - want.at(c, y, x))));
    // Bit-identical on the machine that made the fixtures (same torch, same ops);
    // the margin is for other CPUs' vector paths inside torch.
    std::cout << "[raft_reference " << v << " on fixture] max |flow - golden| " << max_d << " px\n";
    EXPECT_LE(max_d, 1e-4);
  }
}

// The download path of fetch_weights.py against a local HTTP server (no
// internet needed): models.zip extraction and conversion, idempotence, sha256
// prefix and HTML-page refusals, and the one-line "no internet" report.
TEST(GetWeights, DownloadPathAgainstALocalServer) {
  std::string why;
  const std::string& py = python(&why);
  if (py.empty()) GTEST_SKIP() << "needs Debian torch: " << why;
  const std::string log = test::cache_dir() + "/check_fetch.log";
  const std::string shared = test::shared_dir();
  const int rc = test::run_command(py + " " + shell_quote(tools() + "/check_fetch.py") +
                                   (shared.empty() ? "" : " " + shell_quote(shared)) + " >" + shell_quote(log) +
                                   " 2>&1");
  EXPECT_EQ(rc, 0) << ss::test::read_file(log);
}
