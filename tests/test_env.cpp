#include "tests/test_env.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>

#include <cstdlib>
#include <filesystem>

namespace ss::test {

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

std::string official_raft_small_h5(std::string* why) {
  const std::string h5 = cache_dir() + "/raft-small.h5";
  if (file_exists(h5)) return h5;
  const std::string shared = shared_dir();
  const std::string pth = shared + "/weights/raft-small.pth";
  if (shared.empty() || !file_exists(pth)) {
    *why = "../shared/weights/raft-small.pth is absent";
    return "";
  }
  if (run_command("/usr/bin/python3 " + source_dir() + "/weights-tools/convert.py " + pth + " " + h5 +
                  " >/dev/null") != 0) {
    *why = "weights-tools/convert.py could not convert " + pth;
    return "";
  }
  return h5;
}

std::string scratch_dir(const std::string& area) {
  namespace fs = std::filesystem;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "." + info->name();
  std::replace(name.begin(), name.end(), '/', '_');
  const fs::path dir = fs::path(::testing::TempDir()) / area / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

}  // namespace ss::test
