// Spawning `jointlab mat-import`, feeding it and reading its answer under a deadline
// (mat_process.h). posix_spawn, never fork: the server has many threads.
#include "mat_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>

#include "jointlab/matfile/mat_frame.h"

extern char** environ;

namespace jointlab::api {
namespace {

using Clock = std::chrono::steady_clock;

class Fd {
 public:
  Fd() = default;
  ~Fd() { Close(); }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int& get() { return fd_; }
  void Close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_ = -1;
};

// The import (or listing, `list`) in a child: its standard input is `request_fd` when >= 0 (the
// whole request, read by the child itself), else a pipe fed with `head` and then `bytes`.
// Returns the child's answer frame, at most `max_result` bytes.
Result<std::string> RunChild(const MatProcessOptions& o, size_t file_bytes, size_t max_result,
                             bool list, int request_fd, const std::string& head,
                             std::string_view bytes) {
  if (o.exe.empty() || o.memory_mb == 0 || !(o.seconds > 0))
    return Status(StatusCode::kInternal, "the MAT import's child process is not configured");
  const double cpu = o.cpu_seconds > 0 ? o.cpu_seconds : std::max(1.0, o.seconds * 2 / 3);

  int in[2], out[2];
  Fd in_r, in_w, out_r, out_w;
  if (request_fd < 0) {
    if (::pipe2(in, O_CLOEXEC) != 0)
      return Status(StatusCode::kUnavailable, std::string("pipe: ") + std::strerror(errno));
    in_r.get() = in[0];
    in_w.get() = in[1];
  }
  if (::pipe2(out, O_CLOEXEC) != 0)
    return Status(StatusCode::kUnavailable, std::string("pipe: ") + std::strerror(errno));
  out_r.get() = out[0];
  out_w.get() = out[1];

  // Everything the child needs is made here; it inherits stderr (the server's log) and no other
  // descriptor of the server, an empty signal mask and default dispositions.
  std::vector<std::string> args = {
      "jointlab",       "mat-import",
      "--memory-mb",    std::to_string(o.memory_mb),
      "--cpu-seconds",  std::to_string(static_cast<long long>(std::ceil(cpu))),
      "--file-bytes",   std::to_string(std::max<size_t>(1, file_bytes)),
      "--result-bytes", std::to_string(max_result)};
  if (list) args.push_back("--list");
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawnattr_t attr;
  posix_spawn_file_actions_init(&fa);
  posix_spawnattr_init(&attr);
  posix_spawn_file_actions_adddup2(&fa, request_fd >= 0 ? request_fd : in_r.get(), 0);
  posix_spawn_file_actions_adddup2(&fa, out_w.get(), 1);
  posix_spawn_file_actions_addclosefrom_np(&fa, 3);
  sigset_t none, all;
  sigemptyset(&none);
  sigfillset(&all);
  posix_spawnattr_setsigmask(&attr, &none);
  posix_spawnattr_setsigdefault(&attr, &all);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  pid_t pid = -1;
  const int err = ::posix_spawn(&pid, o.exe.c_str(), &fa, &attr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&attr);
  if (err != 0)
    return Status(StatusCode::kUnavailable,
                  "the MAT import's process cannot be started: " + std::string(std::strerror(err)));
  in_r.Close();
  out_w.Close();
  if (in_w.get() >= 0) ::fcntl(in_w.get(), F_SETFL, ::fcntl(in_w.get(), F_GETFL) | O_NONBLOCK);
  ::fcntl(out_r.get(), F_SETFL, ::fcntl(out_r.get(), F_GETFL) | O_NONBLOCK);

  // Write the request and read the result at once (the child may answer before it has read
  // everything), until its stdout ends, the result is too long or the deadline passes.
  const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(o.seconds));
  size_t sent = 0;
  const size_t total = head.size() + bytes.size();
  std::string result;
  bool timed_out = false, too_long = false;
  char buf[1 << 16];
  while (out_r.get() >= 0) {
    const auto left = deadline - Clock::now();
    if (left <= Clock::duration::zero()) {
      timed_out = true;
      break;
    }
    pollfd fds[2];
    nfds_t n = 0;
    fds[n++] = {out_r.get(), POLLIN, 0};
    if (in_w.get() >= 0) fds[n++] = {in_w.get(), POLLOUT, 0};
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(left).count() + 1;
    const int pr = ::poll(fds, n, static_cast<int>(std::min<long long>(ms, 1000)));
    if (pr < 0 && errno != EINTR) break;
    if (pr <= 0) continue;
    if (n > 1 && (fds[1].revents & (POLLOUT | POLLERR | POLLHUP))) {
      const char* p = sent < head.size() ? head.data() + sent : bytes.data() + (sent - head.size());
      const size_t len = sent < head.size() ? head.size() - sent : total - sent;
      const ssize_t w = len == 0 ? 0 : ::write(in_w.get(), p, std::min<size_t>(len, 1 << 20));
      if (w > 0) sent += static_cast<size_t>(w);
      if ((w < 0 && errno != EAGAIN && errno != EINTR) || sent == total)
        in_w.Close();  // all sent, or the child stopped reading (EPIPE): its answer says why
    }
    if (fds[0].revents & (POLLIN | POLLERR | POLLHUP)) {
      for (;;) {
        const ssize_t r = ::read(out_r.get(), buf, sizeof buf);
        if (r > 0) {
          if (result.size() + static_cast<size_t>(r) > max_result) {
            too_long = true;
            break;
          }
          result.append(buf, static_cast<size_t>(r));
          continue;
        }
        if (r == 0 || (errno != EAGAIN && errno != EINTR)) out_r.Close();
        break;
      }
      if (too_long) break;
    }
  }
  in_w.Close();
  out_r.Close();

