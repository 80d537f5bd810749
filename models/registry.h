// The model registry: which class a weight file becomes, chosen by its
// `model` and `variant` attributes (nn/weights.h, weights-tools/h5_writer.py),
// and the file name each model is found under by default. The factories of
// models/interfaces.h read this table; nothing else lists the models.
//
// Adding a model: its own file(s) in models/ (layers from nn/layers.h, one
// layout(), a manifest derived from the layers; docs/ARCHITECTURE.md, "Adding
// a model") and one row in model_registry() (registry.cpp).
#pragma once
#include <memory>
#include <vector>

#include "models/interfaces.h"
#include "nn/weights.h"

namespace ss::models {

struct ModelEntry {
  const char* model;         // the weight file's `model` attribute
  const char* variant;       // its `variant` attribute; "" accepts every variant (the model checks it)
  ModelKind kind;            // the interface the class implements (derived from the class)
  const char* default_file;  // looked for in the weight search path when no file is given
  std::unique_ptr<Model> (*make)(const nn::WeightStore& ws, const ModelOptions& opt);
};

// Every model this build runs, in order of preference: the first row of a
// kind is that kind's default.
const std::vector<ModelEntry>& model_registry();

}  // namespace ss::models
