// Datasets with known exposure fraction, and the paper's Table 2: MAE of alpha
// per exposure subset over the (D, phi) grid.
//
// Clips a dataset folder may hold (found recursively):
//  * `shutterscope synth` output: a folder with ground_truth.json (alpha, fps),
//    or a video X.avi/.mkv/.mp4 with X.json beside it;
//  * the Beam-Splitter Dataset of Zhong et al. (ECCV 2020), as distributed:
//      <root>/BSD_<s>ms<b>ms/{train,valid,test}/<seq>/{Blur,Sharp}/RGB/<%08d>.png
//    640x480, 15 fps; the Blur frames are exposed <b> ms, the Sharp ones <s> ms,
//    so alpha = ms * 15 / 1000: BSD_1ms8ms gives 0.015 (Sharp) and 0.12 (Blur),
//    BSD_2ms16ms 0.03 / 0.24, BSD_3ms24ms 0.045 / 0.36.
#pragma once
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "estimator/method/method.h"

namespace ss::est {

struct ClipSpec {
  std::string path;    // video file or frame folder
  std::string name;    // path relative to the dataset root
  double alpha = 0;    // ground truth
  std::optional<double> fps;
  std::string subset;  // column of the table, e.g. "8ms" (BSD) or "a=0.240" (synth)
  double subset_key = 0;  // sort order of the columns (alpha)
  std::string truth_path;  // synth ground_truth JSON ("" for BSD)
};

// Every clip under root, sorted by name. Throws Error(InputMissing) when root
// is absent, Error(BadInput) when it holds no clip.
std::vector<ClipSpec> discover_clips(const std::string& root);

// Parses a BSD frame folder path (.../BSD_<s>ms<b>ms/<split>/<seq>/<Blur|Sharp>/RGB);
// nullopt when the path is not one.
std::optional<ClipSpec> parse_bsd_folder(const std::string& path);

// One row of the table: a method configuration.
struct GridCell {
  std::string label;  // "D=30 phi=5" or a variant's name
  MethodParams params;
};
std::vector<GridCell> paper_grid(const std::vector<int>& patches, const std::vector<double>& angles);

struct ClipResult {
  ClipSpec clip;
  // Per grid cell: the clip's alpha estimate (median over frames), or nullopt.
  std::vector<std::optional<double>> estimate;
  std::vector<int> frames_used;
};

// Per-frame records of one pair for every cell; evaluate() takes their medians.
struct ClipAccumulator {
  explicit ClipAccumulator(const std::vector<GridCell>& cells) : per_cell(cells.size()) {}
  void add(const nn::Tensor& flow, const nn::Tensor& blur, const std::vector<GridCell>& cells, int frame,
           const BlurEvidence& evidence = {});
  ClipResult finish(const ClipSpec& clip) const;
  std::vector<std::vector<double>> per_cell;  // alpha_patch values per cell
};

struct Table {
  std::vector<std::string> subsets;  // columns, by alpha
  std::vector<std::string> rows;     // cell labels
  // mae[row][col]: mean |alpha_hat - alpha| over the subset's clips with an
  // estimate; nullopt when none. Last column: the mean over all clips.
  std::vector<std::vector<std::optional<double>>> mae;
  std::vector<std::vector<int>> clips, failed;  // counts per [row][col]
};
Table make_table(const std::vector<GridCell>& cells, const std::vector<ClipResult>& results);
std::string table_text(const Table& t, const std::string& title);

}  // namespace ss::est
