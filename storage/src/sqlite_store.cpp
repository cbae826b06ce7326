// The SQLite Store: one connection, cached prepared statements, bound parameters only; every
// change of more than one row runs in one BEGIN IMMEDIATE transaction. This file: opening
// and the job life cycle; sqlite_results.cpp: results, datasets, deletion, maintenance.
#include "jointlab/storage/sqlite_store.h"

#include <thread>

#include "job_query.h"
#include "lifecycle.h"
#include "migrations.h"
#include "sqlite_store_impl.h"

namespace jointlab::storage {

Status SqliteOptions::Validate() const {
  if (busy_timeout_ms < 0 || busy_timeout_ms > 3600000) {
    return Status::Invalid("busy_timeout_ms", "must be within [0, 3600000] ms, got " +
                                                  std::to_string(busy_timeout_ms));
  }
  if (cache_kib < 64 || cache_kib > 1048576)
    return Status::Invalid("cache_kib",
                           "must be within [64, 1048576] KiB, got " + std::to_string(cache_kib));
  return Status::Ok();
}

namespace internal {

Result<JobPage> SqliteStore::SqlListJobs(const JobFilter& filter) {
  // Fixed fragments with every value bound (job_query.cpp); filtered shapes are prepared
  // afresh, the plain ones are cached.
  ST_ASSIGN_OR_RETURN(
      internal::JobQuery jq,
      internal::BuildJobQuery(filter, internal::SqlDialect::kSqlite,
                              filter.documents ? JOB_COLUMNS : JOB_LIST_COLUMNS, JOB_FROM));
  ST_ASSIGN_OR_RETURN(Query q,
                      filter.conditions.empty() ? db_->Prepare(jq.sql) : db_->PrepareOnce(jq.sql));
  for (size_t i = 0; i < jq.values.size(); ++i) {
    const internal::SqlValue& v = jq.values[i];
    const int k = static_cast<int>(i + 1);
    switch (v.kind) {
      case internal::SqlValue::Kind::kText:
        q.Bind(k, v.text);
        break;
      case internal::SqlValue::Kind::kReal:
        q.Bind(k, v.real);
        break;
      case internal::SqlValue::Kind::kInt:
        q.Bind(k, v.integer);
        break;
    }
  }
  JobPage page;
  bool last_has = false;
  double last_value = 0.0;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    if (static_cast<int>(page.jobs.size()) == filter.limit) {
      page.next_cursor = internal::NextJobCursor(filter, page.jobs.back(), last_has, last_value);
      break;
    }
    ST_ASSIGN_OR_RETURN(JobRecord rec, ReadJob(q));
    if (jq.sorted_by_metric) {
      last_has = !q.IsNull(kJobColumnCount);
      last_value = q.Real(kJobColumnCount);
    }
    page.jobs.push_back(std::move(rec));
  }
  return page;
}

Result<std::optional<JobRecord>> SqliteStore::SqlClaimNextJob(const std::string& worker_id,
                                                              double lease_seconds, double now,
                                                              const ClaimScope& scope) {
  // "... AND type IN (?1, ?2) AND type NOT IN (?3)": the types are bound, never spliced.
  std::string sql = "SELECT id FROM jobs WHERE status = 'queued'";
  int n = 0;
  for (const auto* list : {&scope.only_types, &scope.except_types}) {
    if (list->empty()) continue;
    sql += list == &scope.only_types ? " AND type IN (" : " AND type NOT IN (";
    for (size_t i = 0; i < list->size(); ++i) sql += (i ? ", ?" : "?") + std::to_string(++n);
    sql += ")";
  }
  // Fair share: the oldest queued job, unless it is a study's child while that study already
  // runs one and a job of no study waits: then that job. A study of thousands of children
  // never holds every worker while other users' jobs wait behind it.
  const std::string oldest = "SELECT id, coalesce(parent_id, '') FROM jobs WHERE " +
                             sql.substr(sql.find("status = 'queued'")) +
                             " ORDER BY created_at, id LIMIT 1";
  const std::string top_level = "SELECT id, '' FROM jobs WHERE " +
                                sql.substr(sql.find("status = 'queued'")) +
                                " AND (parent_id IS NULL OR parent_id = '') "
                                "ORDER BY created_at, id LIMIT 1";
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  std::string id, parent;
  auto pick = [&](const std::string& text, bool& found) -> Status {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare(text));
    int at = 0;
    for (const auto* list : {&scope.only_types, &scope.except_types})
      for (const std::string& t : *list) q.Bind(++at, t);
    ST_ASSIGN_OR_RETURN(found, q.Step());
    if (found) {
      id = q.Text(0);
      parent = q.Text(1);
    }
    return Status::Ok();
  };
  bool found = false;
  JL_RETURN_IF_ERROR(pick(oldest, found));
  if (!found) {
    JL_RETURN_IF_ERROR(txn.Commit());
    return std::optional<JobRecord>();
  }
  if (!parent.empty()) {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT EXISTS (SELECT 1 FROM jobs WHERE "
                                              "parent_id = ?1 AND status = 'running')"));
    q.Bind(1, parent);
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (row && q.Int(0) != 0) {
      const std::string child = id;
      bool other = false;
      JL_RETURN_IF_ERROR(pick(top_level, other));
      if (!other) id = child;
    }
  }
  {
    ST_ASSIGN_OR_RETURN(Query q,
                        db_->Prepare("UPDATE jobs SET status = 'running', attempt = attempt + 1, "
                                     "lease_owner = ?2, lease_deadline = ?3, started_at = ?4, "
                                     "progress_json = '', finished_at = 0 "
                                     "WHERE id = ?1 AND status = 'queued'"));
    JL_RETURN_IF_ERROR(
        q.Bind(1, id).Bind(2, worker_id).Bind(3, now + lease_seconds).Bind(4, now).Run());
  }
  ST_ASSIGN_OR_RETURN(JobRecord rec, LoadJob(id));
  JL_RETURN_IF_ERROR(txn.Commit());
  return std::optional<JobRecord>(std::move(rec));
}

