// Pins what `flow`, `blur`, `estimate`, `tamper` and `eval` write, bit for
// bit, so that a restructuring (issue "A house a newcomer can live in") that
// claims "no change in behaviour" is checked, not hoped.
//
// Each output is reduced to a 64-bit FNV-1a fingerprint of its content:
//   .flo, .csv         the bytes;
//   .png               the decoded pixels (not the encoder's bytes);
//   .h5                every dataset's name, shape and stored bytes (HDF5's
//                      own headers carry times);
//   .json              the parsed document with paths cut to their file
//                      names (scratch folders and checkouts differ), dumped
//                      again: numbers round-trip exactly, so any bit moves it.
// The fingerprints are in tests/data/output_pins.json, per kernel ISA: the
// kernels' results differ in the last bits between ISAs (FMA order, tile
// size), so the CLI runs with SHUTTERSCOPE_ISA forced to avx2 where the CPU
// has it (every AVX-512 CPU does too) and to scalar elsewhere, on 2 threads.
// A fingerprint is 8 bytes: it says whether an output changed and nothing
// of what it holds.
//
// A change that is meant to change outputs records new pins, and says so in
// its commit:  SHUTTERSCOPE_UPDATE_PINS=1 build/ss_tests --gtest_filter='OutputPins.*'
// (SHUTTERSCOPE_PIN_ISA=scalar records the scalar column).
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "kernels/isa.h"
#include "nn/hdf5_util.h"
#include "tests/test_env.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Fnv64 {
  uint64_t h = 1469598103934665603ull;
  void add(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  }
  void add(const std::string& s) { add(s.data(), s.size()); }
  std::string hex() const {
    char b[17];
    std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(h));
    return b;
  }
};


// Absolute paths and scratch folders differ between checkouts: keep the file name.
void cut_paths(json& j) {
  if (j.is_object() || j.is_array()) {
    for (auto& v : j) cut_paths(v);
  } else if (j.is_string()) {
    const std::string s = j.get<std::string>();
    if (s.find('/') != std::string::npos) j = fs::path(s).filename().string();
  }
}

