#include "nn/weights.h"

#include <hdf5.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <optional>
#include <set>
#include <sstream>

#include "core/error.h"
#include "nn/child_process.h"
#include "nn/hdf5_util.h"

namespace ss::nn {

int64_t WeightTensor::numel() const {
  int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

std::string shape_str(const std::vector<int64_t>& s) {
  std::string r = "(";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? "," : "") + std::to_string(s[i]);
  return r + ")";
}

namespace {

// Opens `path` read-only for load() and read_attrs(), mapping each way it can
// fail to the error the CLI reports.
h5::Id open_weight_file(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // our messages replace HDF5's stack dumps
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    std::fclose(f);
  } else {
    throw Error(ErrorKind::InputMissing, "weight file not found or unreadable: " + path);
  }
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw Error(ErrorKind::BadWeights, "weight file is not HDF5 (corrupt or wrong format): " + path);
  h5::Id file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw Error(ErrorKind::BadWeights, "cannot open HDF5 weight file (corrupt?): " + path);
  return file;
}

// "" when dataset d's float32 values can be in a file of file_bytes: the
// element count does not overflow, and the bytes fit in the file (stored
// as is) or in 1032 times it (through filters: deflate, the scheme's only
// compressor, cannot do better than about 1032:1).
std::string dataset_claim_problem(const h5::DatasetInfo& d, hsize_t file_bytes) {
  constexpr uint64_t kMaxValues = uint64_t(1) << 40;
  uint64_t n = 1;
  for (int64_t dim : d.shape) {
    if (dim < 0 || (dim > 0 && n > kMaxValues / uint64_t(dim)))
      return std::string("dataset '") + d.name + "' claims a shape of more than 2^40 values (corrupt file?)";
    n *= uint64_t(dim);
  }
  h5::Id dcpl{H5Dget_create_plist(d.dataset), H5Pclose};
  const int filters = dcpl.id >= 0 ? H5Pget_nfilters(dcpl.id) : 0;
  const uint64_t limit = uint64_t(file_bytes) * (filters > 0 ? 1032 : 1);
  if (n * 4 > limit)
    return std::string("dataset '") + d.name + "' claims " + shape_str(d.shape) + " float32 values, " +
           std::to_string(n * 4) + " bytes, more than the " + std::to_string(file_bytes) + "-byte file can hold" +
           (filters > 0 ? " compressed" : "") + " (truncated or corrupt)";
  return "";
}

using Attrs = std::map<std::string, std::string>;
using Tensors = std::map<std::string, WeightTensor>;

// Where read_file puts what it reads: the root attributes, then each
// dataset in name order. An in-process read fills the store (StoreSink);
// the reading child streams to its parent (WireWriter).
struct FileSink {
  virtual ~FileSink() = default;
  virtual bool wants_tensors() const = 0;
  virtual void attrs(Attrs a) = 0;
  // Storage for dataset `name`'s n float32 values (n = 0 for another
  // dtype), valid until tensor_read().
  virtual float* tensor(const std::string& name, const std::string& dtype, const std::vector<int64_t>& shape,
                        size_t n) = 0;
  // The values are in.
  virtual void tensor_read() {}
};

// Reads the root attributes and (when the sink wants them) every dataset of
// the file, in this process. Throws Error like load().
void read_file(const std::string& path, FileSink& sink) {
  h5::Id file = open_weight_file(path);
  hsize_t file_bytes = 0;
  if (H5Fget_filesize(file.id, &file_bytes) < 0) throw Error(ErrorKind::BadWeights, "cannot size weight file: " + path);
  h5::Id root{H5Gopen2(file.id, "/", H5P_DEFAULT), H5Gclose};
  sink.attrs(h5::read_attrs(root.id));
  if (!sink.wants_tensors()) return;
  const std::string err = h5::for_each_dataset(root.id, [&](const h5::DatasetInfo& d) -> std::string {
    if (d.type_class == H5T_FLOAT && d.type_size == 4) {
      // The shape is the file's claim: it must be backed by the file before
      // anything is allocated. A corrupt header claiming 2^54 values made
      // the allocation throw std::bad_alloc (exit 1, "out of memory")
      // instead of BadWeights, and a claim of a few GB was allocated
      // before the read failed (found by tests/fuzz/fuzz_weights.cpp).
      const std::string claim = dataset_claim_problem(d, file_bytes);
      if (!claim.empty()) return claim;
      size_t n = 1;
      for (int64_t dim : d.shape) n *= size_t(dim);
      float* values = sink.tensor(d.name, "float32", d.shape, n);
      if (n > 0 && H5Dread(d.dataset, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, values) < 0)
        return std::string("cannot read dataset '") + d.name + "' (truncated file?)";
    } else {
      // Kept with its dtype so get() callers get a precise "wrong dtype" error.
      sink.tensor(d.name,
                  (d.type_class == H5T_FLOAT ? "float" : d.type_class == H5T_INTEGER ? "int" : "other") +
                      std::to_string(d.type_size * 8),
                  d.shape, 0);
    }
    sink.tensor_read();
    return "";
  });
  if (!err.empty()) throw Error(ErrorKind::BadWeights, "weight file " + path + ": " + err);
}

class StoreSink : public FileSink {
 public:
  StoreSink(Attrs& attrs, Tensors* tensors) : attrs_(attrs), tensors_(tensors) {}
  bool wants_tensors() const override { return tensors_ != nullptr; }
  void attrs(Attrs a) override { attrs_ = std::move(a); }
  float* tensor(const std::string& name, const std::string& dtype, const std::vector<int64_t>& shape,
                size_t n) override {
    WeightTensor& t = (*tensors_)[name];
    t.dtype = dtype;
    t.shape = shape;
    t.data.resize(n);
    return t.data.data();
  }

