// `shutterscope batch` (estimator/cli/batch.cpp, docs/SCALING.md): records
// per clip, shards, --resume after a SIGKILL, failures as records, the
// manifest's problems, and the Slurm / Kubernetes recipes' shard arithmetic.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "core/error.h"
#include "estimator/cli/batch_manifest.h"
#include "tests/test_env.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace ss;
using ss::test::run_cli;
using ss::test::shell_quote;

namespace {

// The committed random weights: an estimate of a 3-frame 64x48 clip in well under a second.
std::string weight_args() {
  const std::string d = test::fixture_dir();
  return " --weights " + shell_quote(d + "/raft_small_random_weights.h5") + " --blur-weights " +
         shell_quote(d + "/blurnet_random_weights.h5") + " --threads 1";
}

// Clip i: a 3-frame synth folder of its own seed, at dir/clipNN.
std::vector<std::string> make_clips(const std::string& dir, int n) {
  std::vector<std::string> names;
  for (int i = 0; i < n; ++i) {
    const std::string name = "clip" + std::string(i < 10 ? "0" : "") + std::to_string(i);
    const test::CliRun r = run_cli("synth " + shell_quote(dir + "/" + name) +
                                       " --frames 3 --width 64 --height 48 --alpha 0.5 --pan-x 4 --seed " + std::to_string(i + 1),
                                   dir);
    EXPECT_EQ(r.rc, 0) << r.err;
    names.push_back(name);
  }
  return names;
}

std::string write_csv(const std::string& dir, const std::vector<std::string>& paths, const std::string& name = "m.csv") {
  std::ofstream f(dir + "/" + name);
  f << "path,fps,camera\n";
  for (size_t i = 0; i < paths.size(); ++i) f << paths[i] << ",25,cam" << i % 2 << "\n";
  return dir + "/" + name;
}

std::vector<json> read_lines(const std::string& path) {
  std::vector<json> v;
  std::ifstream f(path);
  for (std::string s; std::getline(f, s);)
    if (!s.empty()) v.push_back(json::parse(s));
  return v;
}

std::map<std::string, json> by_path(const std::vector<json>& records) {
  std::map<std::string, json> m;
  for (const json& r : records) m[r["path"].get<std::string>() + "#" + std::to_string(r.value("occurrence", 1))] = r;
  return m;
}

pid_t spawn_cli(const std::vector<std::string>& args, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    FILE* f = std::fopen(log.c_str(), "w");
    if (f) dup2(fileno(f), 1), dup2(fileno(f), 2);
    std::vector<char*> argv{const_cast<char*>(test::cli_path().c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(test::cli_path().c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

int wait_exit(pid_t pid) {
  int st = 0;
  waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

std::vector<std::string> split_args(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> v;
  for (std::string w; in >> w;) v.push_back(w.front() == '\'' ? w.substr(1, w.size() - 2) : w);
  return v;
}

}  // namespace

// 12 clips: one process, and 3 concurrent shards appending to one file with
// shard 1 SIGKILLed after its first record and rerun with --resume: 12
// records, each once, the same as the single run's.
TEST(Batch, KilledShardResumesToTheSingleRunsRecords) {
  const std::string d = test::scratch_dir("batch");
  const auto clips = make_clips(d, 12);
  const std::string m = write_csv(d, clips);
  const test::CliRun single = run_cli("batch " + m + " -o " + d + "/single.jsonl" + weight_args(), d);
  ASSERT_EQ(single.rc, 0) << single.err;
  const auto want = by_path(read_lines(d + "/single.jsonl"));
  ASSERT_EQ(want.size(), 12u);
  for (const auto& [k, r] : want) EXPECT_NE(r["status"], "error") << r.dump();

  const std::string out = d + "/shared.jsonl";
  std::vector<pid_t> pids;
  for (int k = 0; k < 3; ++k) {
    auto args = split_args("batch " + m + " -o " + out + " --resume --shard " + std::to_string(k) + "/3" + weight_args());
    pids.push_back(spawn_cli(args, d + "/shard" + std::to_string(k) + ".log"));
  }
  // Shard 1's first record (clip 1) is in: kill it while it measures the next.
  const auto t0 = std::chrono::steady_clock::now();
  bool seen = false;
  while (!seen && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
    for (const json& r : read_lines(out)) seen = seen || r["index"].get<int>() % 3 == 1;
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(seen);
  kill(pids[1], SIGKILL);
  EXPECT_EQ(wait_exit(pids[1]), 128 + SIGKILL);
  EXPECT_EQ(wait_exit(pids[0]), 0);
  EXPECT_EQ(wait_exit(pids[2]), 0);
  int shard1 = 0;
  for (const json& r : read_lines(out)) shard1 += r["index"].get<int>() % 3 == 1;
  EXPECT_LT(shard1, 4) << "the kill came after shard 1 had finished: nothing was resumed";
  const test::CliRun resumed = run_cli("batch " + m + " -o " + out + " --resume --shard 1/3" + weight_args(), d);
  ASSERT_EQ(resumed.rc, 0) << resumed.err;
  EXPECT_NE(resumed.err.find(std::to_string(shard1) + " already recorded"), std::string::npos) << resumed.err;

  const auto lines = read_lines(out);
  EXPECT_EQ(lines.size(), 12u);
  const auto got = by_path(lines);
  ASSERT_EQ(got.size(), 12u);
  for (const auto& [k, r] : want) {
    ASSERT_TRUE(got.count(k)) << k;
    EXPECT_EQ(got.at(k), r) << k;
    EXPECT_EQ(got.at(k)["metadata"]["camera"], "cam" + std::to_string(r["index"].get<int>() % 2));
  }
  // A rerun of a complete shard measures nothing and appends nothing.
  EXPECT_EQ(run_cli("batch " + m + " -o " + out + " --resume --shard 0/3" + weight_args(), d).rc, 0);
  EXPECT_EQ(read_lines(out).size(), 12u);
}

// A clip with a zero-byte frame is an error record; the others complete.
TEST(Batch, CorruptClipIsAnErrorRecord) {
  const std::string d = test::scratch_dir("batch");
  auto clips = make_clips(d, 3);
  fs::create_directories(d + "/bad");
  for (const char* f : {"f0.png", "f1.png", "f2.png"}) fs::copy_file(d + "/clip00/frame_00000.png", d + "/bad/" + f);
  std::ofstream(d + "/bad/f1.png", std::ios::trunc).close();
  clips.insert(clips.begin() + 1, "bad");
  const std::string m = write_csv(d, clips);
  const test::CliRun r = run_cli("batch " + m + " -o " + d + "/r.jsonl" + weight_args(), d);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto got = by_path(read_lines(d + "/r.jsonl"));
  ASSERT_EQ(got.size(), 4u);
  EXPECT_EQ(got.at("bad#1")["status"], "error");
  EXPECT_EQ(got.at("bad#1")["exit_code"], exit_code(ErrorKind::BadInput));
  EXPECT_NE(got.at("bad#1")["error"].get<std::string>().find("f1.png"), std::string::npos) << got.at("bad#1").dump();
  for (const char* k : {"clip00#1", "clip01#1", "clip02#1"}) EXPECT_NE(got.at(k)["status"], "error") << k;
  EXPECT_NE(r.out.find("1 errors"), std::string::npos) << r.out;
}

// A missing file, fps 0 / nan / text and a duplicate path: a clear record
// each, in CSV and in JSONL; the good clip is measured.
TEST(Batch, ManifestProblemsAreRecords) {
  const std::string d = test::scratch_dir("batch");
  make_clips(d, 1);
  {
    std::ofstream f(d + "/m.csv");
    f << "path,fps,note\nclip00,25,good\nnope,25,missing\nclip00,,dup\nx0,0,zero\nx1,nan,nan\nx2,fast,text\n";
    std::ofstream g(d + "/m.jsonl");
    g << R"({"path": "clip00", "fps": 25, "note": "good"})" << "\n"
      << R"({"path": "nope", "note": "missing"})" << "\n"
      << R"({"path": "clip00", "note": "dup"})" << "\n"
      << R"({"path": "x0", "fps": 0, "note": "zero"})" << "\n"
      << R"({"path": "x1", "fps": "nan", "note": "nan"})" << "\n"
      << R"({"path": "x2", "fps": "fast", "note": "text"})" << "\n";
  }
  for (const char* name : {"m.csv", "m.jsonl"}) {
    SCOPED_TRACE(name);
    const std::string out = d + "/" + name + ".records";
    const test::CliRun r = run_cli("batch " + d + "/" + name + " -o " + out + weight_args(), d);
    ASSERT_EQ(r.rc, 0) << r.err;
    const auto lines = read_lines(out);
    ASSERT_EQ(lines.size(), 6u);
    std::map<std::string, json> by_note;
    for (const json& l : lines) by_note[l["metadata"]["note"]] = l;
    EXPECT_EQ(by_note["good"]["status"], "estimate") << by_note["good"].dump();
    EXPECT_EQ(by_note["good"]["fps"], 25);
    EXPECT_NE(by_note["missing"]["error"].get<std::string>().find("missing: no file or folder"), std::string::npos);
    EXPECT_EQ(by_note["missing"]["exit_code"], 3);
    EXPECT_NE(by_note["dup"]["error"].get<std::string>().find("duplicate path"), std::string::npos);
    EXPECT_EQ(by_note["dup"]["occurrence"], 2);
    for (const char* k : {"zero", "nan", "text"}) {
      EXPECT_EQ(by_note[k]["status"], "error") << k;
      EXPECT_NE(by_note[k]["error"].get<std::string>().find("bad fps"), std::string::npos) << by_note[k].dump();
      EXPECT_EQ(by_note[k]["exit_code"], 5);
    }
  }
}

// What cannot run at all: its own exit code, one line, no record.
TEST(Batch, BatchLevelFailuresExit) {
  const std::string d = test::scratch_dir("batch");
  std::ofstream(d + "/ok.csv") << "path\nnope\n";
  std::ofstream(d + "/nopath.csv") << "file,fps\na,25\n";
  std::ofstream(d + "/fields.csv") << "path,fps\na,25,extra\n";
  std::ofstream(d + "/quote.csv") << "path\n\"a\n";
  std::ofstream(d + "/bad.jsonl") << "{\"path\": \"a\"}\n{\"path\": \n";
  for (const char* s : {"3/3", "a/2", "-1/2", "1", "0/0", "1/", "/2", "0/2/3"}) {
    const test::CliRun r = run_cli("batch " + d + "/ok.csv -o " + d + "/r.jsonl --shard " + s, d);
    EXPECT_EQ(r.rc, 2) << s << ": " << r.err;
    EXPECT_NE(r.err.find("--shard"), std::string::npos) << r.err;
  }
  for (const char* m : {"nopath.csv", "fields.csv", "quote.csv", "bad.jsonl"}) {
    const test::CliRun r = run_cli("batch " + d + "/" + m + " -o " + d + "/r.jsonl", d);
    EXPECT_EQ(r.rc, 5) << m << ": " << r.err;
    EXPECT_NE(r.err.find("manifest: "), std::string::npos) << r.err;
  }
  std::ofstream(d + "/bom.csv") << "\xEF\xBB\xBFpath,fps\nnope,25\n";  // as a spreadsheet saves it
  EXPECT_EQ(run_cli("batch " + d + "/bom.csv -o " + d + "/bom.jsonl", d).rc, 0);
  EXPECT_EQ(run_cli("batch " + d + "/absent.csv -o " + d + "/r.jsonl", d).rc, 3);
  EXPECT_EQ(run_cli("batch " + d + "/ok.csv -o " + d + "/no/such/r.jsonl", d).rc, 7);
  EXPECT_EQ(run_cli("batch " + d + "/ok.csv -o " + d, d).rc, 7);
  EXPECT_EQ(run_cli("batch " + d + "/ok.csv -o -", d).rc, 2);
  EXPECT_EQ(run_cli("batch " + d + "/ok.csv --timeout nan -o " + d + "/r.jsonl", d).rc, 2);
  // A second run without --resume would duplicate the record: refused.
  ASSERT_EQ(run_cli("batch " + d + "/ok.csv -o " + d + "/r2.jsonl", d).rc, 0);
  const test::CliRun again = run_cli("batch " + d + "/ok.csv -o " + d + "/r2.jsonl", d);
  EXPECT_EQ(again.rc, 2);
  EXPECT_NE(again.err.find("--resume"), std::string::npos) << again.err;
  EXPECT_EQ(read_lines(d + "/r2.jsonl").size(), 1u);
}

// A line torn by a crash (no newline) is ignored and its clip redone; the
// next record starts on a line of its own.
TEST(Batch, TornLastLineIsRedone) {
  const std::string d = test::scratch_dir("batch");
  std::ofstream(d + "/m.csv") << "path\na\nb\n";
  ASSERT_EQ(run_cli("batch " + d + "/m.csv -o " + d + "/r.jsonl", d).rc, 0);
  std::string text = test::read_file(d + "/r.jsonl");
  const size_t second = text.find('\n') + 1;
  std::ofstream(d + "/r.jsonl", std::ios::trunc) << text.substr(0, second + 10);  // b's record cut short
  const test::CliRun r = run_cli("batch " + d + "/m.csv -o " + d + "/r.jsonl --resume", d);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.err.find("1 incomplete line(s) ignored"), std::string::npos) << r.err;
  const auto rec = cli::batch::read_records(d + "/r.jsonl");
  EXPECT_EQ(rec.ignored, 1);
  EXPECT_EQ(rec.keys.size(), 2u);
  EXPECT_FALSE(rec.ends_mid_line);
}

namespace {

// Every record of `out`'s files records.*.jsonl; each file's clips must be
// its shard's (index % n == shard of the file's task).
void expect_partition(const std::string& out, int clips, int n, int first_id) {
  std::map<int, int> seen;
  for (int k = 0; k < n; ++k) {
    const std::string f = out + "/records." + std::to_string(k + first_id) + ".jsonl";
    ASSERT_TRUE(fs::exists(f)) << f;
    for (const json& r : read_lines(f)) {
      EXPECT_EQ(r["index"].get<int>() % n, k) << f;
      ++seen[r["index"].get<int>()];
    }
  }
  EXPECT_EQ(int(seen.size()), clips) << out;
  for (const auto& [i, count] : seen) EXPECT_EQ(count, 1) << "clip " << i << " in " << out;
}

// 11 entries whose files are missing: an error record each, no clip run.
std::string missing_manifest(const std::string& d, int clips) {
  std::ofstream f(d + "/m.csv");
  f << "path\n";
  for (int i = 0; i < clips; ++i) f << "missing" << i << "\n";
  return d + "/m.csv";
}

std::string path_env() { return "PATH=" + shell_quote(fs::path(test::cli_path()).parent_path().string()) + ":\"$PATH\" "; }

// The script of the Job's container: the block under `args: - |`.
std::string k8s_script(int* completions, int* shards) {
  std::istringstream in(test::read_file(test::source_dir() + "/docs/scaling/k8s-indexed-job.yaml"));
  std::string s, script;
  size_t indent = std::string::npos;
  bool in_block = false, shards_next = false;
  while (std::getline(in, s)) {
    const size_t ind = s.find_first_not_of(' ');
    if (s.find("completions:") != std::string::npos) *completions = std::stoi(s.substr(s.find(':') + 1));
    if (shards_next) *shards = std::stoi(s.substr(s.find('"') + 1)), shards_next = false;
    if (s.find("name: SHARDS") != std::string::npos) shards_next = true;
    if (in_block) {
      if (ind == std::string::npos) continue;
      if (indent == std::string::npos) indent = ind;
      if (ind < indent) break;
      script += s.substr(indent) + "\n";
    }
    if (s.find("- |") != std::string::npos) in_block = true;
  }
  return script;
}

}  // namespace

// docs/scaling/slurm.sbatch run as Slurm runs it, with --array=0-(N-1) and
// with --array=1-N: the tasks partition the manifest.
TEST(BatchRecipes, SlurmArrayTasksPartitionTheManifest) {
  const std::string d = test::scratch_dir("batch");
  const std::string m = missing_manifest(d, 11);
  for (int n : {1, 3, 4})
    for (int first : {0, 1}) {
      SCOPED_TRACE("N " + std::to_string(n) + " first " + std::to_string(first));
      const std::string out = d + "/slurm" + std::to_string(n) + "_" + std::to_string(first);
      for (int k = 0; k < n; ++k) {
        const std::string env = path_env() + "MANIFEST=" + m + " OUT=" + out + " SLURM_ARRAY_TASK_ID=" +
                                std::to_string(k + first) + " SLURM_ARRAY_TASK_MIN=" + std::to_string(first) +
                                " SLURM_ARRAY_TASK_COUNT=" + std::to_string(n) + " SLURM_CPUS_PER_TASK=1 ";
        ASSERT_EQ(test::run_command(env + "bash " + test::source_dir() + "/docs/scaling/slurm.sbatch >>" + d + "/log 2>&1"), 0);
      }
      expect_partition(out, 11, n, first);
    }
}

// docs/scaling/k8s-indexed-job.yaml's container script, with the index
// Kubernetes gives each pod (0 .. completions-1).
TEST(BatchRecipes, KubernetesIndexedJobPodsPartitionTheManifest) {
  const std::string d = test::scratch_dir("batch");
  const std::string m = missing_manifest(d, 11);
  int completions = 0, shards = -1;
  const std::string script = k8s_script(&completions, &shards);
  ASSERT_NE(script.find("shutterscope batch"), std::string::npos) << script;
  EXPECT_EQ(completions, shards) << "SHARDS must equal completions";
  std::ofstream(d + "/pod.sh") << script;
  for (int n : {1, 3, 8}) {
    const std::string out = d + "/k8s" + std::to_string(n);
    for (int k = 0; k < n; ++k)
      ASSERT_EQ(test::run_command(path_env() + "MANIFEST=" + m + " OUT=" + out + " SHARDS=" + std::to_string(n) +
                                  " JOB_COMPLETION_INDEX=" + std::to_string(k) +
                                  " SHUTTERSCOPE_BATCH_ARGS='--threads 1' sh " + d + "/pod.sh >>" + d + "/log 2>&1"),
                0);
    expect_partition(out, 11, n, 0);
  }
}

// docs/scaling/parallel.sh with GNU parallel, or where it is not installed a
// stand-in that runs `CMD {}` for each value after ::: at once (said so).
TEST(BatchRecipes, GnuParallelShardsPartitionTheManifest) {
  const std::string d = test::scratch_dir("batch");
  const std::string m = missing_manifest(d, 11);
  std::string env = path_env();
  if (test::run_command("command -v parallel >/dev/null") != 0) {
    std::cout << "GNU parallel is not installed: docs/scaling/parallel.sh runs with a stand-in for it\n";
    fs::create_directories(d + "/bin");
    std::ofstream(d + "/bin/parallel") << "#!/usr/bin/env bash\n"
                                          "cmd=(); while [ \"$1\" != ::: ]; do [ \"$1\" != --line-buffer ] && cmd+=(\"$1\"); shift; done; shift\n"
                                          "for v in \"$@\"; do \"${cmd[@]//\\{\\}/$v}\" & done; wait\n";
    fs::permissions(d + "/bin/parallel", fs::perms::owner_all);
    env = "PATH=" + d + "/bin:" + env.substr(5);
  }
  for (int n : {1, 3, 4}) {
    const std::string out = d + "/par" + std::to_string(n);
    ASSERT_EQ(test::run_command(env + "MANIFEST=" + m + " OUT=" + out + " SHARDS=" + std::to_string(n) + " bash " +
                                test::source_dir() + "/docs/scaling/parallel.sh >>" + d + "/log 2>&1"),
              0);
    expect_partition(out, 11, n, 0);
  }
}

// The shard rule itself: for any N, every index in exactly one shard.
TEST(BatchRecipes, ShardArithmetic) {
  for (int64_t n = 1; n <= 9; ++n)
    for (int64_t i = 0; i < 50; ++i) {
      int owners = 0;
      for (int64_t k = 0; k < n; ++k) owners += cli::batch::in_shard(i, {k, n});
      EXPECT_EQ(owners, 1) << i << " " << n;
    }
  EXPECT_EQ(cli::batch::parse_shard("2/5"), std::make_pair(int64_t(2), int64_t(5)));
  EXPECT_EQ(cli::batch::parse_shard("0/1"), std::make_pair(int64_t(0), int64_t(1)));
}

// SIGINT: the clip being measured finishes and is recorded, then exit 130;
// --resume completes the rest.
TEST(Batch, SigintStopsAfterTheCurrentClip) {
  const std::string d = test::scratch_dir("batch");
  const std::string m = write_csv(d, make_clips(d, 4));
  const std::string out = d + "/r.jsonl";
  const pid_t pid = spawn_cli(split_args("batch " + m + " -o " + out + weight_args()), d + "/log");
  const auto t0 = std::chrono::steady_clock::now();
  while (read_lines(out).empty() && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  kill(pid, SIGINT);
  EXPECT_EQ(wait_exit(pid), 130) << test::read_file(d + "/log");
  const size_t n = read_lines(out).size();
  EXPECT_GE(n, 1u);
  EXPECT_LT(n, 4u) << "SIGINT came after the last clip";
  const std::string log = test::read_file(d + "/log");
  EXPECT_NE(log.find("[" + std::to_string(n) + "/4]"), std::string::npos) << log;  // the clip under way was recorded
  for (const json& r : read_lines(out)) EXPECT_NE(r["status"], "error") << r.dump();
  EXPECT_EQ(run_cli("batch " + m + " -o " + out + " --resume" + weight_args(), d).rc, 0);
  EXPECT_EQ(by_path(read_lines(out)).size(), 4u);
  EXPECT_EQ(read_lines(out).size(), 4u);
}

// --timeout: a clip past it is killed and recorded as an error.
TEST(Batch, TimeoutIsAnErrorRecord) {
  const std::string d = test::scratch_dir("batch");
  const std::string m = write_csv(d, make_clips(d, 1));
  const test::CliRun r = run_cli("batch " + m + " -o " + d + "/r.jsonl --timeout 0.001" + weight_args(), d);
  ASSERT_EQ(r.rc, 0) << r.err;
  const auto lines = read_lines(d + "/r.jsonl");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0]["status"], "error");
  EXPECT_EQ(lines[0]["exit_code"], 128 + SIGKILL);
  EXPECT_NE(lines[0]["error"].get<std::string>().find("timed out after 0.001 s"), std::string::npos) << lines[0].dump();
}