std::string h5_fingerprint(const fs::path& p) {
  const ss::nn::h5::Id file(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (file.id < 0) return "unreadable";
  Fnv64 f;
  const std::string err = ss::nn::h5::for_each_dataset(file.id, [&](const ss::nn::h5::DatasetInfo& d) {
    f.add(std::string(d.name));
    size_t n = 1;
    for (int64_t s : d.shape) f.add(&s, sizeof s), n *= size_t(s);
    std::vector<unsigned char> bytes(n * d.type_size);
    const ss::nn::h5::Id type(H5Dget_type(d.dataset), H5Tclose);
    if (H5Dread(d.dataset, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data()) < 0) return std::string("read");
    f.add(bytes.data(), bytes.size());
    return std::string();
  });
  return err.empty() ? f.hex() : "unreadable: " + err;
}

std::string fingerprint(const fs::path& p) {
  if (!fs::exists(p)) return "missing";
  Fnv64 f;
  const std::string ext = p.extension().string();
  if (ext == ".png") {
    const cv::Mat m = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
    if (m.empty()) return "unreadable";
    f.add(std::to_string(m.rows) + "x" + std::to_string(m.cols) + "x" + std::to_string(m.type()));
    for (int y = 0; y < m.rows; ++y) f.add(m.ptr(y), m.cols * m.elemSize());
  } else if (ext == ".h5") {
    return h5_fingerprint(p);
  } else if (ext == ".json") {
    json j = json::parse(ss::test::read_file(p), nullptr, false);
    if (j.is_discarded()) return "unparsable";
    cut_paths(j);
    f.add(j.dump());
  } else {
    f.add(ss::test::read_file(p));
  }
  return f.hex();
}

// The ISA whose pins apply here, and "" (with the reason) where none can.
std::string pin_isa(std::string* why) {
#if defined(__x86_64__)
  if (const char* e = std::getenv("SHUTTERSCOPE_PIN_ISA")) return e;
  return ss::kernels::isa_supported(ss::kernels::Isa::Avx2) ? "avx2" : "scalar";
#else
  // GCC contracts a*b+c into FMA on targets whose baseline has it, so even
  // the scalar path's bits differ from x86-64's: the pins are x86-64's.
  *why = "the output pins are recorded on x86-64 (other targets round differently)";
  return "";
#endif
}

fs::path pins_file() { return fs::path(ss::test::fixture_dir()) / "output_pins.json"; }

bool updating() {
  const char* e = std::getenv("SHUTTERSCOPE_UPDATE_PINS");
  return e && std::string(e) == "1";
}

class OutputPins : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string why;
    isa_ = pin_isa(&why);
    if (isa_.empty()) GTEST_SKIP() << why;
    raft_ = ss::test::official_raft_small_h5(&why);
    if (raft_.empty()) GTEST_SKIP() << why;
    dir_ = ss::test::scratch_dir("output_pins");
  }

  // Runs the CLI on 2 threads with the pinned ISA; returns its exit status.
  // SHUTTERSCOPE_PIN_CLI runs another build's executable instead (to record
  // the pins of the code before a restructuring with this test).
  int cli(const std::string& args, bool threads = true, const std::string& thread_count = "2") {
    const std::string log = (fs::path(dir_) / "cli.log").string();
    const char* other = std::getenv("SHUTTERSCOPE_PIN_CLI");
    const int rc = ss::test::run_command("SHUTTERSCOPE_ISA=" + isa_ + " " + (other ? other : ss::test::cli_path()) + " " + args +
                                         (threads ? " --threads " + thread_count : "") + " >>" + log + " 2>&1");
    return rc;
  }
  std::string out(const std::string& name) const { return (fs::path(dir_) / name).string(); }

  // Compares (or, when updating, records) the fingerprint of each output.
  void check(const std::string& group, const std::vector<std::string>& names) {
    json pins = fs::exists(pins_file()) ? json::parse(ss::test::read_file(pins_file())) : json::object();
    for (const auto& n : names) {
      const std::string got = fingerprint(out(n));
      const std::string key = group + "/" + n;
      if (updating()) {
        pins[isa_][key] = got;
        continue;
      }
      ASSERT_TRUE(pins.contains(isa_) && pins[isa_].contains(key))
          << "no pin for " << key << " on ISA " << isa_ << " in " << pins_file()
          << ": record them with SHUTTERSCOPE_UPDATE_PINS=1 (see the header of this file)";
      EXPECT_EQ(pins[isa_][key].get<std::string>(), got) << key << " changed on ISA " << isa_;
    }
    if (updating()) {
      std::ofstream f(pins_file());
      f << pins.dump(2) << "\n";
    }
  }

  // A procedural-texture clip with a known alpha, made by `synth` itself.
  std::string clip(const std::string& name, const std::string& extra = "", const std::string& alpha = "0.24") {
    const std::string c = out(name);
    EXPECT_EQ(cli("synth " + c + " --width 320 --height 240 --frames 6 --alpha " + alpha + " --pan-x 16 --pan-y 4 "
                  "--objects 1 --seed 5 --quiet " + extra,
                  /*threads=*/false),
              0);
    return c;
  }

  std::string isa_, raft_, dir_;
};

TEST_F(OutputPins, FlowOnSintelAndFlyingChairs) {
  const std::string shared = ss::test::shared_dir();
  if (shared.empty()) GTEST_SKIP() << "../shared (Sintel and FlyingChairs frames) is absent";
  std::vector<fs::path> sintel;
  for (const auto& e : fs::directory_iterator(fs::path(shared) / "data/raft-demo-frames")) sintel.push_back(e.path());
  std::sort(sintel.begin(), sintel.end());
  ASSERT_GE(sintel.size(), 2u);
  const fs::path chairs = fs::path(shared) / "data/flyingchairs";
  ASSERT_EQ(cli("flow " + sintel[0].string() + " " + sintel[1].string() + " --weights " + raft_ + " -o " +
                out("sintel.flo") + " --png " + out("sintel.png")),
            0);
  ASSERT_EQ(cli("flow " + (chairs / "11439_img1.ppm").string() + " " + (chairs / "11439_img2.ppm").string() +
                " --weights " + raft_ + " -o " + out("chairs.flo")),
            0);
  check("flow", {"sintel.flo", "sintel.png", "chairs.flo"});
}

TEST_F(OutputPins, BlurAlongFlowAlongDirectionAndPaperNet) {
  const std::string c = clip("clip");
  const std::string f0 = c + "/frame_00000.png", f1 = c + "/frame_00001.png";
  ASSERT_EQ(cli("flow " + f0 + " " + f1 + " --weights " + raft_ + " -o " + out("pair.flo")), 0);
  ASSERT_EQ(cli("blur " + f0 + " --along " + out("pair.flo") + " -o " + out("along.h5") + " --png " + out("along.png")),
            0);
  ASSERT_EQ(cli("blur " + f0 + " --direction 30 -o " + out("direction.h5")), 0);
  ASSERT_EQ(cli("blur " + f0 + " --weights " + ss::test::source_dir() + "/weights/blurnet.h5 -o " + out("paper.h5") +
                " --png " + out("paper.png")),
            0);
  check("blur", {"pair.flo", "along.h5", "along.png", "direction.h5", "paper.h5", "paper.png"});
}