Status SqliteStore::SqlRenewLease(const std::string& job_id, int attempt,
                                  const std::string& worker_id, double new_deadline) {
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("UPDATE jobs SET lease_deadline = ?4 WHERE id = ?1 "
                                              "AND status = 'running' AND attempt = ?2 "
                                              "AND lease_owner = ?3"));
    JL_RETURN_IF_ERROR(
        q.Bind(1, job_id).Bind(2, attempt).Bind(3, worker_id).Bind(4, new_deadline).Run());
  }
  if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, &worker_id);
  return txn.Commit();
}

Result<bool> SqliteStore::SqlUpdateProgress(const std::string& job_id, int attempt,
                                            const std::string& progress_json) {
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("UPDATE jobs SET progress_json = ?3 WHERE id = ?1 "
                                              "AND status = 'running' AND attempt = ?2"));
    JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, attempt).Bind(3, progress_json).Run());
  }
  if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, nullptr);
  bool cancel = false;
  {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT cancel_requested FROM jobs WHERE id = ?1"));
    q.Bind(1, job_id);
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    cancel = row && q.Int(0) != 0;
  }
  JL_RETURN_IF_ERROR(txn.Commit());
  return cancel;
}

// The rows of a finishing job's results: metrics, trajectories and models (inside
// CompleteJob's transaction).
Status SqliteStore::InsertOutcomeRows(const std::string& job_id, const JobOutcome& o, double now,
                                      const std::map<size_t, int64_t>* staged) {
  for (const auto& m : o.metrics) {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("INSERT INTO metrics (job_id, name, value) "
                                              "VALUES (?1, ?2, ?3) ON CONFLICT (job_id, name) "
                                              "DO UPDATE SET value = excluded.value"));
    q.Bind(1, job_id).Bind(2, m.first);
    if (std::isnan(m.second)) {
      q.BindNull(3);  // SQLite would store NULL for a NaN anyway; say so
    } else {
      q.Bind(3, m.second);
    }
    JL_RETURN_IF_ERROR(q.Run());
  }
  for (size_t i = 0; i < o.trajectories.size(); ++i) {
    const Trajectory& t = o.trajectories[i];
    const Float64Bytes bytes(t.data);
    const bool chunked = bytes.size > internal::kInlineBytes;
    int64_t chunk_set = 0;
    const auto ahead = staged ? staged->find(i) : std::map<size_t, int64_t>::const_iterator();
    if (staged && ahead != staged->end()) {
      chunk_set = ahead->second;
      JL_RETURN_IF_ERROR(internal::ClaimStaged(*db_, chunk_set));
    } else if (chunked) {
      ST_ASSIGN_OR_RETURN(chunk_set, internal::WriteChunks(*db_, bytes.data, bytes.size));
    }
    ST_ASSIGN_OR_RETURN(
        Query q, db_->Prepare("INSERT INTO trajectories (job_id, name, dt, n_columns, n_rows, "
                              "columns, data, chunk_set) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)"));
    q.Bind(1, job_id)
        .Bind(2, t.name)
        .Bind(3, t.dt)
        .Bind(4, static_cast<int64_t>(t.columns.size()))
        .Bind(5, t.rows)
        .Bind(6, internal::EncodeColumns(t.columns))
        .BindBlobStatic(7, bytes.data, chunked ? 0 : bytes.size);
    if (chunked) {
      q.Bind(8, chunk_set);
    } else {
      q.BindNull(8);
    }
    JL_RETURN_IF_ERROR(q.Run());
  }
  for (const Model& m : o.models) {
    const Float64Bytes bytes(m.weights);
    const std::string id = m.id.empty() ? GenerateId(now) : m.id;
    ST_ASSIGN_OR_RETURN(Query q,
                        db_->Prepare("INSERT INTO models (id, job_id, kind, structure_json, "
                                     "scaling_json, created_at, n_weights, weights) "
                                     "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)"));
    q.Bind(1, id)
        .Bind(2, job_id)
        .Bind(3, m.kind)
        .Bind(4, m.structure_json)
        .Bind(5, m.scaling_json)
        .Bind(6, m.created_at > 0 ? m.created_at : now)
        .Bind(7, static_cast<int64_t>(m.weights.size()))
        .BindBlobStatic(8, bytes.data, bytes.size);
    Status st = q.Run();
    if (st.code() == StatusCode::kFailedPrecondition) {
      return Status(st.code(), "model id " + id + " exists already (" + st.message() + ")");
    }
    JL_RETURN_IF_ERROR(st);
  }
  return Status::Ok();
}

