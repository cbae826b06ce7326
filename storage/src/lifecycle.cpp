#include "lifecycle.h"

#include "chunks.h"
#include "store_checks.h"

#include <algorithm>
#include <functional>
#include <set>

namespace jointlab::storage::internal {

namespace {

// The status of a job, or "" when there is none.
Result<std::string> StatusOf(Db& db, const std::string& job_id) {
  ST_ASSIGN_OR_RETURN(Query q, db.Prepare("SELECT status FROM jobs WHERE id = ?1"));
  q.Bind(1, job_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  return row ? q.Text(0) : std::string();
}

// The parent of a job and its status ("" and "" for a top-level job).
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

}  // namespace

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

Result<Deletion> DeleteWithReferrers(Db& db, const std::string& job_id,
                                     const std::string& dataset_id, bool cascade, bool dry_run,
                                     double now) {
  Deletion d;
  {
    ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(db));
    std::vector<std::string> queue;
    if (!dataset_id.empty()) {
      ST_ASSIGN_OR_RETURN(const bool exists, DatasetExists(db, dataset_id));
      if (!exists) return Status(StatusCode::kNotFound, "dataset " + dataset_id + " not found");
      ST_ASSIGN_OR_RETURN(queue, ReferrerIds(db, dataset_id));
      if (!queue.empty() && !cascade)
        return Status(StatusCode::kFailedPrecondition,
                      "dataset " + dataset_id + " is referred to by " + NamingJobs(queue) +
                          "; delete them first, or delete with cascade",
                      "cascade");
      d.datasets.push_back(dataset_id);
    } else {
      queue.push_back(job_id);
    }
    std::set<std::string> doomed;
    for (size_t i = 0; i < queue.size(); ++i) {
      const std::string id = queue[i];
      if (doomed.count(id)) continue;
      ST_ASSIGN_OR_RETURN(const std::string status, StatusOf(db, id));
      if (status.empty()) return Status(StatusCode::kNotFound, "job " + id + " not found");
      if (status == kStatusQueued || status == kStatusRunning)
        return Status(StatusCode::kFailedPrecondition,
                      "job " + id + " is " + status + ": cancel it first" +
                          (id == job_id ? "" : " (it refers to what is to be deleted)"));
      ST_ASSIGN_OR_RETURN(const auto parent, ParentOf(db, id));
      if (!parent.first.empty() && !doomed.count(parent.first) &&
          (parent.second == kStatusQueued || parent.second == kStatusRunning))
        return ChildOfRunningStudy(id, parent.first, parent.second);
      ST_ASSIGN_OR_RETURN(std::vector<std::string> refs, ReferrerIds(db, id));
      std::vector<std::string> others;
      for (const std::string& r : refs)
        if (!doomed.count(r)) others.push_back(r);
      if (!others.empty() && !cascade)
        return Status(StatusCode::kFailedPrecondition,
                      "job " + id + " is referred to by " + NamingJobs(others) +
                          "; delete them first, or delete with cascade",
                      "cascade");
      doomed.insert(id);
      d.jobs.push_back(id);
      queue.insert(queue.end(), others.begin(), others.end());
    }
    if (dry_run) {  // the transaction rolls back: nothing was changed
      std::sort(d.jobs.begin(), d.jobs.end(), std::greater<std::string>());
      return d;
    }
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
    JL_RETURN_IF_ERROR(txn.Commit());
    ST_ASSIGN_OR_RETURN(const int64_t page, db.QueryInt("PRAGMA page_size"));
    d.freed_bytes = std::max<int64_t>(0, free_after - free_before) * page;
  }
  // Newest first (ids sort by creation time): the order in which a client would have had to
  // delete them one by one, referrers before what they refer to.
  std::sort(d.jobs.begin(), d.jobs.end(), std::greater<std::string>());
  // The rows are gone; their chunks and pages go in short steps (chunks.h).
  ST_ASSIGN_OR_RETURN(const ChunkCollection c, CollectOrphanChunks(db, now));
  d.freed_bytes += c.freed_bytes;
  return d;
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
