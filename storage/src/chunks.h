// Internal: large arrays of the SQLite store kept in chunks (schema version 6).
//
// SQLite frees a blob's pages one by one in the statement that deletes its row, with the write
// lock held: a 256 MB trajectory kept 1-2 s (more under load) every other writer waiting, and a
// submission meanwhile got 503. An array larger than kInlineBytes is therefore stored as rows of
// at most kChunkBytes in `chunks`, under an id of `chunk_sets` that is never reused
// (AUTOINCREMENT); its trajectory or dataset row keeps an empty blob and that id. Deleting the
// row leaves the chunks unreferenced; CollectOrphanChunks deletes them 16 at a time, each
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

/// The same ahead of the transaction that will refer to the set (a finishing job's 256 MB
/// trajectory would otherwise hold the write lock while it is written): 16 chunks per short
/// transaction, outside any other, the set marked staged at `now` (s). ClaimStaged, in the
/// referring transaction, clears the mark; a set left staged (its writer failed or died) is
/// collected once it is kStagedLifetime old. Must be called outside a transaction.
Result<int64_t> StageChunks(Db& db, const void* bytes, size_t size, double now);

/// Clears the staged mark of `set_id` (in the caller's transaction); kInternal if it is gone.
Status ClaimStaged(Db& db, int64_t set_id);

/// Deletes chunk sets at once, 16 chunks per transaction (a failed write's staged sets).
Status DropChunkSets(Db& db, const std::vector<int64_t>& set_ids);

/// Seconds after which a staged set no row claimed is collected (1 h: longer than any write).
inline constexpr double kStagedLifetime = 3600.0;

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

/// Deletes every chunk set that no trajectory or dataset refers to (and that is not staged, or
/// was staged over kStagedLifetime before `now`), 16 chunks per transaction, then runs the
/// incremental vacuum in steps; after each step it waits as long as the step took, so that
/// other writers (under their busy timeout) get the lock. Must be called outside a transaction.
Result<ChunkCollection> CollectOrphanChunks(Db& db, double now);

}  // namespace jointlab::storage::internal
