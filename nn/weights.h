// WeightStore: the versioned HDF5 weight file written by weights-tools/convert.py.
//
// File scheme (format_version 1):
//   root attributes  format="shutterscope-weights", format_version=1, model ("raft"|"blurnet"),
//                    variant, converter_version, source_sha256, plus model hyper-parameters
//   root datasets    one per tensor, named as in the authors' state dict without "module."
//                    (e.g. "fnet.conv1.weight"), float32, the PyTorch shape
//
// Loading reads everything into memory; models then check it against their own
// manifest (names + shapes) and pack what they need once.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace ss::nn {

struct WeightTensor {
  std::vector<int64_t> shape;
  std::string dtype;        // "float32" when usable; anything else is reported by validate()
  std::vector<float> data;  // empty unless dtype == "float32"
  int64_t numel() const;
};

struct ManifestEntry {
  std::string name;
  std::vector<int64_t> shape;
};
using Manifest = std::vector<ManifestEntry>;

std::string shape_str(const std::vector<int64_t>& s);

class WeightStore {
 public:
  // Throws Error(InputMissing) when the file cannot be opened, Error(BadWeights)
  // when it is not a shutterscope weight file or is unreadable.
  static WeightStore load(const std::string& path);
  // Only the root attributes (no tensor data): cheap identity of a weight file
  // for reports. Throws like load().
  static std::map<std::string, std::string> read_attrs(const std::string& path);
  // Every read of a file runs libhdf5 in a forked child (nn/child_process.h):
  // a corrupt file on which libhdf5 itself crashes or hangs is
  // Error(BadWeights), not the end of the tool. prefetch starts that child
  // now, so that it reads while the caller does other work (decoding
  // frames); the next load() of the same file, unchanged, uses it.
  // Errors are reported by that load(), not here.
  static void prefetch(const std::string& path);
  // Builds a store in memory (tests, converters in C++).
  static WeightStore from_tensors(std::map<std::string, WeightTensor> tensors,
                                  std::map<std::string, std::string> attrs);

  const std::string& path() const { return path_; }
  bool has(const std::string& name) const { return tensors_.count(name) != 0; }
  // Throws Error(BadWeights) naming the tensor when absent.
  const WeightTensor& get(const std::string& name) const;
  const std::map<std::string, WeightTensor>& tensors() const { return tensors_; }

  // Attributes are stored as strings whatever their HDF5 type.
  bool has_attr(const std::string& key) const { return attrs_.count(key) != 0; }
  std::string attr(const std::string& key, const std::string& fallback = "") const;
  // The fallback is for an absent attribute; a present one that does not
  // parse as a whole (a corrupt file) throws Error(BadWeights).
  long attr_int(const std::string& key, long fallback) const;
  double attr_float(const std::string& key, double fallback) const;
  const std::map<std::string, std::string>& attrs() const { return attrs_; }

  // Checks model/variant attributes, every manifest name, shape and dtype, that
  // no tensor is missing or extra, and that all values are finite. Throws one
  // Error(BadWeights) that lists every problem found.
  void validate(const std::string& model, const std::string& variant, const Manifest& manifest) const;

 private:
  std::string path_;
  std::map<std::string, WeightTensor> tensors_;
  std::map<std::string, std::string> attrs_;
};

}  // namespace ss::nn
