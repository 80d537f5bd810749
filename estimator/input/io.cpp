#include "estimator/input/io.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdlib>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "estimator/input/image_codec.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/media.h"

namespace ss::io {

ss::RgbImage load_rgb(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error(ErrorKind::InputMissing, "no such file: " + path);
  if (std::filesystem::is_directory(path)) throw Error(ErrorKind::BadInput, "expected an image, got a directory: " + path);
  BgrPixels px;
  bool ok = decode_builtin(path, px) == CodecResult::Ok;
  if (!ok) ok = media::image_module().imread(path, px);  // any other format, or a variant ours leaves to OpenCV
  if (!ok) throw Error(ErrorKind::BadInput, "cannot decode image (unsupported or corrupt): " + path);
  ss::RgbImage img;
  img.width = px.width;
  img.height = px.height;
  img.rgb = std::move(px.bgr);
  for (size_t i = 0; i + 2 < img.rgb.size(); i += 3) std::swap(img.rgb[i], img.rgb[i + 2]);
  return img;
}

bool write_image_file(const ss::RgbImage& img, const std::string& path) {
  std::vector<uint8_t> bgr(img.rgb);
  for (size_t i = 0; i + 2 < bgr.size(); i += 3) std::swap(bgr[i], bgr[i + 2]);
  switch (encode_builtin(path, bgr.data(), img.width, img.height)) {
    case CodecResult::Ok:
      return true;
    case CodecResult::Corrupt:
      return false;
    case CodecResult::NotHandled:
      break;
  }
  return media::image_module().imwrite(path, bgr.data(), img.width, img.height);
}

namespace {

namespace fs = std::filesystem;

fs::path writable_parent(const fs::path& p) {
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  if (!fs::is_directory(dir)) throw Error(ErrorKind::OutputFailed, "output directory does not exist: " + dir.string());
  if (access(dir.c_str(), W_OK) != 0) throw Error(ErrorKind::OutputFailed, "output directory is not writable: " + dir.string());
  return dir;
}

[[noreturn]] void output_failed(const std::string& what, int err) {
  throw Error(ErrorKind::OutputFailed, what + ": " + (err ? std::strerror(err) : "write error") +
                                           (err == ENOSPC || err == EDQUOT || err == EFBIG ? " (disk full?)" : ""));
}

bool same_file(const struct stat& a, const struct stat& b) { return a.st_dev == b.st_dev && a.st_ino == b.st_ino; }

bool is_stdout_file(const struct stat& st) {
  struct stat out {};
  return ::fstat(1, &out) == 0 && same_file(st, out);
}

// The file a (possibly dangling) symlink chain ends at.
std::string resolve_links(const std::string& path) {
  fs::path p(path);
  for (int hop = 0; hop < 40; ++hop) {
    std::error_code ec;
    if (!fs::is_symlink(fs::symlink_status(p, ec))) return p.string();
    const fs::path to = fs::read_symlink(p, ec);
    if (ec) output_failed("cannot follow the link " + path, ec.value());
    p = to.is_absolute() ? to : p.parent_path() / to;
  }
  output_failed("cannot follow the link " + path, ELOOP);
}

bool process_alive(long pid) { return pid > 0 && (::kill(pid_t(pid), 0) == 0 || errno == EPERM); }

// ".STEM.tmpPID.EXT" of a process that no longer exists: what a SIGKILL
// inside the short write phase leaves behind.
void remove_stale_temps(const fs::path& dir, const std::string& stem, const std::string& ext) {
  const std::string prefix = "." + stem + ".tmp";
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() + ext.size() || name.compare(0, prefix.size(), prefix) != 0 ||
        name.compare(name.size() - ext.size(), ext.size(), ext) != 0)
      continue;
    std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - ext.size());
    if (digits.size() > 4 && digits.compare(digits.size() - 4, 4, ".old") == 0) digits.resize(digits.size() - 4);
    if (digits.empty() || digits.size() > 9 || !std::all_of(digits.begin(), digits.end(), ::isdigit)) continue;
    if (!process_alive(std::stol(digits))) fs::remove(it->path(), ec);
  }
}

