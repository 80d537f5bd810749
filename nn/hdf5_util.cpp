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

// An attribute written again replaces the old one (H5Acreate2 refuses a
// name that exists).
static void drop_attr(hid_t loc, const std::string& key) {
  if (H5Aexists(loc, key.c_str()) > 0) H5Adelete(loc, key.c_str());
}

bool write_attr(hid_t loc, const std::string& key, const std::string& value) {
  drop_attr(loc, key);
  Id t{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(t.id, value.empty() ? 1 : value.size());
  H5Tset_strpad(t.id, H5T_STR_NULLTERM);
  Id sp{H5Screate(H5S_SCALAR), H5Sclose};
  Id a{H5Acreate2(loc, key.c_str(), t.id, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  return a.id >= 0 && H5Awrite(a.id, t.id, value.c_str()) >= 0;
}

bool write_attr(hid_t loc, const std::string& key, int64_t value) {
  drop_attr(loc, key);
  Id sp{H5Screate(H5S_SCALAR), H5Sclose};
  Id a{H5Acreate2(loc, key.c_str(), H5T_STD_I64LE, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  return a.id >= 0 && H5Awrite(a.id, H5T_NATIVE_INT64, &value) >= 0;
}

static bool write_dataset_of(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, hid_t file_type,
                             hid_t mem_type, const void* data) {
  Id sp{H5Screate_simple(int(dims.size()), dims.data(), nullptr), H5Sclose};
  // Intermediate groups ("pair0/fmap1") are made on the way; a plain name
  // keeps the default property list, so such files stay byte for byte what
  // they were (the output pins).
  Id groups{name.find('/') == std::string::npos ? hid_t(-1) : H5Pcreate(H5P_LINK_CREATE), H5Pclose};
  if (groups.id >= 0) H5Pset_create_intermediate_group(groups.id, 1);
  const hid_t lcpl = groups.id >= 0 ? groups.id : H5P_DEFAULT;
  Id d{H5Dcreate2(loc, name.c_str(), file_type, sp.id, lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Dclose};
  return d.id >= 0 && H5Dwrite(d.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0;
}

bool write_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, const float* data) {
  return write_dataset_of(loc, name, dims, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, data);
}

bool write_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, const uint8_t* data) {
  return write_dataset_of(loc, name, dims, H5T_STD_U8LE, H5T_NATIVE_UINT8, data);
}

}  // namespace ss::nn::h5

namespace ss::nn::h5 {

void skip_library_exit_cleanup() { H5dont_atexit(); }

}  // namespace ss::nn::h5
