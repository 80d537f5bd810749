// The output policy under faults (docs/ROBUSTNESS.md, "Output policy"), for
// every writer the commands have: Middlebury .flo, HDF5 (blur field, audit
// trace), PNG pictures, JSON and CSV reports.
//
// - A disk that fills at the N-th write, for every N up to the number of
//   writes the command makes (tests/fault/fault_shim.c, preloaded): exit 7,
//   one line, every old file intact, no temporary left.
// - Each output given as a FIFO, a symlink, /dev/full, and standard output.
// - SIGINT, SIGTERM and SIGKILL at 20 random points of `blur --png`,
//   `tamper --plot` and `estimate`: the documented exit, the old outputs or
//   the complete new ones, no temporary.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/error.h"
#include "core/image.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "tests/test_env.h"

namespace fs = std::filesystem;
using ss::ErrorKind;
using ss::exit_code;

namespace {

const std::string kOld = "the old file\n";

// A command under test: its arguments with @0, @1, ... where its outputs go.
struct Writer {
  std::string name;
  std::vector<std::string> outputs;  // file names, in @k order
  int ok_rc = 0;                     // the command's exit when nothing fails
  std::string args;                  // with @k placeholders and @in for the inputs' folder
};

std::string fill(std::string args, const std::string& in, const std::vector<std::string>& outs) {
  for (size_t k = outs.size(); k-- > 0;) {
    const std::string key = "@" + std::to_string(k);
    for (size_t p; (p = args.find(key)) != std::string::npos;) args.replace(p, key.size(), outs[k]);
  }
  for (size_t p; (p = args.find("@in")) != std::string::npos;) args.replace(p, 3, in);
  return args;
}

void write_bytes(const fs::path& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }

// A textured image of w x h and the same shifted 3 px.
std::pair<ss::RgbImage, ss::RgbImage> image_pair(int w, int h) {
  ss::RgbImage a;
  a.width = w;
  a.height = h;
  a.rgb.resize(size_t(w) * h * 3);
  std::mt19937 rng(7);
  for (auto& v : a.rgb) v = uint8_t(rng() & 0xff);
  ss::RgbImage b = a;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) b.rgb[(size_t(y) * w + x) * 3 + c] = a.rgb[(size_t(y) * w + (x + w - 3) % w) * 3 + c];
  return {a, b};
}

// Inputs for flow, blur and estimate: 48x32 ones, so that a command runs in
// tens of milliseconds and every write can be failed in turn, and larger
// ones (big.png, bigclip/) that keep a command busy long enough for the
// signals to land inside its work.
void write_images(const fs::path& dir) {
  const auto [a, b] = image_pair(48, 32);
  ss::io::save_rgb(a, (dir / "a.png").string());
  ss::io::save_rgb(b, (dir / "b.png").string());
  fs::create_directories(dir / "clip");
  for (int i = 0; i < 3; ++i) ss::io::save_rgb(i % 2 ? b : a, (dir / "clip" / ("f" + std::to_string(i) + ".png")).string());
  const auto [c, d] = image_pair(128, 96);
  ss::io::save_rgb(image_pair(192, 128).first, (dir / "big.png").string());
  fs::create_directories(dir / "bigclip");
  for (int i = 0; i < 8; ++i)
    ss::io::save_rgb(i % 2 ? d : c, (dir / "bigclip" / ("f" + std::to_string(i) + ".png")).string());
}

// A per-pair track with an interpolated middle (tamper --track, as
// TamperTrackCli writes one): tamper finds it suspicious.
void write_track(const fs::path& dir) {
  nlohmann::json frames = nlohmann::json::array();
  for (int i = 0; i < 60; ++i) {
    const double flow = i >= 20 && i < 40 ? 5.4 : 10.8, blur = 2.7 + 0.01 * (i % 5);
    frames.push_back({{"frame", i}, {"alpha_patch", blur / flow}, {"alpha_sd", 0.01}, {"still", false},
                      {"mean_flow_px", flow}, {"mean_blur_px", blur}});
  }
  std::ofstream(dir / "track.json") << nlohmann::json{{"frames", frames}, {"fps", 30.0}}.dump();
}

