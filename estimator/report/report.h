// The reports of the commands that measure: `estimate` and `tamper` (one
// clip) and `eval` (a dataset). One Report type and one writer serve all
// three: a command fills a Report with the builders below and calls
// write_report, so how a frame pair, a weight file, a verdict or a table is
// written is said once, here, and the CLI only parses, calls and prints.
//
// The JSON documents are nlohmann objects (keys sorted on output); the CSV
// tables hold text fields as the builders formatted them.
#pragma once
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "estimator/eval/evaluation.h"
#include "estimator/input/gpmf.h"
#include "estimator/method/method.h"
#include "estimator/method/pipeline.h"
#include "estimator/method/tamper.h"

namespace ss::report {

using nlohmann::json;

// A CSV file: a header line and rows of fields written as given, comma-separated.
struct CsvTable {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
};
std::string csv_text(const CsvTable& t);

// What a command writes: a JSON document and, where the command has one, a
// table. Empty parts are not written.
struct Report {
  json doc;        // null: no JSON
  CsvTable table;  // no header: no CSV
};

// Writes the JSON to json_path and the table to csv_path, each atomically;
// an empty path skips that output.
void write_report(const Report& r, const std::string& json_path, const std::string& csv_path);

// What the input file itself recorded of the exposure (est::read_recorded_exposure),
// reported beside the estimate. A record that cannot be read (a corrupt GPMF
// track) is reported as such, not fatal: the pixels can still be measured.
struct CameraRecord {
  std::optional<est::ExposureSummary> summary;
  std::string unreadable;  // the reader's error, when there is no summary
};
// nullopt when the input records no exposure (a folder, a file without GPMF
// or without SHUT); alpha from `fps` (the estimate's).
std::optional<CameraRecord> camera_record(const std::string& input, std::optional<double> fps);
// estimate's "camera_recorded" object.
json camera_record_json(const CameraRecord& c);
// estimate's line for it ("" without a record).
std::string camera_record_text(const std::optional<CameraRecord>& c);

// One measured clip, as estimate and tamper report it: the input, the
// settings and weights the run used, and every selected pair's record.
struct ClipRun {
  std::string input;  // as given on the command line
  est::InputInfo info;
  std::vector<est::FrameRecord> records;
  est::Aggregate aggregate;
  std::optional<double> fps;  // --fps, else the container's
  std::string fps_source;     // "--fps" | "container" | "--track file"
  est::FrameTiming timing;    // the measured pairs' intervals (pairs_timed 0: no timestamps)
  json settings;              // the measuring options
  json weights;               // {"flow": weight_identity, "blur": weight_identity}
  double length_bias_px = 0;  // the interval's blur-length error (MethodParams::length_bias_px)
  std::optional<CameraRecord> camera;  // estimate: the file's own record, written when present
};

// What the report says of a weight file (path, model, variant, hashes), or
// of the blur oracle (est::kOracleWeights), which has no file.
json weight_identity(const std::string& path, const std::string& role);

// One frame pair's record, as every clip report carries it.
json frame_json(const est::FrameRecord& r);

// estimate's per-pair table (--csv).
CsvTable frames_table(const std::vector<est::FrameRecord>& records);

// estimate with an alpha: the value, its interval, the run, every pair.
Report estimate_report(const ClipRun& run);

// estimate without an alpha ("blur_motion_disagree", "insufficient_blur",
// "too_little_motion", "no_valid_pixel"): the verdict, the frame counts,
// the run and every pair; the caller adds the verdict's evidence to doc.
Report verdict_report(const ClipRun& run, const std::string& verdict);

// tamper: the verdict, the segments, the run's per-pair records.
struct TamperRun {
  json frames;  // per-pair records (frame_json plus "still" and "blur_exceeds_motion")
  std::optional<double> fps;
  json settings, input;
  std::string track_json;  // the --track file it was read from ("" when measured)
};
Report tamper_report(const TamperRun& run, const est::TamperReport& rep, const est::TamperParams& params,
                     const std::string& reference_source);
const char* tamper_verdict(const est::TamperReport& rep);  // "clean" | "suspicious" | "cannot_decide"

// eval's MAE table (one row per grid cell, one column per exposure subset).
CsvTable mae_table(const est::Table& t);
// eval: every clip's estimates per cell, the weights and the flow settings;
// the table is the paper's grid, then the variants' rows when measured.
Report eval_report(const json& clips, const std::string& flow_weights, const std::string& blur_weights, int iters,
                   const std::string& corr, const est::Table& grid, const est::Table* variants);

}  // namespace ss::report
