// `shutterscope estimate INPUT`: the exposure fraction (shutter angle) of a
// video or image sequence, by the method of Korcak & Matas (estimator/method/method.h).
//
// Progress: on stderr unless --quiet; redrawn in place on a terminal, one line
// per 10% of the pairs otherwise (see est::Progress).
// Outputs (--json, --csv, --viz) are written only after the estimate exists,
// each file atomically; their directories are checked before any compute so a
// bad path fails at once. A run without an estimate prints and exits with its
// verdict: "insufficient blur" or "no estimate" (ErrorKind::NoEstimate, 6),
// "blur and motion disagree" (ErrorKind::Inconsistent, 8); --json then holds
// that verdict, its evidence and the per-frame records, and nothing else is
// written.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/error.h"
#include "estimator/viz/canvas.h"
#include "estimator/viz/charts.h"
#include "estimator/viz/estimate_viz.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "estimator/report/format.h"
#include "estimator/report/report.h"
#include "estimator/input/io.h"
#include "estimator/method/method.h"
#include "estimator/synth/oracle.h"
#include "estimator/method/pipeline.h"
#include "estimator/method/tamper.h"
#include "estimator/input/weights_locator.h"
#include "nn/profiler.h"

namespace ss::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The sd of the flow-guided length model's clip-wide length error, for the
// interval: the RMS over the BSD-like clips of the clip's length error
// (alpha error x true blur / alpha) with the shipped v3 weights and the
// whole-frame pool is 0.36 px as H.264 MP4 and 0.25 px as PNG (docs/RESULTS.md,
// "The whole-frame pool and the v3 weights"), rounded up; it was 0.3 px
// from the held-out photos' 0.27 px before H.264 was measured.
constexpr double kFlowGuidedLengthBiasPx = 0.4;

struct EstimateArgs {
  std::string input, json_out, csv_out, viz_dir, raft = "small", weights, blur_weights, ratio = "mean";
  std::string blur_source, aggregate = "auto", border = "auto";
  bool min_anisotropy_given = false;  // --min-anisotropy on the command line: no per-aggregate default
  est::FlowGuidedParams guided;
  double fps = 0;
  bool blur_oracle = false;  // synth clips: the exact blur from the ground truth (est::TruthBlurModel)
  est::MethodParams method;
  FlowCliOptions flow;
  est::PairSelection sel;
  TraceCliOptions trace;  // estimate only (tamper shares these arguments without the option)
  CommonOptions common;
};

std::string fmt(const char* f, double v) { return est::format_number(f, v); }

std::string exposure_str(double seconds) {
  return "1/" + fmt("%.0f", 1 / seconds) + " s (" + fmt("%.2f", seconds * 1000) + " ms)";
}

// Text summary of why frames gave nothing.
std::string skip_summary(const std::vector<est::FrameRecord>& recs) {
  std::vector<int64_t> totals(est::kPixelTests, 0);
  for (const auto& r : recs) {
    if (r.alpha) continue;
    for (size_t t = 1; t < r.test_counts.size(); ++t) totals[t] += r.test_counts[t];
  }
  std::ostringstream s;
  int64_t all = 0;
  for (size_t t = 1; t < totals.size(); ++t) all += totals[t];
  bool first = true;
  for (size_t t = 1; t < totals.size(); ++t)
    if (totals[t]) {
      s << (first ? "" : ", ") << fmt("%.0f", 100.0 * totals[t] / std::max<int64_t>(1, all)) << "% "
        << est::pixel_test_name(est::PixelTest(t));
      first = false;
    }
  return s.str();
}

// What estimate and tamper share: the options checked, the input opened,
// every selected pair measured. Outputs are checked by the caller first.
struct Measured {
  report::ClipRun clip;  // what the reports say: input, settings, weights, records, aggregate
  std::unique_ptr<models::OpticalFlowModel> flow_model;
  est::BlurSourceChoice blur;
  std::vector<bool> still;  // per record, when asked for: no pixel of the pair moves (a repeated frame)
};

// A pair in which nothing moves: the 99th percentile of |f| under 0.5 px.
// RAFT on two identical frames gives a few thousandths of a pixel where
// there is texture, but up to a few tenths over smooth sky: at 0.2 px, 6 of
// the 10 repeated frames of one forensic benchmark clip were missed
// (docs/RESULTS.md, "Forensics"). Real motion that tamper can use is over
// 1 px.
bool still_pair(const nn::Tensor& flow) {
  std::vector<float> m(flow.plane());
  for (size_t i = 0; i < m.size(); ++i) m[i] = std::hypot(flow.channel(0)[i], flow.channel(1)[i]);
  const size_t k = m.size() * 99 / 100;
  std::nth_element(m.begin(), m.begin() + long(k), m.end());
  return std::isfinite(m[k]) && m[k] < 0.5f;
}

