// A stand-in for the blur net that returns the exact blur vectors of a
// `shutterscope synth` clip, computed from its ground truth. With it, `eval
// --blur-oracle` measures the method and RAFT apart from the blur classifier:
// what the estimator would reach with a perfect blur net.
#pragma once
#include <nlohmann/json.hpp>

#include "estimator/synth/synth.h"
#include "estimator/input/video.h"
#include "models/interfaces.h"

namespace ss::est {

// The ground truth `synth` wrote beside a clip: a folder's ground_truth.json,
// or X.json beside a video X.ext. Throws Error(BadInput) when there is none
// or it does not parse.
nlohmann::json load_synth_truth(const std::string& clip);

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
