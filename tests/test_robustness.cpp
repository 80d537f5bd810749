// Regression tests for what the sanitizers and the fuzz targets found
// (docs/ROBUSTNESS.md). Each reproduces one bug; the fuzz corpus keeps the
// crashing input too (tests/fuzz/corpus/*/crash_*, replayed as FuzzCorpus.*).
#include <gtest/gtest.h>
#include <hdf5.h>

#include <sys/resource.h>

#include <algorithm>
#include <csignal>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/error.h"
#include "estimator/input/io.h"
#include "nn/arena.h"
#include "nn/heap.h"
#include "nn/weights.h"
#include "tests/test_env.h"

using namespace ss;

namespace {

std::string flo_header(int32_t w, int32_t h) {
  const float tag = 202021.25f;
  std::string s(12, '\0');
  std::memcpy(&s[0], &tag, 4);
  std::memcpy(&s[4], &w, 4);
  std::memcpy(&s[8], &h, 4);
  return s;
}

void write(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f << bytes;
}

}  // namespace

// A .flo header claiming 100000 x 100000 (the largest the reader takes) on a
// 12-byte file: read_flo allocated the whole 80 GB tensor before reading the
// first row, so the file gave std::bad_alloc (exit 1, "internal error")
// instead of the BadInput it is, or took the machine's memory where the
// allocation succeeded. The size is now checked against the file first.
TEST(Robustness, FloHeaderLargerThanFileIsBadInputWithoutAllocating) {
  const std::string dir = test::scratch_dir("robustness");
  const std::string p = dir + "/huge.flo";
  write(p, flo_header(100000, 100000));
  try {
    io::read_flo(p);
    FAIL() << "a 12-byte .flo was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadInput) << e.what();
    EXPECT_NE(std::string(e.what()).find("truncated .flo file"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("100000x100000"), std::string::npos) << e.what();
  }
  // One byte short of a 3x2 flow is refused; exactly enough, or more, is read.
  std::string body(3 * 2 * 8, '\0');
  for (size_t i = 0; i < body.size() / 4; ++i) {
    const float v = float(i) - 2.5f;
    std::memcpy(&body[4 * i], &v, 4);
  }
  write(p, flo_header(3, 2) + body.substr(0, body.size() - 1));
  EXPECT_THROW(io::read_flo(p), Error);
  for (const std::string& tail : {std::string(), std::string("trailing")}) {
    write(p, flo_header(3, 2) + body + tail);
    const nn::Tensor t = io::read_flo(p);
    ASSERT_EQ(t.w(), 3);
    ASSERT_EQ(t.h(), 2);
    EXPECT_EQ(t.at(0, 0, 0), -2.5f);
    EXPECT_EQ(t.at(1, 0, 0), -1.5f);
    EXPECT_EQ(t.at(1, 1, 2), 8.5f);
  }
}

namespace {

// A shutterscope weight file whose one float32 dataset, "w", has the given
// dims and no data written: HDF5 allocates no storage for it, so the file
// stays a few KB whatever the dims claim, as a corrupt header would.
void write_claiming_store(const std::string& path, std::vector<hsize_t> dims) {
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(f, 0) << path;
  auto attr = [&](const char* key, const char* value) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, std::strlen(value) + 1);
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(f, key, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, value);
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
  };
  attr("format", "shutterscope-weights");
  attr("format_version", "1");
  attr("model", "fuzz");
  const hid_t sp = H5Screate_simple(int(dims.size()), dims.data(), nullptr);
  const hid_t d = H5Dcreate2(f, "w", H5T_IEEE_F32LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(d, 0);
  H5Dclose(d);
  H5Sclose(sp);
  H5Fclose(f);
}

}  // namespace

