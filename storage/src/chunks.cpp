#include "chunks.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <string>
#include <thread>

namespace jointlab::storage::internal {

namespace {

constexpr int64_t kChunksPerStep = 16;         // 16 MiB written or freed per transaction
constexpr int64_t kVacuumPagesPerStep = 4096;  // 16 MiB of 4 KiB pages

// These steps commit without waiting for the disk (synchronous NORMAL: in WAL mode a commit
// is then durable at the next one that waits, or the checkpoint). Safe here: a lost step of a
// collection only leaves chunks to collect again, and staged chunks count only once the job's
// own (fully synced) transaction claims them, which makes every earlier frame durable too.
// It saves a disk wait per step.
class RelaxedSync {
 public:
  explicit RelaxedSync(Db& db) : db_(db) {
    Result<int64_t> mode = db.QueryInt("PRAGMA synchronous");
    if (mode.ok() && *mode > 1) {
      saved_ = *mode;
      (void)db_.Exec("PRAGMA synchronous = NORMAL");
    }
  }
  ~RelaxedSync() {
    if (saved_ > 0) (void)db_.Exec("PRAGMA synchronous = " + std::to_string(saved_));
  }
  RelaxedSync(const RelaxedSync&) = delete;
  RelaxedSync& operator=(const RelaxedSync&) = delete;

 private:
  Db& db_;
  int64_t saved_ = 0;
};

// Leaves the lock free for as long as the last step held it (at least 1 ms).
void YieldAfter(std::chrono::steady_clock::time_point started) {
  const auto took = std::chrono::steady_clock::now() - started;
  std::this_thread::sleep_for(
      std::max<std::chrono::steady_clock::duration>(took, std::chrono::milliseconds(1)));
}

// The ids of chunk sets that no trajectory or dataset refers to, and that no writer is still
// staging.
Result<std::vector<int64_t>> OrphanSets(Db& db, double now) {
  ST_ASSIGN_OR_RETURN(
      Query q,
      db.Prepare("SELECT id FROM chunk_sets s WHERE (staged_at IS NULL OR staged_at < ?1) AND "
                 "NOT EXISTS (SELECT 1 FROM trajectories t WHERE t.chunk_set = s.id) AND NOT "
                 "EXISTS (SELECT 1 FROM datasets d WHERE d.chunk_set = s.id) ORDER BY id"));
  q.Bind(1, now - kStagedLifetime);
  std::vector<int64_t> out;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out.push_back(q.Int(0));
  }
  return out;
}

// One step: up to kChunksPerStep chunks of `set_id`, or the set itself once it has none.
// Returns the chunks deleted, -1 when the set was deleted; adds the pages freed to `*freed`.
Result<int64_t> DeleteSomeChunks(Db& db, int64_t set_id, int64_t* freed) {
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(db));
  ST_ASSIGN_OR_RETURN(const int64_t free_before, db.QueryInt("PRAGMA freelist_count"));
  {
    // Lowest first: the pages freed last (the set's end, nearest the end of the file) are then
    // at the head of the free list, where the vacuum looks for the file's last pages. Freed
    // highest first, the vacuum searched the list for each page: 9.8 s for 256 MB, against
    // 0.88 s this way (16 steps of at most 64 ms; the deletion itself 17 of at most 76 ms).
    ST_ASSIGN_OR_RETURN(Query q,
                        db.Prepare("DELETE FROM chunks WHERE set_id = ?1 AND seq IN (SELECT seq "
                                   "FROM chunks WHERE set_id = ?1 ORDER BY seq LIMIT ?2)"));
    JL_RETURN_IF_ERROR(q.Bind(1, set_id).Bind(2, kChunksPerStep).Run());
  }
  int64_t deleted = db.Changes();
  if (deleted == 0) {
    // Referred to again meanwhile? Never: set ids are not reused and rows are written with
    // their chunks in one transaction; the check costs one index probe.
    ST_ASSIGN_OR_RETURN(Query q, db.Prepare("DELETE FROM chunk_sets WHERE id = ?1 AND NOT EXISTS "
                                            "(SELECT 1 FROM trajectories WHERE chunk_set = ?1) "
                                            "AND NOT EXISTS (SELECT 1 FROM datasets WHERE "
                                            "chunk_set = ?1)"));
    JL_RETURN_IF_ERROR(q.Bind(1, set_id).Run());
    deleted = -1;
  }
  ST_ASSIGN_OR_RETURN(const int64_t free_after, db.QueryInt("PRAGMA freelist_count"));
  JL_RETURN_IF_ERROR(txn.Commit());
  *freed += std::max<int64_t>(0, free_after - free_before);
  return deleted;
}

}  // namespace