std::string raft_random() { return ss::test::fixture_dir() + "/raft_small_random_weights.h5"; }
std::string blurlength_weights() { return ss::test::source_dir() + "/weights/blurlength.h5"; }

std::vector<Writer> writers() {
  return {
      {"flo_png", {"out.flo", "out.png"}, 0, "flow @in/a.png @in/b.png -o @0 --png @1 --iters 2 --weights " + raft_random()},
      {"flo_trace", {"out.flo", "trace.h5"}, 0,
       "flow @in/a.png @in/b.png -o @0 --trace @1 --iters 1 --weights " + raft_random()},
      {"hdf5_png_trace", {"out.h5", "out.png", "trace.h5"}, 0,
       "blur @in/a.png --direction 0 --stride 16 -o @0 --png @1 --trace @2 --weights " + blurlength_weights()},
      {"json_png", {"out.json", "out.png"}, exit_code(ErrorKind::Suspicious),
       "tamper --track @in/track.json --quiet --json @0 --plot @1"},
      {"json_csv", {"out.json", "out.csv"}, 0,
       "estimate @in/clip --quiet --json @0 --csv @1 --weights " + raft_random() + " --blur-weights " +
           ss::test::fixture_dir() + "/blurnet_random_weights.h5"},
  };
}

void PrintTo(const Writer& w, std::ostream* os) { *os << w.name; }

struct Bench {
  fs::path root, in, out, tmp;
};

Bench bench(const std::string& area) {
  Bench b;
  b.root = ss::test::scratch_dir(area);
  b.in = b.root / "in";
  b.out = b.root / "out";
  b.tmp = b.root / "tmp";
  for (const auto& d : {b.in, b.out, b.tmp}) fs::create_directories(d);
  write_images(b.in);
  write_track(b.in);
  return b;
}

// Runs the CLI; `env` is put before it, TMPDIR always points at b.tmp.
ss::test::CliRun run(const Bench& b, const std::string& args, const std::string& env = "") {
  return ss::test::run_cli(args, b.root.string(), "TMPDIR=" + b.tmp.string() + " " + env);
}

std::vector<std::string> paths_in(const Bench& b, const Writer& w) {
  std::vector<std::string> p;
  for (const auto& o : w.outputs) p.push_back((b.out / o).string());
  return p;
}

// What a complete output of each kind starts with.
bool looks_complete(const std::string& name, const std::string& bytes) {
  const std::string ext = fs::path(name).extension().string();
  if (ext == ".flo") return bytes.size() > 12 && bytes.compare(0, 4, "PIEH") == 0;
  if (ext == ".h5") return bytes.size() > 8 && bytes.compare(0, 8, "\x89HDF\r\n\x1a\n") == 0;
  if (ext == ".png") return bytes.size() > 8 && bytes.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0;
  if (ext == ".json") return nlohmann::json::accept(bytes);
  if (ext == ".csv") return bytes.find(',') != std::string::npos && bytes.back() == '\n';
  return false;
}

int lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

int count_writes(const Bench& b, const Writer& w) {
  const fs::path count = b.root / "count.txt";
  const auto r = run(b, fill(w.args, b.in.string(), paths_in(b, w)),
                     "LD_PRELOAD=" SS_FAULT_SHIM_PATH " SS_FAULT_COUNT_FILE=" + count.string());
  EXPECT_EQ(r.rc, w.ok_rc) << r.err;
  for (const auto& p : paths_in(b, w)) EXPECT_TRUE(looks_complete(p, ss::test::read_file(p))) << p;
  return std::atoi(ss::test::read_file(count.string()).c_str());
}

class OutputFaults : public ::testing::TestWithParam<Writer> {};