void check_method_options(EstimateArgs& a) {
  if (a.method.patch < 1) throw Error(ErrorKind::Usage, "--patch must be >= 1");
  if (!(a.method.max_angle_deg > 0 && a.method.max_angle_deg < 90))
    throw Error(ErrorKind::Usage, "--max-angle must be in (0, 90) degrees");
  if (a.fps < 0) throw Error(ErrorKind::Usage, "--fps must be > 0");
  if (a.raft != "small" && a.raft != "large") throw Error(ErrorKind::Usage, "--raft must be small or large");
  a.method.ratio = a.ratio == "median" ? est::PatchRatio::MedianRatios : est::PatchRatio::MeanVectors;

  if (!(a.method.min_blur_px >= 0)) throw Error(ErrorKind::Usage, "--min-blur must be >= 0 px");
  if (!(a.method.min_anisotropy_px >= 0)) throw Error(ErrorKind::Usage, "--min-anisotropy must be >= 0 px");
  if (!(a.method.min_resolved_blur_px >= 0)) throw Error(ErrorKind::Usage, "--min-resolved-blur must be >= 0 px");
  if (a.guided.across_probes < 0) throw Error(ErrorKind::Usage, "--across-probes must be >= 0");
  if (a.guided.motion_points < 0) throw Error(ErrorKind::Usage, "--motion-points must be >= 0");
  if (a.guided.stride < 1) throw Error(ErrorKind::Usage, "--sample-stride must be >= 1");
}

// `still_pairs`: also classify every pair as still or not (tamper's
// duplicated frames; a full pass over the flow that estimate does not need).
Measured measure(EstimateArgs& a, const char* what, bool still_pairs) {
  Measured out;
  report::ClipRun& clip = out.clip;
  clip.input = a.input;
  est::InputInfo& info = clip.info;
  // Both networks' weights are read in children while the video opens.
  io::prefetch_weights(a.weights, models::ModelKind::OpticalFlow, a.raft);
  if (!a.blur_oracle)
    io::prefetch_weights(a.blur_weights, est::blur_model_kind(a.blur_source));
  auto src = est::open_input(a.input, &info, a.sel);
  const std::string flow_w =
      a.weights.empty() ? io::find_default_weights(models::ModelKind::OpticalFlow, a.raft) : a.weights;
  out.flow_model = models::load_flow_model(flow_w, a.flow.to_flow_options());
  if (a.blur_oracle) {
    out.blur = est::oracle_blur_source(a.blur_source, a.input, a.sel);  // no file is read
  } else {
    out.blur = est::open_blur_source(a.blur_source, a.blur_weights, a.guided);
  }
  est::BlurSourceChoice& blur = out.blur;
  est::BlurSource* blur_source = blur.source.get();
  a.blur_source = blur.kind;
  const bool guided = blur.kind == "flow-guided";
  a.method.short_blur_rule = guided;
  a.method.disagreement_rule = guided;
  est::apply_border_option(a.border, blur.kind, a.method);
  if (!guided) a.method.min_anisotropy_px = a.method.min_resolved_blur_px = 0;
  // The flow-guided source pools the whole frame, the paper's its best patch
  // (docs/RESULTS.md, "Alpha on the 60-clip BSD-like set": the frame pool
  // halves the MAE of the flow-guided source).
  if (a.aggregate == "auto") a.aggregate = guided ? "frame" : "patch";
  a.method.whole_frame = a.aggregate == "frame";
  if (guided && a.method.whole_frame && !a.min_anisotropy_given)
    a.method.min_anisotropy_px = est::kFlowGuidedFrameMinAnisotropyPx;

  const int sample_stride = est::effective_stride(info.width, info.height, a.guided);
  if (guided) {
    a.method.pixels_per_sample = sample_stride * sample_stride;
    a.method.length_bias_px = kFlowGuidedLengthBiasPx;
  }
  est::Progress progress(!a.common.quiet, info.expected_pairs, what);
  // --trace: the first --trace-pairs pairs, pair k's tensors under
  // "pair{k}/" (RAFT) and "pair{k}/blur/" (the blur model), its frames as
  // pair{k}/image1 and image2; the models trace nothing after them.
  std::unique_ptr<io::TraceFile> trace = start_trace(a.trace, what);
  nn::PrefixTrace flow_trace(trace.get()), blur_trace(trace.get());
  // A variable frame rate ends the measuring at the first pair that shows
  // it, before its networks run: alpha would be a fraction of a different
  // interval per pair.
  est::FrameTimer timer;
  if (trace) {
    add_trace_model(*trace, "", out.flow_model->name(), flow_w);
    if (!blur.weights.empty()) add_trace_model(*trace, "blur_", blur_source->name(), blur.weights);
    trace->attr("input", a.input);
    add_trace_flow_settings(*trace, a.flow);
    trace->attr("blur", blur.kind);
    trace->attr("trace_pairs", int64_t(a.trace.pairs));
  }
  const est::BeforePair before_pair = [&](int64_t k, int64_t frame, std::optional<double> interval_ms,
                                          const ss::RgbImage& f1, const ss::RgbImage& f2) {
    timer.add(frame, interval_ms);
    if (timer.variable()) return false;
    if (!trace) return true;
    const bool on = k < a.trace.pairs;
    out.flow_model->set_trace(on ? &flow_trace : nullptr);
    blur_source->set_trace(on ? &blur_trace : nullptr);
    if (!on) return true;
    const std::string g = "pair" + std::to_string(k);
    flow_trace.prefix = g + "/";
    blur_trace.prefix = g + "/blur/";
    trace->image(g + "/image1", f1);
    trace->image(g + "/image2", f2);
    trace->attr(g + "_frame", frame);
    trace->attr("pairs_traced", k + 1);
    return true;
  };
  est::run_pairs(*src, a.sel, *out.flow_model, *blur_source, progress, [&](est::PairFields&& p) {
    nn::ScopedStage st("estimator");
    clip.records.push_back(est::estimate_frame(p.flow, p.blur, a.method, int(p.frame), p.evidence));
    if (still_pairs) out.still.push_back(still_pair(p.flow));
  }, before_pair);
  clip.timing = timer.summary();
  if (trace) {
    out.flow_model->set_trace(nullptr);
    blur_source->set_trace(nullptr);
    // The trace is the measurement's, complete here: it is kept whatever
    // verdict follows (a run without an estimate is one worth auditing).
    trace->commit();
  }
  clip.aggregate = est::aggregate(clip.records, a.method);
  clip.length_bias_px = a.method.length_bias_px;
  std::optional<double>& fps = clip.fps;
  std::string& fps_source = clip.fps_source;
  if (a.fps > 0) {
    fps = a.fps;
    fps_source = "--fps";
  } else if (info.fps) {
    fps = info.fps;
    fps_source = "container";
  }
  clip.weights = {{"flow", report::weight_identity(flow_w, out.flow_model->name())},
                  {"blur", report::weight_identity(blur.weights, blur_source->name())}};
  clip.settings = {{"blur", a.blur_source},          {"blur_oracle", a.blur_oracle}, {"patch", a.method.patch},
                         {"max_angle_deg", a.method.max_angle_deg}, {"patches", a.method.patches},
                         {"ratio", a.ratio},               {"aggregate", a.aggregate},
                         {"min_blur_px", a.method.min_blur_px}, {"sample_stride", guided ? json(sample_stride) : json()},
                         {"border", a.border},             {"border_px", a.method.border_px},
                         {"border_from_flow", a.method.border_from_flow},
                         {"min_anisotropy_px", a.method.min_anisotropy_px},
                         {"min_resolved_blur_px", a.method.min_resolved_blur_px},
                         {"across_probes", guided ? json(a.guided.across_probes) : json()},
                         {"motion_points", guided ? json(a.guided.motion_points) : json()},
                         {"iters", a.flow.iters},          {"raft", a.raft},
                         {"corr", a.flow.corr},            {"corr_budget_mib", a.flow.corr_budget_mib},
                         {"start", a.sel.start},           {"stride", a.sel.stride},
                         {"max_frames", a.sel.max_pairs}};
  return out;
}