Status SqliteStore::SqlCompleteJob(const std::string& job_id, int attempt, const JobOutcome& o) {
  JL_RETURN_IF_ERROR(ValidateOutcome(job_id, o));
  const double now = Now();
  // Large trajectories are written ahead in short transactions (chunks.h); a failure below
  // drops them again (or the next deletion collects them within the hour).
  std::map<size_t, int64_t> staged;
  std::vector<int64_t> staged_ids;
  auto drop_staged = [&](Status st) {
    if (!staged_ids.empty()) (void)internal::DropChunkSets(*db_, staged_ids);
    return st;
  };
  for (size_t i = 0; i < o.trajectories.size(); ++i) {
    const Float64Bytes bytes(o.trajectories[i].data);
    if (bytes.size <= internal::kInlineBytes) continue;
    Result<int64_t> id = internal::StageChunks(*db_, bytes.data, bytes.size, now);
    if (!id.ok()) return drop_staged(id.status());
    staged[i] = *id;
    staged_ids.push_back(*id);
  }
  bool stored = false;
  Status done = CompleteJobRows(job_id, attempt, o, now, staged, &stored);
  if (!done.ok() || !stored) return drop_staged(done);
  return done;
}

// CompleteJob's transaction, with the trajectories staged ahead.
Status SqliteStore::CompleteJobRows(const std::string& job_id, int attempt, const JobOutcome& o,
                                    double now, const std::map<size_t, int64_t>& staged,
                                    bool* stored) {
  {
    ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
    std::string status;
    int64_t current_attempt = 0;
    int64_t completed_attempt = 0;
    {
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT status, attempt, completed_attempt "
                                                "FROM jobs WHERE id = ?1"));
      q.Bind(1, job_id);
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) return NotFound("job " + job_id);
      status = q.Text(0);
      current_attempt = q.Int(1);
      completed_attempt = q.Int(2);
    }
    if (status != kStatusRunning || current_attempt != attempt) {
      if (IsTerminalJobStatus(status) && completed_attempt == attempt && status == o.status) {
        return Status::Ok();  // this attempt was completed already: the first write stands
      }
      return Status(StatusCode::kFailedPrecondition,
                    "job " + job_id + " is " + status + " at attempt " +
                        std::to_string(current_attempt) + ", not running as attempt " +
                        std::to_string(attempt) + "; the outcome was not stored");
    }
    {
      ST_ASSIGN_OR_RETURN(
          Query q, db_->Prepare("UPDATE jobs SET status = ?2, error = ?4, error_code = ?3, "
                                "finished_at = ?5, completed_attempt = ?6, lease_deadline = 0 "
                                "WHERE id = ?1 AND status = 'running' AND attempt = ?6"));
      const std::string code =
          o.status == kStatusSucceeded ? std::string()
          : !o.error_code.empty()
              ? o.error_code
              : std::string(o.status == kStatusCancelled ? "cancelled" : "internal");
      JL_RETURN_IF_ERROR(q.Bind(1, job_id)
                             .Bind(2, o.status)
                             .Bind(3, code)
                             .Bind(4, o.error)
                             .Bind(5, now)
                             .Bind(6, attempt)
                             .Run());
    }
    {
      ST_ASSIGN_OR_RETURN(
          Query q, db_->Prepare("UPDATE job_documents SET result_json = ?2 WHERE job_id = ?1"));
      JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, o.result_json).Run());
    }
    JL_RETURN_IF_ERROR(InsertOutcomeRows(job_id, o, now, &staged));
    for (const Artifact& a : o.artifacts) JL_RETURN_IF_ERROR(UpsertArtifact(job_id, a, now));
    JL_RETURN_IF_ERROR(txn.Commit());
    *stored = true;
    return Status::Ok();
  }
}

