// The audit trace: a sink the models hand every named intermediate tensor to
// (`--trace FILE.h5`, estimator/input/trace_h5.h; the golden tests). Models
// hold a `Trace*` that is null by default, so the normal path costs one
// pointer test per named point and never allocates; with a sink, the names,
// descriptions and any reshaped copies are made only then.
//
// Names follow the PyTorch module whose output the tensor is (the weight
// file's prefixes, e.g. `fnet.layer1.0.conv1`), so a reference run can hook
// the same modules (weights-tools/compare_trace.py). A module run on a batch
// of two (RAFT's feature encoder on both images) gets `[0]` / `[1]`; one run
// once per RAFT iteration gets the prefix `iter{k}_`.
#pragma once
#include <functional>
#include <string>

#include "nn/tensor.h"

namespace ss::nn {

// What the trace says about one tensor besides its values.
struct TraceMeta {
  // The kernel that produced it: op, form and ISA, e.g. "conv2d winograd
  // F(2x2,3x3) avx2", "corr_lookup avx2", "conv2d reference" (kernel_desc).
  std::string kernel;
  // The activation our fused kernel applied after the named module, which a
  // hook on that module does not see (torch applies it outside the module):
  // "none", "relu", "sigmoid" or "tanh".
  const char* activation = "none";
};

class Trace {
 public:
  virtual ~Trace() = default;
  // t is a view valid only during the call: copy what is kept.
  virtual void record(const std::string& name, const Tensor& t, const TraceMeta& meta) = 0;
};

// A Trace over a callable (tests).
class FnTrace : public Trace {
 public:
  using Fn = std::function<void(const std::string& name, const Tensor& t, const TraceMeta& meta)>;
  explicit FnTrace(Fn f) : f_(std::move(f)) {}
  void record(const std::string& name, const Tensor& t, const TraceMeta& meta) override { f_(name, t, meta); }

 private:
  Fn f_;
};

// Hands everything to `inner` under `prefix` + name (estimate's "pair0/",
// "pair0/blur/": one file, a group per pair and model).
class PrefixTrace : public Trace {
 public:
  explicit PrefixTrace(Trace* inner) : inner_(inner) {}
  std::string prefix;
  void record(const std::string& name, const Tensor& t, const TraceMeta& meta) override {
    inner_->record(prefix + name, t, meta);
  }

 private:
  Trace* inner_;
};

// "<op> <active ISA>" on the optimized path, "<op> reference" in reference
// mode: the description of a kernel that takes no packed form.
std::string kernel_desc(const char* op);

}  // namespace ss::nn
