#include "nn/weights.h"

#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "nn/error.h"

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

// RAII for HDF5 ids so early throws never leak handles.
struct H5Id {
  hid_t id;
  herr_t (*close)(hid_t);
  ~H5Id() {
    if (id >= 0) close(id);
  }
};

std::string read_attr_as_string(hid_t attr) {
  H5Id type{H5Aget_type(attr), H5Tclose};
  H5Id space{H5Aget_space(attr), H5Sclose};
  const H5T_class_t cls = H5Tget_class(type.id);
  const hssize_t n = H5Sget_simple_extent_npoints(space.id);
  if (cls == H5T_STRING) {
    if (H5Tis_variable_str(type.id) > 0) {
      H5Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
      H5Tset_size(mem.id, H5T_VARIABLE);
      H5Tset_cset(mem.id, H5Tget_cset(type.id));
      char* s = nullptr;
      if (H5Aread(attr, mem.id, &s) < 0 || !s) return "";
      std::string r(s);
      H5free_memory(s);
      return r;
    }
    const size_t sz = H5Tget_size(type.id);
    std::string buf(sz, '\0');
    H5Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
    H5Tset_size(mem.id, sz);
    if (H5Aread(attr, mem.id, buf.data()) < 0) return "";
    return std::string(buf.c_str());
  }
  if (n != 1) return "";  // array attributes are not used by the scheme
  if (cls == H5T_INTEGER) {
    long long v = 0;
    H5Aread(attr, H5T_NATIVE_LLONG, &v);
    return std::to_string(v);
  }
  if (cls == H5T_FLOAT) {
    double v = 0;
    H5Aread(attr, H5T_NATIVE_DOUBLE, &v);
    char b[64];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
  }
  return "";
}

struct LoadCtx {
  WeightStore* store;
  std::map<std::string, WeightTensor>* tensors;
  std::string error;
};

herr_t visit_dataset(hid_t group, const char* name, const H5L_info_t*, void* op) {
  auto* ctx = static_cast<LoadCtx*>(op);
  H5O_info_t oinfo;
  if (H5Oget_info_by_name2(group, name, &oinfo, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return 0;
  if (oinfo.type != H5O_TYPE_DATASET) return 0;
  H5Id ds{H5Dopen2(group, name, H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) {
    ctx->error = std::string("cannot open dataset '") + name + "'";
    return -1;
  }
  H5Id space{H5Dget_space(ds.id), H5Sclose};
  H5Id type{H5Dget_type(ds.id), H5Tclose};
  const int rank = H5Sget_simple_extent_ndims(space.id);
  std::vector<hsize_t> dims(rank > 0 ? rank : 0);
  if (rank > 0) H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  WeightTensor t;
  for (auto d : dims) t.shape.push_back(static_cast<int64_t>(d));
  const H5T_class_t cls = H5Tget_class(type.id);
  const size_t size = H5Tget_size(type.id);
  if (cls == H5T_FLOAT && size == 4) {
    t.dtype = "float32";
    t.data.resize(static_cast<size_t>(t.numel()));
    if (!t.data.empty() && H5Dread(ds.id, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.data.data()) < 0) {
      ctx->error = std::string("cannot read dataset '") + name + "' (truncated file?)";
      return -1;
    }
  } else {
    t.dtype = (cls == H5T_FLOAT ? "float" : cls == H5T_INTEGER ? "int" : "other") + std::to_string(size * 8);
  }
  (*ctx->tensors)[name] = std::move(t);
  return 0;
}

herr_t visit_attr(hid_t loc, const char* name, const H5A_info_t*, void* op) {
  auto* attrs = static_cast<std::map<std::string, std::string>*>(op);
  H5Id a{H5Aopen(loc, name, H5P_DEFAULT), H5Aclose};
  if (a.id >= 0) (*attrs)[name] = read_attr_as_string(a.id);
  return 0;
}

}  // namespace

WeightStore WeightStore::load(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // our messages replace HDF5's stack dumps
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    std::fclose(f);
  } else {
    throw Error(ErrorKind::InputMissing, "weight file not found or unreadable: " + path);
  }
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw Error(ErrorKind::BadWeights, "weight file is not HDF5 (corrupt or wrong format): " + path);
  H5Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadWeights, "cannot open HDF5 weight file (corrupt?): " + path);

  WeightStore ws;
  ws.path_ = path;
  H5Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  hsize_t idx = 0;
  H5Aiterate2(root.id, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_attr, &ws.attrs_);
  LoadCtx ctx{&ws, &ws.tensors_, ""};
  idx = 0;
  if (H5Literate(root.id, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_dataset, &ctx) < 0)
    throw Error(ErrorKind::BadWeights,
                "weight file " + path + ": " + (ctx.error.empty() ? "unreadable (truncated?)" : ctx.error));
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
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    std::fclose(f);
  } else {
    throw Error(ErrorKind::InputMissing, "weight file not found or unreadable: " + path);
  }
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw Error(ErrorKind::BadWeights, "weight file is not HDF5 (corrupt or wrong format): " + path);
  H5Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadWeights, "cannot open HDF5 weight file (corrupt?): " + path);
  H5Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  std::map<std::string, std::string> attrs;
  hsize_t idx = 0;
  H5Aiterate2(root.id, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_attr, &attrs);
  return attrs;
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

long WeightStore::attr_int(const std::string& key, long fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  try {
    return std::stol(it->second);
  } catch (...) {
    return fallback;
  }
}

double WeightStore::attr_float(const std::string& key, double fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  try {
    return std::stod(it->second);
  } catch (...) {
    return fallback;
  }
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
