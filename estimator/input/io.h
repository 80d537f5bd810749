// File I/O shared by the commands: images in, atomic file writes out.
#pragma once
#include <functional>
#include <iosfwd>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "core/image.h"
#include "nn/tensor.h"

namespace ss::io {

// Reads an image as 8-bit RGB: the pixels cv::imread(IMREAD_COLOR) gives.
// PNG and binary PPM/PGM are decoded without OpenCV's imgcodecs
// (image_codec.h); other formats load it (media.h). Throws
// Error(InputMissing) if the file is absent, Error(BadInput) if it is not a
// decodable image.
ss::RgbImage load_rgb(const std::string& path);
// Writes an RGB image atomically, in the format of the extension (.png and
// .ppm without imgcodecs, the same bytes cv::imwrite writes).
void save_rgb(const ss::RgbImage& img, const std::string& path);
// The same, written in place (for a file inside a temporary folder).
// Returns false when the image cannot be written.
bool write_image_file(const ss::RgbImage& img, const std::string& path);

// ---- Outputs: one policy for every writer (docs/ROBUSTNESS.md, "Output policy") ----
//
// Where an output path leads decides how it is written:
//  - a regular file, or a name that does not exist yet: into a temporary
//    file in the same folder, every write and the close checked, fsync'd,
//    renamed over the target, the folder fsync'd. A failure keeps the old
//    file and removes the temporary.
//  - a symlink: the same, at the file it points to, so the link stays.
//  - "-" (standard output), a FIFO or a character device: streamed, every
//    write checked; never removed, renamed or replaced.
// A command's outputs are committed together (OutputBatch): all of them, or
// none and the old files restored.
enum class OutputKind { File, Stream };
struct OutputPlace {
  std::string path;    // as given
  std::string target;  // File: the file the bytes end up in (symlinks resolved)
  OutputKind kind = OutputKind::File;
  bool is_stdout = false;  // "-", or the same file as this process's standard output
};
// Throws Error(OutputFailed) for a directory, a socket or a block device.
OutputPlace place_of(const std::string& path);

// Every command checks its outputs with these before any compute, so a bad
// path fails at once and leaves nothing behind. Error(OutputFailed) names
// the problem: a missing or read-only directory, a file path that is a
// directory, a folder path that is a file. An output that is standard
// output claims it (console()).
void check_output_file(const std::string& path);
void check_output_folder(const std::string& path);  // an existing writable folder, or one a writable parent can hold
// Where results and findings are printed: stdout, or stderr once an output
// of this command streams to stdout (`--json -`), so that the stream stays
// the document alone.
std::ostream& console();
bool stdout_claimed();
void release_stdout();  // for tests that run several commands in one process

// A path's extension with its dot, lower-cased (".png"; "" when it has
// none): what the readers and writers choose a format by.
std::string lower_extension(const std::string& path);

// The outputs of one command, committed together. While a batch is alive
// it is its thread's current batch, and every write_* below stages into it
// instead of committing at once. commit() renames the staged files over
// their targets (keeping a link to each old file until all are in place),
// then streams the stream outputs; any failure puts the old files back and
// throws Error(OutputFailed) saying what was and was not written. A batch
// destroyed uncommitted (an error, an interrupt) removes every temporary
// and every folder it created.
class OutputBatch {
 public:
  OutputBatch();
  ~OutputBatch();
  OutputBatch(const OutputBatch&) = delete;
  OutputBatch& operator=(const OutputBatch&) = delete;
  void commit();
  // A folder the command's outputs go into; created now if absent, and
  // removed again if the batch is not committed.
  void make_folder(const std::string& path);
  struct Staged;

 private:
  friend void deliver(const std::string& path, const std::string& tmp);
  void add(const std::string& path, const std::string& tmp);
  void rename_into_place(Staged& s);
  bool roll_back();  // true when every old file is back
  std::string failure_note(bool restored) const;
  std::vector<Staged> staged_;
  std::vector<std::string> made_folders_;
  OutputBatch* outer_ = nullptr;
  bool committed_ = false;
};

// A folder for outputs: made through the current batch (so an uncommitted
// batch removes it again), or at once without one.
void make_output_folder(const std::string& path);

// A temporary file for `path`'s bytes: a hidden name in the target's folder
// for a file (so the rename is atomic), a private one in $TMPDIR for a
// stream. Registered so that an interrupt removes it. Temporaries of this
// tool left in that folder by a killed process (SIGKILL) are removed here.
std::string open_temp_for(const std::string& path);
// Hands a written temporary to the current batch, or commits it at once.
void deliver(const std::string& path, const std::string& tmp);
// Removes a temporary that will not be delivered.
void discard_temp(const std::string& tmp);
// The temporary name write_atomically writes `path` under, for writers that
// keep their file open across a computation (the audit trace).
std::string temp_path_for(const std::string& path);

// Writes `path` by calling write(tmp_path) on a temporary and delivering it.
// Throws Error(OutputFailed).
void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write);
// write_atomically for stream writers: body(stream) writes into the
// temporary through checked write(2) calls; the close and the fsync are
// checked too, so a disk that fills up at the last flush is an error,
// never a short file under the final name.
void write_stream_atomically(const std::string& path, const std::function<void(std::ostream&)>& body);
// A JSON document (indent 2, trailing newline) through write_atomically.
void write_json(const std::string& path, const nlohmann::json& j);

// Middlebury .flo: float32 tag 202021.25, int32 width, height, then (u,v) pairs.
void write_flo(const std::string& path, const nn::Tensor& flow /* (2,H,W) */);
nn::Tensor read_flo(const std::string& path);

}  // namespace ss::io
