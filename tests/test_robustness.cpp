// Regression tests for what the sanitizers and the fuzz targets found
// (docs/ROBUSTNESS.md). Each reproduces one bug; the fuzz corpus keeps the
// crashing input too (tests/fuzz/corpus/*/crash_*, replayed as FuzzCorpus.*).
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "core/error.h"
#include "estimator/input/io.h"
#include "nn/weights.h"
#include "tests/test_env.h"

using namespace ss;

namespace {

std::string flo_header(int32_t w, int32_t h) {
  const float tag = 202021.25f;
  std::string s(12, '\0');
  std::memcpy(&s[0], &tag, 4);
  std::memcpy(&s[4], &w, 4);
  std::memcpy(&s[8], &h, 4);
  return s;
}

void write(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f << bytes;
}

}  // namespace

// A .flo header claiming 100000 x 100000 (the largest the reader takes) on a
// 12-byte file: read_flo allocated the whole 80 GB tensor before reading the
// first row, so the file gave std::bad_alloc (exit 1, "internal error")
// instead of the BadInput it is, or took the machine's memory where the
// allocation succeeded. The size is now checked against the file first.
TEST(Robustness, FloHeaderLargerThanFileIsBadInputWithoutAllocating) {
  const std::string dir = test::scratch_dir("robustness");
  const std::string p = dir + "/huge.flo";
  write(p, flo_header(100000, 100000));
  try {
    io::read_flo(p);
    FAIL() << "a 12-byte .flo was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadInput) << e.what();
    EXPECT_NE(std::string(e.what()).find("truncated .flo file"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("100000x100000"), std::string::npos) << e.what();
  }
  // One byte short of a 3x2 flow is refused; exactly enough, or more, is read.
  std::string body(3 * 2 * 8, '\0');
  for (size_t i = 0; i < body.size() / 4; ++i) {
    const float v = float(i) - 2.5f;
    std::memcpy(&body[4 * i], &v, 4);
  }
  write(p, flo_header(3, 2) + body.substr(0, body.size() - 1));
  EXPECT_THROW(io::read_flo(p), Error);
  for (const std::string& tail : {std::string(), std::string("trailing")}) {
    write(p, flo_header(3, 2) + body + tail);
    const nn::Tensor t = io::read_flo(p);
    ASSERT_EQ(t.w(), 3);
    ASSERT_EQ(t.h(), 2);
    EXPECT_EQ(t.at(0, 0, 0), -2.5f);
    EXPECT_EQ(t.at(1, 0, 0), -1.5f);
    EXPECT_EQ(t.at(1, 1, 2), 8.5f);
  }
}

namespace {

// A shutterscope weight file whose one float32 dataset, "w", has the given
// dims and no data written: HDF5 allocates no storage for it, so the file
// stays a few KB whatever the dims claim, as a corrupt header would.
void write_claiming_store(const std::string& path, std::vector<hsize_t> dims) {
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(f, 0) << path;
  auto attr = [&](const char* key, const char* value) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, std::strlen(value) + 1);
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(f, key, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, value);
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
  };
  attr("format", "shutterscope-weights");
  attr("format_version", "1");
  attr("model", "fuzz");
  const hid_t sp = H5Screate_simple(int(dims.size()), dims.data(), nullptr);
  const hid_t d = H5Dcreate2(f, "w", H5T_IEEE_F32LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(d, 0);
  H5Dclose(d);
  H5Sclose(sp);
  H5Fclose(f);
}

}  // namespace

// A weight file whose dataset header claims more values than the file can
// hold: WeightStore::load resized the tensor to the claim before reading, so
// 2^54 values gave std::bad_alloc (exit 1, "internal error"/"out of
// memory") and 2^40 tried to allocate 4 TB, where the file is just corrupt
// (found by tests/fuzz/fuzz_weights.cpp; its input is in the corpus as
// crash_huge_dataset.h5). Now both are BadWeights, naming the dataset, and a
// file that holds its data still loads.
TEST(Robustness, WeightDatasetLargerThanFileIsBadWeights) {
  const std::string dir = test::scratch_dir("robustness");
  struct Case {
    std::vector<hsize_t> dims;
    const char* says;
  };
  for (const Case& c : {Case{{hsize_t(1) << 27, hsize_t(1) << 27}, "more than 2^40 values"},
                        Case{{hsize_t(1) << 20, hsize_t(1) << 20}, "more than the"}}) {
    const std::string p = dir + "/claim.h5";
    write_claiming_store(p, c.dims);
    try {
      nn::WeightStore::load(p);
      ADD_FAILURE() << "a store claiming " << c.dims[0] << "x" << c.dims[1] << " values loaded";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::BadWeights) << e.what();
      EXPECT_NE(std::string(e.what()).find("dataset 'w' claims"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(c.says), std::string::npos) << e.what();
    }
  }
  // Unwritten but small: HDF5 gives the fill value (0), and the file holds
  // its few bytes, so it loads.
  const std::string p = dir + "/small.h5";
  write_claiming_store(p, {3, 2});
  const nn::WeightStore ws = nn::WeightStore::load(p);
  ASSERT_EQ(ws.get("w").data.size(), 6u);
  EXPECT_EQ(ws.get("w").data[5], 0.0f);
}
