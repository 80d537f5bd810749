// The audit trace's SHA-256 (estimator/input/sha256.cpp) against coreutils'
// sha256sum, an independent implementation, at every length around the
// 64-byte block and its 56-byte padding boundary, and against FIPS 180-4's
// own example.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include "core/error.h"
#include "estimator/input/sha256.h"
#include "test_env.h"

namespace {

TEST(Sha256, FipsExampleAndSha256sumAtEveryBlockBoundary) {
  ss::io::Sha256 abc;
  abc.update("abc", 3);
  EXPECT_EQ(abc.hex_digest(), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  if (ss::test::run_command("command -v sha256sum >/dev/null") != 0) GTEST_SKIP() << "sha256sum is not installed";
  const std::string dir = ss::test::scratch_dir("sha256");
  std::mt19937 rng(7);
  for (size_t n : {0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 128, 1000003}) {
    std::string bytes(n, '\0');
    for (auto& c : bytes) c = char(rng());
    const std::string path = dir + "/f" + std::to_string(n);
    std::ofstream(path, std::ios::binary) << bytes;
    EXPECT_EQ(ss::io::sha256_of_file(path), ss::test::sha256_file(path)) << n << " bytes";
    // Fed in uneven pieces, the same digest.
    ss::io::Sha256 h;
    for (size_t i = 0; i < n; i += 7 + i % 13) h.update(bytes.data() + i, std::min<size_t>(7 + i % 13, n - i));
    EXPECT_EQ(h.hex_digest(), ss::test::sha256_file(path)) << n << " bytes in pieces";
  }
  EXPECT_THROW(ss::io::sha256_of_file(dir + "/absent"), ss::Error);
}

}  // namespace
