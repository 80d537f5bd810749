// SIGINT and SIGTERM: the first one asks the command to stop at its next
// frame (stop_if_interrupted throws, the stack unwinds, every temporary is
// removed, the exit is 130 or 143); a second one exits at once, after
// removing the temporaries still registered here (an async-signal-safe
// unlink of each). SIGPIPE is ignored, so that a reader that goes away is a
// failed write (EPIPE), reported as one, not a silent death.
#pragma once
#include <string>

namespace ss::io {

void install_interrupt_handlers();
// The signal that asked to stop (SIGINT or SIGTERM), 0 when none did.
int pending_interrupt();
// Throws Error(Interrupted or Terminated) once a signal asked to stop.
void stop_if_interrupted();

// The temporaries a second signal removes. A fixed table: the handler may
// not allocate. Paths longer than it holds are not tracked (and said so by
// track_temp returning false).
bool track_temp(const std::string& path);
void untrack_temp(const std::string& path);

// For tests: forget a pending signal.
void clear_interrupt();

}  // namespace ss::io
