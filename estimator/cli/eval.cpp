// `shutterscope eval DIR`: the estimator over a dataset with known alpha, as the
// paper's Table 2 (MAE per exposure subset x the (D, phi) grid). The networks
// run once per frame pair; every grid cell reuses those fields (the method is
// cheap next to them). --cache keeps each clip's per-frame results on disk so a
// rerun (other table layout, interrupted run) skips the networks.
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/eval/evaluation.h"
#include "estimator/input/io.h"
#include "estimator/synth/oracle.h"
#include "estimator/method/pipeline.h"
#include "estimator/input/weights_locator.h"
#include "estimator/report/report.h"
#include "nn/weights.h"

namespace ss::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct EvalArgs {
  std::string dir, csv_out, json_out, cache_dir, raft = "small", weights, blur_weights, blur_source, border = "auto";
  double min_blur_px = 1.0, min_anisotropy_px = est::kFlowGuidedMinAnisotropyPx;
  double min_resolved_blur_px = est::kFlowGuidedMinResolvedBlurPx;
  est::FlowGuidedParams guided;
  std::vector<int> patches{10, 20, 30};
  std::vector<double> angles{3, 5, 7};
  bool variants = false;
  bool blur_oracle = false;
  int per_subset = 0;
  FlowCliOptions flow;
  est::PairSelection sel;
  CommonOptions common;
};

// Improvements measured beside the paper's method, all at D=30, phi=5.
std::vector<est::GridCell> variant_cells() {
  std::vector<est::GridCell> v;
  est::GridCell c;
  c.label = "3 patches";
  c.params.patches = 3;
  v.push_back(c);
  c = {};
  c.label = "median ratio";
  c.params.ratio = est::PatchRatio::MedianRatios;
  v.push_back(c);
  c = {};
  c.label = "3p+median";
  c.params.patches = 3;
  c.params.ratio = est::PatchRatio::MedianRatios;
  v.push_back(c);
  c = {};
  c.label = "whole frame";
  c.params.whole_frame = true;
  v.push_back(c);
  return v;
}

std::string cache_key(const est::ClipSpec& clip, const EvalArgs& a, const std::string& fw, const std::string& bw,
                      const std::vector<est::GridCell>& cells) {
  std::ostringstream s;
  std::error_code ec;
  s << fs::absolute(clip.path).string() << "|" << fs::last_write_time(clip.path, ec).time_since_epoch().count();
  // Size and mtime: a retrained checkpoint has the same size, never the same time.
  for (const auto& w : {fw, bw})
    s << "|" << w << ":" << fs::file_size(w, ec) << ":" << fs::last_write_time(w, ec).time_since_epoch().count();
  s << "|" << a.flow.iters << "|" << a.flow.corr << "|" << a.flow.corr_budget_mib << "|" << a.blur_oracle << "|"
    << a.sel.start << "|" << a.sel.stride << "|" << a.sel.max_pairs << "|" << a.blur_source << "|" << a.guided.stride << "|" << a.guided.max_samples;
  for (const auto& c : cells)
    s << "|" << c.label << ":" << c.params.patch << ":" << c.params.max_angle_deg << ":" << c.params.patches << ":"
      << int(c.params.ratio) << ":" << c.params.min_blur_px << ":" << c.params.whole_frame << ":"
      << c.params.short_blur_rule << ":" << c.params.border_px << ":" << c.params.border_from_flow << ":"
      << c.params.min_anisotropy_px << ":" << a.guided.across_probes << ":" << c.params.disagreement_rule << ":"
      << a.guided.motion_points << ":" << c.params.min_resolved_blur_px;
  char b[32];
  std::snprintf(b, sizeof b, "%016zx", std::hash<std::string>{}(s.str()));
  return b;
}

// The paper's defaults (D = 30, phi = 5): the cell eval prints per clip and
// sets beside the variants.
bool is_paper_default(const est::GridCell& c) { return c.params.patch == 30 && c.params.max_angle_deg == 5; }

