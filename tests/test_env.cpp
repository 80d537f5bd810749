#include "tests/test_env.h"

#include <gtest/gtest.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <regex>
#include <sstream>

#include "nn/weights.h"

namespace ss::test {

std::set<std::string> file_names_in(const std::string& dir) {
  std::set<std::string> s;
  for (const auto& e : std::filesystem::directory_iterator(dir)) s.insert(e.path().filename().string());
  return s;
}

bool file_exists(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0;
}

std::string source_dir() { return SS_SOURCE_DIR; }
std::string fixture_dir() { return source_dir() + "/tests/data"; }
std::string cli_path() { return SS_CLI_PATH; }

std::string shared_dir() {
  if (const char* e = std::getenv("SHUTTERSCOPE_SHARED"); e && *e && file_exists(e)) return e;
  const std::string d = source_dir() + "/../shared";
  return file_exists(d) ? std::filesystem::weakly_canonical(d).string() : "";
}

std::string cache_dir() {
  std::string d;
  if (const char* e = std::getenv("SHUTTERSCOPE_CACHE"); e && *e)
    d = e;
  else
    d = std::string(SS_BUILD_DIR) + "/cache";
  std::filesystem::create_directories(d);
  return d;
}

std::string torch_python(std::string* why) {
  const std::string py = "/usr/bin/python3";
  if (!file_exists(py)) {
    if (why) *why = "/usr/bin/python3 is absent";
    return "";
  }
  if (std::system((py + " -c 'import torch, torchvision, numpy, h5py' >/dev/null 2>&1").c_str()) != 0) {
    if (why) *why = "Debian's python3-torch, python3-torchvision, python3-numpy or python3-h5py is not installed";
    return "";
  }
  return py;
}

int run_command(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

namespace {

// stdout of a shell command (stderr is left to the test log); "" on failure.
std::string command_output(const std::string& cmd, int* status = nullptr) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    if (status) *status = -1;
    return "";
  }
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  const int rc = ::pclose(p);
  if (status) *status = WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
  return out;
}


// convert.py's CONVERTER_VERSION = "..." line: what a fresh conversion writes.
std::string converter_version() {
  const std::string src = read_file(source_dir() + "/weights-tools/convert.py");
  std::smatch m;
  static const std::regex re(R"re(\nCONVERTER_VERSION = "([^"]+)")re");
  return std::regex_search(src, m, re) ? m[1].str() : "";
}

// Why the cached .h5 is not what converting the published checkpoint gives
// now; "" when it is.
std::string stale_reason(const std::string& h5, const std::string& published, const std::string& version) {
  if (!file_exists(h5)) return "no cached " + h5;
  const std::string recorded = read_file(h5 + ".sha256");
  if (recorded.size() < 64) return h5 + ".sha256 is absent";
  if (recorded.substr(0, 64) != sha256_file(h5)) return h5 + " changed after it was converted";
  std::map<std::string, std::string> attrs;
  try {
    attrs = nn::WeightStore::read_attrs(h5);
  } catch (const std::exception& e) {
    return std::string("unreadable: ") + e.what();
  }
  if (attrs["source_sha256"] != published) return "converted from another file (source_sha256 " + attrs["source_sha256"] + ")";
  if (attrs["converter_version"] != version) return "converted by \"" + attrs["converter_version"] + "\", not \"" + version + "\"";
  return "";
}

}  // namespace

std::string sha256_file(const std::string& path) {
  if (!file_exists(path)) return "";
  int rc = 0;
  const std::string out = command_output("sha256sum -- " + shell_quote(path), &rc);
  if (rc != 0 || out.size() < 64) return "";
  return out.substr(0, 64);
}

std::string published_sha256(const std::string& sums_file, const std::string& name) {
  std::ifstream f(sums_file);
  std::string line;
  static const std::regex re(R"(^([0-9a-f]{64}) [ *](?:\./)?(.+)$)");
  while (std::getline(f, line)) {
    std::smatch m;
    if (std::regex_match(line, m, re) && m[2].str() == name) return m[1].str();
  }
  return "";
}

std::string torch_versions(const std::string& py) {
  static std::map<std::string, std::string> known;
  auto it = known.find(py);
  if (it != known.end()) return it->second;
  int rc = 0;
  std::string v = command_output(
      py + " -c 'import sys, torch, torchvision, numpy, PIL; print(\"torch\", torch.__version__, \"torchvision\", "
           "torchvision.__version__, \"numpy\", numpy.__version__, \"PIL\", PIL.__version__, \"python\", "
           "sys.version.split()[0])' 2>/dev/null",
      &rc);
  while (!v.empty() && (v.back() == '\n' || v.back() == '\r')) v.pop_back();
  if (rc != 0) v.clear();
  return known[py] = v;
}

std::string official_raft_small_h5(std::string* why) {
  static std::string verified;  // this process already checked it
  const std::string h5 = cache_dir() + "/raft-small.h5";
  if (!verified.empty() && verified == h5) return h5;
  const std::string shared = shared_dir();
  if (shared.empty()) {
    *why = "../shared is absent (set SHUTTERSCOPE_SHARED): no official RAFT-small checkpoint";
    return "";
  }
  const std::string pth = shared + "/weights/raft-small.pth", sums = shared + "/weights/SHA256SUMS";
  if (!file_exists(pth)) {
    *why = pth + " is absent";
    return "";
  }
  const std::string published = published_sha256(sums, "raft-small.pth");
  if (published.empty()) {
    *why = sums + " has no sha256 for raft-small.pth";
    ADD_FAILURE() << *why;
    return "";
  }
  const std::string actual = sha256_file(pth);
  if (actual != published) {
    *why = pth + " has sha256 " + actual + ", but " + sums + " publishes " + published +
           ": a damaged or different checkpoint";
    ADD_FAILURE() << *why;
    return "";
  }
  const std::string version = converter_version();
  if (version.empty()) {
    *why = "weights-tools/convert.py has no CONVERTER_VERSION line";
    ADD_FAILURE() << *why;
    return "";
  }
  // One process at a time checks and converts (ctest -j runs test processes
  // in parallel); the lock goes with the descriptor when this returns.
  struct Lock {
    int fd;
    explicit Lock(const std::string& path) : fd(::open(path.c_str(), O_RDWR | O_CREAT, 0644)) {
      if (fd >= 0) ::flock(fd, LOCK_EX);
    }
    ~Lock() {
      if (fd >= 0) ::close(fd);
    }
  } lock(h5 + ".lock");
  const std::string stale = stale_reason(h5, published, version);
  if (!stale.empty()) {
    if (run_command("/usr/bin/python3 -c 'import numpy, h5py' >/dev/null 2>&1") != 0) {
      *why = "converting " + pth + " needs /usr/bin/python3 with numpy and h5py (python3-numpy, python3-h5py)";
      return "";
    }
    std::cout << "[test_env] converting " << pth << " into " << h5 << " (" << stale << ")" << std::endl;
    // Converted under a name of its own and renamed, so no half-written file
    // ever has the cached name.
    const std::string tag = ".tmp" + std::to_string(::getpid());
    const std::string tmp = h5 + tag + ".h5";
    const int rc = run_command("/usr/bin/python3 " + shell_quote(source_dir() + "/weights-tools/convert.py") + " " +
                               shell_quote(pth) + " " + shell_quote(tmp) + " >/dev/null");
    std::error_code ec;
    if (rc != 0 || !file_exists(tmp)) {
      std::filesystem::remove(tmp, ec);
      *why = "weights-tools/convert.py failed on " + pth + " (status " + std::to_string(rc) + ")";
      ADD_FAILURE() << *why;
      return "";
    }
    const std::string digest = sha256_file(tmp);
    std::ofstream(h5 + ".sha256" + tag) << digest << "  raft-small.h5\n";
    std::filesystem::rename(tmp, h5, ec);
    if (!ec) std::filesystem::rename(h5 + ".sha256" + tag, h5 + ".sha256", ec);
    std::filesystem::remove(tmp, ec);
    std::filesystem::remove(h5 + ".sha256" + tag, ec);
    const std::string still = stale_reason(h5, published, version);
    if (!still.empty()) {
      *why = "the freshly converted " + h5 + " does not check out: " + still;
      ADD_FAILURE() << *why;
      return "";
    }
  }
  verified = h5;
  return h5;
}

std::string scratch_dir(const std::string& area) {
  namespace fs = std::filesystem;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "." + info->name();
  std::replace(name.begin(), name.end(), '/', '_');
  // Under this build's own folder, not the machine's /tmp: two builds' suites
  // running at once (two clones, or a sanitizer tree beside the release one)
  // would otherwise wipe each other's folders of the same test.
  const fs::path dir = fs::path(SS_BUILD_DIR) / "test-scratch" / area / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

CliRun run_cli(const std::string& args, const std::string& dir, const std::string& env) {
  const std::string o = dir + "/stdout.txt", e = dir + "/stderr.txt";
  CliRun r;
  r.rc = run_command((env.empty() ? "" : env + " ") + cli_path() + " " + args + " >" + o + " 2>" + e);
  r.out = read_file(o);
  r.err = read_file(e);
  std::remove(o.c_str());
  std::remove(e.c_str());
  return r;
}

}  // namespace ss::test