// A weight file whose dataset header claims more values than the file can
// hold: WeightStore::load resized the tensor to the claim before reading, so
// 2^54 values gave std::bad_alloc (exit 1, "internal error"/"out of
// memory") and 2^40 tried to allocate 4 TB, where the file is just corrupt
// (found by tests/fuzz/fuzz_weights.cpp; its input is in the corpus as
// crash_huge_dataset.h5). Now both are BadWeights, naming the dataset, and a
// file that holds its data still loads.
TEST(Robustness, WeightDatasetLargerThanFileIsBadWeights) {
  const std::string dir = test::scratch_dir("robustness");
  struct Case {
    std::vector<hsize_t> dims;
    const char* says;
  };
  for (const Case& c : {Case{{hsize_t(1) << 27, hsize_t(1) << 27}, "more than 2^40 values"},
                        Case{{hsize_t(1) << 20, hsize_t(1) << 20}, "more than the"}}) {
    const std::string p = dir + "/claim.h5";
    write_claiming_store(p, c.dims);
    try {
      nn::WeightStore::load(p);
      ADD_FAILURE() << "a store claiming " << c.dims[0] << "x" << c.dims[1] << " values loaded";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::BadWeights) << e.what();
      EXPECT_NE(std::string(e.what()).find("dataset 'w' claims"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
    }
  }
  // Unwritten but small: HDF5 gives the fill value (0), and the file holds
  // its few bytes, so it loads.
  const std::string p = dir + "/small.h5";
  write_claiming_store(p, {3, 2});
  const nn::WeightStore ws = nn::WeightStore::load(p);
  ASSERT_EQ(ws.get("w").data.size(), 6u);
  EXPECT_EQ(ws.get("w").data[5], 0.0f);
}

// A disk that fills up mid-write, made with a file-size limit (RLIMIT_FSIZE,
// with SIGXFSZ ignored, so a write past it fails with EFBIG as a write to a
// full disk fails with ENOSPC). The stream writers checked their stream
// before closing it, and a short file (libstdc++ buffers writes under 1 KB)
// is written only by that close: a 600-byte JSON under a 256-byte limit was
// renamed into place cut to 256 bytes and reported as written. Now every
// writer is an error with no file under the final name and no temporary
// left beside it.
namespace {

class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    getrlimit(RLIMIT_FSIZE, &saved_);
    old_handler_ = std::signal(SIGXFSZ, SIG_IGN);
    rlimit r = saved_;
    r.rlim_cur = bytes;
    ok_ = setrlimit(RLIMIT_FSIZE, &r) == 0;
  }
  ~FileSizeLimit() {
    setrlimit(RLIMIT_FSIZE, &saved_);
    std::signal(SIGXFSZ, old_handler_);
  }
  bool ok() const { return ok_; }

 private:
  rlimit saved_{};
  void (*old_handler_)(int) = nullptr;
  bool ok_ = false;
};

// A side x side image: incompressible noise (so its PNG outgrows a small
// file-size limit), or one grey level.
ss::RgbImage test_image(int side, bool noise, uint8_t grey = 77) {
  ss::RgbImage img;
  img.width = img.height = side;
  img.rgb.assign(std::size_t(side) * side * 3, grey);
  if (noise)
    for (std::size_t i = 0; i < img.rgb.size(); ++i) img.rgb[i] = uint8_t((i * 2654435761u) >> 24);
  return img;
}

template <class Write>
void expect_write_fails_cleanly(const std::string& dir, const std::string& path, Write write) {
  const auto before = test::file_names_in(dir);
  try {
    write();
    ADD_FAILURE() << path << " was reported written under a 256-byte file-size limit (" << std::filesystem::file_size(path)
                  << " bytes on disk)";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::OutputFailed) << e.what();
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << "names the file: " << e.what();
  }
  EXPECT_EQ(test::file_names_in(dir), before) << "a partial or temporary file was left beside " << path;
}

}  // namespace

