// `jointlab mat-import` (internal, not in the help): one MAT import, or one listing of a MAT
// file's variables, in processes of its own. The API spawns it for every MAT upload and listing
// (api/mat_process.cpp), writes the request frame to its stdin and reads one result frame from
// its stdout (jointlab/matfile/mat_frame.h).
//
// It forks (it has one thread) a worker that sets its limits before it reads a byte of the
// request, imports, and writes the result frame to an in-memory file; this process waits for it
// and then writes that frame, or, when the worker was stopped by a limit or died, an error frame
// saying which (the API cannot rely on its own child's exit status: the server's supervisor
// reaps every child). The worker's limits:
//   --memory-mb N       address space the import may add to what the process has at start
//                       (RLIMIT_AS; not under ASan or TSan, which reserve terabytes)
//   --cpu-seconds S     RLIMIT_CPU (SIGXCPU at S, SIGKILL a second later)
//   --file-bytes B      the largest MAT file the request may hold; RLIMIT_FSIZE is B plus the
//   --result-bytes R    largest result R plus 1 MiB (the MAT 7.3 temporary copy of the file,
//                       the result's in-memory file)
//   --list              the request is a listing of the file's variables (ListMatVariables)
// Core dumps are off. Exit 0 with a result frame on stdout; 2 for bad usage or a malformed
// request (said on stderr), without one.
// Test only: JOINTLAB_TEST_MAT_IMPORT_SLEEP=S makes the worker sleep S seconds after setting its
// limits (the tests of the API's deadline); nothing else reads it.
#include <signal.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <new>
#include <string>
#include <thread>

#include "commands.h"
#include "jointlab/matfile/mat_frame.h"
#include "jointlab/matfile/mat_import.h"

namespace jointlab::cli {
namespace {

bool ToU64(const std::string& s, unsigned long long& v) {
  if (s.empty() || s.size() > 19) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  v = std::stoull(s);
  return true;
}

// The process's address space now (VmSize), bytes; 0 when unknown.
unsigned long long AddressSpace() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmSize:", 0) == 0) return std::strtoull(line.c_str() + 7, nullptr, 10) * 1024;
  return 0;
}

bool Limit(int resource, unsigned long long soft, unsigned long long hard) {
  rlimit r{};
  r.rlim_cur = static_cast<rlim_t>(soft);
  r.rlim_max = static_cast<rlim_t>(hard);
  return ::setrlimit(resource, &r) == 0;
}

bool WriteAll(int fd, const char* p, size_t n) {
  size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd, p + done, n - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    done += static_cast<size_t>(w);
  }
  return true;
}

int Fail(const std::string& msg) {
  std::fprintf(stderr, "jointlab mat-import: %s\n", msg.c_str());
  return kExitUsage;
}

struct Limits {
  unsigned long long memory_mb = 0, cpu_seconds = 0, file_bytes = 0, result_bytes = 0;
  bool list = false;  // --list: the request is a listing (its answers are listing frames)
};

// The worker: limits, then the request from stdin, the import, the result frame to stdout (the
// in-memory file). Returns its exit status.
int Work(const Limits& l) {
  if (!Limit(RLIMIT_CORE, 0, 0) || !Limit(RLIMIT_CPU, l.cpu_seconds, l.cpu_seconds + 1))
    return Fail("cannot set the limits");
  const unsigned long long file = l.file_bytes + l.result_bytes + (1u << 20);
  if (!Limit(RLIMIT_FSIZE, file, file)) return Fail("cannot set the limits");
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  const unsigned long long space = AddressSpace() + (l.memory_mb << 20);
  if (!Limit(RLIMIT_AS, space, space)) return Fail("cannot limit the address space");
#endif
  if (const char* s = std::getenv("JOINTLAB_TEST_MAT_IMPORT_SLEEP")) {
    const double sec = std::strtod(s, nullptr);
    if (std::isfinite(sec) && sec > 0)
      std::this_thread::sleep_for(std::chrono::duration<double>(std::min(sec, 3600.0)));
  }
  try {
    const size_t max_request = matfile::MaxMatRequestBytes(static_cast<size_t>(l.file_bytes));
    std::string frame;
    char buf[1 << 16];
    for (;;) {
      const ssize_t r = ::read(0, buf, sizeof buf);
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return Fail("cannot read the request");
      if (r == 0) break;
      if (frame.size() + static_cast<size_t>(r) > max_request)
        return Fail("the request is longer than " + std::to_string(max_request) + " bytes");
      frame.append(buf, static_cast<size_t>(r));
    }
    matfile::MatRequest req;
    const Status st = matfile::DecodeMatRequest(frame, static_cast<size_t>(l.file_bytes), req);
    if (!st.ok()) return Fail(st.ToString());
    if (req.list != l.list)
      return Fail(l.list ? "--list needs a listing request" : "a listing request needs --list");
    const std::string out =
        req.list
            ? matfile::EncodeMatListResult(matfile::ListMatVariables(req.bytes, req.sel.max_bytes))
            : matfile::EncodeMatResult(matfile::ReadMatSignals(req.bytes, req.sel));
    if (out.size() > l.result_bytes)
      return Fail("the result has " + std::to_string(out.size()) + " bytes; at most " +
                  std::to_string(l.result_bytes));
    if (!WriteAll(1, out.data(), out.size())) return Fail("cannot write the result");
  } catch (const std::bad_alloc&) {
    return matfile::kMatImportExitOutOfMemory;
  }
  return kExitOk;
}

