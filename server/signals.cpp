#include "signals.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>

namespace jointlab::server {
namespace {

// The write end of the signal pipe: the one piece of process-wide state a handler needs.
volatile sig_atomic_t g_signal_write_fd = -1;

extern "C" void OnSignal(int sig) {
  const int saved = errno;
  const int fd = g_signal_write_fd;
  if (fd >= 0) {
    const unsigned char b = static_cast<unsigned char>(sig);
    const ssize_t n = ::write(fd, &b, 1);  // a full pipe drops the byte: a wakeup is pending
    (void)n;
  }
  errno = saved;
}

Status SetFlags(int fd, bool nonblocking) {
  if (::fcntl(fd, F_SETFD, FD_CLOEXEC) != 0) return Status(StatusCode::kInternal, "fcntl failed");
  if (nonblocking) {
    const int fl = ::fcntl(fd, F_GETFL);
    if (fl < 0 || ::fcntl(fd, F_SETFL, fl | O_NONBLOCK) != 0)
      return Status(StatusCode::kInternal, "fcntl failed");
  }
  return Status::Ok();
}

}  // namespace

Status MakePipe(int fds[2], bool nonblocking_read, bool nonblocking_write) {
  if (::pipe(fds) != 0)
    return Status(StatusCode::kUnavailable, std::string("pipe: ") + std::strerror(errno));
  Status st = SetFlags(fds[0], nonblocking_read);
  if (st.ok()) st = SetFlags(fds[1], nonblocking_write);
  if (!st.ok()) {
    ::close(fds[0]);
    ::close(fds[1]);
  }
  return st;
}

Result<int> InstallSignalPipe(const std::vector<int>& signals) {
  int fds[2];
  JL_RETURN_IF_ERROR(MakePipe(fds, true, true));
  g_signal_write_fd = fds[1];
  for (int sig : signals) {
    struct sigaction sa;
    std::memset(&sa, 0, sizeof sa);
    sa.sa_handler = OnSignal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;
    if (sig == SIGCHLD) sa.sa_flags |= SA_NOCLDSTOP;
    if (::sigaction(sig, &sa, nullptr) != 0)
      return Status(StatusCode::kInternal, "sigaction(" + std::to_string(sig) + ") failed");
  }
  return fds[0];
}

std::vector<int> DrainSignalPipe(int fd) {
  std::vector<int> out;
  unsigned char buf[64];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n <= 0) break;
    for (ssize_t i = 0; i < n; ++i) out.push_back(buf[i]);
  }
  return out;
}

bool DrainFd(int fd) {
  char buf[256];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n > 0) continue;
    if (n == 0) return false;  // writer closed
    return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR;
  }
}

}  // namespace jointlab::server
