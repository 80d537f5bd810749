// The command line of the `shutterscope` executable, without main(): the
// subcommand registry, the options every command shares and the whole CLI11
// setup (build_app), so that the parser can be built and fed arguments
// without running a command (tests/fuzz/fuzz_cli.cpp). main.cpp runs it.
#include <omp.h>

#include <algorithm>
#include <cstdio>
#include <iostream>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/input/sha256.h"
#include "kernels/isa.h"
#include "kernels/kernel_path.h"
#include "kernels/peak.h"
#include "nn/profiler.h"

namespace ss::cli {

std::vector<std::pair<int, Registrar>>& registry() {
  static std::vector<std::pair<int, Registrar>> r;
  return r;
}

void add_common_options(CLI::App* cmd, CommonOptions& o) {
  add_number(cmd, "--threads", o.threads, "Worker threads (default: all cores)");
  cmd->add_flag("--profile", o.profile, "Print a per-stage time/GFLOP table on stderr");
  cmd->add_flag("--reference", o.reference, "Run every kernel on its scalar reference path (slow; for audits)");
}

void apply_common_options(const CommonOptions& o) {
  if (o.threads > 0) omp_set_num_threads(o.threads);
  if (o.reference) kernels::set_kernel_path(kernels::KernelPath::Reference);
  nn::Profiler::instance().enable(o.profile);
}

void add_flow_options(CLI::App* cmd, FlowCliOptions& o) {
  add_number(cmd, "--iters", o.iters, "RAFT update iterations")->capture_default_str();
  cmd->add_option("--corr", o.corr, "Correlation: all-pairs volume, alternate (on the fly, low memory) or auto")
      ->check(CLI::IsMember({"all-pairs", "alternate", "auto"}))
      ->capture_default_str();
  add_number(cmd, "--corr-budget", o.corr_budget_mib,
                  "auto: MiB the all-pairs pyramid may take before alternate is used")
      ->capture_default_str();
}

void add_trace_options(CLI::App* cmd, TraceCliOptions& o, bool with_pairs) {
  cmd->add_option("--trace", o.path,
                  "Write an audit trace: every named intermediate tensor, the inputs, the weights' sha256 and the "
                  "settings, as HDF5 (weights-tools/compare_trace.py compares it with PyTorch)");
  if (with_pairs)
    add_number(cmd, "--trace-pairs", o.pairs,
                    "With --trace: trace the first N frame pairs (each pair's RAFT-small trace is about 2 KB per "
                    "pixel: 0.9 GB at 1024x436)")
        ->capture_default_str();
}

std::unique_ptr<io::TraceFile> start_trace(const TraceCliOptions& o, const std::string& command) {
  if (o.path.empty()) return nullptr;
  auto t = std::make_unique<io::TraceFile>(o.path);
  t->run_attrs(command);
  return t;
}

void add_trace_model(io::TraceFile& t, const std::string& role, const std::string& model, const std::string& weights) {
  t.attr(role + "model", model);
  t.attr(role + "weights", weights);
  t.attr(role + "weights_sha256", io::sha256_of_file(weights));
}

void add_trace_flow_settings(io::TraceFile& t, const FlowCliOptions& o) {
  t.attr("iters", int64_t(o.iters));
  t.attr("corr", o.corr);
  t.attr("corr_budget_bytes", int64_t(o.to_flow_options().corr_budget_bytes));
}

models::FlowOptions FlowCliOptions::to_flow_options() const {
  models::FlowOptions f;
  f.iterations = iters;
  f.corr = corr == "all-pairs" ? models::CorrMode::AllPairs
           : corr == "alternate" ? models::CorrMode::Alternate
                                 : models::CorrMode::Auto;
  f.corr_budget_bytes = std::size_t(corr_budget_mib * double(1 << 20));
  return f;
}

void finish_common_options(const CommonOptions& o) {
  // "% peak" is of every thread's measured FMA peak on the active kernels.
  if (o.profile)
    std::cerr << nn::Profiler::instance().table(kernels::fma_peak_gflops_per_core() * omp_get_max_threads());
}

void build_app(CLI::App& app) {
  app.description(
      "shutterscope: measure a video's shutter angle (exposure fraction alpha = exposure time x fps)\n"
      "from its pixels, with RAFT optical flow and a per-pixel linear-blur classifier.");
  app.set_version_flag("--version", [] {  // a callback: a bad SHUTTERSCOPE_ISA throws inside main's try
    return std::string("shutterscope ") + SS_VERSION + " (kernels: " + ss::kernels::isa_name(ss::kernels::active_isa()) + ")";
  });
  app.require_subcommand(1, 1);
  auto& reg = registry();
  std::stable_sort(reg.begin(), reg.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  for (auto& r : reg) r.second(app);
}

}  // namespace ss::cli