// The verdicts without an alpha: each prints its lines, writes its report
// (--json only) and throws its exit code.

[[noreturn]] void conclude_disagreement(const EstimateArgs& a, const report::ClipRun& run) {
  const est::Aggregate& agg = run.aggregate;
  std::vector<double> blur_px, flow_px, share;
  for (const auto& r : run.records)
    if (r.motion_disagrees) {
      blur_px.push_back(r.evidence.directional_blur_px);
      flow_px.push_back(r.evidence.directional_flow_px);
      share.push_back(double(r.evidence.unexplained_points) / r.evidence.motion_points);
    }
  const double blur_med = *est::median(blur_px), flow_med = *est::median(flow_px);
  const size_t pairs = run.records.size();
  io::console() << "verdict                    blur and motion disagree (stabilised or edited footage?): cannot tell alpha\n";
  io::console() << "why                        in " << agg.frames_disagree << " of " << pairs << " frame pairs "
            << fmt("%.0f", 100 * *est::median(share)) << "% of the textured points (median) show "
            << fmt("%.1f", blur_med) << " px of directional blur where the flow is " << fmt("%.1f", flow_med)
            << " px or points another way; the method needs the flow to be the motion during the exposure\n";
  report::Report rep = report::verdict_report(run, "blur_motion_disagree");
  rep.doc["directional_blur_px"] = blur_med;
  rep.doc["flow_at_blur_px"] = flow_med;
  rep.doc["unexplained_share"] = *est::median(share);
  report::write_report(rep, a.json_out, "");
  throw Finding(ErrorKind::Inconsistent, "blur and motion disagree in " + std::to_string(agg.frames_disagree) + " of " +
                                           std::to_string(pairs) + " frame pairs (" + fmt("%.1f", blur_med) +
                                           " px of blur, " + fmt("%.1f", flow_med) +
                                           " px of flow): stabilised or edited footage? no alpha");
}

std::string variable_rate_why(const est::FrameTiming& t) {
  return "frame intervals from " + fmt("%.2f", t.min_ms) + " to " + fmt("%.2f", t.max_ms) +
         " ms in the container's timestamps (pair at frame " + std::to_string(t.first_off_frame) +
         " against frame " + std::to_string(t.first_off_ref) + ")";
}

