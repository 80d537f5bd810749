// Subcommand registry for the `shutterscope` executable. Each <command>.cpp here
// registers itself with a static SubcommandRegistrar, so adding a command never
// touches main.cpp.
#pragma once
#include <CLI/CLI.hpp>
#include <functional>

#include "estimator/input/trace_h5.h"
#include "models/interfaces.h"
#include <string>
#include <vector>

namespace ss::cli {

using Registrar = std::function<void(CLI::App&)>;
std::vector<std::pair<int, Registrar>>& registry();

// The whole command line: description, --version, exactly one subcommand,
// every registered subcommand in order. main() parses with it; the CLI
// fuzzer (tests/fuzz/fuzz_cli.cpp) builds the same parser without running a
// command.
void build_app(CLI::App& app);

struct SubcommandRegistrar {
  // order: position in --help
  SubcommandRegistrar(int order, Registrar r) { registry().emplace_back(order, std::move(r)); }
};

// Options every compute command takes.
struct CommonOptions {
  int threads = 0;       // 0: all cores
  bool profile = false;  // print the per-stage table on stderr at the end
  bool quiet = false;    // no progress bar
  bool reference = false;
};
void add_common_options(CLI::App* cmd, CommonOptions& o);
// Applies threads / reference mode / profiler before the command runs.
void apply_common_options(const CommonOptions& o);
// Prints the profiler table when --profile was given.
void finish_common_options(const CommonOptions& o);

// RAFT options every command that computes flow takes (flow, estimate, eval).
struct FlowCliOptions {
  int iters = 12;
  std::string corr = "auto";    // all-pairs | alternate | auto
  double corr_budget_mib = 64;  // auto's threshold on the all-pairs pyramid
  models::FlowOptions to_flow_options() const;
};
void add_flow_options(CLI::App* cmd, FlowCliOptions& o);

// --trace FILE.h5 (flow, blur, estimate) and, for estimate, --trace-pairs N:
// the audit trace (estimator/input/trace_h5.h, docs/ARCHITECTURE.md).
struct TraceCliOptions {
  std::string path;  // "": no trace
  int pairs = 1;     // estimate: frame pairs traced, from the first
};
void add_trace_options(CLI::App* cmd, TraceCliOptions& o, bool with_pairs);
// The trace file of a command (null without --trace), with the attributes
// every trace carries: the run's (TraceFile::run_attrs), `model`, `weights`
// and `weights_sha256`; `role` prefixes the last three ("" for the command's
// main model, "blur_" for estimate's blur model, which add_trace_model adds).
std::unique_ptr<io::TraceFile> start_trace(const TraceCliOptions& o, const std::string& command);
void add_trace_model(io::TraceFile& t, const std::string& role, const std::string& model, const std::string& weights);
// The RAFT settings a trace records: iters, corr, corr_budget_bytes.
void add_trace_flow_settings(io::TraceFile& t, const FlowCliOptions& o);

}  // namespace ss::cli
