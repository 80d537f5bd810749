#include "nn/weights.h"

#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "core/error.h"
#include "nn/hdf5_util.h"

namespace ss::nn {

int64_t WeightTensor::numel() const {
  int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

std::string shape_str(const std::vector<int64_t>& s) {
  std::string r = "(";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? "," : "") + std::to_string(s[i]);
  return r + ")";
}

namespace {

// Opens `path` read-only for load() and read_attrs(), mapping each way it can
// fail to the error the CLI reports.
h5::Id open_weight_file(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // our messages replace HDF5's stack dumps
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    std::fclose(f);
  } else {
    throw Error(ErrorKind::InputMissing, "weight file not found or unreadable: " + path);
  }
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw Error(ErrorKind::BadWeights, "weight file is not HDF5 (corrupt or wrong format): " + path);
  h5::Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadWeights, "cannot open HDF5 weight file (corrupt?): " + path);
  return file;
}

// "" when dataset d's float32 values can be in a file of file_bytes: the
// element count does not overflow, and the bytes fit in the file (stored
// as is) or in 1032 times it (through filters: deflate, the scheme's only
// compressor, cannot do better than about 1032:1).
std::string dataset_claim_problem(const h5::DatasetInfo& d, hsize_t file_bytes) {
  constexpr uint64_t kMaxValues = uint64_t(1) << 40;
  uint64_t n = 1;
  for (int64_t dim : d.shape) {
    if (dim < 0 || (dim > 0 && n > kMaxValues / uint64_t(dim)))
      return std::string("dataset '") + d.name + "' claims a shape of more than 2^40 values (corrupt file?)";
    n *= uint64_t(dim);
  }
  h5::Id dcpl{H5Dget_create_plist(d.dataset), H5Pclose};
  const int filters = dcpl.id >= 0 ? H5Pget_nfilters(dcpl.id) : 0;
  const uint64_t limit = uint64_t(file_bytes) * (filters > 0 ? 1032 : 1);
  if (n * 4 > limit)
    return std::string("dataset '") + d.name + "' claims " + shape_str(d.shape) + " float32 values, " +
           std::to_string(n * 4) + " bytes, more than the " + std::to_string(file_bytes) + "-byte file can hold" +
           (filters > 0 ? " compressed" : "") + " (truncated or corrupt)";
  return "";
}

}  // namespace

WeightStore WeightStore::load(const std::string& path) {
  h5::Id file = open_weight_file(path);
  WeightStore ws;
  ws.path_ = path;
  hsize_t file_bytes = 0;
  if (H5Fget_filesize(file.id, &file_bytes) < 0) throw Error(ErrorKind::BadWeights, "cannot size weight file: " + path);
  h5::Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  ws.attrs_ = h5::read_attrs(root.id);
  const std::string err = h5::for_each_dataset(root.id, [&](const h5::DatasetInfo& d) -> std::string {
    WeightTensor t;
    t.shape = d.shape;
    if (d.type_class == H5T_FLOAT && d.type_size == 4) {
      t.dtype = "float32";
      // The shape is the file's claim: it must be backed by the file before
      // anything is allocated. A corrupt header claiming 2^54 values made
      // the resize below throw std::bad_alloc (exit 1, "out of memory")
      // instead of BadWeights, and a claim of a few GB was allocated
      // before the read failed (found by tests/fuzz/fuzz_weights.cpp).
      const std::string claim = dataset_claim_problem(d, file_bytes);
      if (!claim.empty()) return claim;
      t.data.resize(static_cast<size_t>(t.numel()));
      if (!t.data.empty() &&
          H5Dread(d.dataset, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.data.data()) < 0)
        return std::string("cannot read dataset '") + d.name + "' (truncated file?)";
    } else {
      // Kept with its dtype so get() callers get a precise "wrong dtype" error.
      t.dtype = (d.type_class == H5T_FLOAT ? "float" : d.type_class == H5T_INTEGER ? "int" : "other") +
                std::to_string(d.type_size * 8);
    }
    ws.tensors_[d.name] = std::move(t);
    return "";
  });
  if (!err.empty()) throw Error(ErrorKind::BadWeights, "weight file " + path + ": " + err);
  if (ws.attr("format") != "shutterscope-weights")
    throw Error(ErrorKind::BadWeights, "weight file " + path +
                                           " lacks format=shutterscope-weights; convert it with "
                                           "weights-tools/convert.py");
  if (ws.attr_int("format_version", -1) != 1)
    throw Error(ErrorKind::BadWeights, "weight file " + path + " has format_version " + ws.attr("format_version") +
                                           ", this build reads version 1");
  return ws;
}

