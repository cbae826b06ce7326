#include "lifecycle.h"

#include "chunks.h"
#include "store_checks.h"

#include <algorithm>

namespace jointlab::storage::internal {

Result<std::string> StatusOf(Db& db, const std::string& job_id) {
  ST_ASSIGN_OR_RETURN(Query q, db.Prepare("SELECT status FROM jobs WHERE id = ?1"));
  q.Bind(1, job_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  return row ? q.Text(0) : std::string();
}

Result<std::pair<std::string, std::string>> ParentOf(Db& db, const std::string& job_id) {
  ST_ASSIGN_OR_RETURN(Query q, db.Prepare("SELECT p.id, p.status FROM jobs c JOIN jobs p ON "
                                          "p.id = c.parent_id WHERE c.id = ?1"));
  q.Bind(1, job_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  if (!row) return std::pair<std::string, std::string>{};
  return std::pair<std::string, std::string>{q.Text(0), q.Text(1)};
}

Result<bool> DatasetExists(Db& db, const std::string& id) {
  ST_ASSIGN_OR_RETURN(Query q, db.Prepare("SELECT 1 FROM datasets WHERE id = ?1"));
  q.Bind(1, id);
  return q.Step();
}

Result<std::vector<std::string>> ReferrerIds(Db& db, const std::string& id) {
  ST_ASSIGN_OR_RETURN(
      Query q, db.Prepare("SELECT j.id FROM jobs j WHERE j.id <> ?1 AND j.id IN ("
                          "SELECT id FROM jobs WHERE parent_id = ?1 "
                          "UNION SELECT job_id FROM job_refs WHERE ref_id = ?1 "
                          "UNION SELECT r.job_id FROM job_refs r JOIN models m ON r.ref_id = m.id "
                          "WHERE m.job_id = ?1) ORDER BY j.created_at, j.id"));
  q.Bind(1, id);
  std::vector<std::string> out;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out.push_back(q.Text(0));
  }
  return out;
}

Status DeleteRows(Db& db, Deletion& d) {
  ST_ASSIGN_OR_RETURN(const int64_t free_before, FreePages(db));
  // Children before parents or not: the parent reference is checked at commit.
  JL_RETURN_IF_ERROR(db.Exec("PRAGMA defer_foreign_keys = ON"));
  for (const std::string& id : d.jobs) {
    ST_ASSIGN_OR_RETURN(Query q, db.Prepare("DELETE FROM jobs WHERE id = ?1"));
    JL_RETURN_IF_ERROR(q.Bind(1, id).Run());
  }
  for (const std::string& id : d.datasets) {
    ST_ASSIGN_OR_RETURN(Query q, db.Prepare("DELETE FROM datasets WHERE id = ?1"));
    JL_RETURN_IF_ERROR(q.Bind(1, id).Run());
  }
  ST_ASSIGN_OR_RETURN(const int64_t free_after, FreePages(db));
  ST_ASSIGN_OR_RETURN(const int64_t page, db.QueryInt("PRAGMA page_size"));
  d.freed_bytes = std::max<int64_t>(0, free_after - free_before) * page;
  return Status::Ok();
}

Status AfterDeletion(Db& db, double now, Deletion& d) {
  // The rows are gone; their chunks and pages go in short steps (chunks.h).
  ST_ASSIGN_OR_RETURN(const ChunkCollection c, CollectOrphanChunks(db, now));
  d.freed_bytes += c.freed_bytes;
  return Status::Ok();
}

Status ConvertToIncrementalVacuum(Db& db) {
  ST_ASSIGN_OR_RETURN(const int64_t mode, db.QueryInt("PRAGMA auto_vacuum"));
  if (mode == 2) return Status::Ok();
  JL_RETURN_IF_ERROR(db.Exec("PRAGMA auto_vacuum = INCREMENTAL"));
  Status st = db.Exec("VACUUM");
  if (!st.ok()) {
    (void)db.Exec("PRAGMA auto_vacuum = NONE");
    return Status(st.code(), "could not convert the database to incremental vacuum (" +
                                 st.message() + "); deleted space is reused but not given back");
  }
  return Status::Ok();
}

}  // namespace jointlab::storage::internal
