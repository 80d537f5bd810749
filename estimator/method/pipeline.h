// Runs the two networks over the selected frame pairs of an input: the part of
// `estimate` and `eval` that costs time. Everything after it (the method, its
// parameter grid) works on the per-pair fields it hands out.
#pragma once
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "estimator/method/flow_guided.h"
#include "estimator/method/method.h"
#include "estimator/input/video.h"
#include "models/interfaces.h"
#include "nn/tensor.h"

namespace ss::est {

struct PairFields {
  int64_t frame = 0;  // index of F_i
  nn::Tensor flow;    // (2,H,W): RAFT F_i -> F_{i+1}
  nn::Tensor blur;    // (2,H,W): blur vectors of F_i (NaN where the source could not measure)
  BlurEvidence evidence;  // the source's per-frame evidence (probes == 0: none)
};

struct BlurFields {
  nn::Tensor blur;        // (2,H,W)
  BlurEvidence evidence;  // (probes == 0: none)
};

// Where the blur vectors K of F_i come from (`--blur`): the paper's per-pixel
// classifier, which looks at F_i alone, or the flow-guided length model,
// which measures the blur's length along the flow it is given.
class BlurSource {
 public:
  virtual ~BlurSource() = default;
  virtual std::string name() const = 0;
  virtual BlurFields blur(const ss::RgbImage& a, const nn::Tensor& flow) = 0;
  // The model's audit trace (Model::set_trace); a source without a network
  // (the ground-truth oracle) traces nothing.
  virtual void set_trace(nn::Trace*) {}
};

class PaperBlurSource : public BlurSource {
 public:
  explicit PaperBlurSource(models::BlurModel& m) : m_(m) {}
  explicit PaperBlurSource(std::unique_ptr<models::BlurModel> m) : owned_(std::move(m)), m_(*owned_) {}
  std::string name() const override { return m_.name(); }
  BlurFields blur(const ss::RgbImage& a, const nn::Tensor&) override { return {m_.blur(a).blur, {}}; }
  void set_trace(nn::Trace* t) override { m_.set_trace(t); }

 private:
  std::unique_ptr<models::BlurModel> owned_;
  models::BlurModel& m_;
};

class FlowGuidedBlurSource : public BlurSource {
 public:
  FlowGuidedBlurSource(std::unique_ptr<models::BlurLengthModel> m, const FlowGuidedParams& p)
      : m_(std::move(m)), p_(p) {}
  std::string name() const override { return m_->name(); }
  BlurFields blur(const ss::RgbImage& a, const nn::Tensor& flow) override {
    FlowGuidedField f = flow_guided_blur(a, flow, *m_, p_);
    return {std::move(f.blur), f.evidence};
  }
  void set_trace(nn::Trace* t) override { m_->set_trace(t); }

 private:
  std::unique_ptr<models::BlurLengthModel> m_;
  FlowGuidedParams p_;
};

// The blur source of `estimate` and `eval`: `requested` is "flow-guided",
// "paper" or "" (none given). With "" the weight file's model attribute
// decides (blurlength: flow-guided, blurnet: paper), and without a weight
// file the default is flow-guided with blurlength.h5 from the weight search
// path. A file for the other source than the one requested, or for no blur
// model at all, is Error(BadWeights) naming both.
struct BlurSourceChoice {
  std::string kind;     // "flow-guided" | "paper"
  std::string weights;  // the file to load
  std::unique_ptr<BlurSource> source;  // null until open_blur_source
};
// Which source and file, reading only the file's attributes (eval keys its
// cache on them before it loads anything).
BlurSourceChoice resolve_blur_source(const std::string& requested, const std::string& weights);
// The network behind a blur source ("paper": the blur net; anything else,
// "" included: the flow-guided blur length), for its default weight file.
models::ModelKind blur_model_kind(const std::string& source);
// resolve_blur_source, then the model loaded and validated.
BlurSourceChoice open_blur_source(const std::string& requested, const std::string& weights,
                                  const FlowGuidedParams& p);

// --border: "auto" sets the blur source's own margin (flow-guided: the
// resampler's kFootprintBorderPx; paper: the 30 px its first convolution pads by), widened
// per pair to the largest displacement (MethodParams::border_from_flow);
// a number of px sets that fixed margin (0: none, the paper). Usage error on
// anything else.
inline constexpr int kPaperBorderPx = 30;
void apply_border_option(const std::string& option, const std::string& blur_kind, MethodParams& p);
inline constexpr const char* kMinAnisotropyOptionHelp =
    "Flow-guided: a frame whose median blur along the flow exceeds the median across it by no more than this "
    "(px) has no resolved blur and gives 'insufficient blur' (0: off)";
inline constexpr const char* kMinResolvedBlurOptionHelp =
    "Flow-guided: a frame whose selected patch's blur reads below this (px) gives 'insufficient blur' instead of a "
    "number: the blur model does not resolve shorter blur (0: off)";
inline constexpr const char* kAcrossProbesOptionHelp =
    "Flow-guided: measured samples read across the flow as well, for the anisotropy test (0: none)";
inline constexpr const char* kMotionPointsOptionHelp =
    "Flow-guided: grid points read in four directions whatever the flow, to find blur the motion does not explain "
    "(stabilised or edited footage: 'blur and motion disagree', exit 8; 0: no check)";
inline constexpr const char* kBorderOptionHelp =
    "No pixel within this many px of the frame's edge counts, and no patch overlaps it: auto (the blur source's "
    "own margin, widened to the pair's largest displacement) or a number (0: none, the paper)";

struct InputInfo {
  std::string path, description;
  int width = 0, height = 0;
  std::optional<double> fps;  // from the container
  int rotation_metadata_deg = 0;  // the container's display rotation (frames are measured unturned)
  int64_t announced_frames = -1;
  int64_t expected_pairs = -1;  // -1 when the frame count is unknown
};

// Pairs a selection yields from n frames (-1 for unknown n).
int64_t expected_pairs(int64_t n_frames, const PairSelection& sel);

// Progress on stderr: on a terminal one line redrawn in place (bar, frames
// done/total, rate, ETA); otherwise (logs, CI) one plain line per 10% or per
// minute, whichever comes first. Nothing when disabled.
class Progress {
 public:
  Progress(bool enabled, int64_t total, std::string label);
  void tick();
  void finish();

 private:
  void draw(bool final);
  bool enabled_, tty_;
  int64_t total_, done_ = 0;
  std::string label_;
  std::chrono::steady_clock::time_point t0_, last_;
  int last_decile_ = -1;
  int64_t last_printed_ = -1;
};

// Opens the input and checks it can hold a pair (size >= 16x16 for RAFT).
// Throws like FrameSource::open.
std::unique_ptr<FrameSource> open_input(const std::string& path, InputInfo* info, const PairSelection& sel);

// Flow and blur for every selected pair, handed to on_pair in input order.
// before_pair, when given, is called before the networks run on a pair, with
// its index in the selection (0, 1, ...), F_i's frame index, the pair's
// interval from the container's timestamps (nullopt: none) and the two
// frames; returning false ends the run there, unmeasured. estimate stops at
// the first pair that makes the frame rate variable, and turns the models'
// --trace on and off there.
using BeforePair = std::function<bool(int64_t k, int64_t frame, std::optional<double> interval_ms,
                                      const ss::RgbImage& a, const ss::RgbImage& b)>;
void run_pairs(FrameSource& src, const PairSelection& sel, models::OpticalFlowModel& flow, BlurSource& blur,
               Progress& progress, const std::function<void(PairFields&&)>& on_pair,
               const BeforePair& before_pair = nullptr);

}  // namespace ss::est