Result<JobRecord> SqliteStore::SqlRequestCancel(const std::string& job_id) {
  const double now = Now();
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  ST_ASSIGN_OR_RETURN(JobRecord job, LoadJob(job_id));
  if (job.status == kStatusQueued) {
    ST_ASSIGN_OR_RETURN(Query q,
                        db_->Prepare("UPDATE jobs SET status = 'cancelled', cancel_requested = 1, "
                                     "finished_at = ?2, error = 'cancelled before it started', "
                                     "error_code = 'cancelled' "
                                     "WHERE id = ?1 AND status = 'queued'"));
    JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, now).Run());
  } else if (job.status == kStatusRunning) {
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("UPDATE jobs SET cancel_requested = 1 "
                                              "WHERE id = ?1 AND status = 'running'"));
    JL_RETURN_IF_ERROR(q.Bind(1, job_id).Run());
  } else {
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job_id + " has finished (" + job.status + "); it cannot be cancelled");
  }
  ST_ASSIGN_OR_RETURN(job, LoadJob(job_id));
  JL_RETURN_IF_ERROR(txn.Commit());
  return job;
}

Result<std::vector<Lease>> SqliteStore::SqlRunningLeases() {
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT id, attempt, lease_owner, lease_deadline "
                                            "FROM jobs WHERE status = 'running' "
                                            "ORDER BY created_at, id"));
  std::vector<Lease> out;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out.push_back(Lease{q.Text(0), static_cast<int>(q.Int(1)), q.Text(2), q.Real(3)});
  }
  return out;
}

Status SqliteStore::SqlReleaseJob(const std::string& job_id, int attempt,
                                  const std::string& worker_id, const std::string& note) {
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  {
    ST_ASSIGN_OR_RETURN(
        Query q, db_->Prepare("UPDATE jobs SET status = 'queued', attempt = attempt - 1, "
                              "error = ?4, lease_deadline = 0, lease_owner = '', "
                              "started_at = 0, progress_json = '' WHERE id = ?1 "
                              "AND status = 'running' AND attempt = ?2 AND lease_owner = ?3"));
    JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, attempt).Bind(3, worker_id).Bind(4, note).Run());
  }
  if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, &worker_id);
  return txn.Commit();
}