// Writes all n bytes, through partial writes and EINTR; 0, or the errno of
// the write that failed.
int write_fully(int fd, const char* p, size_t n) {
  while (n > 0) {
    const ssize_t k = ::write(fd, p, n);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return k < 0 ? errno : EIO;
    p += k;
    n -= size_t(k);
  }
  return 0;
}

void write_all(int fd, const char* p, size_t n, const std::string& what) {
  if (const int err = write_fully(fd, p, n)) output_failed(what, err);
}

// The hidden name beside `target` that this process stages it under:
// ".STEM.tmpPID[TAG].EXT" (remove_stale_temps reads the PID back).
std::string hidden_temp_name(const fs::path& target, const std::string& tag) {
  return (target.parent_path() / ("." + target.stem().string() + ".tmp" + std::to_string(getpid()) + tag +
                                  target.extension().string()))
      .string();
}

void fsync_path(const std::string& path, int flags, const std::string& what) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) output_failed(what, errno);
  const int rc = ::fsync(fd), err = errno;
  ::close(fd);
  // A folder's fsync is refused by some file systems (EINVAL): nothing to flush there.
  if (rc != 0 && !(err == EINVAL && (flags & O_DIRECTORY))) output_failed(what, err);
}

// The bytes of a staged temporary, copied to a stream target in checked writes.
void stream_file(const std::string& tmp, const OutputPlace& place) {
  const int in = ::open(tmp.c_str(), O_RDONLY | O_CLOEXEC);
  if (in < 0) output_failed("cannot read back the staged " + place.path, errno);
  const int out = place.is_stdout ? 1 : ::open(place.path.c_str(), O_WRONLY | O_CLOEXEC);
  if (out < 0) {
    const int err = errno;
    ::close(in);
    output_failed("cannot open " + place.path, err);
  }
  std::vector<char> buf(1 << 16);
  try {
    for (;;) {
      const ssize_t k = ::read(in, buf.data(), buf.size());
      if (k < 0 && errno == EINTR) continue;
      if (k < 0) output_failed("cannot read back the staged " + place.path, errno);
      if (k == 0) break;
      write_all(out, buf.data(), size_t(k), "cannot write " + place.path);
    }
  } catch (...) {
    ::close(in);
    if (out != 1) ::close(out);
    throw;
  }
  ::close(in);
  if (out != 1 && ::close(out) != 0) output_failed("cannot write " + place.path, errno);
}

bool g_stdout_claimed = false;
thread_local OutputBatch* g_current_batch = nullptr;

// A std::streambuf over a file descriptor whose every write(2) is checked;
// the first failure's errno is kept for the message.
class CheckedFdBuf : public std::streambuf {
 public:
  explicit CheckedFdBuf(int fd) : fd_(fd), buf_(1 << 16) { setp(buf_.data(), buf_.data() + buf_.size()); }
  int error() const { return err_; }
  bool flush_all() { return sync() == 0; }

