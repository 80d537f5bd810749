#include "tests/golden.h"

#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include "nn/error.h"

namespace ss::test {

namespace {

struct H5Id {
  hid_t id;
  herr_t (*close)(hid_t);
  ~H5Id() {
    if (id >= 0) close(id);
  }
};

std::string attr_string(hid_t attr) {
  H5Id type{H5Aget_type(attr), H5Tclose};
  H5Id space{H5Aget_space(attr), H5Sclose};
  const H5T_class_t cls = H5Tget_class(type.id);
  if (cls == H5T_STRING) {
    if (H5Tis_variable_str(type.id) > 0) {
      H5Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
      H5Tset_size(mem.id, H5T_VARIABLE);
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
  if (H5Sget_simple_extent_npoints(space.id) != 1) return "";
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

struct Ctx {
  std::map<std::string, GoldenArray>* arrays;
  std::string error;
};

herr_t visit_attr(hid_t loc, const char* name, const H5A_info_t*, void* op) {
  auto* attrs = static_cast<std::map<std::string, std::string>*>(op);
  H5Id a{H5Aopen(loc, name, H5P_DEFAULT), H5Aclose};
  if (a.id >= 0) (*attrs)[name] = attr_string(a.id);
  return 0;
}

herr_t visit_dataset(hid_t group, const char* name, const H5L_info_t*, void* op) {
  auto* ctx = static_cast<Ctx*>(op);
  H5O_info_t oinfo;
  if (H5Oget_info_by_name2(group, name, &oinfo, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return 0;
  if (oinfo.type != H5O_TYPE_DATASET) return 0;
  H5Id ds{H5Dopen2(group, name, H5P_DEFAULT), H5Dclose};
  H5Id space{H5Dget_space(ds.id), H5Sclose};
  H5Id type{H5Dget_type(ds.id), H5Tclose};
  const int rank = H5Sget_simple_extent_ndims(space.id);
  std::vector<hsize_t> dims(rank > 0 ? rank : 0);
  if (rank > 0) H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  GoldenArray a;
  for (auto d : dims) a.shape.push_back(int64_t(d));
  const H5T_class_t cls = H5Tget_class(type.id);
  const size_t size = H5Tget_size(type.id);
  herr_t rc = 0;
  if (cls == H5T_FLOAT) {
    // float64 goldens are read as float32 (HDF5 converts); the model is float32.
    a.dtype = "float32";
    a.f32.resize(size_t(a.numel()));
    if (!a.f32.empty()) rc = H5Dread(ds.id, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.f32.data());
  } else if (cls == H5T_INTEGER && size == 1) {
    a.dtype = "uint8";
    a.u8.resize(size_t(a.numel()));
    if (!a.u8.empty()) rc = H5Dread(ds.id, H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.u8.data());
  } else {
    a.dtype = "unsupported";
  }
  if (rc < 0) {
    ctx->error = std::string("cannot read dataset '") + name + "'";
    return -1;
  }
  (*ctx->arrays)[name] = std::move(a);
  return 0;
}

}  // namespace

int64_t GoldenArray::numel() const {
  int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

nn::Tensor GoldenArray::tensor() const {
  if (dtype != "float32") throw Error(ErrorKind::BadInput, "golden array is " + dtype + ", not float32");
  nn::Shape s;
  if (shape.size() == 3)
    s = {int(shape[0]), int(shape[1]), int(shape[2])};
  else if (shape.size() == 2)
    s = {1, int(shape[0]), int(shape[1])};
  else if (shape.size() == 1)
    s = {1, 1, int(shape[0])};
  else
    throw Error(ErrorKind::BadInput, "golden array of rank " + std::to_string(shape.size()) + " has no CHW view");
  nn::Tensor t = nn::Tensor::zeros(s);  // (C, H, W) as mapped above
  std::memcpy(t.data(), f32.data(), f32.size() * sizeof(float));
  return t;
}

models::RgbImage GoldenArray::rgb() const {
  if (dtype != "uint8" || shape.size() != 3 || shape[2] != 3)
    throw Error(ErrorKind::BadInput, "golden image must be uint8 (H,W,3)");
  models::RgbImage im;
  im.height = int(shape[0]);
  im.width = int(shape[1]);
  im.rgb = u8;
  return im;
}

GoldenFile GoldenFile::load(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  if (FILE* f = std::fopen(path.c_str(), "rb"))
    std::fclose(f);
  else
    throw Error(ErrorKind::InputMissing, "golden file not found: " + path);
  if (H5Fis_hdf5(path.c_str()) <= 0) throw Error(ErrorKind::BadInput, "golden file is not HDF5: " + path);
  H5Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadInput, "cannot open golden file: " + path);
  GoldenFile g;
  g.path_ = path;
  H5Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  hsize_t idx = 0;
  H5Aiterate2(root.id, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_attr, &g.attrs_);
  Ctx ctx{&g.arrays_, ""};
  idx = 0;
  if (H5Literate(root.id, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_dataset, &ctx) < 0)
    throw Error(ErrorKind::BadInput, "golden file " + path + ": " + ctx.error);
  return g;
}

const GoldenArray& GoldenFile::get(const std::string& name) const {
  auto it = arrays_.find(name);
  if (it == arrays_.end()) throw Error(ErrorKind::BadInput, "golden file " + path_ + " has no dataset " + name);
  return it->second;
}

std::vector<std::string> GoldenFile::names() const {
  std::vector<std::string> r;
  for (const auto& kv : arrays_) r.push_back(kv.first);
  return r;
}

std::string GoldenFile::attr(const std::string& k) const {
  auto it = attrs_.find(k);
  if (it == attrs_.end()) throw Error(ErrorKind::BadInput, "golden file " + path_ + " has no attribute " + k);
  return it->second;
}

long GoldenFile::attr_int(const std::string& k) const { return std::stol(attr(k)); }

Diff compare(const nn::Tensor& got, const nn::Tensor& ref) {
  Diff d;
  if (got.shape() != ref.shape()) {
    d.max_abs = std::numeric_limits<double>::infinity();
    return d;
  }
  double sum = 0;
  const float* a = got.data();
  const float* b = ref.data();
  for (std::size_t i = 0; i < ref.numel(); ++i) {
    const double e = std::fabs(double(a[i]) - double(b[i]));
    if (!(e <= d.max_abs)) d.max_abs = std::isnan(e) ? std::numeric_limits<double>::infinity() : std::max(d.max_abs, e);
    sum += std::isnan(e) ? 0 : e;
    d.ref_max = std::max(d.ref_max, double(std::fabs(b[i])));
  }
  d.n = ref.numel();
  d.mean_abs = d.n ? sum / double(d.n) : 0;
  return d;
}

}  // namespace ss::test
