#include "estimator/input/gpmf.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>

#include "core/error.h"

namespace ss::est {

namespace {

namespace fs = std::filesystem;

// Limits that keep a hostile header from making the reader allocate what no
// real file needs: GoPro writes one GPMF sample a second of a few kB, and a
// moov of a few MB for an hour.
constexpr uint64_t kMaxMoovBytes = uint64_t(1) << 30;
constexpr uint64_t kMaxSamples = uint64_t(1) << 20;
constexpr uint64_t kMaxSampleBytes = uint64_t(64) << 20;
constexpr uint64_t kMaxTrackBytes = uint64_t(256) << 20;
constexpr int kMaxGpmfDepth = 8;

[[noreturn]] void bad(const std::string& what) { throw Error(ErrorKind::BadInput, what); }

constexpr uint32_t fourcc(const char (&s)[5]) {
  return uint32_t(uint8_t(s[0])) << 24 | uint32_t(uint8_t(s[1])) << 16 | uint32_t(uint8_t(s[2])) << 8 |
         uint32_t(uint8_t(s[3]));
}

std::string fourcc_text(uint32_t k) {
  std::string s = "'";
  for (int sh = 24; sh >= 0; sh -= 8) {
    const char c = char((k >> sh) & 0xff);
    s += c >= 32 && c < 127 ? c : '?';
  }
  return s + "'";
}

uint16_t be16(const uint8_t* p) { return uint16_t(p[0] << 8 | p[1]); }
uint32_t be32(const uint8_t* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }
uint64_t be64(const uint8_t* p) { return uint64_t(be32(p)) << 32 | be32(p + 4); }

struct Bytes {
  const uint8_t* p = nullptr;
  size_t n = 0;
};

// Big-endian fields of one box's payload, read in order; reading past its
// end is Error(BadInput) naming the box.
class FieldReader {
 public:
  FieldReader(Bytes b, const char* box) : b_(b), box_(box) {}
  void skip(size_t k) { need(k), pos_ += k; }
  uint8_t u8() { return need(1), b_.p[pos_++]; }
  uint16_t u16() { return need(2), pos_ += 2, be16(b_.p + pos_ - 2); }
  uint32_t u32() { return need(4), pos_ += 4, be32(b_.p + pos_ - 4); }
  uint64_t u64() { return need(8), pos_ += 8, be64(b_.p + pos_ - 8); }
  // A table of `count` entries of `entry_bytes` each must fit in the rest.
  void need_table(uint64_t count, size_t entry_bytes) {
    if (count > kMaxSamples)
      bad(std::string(box_) + ": " + std::to_string(count) + " entries, more than any camera file");
    need(size_t(count) * entry_bytes);
  }