 protected:
  int overflow(int c) override {
    if (sync() != 0) return traits_type::eof();
    if (c != traits_type::eof()) {
      *pptr() = char(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  int sync() override {
    if (err_ || (err_ = write_fully(fd_, pbase(), size_t(pptr() - pbase())))) return -1;
    setp(buf_.data(), buf_.data() + buf_.size());
    return 0;
  }

 private:
  int fd_;
  int err_ = 0;
  std::vector<char> buf_;
};

}  // namespace

OutputPlace place_of(const std::string& path) {
  OutputPlace p;
  p.path = path;
  if (path == "-") {
    p.kind = OutputKind::Stream;
    p.is_stdout = true;
    return p;
  }
  p.target = resolve_links(path);
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    if (errno != ENOENT) output_failed("cannot use " + path + " as an output", errno);
    return p;  // a new file
  }
  if (S_ISDIR(st.st_mode)) throw Error(ErrorKind::OutputFailed, "output path is a directory: " + path);
  p.is_stdout = is_stdout_file(st);
  if (S_ISFIFO(st.st_mode) || S_ISCHR(st.st_mode) || p.is_stdout) {
    p.kind = OutputKind::Stream;
    return p;
  }
  if (!S_ISREG(st.st_mode))
    throw Error(ErrorKind::OutputFailed, "output path is neither a file, a FIFO nor a character device: " + path);
  return p;
}

void check_output_file(const std::string& path) {
  const OutputPlace p = place_of(path);
  if (p.kind == OutputKind::Stream) {
    if (p.is_stdout) g_stdout_claimed = true;
    else if (access(path.c_str(), W_OK) != 0) output_failed("output is not writable: " + path, errno);
    return;
  }
  writable_parent(p.target);
}

void check_output_folder(const std::string& path) {
  if (!fs::exists(path)) {
    writable_parent(path);
    return;
  }
  if (!fs::is_directory(path)) throw Error(ErrorKind::OutputFailed, "output folder path exists and is not a folder: " + path);
  if (access(path.c_str(), W_OK) != 0) throw Error(ErrorKind::OutputFailed, "output folder is not writable: " + path);
}

std::ostream& console() { return g_stdout_claimed ? std::cerr : std::cout; }
bool stdout_claimed() { return g_stdout_claimed; }
void release_stdout() { g_stdout_claimed = false; }

std::string lower_extension(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

std::string temp_path_for(const std::string& path) {
  const OutputPlace place = place_of(path);
  static std::atomic<unsigned> serial{0};
  if (place.kind == OutputKind::Stream) {
    const char* env = std::getenv("TMPDIR");
    const fs::path dir = env && *env ? fs::path(env) : fs::temp_directory_path();
    // The extension picks a writer's format; a stream that has none ("-",
    // /dev/stdout) gets PNG from the image writers, and the others ignore it.
    const std::string ext = lower_extension(path).empty() ? ".png" : lower_extension(path);
    return (dir / (".shutterscope.tmp" + std::to_string(getpid()) + "-" + std::to_string(serial++) + ext)).string();
  }
  const fs::path target(place.target);
  const fs::path dir = writable_parent(target);
  remove_stale_temps(dir, target.stem().string(), target.extension().string());
  // Keep the extension last so format-by-extension writers (OpenCV) still work.
  return hidden_temp_name(dir / target.filename(), "");
}

std::string open_temp_for(const std::string& path) {
  const std::string tmp = temp_path_for(path);
  track_temp(tmp);
  return tmp;
}

void discard_temp(const std::string& tmp) {
  std::remove(tmp.c_str());
  untrack_temp(tmp);
}

struct OutputBatch::Staged {
  OutputPlace place;
  std::string tmp;
  std::string backup;  // a second link to the file it replaced ("" when there was none)
  bool renamed = false;
  bool streamed = false;
};

OutputBatch::OutputBatch() : outer_(g_current_batch) { g_current_batch = this; }

OutputBatch::~OutputBatch() {
  g_current_batch = outer_;
  if (committed_) return;
  for (const Staged& s : staged_) discard_temp(s.tmp);
  std::error_code ec;
  for (auto it = made_folders_.rbegin(); it != made_folders_.rend(); ++it) fs::remove(*it, ec);
}

void OutputBatch::make_folder(const std::string& path) {
  std::vector<fs::path> fresh;
  for (fs::path p = fs::absolute(path); !p.empty() && !fs::exists(p); p = p.parent_path()) fresh.push_back(p);
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) output_failed("cannot create the folder " + path, ec.value());
  for (const fs::path& p : fresh) made_folders_.push_back(p.string());  // innermost first: removed first
  std::reverse(made_folders_.end() - long(fresh.size()), made_folders_.end());
}

void OutputBatch::add(const std::string& path, const std::string& tmp) {
  Staged s{place_of(path), tmp, ""};
  for (const Staged& o : staged_) {
    const bool both_stdout = o.place.is_stdout && s.place.is_stdout;
    const bool same_target = s.place.kind == OutputKind::File && o.place.kind == OutputKind::File &&
                             fs::weakly_canonical(o.place.target) == fs::weakly_canonical(s.place.target);
    if (both_stdout || same_target) {
      discard_temp(tmp);
      throw Error(ErrorKind::OutputFailed, "two outputs go to the same place: " + o.place.path + " and " + path);
    }
  }
  staged_.push_back(std::move(s));
}

bool OutputBatch::roll_back() {
  bool restored = true;
  for (auto it = staged_.rbegin(); it != staged_.rend(); ++it) {
    Staged& s = *it;
    if (s.renamed) {
      const int rc = s.backup.empty() ? std::remove(s.place.target.c_str())
                                      : std::rename(s.backup.c_str(), s.place.target.c_str());
      restored = restored && rc == 0;
    } else if (!s.backup.empty()) {
      std::remove(s.backup.c_str());
    }
    untrack_temp(s.backup);
  }
  return restored;
}

// What a failed commit says beyond its cause.
std::string OutputBatch::failure_note(bool restored) const {
  std::string streamed;
  for (const Staged& s : staged_)
    if (s.streamed) streamed += (streamed.empty() ? "" : ", ") + s.place.path;
  std::string note = restored ? "; no file was changed" : "; the old files could not all be put back";
  if (!streamed.empty()) note += " (already streamed: " + streamed + ")";
  return note;
}

void OutputBatch::rename_into_place(Staged& s) {
  fsync_path(s.tmp, O_RDONLY, "cannot write " + s.place.path);
  if (fs::exists(s.place.target)) {
    s.backup = hidden_temp_name(s.place.target, ".old");
    track_temp(s.backup);
    if (::link(s.place.target.c_str(), s.backup.c_str()) != 0) {
      const int err = errno;
      untrack_temp(s.backup);
      s.backup.clear();
      output_failed("cannot keep the old " + s.place.path + " while writing it", err);
    }
  }
  if (std::rename(s.tmp.c_str(), s.place.target.c_str()) != 0) output_failed("cannot write " + s.place.path, errno);
  s.renamed = true;
  untrack_temp(s.tmp);
  const fs::path dir = fs::path(s.place.target).parent_path();
  fsync_path(dir.empty() ? "." : dir.string(), O_RDONLY | O_DIRECTORY, "cannot write " + s.place.path);
}

void OutputBatch::commit() {
  if (committed_) return;  // a verdict's report, committed before the finding is thrown
  stop_if_interrupted();
  // Files first, each old one kept under a second name until all are in
  // place; then the streams, which cannot be taken back once written.
  try {
    for (Staged& s : staged_)
      if (s.place.kind == OutputKind::File) rename_into_place(s);
    for (Staged& s : staged_)
      if (s.place.kind == OutputKind::Stream) {
        stream_file(s.tmp, s.place);
        s.streamed = true;
      }
  } catch (const Error& e) {
    const bool restored = roll_back();
    throw Error(ErrorKind::OutputFailed, std::string(e.what()) + failure_note(restored));
  }
  for (Staged& s : staged_) {
    if (s.place.kind == OutputKind::Stream) discard_temp(s.tmp);
    if (!s.backup.empty()) discard_temp(s.backup);
  }
  committed_ = true;
}

void make_output_folder(const std::string& path) {
  if (g_current_batch) return g_current_batch->make_folder(path);
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) output_failed("cannot create the folder " + path, ec.value());
}