 private:
  Attrs& attrs_;
  Tensors* tensors_;
};

// What the reading child streams to its parent: records of one tag byte
// each, integers in host order (both ends are this binary).
//   'A' u64 count, then count x (str key, str value)  the root attributes
//   'T' str name, str dtype, u64 rank, rank x u64 dim, u64 n, n x f32
//   'E' u64 ErrorKind, str message                    what load() throws: Error
//   'M'                                               ... std::bad_alloc
//   'X' str what                                      ... another std::exception
//   'D'                                               done: everything was sent
// str = u64 length, then the bytes. The small fields are gathered and go out
// with the values that follow them (one write() per field woke the parent
// 2000 times for RAFT-small's 200 tensors); the values are read into one
// scratch buffer and written from there (a whole-message buffer cost the
// child a page fault per 4 KiB of weights).
class WireWriter : public FileSink {
 public:
  WireWriter(bool with_tensors, const ChildWrite& write) : with_tensors_(with_tensors), write_(write) {}
  bool wants_tensors() const override { return with_tensors_; }
  void attrs(Attrs a) override {
    tag('A');
    u64(a.size());
    for (const auto& kv : a) {
      str(kv.first);
      str(kv.second);
    }
  }
  float* tensor(const std::string& name, const std::string& dtype, const std::vector<int64_t>& shape,
                size_t n) override {
    tag('T');
    str(name);
    str(dtype);
    u64(shape.size());
    for (int64_t d : shape) u64(uint64_t(d));
    u64(n);
    scratch_.resize(std::max(scratch_.size(), n));
    pending_ = n;
    return scratch_.data();
  }
  void tensor_read() override {
    flush();
    write_(scratch_.data(), pending_ * sizeof(float));
    pending_ = 0;
  }
  void tag(char t) { put(&t, 1); }
  void u64(uint64_t v) { put(&v, sizeof v); }
  void str(const std::string& s) {
    u64(s.size());
    put(s.data(), s.size());
  }
  // Sends the gathered fields.
  void flush() {
    write_(fields_.data(), fields_.size());
    fields_.clear();
  }

