#include "estimator/synth/oracle.h"

#include <filesystem>
#include <fstream>

#include "core/error.h"

namespace ss::est {

namespace {
ss::RgbImage dummy_source() {
  ss::RgbImage img;
  img.width = img.height = 8;
  img.rgb.assign(8 * 8 * 3, 128);
  return img;
}
}  // namespace

TruthBlurModel::TruthBlurModel(const nlohmann::json& truth, const PairSelection& sel)
    : truth_(truth), sel_(sel), renderer_(spec_from_truth(truth), dummy_source()) {
}

BlurSourceChoice oracle_blur_source(const std::string& requested, const std::string& clip, const PairSelection& sel) {
  BlurSourceChoice c{requested == "paper" ? "paper" : "flow-guided", kOracleWeights, nullptr};
  if (!clip.empty())
    c.source = std::make_unique<PaperBlurSource>(std::make_unique<TruthBlurModel>(load_synth_truth(clip), sel));
  return c;
}

nlohmann::json load_synth_truth(const std::string& clip) {
  namespace fs = std::filesystem;
  const fs::path p(clip);
  const fs::path truth = fs::is_directory(p) ? p / "ground_truth.json" : p.parent_path() / (p.stem().string() + ".json");
  std::ifstream f(truth);
  if (!f) throw Error(ErrorKind::BadInput, "the blur oracle needs synth ground truth; there is no " + truth.string());
  try {
    return nlohmann::json::parse(f);
  } catch (const nlohmann::json::exception& e) {
    throw Error(ErrorKind::BadInput, "cannot parse " + truth.string() + ": " + e.what());
  }
}

models::BlurField TruthBlurModel::blur(const ss::RgbImage& img) {
  const int64_t j = sel_.start + calls_ * sel_.stride;
  ++calls_;
  const auto& frames = truth_.at("frames");
  if (j < 0 || j >= int64_t(frames.size()))
    throw Error(ErrorKind::BadInput, "blur oracle: frame " + std::to_string(j) + " is not in the ground truth");
  if (img.width != renderer_.spec().width || img.height != renderer_.spec().height)
    throw Error(ErrorKind::BadInput, "blur oracle: frame size differs from the ground truth");
  const double t = frames[size_t(j)].at("t_open");
  models::BlurField f;
  f.blur = renderer_.true_motion(t, renderer_.spec().alpha);  // (2,H,W)
  // The blur net's convention: kx >= 0 (K is defined modulo pi).
  float* kx = f.blur.channel(0);
  float* ky = f.blur.channel(1);
  for (size_t i = 0; i < f.blur.plane(); ++i)
    if (kx[i] < 0) kx[i] = -kx[i], ky[i] = -ky[i];
  f.confidence = nn::Tensor::zeros({1, img.height, img.width});  // (1,H,W)
  for (size_t i = 0; i < f.confidence.numel(); ++i) f.confidence.data()[i] = 1.f;
  return f;
}

}  // namespace ss::est