// alpha is a fraction of one frame interval; with intervals that differ by
// more than est::kIntervalTolerance it has no single value. The pairs
// measured until then are reported; nothing is averaged.
[[noreturn]] void conclude_variable_rate(const EstimateArgs& a, const report::ClipRun& run) {
  const est::FrameTiming& t = run.timing;
  io::console() << "verdict                    variable frame rate: cannot tell alpha\n";
  io::console() << "why                        " << variable_rate_why(t)
            << "; alpha is a fraction of one frame interval, so it has no single value (measure a constant-rate "
               "stretch with --start and --max-frames)\n";
  report::Report rep = report::verdict_report(run, "variable_frame_rate");
  report::write_report(rep, a.json_out, "");
  throw Finding(ErrorKind::NoEstimate, "variable frame rate: " + variable_rate_why(t) + "; no alpha");
}

// A verdict, not a failure to run: it is reported (and written) in full,
// then the run exits with NoEstimate's code.
[[noreturn]] void conclude_insufficient_blur(const EstimateArgs& a, const report::ClipRun& run) {
  const est::Aggregate& agg = run.aggregate;
  const std::optional<double>& fps = run.fps;
  const std::string bound = fmt("%.4f", agg.alpha_upper_bound);
  // alpha <= 1 whatever the footage: a bound at or above 1 says nothing.
  const bool informative = agg.alpha_upper_bound < 1;
  io::console() << "verdict                    insufficient blur: cannot tell alpha\n";
  if (informative)
    io::console() << "upper bound                alpha < " << bound << "   (shutter angle < "
              << fmt("%.1f", 360 * agg.alpha_upper_bound) << " deg"
              << (fps ? ", exposure < " + exposure_str(agg.alpha_upper_bound / *fps) : std::string()) << ")\n";
  else
    io::console() << "upper bound                none: alpha < " << bound
              << " holds for any footage (alpha <= 1); the motion is too small for the blur to tell anything\n";
  io::console() << "why                        at " << fmt("%.1f", agg.motion_px) << " px of motion per frame the blur reads "
            << "below " << fmt("%.2f", agg.cutoff_px) << " px";
  if (agg.frames_unresolved > 0)
    io::console() << ", or no longer along the flow than across it (the image's own softness), or shorter than the blur "
                 "model resolves,";
  io::console() << " in " << agg.frames_short_blur << " of " << run.records.size() << " frame pairs; blur under "
            << fmt("%.2f", agg.cutoff_px + agg.length_margin_px) << " px at that motion means alpha < " << bound << "\n";
  report::Report rep = report::verdict_report(run, "insufficient_blur");
  json& j = rep.doc;
  j["alpha_upper_bound"] = agg.alpha_upper_bound;
  j["bound_informative"] = informative;
  j["shutter_angle_upper_bound_deg"] = 360 * agg.alpha_upper_bound;
  j["exposure_upper_bound_s"] = fps ? json(agg.alpha_upper_bound / *fps) : json();
  j["motion_px"] = agg.motion_px;
  j["cutoff_px"] = agg.cutoff_px;
  j["length_margin_px"] = agg.length_margin_px;
  report::write_report(rep, a.json_out, "");
  throw Finding(ErrorKind::NoEstimate,
              informative ? "insufficient blur: alpha < " + bound + " (motion " + fmt("%.1f", agg.motion_px) +
                                " px per frame, blur below " + fmt("%.2f", agg.cutoff_px + agg.length_margin_px) +
                                " px)"
                          : "insufficient blur: too little motion (" + fmt("%.1f", agg.motion_px) +
                                " px per frame) to bound alpha below 1");
}

[[noreturn]] void conclude_no_valid_pixel(const EstimateArgs& a, const report::ClipRun& run) {
  const std::vector<est::FrameRecord>& recs = run.records;
  // The hint follows the test that excluded most pixels.
  int64_t flow_small = 0, total = 0;
  for (const auto& r : recs) {
    flow_small += r.test_counts[size_t(est::PixelTest::FlowTooSmall)];
    // The border band is excluded whatever moves: it says nothing about motion.
    for (size_t t = 1; t < r.test_counts.size(); ++t)
      if (t != size_t(est::PixelTest::InBorder)) total += r.test_counts[t];
  }
  const bool still = 2 * flow_small > total;
  const std::string hint = still ? "is anything moving? (the method needs more than 1 px of motion per frame)"
                                 : "blur and flow disagree; try a larger --max-angle to diagnose";
  io::console() << "verdict                    no estimate: cannot tell alpha\n";
  io::console() << "why                        no frame pair had a valid pixel (" << skip_summary(recs) << "); " << hint
            << "\n";
  report::Report rep = report::verdict_report(run, still ? "too_little_motion" : "no_valid_pixel");
  rep.doc["reason"] = hint;
  report::write_report(rep, a.json_out, "");
  throw Finding(ErrorKind::NoEstimate, "no estimate: none of the " + std::to_string(recs.size()) +
                                         " frame pairs had a valid pixel (excluded: " + skip_summary(recs) + "); " +
                                         hint);
}

