// The model registry (models/registry.h) and the factories of
// models/interfaces.h that dispatch on it.
#include "models/registry.h"

#include <algorithm>
#include <string>
#include <type_traits>

#include "core/error.h"
#include "models/blurlength.h"
#include "models/blurnet.h"
#include "models/raft.h"

namespace ss::models {

namespace {

// The interface a model class implements.
template <class M>
constexpr ModelKind kind_of() {
  if constexpr (std::is_base_of_v<OpticalFlowModel, M>) {
    return ModelKind::OpticalFlow;
  } else if constexpr (std::is_base_of_v<BlurModel, M>) {
    return ModelKind::Blur;
  } else {
    static_assert(std::is_base_of_v<BlurLengthModel, M>, "a registered model implements one of the interfaces");
    return ModelKind::BlurLength;
  }
}

// M's constructor (which validates the store) with its interface's options.
template <class M>
std::unique_ptr<Model> make(const nn::WeightStore& ws, const ModelOptions& opt) {
  if constexpr (kind_of<M>() == ModelKind::OpticalFlow)
    return std::make_unique<M>(ws, opt.flow);
  else if constexpr (kind_of<M>() == ModelKind::Blur)
    return std::make_unique<M>(ws, opt.blur);
  else
    return std::make_unique<M>(ws);
}

template <class M>
ModelEntry entry(const char* model, const char* variant, const char* default_file) {
  return {model, variant, kind_of<M>(), default_file, &make<M>};
}

const char* kind_name(ModelKind k) {
  switch (k) {
    case ModelKind::OpticalFlow: return "optical-flow";
    case ModelKind::Blur: return "blur";
    case ModelKind::BlurLength: return "blur-length";
  }
  return "?";
}

// 'a'; 'a' or 'b'; 'a', 'b' or 'c'.
std::string alternatives(const std::vector<std::string>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i)
    s += (i == 0 ? "" : i + 1 == v.size() ? " or " : ", ") + ("'" + v[i] + "'");
  return s;
}

void add_once(std::vector<std::string>& v, const std::string& s) {
  if (std::find(v.begin(), v.end(), s) == v.end()) v.push_back(s);
}

// The row's kind is derived from its class (kind_of), so a model loaded for
// kind K implements K's interface I.
template <class I>
std::unique_ptr<I> load_as(const std::string& weights_h5, ModelKind kind, const ModelOptions& opt) {
  return std::unique_ptr<I>(static_cast<I*>(load_model(weights_h5, kind, opt).release()));
}

}  // namespace

const std::vector<ModelEntry>& model_registry() {
  // One row per model (per variant where each has a default file of its
  // own): the file's `model` and `variant` attributes ("" = any), the file
  // name looked for when none is given. The first row of a kind is its default.
  static const std::vector<ModelEntry> table = {
      entry<Raft>("raft", "small", "raft-small.h5"),
      entry<Raft>("raft", "large", "raft-large.h5"),
      entry<BlurNet>("blurnet", "", "blurnet.h5"),
      entry<BlurLength>("blurlength", "", "blurlength.h5"),
  };
  return table;
}

std::unique_ptr<Model> load_model(const std::string& weights_h5, ModelKind kind, const ModelOptions& opt) {
  const nn::WeightStore ws = nn::WeightStore::load(weights_h5);
  const std::string model = ws.attr("model"), variant = ws.attr("variant");
  std::vector<std::string> models, variants;  // of this kind, for the message
  for (const ModelEntry& e : model_registry()) {
    if (e.kind != kind) continue;
    if (model == e.model && (!*e.variant || variant == e.variant)) return e.make(ws, opt);
    add_once(models, e.model);
    if (model == e.model) add_once(variants, e.variant);
  }
  if (variants.empty())
    throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " is for model '" + model + "', expected " +
                                           (models.empty() ? std::string("no ") + kind_name(kind) + " model"
                                                           : alternatives(models)));
  throw Error(ErrorKind::BadWeights, "weight file " + ws.path() + " has " + model + " variant '" + variant +
                                         "', expected " + alternatives(variants));
}

std::unique_ptr<OpticalFlowModel> load_flow_model(const std::string& weights_h5, const FlowOptions& opt) {
  ModelOptions o;
  o.flow = opt;
  return load_as<OpticalFlowModel>(weights_h5, ModelKind::OpticalFlow, o);
}

std::unique_ptr<BlurModel> load_blur_model(const std::string& weights_h5, const BlurOptions& opt) {
  ModelOptions o;
  o.blur = opt;
  return load_as<BlurModel>(weights_h5, ModelKind::Blur, o);
}

std::unique_ptr<BlurLengthModel> load_blur_length_model(const std::string& weights_h5) {
  return load_as<BlurLengthModel>(weights_h5, ModelKind::BlurLength, {});
}

std::string default_weights_file(ModelKind kind, const std::string& variant) {
  for (const ModelEntry& e : model_registry())
    if (e.kind == kind && (variant.empty() || variant == e.variant)) return e.default_file;
  throw Error(ErrorKind::Usage, std::string("no ") + kind_name(kind) + " model" +
                                    (variant.empty() ? "" : " of variant '" + variant + "'") + " is registered");
}

}  // namespace ss::models
