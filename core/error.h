// Error type shared by every layer (core/ is below kernels/). Each error carries a category
// so the CLI can map it to a distinct exit code without parsing messages.
#pragma once
#include <stdexcept>
#include <string>

namespace ss {

enum class ErrorKind {
  Internal = 1,        // a bug: should never reach a user
  Usage = 2,           // bad command-line arguments
  InputMissing = 3,    // a file that does not exist or cannot be opened
  BadWeights = 4,      // weight file corrupt, wrong variant, manifest mismatch
  BadInput = 5,        // readable input with unusable content (sizes, too small, one frame)
  NoEstimate = 6,      // the method ran but no frame gave an estimate
  OutputFailed = 7,    // an output file or directory cannot be written
  Inconsistent = 8,    // the method ran, and the evidence contradicts its assumptions (blur the motion cannot explain)
  Suspicious = 9,      // tamper: some segment's exposure fraction disagrees with the reference (edited footage?)
  Unsupported = 10,    // this build lacks what the input needs (SHUTTERSCOPE_VIDEO=OFF given a video, ...)
  Interrupted = 130,   // SIGINT: the shell's 128 + 2, so scripts see what a killed tool would give
  Terminated = 143,    // SIGTERM: 128 + 15
};

// Exit codes are part of the CLI contract (documented in README.md).
inline int exit_code(ErrorKind k) { return static_cast<int>(k); }

class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& msg) : std::runtime_error(msg), kind_(kind) {}
  ErrorKind kind() const { return kind_; }

 private:
  ErrorKind kind_;
};

// The method's answer when it is not a number: a verdict ("insufficient
// blur", "blur and motion disagree", tamper's "suspicious"). The tool
// worked, so the CLI prints it as a finding, not an error, with its kind's
// exit code, and the command's outputs are committed.
class Finding : public Error {
 public:
  using Error::Error;
};

}  // namespace ss
