// The batch manifest and records file (batch_manifest.h).
#include "estimator/cli/batch_manifest.h"

#include <cctype>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.h"
#include "estimator/cli/option_rules.h"

namespace ss::cli::batch {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string line_no(int64_t n) { return "line " + std::to_string(n); }

// RFC 4180 rows: fields split at commas, "..." quoted with "" for a quote,
// a quoted field may hold commas and newlines. Each row with the line it
// starts on. Blank lines are skipped.
std::vector<std::pair<int64_t, std::vector<std::string>>> csv_rows(const std::string& text) {
  std::vector<std::pair<int64_t, std::vector<std::string>>> rows;
  std::vector<std::string> row;
  std::string field;
  bool quoted = false, any = false;
  int64_t line = 1, row_line = 1;
  auto end_row = [&] {
    if (any || !field.empty() || !row.empty()) {
      row.push_back(field);
      rows.emplace_back(row_line, row);
    }
    row.clear();
    field.clear();
    any = false;
  };
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (quoted) {
      if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') field += '"', ++i;
      else if (c == '"') quoted = false;
      else field += c, line += c == '\n';
      continue;
    }
    if (c == '"') quoted = any = true;
    else if (c == ',') row.push_back(field), field.clear(), any = true;
    else if (c == '\r') continue;
    else if (c == '\n') end_row(), row_line = ++line;
    else field += c;
  }
  if (quoted) throw Error(ErrorKind::BadInput, "manifest: unterminated quote in the row at " + line_no(row_line));
  end_row();
  return rows;
}

std::string trim(const std::string& s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

// The fps column's text: "" is none; anything else must be what estimate's
// --fps accepts (the same table row), or the clip gets an error record.
void set_fps(Clip& c, const std::string& text) {
  if (text.empty()) return;
  const std::string why = check_number(option_rule("--fps", "estimate").range, text,
                                       std::numeric_limits<double>::max());
  if (!why.empty()) {
    c.problem = "bad fps '" + text + "': " + why;
    return;
  }
  c.fps = std::stod(text);
}

void add_csv_clips(const std::string& text, std::vector<Clip>& clips) {
  const auto rows = csv_rows(text);
  if (rows.empty()) throw Error(ErrorKind::BadInput, "manifest: empty (a CSV needs a header row naming a path column)");
  std::vector<std::string> header;
  for (const auto& h : rows[0].second) header.push_back(trim(h));
  int path_col = -1, fps_col = -1;
  for (size_t i = 0; i < header.size(); ++i) {
    if (header[i] == "path") path_col = int(i);
    if (header[i] == "fps") fps_col = int(i);
  }
  if (path_col < 0) throw Error(ErrorKind::BadInput, "manifest: the CSV header (line 1) has no 'path' column");
  for (size_t r = 1; r < rows.size(); ++r) {
    const auto& [line, f] = rows[r];
    if (f.size() != header.size())
      throw Error(ErrorKind::BadInput, "manifest: " + line_no(line) + " has " + std::to_string(f.size()) +
                                           " fields, the header " + std::to_string(header.size()));
    Clip c;
    c.path = trim(f[size_t(path_col)]);
    if (c.path.empty()) throw Error(ErrorKind::BadInput, "manifest: " + line_no(line) + " has an empty path");
    for (size_t i = 0; i < f.size(); ++i)
      if (int(i) != path_col && int(i) != fps_col) c.metadata[header[i]] = f[i];
    if (fps_col >= 0) set_fps(c, trim(f[size_t(fps_col)]));
    clips.push_back(std::move(c));
  }
}

void add_jsonl_clips(const std::string& text, std::vector<Clip>& clips) {
  std::istringstream in(text);
  std::string s;
  for (int64_t line = 1; std::getline(in, s); ++line) {
    if (trim(s).empty()) continue;
    json j;
    try {
      j = json::parse(s);
    } catch (const json::exception& e) {
      throw Error(ErrorKind::BadInput, "manifest: " + line_no(line) + " is not JSON: " + e.what());
    }
    if (!j.is_object() || !j.contains("path") || !j["path"].is_string() || j["path"].get<std::string>().empty())
      throw Error(ErrorKind::BadInput, "manifest: " + line_no(line) + " is not an object with a string 'path'");
    Clip c;
    c.path = j["path"].get<std::string>();
    for (auto it = j.begin(); it != j.end(); ++it)
      if (it.key() != "path" && it.key() != "fps") c.metadata[it.key()] = it.value();
    if (j.contains("fps") && !j["fps"].is_null())
      set_fps(c, j["fps"].is_string() ? j["fps"].get<std::string>() : j["fps"].dump());
    clips.push_back(std::move(c));
  }
}

}  // namespace