  // Reap it: at once when it is to be stopped, else once it exits (within the deadline). The
  // supervisor reaps its workers' pids only, so this status is ours; the answer is still what
  // the child wrote (mat-import writes a frame for every way its worker ends).
  int ws = 0;
  bool reaped = false;
  const auto reap = [&](int flags) {
    for (;;) {
      const pid_t w = ::waitpid(pid, &ws, flags);
      if (w == pid) reaped = true;
      if (w == pid || (w < 0 && errno != EINTR) || w == 0) return w != 0;
    }
  };
  if (timed_out || too_long) {
    ::kill(pid, SIGKILL);
    reap(0);
  } else {
    while (!reap(WNOHANG)) {
      if (Clock::now() >= deadline) {
        timed_out = true;
        ::kill(pid, SIGKILL);
        reap(0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
  char secs[32];
  std::snprintf(secs, sizeof secs, "%g", o.seconds);
  if (timed_out)
    return matfile::MatLimitError("time: the import ran past its limit of " + std::string(secs) +
                                  " s and was stopped");
  if (too_long)
    return Status(StatusCode::kInternal, "the MAT import's result is longer than " +
                                             std::to_string(max_result) + " bytes");
  if (result.empty()) {
    if (reaped && WIFEXITED(ws))
      return Status(StatusCode::kInternal, "the MAT import's process exited with status " +
                                               std::to_string(WEXITSTATUS(ws)) +
                                               " without an answer");
    return matfile::MatLimitError(
        "memory or a damaged file: the import's process was ended" +
        (reaped && WIFSIGNALED(ws) ? " by signal " + std::to_string(WTERMSIG(ws)) : std::string()) +
        " without an answer");
  }
  return result;
}

Result<matfile::MatSignals> RunImport(const MatProcessOptions& o, const matfile::MatSelection& sel,
                                      int request_fd, const std::string& head,
                                      std::string_view bytes) {
  auto frame =
      RunChild(o, sel.max_bytes, matfile::MaxMatResultBytes(sel.max_samples, sel.keep.size()),
               false, request_fd, head, bytes);
  if (!frame.ok()) return frame.status();
  auto r = matfile::DecodeMatResult(*frame, sel.max_samples);
  std::string().swap(*frame);
  return r;
}

Result<matfile::MatListing> RunListing(const MatProcessOptions& o, size_t max_bytes, int request_fd,
                                       const std::string& head, std::string_view bytes) {
  auto frame =
      RunChild(o, max_bytes, matfile::MaxMatListResultBytes(), true, request_fd, head, bytes);
  if (!frame.ok()) return frame.status();
  return matfile::DecodeMatListResult(*frame);
}

}  // namespace

Result<matfile::MatSignals> ImportMatInChild(const MatProcessOptions& o, std::string_view bytes,
                                             const matfile::MatSelection& sel) {
  return RunImport(o, sel, -1, matfile::EncodeMatRequestHead(bytes.size(), sel), bytes);
}

Result<matfile::MatListing> ListMatInChild(const MatProcessOptions& o, std::string_view bytes,
                                           size_t max_bytes) {
  return RunListing(o, max_bytes, -1, matfile::EncodeMatListRequestHead(bytes.size(), max_bytes),
                    bytes);
}

std::string MatRequestFile::Head(size_t n) const {
  return list_ ? matfile::EncodeMatListRequestHead(n, sel_.max_bytes)
               : matfile::EncodeMatRequestHead(n, sel_);
}

MatRequestFile::MatRequestFile(const matfile::MatSelection& sel, bool list)
    : sel_(sel), list_(list) {
  const char* env = std::getenv("TMPDIR");
  const std::string dir = env && *env ? env : "/tmp";
  fd_ = ::open(dir.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
  if (fd_ < 0) {  // a file system without O_TMPFILE: a named file, unlinked at once
    std::string path = dir + "/jointlab-mat-XXXXXX";
    fd_ = ::mkostemp(path.data(), O_CLOEXEC);
    if (fd_ >= 0) ::unlink(path.c_str());
  }
  if (fd_ < 0) {
    error_ = "no temporary file in " + dir + ": " + std::strerror(errno);
    return;
  }
  const std::string head = Head(0);
  WriteAll(head.data(), head.size(), 0);
  end_ = static_cast<off_t>(head.size());
}

MatRequestFile::~MatRequestFile() {
  if (fd_ >= 0) ::close(fd_);
}

bool MatRequestFile::WriteAll(const char* data, size_t n, off_t at) {
  while (n > 0) {
    const ssize_t w = ::pwrite(fd_, data, n, at);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) {
      error_ = std::string("the temporary file cannot be written: ") +
               (w < 0 ? std::strerror(errno) : "no progress");
      return false;
    }
    data += w;
    n -= static_cast<size_t>(w);
    at += w;
  }
  return true;
}

bool MatRequestFile::Append(const char* data, size_t n) {
  if (!ok() || !WriteAll(data, n, end_)) return false;
  end_ += static_cast<off_t>(n);
  bytes_ += n;
  return true;
}

bool MatRequestFile::Finish() {
  if (!ok()) return false;
  const std::string head = Head(bytes_);
  return WriteAll(head.data(), head.size(), 0);
}

Result<matfile::MatSignals> ImportMatRequestFileInChild(const MatProcessOptions& o, int request_fd,
                                                        const matfile::MatSelection& sel) {
  if (request_fd < 0 || ::lseek(request_fd, 0, SEEK_SET) != 0)
    return Status(StatusCode::kInternal, "the MAT import's request file cannot be read");
  return RunImport(o, sel, request_fd, {}, {});
}

Result<matfile::MatListing> ListMatRequestFileInChild(const MatProcessOptions& o, int request_fd,
                                                      size_t max_bytes) {
  if (request_fd < 0 || ::lseek(request_fd, 0, SEEK_SET) != 0)
    return Status(StatusCode::kInternal, "the MAT listing's request file cannot be read");
  return RunListing(o, max_bytes, request_fd, {}, {});
}

}  // namespace jointlab::api
