// The SQLite Store: one connection, cached prepared statements, bound parameters only; every
// change of more than one row runs in one BEGIN IMMEDIATE transaction.
#include "jointlab/storage/sqlite_store.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <new>
#include <set>
#include <thread>
#include <utility>

#include "codec.h"
#include "lifecycle.h"
#include "migrations.h"
#include "sqlite_db.h"

namespace jointlab::storage {

Status SqliteOptions::Validate() const {
  if (busy_timeout_ms < 0 || busy_timeout_ms > 3600000) {
    return Status::Invalid("busy_timeout_ms", "must be within [0, 3600000] ms, got " +
                                                  std::to_string(busy_timeout_ms));
  }
  return Status::Ok();
}

namespace {

using internal::Db;
using internal::Query;
using internal::Txn;

// Column list shared by every query that reads a JobRecord (ReadJob follows this order).
// The documents live in job_documents (migration 3): every query reads jobs through JOB_FROM.
#define JOB_TAIL_COLUMNS                                                                  \
  "error, attempt, max_attempts, lease_owner, lease_deadline, progress_json, parent_id, " \
  "cancel_requested, created_at, started_at, finished_at, d.digest_json, error_code"
#define JOB_COLUMNS "id, type, name, status, d.spec_json, d.result_json, " JOB_TAIL_COLUMNS
// The same without the documents (lists): ReadJob gets empty texts for them.
#define JOB_LIST_COLUMNS "id, type, name, status, '', '', " JOB_TAIL_COLUMNS
#define JOB_FROM "jobs JOIN job_documents d ON d.job_id = jobs.id"

// Column list of the queries that read a Model (ReadModel follows this order).
#define MODEL_COLUMNS \
  "id, job_id, kind, structure_json, scaling_json, created_at, n_weights, weights"

constexpr size_t kMaxIdLength = 200;

Status NotFound(const std::string& what) {
  return Status(StatusCode::kNotFound, what + " not found");
}

Status CheckId(const std::string& id, const std::string& field) {
  if (id.empty()) return Status::Invalid(field, "is empty");
  if (id.size() > kMaxIdLength) return Status::Invalid(field, "is longer than 200 characters");
  return Status::Ok();
}

Status CheckFinite(double v, const std::string& field) {
  if (!std::isfinite(v)) return Status::Invalid(field, "must be finite");
  return Status::Ok();
}

int64_t CheckedProduct(int64_t a, int64_t b) {
  if (a < 0 || b < 0) return -1;
  if (a != 0 && b > INT64_MAX / 8 / a) return -1;
  return a * b;
}

// The bytes to bind for a float64 array: the vector itself on little-endian machines, else a
// swapped copy. Must outlive the Query it is bound to.
struct Float64Bytes {
  explicit Float64Bytes(const std::vector<double>& v) {
    if (internal::kNativeLittleEndian) {
      data = v.data();
    } else {
      owned = internal::EncodeFloat64(v);
      data = owned.data();
    }
    size = v.size() * sizeof(double);
  }
  std::vector<uint8_t> owned;
  const void* data = nullptr;
  size_t size = 0;
};

// A 2-D array (trajectory or dataset) as validated on write.
Status CheckArray(double dt, const std::vector<std::string>& columns, int64_t rows,
                  const std::vector<double>& data) {
  if (!std::isfinite(dt) || dt <= 0) return Status::Invalid("dt", "must be finite and > 0");
  JL_RETURN_IF_ERROR(internal::ValidateColumns(columns, "columns"));
  if (rows < 0) return Status::Invalid("rows", "must be >= 0");
  const int64_t n = CheckedProduct(static_cast<int64_t>(columns.size()), rows);
  if (n < 0 || static_cast<uint64_t>(n) != data.size()) {
    return Status::Invalid("data",
                           "has " + std::to_string(data.size()) + " values, columns x rows = " +
                               std::to_string(columns.size()) + " x " + std::to_string(rows));
  }
  return Status::Ok();
}

// Reads a 2-D array's shape, names and (when data_col >= 0) values, checking that they agree.
Status ReadArray(const Query& q, int n_columns_col, int n_rows_col, int columns_col, int data_col,
                 const std::string& what, std::vector<std::string>* columns, int64_t* rows,
                 std::vector<double>* data) {
  const int64_t n_columns = q.Int(n_columns_col);
  const int64_t n_rows = q.Int(n_rows_col);
  ST_ASSIGN_OR_RETURN(*columns, internal::DecodeColumns(q.Text(columns_col), what));
  const int64_t n = CheckedProduct(n_columns, n_rows);
  if (n_columns < 1 || n_rows < 0 || n < 0 || static_cast<int64_t>(columns->size()) != n_columns) {
    return Status(StatusCode::kInternal, what + ": stored shape " + std::to_string(n_columns) +
                                             " x " + std::to_string(n_rows) + " with " +
                                             std::to_string(columns->size()) +
                                             " column names is inconsistent");
  }
  *rows = n_rows;
  if (data_col >= 0) {
    const auto blob = q.Blob(data_col);
    ST_ASSIGN_OR_RETURN(*data, internal::DecodeFloat64(blob.first, blob.second, n, what));
  }
  return Status::Ok();
}

Result<JobRecord> ReadJob(const Query& q) {
  JobRecord j;
  j.id = q.Text(0);
  j.type = q.Text(1);
  j.name = q.Text(2);
  j.status = q.Text(3);
  j.spec_json = q.Text(4);
  j.result_json = q.Text(5);
  j.error = q.Text(6);
  const int64_t attempt = q.Int(7);
  const int64_t max_attempts = q.Int(8);
  if (attempt < 0 || attempt > INT_MAX || max_attempts < 1 || max_attempts > INT_MAX ||
      !IsValidJobStatus(j.status)) {
    return Status(StatusCode::kInternal, "job " + j.id + ": corrupt row (status '" + j.status +
                                             "', attempt " + std::to_string(attempt) + " of " +
                                             std::to_string(max_attempts) + ")");
  }
  j.attempt = static_cast<int>(attempt);
  j.max_attempts = static_cast<int>(max_attempts);
  j.lease_owner = q.Text(9);
  j.lease_deadline = q.Real(10);
  j.progress_json = q.Text(11);
  j.parent_id = q.Text(12);
  j.cancel_requested = q.Int(13) != 0;
  j.created_at = q.Real(14);
  j.started_at = q.Real(15);
  j.finished_at = q.Real(16);
  j.digest_json = q.Text(17);
  j.error_code = q.Text(18);
  return j;
}

Status ValidateNewJob(const NewJob& job) {
  if (job.type.empty()) return Status::Invalid("type", "is empty");
  if (job.type.size() > kMaxIdLength) return Status::Invalid("type", "is longer than 200 bytes");
  if (job.max_attempts < 1 || job.max_attempts > 100) {
    return Status::Invalid("max_attempts", "must be within [1, 100]");
  }
  if (!job.parent_id.empty()) JL_RETURN_IF_ERROR(CheckId(job.parent_id, "parent_id"));
  return Status::Ok();
}

Status ValidateOutcome(const std::string& job_id, const JobOutcome& o) {
  if (!IsTerminalJobStatus(o.status)) {
    return Status::Invalid("status",
                           "must be succeeded, failed or cancelled, got '" + o.status + "'");
  }
  for (const auto& m : o.metrics) {
    if (m.first.empty()) return Status::Invalid("metrics", "a metric name is empty");
  }
  std::set<std::string> names;
  for (size_t i = 0; i < o.trajectories.size(); ++i) {
    const Trajectory& t = o.trajectories[i];
    const std::string f = "trajectories[" + std::to_string(i) + "]";
    if (!t.job_id.empty() && t.job_id != job_id) {
      return Status::Invalid(f + ".job_id", "is '" + t.job_id + "', not the job " + job_id);
    }
    if (t.name.empty()) return Status::Invalid(f + ".name", "is empty");
    if (!names.insert(t.name).second)
      return Status::Invalid(f + ".name", "duplicate '" + t.name + "'");
    JL_RETURN_IF_ERROR(CheckArray(t.dt, t.columns, t.rows, t.data).WithFieldPrefix(f));
  }
  names.clear();
  for (size_t i = 0; i < o.models.size(); ++i) {
    const Model& m = o.models[i];
    const std::string f = "models[" + std::to_string(i) + "]";
    if (!m.job_id.empty() && m.job_id != job_id) {
      return Status::Invalid(f + ".job_id", "is '" + m.job_id + "', not the job " + job_id);
    }
    if (!m.id.empty()) {
      JL_RETURN_IF_ERROR(CheckId(m.id, f + ".id"));
      if (!names.insert(m.id).second) return Status::Invalid(f + ".id", "duplicate '" + m.id + "'");
    }
    if (m.kind.empty()) return Status::Invalid(f + ".kind", "is empty");
    if (!std::isfinite(m.created_at) || m.created_at < 0) {
      return Status::Invalid(f + ".created_at", "must be finite and >= 0");
    }
  }
  names.clear();
  for (size_t i = 0; i < o.artifacts.size(); ++i) {
    const Artifact& a = o.artifacts[i];
    const std::string f = "artifacts[" + std::to_string(i) + "]";
    if (!a.job_id.empty() && a.job_id != job_id) {
      return Status::Invalid(f + ".job_id", "is '" + a.job_id + "', not the job " + job_id);
    }
    if (a.name.empty()) return Status::Invalid(f + ".name", "is empty");
    if (!names.insert(a.name).second)
      return Status::Invalid(f + ".name", "duplicate '" + a.name + "'");
    if (a.content_type.empty()) return Status::Invalid(f + ".content_type", "is empty");
  }
  return Status::Ok();
}

std::string Times(int n) {
  return std::to_string(n) + (n == 1 ? " time" : " times");
}

// Which running jobs a requeue call is about.
enum class Orphans { kExpired, kOfWorker, kAll };

class SqliteStore final : public Store {
 public:
  SqliteStore(std::unique_ptr<Db> db, std::function<double()> clock)
      : db_(std::move(db)), clock_(std::move(clock)), pid_(getpid()) {}

