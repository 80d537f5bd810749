#include "estimator/method/pipeline.h"

#include <cstdlib>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <cstdio>

#include "core/error.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/weights_locator.h"
#include "nn/profiler.h"
#include "nn/weights.h"

namespace ss::est {

int64_t expected_pairs(int64_t n, const PairSelection& sel) {
  if (n < 0) return sel.max_pairs > 0 ? sel.max_pairs : -1;
  const int64_t last_first = n - 2;  // the last j with a j+1
  int64_t k = last_first < sel.start ? 0 : (last_first - sel.start) / sel.stride + 1;
  if (sel.max_pairs > 0) k = std::min(k, sel.max_pairs);
  return k;
}

Progress::Progress(bool enabled, int64_t total, std::string label)
    : enabled_(enabled), tty_(isatty(STDERR_FILENO) != 0), total_(total), label_(std::move(label)) {
  t0_ = last_ = std::chrono::steady_clock::now();
  if (enabled_ && tty_) draw(false);
}

void Progress::tick() {
  ++done_;
  if (enabled_) draw(false);
}

void Progress::finish() {
  if (enabled_) draw(true);
}

void Progress::draw(bool final) {
  const auto now = std::chrono::steady_clock::now();
  const double el = std::chrono::duration<double>(now - t0_).count();
  const double rate = el > 0 ? done_ / el : 0;
  char eta[32] = "?";
  if (total_ > 0 && rate > 0) {
    const int s = int(std::lround(std::max<int64_t>(0, total_ - done_) / rate));
    std::snprintf(eta, sizeof eta, "%d:%02d", s / 60, s % 60);
  }
  char line[256];
  if (tty_) {
    std::string bar;
    if (total_ > 0) {
      const int w = 24, fill = int(w * std::min<int64_t>(done_, total_) / total_);
      bar = "[" + std::string(size_t(fill), '#') + std::string(size_t(w - fill), '.') + "] ";
    }
    std::snprintf(line, sizeof line, "\r%s %s%lld/%s pairs, %.2f pairs/s, ETA %s ", label_.c_str(), bar.c_str(),
                  (long long)done_, total_ > 0 ? std::to_string(total_).c_str() : "?", rate, final ? "0:00" : eta);
    std::fputs(line, stderr);
    if (final) std::fputs("\n", stderr);
    std::fflush(stderr);
    return;
  }
  const int decile = total_ > 0 ? int(10 * done_ / total_) : -1;
  const bool minute = std::chrono::duration<double>(now - last_).count() >= 60;
  if (!final && decile == last_decile_ && !minute) return;
  if (done_ == 0 && !final) return;
  if (final && done_ == last_printed_) return;  // the last tick already said it
  last_printed_ = done_;
  last_decile_ = decile;
  last_ = now;
  std::snprintf(line, sizeof line, "%s %lld/%s pairs, %.2f pairs/s, ETA %s\n", label_.c_str(), (long long)done_,
                total_ > 0 ? std::to_string(total_).c_str() : "?", rate, final ? "0:00" : eta);
  std::fputs(line, stderr);
}

std::unique_ptr<FrameSource> open_input(const std::string& path, InputInfo* info, const PairSelection& sel) {
  auto src = FrameSource::open(path);
  const int min_side = models::kFlowMinSide;
  if (src->width() < min_side || src->height() < min_side)
    throw Error(ErrorKind::BadInput, "frames are " + std::to_string(src->width()) + "x" +
                                         std::to_string(src->height()) + ", RAFT needs at least " +
                                         std::to_string(min_side) + "x" + std::to_string(min_side) + ": " + path);
  if (src->announced_frames() >= 0 && src->announced_frames() < 2)
    throw Error(ErrorKind::BadInput, "need at least 2 frames, " + path + " has " +
                                         std::to_string(src->announced_frames()));
  if (info) {
    info->path = path;
    info->description = src->description();
    info->width = src->width();
    info->height = src->height();
    info->fps = src->fps();
    info->rotation_metadata_deg = src->rotation_metadata_deg();
    info->announced_frames = src->announced_frames();
    info->expected_pairs = expected_pairs(src->announced_frames(), sel);
  }
  return src;
}

void run_pairs(FrameSource& src, const PairSelection& sel, models::OpticalFlowModel& flow, BlurSource& blur,
               Progress& progress, const std::function<void(PairFields&&)>& on_pair, const BeforePair& before_pair) {
  PairReader reader(src, sel);
  ss::RgbImage a, b;
  int64_t j = 0;
  for (int64_t n = 0; reader.next(j, a, b); ++n) {
    io::stop_if_interrupted();  // between pairs: nothing is half-measured
    if (before_pair && !before_pair(n, j, pair_interval_ms(src, j), a, b)) break;
    PairFields p;
    p.frame = j;
    p.flow = flow.flow(a, b);  // (2,H,W)
    BlurFields k = blur.blur(a, p.flow);
    p.blur = std::move(k.blur);  // (2,H,W)
    p.evidence = k.evidence;
    if (p.flow.shape() != nn::Shape{2, a.height, a.width} || p.blur.shape() != nn::Shape{2, a.height, a.width})
      throw Error(ErrorKind::Internal, "network output " + p.flow.shape().str() + " / " + p.blur.shape().str() +
                                           " does not match the frame size");
    on_pair(std::move(p));
    progress.tick();
  }
  progress.finish();
}

models::ModelKind blur_model_kind(const std::string& source) {
  return source == "paper" ? models::ModelKind::Blur : models::ModelKind::BlurLength;
}

BlurSourceChoice resolve_blur_source(const std::string& requested, const std::string& weights) {
  BlurSourceChoice c;
  c.kind = requested;
  if (!weights.empty()) {
    const auto attrs = nn::WeightStore::read_attrs(weights);
    const std::string model = attrs.count("model") ? attrs.at("model") : std::string();
    const std::string kind = model == "blurlength" ? "flow-guided" : model == "blurnet" ? "paper" : "";
    if (kind.empty())
      throw Error(ErrorKind::BadWeights, "weight file " + weights + " is for model '" + model +
                                             "', not a blur model (blurlength for --blur flow-guided, "
                                             "blurnet for --blur paper)");
    if (!requested.empty() && requested != kind)
      throw Error(ErrorKind::BadWeights, "--blur " + requested + " needs a " +
                                             (requested == "paper" ? "blurnet" : "blurlength") + " weight file; " +
                                             weights + " is a " + model + " file");
    c.kind = kind;
  }
  if (c.kind.empty()) c.kind = "flow-guided";
  c.weights = !weights.empty() ? weights : io::find_default_weights(blur_model_kind(c.kind));
  return c;
}

void apply_border_option(const std::string& option, const std::string& blur_kind, MethodParams& p) {
  if (option == "auto") {
    p.border_px = blur_kind == "paper" ? kPaperBorderPx : kFootprintBorderPx;
    p.border_from_flow = true;
    return;
  }
  char* end = nullptr;
  const long v = std::strtol(option.c_str(), &end, 10);
  if (option.empty() || *end != '\0' || v < 0 || v > 100000)
    throw Error(ErrorKind::Usage, "--border must be auto or a whole number of px >= 0, not '" + option + "'");
  p.border_px = int(v);
  p.border_from_flow = false;
}

BlurSourceChoice open_blur_source(const std::string& requested, const std::string& weights,
                                  const FlowGuidedParams& p) {
  BlurSourceChoice c = resolve_blur_source(requested, weights);
  if (c.kind == "paper")
    c.source = std::make_unique<PaperBlurSource>(models::load_blur_model(c.weights));
  else
    c.source = std::make_unique<FlowGuidedBlurSource>(models::load_blur_length_model(c.weights), p);
  return c;
}

}  // namespace ss::est
