#include "nn/child_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstring>

namespace ss::nn {

std::string ChildResult::describe(int timeout_s) const {
  switch (end) {
    case End::Finished:
      return "finished";
    case End::Crashed:
      return "crashed (signal " + std::to_string(signal) + ", " + strsignal(signal) + ")";
    case End::Failed:
      return "failed (exit status " + std::to_string(exit_status) + ")";
    case End::Stalled:
      return "made no progress for " + std::to_string(timeout_s) + " s and was stopped";
    case End::Stopped:
      return "went on writing after its message and was stopped";
    case End::NoFork:
      return "could not be started (" + error + ")";
  }
  return "?";
}

namespace {

// Writes all n bytes to fd, or _exits the child: a parent that stopped
// reading has already decided the outcome.
void write_all_or_exit(int fd, const void* bytes, size_t n) {
  const char* p = static_cast<const char*>(bytes);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) _exit(1);
    p += w;
    n -= size_t(w);
  }
}

// Waits for pid, retrying on EINTR; its wait status.
int reap(pid_t pid) {
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return status;
}

}  // namespace

Child Child::start(const std::function<void(const ChildWrite&)>& work) {
  Child c;
  int fds[2];
  // O_CLOEXEC: a program this process runs later (a shell, a helper) must
  // not hold the write end, or the read would not see the child's end.
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    c.error_ = std::string("pipe: ") + std::strerror(errno);
    return c;
  }
  const pid_t pid = ::fork();
  if (pid < 0) {
    c.error_ = std::string("fork: ") + std::strerror(errno);
    ::close(fds[0]);
    ::close(fds[1]);
    return c;
  }
  if (pid == 0) {  // the child: only this thread exists here
    // A terminal's Ctrl-C reaches the whole process group: the parent
    // decides when to stop, and a child that outlives it dies on its next
    // write to the closed pipe.
    std::signal(SIGINT, SIG_IGN);
    std::signal(SIGTERM, SIG_IGN);
    ::close(fds[0]);
    const int out = fds[1];
    int status = 0;
    try {
      work([out](const void* bytes, size_t n) { write_all_or_exit(out, bytes, n); });
    } catch (...) {
      status = 1;
    }
    ::close(out);
    _exit(status);  // not exit(): no atexit handlers, no flush of the parent's stdio buffers
  }
  ::close(fds[1]);
  c.pid_ = pid;
  c.read_fd_ = fds[0];
  // A pipe of 1 MiB (Linux's default limit for a user) rather than 64 KiB:
  // a child that works while the parent is busy elsewhere gets further
  // before it waits for the parent to read.
#ifdef F_SETPIPE_SZ
  ::fcntl(c.read_fd_, F_SETPIPE_SZ, 1 << 20);
#endif
  return c;
}

Child::Child(Child&& o) noexcept
    : pid_(o.pid_), read_fd_(o.read_fd_), stalled_(o.stalled_), at_end_(o.at_end_), error_(std::move(o.error_)) {
  o.pid_ = -1;
  o.read_fd_ = -1;
}

Child::~Child() {
  if (read_fd_ >= 0) ::close(read_fd_);
  if (pid_ > 0) {
    ::kill(pid_, SIGKILL);
    reap(pid_);
  }
}

size_t Child::read_some(void* dst, size_t n, int timeout_s) {
  while (read_fd_ >= 0 && !stalled_ && !at_end_) {
    pollfd pf{read_fd_, POLLIN, 0};
    const int ready = ::poll(&pf, 1, timeout_s * 1000);
    if (ready < 0 && errno == EINTR) continue;
    if (ready == 0) {
      stalled_ = true;
      break;
    }
    const ssize_t got = ::read(read_fd_, dst, n);
    if (got < 0 && errno == EINTR) continue;
    if (got > 0) return size_t(got);
    at_end_ = true;  // the child closed its end (or the pipe failed): its exit status decides
  }
  return 0;
}

bool Child::read_exact(void* dst, size_t n, int timeout_s) {
  char* p = static_cast<char*>(dst);
  while (n > 0) {
    const size_t got = read_some(p, n, timeout_s);
    if (got == 0) return false;
    p += got;
    n -= got;
  }
  return true;
}

ChildResult Child::finish(int timeout_s) {
  ChildResult r;
  if (pid_ <= 0) {
    r.error = error_.empty() ? "already finished" : error_;
    return r;
  }
  // Wait for the child to close its end, discarding what it still writes
  // (at most 1 MiB: a child that goes on writing is stopped).
  bool killed = false;
  char scratch[4096];
  for (size_t discarded = 0; discarded <= (size_t(1) << 20);) {
    const size_t got = read_some(scratch, sizeof scratch, timeout_s);
    if (got == 0) break;  // the end, or a stall
    discarded += got;
  }
  if (!at_end_) {
    ::kill(pid_, SIGKILL);
    killed = true;
  }
  ::close(read_fd_);
  read_fd_ = -1;
  const int status = reap(pid_);
  pid_ = -1;
  if (killed) {
    r.end = stalled_ ? ChildResult::End::Stalled : ChildResult::End::Stopped;
  } else if (WIFSIGNALED(status)) {
    r.end = ChildResult::End::Crashed;
    r.signal = WTERMSIG(status);
  } else if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    r.end = ChildResult::End::Failed;
    r.exit_status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  } else {
    r.end = ChildResult::End::Finished;
  }
  return r;
}

}  // namespace ss::nn