Result<int64_t> StageChunks(Db& db, const void* bytes, size_t size, double now) {
  const RelaxedSync relaxed(db);
  int64_t set_id = 0;
  {
    ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(db));
    ST_ASSIGN_OR_RETURN(Query q,
                        db.Prepare("INSERT INTO chunk_sets (bytes, staged_at) VALUES (?1, ?2)"));
    JL_RETURN_IF_ERROR(q.Bind(1, static_cast<int64_t>(size)).Bind(2, now).Run());
    set_id = sqlite3_last_insert_rowid(db.raw());
    JL_RETURN_IF_ERROR(txn.Commit());
  }
  const auto* p = static_cast<const uint8_t*>(bytes);
  size_t off = 0;
  int64_t seq = 0;
  while (off < size) {
    const auto started = std::chrono::steady_clock::now();
    {
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(db));
      for (int64_t k = 0; k < kChunksPerStep && off < size; ++k, ++seq, off += kChunkBytes) {
        ST_ASSIGN_OR_RETURN(Query q, db.Prepare("INSERT INTO chunks (set_id, seq, data) VALUES "
                                                "(?1, ?2, ?3)"));
        JL_RETURN_IF_ERROR(q.Bind(1, set_id)
                               .Bind(2, seq)
                               .BindBlobStatic(3, p + off, std::min(kChunkBytes, size - off))
                               .Run());
      }
      JL_RETURN_IF_ERROR(txn.Commit());
    }
    YieldAfter(started);
  }
  return set_id;
}

Status ClaimStaged(Db& db, int64_t set_id) {
  ST_ASSIGN_OR_RETURN(
      Query q, db.Prepare("UPDATE chunk_sets SET staged_at = NULL WHERE id = ?1 AND staged_at IS "
                          "NOT NULL"));
  JL_RETURN_IF_ERROR(q.Bind(1, set_id).Run());
  if (db.Changes() != 1)
    return Status(StatusCode::kInternal,
                  "staged chunk set " + std::to_string(set_id) + " is gone or claimed already");
  return Status::Ok();
}

Status DropChunkSets(Db& db, const std::vector<int64_t>& set_ids) {
  const RelaxedSync relaxed(db);
  for (const int64_t id : set_ids) {
    int64_t freed = 0;
    for (;;) {
      ST_ASSIGN_OR_RETURN(const int64_t n, DeleteSomeChunks(db, id, &freed));
      if (n < 0) break;
    }
  }
  return Status::Ok();
}

Result<int64_t> WriteChunks(Db& db, const void* bytes, size_t size) {
  {
    ST_ASSIGN_OR_RETURN(Query q, db.Prepare("INSERT INTO chunk_sets (bytes) VALUES (?1)"));
    JL_RETURN_IF_ERROR(q.Bind(1, static_cast<int64_t>(size)).Run());
  }
  const int64_t set_id = sqlite3_last_insert_rowid(db.raw());
  const auto* p = static_cast<const uint8_t*>(bytes);
  for (size_t off = 0, seq = 0; off < size; off += kChunkBytes, ++seq) {
    ST_ASSIGN_OR_RETURN(Query q,
                        db.Prepare("INSERT INTO chunks (set_id, seq, data) VALUES (?1, ?2, ?3)"));
    JL_RETURN_IF_ERROR(q.Bind(1, set_id)
                           .Bind(2, static_cast<int64_t>(seq))
                           .BindBlobStatic(3, p + off, std::min(kChunkBytes, size - off))
                           .Run());
  }
  return set_id;
}

