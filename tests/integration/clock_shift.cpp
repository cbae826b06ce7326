// A wall-clock step for tests, without root: loaded with LD_PRELOAD into `jointlab serve` (and
// inherited by its workers), it adds the number of seconds written in the file named by
// JOINTLAB_TEST_CLOCK_SHIFT_FILE to CLOCK_REALTIME, gettimeofday() and time(). The monotonic
// clocks are left alone, as a real clock step leaves them. The file is read again at most every
// 20 ms of monotonic time. With JOINTLAB_TEST_CLOCK_SHIFT_ONLY=CMD only the process whose first
// argument is CMD ("serve": the supervisor, not its workers) sees the step, so that every lease
// its workers renew looks expired to it: the worst case of a step, every time rather than by
// chance. Built only for the integration tests; never linked into jointlab.
#include <dlfcn.h>
#include <sys/time.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>

namespace {

using clock_gettime_fn = int (*)(clockid_t, struct timespec*);

clock_gettime_fn real_clock_gettime() {
  static clock_gettime_fn f = nullptr;
  if (!f) f = reinterpret_cast<clock_gettime_fn>(dlsym(RTLD_NEXT, "clock_gettime"));
  return f;
}

// False when JOINTLAB_TEST_CLOCK_SHIFT_ONLY names another command than this process's.
bool ShiftsThisProcess() {
  static int answer = -1;
  if (answer >= 0) return answer == 1;
  const char* only = std::getenv("JOINTLAB_TEST_CLOCK_SHIFT_ONLY");
  answer = 1;
  if (only && *only) {
    char buf[512] = {0};
    std::FILE* f = std::fopen("/proc/self/cmdline", "r");
    size_t n = f ? std::fread(buf, 1, sizeof buf - 1, f) : 0;
    if (f) std::fclose(f);
    const size_t first = std::strlen(buf);  // argv[0] ends at the first NUL
    answer = first + 1 < n && std::strcmp(buf + first + 1, only) == 0 ? 1 : 0;
  }
  return answer == 1;
}

double shift_seconds() {
  static thread_local double cached = 0.0;
  static thread_local double read_at = -1.0;
  struct timespec m;
  if (real_clock_gettime()(CLOCK_MONOTONIC, &m) != 0) return cached;
  const double now = static_cast<double>(m.tv_sec) + 1e-9 * static_cast<double>(m.tv_nsec);
  if (read_at >= 0 && now - read_at < 0.02) return cached;
  read_at = now;
  const char* path = std::getenv("JOINTLAB_TEST_CLOCK_SHIFT_FILE");
  if (!path) {
    cached = 0.0;
    return cached;
  }
  std::FILE* f = std::fopen(path, "r");
  if (!f) return cached;
  double v = 0.0;
  if (std::fscanf(f, "%lf", &v) == 1) cached = v;
  std::fclose(f);
  return cached;
}

void Shift(struct timespec* ts) {
  const double s = shift_seconds();
  long long whole = static_cast<long long>(s);
  long long nsec = ts->tv_nsec + static_cast<long long>((s - static_cast<double>(whole)) * 1e9);
  while (nsec >= 1000000000LL) {
    nsec -= 1000000000LL;
    ++whole;
  }
  while (nsec < 0) {
    nsec += 1000000000LL;
    --whole;
  }
  ts->tv_sec += whole;
  ts->tv_nsec = nsec;
}

}  // namespace

extern "C" int clock_gettime(clockid_t id, struct timespec* ts) {
  const int r = real_clock_gettime()(id, ts);
  if (r == 0 && (id == CLOCK_REALTIME || id == CLOCK_REALTIME_COARSE) && ShiftsThisProcess())
    Shift(ts);
  return r;
}

extern "C" int gettimeofday(struct timeval* tv, void* tz) {
  (void)tz;
  struct timespec ts;
  const int r = clock_gettime(CLOCK_REALTIME, &ts);
  if (r == 0) {
    tv->tv_sec = ts.tv_sec;
    tv->tv_usec = ts.tv_nsec / 1000;
  }
  return r;
}

extern "C" time_t time(time_t* out) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  if (out) *out = ts.tv_sec;
  return ts.tv_sec;
}
