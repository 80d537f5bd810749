#include "nn/hdf5_util.h"

#include <cstdio>

namespace ss::nn::h5 {

std::string attr_as_string(hid_t attr) {
  Id type{H5Aget_type(attr), H5Tclose};
  Id space{H5Aget_space(attr), H5Sclose};
  const H5T_class_t cls = H5Tget_class(type.id);
  if (cls == H5T_STRING) {
    if (H5Tis_variable_str(type.id) > 0) {
      Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
      H5Tset_size(mem.id, H5T_VARIABLE);
      // h5py writes UTF-8 variable strings; a memory type of the same cset
      // avoids a conversion HDF5 may refuse.
      H5Tset_cset(mem.id, H5Tget_cset(type.id));
      char* s = nullptr;
      if (H5Aread(attr, mem.id, &s) < 0 || !s) return "";
      std::string r(s);
      H5free_memory(s);
      return r;
    }
    const size_t sz = H5Tget_size(type.id);
    std::string buf(sz, '\0');
    Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
    H5Tset_size(mem.id, sz);
    if (H5Aread(attr, mem.id, buf.data()) < 0) return "";
    return std::string(buf.c_str());
  }
  if (H5Sget_simple_extent_npoints(space.id) != 1) return "";  // array attributes are not used by the scheme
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

namespace {

herr_t visit_attr(hid_t loc, const char* name, const H5A_info_t*, void* op) {
  auto* attrs = static_cast<std::map<std::string, std::string>*>(op);
  Id a{H5Aopen(loc, name, H5P_DEFAULT), H5Aclose};
  if (a.id >= 0) (*attrs)[name] = attr_as_string(a.id);
  return 0;
}

struct DatasetCtx {
  const std::function<std::string(const DatasetInfo&)>* fn;
  std::string error;
};

herr_t visit_dataset(hid_t group, const char* name, const H5L_info_t*, void* op) {
  auto* ctx = static_cast<DatasetCtx*>(op);
  H5O_info_t oinfo;
  if (H5Oget_info_by_name2(group, name, &oinfo, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return 0;
  if (oinfo.type != H5O_TYPE_DATASET) return 0;
  Id ds{H5Dopen2(group, name, H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) {
    ctx->error = std::string("cannot open dataset '") + name + "'";
    return -1;
  }
  Id space{H5Dget_space(ds.id), H5Sclose};
  Id type{H5Dget_type(ds.id), H5Tclose};
  const int rank = H5Sget_simple_extent_ndims(space.id);
  std::vector<hsize_t> dims(rank > 0 ? rank : 0);
  if (rank > 0) H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  DatasetInfo info{name, ds.id, {}, H5Tget_class(type.id), H5Tget_size(type.id)};
  for (auto d : dims) info.shape.push_back(static_cast<int64_t>(d));
  ctx->error = (*ctx->fn)(info);
  return ctx->error.empty() ? 0 : -1;
}

}  // namespace

std::map<std::string, std::string> read_attrs(hid_t loc) {
  std::map<std::string, std::string> attrs;
  hsize_t idx = 0;
  H5Aiterate2(loc, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_attr, &attrs);
  return attrs;
}

std::string for_each_dataset(hid_t group, const std::function<std::string(const DatasetInfo&)>& fn) {
  DatasetCtx ctx{&fn, ""};
  hsize_t idx = 0;
  if (H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, &idx, visit_dataset, &ctx) < 0 && ctx.error.empty())
    ctx.error = "unreadable (truncated?)";
  return ctx.error;
}

}  // namespace ss::nn::h5
