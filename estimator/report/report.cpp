#include "estimator/report/report.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "estimator/input/io.h"
#include "estimator/report/format.h"
#include "estimator/synth/oracle.h"
#include "nn/weights.h"

namespace ss::report {

namespace {
std::string fmt(const char* f, double v) { return est::format_number(f, v); }
json or_null(const std::optional<double>& v) { return v ? json(*v) : json(); }
}  // namespace

std::string csv_text(const CsvTable& t) {
  std::string s;
  auto line = [&](const std::vector<std::string>& fields) {
    for (size_t i = 0; i < fields.size(); ++i) s += (i ? "," : "") + fields[i];
    s += "\n";
  };
  line(t.header);
  for (const auto& r : t.rows) line(r);
  return s;
}

void write_report(const Report& r, const std::string& json_path, const std::string& csv_path) {
  if (!json_path.empty() && !r.doc.is_null()) io::write_json(json_path, r.doc);
  if (!csv_path.empty() && !r.table.header.empty())
    io::write_stream_atomically(csv_path, [&](std::ostream& f) { f << csv_text(r.table); });
}

// The file was loaded and validated before any compute, so reading its
// attributes again cannot fail on a real file.
json weight_identity(const std::string& path, const std::string& role) {
  json j;
  j["role"] = role;
  if (path == est::kOracleWeights) {
    j["path"] = json();
    j["model"] = path;
    return j;
  }
  j["path"] = std::filesystem::absolute(path).string();
  const auto a = nn::WeightStore::read_attrs(path);
  for (const char* k : {"model", "variant", "source_sha256", "converter_version"}) {
    auto it = a.find(k);
    j[k] = it == a.end() ? json() : json(it->second);
  }
  return j;
}

json frame_json(const est::FrameRecord& r) {
  json e;
  e["frame"] = r.frame;
  e["alpha_patch"] = or_null(r.alpha);
  e["alpha_sd"] = r.alpha_sd;
  e["reason"] = r.alpha ? json() : json(r.reason);
  e["patch"] = r.patches.empty() ? json() : json{{"x", r.patches[0].x}, {"y", r.patches[0].y}, {"size", r.patches[0].size}, {"height", r.patches[0].rows()}};
  e["valid_in_patch"] = r.patch_valid;
  e["valid_in_frame"] = r.valid_pixels;
  e["mean_flow_px"] = r.mean_flow_px;
  e["mean_blur_px"] = r.mean_blur_px;
  e["measured_pixels"] = r.measured_pixels;
  e["motion_q90_px"] = r.motion_q90_px;
  e["border_px"] = r.border.widest();
  e["border"] = {{"left", r.border.left}, {"top", r.border.top}, {"right", r.border.right}, {"bottom", r.border.bottom}};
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

namespace {
json frames_json(const std::vector<est::FrameRecord>& records) {
  json fr = json::array();
  for (const auto& r : records) fr.push_back(frame_json(r));
  return fr;
}
}  // namespace

CsvTable frames_table(const std::vector<est::FrameRecord>& records) {
  CsvTable t;
  t.header = {"frame",         "alpha_patch",    "shutter_angle_deg", "patch_x",      "patch_y",     "patch_size",
              "valid_in_patch", "valid_in_frame", "mean_flow_px",      "mean_blur_px", "reason"};
  for (const auto& r : records) {
    std::vector<std::string> row{std::to_string(r.frame)};
    row.push_back(r.alpha ? fmt("%.6f", *r.alpha) : "");
    row.push_back(r.alpha ? fmt("%.3f", 360 * *r.alpha) : "");
    if (r.patches.empty())
      row.insert(row.end(), 3, "");  // patch_x, patch_y, patch_size
    else
      for (int v : {r.patches[0].x, r.patches[0].y, r.patches[0].size}) row.push_back(std::to_string(v));
    row.push_back(std::to_string(r.patch_valid));
    row.push_back(std::to_string(r.valid_pixels));
    row.push_back(fmt("%.4f", r.mean_flow_px));
    row.push_back(fmt("%.4f", r.mean_blur_px));
    row.push_back("\"" + r.reason + "\"");
    t.rows.push_back(std::move(row));
  }
  return t;
}

std::optional<CameraRecord> camera_record(const std::string& input, std::optional<double> fps) {
  CameraRecord c;
  try {
    const auto frames = est::read_recorded_exposure(input);
    if (!frames) return std::nullopt;
    c.summary = est::summarise_exposure(*frames, fps);
  } catch (const Error& e) {
    c.unreadable = e.what();
  }
  return c;
}

json camera_record_json(const CameraRecord& c) {
  if (!c.summary) return {{"source", "GPMF SHUT"}, {"error", c.unreadable}};
  const est::ExposureSummary& s = *c.summary;
  return {{"exposure_s", s.median_s}, {"exposure_min_s", s.min_s}, {"exposure_max_s", s.max_s},
          {"frames", s.frames},       {"alpha", or_null(s.alpha)}, {"source", s.source}};
}

std::string camera_record_text(const std::optional<CameraRecord>& c) {
  if (!c) return "";
  const std::string label = "camera recorded exposure   ";
  if (!c->summary) return label + "unreadable: " + c->unreadable + "\n";
  const est::ExposureSummary& s = *c->summary;
  const std::string spread = s.max_s > s.min_s ? " median, " + fmt("%.2f", 1000 * s.min_s) + " - " +
                                                     fmt("%.2f", 1000 * s.max_s) + " ms"
                                               : "";
  return label + "1/" + fmt("%.0f", 1 / s.median_s) + " s (" + fmt("%.2f", 1000 * s.median_s) + " ms" + spread +
         ", " + std::to_string(s.frames) + " frames), " +
         (s.alpha ? "alpha " + fmt("%.4f", *s.alpha) : std::string("alpha unknown (no frame rate)")) + " (" +
         s.source + ")\n";
}

static json input_json(const ClipRun& run) {
  return {{"path", run.input},
          {"description", run.info.description},
          {"width", run.info.width},
          {"height", run.info.height},
          {"announced_frames", run.info.announced_frames},
          {"container_fps", or_null(run.info.fps)},
          {"rotation_metadata_deg", run.info.rotation_metadata_deg}};
}

static json timing_json(const est::FrameTiming& t) {
  if (t.pairs_timed == 0) return {{"source", json()}, {"pairs_timed", 0}, {"constant", json()}};
  return {{"source", "container timestamps"},
          {"pairs_timed", t.pairs_timed},
          {"interval_ms", {{"min", t.min_ms}, {"median", t.median_ms}, {"max", t.max_ms}}},
          {"tolerance", est::kIntervalTolerance},
          {"constant", !t.variable},
          {"first_variable_pair", t.variable ? json{t.first_off_ref, t.first_off_frame} : json()}};
}

Report estimate_report(const ClipRun& run) {
  const est::Aggregate& agg = run.aggregate;
  const double al = *agg.alpha;
  const std::optional<double>& fps = run.fps;
  Report r;
  json& j = r.doc;
  j["alpha"] = al;
  j["shutter_angle_deg"] = 360 * al;
  j["fps"] = or_null(fps);
  j["fps_source"] = fps ? json(run.fps_source) : json();
  j["exposure_s"] = fps ? json(al / *fps) : json();
  j["interval"] = {{"level", 0.95},
                   {"method", run.length_bias_px > 0
                                  ? "bootstrap of the median over frames with each frame's statistical error and a "
                                    "clip-wide blur-length error of sd " + fmt("%.2f", run.length_bias_px) +
                                        " px, 2000 resamples, seed 12345"
                                  : "percentile bootstrap of the median over frames, 2000 resamples, seed 12345"},
                   {"alpha", {agg.interval.lo, agg.interval.hi}},
                   {"shutter_angle_deg", {360 * agg.interval.lo, 360 * agg.interval.hi}},
                   {"exposure_s", fps ? json{agg.interval.lo / *fps, agg.interval.hi / *fps} : json()}};
  j["frames_used"] = agg.frames_used;
  j["frames_skipped"] = agg.frames_skipped;
  j["warnings"] = agg.warnings;
  j["input"] = input_json(run);
  j["frame_timing"] = timing_json(run.timing);
  j["verdict"] = "estimate";
  j["settings"] = run.settings;
  j["weights"] = run.weights;
  j["frames"] = frames_json(run.records);
  if (run.camera) j["camera_recorded"] = camera_record_json(*run.camera);
  r.table = frames_table(run.records);
  return r;
}

Report verdict_report(const ClipRun& run, const std::string& verdict) {
  const est::Aggregate& agg = run.aggregate;
  Report r;
  json& j = r.doc;
  j["verdict"] = verdict;
  j["alpha"] = json();
  j["frames_used"] = agg.frames_used;
  j["frames_skipped"] = agg.frames_skipped;
  j["frames_short_blur"] = agg.frames_short_blur;
  j["frames_unresolved"] = agg.frames_unresolved;
  j["frames_disagree"] = agg.frames_disagree;
  j["fps"] = or_null(run.fps);
  j["fps_source"] = run.fps ? json(run.fps_source) : json();
  j["settings"] = run.settings;
  j["input"] = input_json(run);
  j["frame_timing"] = timing_json(run.timing);
  j["frames"] = frames_json(run.records);
  if (run.camera) j["camera_recorded"] = camera_record_json(*run.camera);
  return r;
}

const char* tamper_verdict(const est::TamperReport& rep) {
  return !rep.decided ? "cannot_decide" : rep.suspicious ? "suspicious" : "clean";
}

Report tamper_report(const TamperRun& run, const est::TamperReport& rep, const est::TamperParams& params,
                     const std::string& reference_source) {
  Report r;
  json& j = r.doc;
  j["verdict"] = tamper_verdict(rep);
  j["why"] = rep.why;
  j["reference_alpha"] = or_null(rep.reference_alpha);
  j["reference_source"] = reference_source;
  j["noise_log_alpha"] = rep.noise_log;
  j["reference_motion_px"] = or_null(rep.reference_motion_px);
  json segs = json::array();
  for (const auto& s : rep.segments)
    segs.push_back({{"first_frame", s.first},
                    {"last_frame", s.last},
                    {"pairs", s.points},
                    {"estimates", s.estimates},
                    {"kind", est::segment_kind_name(s.kind)},
                    {"factor", s.factor},
                    {"alpha", or_null(s.alpha)},
                    {"interval", s.alpha ? json{s.interval.lo, s.interval.hi} : json()},
                    {"ratio", s.alpha ? json(s.ratio) : json()},
                    {"motion_px", s.flow_px > 0 ? json(s.flow_px) : json()},
                    {"score", s.score},
                    {"why", s.why}});
  j["segments"] = segs;
  j["frames"] = run.frames;
  j["fps"] = or_null(run.fps);
  j["settings"] = run.settings;
  j["tamper_settings"] = {{"threshold", params.threshold},
                          {"min_points", params.min_points},
                          {"motion_witness", params.use_motion},
                          {"track", run.track_json.empty() ? json() : json(run.track_json)}};
  j["input"] = run.input;
  return r;
}

CsvTable mae_table(const est::Table& t) {
  CsvTable c;
  c.header = {"config"};
  for (const auto& s : t.subsets) c.header.push_back(s);
  for (const char* h : {"avg", "clips", "no_estimate"}) c.header.push_back(h);
  for (size_t i = 0; i < t.rows.size(); ++i) {
    std::vector<std::string> row{t.rows[i]};
    for (const auto& v : t.mae[i]) row.push_back(v ? fmt("%.6f", *v) : "");
    row.push_back(std::to_string(t.clips[i].back()));
    row.push_back(std::to_string(t.failed[i].back()));
    c.rows.push_back(std::move(row));
  }
  return c;
}

Report eval_report(const json& clips, const std::string& flow_weights, const std::string& blur_weights, int iters,
                   const std::string& corr, const est::Table& grid, const est::Table* variants) {
  Report r;
  r.doc = json{{"clips", clips}, {"weights", {{"flow", flow_weights}, {"blur", blur_weights}}}, {"iters", iters},
               {"corr", corr}};
  r.table = mae_table(grid);
  if (variants)
    for (auto& row : mae_table(*variants).rows) r.table.rows.push_back(std::move(row));
  return r;
}

}  // namespace ss::report