  ~SqliteStore() override {
    // After fork the child must not close the parent's connection (SQLite forbids carrying
    // a connection across fork); leak it instead.
    if (getpid() != pid_) (void)db_.release();
  }

  SqliteStore(const SqliteStore&) = delete;
  SqliteStore& operator=(const SqliteStore&) = delete;

  // --- Jobs -----------------------------------------------------------------------------

  Result<JobRecord> CreateJob(const NewJob& job) override {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(ValidateNewJob(job));
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      ST_ASSIGN_OR_RETURN(JobRecord rec, InsertJob(job));
      JL_RETURN_IF_ERROR(txn.Commit());
      return rec;
    });
  }

  Result<std::vector<JobRecord>> CreateJobs(const std::vector<NewJob>& jobs) override {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      for (size_t i = 0; i < jobs.size(); ++i) {
        JL_RETURN_IF_ERROR(ValidateNewJob(jobs[i]).WithFieldPrefix("[" + std::to_string(i) + "]"));
      }
      std::vector<JobRecord> out;
      out.reserve(jobs.size());
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      for (const NewJob& job : jobs) {
        ST_ASSIGN_OR_RETURN(JobRecord rec, InsertJob(job));
        out.push_back(std::move(rec));
      }
      JL_RETURN_IF_ERROR(txn.Commit());
      return out;
    });
  }

  Result<JobRecord> GetJob(const std::string& job_id) override {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return LoadJob(job_id);
    });
  }

  Result<JobPage> ListJobs(const JobFilter& filter) override {
    return Guard<Result<JobPage>>([&]() -> Result<JobPage> {
      if (!filter.status.empty() && !IsValidJobStatus(filter.status)) {
        return Status::Invalid("status", "unknown job status '" + filter.status + "'");
      }
      if (filter.limit < 1 || filter.limit > 1000) {
        return Status::Invalid("limit", "must be within [1, 1000]");
      }
      double cursor_time = 0;
      std::string cursor_id;
      if (!filter.cursor.empty()) {
        JL_RETURN_IF_ERROR(internal::DecodeCursor(filter.cursor, &cursor_time, &cursor_id));
      }
      // The SQL is assembled from fixed fragments only; every value is bound. Each of the 32
      // shapes is prepared once and cached.
      std::string sql = filter.documents ? "SELECT " JOB_COLUMNS " FROM " JOB_FROM " WHERE 1"
                                         : "SELECT " JOB_LIST_COLUMNS " FROM " JOB_FROM " WHERE 1";
      if (!filter.status.empty()) sql += " AND status = ?1";
      if (!filter.type.empty()) sql += " AND type = ?2";
      if (!filter.name_contains.empty()) sql += " AND instr(name, ?3) > 0";
      if (!filter.parent_id.empty()) sql += " AND parent_id = ?4";
      if (!filter.cursor.empty()) sql += " AND (created_at, id) < (?5, ?6)";
      sql += " ORDER BY created_at DESC, id DESC LIMIT ?7";
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare(sql));
      if (!filter.status.empty()) q.Bind(1, filter.status);
      if (!filter.type.empty()) q.Bind(2, filter.type);
      if (!filter.name_contains.empty()) q.Bind(3, filter.name_contains);
      if (!filter.parent_id.empty()) q.Bind(4, filter.parent_id);
      if (!filter.cursor.empty()) q.Bind(5, cursor_time).Bind(6, cursor_id);
      q.Bind(7, filter.limit + 1);  // one more tells whether another page follows
      JobPage page;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        if (static_cast<int>(page.jobs.size()) == filter.limit) {
          const JobRecord& last = page.jobs.back();
          page.next_cursor = internal::EncodeCursor(last.created_at, last.id);
          break;
        }
        ST_ASSIGN_OR_RETURN(JobRecord rec, ReadJob(q));
        page.jobs.push_back(std::move(rec));
      }
      return page;
    });
  }

  Result<std::optional<JobRecord>> ClaimNextJob(const std::string& worker_id, double lease_seconds,
                                                double now) override {
    using R = Result<std::optional<JobRecord>>;
    return Guard<R>([&]() -> R {
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      if (!std::isfinite(lease_seconds) || lease_seconds <= 0) {
        return Status::Invalid("lease_seconds", "must be finite and > 0");
      }
      JL_RETURN_IF_ERROR(CheckFinite(now, "now"));
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      std::string id;
      {
        ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT id FROM jobs WHERE status = 'queued' "
                                                  "ORDER BY created_at, id LIMIT 1"));
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) {
          JL_RETURN_IF_ERROR(txn.Commit());
          return std::optional<JobRecord>();
        }
        id = q.Text(0);
      }
      {
        ST_ASSIGN_OR_RETURN(
            Query q, db_->Prepare("UPDATE jobs SET status = 'running', attempt = attempt + 1, "
                                  "lease_owner = ?2, lease_deadline = ?3, started_at = ?4, "
                                  "progress_json = '', finished_at = 0 "
                                  "WHERE id = ?1 AND status = 'queued'"));
        JL_RETURN_IF_ERROR(
            q.Bind(1, id).Bind(2, worker_id).Bind(3, now + lease_seconds).Bind(4, now).Run());
      }
      ST_ASSIGN_OR_RETURN(JobRecord rec, LoadJob(id));
      JL_RETURN_IF_ERROR(txn.Commit());
      return std::optional<JobRecord>(std::move(rec));
    });
  }

  Status RenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                    double new_deadline) override {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      JL_RETURN_IF_ERROR(CheckFinite(new_deadline, "deadline"));
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      {
        ST_ASSIGN_OR_RETURN(Query q,
                            db_->Prepare("UPDATE jobs SET lease_deadline = ?4 WHERE id = ?1 "
                                         "AND status = 'running' AND attempt = ?2 "
                                         "AND lease_owner = ?3"));
        JL_RETURN_IF_ERROR(
            q.Bind(1, job_id).Bind(2, attempt).Bind(3, worker_id).Bind(4, new_deadline).Run());
      }
      if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, &worker_id);
      return txn.Commit();
    });
  }

  Result<bool> UpdateProgress(const std::string& job_id, int attempt,
                              const std::string& progress_json) override {
    return Guard<Result<bool>>([&]() -> Result<bool> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      {
        ST_ASSIGN_OR_RETURN(Query q,
                            db_->Prepare("UPDATE jobs SET progress_json = ?3 WHERE id = ?1 "
                                         "AND status = 'running' AND attempt = ?2"));
        JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, attempt).Bind(3, progress_json).Run());
      }
      if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, nullptr);
      bool cancel = false;
      {
        ST_ASSIGN_OR_RETURN(Query q,
                            db_->Prepare("SELECT cancel_requested FROM jobs WHERE id = ?1"));
        q.Bind(1, job_id);
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        cancel = row && q.Int(0) != 0;
      }
      JL_RETURN_IF_ERROR(txn.Commit());
      return cancel;
    });
  }

  Status CompleteJob(const std::string& job_id, int attempt, const JobOutcome& o) override {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      JL_RETURN_IF_ERROR(ValidateOutcome(job_id, o));
      const double now = Now();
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
      for (const Trajectory& t : o.trajectories) {
        const Float64Bytes bytes(t.data);
        ST_ASSIGN_OR_RETURN(
            Query q, db_->Prepare("INSERT INTO trajectories (job_id, name, dt, n_columns, n_rows, "
                                  "columns, data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)"));
        q.Bind(1, job_id)
            .Bind(2, t.name)
            .Bind(3, t.dt)
            .Bind(4, static_cast<int64_t>(t.columns.size()))
            .Bind(5, t.rows)
            .Bind(6, internal::EncodeColumns(t.columns))
            .BindBlobStatic(7, bytes.data, bytes.size);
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
      for (const Artifact& a : o.artifacts) JL_RETURN_IF_ERROR(UpsertArtifact(job_id, a, now));
      return txn.Commit();
    });
  }

  Result<JobRecord> RequestCancel(const std::string& job_id) override {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      const double now = Now();
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      ST_ASSIGN_OR_RETURN(JobRecord job, LoadJob(job_id));
      if (job.status == kStatusQueued) {
        ST_ASSIGN_OR_RETURN(
            Query q, db_->Prepare("UPDATE jobs SET status = 'cancelled', cancel_requested = 1, "
                                  "finished_at = ?2, error = 'cancelled before it started', "
                                  "error_code = 'cancelled' "
                                  "WHERE id = ?1 AND status = 'queued'"));
        JL_RETURN_IF_ERROR(q.Bind(1, job_id).Bind(2, now).Run());
      } else if (job.status == kStatusRunning) {
        ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("UPDATE jobs SET cancel_requested = 1 "
                                                  "WHERE id = ?1 AND status = 'running'"));
        JL_RETURN_IF_ERROR(q.Bind(1, job_id).Run());
      } else {
        return Status(
            StatusCode::kFailedPrecondition,
            "job " + job_id + " has finished (" + job.status + "); it cannot be cancelled");
      }
      ST_ASSIGN_OR_RETURN(job, LoadJob(job_id));
      JL_RETURN_IF_ERROR(txn.Commit());
      return job;
    });
  }

  Result<std::vector<JobRecord>> RequeueExpired(
      double now, const std::vector<std::string>& spare_owners) override {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckFinite(now, "now"));
      return Requeue(Orphans::kExpired, now, std::string(), std::string(), &spare_owners);
    });
  }

  Result<std::vector<Lease>> RunningLeases() override {
    return Guard<Result<std::vector<Lease>>>([&]() -> Result<std::vector<Lease>> {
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
    });
  }

  Result<std::vector<JobRecord>> RequeueWorkerJobs(const std::string& worker_id,
                                                   const std::string& reason) override {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      return Requeue(Orphans::kOfWorker, Now(), worker_id, reason);
    });
  }

  Status ReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                    const std::string& note) override {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      {
        ST_ASSIGN_OR_RETURN(
            Query q, db_->Prepare("UPDATE jobs SET status = 'queued', attempt = attempt - 1, "
                                  "error = ?4, lease_deadline = 0, lease_owner = '', "
                                  "started_at = 0, progress_json = '' WHERE id = ?1 "
                                  "AND status = 'running' AND attempt = ?2 AND lease_owner = ?3"));
        JL_RETURN_IF_ERROR(
            q.Bind(1, job_id).Bind(2, attempt).Bind(3, worker_id).Bind(4, note).Run());
      }
      if (db_->Changes() == 0) return NotRunningAs(job_id, attempt, &worker_id);
      return txn.Commit();
    });
  }

  Result<std::vector<JobRecord>> RequeueAllRunning(const std::string& reason) override {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      return Requeue(Orphans::kAll, Now(), std::string(), reason);
    });
  }

  Result<std::map<std::string, int64_t>> CountJobsByStatus() override {
    using R = Result<std::map<std::string, int64_t>>;
    return Guard<R>([&]() -> R {
      std::map<std::string, int64_t> out;
      for (const char* s :
           {kStatusQueued, kStatusRunning, kStatusSucceeded, kStatusFailed, kStatusCancelled}) {
        out[s] = 0;
      }
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT status, count(*) FROM jobs GROUP BY status"));
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        out[q.Text(0)] = q.Int(1);
      }
      return out;
    });
  }

  Result<int64_t> QueueDepth() override {
    return Guard<Result<int64_t>>([&]() -> Result<int64_t> {
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT count(*) FROM jobs WHERE status = 'queued'"));
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      return row ? q.Int(0) : int64_t{0};
    });
  }

  Result<JobStatistics> JobStats(const std::vector<double>& bounds) override {
    for (size_t i = 0; i < bounds.size(); ++i)
      if (!std::isfinite(bounds[i]) || (i > 0 && !(bounds[i] > bounds[i - 1])))
        return Status::Invalid("bounds", "must be finite and strictly ascending");
    return Guard<Result<JobStatistics>>([&]() -> Result<JobStatistics> {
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
    });
  }

  // --- Results --------------------------------------------------------------------------

  Result<Trajectory> GetTrajectory(const std::string& job_id, const std::string& name) override {
    return Guard<Result<Trajectory>>([&]() -> Result<Trajectory> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT dt, n_columns, n_rows, columns, data "
                                       "FROM trajectories WHERE job_id = ?1 AND name = ?2"));
      q.Bind(1, job_id).Bind(2, name);
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) return MissingPart(job_id, "trajectory '" + name + "'");
      Trajectory t;
      t.job_id = job_id;
      t.name = name;
      t.dt = q.Real(0);
      JL_RETURN_IF_ERROR(ReadArray(q, 1, 2, 3, 4, "trajectory '" + name + "' of job " + job_id,
                                   &t.columns, &t.rows, &t.data));
      return t;
    });
  }

  Result<std::vector<Trajectory>> ListTrajectories(const std::string& job_id) override {
    return Guard<Result<std::vector<Trajectory>>>([&]() -> Result<std::vector<Trajectory>> {
      JL_RETURN_IF_ERROR(RequireJob(job_id));
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT name, dt, n_columns, n_rows, columns "
                                       "FROM trajectories WHERE job_id = ?1 ORDER BY name"));
      q.Bind(1, job_id);
      std::vector<Trajectory> out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        Trajectory t;
        t.job_id = job_id;
        t.name = q.Text(0);
        t.dt = q.Real(1);
        JL_RETURN_IF_ERROR(ReadArray(q, 2, 3, 4, -1, "trajectory '" + t.name + "' of job " + job_id,
                                     &t.columns, &t.rows, nullptr));
        out.push_back(std::move(t));
      }
      return out;
    });
  }

  Result<Model> GetModel(const std::string& model_id) override {
    return Guard<Result<Model>>([&]() -> Result<Model> {
      JL_RETURN_IF_ERROR(CheckId(model_id, "model_id"));
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT " MODEL_COLUMNS " FROM models WHERE id = ?1"));
      q.Bind(1, model_id);
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) return NotFound("model " + model_id);
      return ReadModel(q);
    });
  }

  Result<std::vector<Model>> ListModels(const std::string& job_id) override {
    return Guard<Result<std::vector<Model>>>([&]() -> Result<std::vector<Model>> {
      JL_RETURN_IF_ERROR(RequireJob(job_id));
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT " MODEL_COLUMNS " FROM models "
                                                "WHERE job_id = ?1 ORDER BY created_at, id"));
      q.Bind(1, job_id);
      std::vector<Model> out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        ST_ASSIGN_OR_RETURN(Model m, ReadModel(q));
        out.push_back(std::move(m));
      }
      return out;
    });
  }

  Result<std::map<std::string, double>> GetMetrics(const std::string& job_id) override {
    using R = Result<std::map<std::string, double>>;
    return Guard<R>([&]() -> R {
      JL_RETURN_IF_ERROR(RequireJob(job_id));
      ST_ASSIGN_OR_RETURN(Query q,
                          db_->Prepare("SELECT name, value FROM metrics WHERE job_id = ?1"));
      q.Bind(1, job_id);
      std::map<std::string, double> out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        out[q.Text(0)] = q.IsNull(1) ? std::numeric_limits<double>::quiet_NaN() : q.Real(1);
      }
      return out;
    });
  }

  Result<Artifact> GetArtifact(const std::string& job_id, const std::string& name) override {
    return Guard<Result<Artifact>>([&]() -> Result<Artifact> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT content_type, size_bytes, bytes FROM "
                                                "artifacts WHERE job_id = ?1 AND name = ?2"));
      q.Bind(1, job_id).Bind(2, name);
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) return MissingPart(job_id, "artifact '" + name + "'");
      Artifact a;
      a.job_id = job_id;
      a.name = name;
      a.content_type = q.Text(0);
      const auto blob = q.Blob(2);
      if (q.Int(1) < 0 || static_cast<uint64_t>(q.Int(1)) != blob.second) {
        return Status(StatusCode::kInternal, "artifact '" + name + "' of job " + job_id +
                                                 ": stored size does not match its bytes");
      }
      const auto* p = static_cast<const uint8_t*>(blob.first);
      if (blob.second > 0) a.bytes.assign(p, p + blob.second);
      return a;
    });
  }

  Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& job_id) override {
    return Guard<Result<std::vector<ArtifactInfo>>>([&]() -> Result<std::vector<ArtifactInfo>> {
      JL_RETURN_IF_ERROR(RequireJob(job_id));
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT name, content_type, size_bytes FROM "
                                                "artifacts WHERE job_id = ?1 ORDER BY name"));
      q.Bind(1, job_id);
      std::vector<ArtifactInfo> out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        out.push_back(ArtifactInfo{job_id, q.Text(0), q.Text(1), q.Int(2)});
      }
      return out;
    });
  }

  Status PutArtifact(const Artifact& a) override {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(a.job_id, "job_id"));
      if (a.name.empty()) return Status::Invalid("name", "is empty");
      if (a.content_type.empty()) return Status::Invalid("content_type", "is empty");
      const double now = Now();
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      JL_RETURN_IF_ERROR(RequireJob(a.job_id));
      JL_RETURN_IF_ERROR(UpsertArtifact(a.job_id, a, now));
      return txn.Commit();
    });
  }

  // --- Datasets -------------------------------------------------------------------------

  Result<Dataset> CreateDataset(Dataset d) override {
    return Guard<Result<Dataset>>([&]() -> Result<Dataset> {
      JL_RETURN_IF_ERROR(CheckArray(d.dt, d.columns, d.rows, d.data));
      if (!std::isfinite(d.created_at) || d.created_at < 0) {
        return Status::Invalid("created_at", "must be finite and >= 0");
      }
      const double now = Now();
      if (d.created_at == 0) d.created_at = now;
      d.id = GenerateId(now);
      const Float64Bytes bytes(d.data);
      ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
      {
        ST_ASSIGN_OR_RETURN(
            Query q,
            db_->Prepare(
                "INSERT INTO datasets (id, name, dt, created_at, n_columns, "
                "n_rows, columns, data, unit) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)"));
        q.Bind(1, d.id)
            .Bind(2, d.name)
            .Bind(3, d.dt)
            .Bind(4, d.created_at)
            .Bind(5, static_cast<int64_t>(d.columns.size()))
            .Bind(6, d.rows)
            .Bind(7, internal::EncodeColumns(d.columns))
            .BindBlobStatic(8, bytes.data, bytes.size)
            .Bind(9, d.unit);
        JL_RETURN_IF_ERROR(q.Run());
      }
      JL_RETURN_IF_ERROR(txn.Commit());
      return std::move(d);
    });
  }

  Result<Dataset> GetDataset(const std::string& dataset_id) override {
    return Guard<Result<Dataset>>([&]() -> Result<Dataset> {
      JL_RETURN_IF_ERROR(CheckId(dataset_id, "dataset_id"));
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT name, dt, created_at, n_columns, n_rows, "
                                                "columns, data, unit FROM datasets WHERE id = ?1"));
      q.Bind(1, dataset_id);
      ST_ASSIGN_OR_RETURN(const bool row, q.Step());
      if (!row) return NotFound("dataset " + dataset_id);
      Dataset d;
      d.id = dataset_id;
      d.name = q.Text(0);
      d.dt = q.Real(1);
      d.created_at = q.Real(2);
      d.unit = q.Text(7);
      JL_RETURN_IF_ERROR(
          ReadArray(q, 3, 4, 5, 6, "dataset " + dataset_id, &d.columns, &d.rows, &d.data));
      return d;
    });
  }

  Result<std::vector<Dataset>> ListDatasets() override {
    return Guard<Result<std::vector<Dataset>>>([&]() -> Result<std::vector<Dataset>> {
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT id, name, dt, created_at, n_columns, "
                                                "n_rows, columns, unit FROM datasets "
                                                "ORDER BY created_at DESC, id DESC"));
      std::vector<Dataset> out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        Dataset d;
        d.id = q.Text(0);
        d.name = q.Text(1);
        d.dt = q.Real(2);
        d.created_at = q.Real(3);
        d.unit = q.Text(7);
        JL_RETURN_IF_ERROR(
            ReadArray(q, 4, 5, 6, -1, "dataset " + d.id, &d.columns, &d.rows, nullptr));
        out.push_back(std::move(d));
      }
      return out;
    });
  }

  // --- Deletion -------------------------------------------------------------------------

  Result<std::vector<JobRecord>> Referrers(const std::string& id) override {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckId(id, "id"));
      ST_ASSIGN_OR_RETURN(const std::vector<std::string> ids, internal::ReferrerIds(*db_, id));
      std::vector<JobRecord> out;
      for (const std::string& r : ids) {
        ST_ASSIGN_OR_RETURN(JobRecord rec, LoadJob(r));
        out.push_back(std::move(rec));
      }
      return out;
    });
  }

  Result<Deletion> DeleteJob(const std::string& job_id, bool cascade) override {
    return Guard<Result<Deletion>>([&]() -> Result<Deletion> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return internal::DeleteWithReferrers(*db_, job_id, "", cascade);
    });
  }

  Result<Deletion> DeleteDataset(const std::string& dataset_id, bool cascade) override {
    return Guard<Result<Deletion>>([&]() -> Result<Deletion> {
      JL_RETURN_IF_ERROR(CheckId(dataset_id, "dataset_id"));
      return internal::DeleteWithReferrers(*db_, "", dataset_id, cascade);
    });
  }

  // --- Maintenance ----------------------------------------------------------------------

  Result<int> SchemaVersion() override {
    return Guard<Result<int>>(
        [&]() -> Result<int> { return internal::CurrentSchemaVersion(*db_); });
  }

  Result<std::string> IntegrityCheck() override {
    return Guard<Result<std::string>>([&]() -> Result<std::string> {
      ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("PRAGMA integrity_check"));
      std::string out;
      for (;;) {
        ST_ASSIGN_OR_RETURN(const bool row, q.Step());
        if (!row) break;
        if (!out.empty()) out += '\n';
        out += q.Text(0);
      }
      return out;
    });
  }

 private:
  // Runs `body` in this process only, turning any escaping exception into kInternal.
  template <typename R, typename F>
  R Guard(F&& body) {
    if (getpid() != pid_) {
      return Status(StatusCode::kFailedPrecondition,
                    "this store was opened by process " + std::to_string(pid_) +
                        " and cannot be used after fork; open a new one");
    }
    try {
      return body();
    } catch (const std::bad_alloc&) {
      return Status(StatusCode::kInternal, "out of memory in the store");
    } catch (const std::exception& e) {
      return Status(StatusCode::kInternal,
                    std::string("unexpected error in the store: ") + e.what());
    } catch (...) {
      return Status(StatusCode::kInternal, "unexpected error in the store");
    }
  }

  double Now() const { return clock_(); }

  Result<JobRecord> LoadJob(const std::string& job_id) {
    ST_ASSIGN_OR_RETURN(Query q,
                        db_->Prepare("SELECT " JOB_COLUMNS " FROM " JOB_FROM " WHERE id = ?1"));
    q.Bind(1, job_id);
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) return NotFound("job " + job_id);
    return ReadJob(q);
  }

  // Ok when the job exists, else kNotFound naming it.
  Status RequireJob(const std::string& job_id) {
    JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
    ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT 1 FROM jobs WHERE id = ?1"));
    q.Bind(1, job_id);
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    return row ? Status::Ok() : NotFound("job " + job_id);
  }

  // kNotFound for a part of a job: names the job when it is the job that is missing.
  Status MissingPart(const std::string& job_id, const std::string& part) {
    JL_RETURN_IF_ERROR(RequireJob(job_id));
    return NotFound(part + " of job " + job_id);
  }

  // Why a guarded update of a running attempt touched no row (inside the caller's txn).
  Status NotRunningAs(const std::string& job_id, int attempt, const std::string* worker_id) {
    ST_ASSIGN_OR_RETURN(JobRecord job, LoadJob(job_id));
    std::string as = "attempt " + std::to_string(attempt);
    if (worker_id != nullptr) as += " of worker " + *worker_id;
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job_id + " is no longer running as " + as + " (it is " + job.status +
                      ", attempt " + std::to_string(job.attempt) +
                      (job.lease_owner.empty() ? std::string() : ", worker " + job.lease_owner) +
                      ")");
  }

  // Inserts one queued job (inside the caller's transaction).
  Result<JobRecord> InsertJob(const NewJob& job) {
    if (!job.parent_id.empty()) {
      Status st = RequireJob(job.parent_id);
      if (st.code() == StatusCode::kNotFound) {
        return Status(StatusCode::kNotFound, "parent job " + job.parent_id + " not found",
                      "parent_id");
      }
      JL_RETURN_IF_ERROR(st);
    }
    JobRecord rec;
    rec.type = job.type;
    rec.name = job.name;
    rec.status = kStatusQueued;
    rec.spec_json = job.spec_json;
    rec.digest_json = job.digest_json;
    rec.max_attempts = job.max_attempts;
    rec.parent_id = job.parent_id;
    rec.created_at = Now();
    JL_RETURN_IF_ERROR(CheckFinite(rec.created_at, "clock"));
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
      JL_RETURN_IF_ERROR(refs.Bind(1, rec.id).Bind(2, rec.spec_json).Run());
      return rec;
    }
  }

  Status UpsertArtifact(const std::string& job_id, const Artifact& a, double now) {
    ST_ASSIGN_OR_RETURN(
        Query q, db_->Prepare("INSERT INTO artifacts (job_id, name, content_type, updated_at, "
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

  Result<Model> ReadModel(const Query& q) {
    Model m;
    m.id = q.Text(0);
    m.job_id = q.Text(1);
    m.kind = q.Text(2);
    m.structure_json = q.Text(3);
    m.scaling_json = q.Text(4);
    m.created_at = q.Real(5);
    const auto blob = q.Blob(7);
    ST_ASSIGN_OR_RETURN(
        m.weights, internal::DecodeFloat64(blob.first, blob.second, q.Int(6), "model " + m.id));
    return m;
  }

  // Returns orphaned running jobs to the queue (or ends them), in one transaction.
  Result<std::vector<JobRecord>> Requeue(Orphans which, double now, const std::string& worker_id,
                                         const std::string& reason_in,
                                         const std::vector<std::string>* spare = nullptr) {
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
      const int n = static_cast<int>(o.attempt);
      std::string status, error;
      if (o.cancel) {
        status = kStatusCancelled;
        error = "cancelled; its worker was lost (" + why + ")";
      } else if (o.attempt < o.max_attempts) {
        status = kStatusQueued;
        error = "attempt " + std::to_string(n) + " lost (" + why + "); requeued";
      } else {
        status = kStatusFailed;
        error = "worker died " + Times(n) + " (last: " + why + ")";
      }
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

  std::unique_ptr<Db> db_;
  std::function<double()> clock_;
  pid_t pid_;
};

}  // namespace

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
