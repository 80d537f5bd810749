// Reader for golden HDF5 files (PyTorch intermediates written by
// weights-tools): dataset path -> shape + float32 or uint8 data, and the root
// attributes as strings. Shared by the RAFT and blur-net golden tests.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "models/interfaces.h"
#include "nn/tensor.h"

namespace ss::test {

struct GoldenArray {
  std::vector<int64_t> shape;
  std::string dtype;          // "float32" or "uint8" (anything else is rejected on read)
  std::vector<float> f32;     // when dtype == "float32"
  std::vector<uint8_t> u8;    // when dtype == "uint8"
  int64_t numel() const;
  // A CHW tensor copy of float data: rank 3 as is, rank 2 as (1,H,W), rank 1
  // as (1,1,N). Throws for other ranks or non-float data.
  nn::Tensor tensor() const;
  // (H, W, 3) uint8 as an RgbImage.
  ss::RgbImage rgb() const;
};

class GoldenFile {
 public:
  // Reads every root dataset and attribute; throws ss::Error(InputMissing /
  // BadInput) naming the file on failure.
  static GoldenFile load(const std::string& path);
  const std::string& path() const { return path_; }
  bool has(const std::string& name) const { return arrays_.count(name) != 0; }
  // Throws ss::Error(BadInput) naming the dataset when absent.
  const GoldenArray& get(const std::string& name) const;
  std::vector<std::string> names() const;
  bool has_attr(const std::string& k) const { return attrs_.count(k) != 0; }
  std::string attr(const std::string& k) const;
  long attr_int(const std::string& k) const;

 private:
  std::string path_;
  std::map<std::string, GoldenArray> arrays_;
  std::map<std::string, std::string> attrs_;
};

// Max and mean absolute difference and the max |reference| of two tensors of
// equal shape (shape mismatch gives max_abs = +inf).
struct Diff {
  double max_abs = 0, mean_abs = 0, ref_max = 0;
  std::size_t n = 0;
  double rel() const { return max_abs / (ref_max > 0 ? ref_max : 1.0); }
};
Diff compare(const nn::Tensor& got, const nn::Tensor& ref);

}  // namespace ss::test