void check_eval_options(const EvalArgs& a) {
  if (a.patches.empty() || a.angles.empty()) throw Error(ErrorKind::Usage, "empty --patch-grid or --angle-grid");
  for (int d : a.patches)
    if (d < 1) throw Error(ErrorKind::Usage, "--patch-grid values must be >= 1");
  for (double p : a.angles)
    if (!(p > 0 && p < 90)) throw Error(ErrorKind::Usage, "--angle-grid values must be in (0, 90)");
  for (const auto& o : {a.csv_out, a.json_out})
    if (!o.empty()) io::check_output_file(o);
  if (!a.cache_dir.empty()) {
    std::error_code ec;
    fs::create_directories(a.cache_dir, ec);
    if (!fs::is_directory(a.cache_dir)) throw Error(ErrorKind::OutputFailed, "cannot create cache folder " + a.cache_dir);
  }
}

// The dataset's clips; with --clips-per-subset the first N (by name) of each
// subset: a quicker table, same layout.
std::vector<est::ClipSpec> select_clips(const EvalArgs& a) {
  std::vector<est::ClipSpec> clips = est::discover_clips(a.dir);
  if (a.per_subset <= 0) return clips;
  std::map<std::string, int> seen;
  std::vector<est::ClipSpec> kept;
  for (const auto& c : clips)
    if (seen[c.subset]++ < a.per_subset) kept.push_back(c);
  return kept;
}

// The cells every clip is measured with: the (D, phi) grid, then the
// variants; each with the blur source's rules, as `estimate` applies them.
// (The interval's error model is estimate's: eval reports MAE only.)
std::vector<est::GridCell> measured_cells(const EvalArgs& a, const est::BlurSourceChoice& chosen) {
  std::vector<est::GridCell> cells = est::paper_grid(a.patches, a.angles);
  if (a.variants)
    for (auto& v : variant_cells()) cells.push_back(v);
  const bool guided = chosen.kind == "flow-guided";
  for (auto& c : cells) {
    c.params.min_blur_px = a.min_blur_px;
    c.params.short_blur_rule = guided;
    c.params.disagreement_rule = guided;
    est::apply_border_option(a.border, chosen.kind, c.params);
    c.params.min_anisotropy_px = guided ? a.min_anisotropy_px : 0;
    c.params.min_resolved_blur_px = guided ? a.min_resolved_blur_px : 0;
  }
  return cells;
}

// The networks, loaded the first time a clip is not in the cache.
struct EvalNets {
  const EvalArgs& a;
  std::string flow_weights;
  est::BlurSourceChoice chosen;
  std::unique_ptr<models::OpticalFlowModel> flow;
  est::BlurSourceChoice blur;
  void load() {
    if (flow) return;
    flow = models::load_flow_model(flow_weights, a.flow.to_flow_options());
    if (!a.blur_oracle) blur = est::open_blur_source(chosen.kind, chosen.weights, a.guided);
  }
};

// A cached clip's per-cell values, or nullopt (absent, unreadable or made
// with other cells). A cache is disposable: an unreadable entry is measured
// again, and said.
std::optional<std::vector<std::vector<double>>> read_cache(const std::string& cpath, size_t n_cells) {
  if (cpath.empty() || !fs::exists(cpath)) return std::nullopt;
  try {
    std::ifstream f(cpath);
    json j;
    f >> j;
    auto per_cell = j["per_cell"].get<std::vector<std::vector<double>>>();
    if (per_cell.size() == n_cells) return per_cell;
  } catch (const std::exception& e) {
    std::cerr << "warning: ignoring unreadable cache entry " << cpath << ": " << e.what() << "\n";
  }
  return std::nullopt;
}

// Runs the networks over one clip and every cell's method over their fields.
est::ClipAccumulator measure_clip(const EvalArgs& a, EvalNets& nets, const est::ClipSpec& clip,
                                  const std::vector<est::GridCell>& cells, const std::string& progress_label) {
  nets.load();
  est::ClipAccumulator acc(cells);
  est::InputInfo info;
  auto src = est::open_input(clip.path, &info, a.sel);
  est::Progress progress(!a.common.quiet, info.expected_pairs, progress_label);
  est::BlurSourceChoice oracle;
  if (a.blur_oracle) {
    if (clip.truth_path.empty())
      throw Error(ErrorKind::BadInput, "--blur-oracle needs synth ground truth; " + clip.name + " has none");
    oracle = est::oracle_blur_source(a.blur_source, clip.path, a.sel);
  }
  est::run_pairs(*src, a.sel, *nets.flow, oracle.source ? *oracle.source : *nets.blur.source, progress,
                 [&](est::PairFields&& p) { acc.add(p.flow, p.blur, cells, int(p.frame), p.evidence); });
  return acc;
}

