// A stand-in for the blur net that returns the exact blur vectors of a
// `shutterscope synth` clip, computed from its ground truth. With it, `eval
// --blur-oracle` measures the method and RAFT apart from the blur classifier:
// what the estimator would reach with a perfect blur net.
#pragma once
#include <nlohmann/json.hpp>

#include "estimator/method/pipeline.h"
#include "estimator/synth/synth.h"
#include "estimator/input/video.h"
#include "models/interfaces.h"

namespace ss::est {

// The ground truth `synth` wrote beside a clip: a folder's ground_truth.json,
// or X.json beside a video X.ext. Throws Error(BadInput) when there is none
// or it does not parse.
nlohmann::json load_synth_truth(const std::string& clip);

// What a report names in place of the blur weight file when the oracle runs.
inline constexpr const char* kOracleWeights = "synth-truth";

// The oracle as estimate, tamper and eval use it: a blur source whose pixels
// follow --blur's rules (`requested` "paper" gives the paper's, anything else
// the flow-guided ones), weights kOracleWeights. With an empty `clip` only
// the choice is returned (source null: eval keys its cache on it first).
BlurSourceChoice oracle_blur_source(const std::string& requested, const std::string& clip, const PairSelection& sel);

class TruthBlurModel : public models::BlurModel {
 public:
  // truth: the clip's ground truth; sel: the pair selection the caller runs,
  // so the k-th blur() call is frame start + k*stride. A tampered clip's
  // frames each get the scene's blur at their nominal opening time: what a
  // duplicate, a blend or a warp carries over from the rendered frames it
  // comes from (exact for a uniform pan; the blend's two copies of an edge
  // each have that blur).
  TruthBlurModel(const nlohmann::json& truth, const PairSelection& sel);
  std::string name() const override { return "synth-truth-blur"; }
  models::BlurField blur(const ss::RgbImage& img) override;
  models::BlurOptions& options() override { return opt_; }

 private:
  nlohmann::json truth_;
  PairSelection sel_;
  int64_t calls_ = 0;
  SynthRenderer renderer_;
  models::BlurOptions opt_;
};

}  // namespace ss::est