void deliver(const std::string& path, const std::string& tmp) {
  if (g_current_batch) return g_current_batch->add(path, tmp);
  OutputBatch one;
  one.add(path, tmp);
  one.commit();
}

void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write) {
  const std::string tmp = open_temp_for(path);
  try {
    write(tmp);
  } catch (...) {
    discard_temp(tmp);
    throw;
  }
  deliver(path, tmp);
}

void write_stream_atomically(const std::string& path, const std::function<void(std::ostream&)>& body) {
  write_atomically(path, [&](const std::string& tmp) {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
    if (fd < 0) output_failed("cannot create " + path, errno);
    CheckedFdBuf buf(fd);
    std::ostream f(&buf);
    try {
      body(f);
    } catch (...) {
      ::close(fd);
      throw;
    }
    const bool flushed = buf.flush_all();
    const int err = buf.error();
    if (::close(fd) != 0 && flushed) output_failed("cannot write " + path, errno);
    if (!flushed || f.bad()) output_failed("cannot write " + path, err);
  });
}

void write_json(const std::string& path, const nlohmann::json& j) {
  write_stream_atomically(path, [&](std::ostream& f) { f << j.dump(2) << "\n"; });
}

void save_rgb(const ss::RgbImage& img, const std::string& path) {
  write_atomically(path, [&](const std::string& tmp) {
    if (!write_image_file(img, tmp)) throw Error(ErrorKind::OutputFailed, "cannot write image " + path);
  });
}

