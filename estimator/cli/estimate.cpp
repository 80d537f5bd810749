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
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "core/error.h"
#include "estimator/viz/blur_viz.h"
#include "estimator/viz/charts.h"
#include "estimator/cli/cli.h"
#include "estimator/viz/flow_viz.h"
#include "estimator/report/format.h"
#include "estimator/input/io.h"
#include "estimator/method/method.h"
#include "estimator/synth/oracle.h"
#include "estimator/method/pipeline.h"
#include "estimator/method/tamper.h"
#include "estimator/input/weights_locator.h"
#include "nn/profiler.h"
#include "nn/weights.h"

namespace ss::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The sd of the flow-guided length model's clip-wide length error, for the
// interval: the RMS over lengths of the shipped model's median signed error
// on the held-out photos is 0.27 px (-0.47 to +0.23 px per length;
// docs/RESULTS.md, "Blur length"), rounded up.
constexpr double kFlowGuidedLengthBiasPx = 0.3;

struct EstimateArgs {
  std::string input, json_out, csv_out, viz_dir, raft = "small", weights, blur_weights, ratio = "mean";
  std::string blur_source, aggregate = "patch", border = "auto";
  est::FlowGuidedParams guided;
  double fps = 0;
  bool blur_oracle = false;  // synth clips: the exact blur from the ground truth (est::TruthBlurModel)
  est::MethodParams method;
  FlowCliOptions flow;
  est::PairSelection sel;
  CommonOptions common;
};

// What the report says about a weight file. The file was loaded and
// validated before any compute, so reading its attributes again cannot fail
// on a real file; the blur oracle has none (est::kOracleWeights).
json weight_identity(const std::string& path, const std::string& role) {
  json j;
  j["role"] = role;
  if (path == est::kOracleWeights) {
    j["path"] = json();
    j["model"] = path;
    return j;
  }
  j["path"] = fs::absolute(path).string();
  const auto a = nn::WeightStore::read_attrs(path);
  for (const char* k : {"model", "variant", "source_sha256", "converter_version"}) {
    auto it = a.find(k);
    j[k] = it == a.end() ? json() : json(it->second);
  }
  return j;
}

std::string fmt(const char* f, double v) { return est::format_number(f, v); }

std::string exposure_str(double seconds) {
  return "1/" + fmt("%.0f", 1 / seconds) + " s (" + fmt("%.2f", seconds * 1000) + " ms)";
}

// Text summary of why frames gave nothing.
std::string skip_summary(const std::vector<est::FrameRecord>& recs) {
  std::map<std::string, int> why;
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

ss::RgbImage crop(const ss::RgbImage& img, int x0, int y0, int w, int h) {
  ss::RgbImage c;
  c.width = w;
  c.height = h;
  c.rgb.resize(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y)
    std::copy_n(img.rgb.begin() + (size_t(y0 + y) * img.width + x0) * 3, size_t(w) * 3, c.rgb.begin() + size_t(y) * w * 3);
  return c;
}

nn::Tensor crop(const nn::Tensor& t, int x0, int y0, int w, int h) {
  nn::Tensor c = nn::Tensor::zeros({t.c(), h, w});  // (C,h,w)
  for (int ch = 0; ch < t.c(); ++ch)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) c.at(ch, y, x) = t.at(ch, y0 + y, x0 + x);
  return c;
}