 private:
  void need(size_t k) {
    if (k > b_.n - pos_)
      bad(std::string(box_) + ": " + std::to_string(b_.n) + " bytes, too short for its fields");
  }
  Bytes b_;
  const char* box_;
  size_t pos_ = 0;
};

// ---- ISO-BMFF ----

struct Box {
  uint32_t type = 0;
  Bytes body;
};

// A box header at h with `left` bytes before its parent's end: the box's
// total size and its header's. Size 1: a 64-bit size follows; size 0: the
// box runs to the parent's end.
std::pair<uint64_t, size_t> box_size(const uint8_t* h, uint64_t left, const std::string& where, uint64_t at) {
  uint64_t size = be32(h);
  size_t header = 8;
  if (size == 1) {
    if (left < 16) bad(where + ": truncated 64-bit box size at byte " + std::to_string(at));
    size = be64(h + 8);
    header = 16;
  } else if (size == 0) {
    size = left;
  }
  if (size < header || size > left)
    bad(where + ": box " + fourcc_text(be32(h + 4)) + " at byte " + std::to_string(at) + " claims " +
        std::to_string(size) + " bytes, its parent has " + std::to_string(left) + " from there");
  return {size, header};
}

// The boxes in a container's payload, each checked against it. A few zero
// bytes at the end are QuickTime's terminator, not a box.
std::vector<Box> child_boxes(Bytes parent, const char* where) {
  std::vector<Box> out;
  size_t pos = 0;
  while (pos < parent.n) {
    const size_t left = parent.n - pos;
    const uint8_t* h = parent.p + pos;
    if (left < 8) {
      if (std::all_of(h, h + left, [](uint8_t c) { return c == 0; })) break;
      bad(std::string(where) + ": " + std::to_string(left) + " stray bytes after its last box");
    }
    const auto [size, header] = box_size(h, left, where, pos);
    out.push_back({be32(h + 4), {h + header, size_t(size - header)}});
    pos += size_t(size);
  }
  return out;
}

std::optional<Bytes> find_box(Bytes parent, uint32_t type, const char* where) {
  for (const Box& b : child_boxes(parent, where))
    if (b.type == type) return b.body;
  return std::nullopt;
}

struct FileCloser {
  void operator()(FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<FILE, FileCloser>;

// `n` bytes at `off`, a range the caller has checked against the file.
void read_at(FILE* f, uint64_t off, uint8_t* dst, size_t n) {
  if (fseeko(f, off_t(off), SEEK_SET) != 0 || std::fread(dst, 1, n, f) != n)
    bad("read error at byte " + std::to_string(off));
}

// What an ISO-BMFF file can begin with; anything else is another format.
bool opens_iso_bmff(uint32_t type) {
  for (uint32_t t : {fourcc("ftyp"), fourcc("moov"), fourcc("mdat"), fourcc("free"), fourcc("skip"),
                     fourcc("wide"), fourcc("pnot"), fourcc("styp"), fourcc("uuid")})
    if (type == t) return true;
  return false;
}

// The moov box's payload; nullopt for a file that is not ISO-BMFF or has no
// moov. Top-level boxes are walked by their headers only (mdat is skipped).
std::optional<std::vector<uint8_t>> read_moov(FILE* f, uint64_t file_size) {
  uint64_t pos = 0;
  while (file_size - pos >= 8) {
    const uint64_t left = file_size - pos;
    uint8_t h[16] = {};
    read_at(f, pos, h, size_t(std::min<uint64_t>(16, left)));
    if (pos == 0 && !opens_iso_bmff(be32(h + 4))) return std::nullopt;
    const auto [size, header] = box_size(h, left, "file", pos);
    if (be32(h + 4) == fourcc("moov")) {
      if (size - header > kMaxMoovBytes) bad("moov of " + std::to_string(size) + " bytes, more than any camera file");
      std::vector<uint8_t> body(size_t(size - header));
      read_at(f, pos + header, body.data(), body.size());
      return body;
    }
    pos += size;
  }
  return std::nullopt;
}

// ---- the GPMF track's sample tables ----

struct ChunkRun {
  uint32_t first_chunk = 0, samples_per_chunk = 0;
};
struct TimeRun {
  uint32_t count = 0, delta = 0;
};
struct TrackTables {
  uint32_t timescale = 0;
  std::vector<uint32_t> sizes;
  std::vector<uint64_t> chunk_offsets;
  std::vector<ChunkRun> chunks;
  std::vector<TimeRun> times;
};

uint32_t first_sample_format(Bytes stsd) {
  FieldReader r(stsd, "stsd");
  r.skip(4);  // version, flags
  if (r.u32() == 0) return 0;
  r.skip(4);  // the entry's size
  return r.u32();
}

uint32_t timescale(Bytes mdhd) {
  FieldReader r(mdhd, "mdhd");
  const uint8_t version = r.u8();
  r.skip(3 + (version == 1 ? 16 : 8));  // flags, creation and modification times
  const uint32_t ts = r.u32();
  if (ts == 0) bad("mdhd: timescale 0");
  return ts;
}

std::vector<uint32_t> sample_sizes(Bytes stbl) {
  std::vector<uint32_t> sizes;
  if (auto stsz = find_box(stbl, fourcc("stsz"), "stbl")) {
    FieldReader r(*stsz, "stsz");
    r.skip(4);
    const uint32_t fixed = r.u32(), count = r.u32();
    r.need_table(count, fixed ? 0 : 4);
    for (uint32_t i = 0; i < count; ++i) sizes.push_back(fixed ? fixed : r.u32());
  } else if (auto stz2 = find_box(stbl, fourcc("stz2"), "stbl")) {
    FieldReader r(*stz2, "stz2");
    r.skip(7);  // version, flags, reserved
    const uint8_t bits = r.u8();
    const uint32_t count = r.u32();
    if (bits != 4 && bits != 8 && bits != 16) bad("stz2: field size " + std::to_string(bits) + " bits");
    r.need_table(count, 0);
    uint8_t pair = 0;  // 4-bit fields: two to a byte, the first in the high nibble
    for (uint32_t i = 0; i < count; ++i) {
      if (bits == 16) sizes.push_back(r.u16());
      else if (bits == 8) sizes.push_back(r.u8());
      else if (i % 2 == 0) pair = r.u8(), sizes.push_back(pair >> 4);
      else sizes.push_back(pair & 15u);
    }
  } else {
    bad("stbl: no stsz or stz2");
  }
  return sizes;
}

std::vector<uint64_t> chunk_offsets(Bytes stbl) {
  const auto stco = find_box(stbl, fourcc("stco"), "stbl");
  const auto co64 = stco ? std::nullopt : find_box(stbl, fourcc("co64"), "stbl");
  if (!stco && !co64) bad("stbl: no stco or co64");
  FieldReader r(stco ? *stco : *co64, stco ? "stco" : "co64");
  r.skip(4);
  const uint32_t count = r.u32();
  r.need_table(count, stco ? 4 : 8);
  std::vector<uint64_t> out;
  for (uint32_t i = 0; i < count; ++i) out.push_back(stco ? r.u32() : r.u64());
  return out;
}

template <class Run>
std::vector<Run> runs(Bytes stbl, const char (&type)[5]) {
  const auto b = find_box(stbl, fourcc(type), "stbl");
  if (!b) bad(std::string("stbl: no ") + type);
  FieldReader r(*b, type);
  r.skip(4);
  const uint32_t count = r.u32();
  const size_t entry = std::is_same<Run, ChunkRun>::value ? 12 : 8;
  r.need_table(count, entry);
  std::vector<Run> out;
  for (uint32_t i = 0; i < count; ++i) {
    Run e;
    if constexpr (std::is_same<Run, ChunkRun>::value) {
      e.first_chunk = r.u32(), e.samples_per_chunk = r.u32();
      r.skip(4);  // sample description index
    } else {
      e.count = r.u32(), e.delta = r.u32();
    }
    out.push_back(e);
  }
  return out;
}

// The tables of the first track whose sample description is 'gpmd'.
std::optional<TrackTables> gpmf_tables(Bytes moov) {
  for (const Box& trak : child_boxes(moov, "moov")) {
    if (trak.type != fourcc("trak")) continue;
    const auto mdia = find_box(trak.body, fourcc("mdia"), "trak");
    if (!mdia) continue;
    const auto minf = find_box(*mdia, fourcc("minf"), "mdia");
    const auto stbl = minf ? find_box(*minf, fourcc("stbl"), "minf") : std::nullopt;
    const auto stsd = stbl ? find_box(*stbl, fourcc("stsd"), "stbl") : std::nullopt;
    if (!stsd || first_sample_format(*stsd) != fourcc("gpmd")) continue;
    const auto mdhd = find_box(*mdia, fourcc("mdhd"), "mdia");
    if (!mdhd) bad("the GPMF track has no mdhd");
    TrackTables t;
    t.timescale = timescale(*mdhd);
    t.sizes = sample_sizes(*stbl);
    t.chunk_offsets = chunk_offsets(*stbl);
    t.chunks = runs<ChunkRun>(*stbl, "stsc");
    t.times = runs<TimeRun>(*stbl, "stts");
    return t;
  }
  return std::nullopt;
}

struct Range {
  uint64_t offset = 0, size = 0;
};

// Where each sample lies: chunks from stco/co64, samples per chunk from
// stsc, consecutive within a chunk; each range checked against the file.
std::vector<Range> sample_ranges(const TrackTables& t, uint64_t file_size) {
  std::vector<Range> out;
  const size_t n = t.sizes.size(), chunks = t.chunk_offsets.size();
  for (size_t e = 0; e < t.chunks.size() && out.size() < n; ++e) {
    const uint64_t first = t.chunks[e].first_chunk;
    const uint64_t next = e + 1 < t.chunks.size() ? t.chunks[e + 1].first_chunk : chunks + 1;
    if (first < 1 || next <= first || next > chunks + 1)
      bad("stsc: entry " + std::to_string(e) + " names chunks " + std::to_string(first) + " to " +
          std::to_string(next - 1) + " of " + std::to_string(chunks));
    for (uint64_t c = first; c < next && out.size() < n; ++c) {
      uint64_t off = t.chunk_offsets[size_t(c - 1)];
      for (uint32_t k = 0; k < t.chunks[e].samples_per_chunk && out.size() < n; ++k) {
        const uint64_t size = t.sizes[out.size()];
        if (size > kMaxSampleBytes || off > file_size || size > file_size - off)
          bad("GPMF sample " + std::to_string(out.size()) + " (" + std::to_string(size) + " bytes at byte " +
              std::to_string(off) + ") lies outside the file's " + std::to_string(file_size) + " bytes");
        out.push_back({off, size});
        off += size;
      }
    }
  }
  if (out.size() < n) bad("stsc/stco place " + std::to_string(out.size()) + " of " + std::to_string(n) + " samples");
  return out;
}

// Each sample's start and duration in seconds, from stts.
void sample_times(const TrackTables& t, std::vector<GpmfSample>& samples) {
  size_t i = 0;
  uint64_t ticks = 0;
  for (const TimeRun& run : t.times)
    for (uint32_t k = 0; k < run.count && i < samples.size(); ++k, ++i) {
      samples[i].time_s = double(ticks) / t.timescale;
      samples[i].duration_s = double(run.delta) / t.timescale;
      ticks += run.delta;
    }
  if (i < samples.size())
    bad("stts: times for " + std::to_string(i) + " of " + std::to_string(samples.size()) + " samples");
}

std::vector<GpmfSample> read_samples(FILE* f, const TrackTables& t, uint64_t file_size) {
  const std::vector<Range> ranges = sample_ranges(t, file_size);
  uint64_t total = 0;
  for (const Range& r : ranges) total += r.size;
  if (total > kMaxTrackBytes) bad("GPMF track of " + std::to_string(total) + " bytes, more than any camera file");
  std::vector<GpmfSample> samples(ranges.size());
  for (size_t i = 0; i < ranges.size(); ++i) {
    samples[i].payload.resize(size_t(ranges[i].size));
    read_at(f, ranges[i].offset, samples[i].payload.data(), size_t(ranges[i].size));
  }
  sample_times(t, samples);
  return samples;
}

// ---- GPMF KLV ----

struct Klv {
  uint32_t key = 0;
  char type = 0;
  uint8_t struct_size = 0;
  uint16_t repeat = 0;
  Bytes data;  // struct_size x repeat bytes, without the padding
};

// The items of one container level, each checked against it. A zero key
// ends the level: GPMF pads with zeros.
std::vector<Klv> klv_items(Bytes b, const uint8_t* root) {
  std::vector<Klv> out;
  size_t pos = 0;
  while (pos < b.n) {
    const uint8_t* h = b.p + pos;
    const size_t left = b.n - pos, at = size_t(h - root);
    if (left < 8) {
      if (std::all_of(h, h + left, [](uint8_t c) { return c == 0; })) break;
      bad("GPMF: truncated item header at byte " + std::to_string(at));
    }
    Klv k{be32(h), char(h[4]), h[5], be16(h + 6), {}};
    if (k.key == 0) break;
    const size_t size = size_t(k.struct_size) * k.repeat, padded = (size + 3) & ~size_t(3);
    if (padded > left - 8)
      bad("GPMF: item " + fourcc_text(k.key) + " at byte " + std::to_string(at) + " claims " + std::to_string(size) +
          " bytes, its container has " + std::to_string(left - 8) + " after the header");
    k.data = {h + 8, size};
    out.push_back(k);
    pos += 8 + padded;
  }
  return out;
}

// Bytes of one value of GPMF type t; 0 for a type that is not a number.
size_t number_size(char t) {
  switch (t) {
    case 'b': case 'B': return 1;
    case 's': case 'S': return 2;
    case 'l': case 'L': case 'f': case 'q': return 4;
    case 'd': case 'j': case 'J': case 'Q': return 8;
    default: return 0;
  }
}

double number_at(char t, const uint8_t* p) {
  switch (t) {
    case 'b': return int8_t(p[0]);
    case 'B': return p[0];
    case 's': return int16_t(be16(p));
    case 'S': return be16(p);
    case 'l': return int32_t(be32(p));
    case 'L': return be32(p);
    case 'q': return int32_t(be32(p)) / 65536.0;
    case 'j': return double(int64_t(be64(p)));
    case 'J': return double(be64(p));
    case 'Q': return double(int64_t(be64(p))) / 4294967296.0;
    case 'f': { const uint32_t u = be32(p); float v; std::memcpy(&v, &u, 4); return v; }
    default: { const uint64_t u = be64(p); double v; std::memcpy(&v, &u, 8); return v; }  // 'd'
  }
}

// Every value of a numeric item (SCAL), all structs' elements in order.
std::vector<double> numbers(const Klv& k) {
  const size_t ns = number_size(k.type);
  if (ns == 0 || k.struct_size % ns != 0)
    bad("GPMF: " + fourcc_text(k.key) + " of type '" + std::string(1, k.type) + "' and struct size " +
        std::to_string(k.struct_size) + " is not a list of numbers");
  std::vector<double> v;
  for (size_t off = 0; off < k.data.n; off += ns) v.push_back(number_at(k.type, k.data.p + off));
  return v;
}

// One exposure per struct, divided by SCAL. A '?' struct is laid out by
// the stream's TYPE; SHUT's holds one number.
std::vector<double> shutter_values(const Klv& k, const std::vector<double>& scal, const std::string& layout) {
  const char t = k.type == '?' ? (layout.size() == 1 ? layout[0] : 0) : k.type;
  if (number_size(t) == 0 || number_size(t) != k.struct_size)
    bad("GPMF: SHUT of type '" + std::string(1, k.type) + "' (TYPE \"" + layout + "\"), struct size " +
        std::to_string(k.struct_size) + ": not one number per frame");
  if (scal.size() > 1) bad("GPMF: SHUT has " + std::to_string(scal.size()) + " SCAL values for its one element");
  const double divisor = scal.empty() ? 1 : scal[0];
  if (!(std::isfinite(divisor) && divisor != 0)) bad("GPMF: SHUT's SCAL is " + std::to_string(divisor));
  std::vector<double> out;
  for (size_t r = 0; r < k.repeat; ++r) {
    const double v = number_at(t, k.data.p + r * k.struct_size) / divisor;
    if (!(std::isfinite(v) && v > 0)) bad("GPMF: SHUT value " + std::to_string(v) + " s is not an exposure");
    out.push_back(v);
  }
  return out;
}

std::string type_text(const Klv& k) {
  std::string s(reinterpret_cast<const char*>(k.data.p), k.data.n);
  return s.substr(0, s.find('\0'));
}

// SCAL and TYPE hold for the items after them in the same container.
void walk(Bytes b, const uint8_t* root, int depth, std::vector<double>& out) {
  if (depth > kMaxGpmfDepth) bad("GPMF: containers nested deeper than " + std::to_string(kMaxGpmfDepth));
  std::vector<double> scal;
  std::string layout;
  for (const Klv& k : klv_items(b, root)) {
    if (k.type == 0) {
      walk(k.data, root, depth + 1, out);
    } else if (k.key == fourcc("SCAL")) {
      scal = numbers(k);
    } else if (k.key == fourcc("TYPE")) {
      layout = type_text(k);
    } else if (k.key == fourcc("SHUT")) {
      const std::vector<double> v = shutter_values(k, scal, layout);
      out.insert(out.end(), v.begin(), v.end());
    }
  }
}

}  // namespace

std::vector<double> gpmf_shutter_values(const uint8_t* data, size_t size) {
  std::vector<double> out;
  walk({data, size}, data, 0, out);
  return out;
}

std::optional<std::vector<GpmfSample>> read_gpmf_track(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return std::nullopt;
  const uint64_t file_size = fs::file_size(path, ec);
  File f(std::fopen(path.c_str(), "rb"));
  if (ec || !f) return std::nullopt;
  try {
    const auto moov = read_moov(f.get(), file_size);
    if (!moov) return std::nullopt;
    const auto tables = gpmf_tables({moov->data(), moov->size()});
    if (!tables) return std::nullopt;
    return read_samples(f.get(), *tables, file_size);
  } catch (const Error& e) {
    throw Error(e.kind(), path + ": " + e.what());
  }
}

std::optional<std::vector<RecordedFrame>> read_recorded_exposure(const std::string& path) {
  const auto samples = read_gpmf_track(path);
  if (!samples) return std::nullopt;
  std::vector<RecordedFrame> frames;
  for (size_t i = 0; i < samples->size(); ++i) {
    const GpmfSample& s = (*samples)[i];
    std::vector<double> v;
    try {
      v = gpmf_shutter_values(s.payload.data(), s.payload.size());
    } catch (const Error& e) {
      throw Error(e.kind(), path + ": GPMF sample " + std::to_string(i) + ": " + e.what());
    }
    for (size_t j = 0; j < v.size(); ++j)
      frames.push_back({v[j], int64_t(i), s.time_s + s.duration_s * double(j) / double(v.size())});
  }
  if (frames.empty()) return std::nullopt;
  return frames;
}

ExposureSummary summarise_exposure(const std::vector<RecordedFrame>& frames, std::optional<double> fps) {
  std::vector<double> e;
  for (const RecordedFrame& f : frames) e.push_back(f.exposure_s);
  std::sort(e.begin(), e.end());
  const size_t n = e.size();
  ExposureSummary s;
  s.median_s = n % 2 ? e[n / 2] : 0.5 * (e[n / 2 - 1] + e[n / 2]);
  s.min_s = e.front();
  s.max_s = e.back();
  s.frames = int64_t(n);
  if (fps) s.alpha = s.median_s * *fps;
  return s;
}

}  // namespace ss::est