TEST(Robustness, DiskFullMidWriteIsAnErrorAndLeavesNoFile) {
  const std::string dir = test::scratch_dir("robustness");
  nlohmann::json doc;
  for (int i = 0; i < 30; ++i) doc["key_" + std::to_string(i)] = "value";  // ~600 bytes: written at close
  nn::Tensor flow = nn::Tensor::zeros({2, 64, 64});                          // 32,780 bytes of .flo
  const ss::RgbImage img = test_image(256, /*noise=*/true);
  {
    FileSizeLimit limit(256);
    ASSERT_TRUE(limit.ok()) << "cannot set RLIMIT_FSIZE";
    expect_write_fails_cleanly(dir, dir + "/report.json", [&] { io::write_json(dir + "/report.json", doc); });
    expect_write_fails_cleanly(dir, dir + "/flow.flo", [&] { io::write_flo(dir + "/flow.flo", flow); });
    expect_write_fails_cleanly(dir, dir + "/picture.png", [&] { io::save_rgb(img, dir + "/picture.png"); });
  }
  // Without the limit the same writes succeed: the limit was the only cause.
  io::write_json(dir + "/report.json", doc);
  io::write_flo(dir + "/flow.flo", flow);
  io::save_rgb(img, dir + "/picture.png");
  EXPECT_GT(std::filesystem::file_size(dir + "/report.json"), 256u);
  EXPECT_EQ(std::filesystem::file_size(dir + "/flow.flo"), 12u + 64 * 64 * 8);
}

// The same through the command line: `flow` under `ulimit -f` is one line
// and exit 7, and writes nothing.
TEST(Robustness, DiskFullMidWriteThroughTheCliIsExit7AndOneLine) {
  const std::string dir = test::scratch_dir("robustness");
  const ss::RgbImage img = test_image(64, /*noise=*/true);
  io::save_rgb(img, dir + "/a.png");
  io::save_rgb(img, dir + "/b.png");
  const std::string weights = test::fixture_dir() + "/raft_small_random_weights.h5";
  const auto before = test::file_names_in(dir);
  // `ulimit -f 4`: 2 or 4 KB (the shell's blocks are 512 or 1024 bytes), far
  // below the 32 KB .flo; `trap '' XFSZ` is inherited by the CLI, so the
  // write fails instead of the signal killing the process.
  const test::CliRun r = test::run_cli("flow " + dir + "/a.png " + dir + "/b.png -o " + dir + "/out.flo --weights " +
                                           weights + " --iters 1 --threads 1",
                                       dir, "trap '' XFSZ; ulimit -f 4;");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.out << r.err;
  EXPECT_NE(r.err.find("cannot write " + dir + "/out.flo"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_EQ(test::file_names_in(dir), before) << "the CLI left a partial or temporary .flo";
}

// Frames too large for the machine (issue 15: 8000x8000). The arena is
// mapped lazily, so nothing refused it: the run went on until the kernel
// swapped or killed it. Arena::reserve now compares its plan with the
// memory available (MemAvailable, the address-space limit, the cgroup's
// limit) and refuses in one line.
#if defined(__SANITIZE_ADDRESS__)
#define SS_UNDER_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SS_UNDER_ASAN 1
#endif
#endif

TEST(Robustness, ArenaLargerThanTheAvailableMemoryIsRefused) {
#if defined(SS_UNDER_ASAN)
  GTEST_SKIP() << "AddressSanitizer maps terabytes of shadow memory: an address-space limit cannot be tried under it";
#else
  rlimit saved{};
  ASSERT_EQ(getrlimit(RLIMIT_AS, &saved), 0);
  const std::size_t headroom = std::size_t(256) << 20;
  rlimit r = saved;
  r.rlim_cur = nn::address_space_bytes() + headroom;
  ASSERT_EQ(setrlimit(RLIMIT_AS, &r), 0);
  const std::size_t avail = nn::available_memory_bytes();
  nn::Arena small, large;
  std::string msg;
  ErrorKind kind = ErrorKind::Internal;
  try {
    small.reserve(std::size_t(16) << 20);  // fits
    large.reserve(std::size_t(4) << 30);   // 4 GiB under 256 MiB of room
    msg = "a 4 GiB arena was reserved under a 256 MiB address-space headroom";
  } catch (const Error& e) {
    kind = e.kind();
    msg = e.what();
  }
  setrlimit(RLIMIT_AS, &saved);
  // glibc may trim the heap's free top between the two reads of
  // /proc/self/statm, so the room it sees can be a few pages more than
  // `headroom`; without the limit counted it would be the machine's GBs.
  EXPECT_LE(avail, headroom + (std::size_t(1) << 20)) << "the address-space limit is not counted";
  EXPECT_GT(avail, headroom / 2);
  EXPECT_EQ(small.capacity(), std::size_t(16) << 20);
  EXPECT_EQ(kind, ErrorKind::BadInput) << msg;
  EXPECT_NE(msg.find("needs 4096 MiB of working memory"), std::string::npos) << msg;
  EXPECT_NE(msg.find("use smaller frames"), std::string::npos) << msg;
  EXPECT_EQ(large.capacity(), 0u);
#endif
}

// End to end: two 8000x8000 frames under `ulimit -v` (3 GB) are exit 5 in
// one line, before any network runs, and write nothing.
TEST(Robustness, EightThousandPixelFramesBeyondTheMemoryAreExit5) {
#if defined(SS_UNDER_ASAN)
  GTEST_SKIP() << "AddressSanitizer maps terabytes of shadow memory: `ulimit -v` cannot be used under it";
#else
  const std::string dir = test::scratch_dir("robustness");
  {
    const ss::RgbImage img = test_image(8000, /*noise=*/false, 120);  // 192 MB, freed before the CLI runs
    io::save_rgb(img, dir + "/a.png");
    io::save_rgb(img, dir + "/b.png");
  }
  const auto before = test::file_names_in(dir);
  const test::CliRun r = test::run_cli("flow " + dir + "/a.png " + dir + "/b.png -o " + dir + "/out.flo --weights " +
                                           test::fixture_dir() + "/raft_small_random_weights.h5 --threads 2",
                                       dir, "ulimit -v 3000000;");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::BadInput)) << r.out << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find("MiB of working memory for the network"), std::string::npos) << r.err;
  EXPECT_EQ(test::file_names_in(dir), before) << "the refused run left files";