 private:
  void put(const void* p, size_t n) { fields_.append(static_cast<const char*>(p), n); }
  bool with_tensors_;
  const ChildWrite& write_;
  std::string fields_;
  std::vector<float> scratch_;
  size_t pending_ = 0;
};

// The parent's side: reads the records as they come, within a budget of
// bytes (a child whose memory libhdf5 corrupted must not make the parent
// allocate what the file cannot back). Throws CutShort when the stream ends
// early or stalls: the child's exit then says why.
struct CutShort {};
class WireReader {
 public:
  WireReader(Child& child, size_t budget, int timeout_s, const std::string& path)
      : child_(child), budget_(budget), timeout_s_(timeout_s), path_(path) {}
  char tag() {
    char t;
    take(&t, 1);
    return t;
  }
  uint64_t u64() {
    uint64_t v;
    take(&v, sizeof v);
    return v;
  }
  std::string str() {
    const uint64_t n = u64();
    if (n > budget_) malformed();
    std::string s(n, '\0');
    take(s.data(), n);
    return s;
  }
  void floats(std::vector<float>& out, uint64_t n) {
    if (n > budget_ / sizeof(float)) malformed();
    out.resize(n);
    take(out.data(), n * sizeof(float));
  }
  [[noreturn]] void malformed() const {
    throw Error(ErrorKind::BadWeights, "weight file " + path_ + ": its reader's output is corrupt");
  }

 private:
  void take(void* dst, uint64_t n) {
    if (n > budget_) malformed();
    budget_ -= n;
    if (!child_.read_exact(dst, n, timeout_s_)) throw CutShort{};
  }
  Child& child_;
  size_t budget_;
  int timeout_s_;
  const std::string& path_;
};

// The reading child's timeout: seconds without a byte from it.
int hdf5_timeout_s() {
  const char* v = std::getenv("SHUTTERSCOPE_HDF5_TIMEOUT_S");
  const int t = v ? std::atoi(v) : 0;
  return t > 0 ? t : 30;
}

bool read_in_this_process() {
  const char* v = std::getenv("SHUTTERSCOPE_HDF5_IN_PROCESS");
  return v && std::string(v) == "1";
}

// Which file a path named when it was read: a read started for one file is
// not used for another that has replaced it since.
// (A file rewritten in place, to the same size, within the file system's
// timestamp granularity is not told apart.)
struct FileIdentity {
  dev_t dev = 0;
  ino_t ino = 0;
  off_t size = 0;
  int64_t mtime_ns = 0, ctime_ns = 0;
  bool operator==(const FileIdentity& o) const {
    return dev == o.dev && ino == o.ino && size == o.size && mtime_ns == o.mtime_ns && ctime_ns == o.ctime_ns;
  }
};

std::optional<FileIdentity> identify(const std::string& path) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) return std::nullopt;
  return FileIdentity{st.st_dev, st.st_ino, st.st_size, int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec,
                      int64_t(st.st_ctim.tv_sec) * 1000000000 + st.st_ctim.tv_nsec};
}

// read_file in a forked child (nn/child_process.h), so that a corrupt file
// on which libhdf5 itself crashes or hangs is a BadWeights error.
Child start_reader(const std::string& path, bool with_tensors) {
  return Child::start([path, with_tensors](const ChildWrite& write) {
    WireWriter wire(with_tensors, write);
    try {
      read_file(path, wire);
      wire.tag('D');
    } catch (const Error& e) {
      wire.tag('E');
      wire.u64(uint64_t(e.kind()));
      wire.str(e.what());
    } catch (const std::bad_alloc&) {
      wire.tag('M');
    } catch (const std::exception& e) {
      wire.tag('X');
      wire.str(e.what());
    }
    wire.flush();
  });
}