void write_cache(const std::string& cpath, const est::ClipSpec& clip, const est::ClipAccumulator& acc) {
  io::write_stream_atomically(cpath, [&](std::ostream& f) {
    f << json{{"clip", clip.path}, {"per_cell", acc.per_cell}}.dump() << "\n";
  });
}

// The results restricted to the cells `keep` selects, with those cells.
std::pair<std::vector<est::GridCell>, std::vector<est::ClipResult>> select_cells(
    const std::vector<est::GridCell>& cells, const std::vector<est::ClipResult>& results,
    const std::function<bool(size_t)>& keep) {
  std::vector<est::GridCell> kept_cells;
  std::vector<size_t> kept;
  for (size_t i = 0; i < cells.size(); ++i)
    if (keep(i)) kept_cells.push_back(cells[i]), kept.push_back(i);
  std::vector<est::ClipResult> out = results;
  for (auto& r : out) {
    std::vector<std::optional<double>> e;
    std::vector<int> u;
    for (size_t i : kept) e.push_back(r.estimate[i]), u.push_back(r.frames_used[i]);
    r.estimate = e;
    r.frames_used = u;
  }
  return {kept_cells, out};
}

void run_eval(EvalArgs& a) {
  apply_common_options(a.common);
  check_eval_options(a);
  const std::vector<est::ClipSpec> clips = select_clips(a);
  // The same source `estimate` would pick. With the oracle no file is read;
  // its cells follow --blur's rules (flow-guided unless --blur paper).
  EvalNets nets{a, a.weights.empty() ? io::find_default_weights(models::ModelKind::OpticalFlow, a.raft) : a.weights,
                a.blur_oracle ? est::oracle_blur_source(a.blur_source, "", a.sel)
                              : est::resolve_blur_source(a.blur_source, a.blur_weights),
                nullptr,
                {}};
  const std::string& fw = nets.flow_weights;
  const std::string& bw = nets.chosen.weights;
  const std::vector<est::GridCell> cells = measured_cells(a, nets.chosen);
  const size_t n_grid = a.patches.size() * a.angles.size();
  // The cell printed per clip: the paper's default when the grid has it, else the first.
  size_t shown = 0;
  for (size_t i = 0; i < n_grid; ++i)
    if (is_paper_default(cells[i])) shown = i;

  std::vector<est::ClipResult> results;
  json per_clip = json::array();
  for (size_t k = 0; k < clips.size(); ++k) {
    const est::ClipSpec& clip = clips[k];
    const std::string cpath =
        a.cache_dir.empty() ? "" : (fs::path(a.cache_dir) / (cache_key(clip, a, fw, bw, cells) + ".json")).string();
    est::ClipAccumulator acc(cells);
    const auto cached = read_cache(cpath, cells.size());
    if (cached) {
      acc.per_cell = *cached;
    } else {
      acc = measure_clip(a, nets, clip, cells, "clip " + std::to_string(k + 1) + "/" + std::to_string(clips.size()));
      if (!cpath.empty()) write_cache(cpath, clip, acc);
    }
    est::ClipResult r = acc.finish(clip);
    if (!a.common.quiet) {
      char b[256];
      std::snprintf(b, sizeof b, "%s: true %.4f, estimated %s (%s, %d frames)%s\n", clip.name.c_str(), clip.alpha,
                    r.estimate[shown] ? std::to_string(*r.estimate[shown]).substr(0, 6).c_str() : "none",
                    cells[shown].label.c_str(), r.frames_used[shown], cached ? " [cached]" : "");
      std::cerr << b;
    }
    json e{{"clip", clip.name}, {"path", clip.path}, {"alpha", clip.alpha}, {"subset", clip.subset}};
    json est_j = json::object();
    for (size_t i = 0; i < cells.size(); ++i) est_j[cells[i].label] = r.estimate[i] ? json(*r.estimate[i]) : json();
    e["estimates"] = est_j;
    per_clip.push_back(e);
    results.push_back(std::move(r));
  }

  const auto [grid, grid_results] = select_cells(cells, results, [&](size_t i) { return i < n_grid; });
  const est::Table t = est::make_table(grid, grid_results);
  io::console() << est::table_text(t, "MAE of alpha per exposure subset (" + std::to_string(clips.size()) +
                                      " clips; avg = mean over subsets)");
  std::optional<est::Table> vt;
  if (a.variants) {
    const auto [vcells, vres] =
        select_cells(cells, results, [&](size_t i) { return i >= n_grid || is_paper_default(cells[i]); });
    vt = est::make_table(vcells, vres);
    io::console() << "\n" << est::table_text(*vt, "Variants (D=30, phi=5) beside the paper's method");
  }
  io::OutputBatch outs;  // --json and --csv: both or none
  report::write_report(report::eval_report(per_clip, fw, bw, a.flow.iters, a.flow.corr, t, vt ? &*vt : nullptr),
                       a.json_out, a.csv_out);
  outs.commit();
  finish_common_options(a.common);
}