Result<std::map<std::string, int64_t>> SqliteStore::SqlCountJobsByStatus() {
  std::map<std::string, int64_t> out = internal::ZeroStatusCounts();
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT status, count(*) FROM jobs GROUP BY status"));
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out[q.Text(0)] = q.Int(1);
  }
  return out;
}

Result<int64_t> SqliteStore::SqlQueueDepth() {
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT count(*) FROM jobs WHERE status = 'queued'"));
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  return row ? q.Int(0) : int64_t{0};
}

Result<JobStatistics> SqliteStore::SqlJobStats(const std::vector<double>& bounds) {
  JobStatistics out;
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT status, type, count(*) FROM jobs "
                                            "GROUP BY status, type"));
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out.by_status_type[{q.Text(0), q.Text(1)}] = q.Int(2);
  }
  ST_ASSIGN_OR_RETURN(Query d, db_->Prepare("SELECT type, finished_at - started_at FROM jobs "
                                            "WHERE finished_at > 0 AND started_at > 0"));
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, d.Step());
    if (!row) break;
    JobStatistics::Durations& h = out.durations_by_type[d.Text(0)];
    if (h.le.empty()) h.le.assign(bounds.size(), 0);
    const double s = std::max(0.0, d.Real(1));
    for (size_t i = 0; i < bounds.size(); ++i)
      if (s <= bounds[i]) ++h.le[i];
    ++h.count;
    h.sum_seconds += s;
  }
  return out;
}

Result<JobRecord> SqliteStore::LoadJob(const std::string& job_id) {
  ST_ASSIGN_OR_RETURN(Query q,
                      db_->Prepare("SELECT " JOB_COLUMNS " FROM " JOB_FROM " WHERE id = ?1"));
  q.Bind(1, job_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  if (!row) return NotFound("job " + job_id);
  return ReadJob(q);
}

// Ok when the job exists, else kNotFound naming it.
Status SqliteStore::RequireJob(const std::string& job_id) {
  JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT 1 FROM jobs WHERE id = ?1"));
  q.Bind(1, job_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  return row ? Status::Ok() : NotFound("job " + job_id);
}

// kNotFound for a part of a job: names the job when it is the job that is missing.
// Why a guarded update of a running attempt touched no row (inside the caller's txn).
// Inserts one queued job (inside the caller's transaction).
// Inside the write transaction: no deletion can come between this check and the insert.
Status SqliteStore::LockRequired(const std::string& id) {
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT 1 FROM datasets WHERE id = ?1 UNION ALL "
                                            "SELECT 1 FROM models WHERE id = ?1 UNION ALL "
                                            "SELECT 1 FROM jobs WHERE id = ?1"));
  q.Bind(1, id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  return row ? Status::Ok() : internal::RequiredGone(id);
}

Status SqliteStore::InsertJobRows(JobRecord& rec) {
  for (int tries = 0;; ++tries) {
    rec.id = GenerateId(rec.created_at);
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("INSERT INTO jobs (id, type, name, status, "
                                              "max_attempts, parent_id, created_at) "
                                              "VALUES (?1, ?2, ?3, 'queued', ?5, ?6, ?7)"));
    q.Bind(1, rec.id)
        .Bind(2, rec.type)
        .Bind(3, rec.name)
        .Bind(5, rec.max_attempts)
        .Bind(7, rec.created_at);
    if (rec.parent_id.empty())
      q.BindNull(6);
    else
      q.Bind(6, rec.parent_id);
    Status st = q.Run();
    // A clash of 80 random bits within one millisecond: draw again.
    if (st.code() == StatusCode::kFailedPrecondition && tries < 3) continue;
    JL_RETURN_IF_ERROR(st);
    ST_ASSIGN_OR_RETURN(Query d, db_->Prepare("INSERT INTO job_documents (job_id, spec_json, "
                                              "digest_json) VALUES (?1, ?2, ?3)"));
    JL_RETURN_IF_ERROR(d.Bind(1, rec.id).Bind(2, rec.spec_json).Bind(3, rec.digest_json).Run());
    ST_ASSIGN_OR_RETURN(Query refs, db_->Prepare(internal::JobRefsInsertSql()));
    return refs.Bind(1, rec.id).Bind(2, rec.spec_json).Run();
  }
}

