// Per-stage wall-clock and FLOP accounting behind `--profile` and the benches.
// Stages are named by the model ("encoders", "corr build", "lookups", "update",
// "upsample", "blur net", "estimator"); a ScopedStage adds its duration and
// the FLOPs its caller declares. Disabled (the default) it costs one branch.
#pragma once
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace ss::nn {

struct StageStats {
  std::string name;
  double seconds = 0;
  double flops = 0;
  int64_t calls = 0;
};

class Profiler {
 public:
  static Profiler& instance();
  void enable(bool on) { enabled_ = on; }
  bool enabled() const { return enabled_; }
  void add(const char* stage, double seconds, double flops);
  void reset() { stages_.clear(); }
  const std::vector<StageStats>& stages() const { return stages_; }
  // A table: stage, time, share, GFLOP/s, and % of peak_gflops when > 0.
  std::string table(double peak_gflops) const;

 private:
  bool enabled_ = false;
  std::vector<StageStats> stages_;
};

class ScopedStage {
 public:
  explicit ScopedStage(const char* stage, double flops = 0) : stage_(stage), flops_(flops) {
    if (Profiler::instance().enabled()) t0_ = std::chrono::steady_clock::now();
  }
  ~ScopedStage() {
    Profiler& p = Profiler::instance();
    if (!p.enabled()) return;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    p.add(stage_, s, flops_);
  }
  void add_flops(double f) { flops_ += f; }

 private:
  const char* stage_;
  double flops_;
  std::chrono::steady_clock::time_point t0_{};
};

}  // namespace ss::nn