#endif
}

// Zero-byte files where a video, an image and a weight file are expected
// (issue 15's catalogue): each one line, its own exit code, nothing written.
TEST(Robustness, ZeroByteInputsAreOneLineErrorsAndWriteNothing) {
  const std::string dir = test::scratch_dir("robustness");
  for (const char* name : {"empty.mp4", "empty.png", "empty.h5"}) write(dir + "/" + name, "");
  io::save_rgb(test_image(32, /*noise=*/false), dir + "/good.png");
  const std::string weights = test::fixture_dir() + "/raft_small_random_weights.h5";
  struct Case {
    std::string args;
    ErrorKind kind;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {"estimate " + dir + "/empty.mp4 --json " + dir + "/out.json --weights " + weights, ErrorKind::BadInput,
       "not a readable video"},
      {"tamper " + dir + "/empty.mp4 --json " + dir + "/out.json", ErrorKind::BadInput, "not a readable video"},
      {"flow " + dir + "/empty.png " + dir + "/good.png -o " + dir + "/out.flo --weights " + weights,
       ErrorKind::BadInput, "cannot decode image"},
      {"flow " + dir + "/good.png " + dir + "/good.png -o " + dir + "/out.flo --weights " + dir + "/empty.h5",
       ErrorKind::BadWeights, "not HDF5"},
  };
  const auto before = test::file_names_in(dir);
  for (const Case& c : cases) {
    const test::CliRun r = test::run_cli(c.args, dir);
    EXPECT_EQ(r.rc, exit_code(c.kind)) << c.args << "\n" << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(c.needle), std::string::npos) << r.err;
    EXPECT_EQ(test::file_names_in(dir), before) << c.args << " left a file";
  }
}