Status SqliteStore::UpsertArtifact(const std::string& job_id, const Artifact& a, double now) {
  ST_ASSIGN_OR_RETURN(Query q,
                      db_->Prepare("INSERT INTO artifacts (job_id, name, content_type, updated_at, "
                                   "size_bytes, bytes) VALUES (?1, ?2, ?3, ?4, ?5, ?6) "
                                   "ON CONFLICT (job_id, name) DO UPDATE SET content_type = "
                                   "excluded.content_type, updated_at = excluded.updated_at, "
                                   "size_bytes = excluded.size_bytes, bytes = excluded.bytes"));
  q.Bind(1, job_id)
      .Bind(2, a.name)
      .Bind(3, a.content_type)
      .Bind(4, now)
      .Bind(5, static_cast<int64_t>(a.bytes.size()))
      .BindBlobStatic(6, a.bytes.data(), a.bytes.size());
  return q.Run();
}

Result<Model> SqliteStore::ReadModel(const Query& q) {
  Model m;
  m.id = q.Text(0);
  m.job_id = q.Text(1);
  m.kind = q.Text(2);
  m.structure_json = q.Text(3);
  m.scaling_json = q.Text(4);
  m.created_at = q.Real(5);
  const auto blob = q.Blob(7);
  ST_ASSIGN_OR_RETURN(m.weights,
                      internal::DecodeFloat64(blob.first, blob.second, q.Int(6), "model " + m.id));
  return m;
}

// Returns orphaned running jobs to the queue (or ends them), in one transaction.
Result<std::vector<JobRecord>> SqliteStore::Requeue(Orphans which, double now,
                                                    const std::string& worker_id,
                                                    const std::string& reason_in,
                                                    const std::vector<std::string>* spare) {
  const std::string reason = reason_in.empty() ? std::string("worker lost") : reason_in;
  struct Orphan {
    std::string id, owner;
    int64_t attempt, max_attempts;
    bool cancel;
  };
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  std::vector<Orphan> orphans;
  {
    const char* sql = nullptr;
    switch (which) {
      case Orphans::kExpired:
        sql =
            "SELECT id, lease_owner, attempt, max_attempts, cancel_requested FROM jobs "
            "WHERE status = 'running' AND lease_deadline < ?1 ORDER BY created_at, id";
        break;
      case Orphans::kOfWorker:
        sql =
            "SELECT id, lease_owner, attempt, max_attempts, cancel_requested FROM jobs "
            "WHERE status = 'running' AND lease_owner = ?1 ORDER BY created_at, id";
        break;
      case Orphans::kAll:
        sql =
            "SELECT id, lease_owner, attempt, max_attempts, cancel_requested FROM jobs "
            "WHERE status = 'running' ORDER BY created_at, id";
        break;
    }
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare(sql));
    if (which == Orphans::kExpired) q.Bind(1, now);
    if (which == Orphans::kOfWorker) q.Bind(1, worker_id);
    for (;;) {
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) break;
      Orphan o{q.Text(0), q.Text(1), q.Int(2), q.Int(3), q.Int(4) != 0};
      if (spare && std::find(spare->begin(), spare->end(), o.owner) != spare->end()) continue;
      orphans.push_back(std::move(o));
    }
  }
  std::vector<JobRecord> out;
  for (const Orphan& o : orphans) {
    const std::string why =
        which == Orphans::kExpired ? "lease of worker " + o.owner + " expired" : reason;
    const auto [status, error] = JudgeLostAttempt(o.cancel, o.attempt, o.max_attempts, why);
    {
      ST_ASSIGN_OR_RETURN(
          Query q,
          db_->Prepare("UPDATE jobs SET status = ?3, error = ?4, lease_deadline = 0, "
                       "error_code = CASE ?3 WHEN 'failed' THEN 'worker_lost' "
                       "WHEN 'cancelled' THEN 'cancelled' ELSE '' END, "
                       "lease_owner = CASE WHEN ?3 = 'queued' THEN '' ELSE lease_owner END, "
                       "started_at = CASE WHEN ?3 = 'queued' THEN 0 ELSE started_at END, "
                       "progress_json = CASE WHEN ?3 = 'queued' THEN '' ELSE progress_json END, "
                       "finished_at = CASE WHEN ?3 = 'queued' THEN 0 ELSE ?5 END "
                       "WHERE id = ?1 AND status = 'running' AND attempt = ?2"));
      JL_RETURN_IF_ERROR(
          q.Bind(1, o.id).Bind(2, o.attempt).Bind(3, status).Bind(4, error).Bind(5, now).Run());
    }
    ST_ASSIGN_OR_RETURN(JobRecord rec, LoadJob(o.id));
    out.push_back(std::move(rec));
  }
  JL_RETURN_IF_ERROR(txn.Commit());
  return out;
}

}  // namespace internal

