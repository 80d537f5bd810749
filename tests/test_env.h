// Where the tests find data that is not committed: ../shared (the official
// RAFT-small checkpoint, Sintel and FlyingChairs frames) and a cache of files
// derived from it (converted weights, PyTorch reference outputs). Tests that
// need them call GTEST_SKIP with the reason when they are absent.
#pragma once
#include <string>

namespace ss::test {

// $SHUTTERSCOPE_SHARED, else <source>/../shared; "" when neither exists.
std::string shared_dir();
// $SHUTTERSCOPE_CACHE, else <build>/cache; created on demand.
std::string cache_dir();
// <source>/tests/data: committed fixtures built from seeded random weights.
std::string fixture_dir();
std::string source_dir();
// The Debian python3 that has torch, torchvision, numpy and h5py, or "" with
// the reason in *why.
std::string torch_python(std::string* why);
// Runs a shell command, returning its exit status; output goes to the test log.
int run_command(const std::string& cmd);
std::string cli_path();
// The official RAFT-small (../shared/weights/raft-small.pth) converted by
// weights-tools/convert.py into cache_dir(), reused when present; "" with the
// reason in *why when ../shared lacks it or the conversion fails.
std::string official_raft_small_h5(std::string* why);
bool file_exists(const std::string& path);
// A fresh, empty folder of the running test's own: <TempDir>/<area>/<suite>.<test>
// (parameters' '/' made '_'), removed and made again. Tests run in parallel
// under ctest -j2, each in its own process, so no two share one.
std::string scratch_dir(const std::string& area);

}  // namespace ss::test
