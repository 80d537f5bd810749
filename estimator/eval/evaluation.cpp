#include "estimator/eval/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

#include "core/error.h"
#include "estimator/input/io.h"
#include "estimator/input/video.h"

namespace ss::est {

namespace fs = std::filesystem;

namespace {

std::string alpha_label(double a) {
  char b[32];
  std::snprintf(b, sizeof b, "a=%.3f", a);
  return b;
}

bool is_video_ext(const fs::path& p) {
  const std::string e = io::lower_extension(p.string());
  return e == ".avi" || e == ".mkv" || e == ".mp4" || e == ".mov";
}

std::optional<ClipSpec> from_truth(const fs::path& json_path, const fs::path& clip) {
  std::ifstream f(json_path);
  nlohmann::json j;
  try {
    f >> j;
  } catch (const std::exception& e) {
    // Not a clip's truth (any JSON may sit in a dataset folder); said, not hidden.
    std::cerr << "warning: skipping " << json_path.string() << ": not a ground-truth JSON (" << e.what() << ")\n";
    return std::nullopt;
  }
  if (!j.contains("alpha") || !j["alpha"].is_number()) return std::nullopt;
  ClipSpec c;
  c.path = clip.string();
  c.truth_path = json_path.string();
  c.alpha = j["alpha"];
  if (j.contains("fps") && j["fps"].is_number()) c.fps = double(j["fps"]);
  c.subset = j.contains("subset") && j["subset"].is_string() ? std::string(j["subset"]) : alpha_label(c.alpha);
  c.subset_key = c.alpha;
  return c;
}

}  // namespace

std::optional<ClipSpec> parse_bsd_folder(const std::string& path) {
  // .../BSD_<s>ms<b>ms/<split>/<seq>/<Blur|Sharp>/RGB
  static const std::regex re(R"((^|.*/)BSD_(\d+)ms(\d+)ms/[^/]+/([^/]+)/(Blur|Sharp)/RGB/?$)");
  std::smatch m;
  if (!std::regex_match(path, m, re)) return std::nullopt;
  const int sharp_ms = std::stoi(m[2]), blur_ms = std::stoi(m[3]);
  const bool blur = m[5] == "Blur";
  const int ms = blur ? blur_ms : sharp_ms;
  ClipSpec c;
  c.path = path;
  c.fps = 15.0;
  c.alpha = ms * 15.0 / 1000.0;
  c.subset = std::to_string(ms) + "ms";
  c.subset_key = c.alpha;
  return c;
}

std::vector<ClipSpec> discover_clips(const std::string& root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) throw Error(ErrorKind::InputMissing, "no such dataset folder: " + root);
  std::vector<ClipSpec> clips;
  auto add = [&](std::optional<ClipSpec> c) {
    if (!c) return;
    c->name = fs::relative(c->path, root, ec).string();
    if (c->name.empty() || c->name == ".") c->name = fs::path(c->path).filename().string();
    clips.push_back(*c);
  };
  if (fs::exists(fs::path(root) / "ground_truth.json")) add(from_truth(fs::path(root) / "ground_truth.json", root));
  for (auto it = fs::recursive_directory_iterator(root, fs::directory_options::skip_permission_denied, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) break;
    const fs::path p = it->path();
    if (it->is_directory(ec)) {
      if (fs::exists(p / "ground_truth.json")) {
        add(from_truth(p / "ground_truth.json", p));
        it.disable_recursion_pending();
      } else if (auto b = parse_bsd_folder(p.string())) {
        add(b);
        it.disable_recursion_pending();
      }
    } else if (is_video_ext(p)) {
      fs::path j = p;
      j.replace_extension(".json");
      if (fs::exists(j)) add(from_truth(j, p));
    }
  }
  if (clips.empty())
    throw Error(ErrorKind::BadInput, "no clips in " + root +
                                         " (expected synth folders with ground_truth.json, videos with a .json beside "
                                         "them, or BSD_<s>ms<b>ms/<split>/<seq>/{Blur,Sharp}/RGB folders)");
  std::sort(clips.begin(), clips.end(), [](const ClipSpec& a, const ClipSpec& b) { return a.name < b.name; });
  return clips;
}