using internal::Db;
using internal::SqliteStore;

Result<std::unique_ptr<Store>> OpenSqliteStore(const std::string& path,
                                               const SqliteOptions& options) {
  try {
    JL_RETURN_IF_ERROR(options.Validate());
    if (path.empty()) return Status::Invalid("path", "is empty");
    std::function<double()> clock =
        options.clock ? options.clock : std::function<double()>(internal::WallClockSeconds);
    ST_ASSIGN_OR_RETURN(std::unique_ptr<Db> db, Db::Open(path, options.create_if_missing));
    const int rc = sqlite3_busy_timeout(db->raw(), options.busy_timeout_ms);
    if (rc != SQLITE_OK) return internal::SqliteStatus(rc, db->raw(), "cannot set busy timeout");
    // Switching to WAL needs a moment alone with the file: when several processes open a new
    // database at once SQLite answers "busy" without calling the busy handler, so retry here
    // within the busy timeout.
    // Another application's database is refused before anything is written to it.
    for (int waited_ms = 0;; waited_ms += 5) {
      const Status mine = internal::CheckJointlabDatabase(*db);
      if (mine.ok()) break;
      if (mine.code() != StatusCode::kUnavailable || waited_ms >= options.busy_timeout_ms)
        return mine;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    // A new database gives deleted space back (incremental vacuum): set before its first table.
    {
      ST_ASSIGN_OR_RETURN(const std::string tables,
                          db->QueryText("SELECT count(*) FROM sqlite_master"));
      if (tables == "0") JL_RETURN_IF_ERROR(db->Exec("PRAGMA auto_vacuum = INCREMENTAL"));
    }
    std::string mode;
    for (int waited_ms = 0;; waited_ms += 5) {
      Result<std::string> m = db->QueryText("PRAGMA journal_mode = WAL");
      if (m.ok()) {
        mode = *m;
        break;
      }
      if (m.status().code() != StatusCode::kUnavailable || waited_ms >= options.busy_timeout_ms)
        return m.status();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    const bool in_memory = path == ":memory:" || mode == "memory";
    if (mode != "wal" && !in_memory) {
      return Status(StatusCode::kUnavailable,
                    "cannot switch " + path + " to WAL journal mode (it stays '" + mode + "')");
    }
    JL_RETURN_IF_ERROR(db->Exec("PRAGMA foreign_keys = ON"));
    JL_RETURN_IF_ERROR(db->Exec("PRAGMA synchronous = FULL"));
    JL_RETURN_IF_ERROR(db->Exec("PRAGMA cache_size = -" + std::to_string(options.cache_kib)));
    ST_ASSIGN_OR_RETURN(const std::string fk, db->QueryText("PRAGMA foreign_keys"));
    if (fk != "1") return Status(StatusCode::kInternal, "SQLite refused to enable foreign keys");
    JL_RETURN_IF_ERROR(internal::Migrate(*db, internal::Migrations(), clock));
    if (options.convert_to_incremental_vacuum && !in_memory) {
      const Status converted = internal::ConvertToIncrementalVacuum(*db);
      if (!converted.ok() && options.on_warning) options.on_warning(converted.message());
    }
    return std::unique_ptr<Store>(new SqliteStore(std::move(db), std::move(clock)));
  } catch (const std::exception& e) {
    return Status(StatusCode::kInternal,
                  std::string("unexpected error opening the store: ") + e.what());
  } catch (...) {
    return Status(StatusCode::kInternal, "unexpected error opening the store");
  }
}

}  // namespace jointlab::storage
