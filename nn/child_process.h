// Runs a piece of work in a forked child process and hands its output back,
// so that a library fault on untrusted input (a segfault, an abort, a hang)
// ends the child, not the tool. The weight store reads every HDF5 file this
// way: Debian's libhdf5 1.10.8 crashes or hangs on some corrupt files inside
// its own code (tests/fuzz/known_hdf5_crashes/), below anything we call.
#pragma once
#include <cstddef>
#include <functional>
#include <string>

namespace ss::nn {

// How a child run ended.
struct ChildResult {
  enum class End {
    Finished,  // work returned and the child exited 0
    Crashed,   // killed by a signal (`signal`)
    Failed,    // exited with a non-zero status (`exit_status`), e.g. a sanitizer's report
    Stalled,   // wrote nothing for the whole timeout and was killed
    Stopped,   // went on writing more than 1 MiB after the parent's last read, and was killed
    NoFork,    // fork() or pipe() failed (`error` says why); nothing ran
  };
  End end = End::NoFork;
  int signal = 0;
  int exit_status = 0;
  std::string error;
  // One phrase for a message: "crashed (signal 11, Segmentation fault)", ...
  std::string describe(int timeout_s) const;
};

using ChildWrite = std::function<void(const void* bytes, size_t n)>;

// A forked child that runs `work(write)`, where write(bytes, n) sends bytes
// to the parent through a pipe, then _exits (0 when work returns, 1 when it
// throws: work should report its own errors through write). start()
// returns at once, so the parent can go on while the child works. The
// parent reads what the child wrote with read_exact, as it comes (no
// buffer of the whole output on either side), then finish() reaps the
// child and says how it ended. A child never finished is killed and reaped
// by the destructor. The child must not use threads it did not start
// itself (only the forking thread exists there); OpenMP is not touched.
// Memory mapped MADV_DONTFORK (the tensors, nn/tensor.cpp) is absent there.
class Child {
 public:
  static Child start(const std::function<void(const ChildWrite&)>& work);
  bool started() const { return pid_ > 0; }
  // Reads exactly n bytes. False when the child closed its end first, or
  // wrote nothing for timeout_s seconds (then finish() says Stalled).
  bool read_exact(void* dst, size_t n, int timeout_s);
  // Waits for the child to close its end (discarding what it still
  // writes, up to 1 MiB), reaps it and says how it ended; it is killed when
  // it stalls for timeout_s seconds or writes more. Call it after the
  // parent has read a whole message, or when read_exact failed. A parent
  // that rejects what it read just drops the Child (the destructor kills).
  ChildResult finish(int timeout_s);
  Child(Child&& o) noexcept;
  Child& operator=(Child&&) = delete;
  Child(const Child&) = delete;
  ~Child();

 private:
  Child() = default;
  // One read of up to n bytes: 0 when the child has closed its end
  // (at_end_) or wrote nothing for timeout_s seconds (stalled_).
  size_t read_some(void* dst, size_t n, int timeout_s);
  int pid_ = -1;  // -1: not started (error_ says why) or already reaped
  int read_fd_ = -1;
  bool stalled_ = false;
  bool at_end_ = false;  // the child closed its end
  std::string error_;
};

}  // namespace ss::nn