// One labelled panel, scaled by an integer factor (nearest: pixels stay visible).
cv::Mat panel(const ss::RgbImage& img, int scale, const std::string& title, const est::Patch* p, int ox, int oy,
             const std::vector<std::string>& caption = {}) {
  cv::Mat m = io::mat_from_rgb(img), big;
  cv::resize(m, big, {}, scale, scale, cv::INTER_NEAREST);
  if (p)
    cv::rectangle(big, {(p->x - ox) * scale, (p->y - oy) * scale},
                  {(p->x - ox + p->size) * scale - 1, (p->y - oy + p->size) * scale - 1}, cv::Scalar(255, 255, 255), 2);
  cv::Mat out(big.rows + 28 + 20 * int(caption.size()), big.cols, CV_8UC3, cv::Scalar(255, 255, 255));
  big.copyTo(out(cv::Rect(0, 28, big.cols, big.rows)));
  cv::putText(out, title, {4, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  for (size_t i = 0; i < caption.size(); ++i)
    cv::putText(out, caption[i], {4, 28 + big.rows + 16 + 20 * int(i)}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  return out;
}

cv::Mat hconcat_padded(const std::vector<cv::Mat>& parts) {
  int h = 0, w = 0;
  for (const auto& p : parts) h = std::max(h, p.rows), w += p.cols + 10;
  cv::Mat out(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  int x = 0;
  for (const auto& p : parts) {
    p.copyTo(out(cv::Rect(x, 0, p.cols, p.rows)));
    x += p.cols + 10;
  }
  return out;
}

void write_viz(const EstimateArgs& a, const std::vector<est::FrameRecord>& recs, const est::Aggregate& agg,
               models::OpticalFlowModel& flow_model, est::BlurSource& blur_source) {
  fs::create_directories(a.viz_dir);
  const fs::path dir(a.viz_dir);
  std::vector<double> vals;
  std::vector<int64_t> frames;
  std::vector<std::optional<double>> series;
  for (const auto& r : recs) {
    frames.push_back(r.frame);
    series.push_back(r.alpha);
    if (r.alpha) vals.push_back(*r.alpha);
  }
  io::save_rgb(viz::histogram_chart(vals, "alpha_patch over " + std::to_string(vals.size()) + " frame pairs",
                                    "alpha_patch (exposure fraction)"),
               (dir / "alpha_histogram.png").string());
  io::save_rgb(viz::box_chart(vals, "alpha_patch: box plot", "alpha_patch (exposure fraction)"),
               (dir / "alpha_boxplot.png").string());
  io::save_rgb(viz::timeline_chart(frames, series, "alpha_patch per frame (x: no estimate; band: 95% interval)",
                                   "alpha_patch", agg.alpha, std::make_pair(agg.interval.lo, agg.interval.hi)),
               (dir / "alpha_timeline.png").string());
  // The frame whose alpha_patch is nearest the median (earliest on ties):
  // the most typical one to look at.
  const est::FrameRecord* pick = nullptr;
  for (const auto& r : recs)
    if (r.alpha && (!pick || std::abs(*r.alpha - *agg.alpha) < std::abs(*pick->alpha - *agg.alpha))) pick = &r;
  if (!pick) return;
  est::InputInfo info;
  auto src = est::open_input(a.input, &info, {});
  est::PairReader reader(*src, {pick->frame, 1, 1});
  ss::RgbImage f0, f1;
  int64_t j;
  if (!reader.next(j, f0, f1)) return;
  const nn::Tensor flow = flow_model.flow(f0, f1);  // (2,H,W)
  const nn::Tensor blur = viz::blur_for_display(blur_source.blur(f0, flow).blur);  // (2,H,W)
  const est::Patch& p = pick->patches.front();
  // Whole frame with the patch.
  {
    cv::Mat m = io::mat_from_rgb(f0);
    for (const auto& q : pick->patches) {
      cv::rectangle(m, {q.x - 2, q.y - 2}, {q.x + q.size + 1, q.y + q.size + 1}, cv::Scalar(0, 0, 0), 3);
      cv::rectangle(m, {q.x - 1, q.y - 1}, {q.x + q.size, q.y + q.size}, cv::Scalar(255, 230, 0), 2);
    }
    const std::string label = "frame " + std::to_string(pick->frame) + ": alpha_patch " + fmt("%.3f", *pick->alpha) +
                              ", " + std::to_string(pick->patch_valid) + " valid px in the " + std::to_string(p.size) +
                              "x" + std::to_string(p.size) + " patch";
    cv::rectangle(m, {0, 0}, {m.cols, 26}, cv::Scalar(0, 0, 0), cv::FILLED);
    cv::putText(m, label, {6, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    io::save_rgb(io::rgb_from_mat(m), (dir / "patch_on_frame.png").string());
  }
  // Full-frame flow and blur fields.
  io::save_rgb(viz::flow_to_rgb(flow), (dir / "flow.png").string());
  io::save_rgb(viz::blur_to_rgb(blur, 0, true), (dir / "blur.png").string());
  // Close-up around the patch: frame, flow, blur, and which pixels passed.
  const int side = std::min({std::max(3 * p.size, 96), f0.width, f0.height});
  const int x0 = std::clamp(p.x + p.size / 2 - side / 2, 0, f0.width - side);
  const int y0 = std::clamp(p.y + p.size / 2 - side / 2, 0, f0.height - side);
  const int scale = std::max(1, 288 / side);
  const nn::Tensor fc = crop(flow, x0, y0, side, side);  // (2,side,side)
  const nn::Tensor bc = crop(blur, x0, y0, side, side);  // (2,side,side)
  auto tests = est::classify_pixels(fc, bc, a.method.max_angle_deg, a.method.min_blur_px);
  // The border margin is the frame's, not the close-up's.
  const int band = pick->border_px;
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x)
      if (est::in_border(x0 + x, y0 + y, f0.width, f0.height, band)) tests[size_t(y) * side + x] = est::PixelTest::InBorder;
  const float blur_len = viz::blur_auto_max_len(bc);
  ss::RgbImage mask = crop(f0, x0, y0, side, side);
  static const uint8_t colors[est::kPixelTests][3] = {{40, 200, 60}, {60, 60, 60}, {120, 120, 120}, {220, 60, 40},
                                                       {240, 170, 0},  {255, 0, 255}, {60, 60, 60},
                                                       {0, 90, 200}};
  for (size_t i = 0; i < tests.size(); ++i)
    for (int c = 0; c < 3; ++c)
      mask.rgb[3 * i + c] = uint8_t((mask.rgb[3 * i + c] + 3 * colors[size_t(tests[i])][c]) / 4);
  const std::vector<cv::Mat> parts = {
      panel(crop(f0, x0, y0, side, side), scale, "frame " + std::to_string(pick->frame), &p, x0, y0),
      panel(viz::flow_to_rgb(fc), scale, "flow (mean " + fmt("%.1f", pick->mean_flow_px) + " px)", &p, x0, y0),
      panel(viz::blur_field_rgb(bc, blur_len, true, 12), scale,
            "blur (mean " + fmt("%.1f", pick->mean_blur_px) + " px)", &p, x0, y0),
      panel(mask, scale, "pixel tests (phi = " + fmt("%.0f", a.method.max_angle_deg) + " deg)", &p, x0, y0,
            {"green: valid", "dark/light grey: |f| <= 1 / |K| <= " + fmt("%.2f", a.method.min_blur_px),
             "red: |K| > |f|", "orange: angle > phi", "blue: border margin"}),
      // The blur key at its own size: scaled with the close-ups it would be
      // wider than the field it explains.
      panel(viz::blur_key_rgb(blur_len, 150), 1, "blur key", nullptr, 0, 0)};
  io::save_rgb(io::rgb_from_mat(hconcat_padded(parts)), (dir / "patch_fields.png").string());
}

// One frame pair's record, as every verdict's JSON carries it.
json frame_json(const est::FrameRecord& r) {
  json e;
  e["frame"] = r.frame;
  e["alpha_patch"] = r.alpha ? json(*r.alpha) : json();
  e["alpha_sd"] = r.alpha_sd;
  e["reason"] = r.alpha ? json() : json(r.reason);
  e["patch"] = r.patches.empty() ? json() : json{{"x", r.patches[0].x}, {"y", r.patches[0].y}, {"size", r.patches[0].size}};
  e["valid_in_patch"] = r.patch_valid;
  e["valid_in_frame"] = r.valid_pixels;
  e["mean_flow_px"] = r.mean_flow_px;
  e["mean_blur_px"] = r.mean_blur_px;
  e["measured_pixels"] = r.measured_pixels;
  e["motion_q90_px"] = r.motion_q90_px;
  e["border_px"] = r.border_px;
  e["anisotropy"] = r.evidence.probes == 0 ? json()
                                           : json{{"probes", r.evidence.probes},
                                                  {"along_median_px", r.evidence.along_median_px},
                                                  {"across_median_px", r.evidence.across_median_px},
                                                  {"anisotropy_median_px", r.evidence.anisotropy_median_px}};
  e["motion_check"] = r.evidence.motion_points == 0 ? json()
                                                    : json{{"points", r.evidence.motion_points},
                                                           {"directional", r.evidence.directional_points},
                                                           {"unexplained", r.evidence.unexplained_points},
                                                           {"directional_blur_px", r.evidence.directional_blur_px},
                                                           {"flow_at_blur_px", r.evidence.directional_flow_px},
                                                           {"disagrees", r.motion_disagrees}};
  return e;
}

// What estimate and tamper share: the options checked, the input opened,
// every selected pair measured. Outputs are checked by the caller first.
struct Measured {
  est::InputInfo info;
  std::string flow_w, blur_w;
  std::unique_ptr<models::OpticalFlowModel> flow_model;
  est::BlurSourceChoice blur;
  std::vector<est::FrameRecord> recs;
  std::vector<bool> still;  // per record, when asked for: no pixel of the pair moves (a repeated frame)
  est::Aggregate agg;
  std::optional<double> fps;
  std::string fps_source;
  json settings;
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
  a.method.whole_frame = a.aggregate == "frame";

  if (!(a.method.min_blur_px >= 0)) throw Error(ErrorKind::Usage, "--min-blur must be >= 0 px");
  if (!(a.method.min_anisotropy_px >= 0)) throw Error(ErrorKind::Usage, "--min-anisotropy must be >= 0 px");
  if (a.guided.across_probes < 0) throw Error(ErrorKind::Usage, "--across-probes must be >= 0");
  if (a.guided.motion_points < 0) throw Error(ErrorKind::Usage, "--motion-points must be >= 0");
  if (a.guided.stride < 1) throw Error(ErrorKind::Usage, "--sample-stride must be >= 1");
}

// `still_pairs`: also classify every pair as still or not (tamper's
// duplicated frames; a full pass over the flow that estimate does not need).
Measured measure(EstimateArgs& a, const char* what, bool still_pairs) {
  Measured out;
  est::InputInfo& info = out.info;
  auto src = est::open_input(a.input, &info, a.sel);
  out.flow_w = a.weights.empty() ? io::find_default_weights(models::ModelKind::OpticalFlow, a.raft) : a.weights;
  out.flow_model = models::load_flow_model(out.flow_w, a.flow.to_flow_options());
  if (a.blur_oracle) {
    out.blur = est::oracle_blur_source(a.blur_source, a.input, a.sel);  // no file is read
  } else {
    out.blur = est::open_blur_source(a.blur_source, a.blur_weights, a.guided);
  }
  est::BlurSourceChoice& blur = out.blur;
  out.blur_w = blur.weights;
  est::BlurSource* blur_source = blur.source.get();
  a.blur_source = blur.kind;
  const bool guided = blur.kind == "flow-guided";
  a.method.short_blur_rule = guided;
  a.method.disagreement_rule = guided;
  est::apply_border_option(a.border, blur.kind, a.method);
  if (!guided) a.method.min_anisotropy_px = 0;

  const int sample_stride = est::effective_stride(info.width, info.height, a.guided);
  if (guided) {
    a.method.pixels_per_sample = sample_stride * sample_stride;
    a.method.length_bias_px = kFlowGuidedLengthBiasPx;
  }
  est::Progress progress(!a.common.quiet, info.expected_pairs, what);
  est::run_pairs(*src, a.sel, *out.flow_model, *blur_source, progress, [&](est::PairFields&& p) {
    nn::ScopedStage st("estimator");
    out.recs.push_back(est::estimate_frame(p.flow, p.blur, a.method, int(p.frame), p.evidence));
    if (still_pairs) out.still.push_back(still_pair(p.flow));
  });
  out.agg = est::aggregate(out.recs, a.method);
  std::optional<double>& fps = out.fps;
  std::string& fps_source = out.fps_source;
  if (a.fps > 0) {
    fps = a.fps;
    fps_source = "--fps";
  } else if (info.fps) {
    fps = info.fps;
    fps_source = "container";
  }
  out.settings = {{"blur", a.blur_source},          {"blur_oracle", a.blur_oracle}, {"patch", a.method.patch},
                         {"max_angle_deg", a.method.max_angle_deg}, {"patches", a.method.patches},
                         {"ratio", a.ratio},               {"aggregate", a.aggregate},
                         {"min_blur_px", a.method.min_blur_px}, {"sample_stride", guided ? json(sample_stride) : json()},
                         {"border", a.border},             {"border_px", a.method.border_px},
                         {"border_from_flow", a.method.border_from_flow},
                         {"min_anisotropy_px", a.method.min_anisotropy_px},
                         {"across_probes", guided ? json(a.guided.across_probes) : json()},
                         {"motion_points", guided ? json(a.guided.motion_points) : json()},
                         {"iters", a.flow.iters},          {"raft", a.raft},
                         {"corr", a.flow.corr},            {"corr_budget_mib", a.flow.corr_budget_mib},
                         {"start", a.sel.start},           {"stride", a.sel.stride},
                         {"max_frames", a.sel.max_pairs}};
  return out;
}

void run_estimate(EstimateArgs& a) {
  apply_common_options(a.common);
  check_method_options(a);
  if (!a.json_out.empty()) io::check_output_file(a.json_out);
  if (!a.csv_out.empty()) io::check_output_file(a.csv_out);
  if (!a.viz_dir.empty()) io::check_output_folder(a.viz_dir);
  Measured run = measure(a, "estimate", false);
  const est::InputInfo& info = run.info;
  const std::vector<est::FrameRecord>& recs = run.recs;
  const est::Aggregate& agg = run.agg;
  const std::optional<double>& fps = run.fps;
  const std::string& fps_source = run.fps_source;
  const json& settings = run.settings;
  const std::string& flow_w = run.flow_w;
  const std::string& blur_w = run.blur_w;
  auto& flow_model = run.flow_model;
  est::BlurSource* blur_source = run.blur.source.get();
  auto verdict_json = [&](const std::string& verdict) {
    json j;
    j["verdict"] = verdict;
    j["alpha"] = json();
    j["frames_used"] = agg.frames_used;
    j["frames_skipped"] = agg.frames_skipped;
    j["frames_short_blur"] = agg.frames_short_blur;
    j["frames_unresolved"] = agg.frames_unresolved;
    j["frames_disagree"] = agg.frames_disagree;
    j["fps"] = fps ? json(*fps) : json();
    j["settings"] = settings;
    j["input"] = {{"path", a.input}, {"width", info.width}, {"height", info.height}};
    json fr = json::array();
    for (const auto& r : recs) fr.push_back(frame_json(r));
    j["frames"] = fr;
    return j;
  };
  if (agg.motion_disagrees) {
    std::vector<double> blur_px, flow_px, share;
    for (const auto& r : recs)
      if (r.motion_disagrees) {
        blur_px.push_back(r.evidence.directional_blur_px);
        flow_px.push_back(r.evidence.directional_flow_px);
        share.push_back(double(r.evidence.unexplained_points) / r.evidence.motion_points);
      }
    const double blur_med = *est::median(blur_px), flow_med = *est::median(flow_px);
    std::cout << "verdict                    blur and motion disagree (stabilised or edited footage?): cannot tell alpha\n";
    std::cout << "why                        in " << agg.frames_disagree << " of " << recs.size() << " frame pairs "
              << fmt("%.0f", 100 * *est::median(share)) << "% of the textured points (median) show "
              << fmt("%.1f", blur_med) << " px of directional blur where the flow is " << fmt("%.1f", flow_med)
              << " px or points another way; the method needs the flow to be the motion during the exposure\n";
    if (!a.json_out.empty()) {
      json j = verdict_json("blur_motion_disagree");
      j["directional_blur_px"] = blur_med;
      j["flow_at_blur_px"] = flow_med;
      j["unexplained_share"] = *est::median(share);
      io::write_json(a.json_out, j);
    }
    throw Error(ErrorKind::Inconsistent, "blur and motion disagree in " + std::to_string(agg.frames_disagree) + " of " +
                                             std::to_string(recs.size()) + " frame pairs (" + fmt("%.1f", blur_med) +
                                             " px of blur, " + fmt("%.1f", flow_med) +
                                             " px of flow): stabilised or edited footage? no alpha");
  }
  if (agg.insufficient_blur) {
    // A verdict, not a failure to run: it is reported (and written) in full,
    // then the run exits with NoEstimate's code.
    const std::string bound = fmt("%.4f", agg.alpha_upper_bound);
    // alpha <= 1 whatever the footage: a bound at or above 1 says nothing.
    const bool informative = agg.alpha_upper_bound < 1;
    std::cout << "verdict                    insufficient blur: cannot tell alpha\n";
    if (informative)
      std::cout << "upper bound                alpha < " << bound << "   (shutter angle < "
                << fmt("%.1f", 360 * agg.alpha_upper_bound) << " deg"
                << (fps ? ", exposure < " + exposure_str(agg.alpha_upper_bound / *fps) : std::string()) << ")\n";
    else
      std::cout << "upper bound                none: alpha < " << bound
                << " holds for any footage (alpha <= 1); the motion is too small for the blur to tell anything\n";
    std::cout << "why                        at " << fmt("%.1f", agg.motion_px) << " px of motion per frame the blur reads "
              << "below " << fmt("%.2f", agg.cutoff_px) << " px";
    if (agg.frames_unresolved > 0)
      std::cout << ", or no longer along the flow than across it (the image's own softness),";
    std::cout << " in " << agg.frames_short_blur << " of " << recs.size() << " frame pairs; blur under "
              << fmt("%.2f", agg.cutoff_px + agg.length_margin_px) << " px at that motion means alpha < " << bound
              << "\n";
    if (!a.json_out.empty()) {
      json j = verdict_json("insufficient_blur");
      j["alpha_upper_bound"] = agg.alpha_upper_bound;
      j["bound_informative"] = informative;
      j["shutter_angle_upper_bound_deg"] = 360 * agg.alpha_upper_bound;
      j["exposure_upper_bound_s"] = fps ? json(agg.alpha_upper_bound / *fps) : json();
      j["motion_px"] = agg.motion_px;
      j["cutoff_px"] = agg.cutoff_px;
      j["length_margin_px"] = agg.length_margin_px;
      io::write_json(a.json_out, j);
    }
    throw Error(ErrorKind::NoEstimate,
                informative ? "insufficient blur: alpha < " + bound + " (motion " + fmt("%.1f", agg.motion_px) +
                                  " px per frame, blur below " + fmt("%.2f", agg.cutoff_px + agg.length_margin_px) +
                                  " px)"
                            : "insufficient blur: too little motion (" + fmt("%.1f", agg.motion_px) +
                                  " px per frame) to bound alpha below 1");
  }
  if (!agg.alpha) {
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
    std::cout << "verdict                    no estimate: cannot tell alpha\n";
    std::cout << "why                        no frame pair had a valid pixel (" << skip_summary(recs) << "); " << hint
              << "\n";
    if (!a.json_out.empty()) {
      json j = verdict_json(still ? "too_little_motion" : "no_valid_pixel");
      j["reason"] = hint;
      io::write_json(a.json_out, j);
    }
    throw Error(ErrorKind::NoEstimate, "no estimate: none of the " + std::to_string(recs.size()) +
                                           " frame pairs had a valid pixel (excluded: " + skip_summary(recs) + "); " +
                                           hint);
  }

  const double al = *agg.alpha;
  std::cout << "alpha (exposure fraction)  " << fmt("%.4f", al) << "   95% interval " << fmt("%.4f", agg.interval.lo)
            << " - " << fmt("%.4f", agg.interval.hi) << "\n";
  std::cout << "shutter angle              " << fmt("%.1f", 360 * al) << " deg   (" << fmt("%.1f", 360 * agg.interval.lo)
            << " - " << fmt("%.1f", 360 * agg.interval.hi) << ")\n";
  if (fps)
    std::cout << "exposure time              " << exposure_str(al / *fps) << " at " << fmt("%.3f", *fps) << " fps ("
              << fps_source << ")\n";
  else
    std::cout << "exposure time              unknown: the input has no frame rate; pass --fps F\n";
  std::cout << "frame pairs                " << agg.frames_used << " used, " << agg.frames_skipped << " without estimate"
            << (agg.frames_skipped ? " (" + skip_summary(recs) + ")" : std::string()) << "\n";
  for (const auto& w : agg.warnings) std::cout << "warning: " << w << "\n";

  if (!a.json_out.empty()) {
    json j;
    j["alpha"] = al;
    j["shutter_angle_deg"] = 360 * al;
    j["fps"] = fps ? json(*fps) : json();
    j["fps_source"] = fps ? json(fps_source) : json();
    j["exposure_s"] = fps ? json(al / *fps) : json();
    j["interval"] = {{"level", 0.95},
                     {"method", a.method.length_bias_px > 0
                                    ? "bootstrap of the median over frames with each frame's statistical error and a "
                                      "clip-wide blur-length error of sd " + fmt("%.2f", a.method.length_bias_px) +
                                          " px, 2000 resamples, seed 12345"
                                    : "percentile bootstrap of the median over frames, 2000 resamples, seed 12345"},
                     {"alpha", {agg.interval.lo, agg.interval.hi}},
                     {"shutter_angle_deg", {360 * agg.interval.lo, 360 * agg.interval.hi}},
                     {"exposure_s", fps ? json{agg.interval.lo / *fps, agg.interval.hi / *fps} : json()}};
    j["frames_used"] = agg.frames_used;
    j["frames_skipped"] = agg.frames_skipped;
    j["warnings"] = agg.warnings;
    j["input"] = {{"path", a.input}, {"description", info.description}, {"width", info.width},
                  {"height", info.height}, {"announced_frames", info.announced_frames}};
    j["verdict"] = "estimate";
    j["settings"] = settings;
    j["weights"] = {{"flow", weight_identity(flow_w, flow_model->name())},
                    {"blur", weight_identity(blur_w, blur_source->name())}};
    json fr = json::array();
    for (const auto& r : recs) fr.push_back(frame_json(r));
    j["frames"] = fr;
    io::write_json(a.json_out, j);
  }
  if (!a.csv_out.empty()) {
    io::write_atomically(a.csv_out, [&](const std::string& tmp) {
      std::ofstream f(tmp);
      f << "frame,alpha_patch,shutter_angle_deg,patch_x,patch_y,patch_size,valid_in_patch,valid_in_frame,"
           "mean_flow_px,mean_blur_px,reason\n";
      for (const auto& r : recs) {
        f << r.frame << ",";
        if (r.alpha) f << fmt("%.6f", *r.alpha) << "," << fmt("%.3f", 360 * *r.alpha);
        else f << ",";
        if (!r.patches.empty()) f << "," << r.patches[0].x << "," << r.patches[0].y << "," << r.patches[0].size;
        else f << ",,,";
        f << "," << r.patch_valid << "," << r.valid_pixels << "," << fmt("%.4f", r.mean_flow_px) << ","
          << fmt("%.4f", r.mean_blur_px) << ",\"" << r.reason << "\"\n";
      }
      if (!f) throw Error(ErrorKind::OutputFailed, "cannot write " + a.csv_out);
    });
  }
  if (!a.viz_dir.empty()) write_viz(a, recs, agg, *flow_model, *blur_source);
  finish_common_options(a.common);
}

// `shutterscope tamper INPUT`: the per-frame alpha track, segmented and
// compared with a reference (estimator/method/tamper.h).
struct TamperArgs {
  EstimateArgs m;
  std::string plot, track_json;
  double expected_alpha = 0, exposure_s = 0;
  est::TamperParams params;
};

// The per-pair track tamper segments, with what its report repeats.
struct TrackInput {
  std::vector<est::TrackPoint> track;
  json frames;  // the per-pair records (frame_json, plus "still")
  std::optional<double> fps;
  std::string fps_source;
  json settings, input;
};

TrackInput measured_track(EstimateArgs& a) {
  Measured run = measure(a, "tamper", true);
  TrackInput in;
  in.frames = json::array();
  for (size_t i = 0; i < run.recs.size(); ++i) {
    const est::FrameRecord& r = run.recs[i];
    est::TrackPoint q;
    q.frame = r.frame;
    q.alpha = r.alpha;
    q.sd = r.alpha_sd;
    q.still = run.still[i];
    q.disagrees = r.motion_disagrees;
    q.blur_exceeds_motion = est::blur_exceeds_motion(r);
    in.track.push_back(q);
    json e = frame_json(r);
    e["blur_exceeds_motion"] = q.blur_exceeds_motion;
    e["still"] = bool(run.still[i]);
    in.frames.push_back(e);
  }
  in.fps = run.fps;
  in.fps_source = run.fps_source;
  in.settings = run.settings;
  in.input = {{"path", a.input}, {"width", run.info.width}, {"height", run.info.height}};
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
    in.frames = j.at("frames");
    for (const auto& e : in.frames) {
      est::TrackPoint q;
      q.frame = e.at("frame").get<int>();
      if (!e.at("alpha_patch").is_null()) q.alpha = e.at("alpha_patch").get<double>();
      q.sd = e.value("alpha_sd", 0.0);
      q.still = e.value("still", false);
      q.blur_exceeds_motion = e.value("blur_exceeds_motion", false);
      const json& mc = e.contains("motion_check") ? e.at("motion_check") : json();
      q.disagrees = mc.is_object() && mc.value("disagrees", false);
      in.track.push_back(q);
    }
    if (j.contains("fps") && j.at("fps").is_number()) in.fps = j.at("fps").get<double>(), in.fps_source = "--track file";
    in.settings = j.value("settings", json());
    in.input = j.value("input", json());
  } catch (const json::exception& e) {
    throw Error(ErrorKind::BadInput, path + " is not a tamper or estimate JSON with per-pair records: " + e.what());
  }
  if (fps_option > 0) in.fps = fps_option, in.fps_source = "--fps";
  return in;
}

void run_tamper(TamperArgs& t) {
  EstimateArgs& a = t.m;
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
  if (!t.plot.empty()) io::check_output_file(t.plot);
  // The per-pair track: measured now, or read back from an earlier --json.
  TrackInput run = t.track_json.empty() ? measured_track(a) : loaded_track(t.track_json, a.fps);
  std::optional<double> expected;
  std::string expected_source;
  if (t.expected_alpha > 0) {
    expected = t.expected_alpha;
    expected_source = "--expected-alpha";
  } else if (t.exposure_s > 0) {
    if (!run.fps) throw Error(ErrorKind::Usage, "--exposure needs a frame rate: the input has none; pass --fps F");
    expected = t.exposure_s * *run.fps;
    expected_source = "--exposure x " + run.fps_source + " fps";
    if (*expected > 1)
      throw Error(ErrorKind::Usage, "--exposure " + fmt("%g", t.exposure_s) + " s at " + fmt("%.3f", *run.fps) +
                                        " fps is alpha " + fmt("%.3f", *expected) + " > 1: not a possible exposure");
  }
  const std::vector<est::TrackPoint>& track = run.track;
  const est::TamperReport rep = est::analyse_track(track, t.params, expected);
  const char* verdict = !rep.decided ? "cannot_decide" : rep.suspicious ? "suspicious" : "clean";
  std::cout << "verdict                    "
            << (!rep.decided ? "cannot decide" : rep.suspicious ? "SUSPICIOUS: exposure fraction not consistent" : "clean")
            << "\n";
  std::cout << "why                        " << rep.why << "\n";
  if (rep.reference_alpha)
    std::cout << "reference alpha            " << fmt("%.4f", *rep.reference_alpha) << " ("
              << (expected ? expected_source : rep.reference_source) << ")\n";
  for (const auto& s : rep.segments) {
    std::cout << "  frames " << s.first << "-" << s.last << ": " << est::segment_kind_name(s.kind);
    if (s.kind == est::SegmentKind::Deletion) std::cout << " (k = " << s.factor << ")";
    std::cout << (s.alpha ? ", alpha " + fmt("%.4f", *s.alpha) + " (" + fmt("%.4f", s.interval.lo) + " - " +
                                fmt("%.4f", s.interval.hi) + ")"
                          : std::string())
              << ", " << s.estimates << " of " << s.points << " pairs estimated: " << s.why << "\n";
  }
  if (!a.json_out.empty()) {
    json j;
    j["verdict"] = verdict;
    j["why"] = rep.why;
    j["reference_alpha"] = rep.reference_alpha ? json(*rep.reference_alpha) : json();
    j["reference_source"] = expected ? json(expected_source) : json(rep.reference_source);
    j["noise_log_alpha"] = rep.noise_log;
    json segs = json::array();
    for (const auto& s : rep.segments)
      segs.push_back({{"first_frame", s.first},
                      {"last_frame", s.last},
                      {"pairs", s.points},
                      {"estimates", s.estimates},
                      {"kind", est::segment_kind_name(s.kind)},
                      {"factor", s.factor},
                      {"alpha", s.alpha ? json(*s.alpha) : json()},
                      {"interval", s.alpha ? json{s.interval.lo, s.interval.hi} : json()},
                      {"ratio", s.alpha ? json(s.ratio) : json()},
                      {"score", s.score},
                      {"why", s.why}});
    j["segments"] = segs;
    j["frames"] = run.frames;
    j["fps"] = run.fps ? json(*run.fps) : json();
    j["settings"] = run.settings;
    j["tamper_settings"] = {{"threshold", t.params.threshold}, {"min_points", t.params.min_points},
                            {"track", t.track_json.empty() ? json() : json(t.track_json)}};
    j["input"] = run.input;
    io::write_json(a.json_out, j);
  }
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
    const ss::RgbImage img =
        viz::timeline_chart(frames, values, std::string("tamper: ") + verdict, "alpha per frame pair",
                            rep.reference_alpha, std::nullopt, spans, "reference");
    io::save_rgb(img, t.plot);
  }
  finish_common_options(a.common);
  if (!rep.decided) throw Error(ErrorKind::NoEstimate, rep.why);
  if (rep.suspicious) throw Error(ErrorKind::Suspicious, "suspicious: " + rep.why);
}

// The measuring options estimate and tamper share (all but the input and the outputs).
void add_measure_options(CLI::App* c, EstimateArgs* a) {
  c->add_option("--fps", a->fps, "Frame rate (overrides the container's; needed for image folders)");
  c->add_option("--patch", a->method.patch, "Patch side D, px")->capture_default_str();
  c->add_option("--max-angle", a->method.max_angle_deg, "Largest angle between flow and blur, degrees (phi)")
      ->capture_default_str();
  c->add_option("--patches", a->method.patches, "Pool the best N non-overlapping patches (1: the paper)")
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
  c->add_option("--min-blur", a->method.min_blur_px, "Pixels need blur longer than this, px (the paper: 1)")
      ->capture_default_str();
  c->add_option("--aggregate", a->aggregate,
                "Per frame: patch (the paper's best DxD patch) or frame (median |K|/|f| over every valid pixel)")
      ->check(CLI::IsMember({"patch", "frame"}))
      ->capture_default_str();
  c->add_option("--border", a->border, est::kBorderOptionHelp)->capture_default_str();
  c->add_option("--min-anisotropy", a->method.min_anisotropy_px, est::kMinAnisotropyOptionHelp)->capture_default_str();
  c->add_option("--across-probes", a->guided.across_probes, est::kAcrossProbesOptionHelp)->capture_default_str();
  c->add_option("--motion-points", a->guided.motion_points, est::kMotionPointsOptionHelp)->capture_default_str();
  c->add_option("--sample-stride", a->guided.stride, "Flow-guided: px between length samples (at least)")
      ->capture_default_str();
  c->add_option("--max-samples", a->guided.max_samples,
                "Flow-guided: at most this many samples per frame (the stride grows to fit; 0: no limit)")
      ->capture_default_str();
  c->add_option("--start", a->sel.start, "First frame")->check(CLI::NonNegativeNumber);
  c->add_option("--stride", a->sel.stride, "Estimate every S-th pair (each pair is still two consecutive frames)")
      ->check(CLI::PositiveNumber);
  c->add_option("--max-frames", a->sel.max_pairs, "Estimate at most N frame pairs (0: all)")->check(CLI::NonNegativeNumber);
  c->add_flag("--quiet", a->common.quiet, "No progress on stderr");
  add_common_options(c, a->common);
}

SubcommandRegistrar reg(30, [](CLI::App& app) {
  auto a = std::make_shared<EstimateArgs>();
  a->method.min_anisotropy_px = est::kFlowGuidedMinAnisotropyPx;  // the flow-guided default (off for paper)
  CLI::App* c = app.add_subcommand("estimate", "Measure the shutter angle (exposure fraction) of a video or image folder");
  c->add_option("INPUT", a->input, "Video file, or a folder of frames (sorted by name)")->required();
  c->add_option("--json", a->json_out, "Write the result and per-frame records as JSON");
  c->add_option("--csv", a->csv_out, "Write the per-frame table as CSV");
  c->add_option("--viz", a->viz_dir, "Write pictures (patch, fields, histogram, box plot, timeline) into DIR");
  add_measure_options(c, a.get());
  c->callback([a]() { run_estimate(*a); });
});

SubcommandRegistrar reg_tamper(35, [](CLI::App& app) {
  auto t = std::make_shared<TamperArgs>();
  t->m.method.min_anisotropy_px = est::kFlowGuidedMinAnisotropyPx;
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
  c->add_option("--expected-alpha", t->expected_alpha,
                "The reference alpha (e.g. from the camera's settings); default: the clip's majority segment");
  c->add_option("--exposure", t->exposure_s,
                "The reference as an exposure time in seconds (alpha = exposure x fps, fps from the container or --fps)");
  c->add_option("--threshold", t->params.threshold,
                "A change point needs the two sides' median log alpha to differ by this many standard errors")
      ->capture_default_str();
  c->add_option("--min-points", t->params.min_points, "Estimated pairs a segment needs on each side of a change")
      ->capture_default_str();
  add_measure_options(c, &t->m);
  c->callback([t]() { run_tamper(*t); });
});


}  // namespace
}  // namespace ss::cli
