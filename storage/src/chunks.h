// Internal: large arrays of the SQLite store kept in chunks (schema version 6).
//
// SQLite frees a blob's pages one by one in the statement that deletes its row, with the write
// lock held: a 256 MB trajectory kept 1-2 s (more under load) every other writer waiting, and a
// submission meanwhile got 503. An array larger than kInlineBytes is therefore stored as rows of
// at most kChunkBytes in `chunks`, under an id of `chunk_sets` that is never reused
// (AUTOINCREMENT); its trajectory or dataset row keeps an empty blob and that id. Deleting the
// row leaves the chunks unreferenced; CollectOrphanChunks deletes them a few at a time, each
// step its own short transaction, and gives the pages back the same way.
#pragma once

#include <cstdint>
#include <vector>

#include "jointlab/status.h"
#include "sqlite_db.h"

namespace jointlab::storage::internal {

/// Bytes of one chunk row (1 MiB).
inline constexpr size_t kChunkBytes = size_t{1} << 20;
/// Arrays up to this many bytes stay in their own row (4 MiB).
inline constexpr size_t kInlineBytes = size_t{4} << 20;

/// Writes `size` bytes as a new chunk set in the caller's transaction; returns its id.
Result<int64_t> WriteChunks(Db& db, const void* bytes, size_t size);

/// Reads `size` bytes from byte `offset` of chunk set `set_id` into `out` (which holds them).
/// kInternal naming `what` when a chunk is missing or short.
Status ReadChunks(Db& db, int64_t set_id, size_t offset, size_t size, uint8_t* out,
                  const std::string& what);

/// What CollectOrphanChunks did.
struct ChunkCollection {
  int64_t sets = 0;            ///< chunk sets no row referred to, now deleted
  int64_t chunks = 0;          ///< their chunk rows
  int64_t freed_bytes = 0;     ///< bytes of the pages their deletion freed
  int64_t returned_bytes = 0;  ///< bytes the incremental vacuum gave back (0 without it)
};

/// PRAGMA freelist_count (in the caller's transaction, if any).
Result<int64_t> FreePages(Db& db);

/// Deletes every chunk set that no trajectory or dataset refers to, a few chunks per
/// transaction, then runs the incremental vacuum in steps; after each step it waits as long
/// as the step took, so that other writers (under their busy timeout) get the lock. Must be
/// called outside a transaction.
Result<ChunkCollection> CollectOrphanChunks(Db& db);

}  // namespace jointlab::storage::internal
