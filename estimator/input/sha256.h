// SHA-256 (FIPS 180-4), for the weight file's identity an audit trace
// records. Our own few lines rather than a crypto library: the tool needs
// one hash of one file per run, not cryptography, and embedded users should
// not carry libcrypto for it. tests/test_sha256.cpp checks it against
// coreutils' sha256sum and the FIPS examples.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>

namespace ss::io {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, std::size_t bytes);
  // 64 lowercase hex digits; the object is spent afterwards.
  std::string hex_digest();

 private:
  void block(const uint8_t* p);  // one 64-byte block into state_
  std::array<uint32_t, 8> state_;
  std::array<uint8_t, 64> buf_{};
  std::size_t buffered_ = 0;
  uint64_t total_bytes_ = 0;
};

// sha256 of a file as 64 lowercase hex digits; Error(InputMissing) when it
// cannot be read.
std::string sha256_of_file(const std::string& path);

}  // namespace ss::io
