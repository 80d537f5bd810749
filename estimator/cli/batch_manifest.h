// `shutterscope batch`'s inputs and bookkeeping, apart from running clips:
// the manifest (CSV or JSONL), the shard a clip belongs to, and the records
// file (JSONL) it resumes from. Kept apart from batch.cpp so the tests can
// check the arithmetic and the parsing without running a clip.
#pragma once
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace ss::cli::batch {

// One manifest entry. `problem` is set when the entry cannot be measured
// (bad fps, duplicate path): the clip gets an error record saying so.
struct Clip {
  int64_t index = 0;       // 0-based position in the manifest: what --shard divides
  std::string path;        // as written in the manifest: the clip's identity
  std::string resolved;    // path, made relative to the manifest's folder when not absolute
  int occurrence = 1;      // 2 for the second entry with the same path, ...
  std::optional<double> fps;
  nlohmann::json metadata = nlohmann::json::object();  // every other column / key
  std::string problem;     // "" when the entry is usable
};

// Reads a manifest: JSONL when the name ends in .jsonl/.ndjson or the first
// non-blank character is '{', else CSV with a header row naming a `path`
// column (and optionally `fps`). Throws Error(InputMissing) when it cannot
// be read, Error(BadInput) naming the line when its syntax is broken (no
// header or no path column, an unterminated quote, a row with the wrong
// number of fields, a JSONL line that is not an object with a string path).
std::vector<Clip> read_manifest(const std::string& manifest);
// The same from text (tests); `folder` is what relative paths resolve against.
std::vector<Clip> parse_manifest(const std::string& text, bool jsonl, const std::string& folder);

// --shard K/N: 0 <= K < N. Throws Error(Usage) for anything else.
std::pair<int64_t, int64_t> parse_shard(const std::string& text);
// Clip i is shard K's when i % N == K: every clip in exactly one shard.
inline bool in_shard(int64_t index, std::pair<int64_t, int64_t> shard) { return index % shard.second == shard.first; }

// A clip's key in the records file: its path and occurrence.
using RecordKey = std::pair<std::string, int>;
RecordKey key_of(const nlohmann::json& record);

// The records of an existing records file: each complete line that parses
// as a record. A line without its newline (a write torn by a crash) or that
// is not a record is skipped and counted in *ignored. *ends_mid_line says
// that the last line has no newline, so the next append must start one.
struct ExistingRecords {
  std::set<RecordKey> keys;
  int64_t ignored = 0;
  bool ends_mid_line = false;
};
ExistingRecords read_records(const std::string& path);

}  // namespace ss::cli::batch
