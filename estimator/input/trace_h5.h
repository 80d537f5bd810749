// The audit trace file behind `--trace FILE.h5` (flow, blur, estimate):
// every named intermediate a model hands its nn::Trace, written to HDF5 as
// it arrives (a trace of RAFT at 1024x436 is several hundred MB, which is
// not held in memory). Layout (docs/ARCHITECTURE.md, "Audit trace"):
//   root attributes  format "shutterscope-trace", trace_version, the
//                    command, every setting, each model's weight file and
//                    its sha256, the kernel ISA and path;
//   datasets         float32 in the tensor's (C, H, W) shape, named as the
//                    model names them (nn/trace.h), each with attributes
//                    index (execution order over the whole file), kernel
//                    and activation; the input frames as uint8 (H, W, 3);
//   groups           `estimate` puts pair i under "pair{i}/" (and the blur
//                    model's tensors under "pair{i}/blur/", nn::PrefixTrace).
// The file is written under a temporary name beside the target and renamed
// by commit(); without commit (an error on the way) the temporary is
// removed, so a failed run leaves no partial trace.
#pragma once
#include <hdf5.h>

#include <cstdint>
#include <string>

#include "core/image.h"
#include "nn/trace.h"

namespace ss::io {

class TraceFile : public nn::Trace {
 public:
  // Error(OutputFailed) naming `path` when its directory is missing or not
  // writable, or the temporary cannot be created.
  explicit TraceFile(const std::string& path);
  ~TraceFile() override;
  TraceFile(const TraceFile&) = delete;
  TraceFile& operator=(const TraceFile&) = delete;

  void record(const std::string& name, const nn::Tensor& t, const nn::TraceMeta& meta) override;
  // A frame as the model received it, uint8 (H, W, 3); a name with '/'
  // ("pair0/image1") makes its groups.
  void image(const std::string& name, const RgbImage& img);
  // Root attributes (settings).
  void attr(const std::string& key, const std::string& value);
  void attr(const std::string& key, int64_t value);
  // The kernel ISA, path and convolution form, the thread count and the
  // version of this build, as root attributes.
  void run_attrs(const std::string& command);

  // Closes the file and renames it over the target. Error(OutputFailed).
  void commit();
  int64_t datasets() const { return index_; }

 private:
  void fail(const std::string& what);
  std::string path_, tmp_;
  hid_t file_ = -1;
  int64_t index_ = 0;
};

}  // namespace ss::io