// The disk fills at write N, for every N the command makes: each time exit
// 7 in one line, every old output as it was, nothing else in the folders.
TEST_P(OutputFaults, AFullDiskAtEveryWriteKeepsTheOldFiles) {
  const Writer& w = GetParam();
  const Bench b = bench("output_faults");
  const int writes = count_writes(b, w);
  ASSERT_GE(writes, int(w.outputs.size())) << "the shim saw no write: is it preloaded?";
  std::printf("%s: %d writes\n", w.name.c_str(), writes);
  for (int n = 1; n <= writes; ++n) {
    SCOPED_TRACE(w.name + ": the disk full from write " + std::to_string(n) + " of " + std::to_string(writes));
    for (const auto& p : paths_in(b, w)) write_bytes(p, kOld);
    const auto r = run(b, fill(w.args, b.in.string(), paths_in(b, w)), "LD_PRELOAD=" SS_FAULT_SHIM_PATH
                                                                        " SS_FAULT_FAIL_AT=" + std::to_string(n));
    EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
    EXPECT_EQ(lines(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("shutterscope: error: "), std::string::npos) << r.err;
    for (const auto& p : paths_in(b, w)) EXPECT_EQ(ss::test::read_file(p), kOld) << p;
    EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
    EXPECT_TRUE(fs::is_empty(b.tmp));
  }
  // Without old files, a failure leaves no file at all.
  for (const auto& p : paths_in(b, w)) fs::remove(p);
  const auto r = run(b, fill(w.args, b.in.string(), paths_in(b, w)),
                     "LD_PRELOAD=" SS_FAULT_SHIM_PATH " SS_FAULT_FAIL_AT=" + std::to_string(writes));
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_TRUE(fs::is_empty(b.out));
}

// A real full file system where the test may mount one (root, a kernel
// that allows tmpfs here): a 16 MiB tmpfs in the scratch folder, filled to
// the last page, holding the old outputs. Every command fails with exit 7
// and leaves them; with the filler gone, it succeeds.
struct TmpfsMount {
  fs::path at;
  bool mounted = false;
  explicit TmpfsMount(const fs::path& dir) : at(dir) {
    fs::create_directories(at);
    mounted = ::geteuid() == 0 &&
              ss::test::run_command("mount -t tmpfs -o size=16m tmpfs " + at.string() + " 2>/dev/null") == 0;
  }
  ~TmpfsMount() {
    if (mounted) ss::test::run_command("umount " + at.string());
  }
};

TEST_P(OutputFaults, ARealFullFileSystemKeepsTheOldFiles) {
  const Writer& w = GetParam();
  Bench b = bench("output_faults");
  const TmpfsMount disk(b.root / "disk");
  if (!disk.mounted) GTEST_SKIP() << "no tmpfs could be mounted here (needs root and a kernel that allows it); "
                                     "the shim's full-disk test covers every write";
  b.out = disk.at / "out";
  fs::create_directories(b.out);
  const auto p = paths_in(b, w);
  for (const auto& q : p) write_bytes(q, kOld);
  const std::string filler = (disk.at / "filler").string();
  ss::test::run_command("dd if=/dev/zero of=" + filler + " bs=4k 2>/dev/null");
  const auto r = run(b, fill(w.args, b.in.string(), p));
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_EQ(lines(r.err), 1) << r.err;
  for (const auto& q : p) EXPECT_EQ(ss::test::read_file(q), kOld) << q;
  EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
  fs::remove(filler);
  const auto ok = run(b, fill(w.args, b.in.string(), p));
  EXPECT_EQ(ok.rc, w.ok_rc) << ok.err;
  for (const auto& q : p) EXPECT_TRUE(looks_complete(q, ss::test::read_file(q))) << q;
}

// Reads a FIFO to its end on a thread of its own.
struct FifoReader {
  std::string bytes;
  std::thread t;
  explicit FifoReader(const std::string& path) {
    t = std::thread([this, path] { bytes = ss::test::read_file(path); });
  }
  void join() { t.join(); }
};

// Each output in turn a FIFO: streamed into it, the FIFO left a FIFO, the
// others written as files; no temporary anywhere.
TEST_P(OutputFaults, AFifoIsStreamedIntoAndStaysAFifo) {
  const Writer& w = GetParam();
  const Bench b = bench("output_faults");
  for (size_t k = 0; k < w.outputs.size(); ++k) {
    SCOPED_TRACE(w.outputs[k] + " as a FIFO");
    fs::remove_all(b.out);
    fs::create_directories(b.out);
    const auto p = paths_in(b, w);
    ASSERT_EQ(mkfifo(p[k].c_str(), 0644), 0);
    FifoReader reader(p[k]);
    const auto r = run(b, fill(w.args, b.in.string(), p));
    if (r.rc != w.ok_rc) {  // the reader still waits for a writer: let it go
      const int fd = ::open(p[k].c_str(), O_WRONLY | O_NONBLOCK);
      if (fd >= 0) ::close(fd);
    }
    reader.join();
    EXPECT_EQ(r.rc, w.ok_rc) << r.err;
    struct stat st {};
    ASSERT_EQ(::lstat(p[k].c_str(), &st), 0);
    EXPECT_TRUE(S_ISFIFO(st.st_mode));
    EXPECT_TRUE(looks_complete(p[k], reader.bytes)) << reader.bytes.size() << " bytes";
    for (size_t j = 0; j < p.size(); ++j)
      if (j != k) {
        EXPECT_TRUE(looks_complete(p[j], ss::test::read_file(p[j]))) << p[j];
      }
    EXPECT_EQ(ss::test::file_names_in(b.out.string()).size(), w.outputs.size());
    EXPECT_TRUE(fs::is_empty(b.tmp));
  }
}

// Each output a symlink into another folder: the file it points to gets
// the bytes, the link stays a link, the old file is replaced whole.
TEST_P(OutputFaults, ASymlinkStaysAndItsTargetIsWritten) {
  const Writer& w = GetParam();
  const Bench b = bench("output_faults");
  const fs::path real = b.root / "real";
  fs::create_directories(real);
  auto p = paths_in(b, w);
  for (size_t k = 0; k < p.size(); ++k) {
    write_bytes(real / w.outputs[k], kOld);
    fs::create_symlink(real / w.outputs[k], p[k]);
  }
  const auto r = run(b, fill(w.args, b.in.string(), p));
  EXPECT_EQ(r.rc, w.ok_rc) << r.err;
  for (size_t k = 0; k < p.size(); ++k) {
    EXPECT_TRUE(fs::is_symlink(p[k])) << p[k];
    EXPECT_TRUE(looks_complete(p[k], ss::test::read_file((real / w.outputs[k]).string()))) << w.outputs[k];
  }
  EXPECT_EQ(ss::test::file_names_in(real.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
  EXPECT_TRUE(fs::is_empty(b.tmp));
}

// Each output in turn /dev/full: exit 7, the device still a device, the
// other outputs' old files back.
TEST_P(OutputFaults, DevFullFailsAndTheOtherOutputsAreRolledBack) {
  const Writer& w = GetParam();
  const Bench b = bench("output_faults");
  for (size_t k = 0; k < w.outputs.size(); ++k) {
    SCOPED_TRACE(w.outputs[k] + " as /dev/full");
    auto p = paths_in(b, w);
    for (const auto& q : p) write_bytes(q, kOld);
    p[k] = "/dev/full";
    const auto r = run(b, fill(w.args, b.in.string(), p));
    EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
    EXPECT_EQ(lines(r.err), 1) << r.err;
    struct stat st {};
    ASSERT_EQ(::lstat("/dev/full", &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode));
    for (size_t j = 0; j < p.size(); ++j)
      if (j != k) {
        EXPECT_EQ(ss::test::read_file(p[j]), kOld) << p[j];
      }
    EXPECT_TRUE(fs::is_empty(b.tmp));
  }
}

// Each output in turn "-": its bytes alone on stdout, the command's own
// lines on stderr.
TEST_P(OutputFaults, DashIsStandardOutput) {
  const Writer& w = GetParam();
  const Bench b = bench("output_faults");
  for (size_t k = 0; k < w.outputs.size(); ++k) {
    SCOPED_TRACE(w.outputs[k] + " as -");
    fs::remove_all(b.out);
    fs::create_directories(b.out);
    auto p = paths_in(b, w);
    p[k] = "-";
    const auto r = run(b, fill(w.args, b.in.string(), p));
    EXPECT_EQ(r.rc, w.ok_rc) << r.err;
    EXPECT_TRUE(looks_complete(w.outputs[k], r.out)) << r.out.substr(0, 200);
    EXPECT_EQ(ss::test::file_names_in(b.out.string()).size(), w.outputs.size() - 1);
    EXPECT_TRUE(fs::is_empty(b.tmp));
  }
}

INSTANTIATE_TEST_SUITE_P(Writers, OutputFaults, ::testing::ValuesIn(writers()),
                         [](const auto& info) { return info.param.name; });

// `--json -` and `--json /dev/stdout` into a pipe, as `| python3 -m json.tool`
// reads it, as this user and (where the test runs as root) as nobody, who
// may not write /dev; /dev/stdout is still the link it was.
TEST(OutputPolicyCli, JsonToStdoutThroughAPipe) {
  const Bench b = bench("output_policy");
  fs::permissions(b.root, fs::perms::all);  // nobody writes parsed.json here
  const std::string cmd = ss::test::cli_path() + " tamper --track " + (b.in / "track.json").string() + " --quiet --json ";
  std::vector<std::string> users{""};
  if (::geteuid() == 0 && ss::test::run_command("setpriv --reuid=nobody --regid=nogroup --clear-groups true") == 0)
    users.push_back("setpriv --reuid=nobody --regid=nogroup --clear-groups ");
  for (const std::string& as : users)
    for (const std::string target : {"-", "/dev/stdout"}) {
      SCOPED_TRACE(target + (as.empty() ? " as this user" : " as nobody"));
      const std::string parsed = (b.root / "parsed.json").string();
      fs::remove(parsed);
      const int rc = ss::test::run_command("bash -c 'set -o pipefail; " + as + cmd + target +
                                           " 2>/dev/null | python3 -m json.tool > " + parsed + "'");
      EXPECT_EQ(rc, exit_code(ErrorKind::Suspicious));  // tamper's own exit, through the pipe
      EXPECT_TRUE(nlohmann::json::accept(ss::test::read_file(parsed)));
    }
  EXPECT_TRUE(fs::is_symlink("/dev/stdout"));
  EXPECT_EQ(fs::read_symlink("/dev/stdout"), fs::path("/proc/self/fd/1"));
}

// A finding is the tool working: on stdout, without "error:".
TEST(OutputPolicyCli, AFindingIsNotAnError) {
  const Bench b = bench("output_policy");
  const auto r = run(b, "tamper --track " + (b.in / "track.json").string() + " --quiet");
  EXPECT_EQ(r.rc, exit_code(ErrorKind::Suspicious));
  EXPECT_NE(r.out.find("shutterscope: finding: suspicious"), std::string::npos) << r.out;
  EXPECT_EQ(r.err.find("error"), std::string::npos) << r.err;
  // With the report on stdout, the finding moves to stderr.
  const auto s = run(b, "tamper --track " + (b.in / "track.json").string() + " --quiet --json -");
  EXPECT_TRUE(nlohmann::json::accept(s.out)) << s.out.substr(0, 200);
  EXPECT_NE(s.err.find("shutterscope: finding: suspicious"), std::string::npos) << s.err;
}

TEST(OutputPolicyCli, TwoOutputsToOnePlaceAreRefused) {
  const Bench b = bench("output_policy");
  const std::string j = (b.out / "x.json").string();
  const auto r = run(b, "tamper --track " + (b.in / "track.json").string() + " --quiet --json " + j + " --plot " + j);
  EXPECT_EQ(r.rc, exit_code(ErrorKind::OutputFailed)) << r.err;
  EXPECT_TRUE(fs::is_empty(b.out));
}

// In process: a batch whose second output cannot be written puts the first
// one's old file back; a temporary left by a killed run (a dead PID) is
// removed by the next write into that folder.
TEST(OutputPolicy, ABatchRollsBackAndStaleTemporariesGo) {
  const Bench b = bench("output_policy");
  const fs::path a = b.out / "a.json";
  write_bytes(a, kOld);
  pid_t dead = 999999;
  while (::kill(dead, 0) == 0 || errno == EPERM) --dead;
  const fs::path stale = b.out / (".a.tmp" + std::to_string(dead) + ".json");
  write_bytes(stale, "half");
  {
    ss::io::OutputBatch outs;
    ss::io::write_json(a.string(), nlohmann::json{{"new", true}});
    ss::io::write_json("/dev/full", nlohmann::json{{"new", true}});
    EXPECT_FALSE(fs::exists(stale));
    try {
      outs.commit();
      ADD_FAILURE() << "committed onto /dev/full";
    } catch (const ss::Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::OutputFailed);
      EXPECT_NE(std::string(e.what()).find("no file was changed"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(ss::test::read_file(a.string()), kOld);
  EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>{"a.json"});
  {
    ss::io::OutputBatch outs;
    ss::io::write_json(a.string(), nlohmann::json{{"new", true}});
    EXPECT_EQ(ss::test::read_file(a.string()), kOld);  // staged, not yet in place
  }
  EXPECT_EQ(ss::test::read_file(a.string()), kOld);  // never committed: rolled back
  EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>{"a.json"});
}

// A second signal exits at once (128 + SIGINT) and removes the registered
// temporaries; the first only asks the work to stop.
TEST(OutputPolicy, ASecondSignalExitsAtOnceAndRemovesTemporaries) {
  const Bench b = bench("output_policy");
  const fs::path tmp = b.out / ".x.tmp1.json";
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ss::io::install_interrupt_handlers();
    write_bytes(tmp, "half");
    ss::io::track_temp(tmp.string());
    ::raise(SIGINT);
    int code = ss::io::pending_interrupt() == SIGINT ? 0 : 3;
    try {
      ss::io::stop_if_interrupted();
      code = 4;
    } catch (const ss::Error& e) {
      if (e.kind() != ErrorKind::Interrupted) code = 5;
    }
    if (code == 0) ::raise(SIGINT);  // the second: does not return
    ::_exit(code ? code : 6);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 128 + SIGINT);
  EXPECT_FALSE(fs::exists(tmp));
}

// ---- Signals at random points of whole commands ----

pid_t spawn(const Bench& b, const std::string& args) {
  std::vector<std::string> words{ss::test::cli_path()};
  std::istringstream in(args);
  for (std::string w; in >> w;) words.push_back(w);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    ::dup2(null, 1);
    ::dup2(null, 2);
    ::setenv("TMPDIR", b.tmp.c_str(), 1);
    std::vector<char*> argv;
    for (auto& w : words) argv.push_back(w.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return pid;
}

double seconds_of(const Bench& b, const std::string& args, int ok_rc) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = run(b, args);
  EXPECT_EQ(r.rc, ok_rc) << r.err;
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct SignalCase {
  std::string name;
  Writer w;
};

class OutputSignals : public ::testing::TestWithParam<Writer> {};

// For SIGINT and SIGTERM: the exit is 130 / 143 (or the command's own, when
// it had finished), and either every old output is there or every new one
// complete, with no temporary. SIGKILL cannot be caught: each output is old
// or complete, and what a kill inside the write phase leaves is removed by
// the next run into the same folder.
TEST_P(OutputSignals, AtTwentyRandomPoints) {
  const Writer& w = GetParam();
  const Bench b = bench("output_signals");
  const auto p = paths_in(b, w);
  const std::string args = fill(w.args, b.in.string(), p);
  const double t = seconds_of(b, args, w.ok_rc);
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> when(0, 1.2 * t);
  int stopped = 0;
  for (const int sig : {SIGINT, SIGTERM, SIGKILL}) {
    for (int i = 0; i < 20; ++i) {
      SCOPED_TRACE(w.name + " signal " + std::to_string(sig) + " point " + std::to_string(i));
      for (const auto& q : p) write_bytes(q, kOld);
      const pid_t pid = spawn(b, args);
      ASSERT_GT(pid, 0);
      std::this_thread::sleep_for(std::chrono::duration<double>(when(rng)));
      ::kill(pid, sig);
      int status = 0;
      ASSERT_EQ(::waitpid(pid, &status, 0), pid);
      int old = 0;
      for (const auto& q : p) {
        const std::string bytes = ss::test::read_file(q);
        old += bytes == kOld;
        EXPECT_TRUE(bytes == kOld || looks_complete(q, bytes)) << q;
      }
      const bool finished = WIFEXITED(status) && WEXITSTATUS(status) == w.ok_rc;
      const bool by_signal = sig == SIGKILL ? WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL
                                            : WIFEXITED(status) && WEXITSTATUS(status) == 128 + sig;
      // Before main() installs the handlers, the default action ends the
      // process: it has not begun, so every old file must be there.
      const bool before_start = sig != SIGKILL && WIFSIGNALED(status) && WTERMSIG(status) == sig && old == int(p.size());
      EXPECT_TRUE(finished || by_signal || before_start) << "status " << status;
      stopped += by_signal;
      if (sig != SIGKILL) {
        EXPECT_TRUE(old == 0 || old == int(p.size())) << old << " of " << p.size() << " outputs old";
        EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
        EXPECT_TRUE(fs::is_empty(b.tmp));
      } else if (ss::test::file_names_in(b.out.string()).size() != w.outputs.size()) {
        EXPECT_EQ(run(b, args).rc, w.ok_rc);  // the next run clears what the kill left
        EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
      }
    }
  }
  std::printf("%s: %d of 60 signals stopped the command (the others came after it ended)\n", w.name.c_str(), stopped);
  EXPECT_GT(stopped, 0);
}

// Twice SIGINT in quick succession: 130 at once, no temporary.
TEST_P(OutputSignals, TwoInterruptsExitAtOnce) {
  const Writer& w = GetParam();
  const Bench b = bench("output_signals");
  const auto p = paths_in(b, w);
  const std::string args = fill(w.args, b.in.string(), p);
  const double t = seconds_of(b, args, w.ok_rc);
  for (const double at : {0.2, 0.5, 0.8}) {
    for (const auto& q : p) write_bytes(q, kOld);
    const pid_t pid = spawn(b, args);
    std::this_thread::sleep_for(std::chrono::duration<double>(at * t));
    ::kill(pid, SIGINT);
    ::kill(pid, SIGINT);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE((WIFEXITED(status) && (WEXITSTATUS(status) == 130 || WEXITSTATUS(status) == w.ok_rc)) ||
                (WIFSIGNALED(status) && WTERMSIG(status) == SIGINT))  // before the handlers were installed
        << status;
    for (const auto& q : p) {
      const std::string bytes = ss::test::read_file(q);
      EXPECT_TRUE(bytes == kOld || looks_complete(q, bytes)) << q;
    }
    EXPECT_EQ(ss::test::file_names_in(b.out.string()), std::set<std::string>(w.outputs.begin(), w.outputs.end()));
    EXPECT_TRUE(fs::is_empty(b.tmp));
  }
}

// blur --png, tamper --plot and estimate, on the larger inputs.
std::vector<Writer> signalled() {
  auto all = writers();
  std::vector<Writer> w{all[2], all[3], all[4]};
  for (auto* in : {"@in/a.png", "@in/clip "})
    for (auto& c : w)
      if (size_t p = c.args.find(in); p != std::string::npos)
        c.args.replace(p, std::string(in).size(), std::string(in) == "@in/a.png" ? "@in/big.png" : "@in/bigclip ");
  w[0].args.replace(w[0].args.find("--stride 16"), 11, "--stride 4");
  // Without the trace, whose 180 MB per run the fault tests need not
  // write 60 times (they cover the trace's own writes).
  w[0].args.replace(w[0].args.find(" --trace @2"), 11, "");
  w[0].outputs.pop_back();
  w[0].name = "hdf5_png";
  return w;
}

INSTANTIATE_TEST_SUITE_P(Commands, OutputSignals, ::testing::ValuesIn(signalled()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