std::vector<GridCell> paper_grid(const std::vector<int>& patches, const std::vector<double>& angles) {
  std::vector<GridCell> cells;
  for (int d : patches)
    for (double a : angles) {
      GridCell c;
      char b[48];
      std::snprintf(b, sizeof b, "D=%d phi=%g", d, a);
      c.label = b;
      c.params.patch = d;
      c.params.max_angle_deg = a;
      cells.push_back(c);
    }
  return cells;
}

void ClipAccumulator::add(const nn::Tensor& flow, const nn::Tensor& blur, const std::vector<GridCell>& cells, int frame,
                          const BlurEvidence& evidence) {
  for (size_t i = 0; i < cells.size(); ++i) {
    const FrameRecord r = estimate_frame(flow, blur, cells[i].params, frame, evidence);
    if (r.alpha) per_cell[i].push_back(*r.alpha);
  }
}

ClipResult ClipAccumulator::finish(const ClipSpec& clip) const {
  ClipResult r;
  r.clip = clip;
  for (const auto& v : per_cell) {
    r.estimate.push_back(median(v));
    r.frames_used.push_back(int(v.size()));
  }
  return r;
}

Table make_table(const std::vector<GridCell>& cells, const std::vector<ClipResult>& results) {
  Table t;
  std::vector<std::pair<double, std::string>> subs;
  for (const auto& r : results)
    if (std::find_if(subs.begin(), subs.end(), [&](const auto& s) { return s.second == r.clip.subset; }) == subs.end())
      subs.emplace_back(r.clip.subset_key, r.clip.subset);
  std::sort(subs.begin(), subs.end());
  for (const auto& s : subs) t.subsets.push_back(s.second);
  const size_t S = t.subsets.size();
  for (size_t i = 0; i < cells.size(); ++i) {
    t.rows.push_back(cells[i].label);
    std::vector<double> sum(S, 0);
    std::vector<int> n(S, 0), fail(S, 0);
    for (const auto& r : results) {
      const size_t s = size_t(std::find(t.subsets.begin(), t.subsets.end(), r.clip.subset) - t.subsets.begin());
      if (r.estimate[i]) {
        sum[s] += std::abs(*r.estimate[i] - r.clip.alpha);
        ++n[s];
      } else {
        ++fail[s];
      }
    }
    std::vector<std::optional<double>> row;
    double avg = 0;
    int have = 0, all_n = 0, all_fail = 0;
    for (size_t s = 0; s < S; ++s) {
      if (n[s]) {
        row.push_back(sum[s] / n[s]);
        avg += sum[s] / n[s];
        ++have;
      } else {
        row.push_back(std::nullopt);
      }
      all_n += n[s];
      all_fail += fail[s];
    }
    // The average is over subsets (each counts once), as the paper reports it.
    row.push_back(have ? std::optional<double>(avg / have) : std::nullopt);
    n.push_back(all_n);
    fail.push_back(all_fail);
    t.mae.push_back(row);
    t.clips.push_back(n);
    t.failed.push_back(fail);
  }
  return t;
}

std::string table_text(const Table& t, const std::string& title) {
  std::ostringstream s;
  s << title << "\n";
  char b[64];
  std::snprintf(b, sizeof b, "%-16s", "MAE of alpha");
  s << b;
  for (const auto& c : t.subsets) {
    std::snprintf(b, sizeof b, " %10s", c.c_str());
    s << b;
  }
  s << "        avg   clips  no-estimate\n";
  for (size_t i = 0; i < t.rows.size(); ++i) {
    std::snprintf(b, sizeof b, "%-16s", t.rows[i].c_str());
    s << b;
    for (size_t c = 0; c < t.mae[i].size(); ++c) {
      if (t.mae[i][c])
        std::snprintf(b, sizeof b, " %10.4f", *t.mae[i][c]);
      else
        std::snprintf(b, sizeof b, " %10s", "-");
      s << b;
    }
    std::snprintf(b, sizeof b, " %7d %12d\n", t.clips[i].back(), t.failed[i].back());
    s << b;
  }
  return s.str();
}

}  // namespace ss::est