void print_estimate(const report::ClipRun& run) {
  const est::Aggregate& agg = run.aggregate;
  const double al = *agg.alpha;
  io::console() << "alpha (exposure fraction)  " << fmt("%.4f", al) << "   95% interval " << fmt("%.4f", agg.interval.lo)
            << " - " << fmt("%.4f", agg.interval.hi) << "\n";
  io::console() << "shutter angle              " << fmt("%.1f", 360 * al) << " deg   (" << fmt("%.1f", 360 * agg.interval.lo)
            << " - " << fmt("%.1f", 360 * agg.interval.hi) << ")\n";
  if (run.fps)
    io::console() << "exposure time              " << exposure_str(al / *run.fps) << " at " << fmt("%.3f", *run.fps)
              << " fps (" << run.fps_source << ")\n";
  else
    io::console() << "exposure time              unknown: the input has no frame rate; pass --fps F\n";
  if (run.timing.pairs_timed > 0)
    io::console() << "frame timing               constant: " << fmt("%.3f", run.timing.median_ms) << " ms per frame ("
              << fmt("%.3f", 1000 / run.timing.median_ms) << " fps) over " << run.timing.pairs_timed
              << " pairs, from the container's timestamps\n";
  if (run.info.rotation_metadata_deg != 0)
    io::console() << "rotation                   the container asks for a " << run.info.rotation_metadata_deg
              << " deg display rotation; frames are measured as stored\n";
  io::console() << "frame pairs                " << agg.frames_used << " used, " << agg.frames_skipped << " without estimate"
            << (agg.frames_skipped ? " (" + skip_summary(run.records) + ")" : std::string()) << "\n";
  for (const auto& w : agg.warnings) io::console() << "warning: " << w << "\n";
}

// A verdict is the command's answer: what it wrote (its report, the trace)
// is committed before the finding is reported. Any other error leaves the
// batch uncommitted, so nothing new is left behind.
void commit_on_finding(io::OutputBatch& outs, const std::function<void()>& work) {
  try {
    work();
  } catch (const Finding&) {
    outs.commit();
    throw;
  }
}

void run_estimate(EstimateArgs& a) {
  apply_common_options(a.common);
  check_method_options(a);
  if (!a.json_out.empty()) io::check_output_file(a.json_out);
  if (!a.csv_out.empty()) io::check_output_file(a.csv_out);
  if (!a.viz_dir.empty()) {
    io::check_output_folder(a.viz_dir);
    viz::check_drawing_available();  // before the work, not after it
  }
  if (!a.trace.path.empty()) io::check_output_file(a.trace.path);
  io::OutputBatch outs;  // --json, --csv, --viz and --trace: all of them or none
  commit_on_finding(outs, [&] {
    Measured m = measure(a, "estimate", false);
    m.clip.camera = report::camera_record(a.input, m.clip.fps);  // the file's own record, beside the estimate
    const report::ClipRun& run = m.clip;
    io::console() << report::camera_record_text(run.camera);
    if (run.timing.variable) conclude_variable_rate(a, run);
    if (run.aggregate.motion_disagrees) conclude_disagreement(a, run);
    if (run.aggregate.insufficient_blur) conclude_insufficient_blur(a, run);
    if (!run.aggregate.alpha) conclude_no_valid_pixel(a, run);
    report::write_report(report::estimate_report(run), a.json_out, a.csv_out);
    if (!a.viz_dir.empty())
      viz::write_estimate_viz(a.viz_dir, a.input, run.records, run.aggregate, a.method, *m.flow_model, *m.blur.source);
    outs.commit();
    print_estimate(run);
  });
  finish_common_options(a.common);
}

// `shutterscope tamper INPUT`: the per-frame alpha track, segmented and
// compared with a reference (estimator/method/tamper.h).
struct TamperArgs {
  EstimateArgs m;
  std::string plot, track_json;
  double expected_alpha = 0, exposure_s = 0;
  bool alpha_only = false;  // --alpha-only: params.use_motion off
  est::TamperParams params;
};

// The per-pair track tamper segments, with what its report repeats.
struct TrackInput {
  std::vector<est::TrackPoint> track;
  report::TamperRun run;  // per-pair records (frame_json, plus "still"), fps, settings, input
  std::string fps_source;
};

TrackInput measured_track(EstimateArgs& a) {
  Measured m = measure(a, "tamper", true);
  const report::ClipRun& clip = m.clip;
  // Per-pair alphas over different intervals would differ like an edit.
  if (clip.timing.variable)
    throw Finding(ErrorKind::NoEstimate, "variable frame rate: " + variable_rate_why(clip.timing) +
                                           "; the per-pair alphas are not comparable");
  TrackInput in;
  in.run.frames = json::array();
  for (size_t i = 0; i < clip.records.size(); ++i) {
    const est::FrameRecord& r = clip.records[i];
    est::TrackPoint q;
    q.frame = r.frame;
    q.alpha = r.alpha;
    q.sd = r.alpha_sd;
    q.still = m.still[i];
    q.disagrees = r.motion_disagrees;
    q.blur_exceeds_motion = est::blur_exceeds_motion(r);
    q.flow_px = r.mean_flow_px;
    q.blur_px = r.mean_blur_px;
    in.track.push_back(q);
    json e = report::frame_json(r);
    e["blur_exceeds_motion"] = q.blur_exceeds_motion;
    e["still"] = bool(m.still[i]);
    in.run.frames.push_back(e);
  }
  in.run.fps = clip.fps;
  in.fps_source = clip.fps_source;
  in.run.settings = clip.settings;
  in.run.input = {{"path", a.input}, {"width", clip.info.width}, {"height", clip.info.height}};
  return in;
}