std::vector<Clip> parse_manifest(const std::string& text, bool jsonl, const std::string& folder) {
  std::vector<Clip> clips;
  if (jsonl) add_jsonl_clips(text, clips);
  else add_csv_clips(text, clips);
  std::map<std::string, std::pair<int, int64_t>> seen;  // path: occurrences, first index
  for (size_t i = 0; i < clips.size(); ++i) {
    Clip& c = clips[i];
    c.index = int64_t(i);
    c.resolved = fs::path(c.path).is_absolute() ? c.path : (fs::path(folder) / c.path).string();
    auto [it, fresh] = seen.try_emplace(c.path, 0, c.index);
    c.occurrence = ++it->second.first;
    if (!fresh) c.problem = "duplicate path: the manifest lists it first at entry " + std::to_string(it->second.second);
  }
  return clips;
}

std::vector<Clip> read_manifest(const std::string& manifest) {
  std::ifstream f(manifest, std::ios::binary);
  if (!f || fs::is_directory(manifest)) throw Error(ErrorKind::InputMissing, "cannot open the manifest " + manifest);
  std::stringstream ss;
  ss << f.rdbuf();
  std::string text = ss.str();
  if (text.rfind("\xEF\xBB\xBF", 0) == 0) text.erase(0, 3);  // the UTF-8 mark spreadsheets put before the header
  const std::string ext = fs::path(manifest).extension().string();
  const size_t first = text.find_first_not_of(" \t\r\n");
  const bool jsonl = ext == ".jsonl" || ext == ".ndjson" || (ext != ".csv" && first != std::string::npos && text[first] == '{');
  return parse_manifest(text, jsonl, fs::path(manifest).parent_path().string());
}

std::pair<int64_t, int64_t> parse_shard(const std::string& text) {
  const size_t slash = text.find('/');
  auto whole = [](const std::string& s, int64_t* v) {
    if (s.empty() || s.size() > 12 || s.find_first_not_of("0123456789") != std::string::npos) return false;
    *v = std::stoll(s);
    return true;
  };
  int64_t k = 0, n = 0;
  if (slash == std::string::npos || !whole(text.substr(0, slash), &k) || !whole(text.substr(slash + 1), &n) || n < 1 ||
      k >= n)
    throw Error(ErrorKind::Usage, "--shard: '" + text + "' is not K/N with whole numbers 0 <= K < N (shard K of N, from 0)");
  return {k, n};
}

RecordKey key_of(const json& record) {
  return {record.at("path").get<std::string>(), record.value("occurrence", 1)};
}

ExistingRecords read_records(const std::string& path) {
  ExistingRecords r;
  std::ifstream f(path, std::ios::binary);
  if (!f) return r;
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string text = ss.str();
  r.ends_mid_line = !text.empty() && text.back() != '\n';
  size_t at = 0;
  while (at < text.size()) {
    const size_t nl = text.find('\n', at);
    if (nl == std::string::npos) {  // torn by a crash: the clip is done again
      ++r.ignored;
      break;
    }
    const std::string line = text.substr(at, nl - at);
    at = nl + 1;
    if (trim(line).empty()) continue;
    try {
      const json j = json::parse(line);
      r.keys.insert(key_of(j));
    } catch (const json::exception&) {
      ++r.ignored;
    }
  }
  return r;
}

}  // namespace ss::cli::batch
