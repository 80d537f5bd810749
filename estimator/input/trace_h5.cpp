#include "estimator/input/trace_h5.h"

#include <omp.h>

#include <cstdio>
#include <fstream>
#include <memory>
#include <vector>

#include "core/error.h"
#include "estimator/input/io.h"
#include "kernels/conv2d.h"
#include "kernels/isa.h"
#include "kernels/kernel_path.h"
#include "nn/hdf5_util.h"

namespace ss::io {

TraceFile::TraceFile(const std::string& path) : path_(path) {
  check_output_file(path);
  tmp_ = open_temp_for(path);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // failures are reported as one-line errors below
  file_ = H5Fcreate(tmp_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  try {
    if (file_ < 0) throw Error(ErrorKind::OutputFailed, "cannot create the trace " + path);
    attr("format", "shutterscope-trace");
    attr("trace_version", int64_t(1));
  } catch (...) {  // no destructor runs for a constructor that throws
    if (file_ >= 0) H5Fclose(file_);
    discard_temp(tmp_);
    throw;
  }
}

TraceFile::~TraceFile() {
  if (file_ >= 0) {
    H5Fclose(file_);
    discard_temp(tmp_);
  }
}

void TraceFile::fail(const std::string& what) {
  throw Error(ErrorKind::OutputFailed, "cannot write " + what + " to the trace " + path_);
}

void TraceFile::record(const std::string& name, const nn::Tensor& t, const nn::TraceMeta& meta) {
  const std::vector<hsize_t> dims{hsize_t(t.c()), hsize_t(t.h()), hsize_t(t.w())};
  if (!nn::h5::write_dataset(file_, name, dims, t.data())) fail("dataset " + name + " (a full disk, or a name traced twice)");
  nn::h5::Id d{H5Dopen2(file_, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (d.id < 0 || !nn::h5::write_attr(d.id, "index", index_) || !nn::h5::write_attr(d.id, "kernel", meta.kernel) ||
      !nn::h5::write_attr(d.id, "activation", std::string(meta.activation)))
    fail("the attributes of " + name);
  ++index_;
}

void TraceFile::image(const std::string& name, const RgbImage& img) {
  if (!nn::h5::write_dataset(file_, name, {hsize_t(img.height), hsize_t(img.width), 3}, img.rgb.data()))
    fail("dataset " + name);
}

void TraceFile::attr(const std::string& key, const std::string& value) {
  if (!nn::h5::write_attr(file_, key, value)) fail("attribute " + key);
}

void TraceFile::attr(const std::string& key, int64_t value) {
  if (!nn::h5::write_attr(file_, key, value)) fail("attribute " + key);
}

void TraceFile::run_attrs(const std::string& command) {
  attr("command", command);
  attr("shutterscope_version", SS_VERSION);
  attr("isa", kernels::isa_name(kernels::active_isa()));
  attr("kernel_path", kernels::reference_mode() ? "reference" : "optimized");
  attr("conv_algo", kernels::conv_algo() == kernels::ConvAlgo::Direct ? "direct" : "auto");
  attr("threads", int64_t(omp_get_max_threads()));
}

void TraceFile::commit() {
  attr("datasets", index_);
  const herr_t rc = H5Fclose(file_);
  file_ = -1;
  if (rc < 0) {
    discard_temp(tmp_);
    throw Error(ErrorKind::OutputFailed, "cannot write the trace " + path_);
  }
  deliver(path_, tmp_);
}

}  // namespace ss::io
