// Runs the two networks over the selected frame pairs of an input: the part of
// `estimate` and `eval` that costs time. Everything after it (the method, its
// parameter grid) works on the per-pair fields it hands out.
#pragma once
#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "estimator/video.h"
#include "models/interfaces.h"
#include "nn/tensor.h"

namespace ss::est {

struct PairFields {
  int64_t frame = 0;  // index of F_i
  nn::Tensor flow;    // (2,H,W): RAFT F_i -> F_{i+1}
  nn::Tensor blur;    // (2,H,W): blur vectors of F_i
};

struct InputInfo {
  std::string path, description;
  int width = 0, height = 0;
  std::optional<double> fps;  // from the container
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
void run_pairs(FrameSource& src, const PairSelection& sel, models::OpticalFlowModel& flow,
               models::BlurModel& blur, Progress& progress, const std::function<void(PairFields&&)>& on_pair);

}  // namespace ss::est