SubcommandRegistrar reg(50, [](CLI::App& app) {
  auto a = std::make_shared<EvalArgs>();
  CLI::App* c = app.add_subcommand("eval", "Run the estimator over a dataset with known alpha; print the MAE table (paper's Table 2)");
  c->add_option("DIR", a->dir, "Dataset: synth clips (ground_truth.json) and/or the Beam-Splitter Dataset layout")
      ->required();
  c->add_option("--csv", a->csv_out, "Write the table as CSV");
  c->add_option("--json", a->json_out, "Write every clip's estimates as JSON");
  c->add_option("--cache", a->cache_dir, "Keep per-clip results here; a rerun skips clips already done");
  add_number(c, "--patch-grid", a->patches, "Patch sides D of the grid")->delimiter(',')->capture_default_str();
  add_number(c, "--angle-grid", a->angles, "Angles phi (deg) of the grid")->delimiter(',')->capture_default_str();
  add_number(c, "--clips-per-subset", a->per_subset, "Only the first N clips of each subset (0: all)");
  c->add_flag("--variants", a->variants, "Also measure the improvements (more patches, median ratio) at D=30, phi=5");
  c->add_flag("--blur-oracle", a->blur_oracle,
              "Synth clips only: exact blur vectors from the ground truth instead of the blur net (isolates RAFT + method)");
  add_flow_options(c, a->flow);
  c->add_option("--raft", a->raft, "RAFT variant: small or large")->check(CLI::IsMember({"small", "large"}))->capture_default_str();
  c->add_option("--weights", a->weights, "RAFT weight file (.h5)");
  c->add_option("--blur", a->blur_source, "Blur source: flow-guided (default) or paper, as estimate --blur")
      ->check(CLI::IsMember({"flow-guided", "paper"}));
  c->add_option("--blur-weights", a->blur_weights, "Blur weight file (.h5); default blurlength.h5 or blurnet.h5");
  add_number(c, "--min-blur", a->min_blur_px, "Pixels need blur longer than this, px (the paper: 1)")
      ->capture_default_str();
  add_number(c, "--sample-stride", a->guided.stride, "Flow-guided: px between length samples")->capture_default_str();
  c->add_option("--border", a->border, est::kBorderOptionHelp)->capture_default_str();
  add_number(c, "--min-anisotropy", a->min_anisotropy_px, est::kMinAnisotropyOptionHelp)->capture_default_str();
  add_number(c, "--min-resolved-blur", a->min_resolved_blur_px, est::kMinResolvedBlurOptionHelp)->capture_default_str();
  add_number(c, "--across-probes", a->guided.across_probes, est::kAcrossProbesOptionHelp)->capture_default_str();
  add_number(c, "--motion-points", a->guided.motion_points, est::kMotionPointsOptionHelp)->capture_default_str();
  add_number(c, "--start", a->sel.start, "First frame of each clip");
  add_number(c, "--stride", a->sel.stride, "Every S-th pair of each clip");
  add_number(c, "--max-frames", a->sel.max_pairs, "At most N pairs per clip (0: all)");
  c->add_flag("--quiet", a->common.quiet, "No progress on stderr");
  add_common_options(c, a->common);
  c->callback([a]() { run_eval(*a); });
});

}  // namespace
}  // namespace ss::cli