// An earlier `tamper --json` (or `estimate --json`) file: its per-pair
// records, analysed again without measuring (other --threshold,
// --min-points or reference). An estimate file records no still pairs, so
// duplicated frames are not found from it.
TrackInput loaded_track(const std::string& path, double fps_option) {
  std::ifstream f(path);
  if (!f) throw Error(ErrorKind::InputMissing, "cannot open " + path);
  TrackInput in;
  try {
    const json j = json::parse(f);
    in.run.frames = j.at("frames");
    for (const auto& e : in.run.frames) {
      est::TrackPoint q;
      q.frame = e.at("frame").get<int>();
      if (!e.at("alpha_patch").is_null()) q.alpha = e.at("alpha_patch").get<double>();
      q.sd = e.value("alpha_sd", 0.0);
      q.still = e.value("still", false);
      q.blur_exceeds_motion = e.value("blur_exceeds_motion", false);
      const json& mc = e.contains("motion_check") ? e.at("motion_check") : json();
      q.disagrees = mc.is_object() && mc.value("disagrees", false);
      q.flow_px = e.value("mean_flow_px", 0.0);
      q.blur_px = e.value("mean_blur_px", 0.0);
      in.track.push_back(q);
    }
    if (j.contains("fps") && j.at("fps").is_number())
      in.run.fps = j.at("fps").get<double>(), in.fps_source = "--track file";
    in.run.settings = j.value("settings", json());
    in.run.input = j.value("input", json());
  } catch (const json::exception& e) {
    throw Error(ErrorKind::BadInput, path + " is not a tamper or estimate JSON with per-pair records: " + e.what());
  }
  if (fps_option > 0) in.run.fps = fps_option, in.fps_source = "--fps";
  return in;
}

void tamper_and_write(TamperArgs& t, io::OutputBatch& outs);

void run_tamper(TamperArgs& t) {
  EstimateArgs& a = t.m;
  t.params.use_motion = !t.alpha_only;
  apply_common_options(a.common);
  check_method_options(a);
  if (t.expected_alpha != 0 && !(t.expected_alpha > 0 && t.expected_alpha <= 1))
    throw Error(ErrorKind::Usage, "--expected-alpha must be in (0, 1]");
  if (t.exposure_s != 0 && !(t.exposure_s > 0)) throw Error(ErrorKind::Usage, "--exposure must be > 0 s");
  if (t.expected_alpha > 0 && t.exposure_s > 0)
    throw Error(ErrorKind::Usage, "give --expected-alpha or --exposure, not both");
  if (!(t.params.threshold > 0)) throw Error(ErrorKind::Usage, "--threshold must be > 0");
  if (t.params.min_points < 2) throw Error(ErrorKind::Usage, "--min-points must be >= 2");
  if (a.input.empty() == t.track_json.empty())
    throw Error(ErrorKind::Usage, "give INPUT (a video or frame folder) or --track FILE.json, not both");
  // Before any compute: a frame folder has no frame rate of its own.
  if (t.exposure_s > 0 && a.fps <= 0 && !a.input.empty() && fs::is_directory(a.input))
    throw Error(ErrorKind::Usage, "--exposure needs a frame rate: a frame folder has none; pass --fps F");
  if (!a.json_out.empty()) io::check_output_file(a.json_out);
  if (!t.plot.empty()) {
    io::check_output_file(t.plot);
    viz::check_drawing_available();  // before the work, not after it
  }
  io::OutputBatch outs;  // --json and --plot: both or none
  commit_on_finding(outs, [&] { tamper_and_write(t, outs); });
  finish_common_options(a.common);
}

