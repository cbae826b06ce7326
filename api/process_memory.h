// The server process's own memory, for /metrics and the soak: what the kernel counts resident
// (/proc/self/status) and what the C allocator holds (glibc mallinfo2, every arena).
#pragma once

#include <cstddef>
#include <cstdint>

namespace jointlab::api {

/// Bytes; -1 where the figure is not available on this system.
struct ProcessMemory {
  int64_t resident = -1;      ///< VmRSS
  int64_t anonymous = -1;     ///< RssAnon: heap, thread stacks, anonymous maps
  int64_t heap_in_use = -1;   ///< allocated and not freed (uordblks + hblkhd)
  int64_t heap_free = -1;     ///< freed but kept by the allocator in its arenas (fordblks)
  int64_t heap_mmapped = -1;  ///< of heap_in_use: large blocks in maps of their own (hblkhd)
  int64_t heap_arenas = -1;   ///< the allocator's arenas (main + one per thread contention)
};

/// The figures now (reads /proc and walks the allocator's arenas under their locks: cheap, not
/// for a hot loop).
ProcessMemory ReadProcessMemory();

/// Gives the pages the allocator holds free back to the system (glibc malloc_trim over every
/// arena; a no-op elsewhere). Returns the bytes of free heap before, or -1 where not known.
/// The server calls it every half minute: freed blocks in per-thread arenas are otherwise kept
/// for reuse, and a long-running server's resident memory creeps up with them.
int64_t ReturnFreedMemory();

/// At most `arenas` malloc arenas (glibc's M_ARENA_MAX; its default is 8 per core, 16 here):
/// each arena keeps freed blocks of the threads that used it for reuse, and a server with a
/// pool of HTTP threads spread its little heap over 16 of them, each with free space of its
/// own (a 20-minute soak: heap in use 4 MiB, free 4 -> 57 MiB, resident +10.9 %). False where
/// it cannot be set.
bool LimitArenas(int arenas = 2);

/// Blocks of `mmap_threshold` bytes or more get maps of their own, returned to the system when
/// freed (glibc's M_MMAP_THRESHOLD, fixed: by default a freed large block raises the threshold,
/// and the next ones of that size stay in the heap after they are freed: a server rendering a
/// 2400 x 1200 plot once keeps its 11 MB). False where it cannot be set.
bool KeepLargeBlocksOutOfTheHeap(std::size_t mmap_threshold = 1u << 20);

}  // namespace jointlab::api