// A weight file with one NaN, or one Inf, in a tensor (issue 15's catalogue):
// the CLI refuses it before any compute (exit 4, one line naming the tensor).
TEST(Robustness, NanOrInfInTheWeightsIsExit4NamingTheTensor) {
  const std::string dir = test::scratch_dir("robustness");
  io::save_rgb(test_image(32, /*noise=*/false), dir + "/a.png");
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    const std::string w = dir + "/poisoned.h5";
    std::filesystem::copy_file(test::fixture_dir() + "/raft_small_random_weights.h5", w,
                               std::filesystem::copy_options::overwrite_existing);
    {
      const hid_t f = H5Fopen(w.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      ASSERT_GE(f, 0);
      const hid_t d = H5Dopen2(f, "cnet.conv1.weight", H5P_DEFAULT);
      ASSERT_GE(d, 0);
      std::vector<float> v(32 * 3 * 7 * 7);
      ASSERT_GE(H5Dread(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), 0);
      v[100] = bad;
      ASSERT_GE(H5Dwrite(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), 0);
      H5Dclose(d);
      H5Fclose(f);
    }
    const auto before = test::file_names_in(dir);
    const test::CliRun r =
        test::run_cli("flow " + dir + "/a.png " + dir + "/a.png -o " + dir + "/out.flo --weights " + w, dir);
    EXPECT_EQ(r.rc, exit_code(ErrorKind::BadWeights)) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find("tensor cnet.conv1.weight has 1 NaN/Inf values"), std::string::npos) << r.err;
    EXPECT_EQ(test::file_names_in(dir), before) << "a refused run left files";
  }
}

// Weight files on which Debian's libhdf5 1.10.8 itself crashes (SIGSEGV in
// H5HG_read: a memcpy of size -1 or 2^62, reading a variable-length string
// attribute), hangs (H5HG/H5C_protect on a collection it cannot load), or
// misbehaves (tests/fuzz/known_hdf5_crashes/README.md). Loaded in this
// process, two of them killed the tool and one hung it for minutes. The
// weight store now reads every file in a forked child (nn/child_process.h):
// each is BadWeights naming the file, and the caller goes on.
namespace {

class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old, had_ = true;
    if (value)
      setenv(name, value, 1);
    else
      unsetenv(name);
  }
  ~ScopedEnv() {
    if (had_)
      setenv(name_, old_.c_str(), 1);
    else
      unsetenv(name_);
  }

 private:
  const char* name_;
  std::string old_;
  bool had_ = false;
};

std::vector<std::string> known_hdf5_faults() {
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(test::source_dir() + "/tests/fuzz/known_hdf5_crashes"))
    if (e.path().extension() == ".h5") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

TEST(Hdf5LibraryFaults, EachIsBadWeightsAndTheCallerGoesOn) {
  const ScopedEnv timeout("SHUTTERSCOPE_HDF5_TIMEOUT_S", "2");
  const ScopedEnv isolated("SHUTTERSCOPE_HDF5_IN_PROCESS", nullptr);
  const std::vector<std::string> files = known_hdf5_faults();
  ASSERT_EQ(files.size(), 5u) << "tests/fuzz/known_hdf5_crashes/ changed: update this test and its README";
  for (const std::string& f : files) {
    try {
      nn::WeightStore::load(f);
      ADD_FAILURE() << f << " loaded";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::BadWeights) << f << ": " << e.what();
      EXPECT_NE(std::string(e.what()).find(f), std::string::npos) << e.what();
    }
    // The root attributes alone: some of these files have readable ones
    // (their fault is in a dataset's header), so either outcome is right
    // but a crash or another kind of error.
    try {
      nn::WeightStore::read_attrs(f);
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::BadWeights) << f << ": " << e.what();
    }
  }
  // And the process still reads a good file.
  EXPECT_EQ(nn::WeightStore::load(test::fixture_dir() + "/raft_small_random_weights.h5").attr("model"), "raft");
}