Status ReadChunks(Db& db, int64_t set_id, size_t offset, size_t size, uint8_t* out,
                  const std::string& what) {
  if (size == 0) return Status::Ok();
  const int64_t first = static_cast<int64_t>(offset / kChunkBytes);
  const int64_t last = static_cast<int64_t>((offset + size - 1) / kChunkBytes);
  ST_ASSIGN_OR_RETURN(Query q, db.Prepare("SELECT seq, data FROM chunks WHERE set_id = ?1 AND "
                                          "seq BETWEEN ?2 AND ?3 ORDER BY seq"));
  q.Bind(1, set_id).Bind(2, first).Bind(3, last);
  int64_t expect = first;
  size_t done = 0;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    if (q.Int(0) != expect) break;
    const auto blob = q.Blob(1);
    const size_t start = static_cast<size_t>(expect) * kChunkBytes;
    const size_t from = offset > start ? offset - start : 0;
    const size_t want = std::min(size - done, kChunkBytes - from);
    if (blob.second < from + want)
      return Status(StatusCode::kInternal, what + ": chunk " + std::to_string(expect) + " of set " +
                                               std::to_string(set_id) + " holds " +
                                               std::to_string(blob.second) + " bytes, fewer than " +
                                               std::to_string(from + want));
    std::memcpy(out + done, static_cast<const uint8_t*>(blob.first) + from, want);
    done += want;
    ++expect;
  }
  if (done != size)
    return Status(StatusCode::kInternal, what + ": chunk " + std::to_string(expect) + " of set " +
                                             std::to_string(set_id) + " is missing");
  return Status::Ok();
}

Result<int64_t> FreePages(Db& db) {
  return db.QueryInt("PRAGMA freelist_count");
}

Result<ChunkCollection> CollectOrphanChunks(Db& db, double now) {
  const RelaxedSync relaxed(db);
  ChunkCollection c;
  ST_ASSIGN_OR_RETURN(const int64_t page, db.QueryInt("PRAGMA page_size"));
  ST_ASSIGN_OR_RETURN(const std::vector<int64_t> sets, OrphanSets(db, now));
  int64_t freed_pages = 0;
  for (const int64_t id : sets) {
    for (;;) {
      const auto started = std::chrono::steady_clock::now();
      ST_ASSIGN_OR_RETURN(const int64_t n, DeleteSomeChunks(db, id, &freed_pages));
      YieldAfter(started);
      if (n < 0) break;
      c.chunks += n;
    }
    ++c.sets;
  }
  c.freed_bytes = freed_pages * page;
  ST_ASSIGN_OR_RETURN(const int64_t mode, db.QueryInt("PRAGMA auto_vacuum"));
  if (mode != 2) return c;
  ST_ASSIGN_OR_RETURN(int64_t pages, db.QueryInt("PRAGMA page_count"));
  for (;;) {
    ST_ASSIGN_OR_RETURN(const int64_t free_pages, db.QueryInt("PRAGMA freelist_count"));
    if (free_pages == 0) break;
    const auto started = std::chrono::steady_clock::now();
    JL_RETURN_IF_ERROR(
        db.Exec("PRAGMA incremental_vacuum(" + std::to_string(kVacuumPagesPerStep) + ")"));
    ST_ASSIGN_OR_RETURN(const int64_t after, db.QueryInt("PRAGMA page_count"));
    YieldAfter(started);
    if (after >= pages) break;  // nothing more was given back
    c.returned_bytes += (pages - after) * page;
    pages = after;
  }
  return c;
}

}  // namespace jointlab::storage::internal
