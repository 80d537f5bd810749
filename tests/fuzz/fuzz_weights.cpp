// Fuzz target: the HDF5 weight loader and its manifest validator
// (nn/weights, nn/hdf5_util), and the models' checks of a store (the
// registry's load_model: model/variant dispatch, blurnet's widths and label
// tables, the real manifests). The input is the weight file's bytes. A file
// the loader refuses must give Error(BadWeights), never a crash, another
// exception (the CLI's "internal error") or an allocation the file cannot
// back; a file it accepts must give the same attributes through read_attrs,
// typed attribute reads that either parse or throw BadWeights, and a
// validation that names every problem or none.
#include <cmath>
#include <cstdlib>

#include "models/interfaces.h"
#include "nn/weights.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

// The manifest the seed corpus's valid store matches
// (tests/fuzz/make_corpus.py), so that mutations start from a store that
// passes and the validator's every branch is near.
const ss::nn::Manifest kManifest = {{"conv.weight", {2, 1, 3, 3}}, {"conv.bias", {2}}, {"head.weight", {3, 2}}};

void check_store(const ss::nn::WeightStore& ws, const std::string& path) {
  SS_FUZZ_CHECK(ss::nn::WeightStore::read_attrs(path) == ws.attrs(), "read_attrs differs from load's attributes");
  for (const auto& kv : ws.attrs()) {
    try {
      ws.attr_int(kv.first, 0);
    } catch (const ss::Error& e) {
      ss::fuzz::expect_kind(e, {ss::ErrorKind::BadWeights});
    }
    try {
      ws.attr_float(kv.first, 0);
    } catch (const ss::Error& e) {
      ss::fuzz::expect_kind(e, {ss::ErrorKind::BadWeights});
    }
  }
  for (const auto& kv : ws.tensors()) {
    const ss::nn::WeightTensor& t = kv.second;
    for (int64_t d : t.shape) SS_FUZZ_CHECK(d >= 0, "tensor %s has a negative dimension", kv.first.c_str());
    if (t.dtype == "float32")
      SS_FUZZ_CHECK(int64_t(t.data.size()) == t.numel(), "tensor %s holds %zu values for shape %s", kv.first.c_str(),
                    t.data.size(), ss::nn::shape_str(t.shape).c_str());
    else
      SS_FUZZ_CHECK(t.data.empty(), "tensor %s of dtype %s holds data", kv.first.c_str(), t.dtype.c_str());
  }
  bool valid = true;
  try {
    ws.validate("fuzz", "", kManifest);
  } catch (const ss::Error& e) {
    ss::fuzz::expect_kind(e, {ss::ErrorKind::BadWeights});
    valid = false;
  }
  if (valid) {  // then every manifest tensor is there, float32, of its shape and finite
    for (const auto& m : kManifest) {
      const ss::nn::WeightTensor& t = ws.get(m.name);
      SS_FUZZ_CHECK(t.shape == m.shape && t.dtype == "float32", "validate passed %s", m.name.c_str());
      for (float v : t.data) SS_FUZZ_CHECK(std::isfinite(v), "validate passed a non-finite value in %s", m.name.c_str());
    }
    SS_FUZZ_CHECK(ws.tensors().size() == kManifest.size(), "validate passed an extra tensor");
  }
}

}  // namespace

// libFuzzer (not the corpus replay, whose main does not call this): read
// in this process, so that the coverage of our reader guides the mutations
// (in a child it would be lost; libhdf5 is not instrumented either way).
// SHUTTERSCOPE_HDF5_IN_PROCESS=0 in the environment fuzzes the product's
// child instead. The replay keeps the child, so CI replays the libhdf5
// faults (FuzzCorpus.weights_hdf5_faults) as the tool meets them.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  setenv("SHUTTERSCOPE_HDF5_IN_PROCESS", "1", 0);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = ss::fuzz::scratch() + "/weights.h5";
  ss::fuzz::write_bytes(path, data, size);
  std::string model;
  try {
    const ss::nn::WeightStore ws = ss::nn::WeightStore::load(path);
    model = ws.attr("model");
    check_store(ws, path);
  } catch (const ss::Error& e) {
    ss::fuzz::expect_kind(e, {ss::ErrorKind::BadWeights});
    return 0;
  }
  // The models' own checks, for the kind the file claims to be.
  const ss::models::ModelKind kind = model == "blurnet"      ? ss::models::ModelKind::Blur
                                     : model == "blurlength" ? ss::models::ModelKind::BlurLength
                                                             : ss::models::ModelKind::OpticalFlow;
  try {
    ss::models::load_model(path, kind);
  } catch (const ss::Error& e) {
    ss::fuzz::expect_kind(e, {ss::ErrorKind::BadWeights});
  }
  return 0;
}
