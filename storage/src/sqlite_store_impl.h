// Internal: the SQLite Store class, shared by the files that implement it
// (sqlite_store.cpp: opening and the job life cycle; sqlite_results.cpp: results, datasets,
// deletion and maintenance). Not a public header.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdint>
#include <exception>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <new>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "chunks.h"
#include "codec.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"
#include "lifecycle.h"
#include "sqlite_db.h"
#include "store_checks.h"
#include "store_core.h"

namespace jointlab::storage::internal {

// Column list shared by every query that reads a JobRecord (ReadJob follows this order).
// The documents live in job_documents (migration 3): every query reads jobs through JOB_FROM.
#define JOB_TAIL_COLUMNS                                                                  \
  "error, attempt, max_attempts, lease_owner, lease_deadline, progress_json, parent_id, " \
  "cancel_requested, created_at, started_at, finished_at, d.digest_json, error_code"
#define JOB_COLUMNS "id, type, name, status, d.spec_json, d.result_json, " JOB_TAIL_COLUMNS
// The same without the documents (lists): ReadJob gets empty texts for them.
#define JOB_LIST_COLUMNS "id, type, name, status, '', '', " JOB_TAIL_COLUMNS
#define JOB_FROM "jobs JOIN job_documents d ON d.job_id = jobs.id"
// The columns of JOB_COLUMNS (and JOB_LIST_COLUMNS); a list sorted by a metric reads its sort
// value in the column after them.
constexpr int kJobColumnCount = 19;

// Column list of the queries that read a Model (ReadModel follows this order).
#define MODEL_COLUMNS \
  "id, job_id, kind, structure_json, scaling_json, created_at, n_weights, weights"

// Reads a 2-D array's shape, names and (when data_col >= 0) values, checking that they agree.
// A chunked array (chunk_col not NULL) is read from its chunks.
inline Status ReadArray(const Query& q, int n_columns_col, int n_rows_col, int columns_col,
                        int data_col, int chunk_col, Db& db, const std::string& what,
                        std::vector<std::string>* columns, int64_t* rows,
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
  if (data_col >= 0 && chunk_col >= 0 && !q.IsNull(chunk_col)) {
    std::vector<uint8_t> bytes(static_cast<size_t>(n) * 8);
    JL_RETURN_IF_ERROR(ReadChunks(db, q.Int(chunk_col), 0, bytes.size(), bytes.data(), what));
    ST_ASSIGN_OR_RETURN(*data, internal::DecodeFloat64(bytes.data(), bytes.size(), n, what));
  } else if (data_col >= 0) {
    const auto blob = q.Blob(data_col);
    ST_ASSIGN_OR_RETURN(*data, internal::DecodeFloat64(blob.first, blob.second, n, what));
  }
  return Status::Ok();
}

inline Result<JobRecord> ReadJob(const Query& q) {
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

class SqliteStore final : public StoreCore<SqliteStore> {
 public:
  SqliteStore(std::unique_ptr<Db> db, std::function<double()> clock)
      : db_(std::move(db)), clock_(std::move(clock)) {}

  ~SqliteStore() override {
    // After fork the child must not close the parent's connection (SQLite forbids carrying
    // a connection across fork); leak it instead.
    if (getpid() != pid_) (void)db_.release();
  }

  SqliteStore(const SqliteStore&) = delete;
  SqliteStore& operator=(const SqliteStore&) = delete;

 private:
  friend class StoreCore<SqliteStore>;

#include "store_backend.inc"  // NOLINT: the SQL of the Store methods (store_core.h)

  // StoreCore's primitives (store_core.h).
  Result<Txn> Begin() {
    return Txn::Begin(*db_);
  }
  Result<std::vector<std::string>> ReferrerIds(const std::string& id) {
    return internal::ReferrerIds(*db_, id);
  }
  Result<bool> LockDataset(const std::string& id) {
    return DatasetExists(*db_, id);
  }
  Result<std::string> LockJobStatus(const std::string& id) {
    return StatusOf(*db_, id);
  }
  Result<std::pair<std::string, std::string>> ParentOf(const std::string& id) {
    return internal::ParentOf(*db_, id);
  }
  Status DeleteRows(Deletion& d) {
    return internal::DeleteRows(*db_, d);
  }
  Status AfterDeletion(Deletion& d) {
    return internal::AfterDeletion(*db_, Now(), d);
  }

  double Now() const {
    return clock_();
  }

  Result<JobRecord> LoadJob(const std::string& job_id);

  // Ok when the job exists, else kNotFound naming it.
  Status RequireJob(const std::string& job_id);

  // A required row that must exist for a new job (StoreCore::InsertJob).
  Status LockRequired(const std::string& id);

  // The rows of a queued job with its documents and references, drawing rec.id (inside the
  // caller's transaction).
  Status InsertJobRows(JobRecord& rec);

  Status UpsertArtifact(const std::string& job_id, const Artifact& a, double now);
  // One dataset row as it is (id, times and all), checked by the caller.
  Status InsertDataset(const Dataset& d);
  // Metrics, trajectories and models of a finishing job, in the caller's transaction.
  // `*stored`: the rows were written (false when this attempt had been stored already).
  Status CompleteJobRows(const std::string& job_id, int attempt, const JobOutcome& o, double now,
                         const std::map<size_t, int64_t>& staged, bool* stored);
  // `staged` (may be null): chunk sets written ahead for o.trajectories[i] (StageChunks).
  Status InsertOutcomeRows(const std::string& job_id, const JobOutcome& o, double now,
                           const std::map<size_t, int64_t>* staged = nullptr);

  Result<Model> ReadModel(const Query& q);

  // Returns orphaned running jobs to the queue (or ends them), in one transaction.
  Result<std::vector<JobRecord>> Requeue(Orphans which, double now, const std::string& worker_id,
                                         const std::string& reason_in,
                                         const std::vector<std::string>* spare = nullptr);

  std::unique_ptr<Db> db_;
  std::function<double()> clock_;
};

}  // namespace jointlab::storage::internal
