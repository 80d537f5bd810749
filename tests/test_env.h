// Where the tests find data that is not committed: ../shared (the official
// RAFT-small checkpoint, Sintel and FlyingChairs frames) and a cache of files
// derived from it (converted weights, PyTorch reference outputs). Tests that
// need them call GTEST_SKIP with the reason when they are absent.
#pragma once
#include <set>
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
// One run of the built CLI: `ENV shutterscope ARGS` (ENV: shell assignments,
// may be empty), its stdout and stderr captured through files in `dir`
// (removed afterwards).
struct CliRun {
  int rc = -1;
  std::string out, err;
};
CliRun run_cli(const std::string& args, const std::string& dir, const std::string& env = "");
// The official RAFT-small (../shared/weights/raft-small.pth) converted by
// weights-tools/convert.py into cache_dir()/raft-small.h5. The .pth's sha256
// must equal the one ../shared/weights/SHA256SUMS publishes. The cached .h5 is
// reused only when it is what this conversion records: its source_sha256 is
// that published hash, its converter_version is convert.py's
// CONVERTER_VERSION, and its own sha256 equals the one written beside it
// (raft-small.h5.sha256) when it was converted; otherwise it is converted
// again. Returns "" with the reason in *why: an absent optional input
// (../shared, the .pth, python3 with numpy/h5py) is for the caller to skip
// on; a .pth whose hash is wrong, a missing SHA256SUMS entry or a failed
// conversion is also reported as a test failure (ADD_FAILURE), so the
// caller's GTEST_SKIP cannot hide it.
std::string official_raft_small_h5(std::string* why);
bool file_exists(const std::string& path);
// The names of the entries of dir (not recursive), sorted: what a failed
// run must leave unchanged.
std::set<std::string> file_names_in(const std::string& dir);
// sha256 of a file as 64 lowercase hex digits (sha256sum); "" when unreadable.
std::string sha256_file(const std::string& path);
// The whole file as bytes ("" when it cannot be read).
std::string read_file(const std::string& path);
// The hash a SHA256SUMS file ("HASH  NAME" lines, NAME possibly "./"-prefixed)
// gives for name; "" when it has none.
std::string published_sha256(const std::string& sums_file, const std::string& name);
// '...' with embedded quotes escaped, for std::system command lines.
std::string shell_quote(const std::string& s);
// "torch X torchvision Y numpy Z PIL W python V" of the given interpreter
// (asked once per process); "" when it cannot import them.
std::string torch_versions(const std::string& py);
// A fresh, empty folder of the running test's own:
// <build dir>/test-scratch/<area>/<suite>.<test> (parameters' '/' made '_'),
// removed and made again. Tests run in parallel under ctest -j2, each in its
// own process, so no two share one; nor do two builds' suites.
std::string scratch_dir(const std::string& area);

}  // namespace ss::test
