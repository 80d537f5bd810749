// Fuzz target: the Middlebury .flo reader and writer (estimator/input/io).
// Whatever read_flo accepts, write_flo must write back byte for byte (the
// header and the W*H (u,v) pairs; bytes after them are not part of the flow);
// whatever it refuses must be Error(BadInput), never a crash, another
// exception or an allocation the file's size cannot justify.
#include <cstring>

#include "estimator/input/io.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string in = ss::fuzz::scratch() + "/in.flo";
  const std::string out = ss::fuzz::scratch() + "/out.flo";
  ss::fuzz::write_bytes(in, data, size);
  ss::nn::Tensor flow;
  try {
    flow = ss::io::read_flo(in);
  } catch (const ss::Error& e) {
    ss::fuzz::expect_kind(e, {ss::ErrorKind::BadInput});
    return 0;
  }
  SS_FUZZ_CHECK(flow.c() == 2 && flow.h() > 0 && flow.w() > 0, "shape %s", flow.shape().str().c_str());
  int32_t w = 0, h = 0;
  std::memcpy(&w, data + 4, 4);
  std::memcpy(&h, data + 8, 4);
  SS_FUZZ_CHECK(flow.w() == w && flow.h() == h, "read %dx%d, header says %dx%d", flow.w(), flow.h(), w, h);
  const size_t used = 12 + size_t(w) * size_t(h) * 8;
  SS_FUZZ_CHECK(used <= size, "accepted %zu bytes as a %dx%d flow that needs %zu", size, w, h, used);
  ss::io::write_flo(out, flow);
  const std::string back = ss::fuzz::read_bytes(out);
  SS_FUZZ_CHECK(back.size() == used && std::memcmp(back.data(), data, used) == 0,
                "round trip differs: wrote %zu bytes for %zu read", back.size(), used);
  return 0;
}