void tamper_and_write(TamperArgs& t, io::OutputBatch& outs) {
  EstimateArgs& a = t.m;
  // The per-pair track: measured now, or read back from an earlier --json.
  TrackInput in = t.track_json.empty() ? measured_track(a) : loaded_track(t.track_json, a.fps);
  in.run.track_json = t.track_json;
  const std::optional<double>& fps = in.run.fps;
  std::optional<double> expected;
  std::string expected_source;
  if (t.expected_alpha > 0) {
    expected = t.expected_alpha;
    expected_source = "--expected-alpha";
  } else if (t.exposure_s > 0) {
    if (!fps) throw Error(ErrorKind::Usage, "--exposure needs a frame rate: the input has none; pass --fps F");
    expected = t.exposure_s * *fps;
    expected_source = "--exposure x " + in.fps_source + " fps";
    if (*expected > 1)
      throw Error(ErrorKind::Usage, "--exposure " + fmt("%g", t.exposure_s) + " s at " + fmt("%.3f", *fps) +
                                        " fps is alpha " + fmt("%.3f", *expected) + " > 1: not a possible exposure");
  }
  const std::vector<est::TrackPoint>& track = in.track;
  const est::TamperReport rep = est::analyse_track(track, t.params, expected);
  const char* verdict = report::tamper_verdict(rep);
  io::console() << "verdict                    "
            << (!rep.decided ? "cannot decide" : rep.suspicious ? "SUSPICIOUS: exposure fraction not consistent" : "clean")
            << "\n";
  io::console() << "why                        " << rep.why << "\n";
  if (rep.reference_alpha)
    io::console() << "reference alpha            " << fmt("%.4f", *rep.reference_alpha) << " ("
              << (expected ? expected_source : rep.reference_source) << ")\n";
  for (const auto& s : rep.segments) {
    io::console() << "  frames " << s.first << "-" << s.last << ": " << est::segment_kind_name(s.kind);
    if (s.kind == est::SegmentKind::Deletion) io::console() << " (k = " << s.factor << ")";
    io::console() << (s.alpha ? ", alpha " + fmt("%.4f", *s.alpha) + " (" + fmt("%.4f", s.interval.lo) + " - " +
                                fmt("%.4f", s.interval.hi) + ")"
                          : std::string())
              << ", " << s.estimates << " of " << s.points << " pairs estimated: " << s.why << "\n";
  }
  report::write_report(report::tamper_report(in.run, rep, t.params, expected ? expected_source : rep.reference_source),
                       a.json_out, "");
  if (!t.plot.empty()) {
    std::vector<int64_t> frames;
    std::vector<std::optional<double>> values;
    for (const auto& q : track) frames.push_back(q.frame), values.push_back(q.alpha);
    std::vector<viz::TimelineSpan> spans;
    for (const auto& s : rep.segments) {
      viz::TimelineSpan sp;
      sp.first = s.first;
      sp.last = s.last;
      sp.level = s.alpha;
      sp.flagged = s.kind != est::SegmentKind::Consistent && s.kind != est::SegmentKind::Undecided;
      sp.label = std::string(est::segment_kind_name(s.kind)) +
                 (s.kind == est::SegmentKind::Deletion ? " k=" + std::to_string(s.factor) : std::string());
      spans.push_back(sp);
    }
    const ss::RgbImage alpha_chart =
        viz::timeline_chart(frames, values, std::string("tamper: ") + verdict, "alpha per frame pair",
                            rep.reference_alpha, std::nullopt, spans, "reference");
    // Below it, the second witness: the motion per frame of the same pairs
    // (deletion multiplies it, interpolation divides it; the blur stays).
    std::vector<std::optional<double>> motion;
    bool any_motion = false;
    for (const auto& q : track) {
      motion.push_back(q.alpha && q.flow_px > 0 ? std::optional<double>(q.flow_px) : std::nullopt);
      any_motion = any_motion || motion.back();
    }
    for (auto& sp : spans) sp.level.reset();
    io::save_rgb(any_motion && t.params.use_motion
                     ? viz::stacked(alpha_chart, viz::timeline_chart(frames, motion, "motion per frame (px)",
                                                                     "|f| of the measured pixels",
                                                                     rep.reference_motion_px, std::nullopt, spans,
                                                                     "reference motion"))
                     : alpha_chart,
                 t.plot);
  }
  outs.commit();
  if (!rep.decided) throw Finding(ErrorKind::NoEstimate, rep.why);
  if (rep.suspicious) throw Finding(ErrorKind::Suspicious, "suspicious: " + rep.why);
}

// The measuring options estimate and tamper share (all but the input and the outputs).
void add_measure_options(CLI::App* c, EstimateArgs* a) {
  add_number(c, "--fps", a->fps, "Frame rate (overrides the container's; needed for image folders)");
  add_number(c, "--patch", a->method.patch, "Patch side D, px")->capture_default_str();
  add_number(c, "--max-angle", a->method.max_angle_deg, "Largest angle between flow and blur, degrees (phi)")
      ->capture_default_str();
  add_number(c, "--patches", a->method.patches, "Pool the best N non-overlapping patches (1: the paper)")
      ->capture_default_str();
  c->add_option("--ratio", a->ratio, "Patch ratio: mean (the paper: |mean K|/|mean f|) or median (of |K|/|f|)")
      ->check(CLI::IsMember({"mean", "median"}))
      ->capture_default_str();
  add_flow_options(c, a->flow);
  c->add_option("--raft", a->raft, "RAFT variant: small or large")->check(CLI::IsMember({"small", "large"}))->capture_default_str();
  c->add_option("--weights", a->weights, "RAFT weight file (.h5); default: the search order in README.md");
  c->add_option("--blur", a->blur_source,
                "Blur source: flow-guided (the blur's length measured along the flow; the default) or paper "
                "(Gong's classifier); without it, --blur-weights' model decides")
      ->check(CLI::IsMember({"flow-guided", "paper"}));
  c->add_option("--blur-weights", a->blur_weights,
                "Blur weight file (.h5); default: blurlength.h5 (flow-guided) or blurnet.h5 (paper)");
  c->add_flag("--blur-oracle", a->blur_oracle,
              "Synth clips only: exact blur vectors from the ground truth instead of the blur model (isolates RAFT + "
              "method)");
  add_number(c, "--min-blur", a->method.min_blur_px, "Pixels need blur longer than this, px (the paper: 1)")
      ->capture_default_str();
  c->add_option("--aggregate", a->aggregate,
                "Per frame: patch (the paper's best DxD patch), frame (median |K|/|f| over every valid pixel) or "
                "auto: frame with the flow-guided blur source, patch with the paper's")
      ->check(CLI::IsMember({"auto", "patch", "frame"}))
      ->capture_default_str();
  c->add_option("--border", a->border, est::kBorderOptionHelp)->capture_default_str();
  add_number(c, "--min-anisotropy", a->method.min_anisotropy_px,
                std::string(est::kMinAnisotropyOptionHelp) + "; default " +
                    fmt("%.1f", est::kFlowGuidedFrameMinAnisotropyPx) + " with --aggregate frame, " +
                    fmt("%.1f", est::kFlowGuidedMinAnisotropyPx) + " with patch")
      ->each([a](const std::string&) { a->min_anisotropy_given = true; });
  add_number(c, "--min-resolved-blur", a->method.min_resolved_blur_px, est::kMinResolvedBlurOptionHelp)
      ->capture_default_str();
  add_number(c, "--across-probes", a->guided.across_probes, est::kAcrossProbesOptionHelp)->capture_default_str();
  add_number(c, "--motion-points", a->guided.motion_points, est::kMotionPointsOptionHelp)->capture_default_str();
  add_number(c, "--sample-stride", a->guided.stride, "Flow-guided: px between length samples (at least)")
      ->capture_default_str();
  add_number(c, "--max-samples", a->guided.max_samples,
                "Flow-guided: at most this many samples per frame (the stride grows to fit; 0: no limit)")
      ->capture_default_str();
  add_number(c, "--start", a->sel.start, "First frame");
  add_number(c, "--stride", a->sel.stride, "Estimate every S-th pair (each pair is still two consecutive frames)");
  add_number(c, "--max-frames", a->sel.max_pairs, "Estimate at most N frame pairs (0: all)");
  c->add_flag("--quiet", a->common.quiet, "No progress on stderr");
  add_common_options(c, a->common);
}

