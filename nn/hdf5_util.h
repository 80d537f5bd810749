// Small HDF5 C-API helpers shared by the weight store (nn/weights.cpp), the
// golden-file reader of the tests and the blur CLI's writer, so the reading
// rules for attributes and datasets live in one place.
#pragma once
#include <hdf5.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

namespace ss::nn::h5 {

// RAII for an HDF5 id so early returns and throws never leak handles; a
// negative id (failed call) is not closed.
struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  Id(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  Id(Id&& o) noexcept : id(o.id), close(o.close) { o.id = -1; }
  Id& operator=(Id&&) = delete;
  ~Id() {
    if (id >= 0) close(id);
  }
};

// A scalar attribute as text: strings (fixed or variable length) as is,
// integers in decimal, floats with %.17g (round-trips a double). Array
// attributes and other classes give "".
std::string attr_as_string(hid_t attr);

// Every attribute of `loc` (a file, group or dataset), name -> attr_as_string.
std::map<std::string, std::string> read_attrs(hid_t loc);

// One dataset directly below a group, as handed to for_each_dataset.
struct DatasetInfo {
  const char* name;
  hid_t dataset;               // open for the duration of the callback
  std::vector<int64_t> shape;  // dims, outermost first (empty for a scalar)
  H5T_class_t type_class;      // of the stored type
  std::size_t type_size;       // bytes per element of the stored type
};

// Calls fn for each dataset directly below `group` (by name order; groups and
// other links are skipped). fn returns "" to go on or an error message to
// stop. Returns the first error ("" when all went through).
std::string for_each_dataset(hid_t group, const std::function<std::string(const DatasetInfo&)>& fn);

// Writers (the blur CLI's file, the audit trace): a scalar string or int64
// attribute on `loc`, and a little-endian float32 or uint8 dataset of shape
// `dims` directly below `loc` (an attribute written again is replaced).
// They return false when HDF5 refuses (the caller names the file in its
// error).
bool write_attr(hid_t loc, const std::string& key, const std::string& value);
bool write_attr(hid_t loc, const std::string& key, int64_t value);
bool write_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, const float* data);
bool write_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, const uint8_t* data);

// Call first in main(), before any HDF5 call: libhdf5 then registers no
// exit handler. Its handler closes every file still open, and Debian's
// 1.10.8 segfaults in H5F__close_cb on a file whose write failed (a full
// disk): the failure was reported and the temporary removed, so nothing is
// left for it to flush.
void skip_library_exit_cleanup();

}  // namespace ss::nn::h5