// Collects a reader's message into attrs and tensors (when not null), or
// throws what the read would have thrown in this process.
void finish_reader(Child& child, const std::string& path, const FileIdentity& id, Attrs& attrs, Tensors* tensors) {
  if (!child.started()) {  // nothing ran (no fork): read here
    StoreSink store(attrs, tensors);
    return read_file(path, store);
  }
  // What the child may send: its tensors are backed by the file (at most
  // 1032 times its bytes through deflate, dataset_claim_problem), plus
  // the names and attributes.
  const int timeout_s = hdf5_timeout_s();
  WireReader wire(child, size_t(id.size) * 1033 + (size_t(1) << 20), timeout_s, path);
  try {
    for (;;) {
      switch (wire.tag()) {
        case 'A':
          for (uint64_t n = wire.u64(); n > 0; --n) {
            std::string key = wire.str();
            attrs[key] = wire.str();
          }
          break;
        case 'T': {
          const std::string name = wire.str();
          WeightTensor t;
          t.dtype = wire.str();
          const uint64_t rank = wire.u64();
          if (rank > 64) wire.malformed();
          for (uint64_t i = 0; i < rank; ++i) t.shape.push_back(int64_t(wire.u64()));
          wire.floats(t.data, wire.u64());
          if (tensors) (*tensors)[name] = std::move(t);
          break;
        }
        case 'E': {
          const auto kind = static_cast<ErrorKind>(wire.u64());
          throw Error(kind, wire.str());
        }
        case 'M':
          throw std::bad_alloc();
        case 'X':
          throw std::runtime_error(wire.str());
        case 'D':
          child.finish(timeout_s);
          return;
        default:
          wire.malformed();
      }
    }
  } catch (const CutShort&) {
    throw Error(ErrorKind::BadWeights, "weight file " + path + " is corrupt: reading it, the HDF5 library " +
                                           child.finish(timeout_s).describe(timeout_s));
  }
}

// What this process knows of each weight file it has read, by path: the
// read prefetch started, until load() takes its tensors, and the root
// attributes of every file read, so that read_attrs() of a file already
// loaded (the reports, at the end of a run) forks no child. Entries are for
// one FileIdentity: a file replaced since is read anew. A prefetched read
// never used is killed at exit (Child's destructor).
struct KnownFile {
  FileIdentity id;
  std::optional<Child> reader;  // started by prefetch, not yet finished
  bool has_tensors = false;     // `tensors` holds the prefetched read's, for the next load()
  Attrs attrs;
  Tensors tensors;
};
std::mutex known_files_mutex;
std::map<std::string, KnownFile>& known_files() {
  static std::map<std::string, KnownFile> m;
  return m;
}

// The root attributes and (when tensors is not null) the tensors of the
// file at path, read by a child: the one prefetch started when it is for
// this very file, a new one otherwise. SHUTTERSCOPE_HDF5_IN_PROCESS=1 reads
// in this process instead (a debugger, the fuzzer's coverage); so does a
// failed fork().
void read_weight_file(const std::string& path, Attrs& attrs, Tensors* tensors) {
  StoreSink store(attrs, tensors);
  const std::optional<FileIdentity> id = identify(path);
  if (read_in_this_process() || !id) return read_file(path, store);  // read_file reports a missing file
  std::lock_guard<std::mutex> lock(known_files_mutex);
  auto it = known_files().find(path);
  if (it != known_files().end() && !(it->second.id == *id)) {
    known_files().erase(it);
    it = known_files().end();
  }
  if (it != known_files().end() && it->second.reader) {  // prefetched: finish it, whoever asks first
    KnownFile& k = it->second;
    try {
      finish_reader(*k.reader, path, *id, k.attrs, &k.tensors);
    } catch (...) {
      known_files().erase(it);
      throw;
    }
    k.reader.reset();
    k.has_tensors = true;
  }
  if (it != known_files().end() && (!tensors || it->second.has_tensors)) {
    KnownFile& k = it->second;
    attrs = k.attrs;
    if (tensors) {
      *tensors = std::move(k.tensors);
      k.tensors.clear();
      k.has_tensors = false;
    }
    return;
  }
  Child reader = start_reader(path, tensors != nullptr);
  finish_reader(reader, path, *id, attrs, tensors);
  KnownFile& k = known_files()[path];
  k.id = *id;
  k.attrs = attrs;
}

}  // namespace

void WeightStore::prefetch(const std::string& path) {
  const std::optional<FileIdentity> id = identify(path);
  if (read_in_this_process() || !id) return;
  std::lock_guard<std::mutex> lock(known_files_mutex);
  known_files().erase(path);  // a reader already running for it is killed
  KnownFile& k = known_files()[path];
  k.id = *id;
  k.reader.emplace(start_reader(path, true));
}