void write_flo(const std::string& path, const nn::Tensor& flow) {
  if (flow.c() != 2) throw Error(ErrorKind::Internal, "write_flo expects (2,H,W), got " + flow.shape().str());
  write_stream_atomically(path, [&](std::ostream& f) {
    const float tag = 202021.25f;
    const int32_t w = flow.w(), h = flow.h();
    f.write(reinterpret_cast<const char*>(&tag), 4);
    f.write(reinterpret_cast<const char*>(&w), 4);
    f.write(reinterpret_cast<const char*>(&h), 4);
    std::vector<float> row(size_t(w) * 2);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        row[2 * x] = flow.at(0, y, x);
        row[2 * x + 1] = flow.at(1, y, x);
      }
      f.write(reinterpret_cast<const char*>(row.data()), std::streamsize(row.size() * 4));
      if (!f) return;  // the failure is reported once the stream is closed
    }
  });
}

nn::Tensor read_flo(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw Error(ErrorKind::InputMissing, "cannot open flow file: " + path);
  float tag = 0;
  int32_t w = 0, h = 0;
  f.read(reinterpret_cast<char*>(&tag), 4);
  f.read(reinterpret_cast<char*>(&w), 4);
  f.read(reinterpret_cast<char*>(&h), 4);
  if (!f || tag != 202021.25f || w <= 0 || h <= 0 || w > 100000 || h > 100000)
    throw Error(ErrorKind::BadInput, "not a Middlebury .flo file: " + path);
  // The header's size against the file's before anything is allocated: a
  // 12-byte file whose header says 100000 x 100000 would otherwise allocate
  // 80 GB (and fail with an internal out-of-memory error, or take the
  // machine's memory) before the first row is found missing.
  const int64_t need = int64_t(w) * int64_t(h) * 8;
  f.seekg(0, std::ios::end);
  const int64_t have = int64_t(f.tellg()) - 12;
  f.seekg(12);
  if (!f || have < need)
    throw Error(ErrorKind::BadInput, "truncated .flo file: " + path + " (its header says " + std::to_string(w) + "x" +
                                         std::to_string(h) + ", " + std::to_string(need) + " bytes of flow; it has " +
                                         std::to_string(std::max<int64_t>(have, 0)) + ")");
  nn::Tensor t = nn::Tensor::zeros({2, h, w});
  std::vector<float> row(size_t(w) * 2);
  for (int y = 0; y < h; ++y) {
    f.read(reinterpret_cast<char*>(row.data()), std::streamsize(row.size() * 4));
    if (!f) throw Error(ErrorKind::BadInput, "truncated .flo file: " + path);
    for (int x = 0; x < w; ++x) {
      t.at(0, y, x) = row[2 * x];
      t.at(1, y, x) = row[2 * x + 1];
    }
  }
  return t;
}

}  // namespace ss::io
