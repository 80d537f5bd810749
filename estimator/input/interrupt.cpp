#include "estimator/input/interrupt.h"

#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstring>
#include <mutex>

#include "core/error.h"

namespace ss::io {
namespace {

constexpr int kSlots = 64;
constexpr size_t kPathMax = 4096;
// A slot is written only while its flag is 0 and published by setting it to
// 1, so the handler never reads a half-written path.
char slot_path[kSlots][kPathMax];
std::atomic<int> slot_used[kSlots];
std::mutex* slots_mutex() {
  static std::mutex m;
  return &m;
}
volatile std::sig_atomic_t pending = 0;

extern "C" void on_stop_signal(int sig) {
  if (pending == 0) {
    pending = sig;
    return;
  }
  for (int i = 0; i < kSlots; ++i)
    if (slot_used[i].load(std::memory_order_acquire) == 1) ::unlink(slot_path[i]);
  static const char msg[] = "shutterscope: interrupted again: stopped at once, temporaries removed\n";
  [[maybe_unused]] ssize_t n = ::write(2, msg, sizeof msg - 1);
  ::_exit(128 + sig);
}

}  // namespace

void install_interrupt_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;  // the libraries below (HDF5, the codecs) need not see EINTR
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
}

int pending_interrupt() { return pending; }

void clear_interrupt() { pending = 0; }

void stop_if_interrupted() {
  const int sig = pending;
  if (sig == 0) return;
  if (sig == SIGTERM) throw Error(ErrorKind::Terminated, "terminated (SIGTERM): stopped, nothing written");
  throw Error(ErrorKind::Interrupted, "interrupted (SIGINT): stopped, nothing written");
}

bool track_temp(const std::string& path) {
  if (path.size() >= kPathMax) return false;
  std::lock_guard<std::mutex> lock(*slots_mutex());
  for (int i = 0; i < kSlots; ++i)
    if (slot_used[i].load(std::memory_order_relaxed) == 0) {
      std::memcpy(slot_path[i], path.c_str(), path.size() + 1);
      slot_used[i].store(1, std::memory_order_release);
      return true;
    }
  return false;
}

void untrack_temp(const std::string& path) {
  std::lock_guard<std::mutex> lock(*slots_mutex());
  for (int i = 0; i < kSlots; ++i)
    if (slot_used[i].load(std::memory_order_relaxed) == 1 && path == slot_path[i]) {
      slot_used[i].store(0, std::memory_order_release);
      return;
    }
}

}  // namespace ss::io