SubcommandRegistrar reg(30, [](CLI::App& app) {
  auto a = std::make_shared<EstimateArgs>();
  a->method.min_anisotropy_px = est::kFlowGuidedMinAnisotropyPx;  // the flow-guided defaults (off for paper)
  a->method.min_resolved_blur_px = est::kFlowGuidedMinResolvedBlurPx;
  CLI::App* c = app.add_subcommand("estimate", "Measure the shutter angle (exposure fraction) of a video or image folder");
  c->add_option("INPUT", a->input, "Video file, or a folder of frames (sorted by name)")->required();
  c->add_option("--json", a->json_out, "Write the result and per-frame records as JSON");
  c->add_option("--csv", a->csv_out, "Write the per-frame table as CSV");
  c->add_option("--viz", a->viz_dir, "Write pictures (patch, fields, histogram, box plot, timeline) into DIR");
  add_measure_options(c, a.get());
  add_trace_options(c, a->trace, /*with_pairs=*/true);
  c->callback([a]() { run_estimate(*a); });
});

SubcommandRegistrar reg_tamper(35, [](CLI::App& app) {
  auto t = std::make_shared<TamperArgs>();
  // The threshold its benchmark was measured with (docs/RESULTS.md,
  // "Forensics"), whatever estimate's default for the frame pool.
  t->m.method.min_anisotropy_px = est::kFlowGuidedMinAnisotropyPx;
  t->m.min_anisotropy_given = true;
  // Per pair, the median |K|/|f| over every valid pixel rather than the
  // paper's single best patch: forensics compares pairs with one another, and
  // the best patch is one location among many near-ties whose reading jumps
  // with the texture under it (docs/RESULTS.md, "Forensics").
  t->m.aggregate = "frame";
  CLI::App* c = app.add_subcommand(
      "tamper", "Find frame deletion, insertion, interpolation or duplication from the per-frame exposure fraction");
  c->add_option("INPUT", t->m.input, "Video file, or a folder of frames (sorted by name)");
  c->add_option("--track", t->track_json,
                "Instead of INPUT: analyse the per-pair records of an earlier tamper (or estimate) --json again, "
                "without measuring (other --threshold, --min-points or reference)");
  c->add_option("--json", t->m.json_out, "Write the verdict, the segments and the per-frame track as JSON");
  c->add_option("--plot", t->plot, "Write a PNG of alpha over time with the flagged segments shaded");
  add_number(c, "--expected-alpha", t->expected_alpha,
                "The reference alpha (e.g. from the camera's settings); default: the clip's majority segment");
  add_number(c, "--exposure", t->exposure_s,
                "The reference as an exposure time in seconds (alpha = exposure x fps, fps from the container or --fps)");
  add_number(c, "--threshold", t->params.threshold,
                "A change point needs the two sides' median log alpha to differ by this many standard errors")
      ->capture_default_str();
  add_number(c, "--min-points", t->params.min_points, "Estimated pairs a segment needs on each side of a change")
      ->capture_default_str();
  c->add_flag("--alpha-only", t->alpha_only,
              "Segment and compare by alpha alone, without the motion per frame as a second witness (the earlier "
              "method, for comparison)");
  add_measure_options(c, &t->m);
  c->callback([t]() { run_tamper(*t); });
});


}  // namespace
}  // namespace ss::cli
