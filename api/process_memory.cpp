#include "process_memory.h"

#include <malloc.h>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>

namespace jointlab::api {
namespace {

// "Name:   1234 kB" lines of /proc/self/status, in bytes.
void ReadStatus(ProcessMemory& m) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    long long kb = 0;
    if (std::sscanf(line.c_str(), "VmRSS: %lld kB", &kb) == 1) m.resident = kb * 1024;
    if (std::sscanf(line.c_str(), "RssAnon: %lld kB", &kb) == 1) m.anonymous = kb * 1024;
  }
}

// The number of <heap nr=...> elements malloc_info writes: one per arena.
[[maybe_unused]] int64_t CountArenas() {
  char* buf = nullptr;
  size_t size = 0;
  FILE* f = open_memstream(&buf, &size);
  if (!f) return -1;
  const int rc = malloc_info(0, f);
  std::fclose(f);
  int64_t n = 0;
  if (rc == 0 && buf)
    for (const char* p = buf; (p = std::strstr(p, "<heap nr=")) != nullptr; ++p) ++n;
  std::free(buf);
  return rc == 0 ? n : -1;
}

}  // namespace

ProcessMemory ReadProcessMemory() {
  ProcessMemory m;
  ReadStatus(m);
// Under a sanitizer the allocator is the sanitizer's, not glibc's: its figures are unknown.
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 33)) && \
    !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  const struct mallinfo2 mi = mallinfo2();
  m.heap_in_use = static_cast<int64_t>(mi.uordblks + mi.hblkhd);
  m.heap_free = static_cast<int64_t>(mi.fordblks);
  m.heap_mmapped = static_cast<int64_t>(mi.hblkhd);
  m.heap_arenas = CountArenas();
#endif
  return m;
}

bool KeepLargeBlocksOutOfTheHeap(std::size_t mmap_threshold) {
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  return mallopt(M_MMAP_THRESHOLD, static_cast<int>(mmap_threshold)) == 1;
#else
  (void)mmap_threshold;
  return false;
#endif
}

bool LimitArenas(int arenas) {
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  return arenas > 0 && mallopt(M_ARENA_MAX, arenas) == 1;
#else
  (void)arenas;
  return false;
#endif
}

int64_t ReturnFreedMemory() {
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 33)) && \
    !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  const int64_t before = static_cast<int64_t>(mallinfo2().fordblks);
  malloc_trim(0);
  return before;
#else
  return -1;
#endif
}

}  // namespace jointlab::api
