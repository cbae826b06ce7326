// Signals as bytes on a pipe (the self-pipe trick), so that a poll() loop sees them and no
// other code runs inside a signal handler.
#pragma once

#include <vector>

#include "jointlab/status.h"

namespace jointlab::server {

/// Installs handlers for `signals` that write the signal number, as one byte, to a pipe; returns
/// the pipe's read end (non-blocking, close-on-exec). Once per process, before other threads.
Result<int> InstallSignalPipe(const std::vector<int>& signals);

/// Reads every byte waiting on the signal pipe `fd`; returns the signals in arrival order.
std::vector<int> DrainSignalPipe(int fd);

/// Reads and discards every byte waiting on a non-blocking fd; false when its writer is gone.
bool DrainFd(int fd);

/// Makes a pipe with both ends close-on-exec (and the read end non-blocking when asked);
/// fds[0] reads, fds[1] writes.
Status MakePipe(int fds[2], bool nonblocking_read, bool nonblocking_write);

}  // namespace jointlab::server