TEST_F(OutputPins, EstimateWithBothBlurSources) {
  const std::string c = clip("clip");
  ASSERT_EQ(cli("estimate " + c + " --weights " + raft_ + " --quiet --json " + out("guided.json") + " --csv " +
                out("guided.csv") + " --viz " + out("viz")),
            0);
  // The paper's net is undertrained: whatever its verdict, the report is pinned.
  cli("estimate " + c + " --weights " + raft_ + " --blur paper --quiet --json " + out("paper.json") + " --csv " +
      out("paper.csv"));
  // The verdicts without an alpha: too little blur, and blur the motion
  // does not explain (a stabilised clip).
  cli("estimate " + clip("low", "", "0.02") + " --weights " + raft_ + " --quiet --json " + out("low.json"));
  cli("estimate " + clip("stabilised", "--stabilise") + " --weights " + raft_ + " --quiet --json " +
      out("stabilised.json"));
  check("estimate", {"guided.json", "guided.csv", "viz/alpha_timeline.png", "viz/patch_fields.png", "paper.json",
                     "low.json", "stabilised.json"});
}

// The README's demo (scripts/demo.sh): a held-out photo, alpha 0.24.
TEST_F(OutputPins, EstimateOnTheDemoClip) {
  const std::string shared = ss::test::shared_dir();
  if (shared.empty()) GTEST_SKIP() << "../shared (the demo's photo) is absent";
  const std::string photo = shared + "/data/images/bsds500-test/100007.jpg";
  ASSERT_TRUE(fs::exists(photo)) << photo;
  const std::string c = out("demo");
  ASSERT_EQ(cli("synth " + c + " --source " + photo + " --width 320 --height 240 --frames 8 --fps 15 --alpha 0.24 "
                "--pan-x 20 --pan-y 5 --objects 1 --object-speed 6 --seed 3",
                /*threads=*/false),
            0);
  ASSERT_EQ(cli("estimate " + c + " --weights " + raft_ + " --fps 15 --quiet --json " + out("demo.json") + " --csv " +
                out("demo.csv") + " --viz " + out("viz")),
            0);
  check("demo", {"demo/frame_00000.png", "demo.json", "demo.csv", "viz/patch_fields.png", "viz/flow.png",
                 "viz/blur.png"});
}

TEST_F(OutputPins, TamperAndEval) {
  fs::create_directories(out("set"));
  const std::string c = clip("set/a024", "--delete-factor 2 --delete-from 2 --delete-to 4");
  clip("set/b024");
  cli("tamper " + c + " --weights " + raft_ + " --quiet --json " + out("tamper.json") + " --plot " +
      out("tamper.png"));
  ASSERT_EQ(cli("eval " + out("set") + " --weights " + raft_ + " --patch-grid 20,30 --angle-grid 5 --variants --quiet "
                "--json " + out("eval.json") + " --csv " + out("eval.csv")),
            0);
  check("tamper_eval", {"tamper.json", "tamper.png", "eval.json", "eval.csv"});
}

// Issue "Audit trace, embedded builds": the default mode is deterministic.
// flow, blur and estimate on the CPU's own best ISA (not forced), run on 1
// thread and twice on 2: every output identical.
TEST_F(OutputPins, IdenticalAcrossRunsAndThreadCounts) {
  const std::string c = clip("clip");
  const std::string f0 = c + "/frame_00000.png", f1 = c + "/frame_00001.png";
  std::map<std::string, std::string> first;
  for (const std::string threads : {"1", "2", "2"}) {
    std::map<std::string, std::string> got;
    const std::string tag = "t" + threads + "_";
    auto run = [&](const std::string& args) {
      const std::string log = out("determinism.log");
      return ss::test::run_command(ss::test::cli_path() + " " + args + " --threads " + threads + " >>" + log + " 2>&1");
    };
    ASSERT_EQ(run("flow " + f0 + " " + f1 + " --weights " + raft_ + " -o " + out(tag + "pair.flo")), 0);
    ASSERT_EQ(run("blur " + f0 + " --along " + out(tag + "pair.flo") + " -o " + out(tag + "along.h5")), 0);
    ASSERT_EQ(run("estimate " + c + " --weights " + raft_ + " --quiet --json " + out(tag + "estimate.json")), 0);
    for (const char* n : {"pair.flo", "along.h5", "estimate.json"}) got[n] = fingerprint(out(tag + n));
    if (first.empty()) {
      first = got;
      continue;
    }
    for (const auto& [name, fp] : got) EXPECT_EQ(fp, first[name]) << name << " differs on " << threads << " threads";
  }
}

}  // namespace
