#include "estimator/input/blur_h5.h"

#include <hdf5.h>

#include <algorithm>

#include "core/error.h"
#include "estimator/input/io.h"
#include "nn/hdf5_util.h"

namespace ss::io {

namespace {

void put_attr(hid_t loc, const std::string& key, const std::string& value) {
  if (!nn::h5::write_attr(loc, key, value)) throw Error(ErrorKind::OutputFailed, "cannot write attribute " + key);
}

void put_dataset(hid_t f, const char* name, const std::vector<hsize_t>& dims, const float* data) {
  if (!nn::h5::write_dataset(f, name, dims, data))
    throw Error(ErrorKind::OutputFailed, std::string("cannot write dataset ") + name);
}

}  // namespace

void write_blur_h5(const std::string& path, const models::BlurField& f, const nn::Tensor* length,
                   const std::vector<std::pair<std::string, std::string>>& attrs) {
  const int H = f.blur.h(), W = f.blur.w();
  std::vector<float> hw2(std::size_t(H) * W * 2);  // (H, W, 2): the layout readers expect
  for (std::size_t i = 0; i < f.blur.plane(); ++i) {
    hw2[2 * i] = f.blur.data()[i];
    hw2[2 * i + 1] = f.blur.data()[f.blur.plane() + i];
  }
  io::write_atomically(path, [&](const std::string& tmp) {
    H5E_auto2_t func;
    void* data;
    H5Eget_auto2(H5E_DEFAULT, &func, &data);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    hid_t file = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (file < 0) {
      H5Eset_auto2(H5E_DEFAULT, func, data);
      throw Error(ErrorKind::OutputFailed, "cannot create " + path);
    }
    try {
      put_dataset(file, "blur", {hsize_t(H), hsize_t(W), 2}, hw2.data());
      put_dataset(file, "confidence", {hsize_t(H), hsize_t(W)}, f.confidence.data());
      if (length) put_dataset(file, "length", {hsize_t(H), hsize_t(W)}, length->data());
      for (const auto& kv : attrs) put_attr(file, kv.first, kv.second);
    } catch (...) {
      H5Fclose(file);
      H5Eset_auto2(H5E_DEFAULT, func, data);
      throw;
    }
    const herr_t rc = H5Fclose(file);
    H5Eset_auto2(H5E_DEFAULT, func, data);
    if (rc < 0) throw Error(ErrorKind::OutputFailed, "cannot write " + path);
  });
}


}  // namespace ss::io