std::map<std::string, std::string> WeightStore::read_attrs(const std::string& path) {
  h5::Id file = open_weight_file(path);
  h5::Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  return h5::read_attrs(root.id);
}

WeightStore WeightStore::from_tensors(std::map<std::string, WeightTensor> tensors,
                                      std::map<std::string, std::string> attrs) {
  WeightStore ws;
  ws.path_ = "<memory>";
  ws.tensors_ = std::move(tensors);
  ws.attrs_ = std::move(attrs);
  return ws;
}

const WeightTensor& WeightStore::get(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw Error(ErrorKind::BadWeights, "weight file " + path_ + " has no tensor '" + name + "'");
  return it->second;
}

std::string WeightStore::attr(const std::string& key, const std::string& fallback) const {
  auto it = attrs_.find(key);
  return it == attrs_.end() ? fallback : it->second;
}

namespace {

// An attribute's text as a whole number: a value that is there but does not
// parse (or has trailing junk) is a corrupt file, not a missing attribute,
// whose fallback would let it pass a check.
template <class T, class Parse>
T parse_whole(const std::string& key, const std::string& text, const char* what, Parse parse) {
  size_t used = 0;
  T v{};
  try {
    v = parse(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size())
    throw Error(ErrorKind::BadWeights, "weight file attribute " + key + "='" + text + "' is not " + what);
  return v;
}

}  // namespace

long WeightStore::attr_int(const std::string& key, long fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  return parse_whole<long>(key, it->second, "an integer",
                           [](const std::string& s, size_t* used) { return std::stol(s, used); });
}

double WeightStore::attr_float(const std::string& key, double fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  return parse_whole<double>(key, it->second, "a number",
                             [](const std::string& s, size_t* used) { return std::stod(s, used); });
}

void WeightStore::validate(const std::string& model, const std::string& variant, const Manifest& manifest) const {
  std::vector<std::string> problems;
  if (attr("model") != model)
    problems.push_back("model is '" + attr("model", "<none>") + "', expected '" + model + "'");
  if (!variant.empty() && attr("variant") != variant)
    problems.push_back("variant is '" + attr("variant", "<none>") + "', expected '" + variant + "'");
  std::set<std::string> expected;
  for (const auto& e : manifest) {
    expected.insert(e.name);
    auto it = tensors_.find(e.name);
    if (it == tensors_.end()) {
      problems.push_back("missing tensor " + e.name + " " + shape_str(e.shape));
      continue;
    }
    const WeightTensor& t = it->second;
    if (t.dtype != "float32") problems.push_back("tensor " + e.name + " has dtype " + t.dtype + ", expected float32");
    if (t.shape != e.shape)
      problems.push_back("tensor " + e.name + " has shape " + shape_str(t.shape) + ", expected " + shape_str(e.shape));
    size_t bad = 0;
    for (float v : t.data) bad += !std::isfinite(v);
    if (bad) problems.push_back("tensor " + e.name + " has " + std::to_string(bad) + " NaN/Inf values");
  }
  for (const auto& kv : tensors_)
    if (!expected.count(kv.first)) problems.push_back("extra tensor " + kv.first + " " + shape_str(kv.second.shape));
  if (problems.empty()) return;
  std::ostringstream msg;
  msg << "weight file " << path_ << " does not match the " << model << (variant.empty() ? "" : "-" + variant)
      << " manifest (" << problems.size() << " problem" << (problems.size() > 1 ? "s" : "") << "): ";
  for (size_t i = 0; i < problems.size(); ++i) msg << (i ? "; " : "") << problems[i];
  throw Error(ErrorKind::BadWeights, msg.str());
}

}  // namespace ss::nn
