// `shutterscope batch MANIFEST -o RECORDS.jsonl`: estimate every clip a
// manifest lists, one JSONL record per clip (docs/SCALING.md).
//
// Each clip runs as a child process of this executable (`estimate CLIP
// --json - --quiet ...`), so a crash, an abort or a hang in one clip (a
// corrupt file that trips a library) is that clip's error record and never
// takes the batch down; the child dies with the batch (PR_SET_PDEATHSIG), so
// a killed batch leaves no orphan measuring on.
//
// Scale-out is left to existing schedulers: --shard K/N takes the clips whose
// 0-based manifest index i has i % N == K, which is what GNU parallel's {},
// a Slurm array's SLURM_ARRAY_TASK_ID (--array=0-(N-1)) and a Kubernetes
// Indexed Job's JOB_COMPLETION_INDEX give directly.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "estimator/cli/batch_manifest.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "estimator/report/format.h"

namespace ss::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using batch::Clip;

struct BatchArgs {
  std::string manifest, out, shard = "0/1";
  bool resume = false;
  double timeout_s = 0;  // 0: no limit per clip
  // Passed through to each clip's `estimate`.
  std::string weights, blur_weights, raft, blur;
  int threads = 0, iters = 0;
  int64_t start = -1, stride = 0, max_frames = -1;
};

// The child's command line after `estimate CLIP --json - --quiet`.
std::vector<std::string> estimate_args(const BatchArgs& a, const Clip& c) {
  std::vector<std::string> v{"estimate", c.resolved, "--json", "-", "--quiet"};
  auto add = [&v](const char* name, const std::string& value) {
    if (!value.empty()) v.insert(v.end(), {name, value});
  };
  if (c.fps) add("--fps", est::format_number("%.17g", *c.fps));
  add("--weights", a.weights);
  add("--blur-weights", a.blur_weights);
  add("--raft", a.raft);
  add("--blur", a.blur);
  if (a.threads > 0) add("--threads", std::to_string(a.threads));
  if (a.iters > 0) add("--iters", std::to_string(a.iters));
  if (a.start >= 0) add("--start", std::to_string(a.start));
  if (a.stride > 0) add("--stride", std::to_string(a.stride));
  if (a.max_frames >= 0) add("--max-frames", std::to_string(a.max_frames));
  return v;
}

struct ChildResult {
  int exit_code = -1;  // 128 + N when killed by signal N
  bool timed_out = false;
  std::string out, err;
};

void drain(int fd, std::string& into, bool& open) {
  char buf[65536];
  const ssize_t n = read(fd, buf, sizeof buf);
  if (n > 0 && into.size() < (64u << 20)) into.append(buf, size_t(n));  // a JSON report is far below 64 MiB
  if (n == 0 || (n < 0 && errno != EINTR && errno != EAGAIN)) open = false;
}

[[noreturn]] void exec_child(const std::vector<std::string>& args, int out_w, int err_w, pid_t parent) {
  prctl(PR_SET_PDEATHSIG, SIGKILL);  // the batch killed: so is its clip
  if (getppid() != parent) _exit(127);  // it died before the line above
  // Its own process group: a Ctrl-C at the terminal reaches the batch only,
  // which lets the current clip finish and then stops (exit 130).
  setpgid(0, 0);
  dup2(out_w, 1);
  dup2(err_w, 2);
  std::vector<char*> argv{const_cast<char*>("shutterscope")};
  for (const auto& s : args) argv.push_back(const_cast<char*>(s.c_str()));
  argv.push_back(nullptr);
  execv("/proc/self/exe", argv.data());
  _exit(127);
}