// The same through the command line: one line (under AddressSanitizer the
// child's own report of libhdf5's fault comes first), exit 4, no output.
TEST(Hdf5LibraryFaults, ACrashInsideLibhdf5IsExit4ThroughTheCli) {
  const std::string dir = test::scratch_dir("robustness");
  const ss::RgbImage img = test_image(64, /*noise=*/true);
  io::save_rgb(img, dir + "/a.png");
  const auto before = test::file_names_in(dir);
  const std::string w = test::source_dir() + "/tests/fuzz/known_hdf5_crashes/h5hg_read_negative_size.h5";
  const test::CliRun r = test::run_cli("flow " + dir + "/a.png " + dir + "/a.png -o " + dir + "/out.flo --weights " + w,
                                       dir, "SHUTTERSCOPE_HDF5_TIMEOUT_S=5");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::BadWeights)) << r.err;
  EXPECT_NE(r.err.find("weight file " + w + " is corrupt: reading it, the HDF5 library "), std::string::npos) << r.err;
#ifndef SS_UNDER_ASAN
  EXPECT_NE(r.err.find("crashed (signal 11"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
#endif
  EXPECT_EQ(test::file_names_in(dir), before) << "a refused run left files";
}

// The child's copy of a file equals this process's own read, tensor by
// tensor and bit for bit, for a stored and a deflate-compressed file.
TEST(WeightStore, ReadInAChildEqualsReadInThisProcess) {
  for (const std::string& f : {test::source_dir() + "/weights/blurlength.h5",
                               test::fixture_dir() + "/raft_small_random_weights.h5"}) {
    const nn::WeightStore child = [&] {
      const ScopedEnv isolated("SHUTTERSCOPE_HDF5_IN_PROCESS", nullptr);
      return nn::WeightStore::load(f);
    }();
    const nn::WeightStore here = [&] {
      const ScopedEnv in_process("SHUTTERSCOPE_HDF5_IN_PROCESS", "1");
      return nn::WeightStore::load(f);
    }();
    EXPECT_EQ(child.attrs(), here.attrs()) << f;
    ASSERT_EQ(child.tensors().size(), here.tensors().size()) << f;
    ASSERT_GT(here.tensors().size(), 5u) << f;
    for (const auto& kv : here.tensors()) {
      ASSERT_TRUE(child.has(kv.first)) << f << ": " << kv.first;
      const nn::WeightTensor& c = child.get(kv.first);
      EXPECT_EQ(c.dtype, kv.second.dtype) << kv.first;
      EXPECT_EQ(c.shape, kv.second.shape) << kv.first;
      ASSERT_EQ(c.data.size(), kv.second.data.size()) << kv.first;
      EXPECT_EQ(std::memcmp(c.data.data(), kv.second.data.data(), c.data.size() * sizeof(float)), 0) << kv.first;
    }
  }
}

// prefetch's read is used by the next load of the same file, and not for a
// file that has replaced it since: that one is read anew.
TEST(WeightStore, APrefetchedReadServesOnlyTheFileItRead) {
  const ScopedEnv isolated("SHUTTERSCOPE_HDF5_IN_PROCESS", nullptr);
  const std::string dir = test::scratch_dir("robustness");
  const std::string p = dir + "/w.h5";
  const std::string raft = test::fixture_dir() + "/raft_small_random_weights.h5";
  const std::string blur = test::source_dir() + "/weights/blurlength.h5";
  std::filesystem::copy_file(raft, p);
  nn::WeightStore::prefetch(p);
  EXPECT_EQ(nn::WeightStore::read_attrs(p).at("model"), "raft");  // finishes the prefetched read
  EXPECT_EQ(nn::WeightStore::load(p).tensors().size(), nn::WeightStore::load(raft).tensors().size());
  nn::WeightStore::prefetch(p);
  std::filesystem::remove(p);
  std::filesystem::copy_file(blur, p);  // another inode, size and time
  const nn::WeightStore now = nn::WeightStore::load(p);
  EXPECT_EQ(now.attr("model"), "blurlength");
  EXPECT_EQ(nn::WeightStore::read_attrs(p).at("model"), "blurlength");
  EXPECT_EQ(now.tensors().size(), nn::WeightStore::load(blur).tensors().size());
}