// The frame of a worker that ended with `status` having written nothing of use (a listing's
// frame for --list).
std::string Outcome(int status, const Limits& l) {
  const auto frame = [&l](const Status& st) {
    return l.list ? matfile::EncodeMatListResult(st) : matfile::EncodeMatResult(st);
  };
  if (WIFEXITED(status) && WEXITSTATUS(status) == matfile::kMatImportExitOutOfMemory)
    return frame(matfile::MatLimitError("memory: the import needed more than " +
                                        std::to_string(l.memory_mb) + " MiB"));
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    if (sig == SIGXCPU || sig == SIGKILL)  // SIGKILL: past the hard CPU limit, or the OOM killer
      return frame(matfile::MatLimitError(sig == SIGXCPU
                                              ? "time: the import used up its CPU time of " +
                                                    std::to_string(l.cpu_seconds) + " s"
                                              : "time or memory: the import was killed (SIGKILL)"));
    return frame(
        matfile::MatLimitError("memory or a damaged file: the import was ended by signal " +
                               std::to_string(sig) + " (" + strsignal(sig) + ")"));
  }
  return {};
}

}  // namespace

int MatImportCommand(const std::vector<std::string>& args) {
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // an orphaned import has nobody to answer
  Limits l;
  std::vector<std::string> rest;
  for (const std::string& a : args) {
    if (a == "--list")
      l.list = true;
    else
      rest.push_back(a);
  }
  for (size_t i = 0; i + 1 < rest.size(); i += 2) {
    const std::string& a = rest[i];
    unsigned long long* v = a == "--memory-mb"      ? &l.memory_mb
                            : a == "--cpu-seconds"  ? &l.cpu_seconds
                            : a == "--file-bytes"   ? &l.file_bytes
                            : a == "--result-bytes" ? &l.result_bytes
                                                    : nullptr;
    if (!v || !ToU64(rest[i + 1], *v)) return Fail("bad option " + a);
  }
  if (rest.size() % 2 != 0 || l.memory_mb == 0 || l.memory_mb > (1ull << 30) ||
      l.cpu_seconds == 0 || l.file_bytes == 0 || l.result_bytes == 0)
    return Fail(
        "needs --memory-mb N --cpu-seconds S --file-bytes B --result-bytes R [--list] (internal "
        "command)");

  const int result = ::memfd_create("jointlab-mat-result", MFD_CLOEXEC);
  if (result < 0) return Fail(std::string("memfd_create: ") + std::strerror(errno));
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();  // one thread here: the worker may do anything
  if (pid < 0) return Fail(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(kExitUsage);
    if (::dup2(result, 1) != 1) ::_exit(kExitUsage);
    std::fflush(stderr);
    ::_exit(Work(l));
  }
  ::close(0);  // the worker reads the request; a worker gone makes the API's writes fail
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return Fail(std::string("waitpid: ") + std::strerror(errno));
  if (WIFEXITED(status) && WEXITSTATUS(status) == kExitOk) {
    char buf[1 << 16];
    off_t at = 0;
    for (;;) {
      const ssize_t r = ::pread(result, buf, sizeof buf, at);
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return Fail("cannot read the result");
      if (r == 0) break;
      if (!WriteAll(1, buf, static_cast<size_t>(r))) return Fail("cannot write the result");
      at += r;
    }
    return kExitOk;
  }
  const std::string frame = Outcome(status, l);
  if (frame.empty()) return WIFEXITED(status) ? WEXITSTATUS(status) : kExitUsage;
  return WriteAll(1, frame.data(), frame.size()) ? kExitOk : Fail("cannot write the result");
}

}  // namespace jointlab::cli