// Runs `shutterscope ARGS`, collecting stdout and stderr; past timeout_s
// (> 0) the child is killed. A signal to the batch does not stop the wait.
ChildResult run_child(const std::vector<std::string>& args, double timeout_s) {
  int po[2], pe[2];
  if (pipe2(po, O_CLOEXEC) != 0 || pipe2(pe, O_CLOEXEC) != 0)
    throw Error(ErrorKind::Internal, std::string("batch: pipe: ") + std::strerror(errno));
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid < 0) throw Error(ErrorKind::Internal, std::string("batch: fork: ") + std::strerror(errno));
  if (pid == 0) exec_child(args, po[1], pe[1], parent);
  setpgid(pid, pid);  // also here, so that a kill at once after the fork finds the group
  close(po[1]);
  close(pe[1]);
  ChildResult r;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  bool out_open = true, err_open = true;
  while (out_open || err_open) {
    pollfd fds[2] = {{po[0], POLLIN, 0}, {pe[0], POLLIN, 0}};
    int wait_ms = -1;
    if (timeout_s > 0) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) {
        kill(-pid, SIGKILL);  // the group: estimate's own reader child (nn/child_process.h) too
        kill(pid, SIGKILL);
        r.timed_out = true;
        break;
      }
      wait_ms = int(std::min<int64_t>(left.count(), 1000));
    }
    if (poll(fds, 2, wait_ms) < 0 && errno != EINTR) break;
    if (out_open && (fds[0].revents & (POLLIN | POLLHUP | POLLERR))) drain(po[0], r.out, out_open);
    if (err_open && (fds[1].revents & (POLLIN | POLLHUP | POLLERR))) drain(pe[0], r.err, err_open);
  }
  close(po[0]);
  close(pe[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

// The child's last "shutterscope: ..." line on stderr, without the prefix.
std::string last_message(const std::string& err) {
  std::string found;
  size_t at = 0;
  while (at < err.size()) {
    size_t nl = err.find('\n', at);
    if (nl == std::string::npos) nl = err.size();
    std::string line = err.substr(at, nl - at);
    at = nl + 1;
    for (const char* p : {"shutterscope: error: ", "shutterscope: finding: ", "shutterscope: "})
      if (line.rfind(p, 0) == 0) {
        found = line.substr(std::strlen(p));
        break;
      }
  }
  return found;
}

json base_record(const Clip& c) {
  json r = {{"path", c.path}, {"index", c.index}};
  if (c.occurrence > 1) r["occurrence"] = c.occurrence;
  r["metadata"] = c.metadata;
  return r;
}

json error_record(const Clip& c, int exit_code, const std::string& message) {
  json r = base_record(c);
  r["status"] = "error";
  r["exit_code"] = exit_code;
  r["error"] = message;
  return r;
}

// The record of one clip: the child's report minus its per-frame records,
// with the clip's identity and status. Exit 0 is an estimate, 6 and 8 with a
// report a verdict; anything else (or no report) an error.
json clip_record(const Clip& c, const ChildResult& cr, double timeout_s) {
  if (cr.timed_out)
    return error_record(c, cr.exit_code, "timed out after " + est::format_number("%g", timeout_s) + " s (--timeout)");
  json doc;
  const bool report = !cr.out.empty() && (doc = json::parse(cr.out, nullptr, false), doc.is_object());
  const bool verdict = cr.exit_code == exit_code(ErrorKind::NoEstimate) || cr.exit_code == exit_code(ErrorKind::Inconsistent);
  if (!report || !(cr.exit_code == 0 || verdict)) {
    std::string msg = last_message(cr.err);
    if (msg.empty())
      msg = cr.exit_code > 128 ? "killed by signal " + std::to_string(cr.exit_code - 128)
                               : "exit code " + std::to_string(cr.exit_code) + " without a message";
    return error_record(c, cr.exit_code, msg);
  }
  doc.erase("frames");
  json r = base_record(c);
  r["status"] = cr.exit_code == 0 ? "estimate" : "verdict";
  r["exit_code"] = cr.exit_code;
  if (verdict) r["finding"] = last_message(cr.err);
  for (auto it = doc.begin(); it != doc.end(); ++it)
    if (!r.contains(it.key())) r[it.key()] = it.value();
  return r;
}

// The records file. It is the one output that is not written through a
// temporary and a rename (io.h's policy): it is a log that grows while the
// batch runs, so each record is appended with one write(2) of its whole line
// under O_APPEND and fsync'd before the next clip starts. A crash loses at
// most the clip being measured; a line cut short by one (a full disk, power)
// is ignored when the file is read back and that clip measured again. One
// write per line under O_APPEND also lets concurrent shards share one file
// on a local file system without interleaving; a line cut there would take
// the next shard's record with it, so the recipes give each shard its own
// file (docs/SCALING.md), as NFS needs anyway.
class RecordLog {
 public:
  explicit RecordLog(const std::string& path) : path_(path) {
    fd_ = open(path.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw Error(ErrorKind::OutputFailed, "cannot open " + path + " for appending: " + std::strerror(errno));
    struct stat st {};
    if (fstat(fd_, &st) != 0 || !S_ISREG(st.st_mode)) {
      close(fd_);
      throw Error(ErrorKind::OutputFailed, path + " is not a regular file (the records need a file to append to)");
    }
    sync_folder();  // the file's name survives a crash as well as its lines
  }
  ~RecordLog() { close(fd_); }
  RecordLog(const RecordLog&) = delete;
  RecordLog& operator=(const RecordLog&) = delete;
  // After a torn line: a newline of its own, so the next record starts clean.
  void end_torn_line() { append_line(""); }
  void append(const json& record) { append_line(record.dump()); }

 private:
  void append_line(std::string line) {
    line += '\n';
    const ssize_t n = write(fd_, line.data(), line.size());
    if (n != ssize_t(line.size()))
      throw Error(ErrorKind::OutputFailed, "cannot append to " + path_ + ": " +
                                               (n < 0 ? std::strerror(errno) : std::string("short write")));
    if (fsync(fd_) != 0) throw Error(ErrorKind::OutputFailed, "cannot fsync " + path_ + ": " + std::strerror(errno));
  }
  void sync_folder() {
    const std::string dir = fs::path(path_).parent_path().empty() ? "." : fs::path(path_).parent_path().string();
    const int d = open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (d >= 0) fsync(d), close(d);
  }
  std::string path_;
  int fd_ = -1;
};

json measure_clip(const BatchArgs& a, const Clip& c) {
  if (!c.problem.empty()) return error_record(c, exit_code(ErrorKind::BadInput), c.problem);
  std::error_code ec;
  if (!fs::exists(c.resolved, ec))
    return error_record(c, exit_code(ErrorKind::InputMissing),
                        "missing: no file or folder " + c.resolved + (c.resolved != c.path ? " (from " + c.path + ")" : ""));
  return clip_record(c, run_child(estimate_args(a, c), a.timeout_s), a.timeout_s);
}

std::string progress_text(const json& r) {
  const std::string s = r["status"];
  if (s == "estimate") return "estimate, alpha " + est::format_number("%.4f", r["alpha"].get<double>());
  if (s == "verdict") return "verdict " + r.value("verdict", std::string("?"));
  return "error (exit " + std::to_string(r["exit_code"].get<int>()) + "): " + r["error"].get<std::string>();
}

// The shard's clips not recorded yet. Without --resume, a file that already
// records one of them is refused: appending again would duplicate it.
std::vector<Clip> clips_to_run(const BatchArgs& a, const std::vector<Clip>& all, std::pair<int64_t, int64_t> shard,
                               const batch::ExistingRecords& done, int64_t* skipped) {
  std::vector<Clip> todo;
  for (const Clip& c : all) {
    if (!batch::in_shard(c.index, shard)) continue;
    if (done.keys.count({c.path, c.occurrence})) {
      if (!a.resume)
        throw Error(ErrorKind::Usage, a.out + " already has a record of " + c.path +
                                          ": pass --resume to skip the recorded clips, or remove the file");
      ++*skipped;
      continue;
    }
    todo.push_back(c);
  }
  return todo;
}

void run_batch(const BatchArgs& a) {
  const auto shard = batch::parse_shard(a.shard);
  const std::vector<Clip> all = batch::read_manifest(a.manifest);
  if (a.out == "-") throw Error(ErrorKind::Usage, "-o: the records need a file to append to and resume from, not '-'");
  RecordLog log(a.out);  // before any clip: an unwritable records file fails at once (exit 7)
  const batch::ExistingRecords done = batch::read_records(a.out);
  if (done.ignored) std::cerr << "batch: " << a.out << ": " << done.ignored << " incomplete line(s) ignored\n";
  int64_t skipped = 0;
  const std::vector<Clip> todo = clips_to_run(a, all, shard, done, &skipped);
  if (done.ends_mid_line) log.end_torn_line();
  const std::string tag = "batch " + a.shard;
  std::cerr << tag << ": " << all.size() << " clips in the manifest, " << todo.size() + skipped << " in this shard, "
            << skipped << " already recorded\n";
  int64_t counts[3] = {0, 0, 0};  // estimate, verdict, error
  for (size_t i = 0; i < todo.size(); ++i) {
    io::stop_if_interrupted();  // between clips: every record written so far is kept
    const auto t0 = std::chrono::steady_clock::now();
    const json r = measure_clip(a, todo[i]);
    log.append(r);
    const std::string s = r["status"];
    ++counts[s == "estimate" ? 0 : s == "verdict" ? 1 : 2];
    const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cerr << tag << ": [" << i + 1 << "/" << todo.size() << "] " << todo[i].path << ": " << progress_text(r) << " ("
              << est::format_number("%.1f", sec) << " s)\n";
  }
  io::stop_if_interrupted();
  io::console() << tag << ": " << todo.size() << " clips measured: " << counts[0] << " estimated, " << counts[1]
                << " verdicts, " << counts[2] << " errors; " << skipped << " already recorded; records in " << a.out
                << "\n";
}

SubcommandRegistrar reg(60, [](CLI::App& app) {
  auto a = std::make_shared<BatchArgs>();
  CLI::App* c = app.add_subcommand("batch", "Estimate every clip of a manifest (CSV or JSONL), one JSONL record per clip");
  c->add_option("MANIFEST", a->manifest,
                "CSV with a header (path[,fps][,metadata...]) or JSONL ({\"path\": ..., \"fps\": ..., ...}); relative "
                "paths are relative to the manifest's folder")
      ->required();
  c->add_option("-o,--output", a->out, "Records file (JSONL), appended to: one line per clip")->required();
  c->add_option("--shard", a->shard, "K/N: the clips whose 0-based manifest index i has i % N == K (0 <= K < N)")
      ->capture_default_str();
  c->add_flag("--resume", a->resume, "Skip the clips the records file already has (a torn last line is redone)");
  add_number(c, "--timeout", a->timeout_s, "Seconds one clip may take before it is killed and recorded as an error (0: no limit)");
  c->add_option("--weights", a->weights, "estimate --weights for every clip");
  c->add_option("--blur-weights", a->blur_weights, "estimate --blur-weights for every clip");
  c->add_option("--raft", a->raft, "estimate --raft")->check(CLI::IsMember({"small", "large"}));
  c->add_option("--blur", a->blur, "estimate --blur");
  add_number(c, "--threads", a->threads, "Threads per clip (0: all cores)");
  add_number(c, "--iters", a->iters, "estimate --iters");
  add_number(c, "--start", a->start, "estimate --start");
  add_number(c, "--stride", a->stride, "estimate --stride");
  add_number(c, "--max-frames", a->max_frames, "estimate --max-frames (0: all)");
  c->callback([a]() { run_batch(*a); });
});

}  // namespace
}  // namespace ss::cli
