// Shared by the fuzz targets: a scratch folder of this process's own (the
// readers under test take paths, so each input goes through a real file, as
// it would from a user), and the invariant check that turns a broken promise
// into a crash libFuzzer records.
#pragma once
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "core/error.h"

namespace ss::fuzz {

// /dev/shm when there is one (no disk traffic at thousands of inputs a
// second), else TMPDIR; one folder per process, so parallel fuzzers and ctest
// -j2 never share files.
inline const std::string& scratch() {
  static const std::string dir = [] {
    namespace fs = std::filesystem;
    fs::path base = fs::is_directory("/dev/shm") ? fs::path("/dev/shm") : fs::temp_directory_path();
    fs::path d = base / ("shutterscope-fuzz-" + std::to_string(getpid()));
    fs::create_directories(d);
    return d.string();
  }();
  return dir;
}

inline void write_bytes(const std::string& path, const uint8_t* data, size_t size) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(data), std::streamsize(size));
  if (!f) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
    std::abort();
  }
}

inline std::string read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// A broken invariant: report and abort (libFuzzer saves the input).
#define SS_FUZZ_CHECK(cond, ...)                                  \
  do {                                                            \
    if (!(cond)) {                                                \
      std::fprintf(stderr, "fuzz invariant failed: %s: ", #cond); \
      std::fprintf(stderr, __VA_ARGS__);                          \
      std::fprintf(stderr, "\n");                                 \
      std::abort();                                               \
    }                                                             \
  } while (0)

// The error kinds a reader may throw for a bad file; anything else (another
// kind, or an exception that is not ss::Error, which the CLI reports as an
// internal error, exit 1) is a bug.
inline void expect_kind(const ss::Error& e, std::initializer_list<ss::ErrorKind> allowed) {
  for (ss::ErrorKind k : allowed)
    if (e.kind() == k) return;
  SS_FUZZ_CHECK(false, "unexpected error kind %d: %s", int(e.kind()), e.what());
}

}  // namespace ss::fuzz