WeightStore WeightStore::load(const std::string& path) {
  WeightStore ws;
  ws.path_ = path;
  read_weight_file(path, ws.attrs_, &ws.tensors_);
  if (ws.attr("format") != "shutterscope-weights")
    throw Error(ErrorKind::BadWeights, "weight file " + path +
                                           " lacks format=shutterscope-weights; convert it with "
                                           "weights-tools/convert.py");
  if (ws.attr_int("format_version", -1) != 1)
    throw Error(ErrorKind::BadWeights, "weight file " + path + " has format_version " + ws.attr("format_version") +
                                           ", this build reads version 1");
  return ws;
}

std::map<std::string, std::string> WeightStore::read_attrs(const std::string& path) {
  Attrs attrs;
  read_weight_file(path, attrs, nullptr);
  return attrs;
}

WeightStore WeightStore::from_tensors(std::map<std::string, WeightTensor> tensors,
                                      std::map<std::string, std::string> attrs) {
  WeightStore ws;
  ws.path_ = "<memory>";
  ws.tensors_ = std::move(tensors);
  ws.attrs_ = std::move(attrs);
  return ws;
}

const WeightTensor& WeightStore::get(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw Error(ErrorKind::BadWeights, "weight file " + path_ + " has no tensor '" + name + "'");
  return it->second;
}

std::string WeightStore::attr(const std::string& key, const std::string& fallback) const {
  auto it = attrs_.find(key);
  return it == attrs_.end() ? fallback : it->second;
}

namespace {

// An attribute's text as a whole number: a value that is there but does not
// parse (or has trailing junk) is a corrupt file, not a missing attribute,
// whose fallback would let it pass a check.
template <class T, class Parse>
T parse_whole(const std::string& key, const std::string& text, const char* what, Parse parse) {
  size_t used = 0;
  T v{};
  try {
    v = parse(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size())
    throw Error(ErrorKind::BadWeights, "weight file attribute " + key + "='" + text + "' is not " + what);
  return v;
}

}  // namespace

long WeightStore::attr_int(const std::string& key, long fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  return parse_whole<long>(key, it->second, "an integer",
                           [](const std::string& s, size_t* used) { return std::stol(s, used); });
}

double WeightStore::attr_float(const std::string& key, double fallback) const {
  auto it = attrs_.find(key);
  if (it == attrs_.end()) return fallback;
  return parse_whole<double>(key, it->second, "a number",
                             [](const std::string& s, size_t* used) { return std::stod(s, used); });
}

void WeightStore::validate(const std::string& model, const std::string& variant, const Manifest& manifest) const {
  std::vector<std::string> problems;
  if (attr("model") != model)
    problems.push_back("model is '" + attr("model", "<none>") + "', expected '" + model + "'");
  if (!variant.empty() && attr("variant") != variant)
    problems.push_back("variant is '" + attr("variant", "<none>") + "', expected '" + variant + "'");
  std::set<std::string> expected;
  for (const auto& e : manifest) {
    expected.insert(e.name);
    auto it = tensors_.find(e.name);
    if (it == tensors_.end()) {
      problems.push_back("missing tensor " + e.name + " " + shape_str(e.shape));
      continue;
    }
    const WeightTensor& t = it->second;
    if (t.dtype != "float32") problems.push_back("tensor " + e.name + " has dtype " + t.dtype + ", expected float32");
    if (t.shape != e.shape)
      problems.push_back("tensor " + e.name + " has shape " + shape_str(t.shape) + ", expected " + shape_str(e.shape));
    size_t bad = 0;
    for (float v : t.data) bad += !std::isfinite(v);
    if (bad) problems.push_back("tensor " + e.name + " has " + std::to_string(bad) + " NaN/Inf values");
  }
  for (const auto& kv : tensors_)
    if (!expected.count(kv.first)) problems.push_back("extra tensor " + kv.first + " " + shape_str(kv.second.shape));
  if (problems.empty()) return;
  std::ostringstream msg;
  msg << "weight file " << path_ << " does not match the " << model << (variant.empty() ? "" : "-" + variant)
      << " manifest (" << problems.size() << " problem" << (problems.size() > 1 ? "s" : "") << "): ";
  for (size_t i = 0; i < problems.size(); ++i) msg << (i ? "; " : "") << problems[i];
  throw Error(ErrorKind::BadWeights, msg.str());
}

}  // namespace ss::nn
