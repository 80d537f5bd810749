#include "tests/golden.h"

#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include "core/error.h"
#include "nn/hdf5_util.h"

namespace ss::test {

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

ss::RgbImage GoldenArray::rgb() const {
  if (dtype != "uint8" || shape.size() != 3 || shape[2] != 3)
    throw Error(ErrorKind::BadInput, "golden image must be uint8 (H,W,3)");
  ss::RgbImage im;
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
  nn::h5::Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadInput, "cannot open golden file: " + path);
  GoldenFile g;
  g.path_ = path;
  nn::h5::Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  g.attrs_ = nn::h5::read_attrs(root.id);
  const std::string err = nn::h5::for_each_dataset(root.id, [&](const nn::h5::DatasetInfo& d) -> std::string {
    GoldenArray a;
    a.shape = d.shape;
    herr_t rc = 0;
    if (d.type_class == H5T_FLOAT) {
      // float64 goldens are read as float32 (HDF5 converts); the model is float32.
      a.dtype = "float32";
      a.f32.resize(size_t(a.numel()));
      if (!a.f32.empty()) rc = H5Dread(d.dataset, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.f32.data());
    } else if (d.type_class == H5T_INTEGER && d.type_size == 1) {
      a.dtype = "uint8";
      a.u8.resize(size_t(a.numel()));
      if (!a.u8.empty()) rc = H5Dread(d.dataset, H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.u8.data());
    } else {
      a.dtype = "unsupported";
    }
    if (rc < 0) return std::string("cannot read dataset '") + d.name + "'";
    g.arrays_[d.name] = std::move(a);
    return "";
  });
  if (!err.empty()) throw Error(ErrorKind::BadInput, "golden file " + path + ": " + err);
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
