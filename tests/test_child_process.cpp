// nn/child_process: the forked child the weight store reads HDF5 files in.
// Each way a child can end (its output, a crash, a stall, an exit status, a
// throw, a parent that drops it) against what the parent is told.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <stdexcept>
#include <thread>
#include <vector>

#include "nn/child_process.h"

using ss::nn::Child;
using ss::nn::ChildResult;
using ss::nn::ChildWrite;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

// 3 MB in uneven pieces, more than the pipe holds, read back in other
// uneven pieces: every byte arrives, in order.
TEST(ChildProcess, HandsBackEveryByteTheChildWrote) {
  constexpr size_t kBytes = 3 * 1000 * 1000 + 7;
  Child c = Child::start([](const ChildWrite& write) {
    std::vector<uint8_t> b(kBytes);
    for (size_t i = 0; i < kBytes; ++i) b[i] = uint8_t(i * 131 + (i >> 11));
    for (size_t at = 0, piece = 1; at < kBytes; at += piece, piece = piece * 3 + 1)
      write(b.data() + at, std::min(piece, kBytes - at));
  });
  ASSERT_TRUE(c.started());
  std::vector<uint8_t> got(kBytes);
  for (size_t at = 0, piece = 5; at < kBytes; at += piece, piece = piece * 2 + 3)
    ASSERT_TRUE(c.read_exact(got.data() + at, std::min(piece, kBytes - at), 30)) << "at byte " << at;
  for (size_t i = 0; i < kBytes; ++i) ASSERT_EQ(got[i], uint8_t(i * 131 + (i >> 11))) << "byte " << i;
  char more;
  EXPECT_FALSE(c.read_exact(&more, 1, 30)) << "the child wrote more than it did";
  const ChildResult r = c.finish(30);
  EXPECT_EQ(r.end, ChildResult::End::Finished) << r.describe(30);
}

// A child killed by a signal: the read ends, and the parent learns which.
// SIGABRT, not SIGSEGV: AddressSanitizer catches SIGSEGV itself and exits 1.
TEST(ChildProcess, ACrashIsReportedWithItsSignal) {
  Child c = Child::start([](const ChildWrite& write) {
    write("ab", 2);
    std::raise(SIGABRT);
  });
  char buf[8];
  EXPECT_FALSE(c.read_exact(buf, sizeof buf, 30));
  const ChildResult r = c.finish(30);
  EXPECT_EQ(r.end, ChildResult::End::Crashed);
  EXPECT_EQ(r.signal, SIGABRT);
  EXPECT_NE(r.describe(30).find("crashed (signal " + std::to_string(SIGABRT)), std::string::npos) << r.describe(30);
}

// A child that hangs (libhdf5 on one corrupt file loops for minutes) is
// stopped after the timeout, not waited for.
TEST(ChildProcess, AStalledChildIsStoppedAfterTheTimeout) {
  Child c = Child::start([](const ChildWrite&) { std::this_thread::sleep_for(std::chrono::seconds(60)); });
  const auto t0 = std::chrono::steady_clock::now();
  char buf;
  EXPECT_FALSE(c.read_exact(&buf, 1, 1));
  const ChildResult r = c.finish(1);
  EXPECT_EQ(r.end, ChildResult::End::Stalled) << r.describe(1);
  EXPECT_LT(seconds_since(t0), 20.0) << "the parent waited for the stalled child";
  EXPECT_NE(r.describe(1).find("no progress for 1 s"), std::string::npos) << r.describe(1);
}

// An exit status the work chose, and work that throws (status 1).
TEST(ChildProcess, NonZeroExitsAndThrowsAreFailed) {
  Child exits = Child::start([](const ChildWrite&) { _exit(3); });
  char buf;
  EXPECT_FALSE(exits.read_exact(&buf, 1, 30));
  ChildResult r = exits.finish(30);
  EXPECT_EQ(r.end, ChildResult::End::Failed);
  EXPECT_EQ(r.exit_status, 3);
  Child throws = Child::start([](const ChildWrite&) { throw std::runtime_error("x"); });
  EXPECT_FALSE(throws.read_exact(&buf, 1, 30));
  r = throws.finish(30);
  EXPECT_EQ(r.end, ChildResult::End::Failed);
  EXPECT_EQ(r.exit_status, 1);
}

// A parent that drops a running child (it rejected what it read) does not
// wait for it: the destructor kills and reaps it.
TEST(ChildProcess, ADroppedChildIsKilledNotAwaited) {
  const auto t0 = std::chrono::steady_clock::now();
  {
    Child c = Child::start([](const ChildWrite& write) {
      write("x", 1);
      std::this_thread::sleep_for(std::chrono::seconds(60));
    });
    char buf;
    ASSERT_TRUE(c.read_exact(&buf, 1, 30));
  }
  EXPECT_LT(seconds_since(t0), 20.0);
}

// A child that goes on writing after the parent's message is stopped by
// finish(), which discards at most 1 MiB of it.
TEST(ChildProcess, AChildThatWritesOnIsStopped) {
  Child c = Child::start([](const ChildWrite& write) {
    const std::vector<char> b(1 << 16, 'z');
    for (;;) write(b.data(), b.size());
  });
  char buf[4];
  ASSERT_TRUE(c.read_exact(buf, sizeof buf, 30));
  const ChildResult r = c.finish(30);
  EXPECT_EQ(r.end, ChildResult::End::Stopped) << r.describe(30);
}
