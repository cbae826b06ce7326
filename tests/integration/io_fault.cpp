// An I/O error on demand, for tests, without root: loaded with LD_PRELOAD into `jointlab serve`
// (and inherited by its workers), it makes every write to the SQLite database's files
// (pwrite64, pwrite, write and fdatasync on a file whose path contains "jointlab.db": the
// database, its WAL and its journal) fail with EIO while the file named by
// JOINTLAB_TEST_IO_FAULT_FILE holds "1", as a failing disk or a lost network volume does. Reads
// are left alone. The file is read again at most every 20 ms of monotonic time. Built only for
// the integration tests; never linked into jointlab.
#include <dlfcn.h>
#include <sys/types.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>

namespace {

template <typename F>
F Real(const char* name) {
  return reinterpret_cast<F>(dlsym(RTLD_NEXT, name));
}

// Whether the fault is on (the control file holds a non-zero number).
bool FaultOn() {
  static thread_local bool cached = false;
  static thread_local double read_at = -1.0;
  struct timespec m;
  if (clock_gettime(CLOCK_MONOTONIC, &m) != 0) return cached;
  const double now = static_cast<double>(m.tv_sec) + 1e-9 * static_cast<double>(m.tv_nsec);
  if (read_at >= 0 && now - read_at < 0.02) return cached;
  read_at = now;
  const char* path = std::getenv("JOINTLAB_TEST_IO_FAULT_FILE");
  if (!path) return cached = false;
  std::FILE* f = std::fopen(path, "r");
  if (!f) return cached;
  int v = 0;
  if (std::fscanf(f, "%d", &v) == 1) cached = v != 0;
  std::fclose(f);
  return cached;
}

// Whether fd is one of the database's files.
bool IsDatabase(int fd) {
  char link[64], target[4096];
  std::snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  const ssize_t n = readlink(link, target, sizeof target - 1);
  if (n <= 0) return false;
  target[n] = '\0';
  return std::strstr(target, "jointlab.db") != nullptr;
}

bool Fails(int fd) {
  if (!FaultOn() || !IsDatabase(fd)) return false;
  errno = EIO;
  return true;
}

}  // namespace

extern "C" ssize_t pwrite64(int fd, const void* buf, size_t n, off64_t off) {
  static auto real = Real<ssize_t (*)(int, const void*, size_t, off64_t)>("pwrite64");
  return Fails(fd) ? -1 : real(fd, buf, n, off);
}

extern "C" ssize_t pwrite(int fd, const void* buf, size_t n, off_t off) {
  static auto real = Real<ssize_t (*)(int, const void*, size_t, off_t)>("pwrite");
  return Fails(fd) ? -1 : real(fd, buf, n, off);
}

extern "C" ssize_t write(int fd, const void* buf, size_t n) {
  static auto real = Real<ssize_t (*)(int, const void*, size_t)>("write");
  // Only files: a socket or pipe is never the database (and a test's own output goes on).
  return fd > 2 && Fails(fd) ? -1 : real(fd, buf, n);
}

extern "C" int fdatasync(int fd) {
  static auto real = Real<int (*)(int)>("fdatasync");
  return Fails(fd) ? -1 : real(fd);
}
