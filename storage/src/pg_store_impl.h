// Internal: the PostgreSQL Store class, shared by the files that implement it
// (pg_store.cpp: opening and the job life cycle; pg_results.cpp: results, datasets, copies,
// deletion and maintenance). Not a public header.
#pragma once

#include <unistd.h>

#include <climits>
#include <cstdint>
#include <exception>
#include <functional>
#include <map>
#include <memory>
#include <new>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "codec.h"
#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/store.h"
#include "pg_conn.h"
#include "store_checks.h"
#include "store_core.h"

namespace jointlab::storage::pg {

using internal::CheckArray;
using internal::CheckFinite;
using internal::CheckId;
using internal::JudgeLostAttempt;
using internal::kMaxIdLength;
using internal::NamingJobs;
using internal::Orphans;
using internal::ValidateNewJob;
using internal::ValidateOutcome;

// --- Reading rows ----------------------------------------------------------------------------

#define JOB_TAIL                                                                     \
  "error, attempt, max_attempts, lease_owner, lease_deadline, progress_json, "       \
  "coalesce(parent_id, ''), cancel_requested, created_at, started_at, finished_at, " \
  "d.digest_json, error_code"
#define JOB_COLUMNS "id, type, name, status, d.spec_json, d.result_json, " JOB_TAIL
#define JOB_LIST_COLUMNS "id, type, name, status, '', '', " JOB_TAIL
#define JOB_FROM "jobs JOIN job_documents d ON d.job_id = jobs.id"
// The columns of JOB_COLUMNS (and JOB_LIST_COLUMNS); a list sorted by a metric reads its sort
// value in the column after them.
constexpr int kJobColumnCount = 19;
#define MODEL_COLUMNS \
  "id, job_id, kind, structure_json, scaling_json, created_at, n_weights, weights"

inline Result<JobRecord> ReadJob(const Res& r, int i) {
  JobRecord j;
  j.id = r.Text(i, 0);
  j.type = r.Text(i, 1);
  j.name = r.Text(i, 2);
  j.status = r.Text(i, 3);
  j.spec_json = r.Text(i, 4);
  j.result_json = r.Text(i, 5);
  j.error = r.Text(i, 6);
  const int64_t attempt = r.Int(i, 7), max_attempts = r.Int(i, 8);
  if (attempt < 0 || attempt > INT_MAX || max_attempts < 1 || max_attempts > INT_MAX ||
      !IsValidJobStatus(j.status))
    return Status(StatusCode::kInternal, "job " + j.id + ": corrupt row");
  j.attempt = static_cast<int>(attempt);
  j.max_attempts = static_cast<int>(max_attempts);
  j.lease_owner = r.Text(i, 9);
  j.lease_deadline = r.Real(i, 10);
  j.progress_json = r.Text(i, 11);
  j.parent_id = r.Text(i, 12);
  j.cancel_requested = r.Bool(i, 13);
  j.created_at = r.Real(i, 14);
  j.started_at = r.Real(i, 15);
  j.finished_at = r.Real(i, 16);
  j.digest_json = r.Text(i, 17);
  j.error_code = r.Text(i, 18);
  return j;
}

using internal::NotFound;

inline Status ReadArray(const Res& r, int i, int n_columns_col, int n_rows_col, int columns_col,
                        int data_col, const std::string& what, std::vector<std::string>* columns,
                        int64_t* rows, std::vector<double>* data) {
  const int64_t n_columns = r.Int(i, n_columns_col), n_rows = r.Int(i, n_rows_col);
  auto names = internal::DecodeColumns(r.Text(i, columns_col), what);
  if (!names.ok()) return names.status();
  *columns = std::move(*names);
  const int64_t n = internal::CheckedProduct(n_columns, n_rows);
  if (n_columns < 1 || n_rows < 0 || n < 0 || static_cast<int64_t>(columns->size()) != n_columns)
    return Status(StatusCode::kInternal, what + ": stored shape is inconsistent");
  *rows = n_rows;
  if (data_col >= 0) {
    const std::vector<uint8_t> blob = r.Blob(i, data_col);
    auto values = internal::DecodeFloat64(blob.data(), blob.size(), n, what);
    if (!values.ok()) return values.status();
    *data = std::move(*values);
  }
  return Status::Ok();
}

// "{a,b}": a text[] literal of a list, each element quoted, in its order and with its repeats
// (element i pairs with the other arrays' element i in an unnest).
inline std::string TextArrayOf(const std::vector<std::string>& values) {
  std::string s = "{";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) s += ',';
    s += '"';
    for (char ch : values[i]) {
      if (ch == '"' || ch == '\\') s += '\\';
      s += ch;
    }
    s += '"';
  }
  return s + "}";
}

// "{a,b}": a text[] literal of a set, in its order.
inline std::string TextArray(const std::set<std::string>& values) {
  return TextArrayOf({values.begin(), values.end()});
}

// "{1.5,NaN}": a double precision[] literal, every value to its last bit.
inline std::string RealArray(const std::vector<double>& values) {
  std::string s = "{";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) s += ',';
    s += P(values[i]).text;
  }
  return s + "}";
}

// "{1,2}": a bigint[] literal.
inline std::string IntArray(const std::vector<int64_t>& values) {
  std::string s = "{";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) s += ',';
    s += std::to_string(values[i]);
  }
  return s + "}";
}

// --- The store -------------------------------------------------------------------------------

class PgStore final : public internal::StoreCore<PgStore> {
 public:
  PgStore(std::unique_ptr<Conn> c, std::function<double()> clock)
      : c_(std::move(c)), clock_(std::move(clock)) {}
  ~PgStore() override {
    if (getpid() != pid_) c_->Leak();  // the parent's socket: never closed from a child
  }

  Result<bool> WaitForQueued(double timeout_seconds) override;

 private:
  friend class internal::StoreCore<PgStore>;

#include "store_backend.inc"  // NOLINT: the SQL of the Store methods (store_core.h)

  // StoreCore's primitives (store_core.h) that are not below.
  Result<Txn> Begin() {
    return Txn::Begin(*c_);
  }
  Result<bool> LockDataset(const std::string& id);
  Result<std::string> LockJobStatus(const std::string& id);
  Result<std::pair<std::string, std::string>> ParentOf(const std::string& id);
  Status DeleteRows(Deletion& d);
  Status AfterDeletion(Deletion& d);

  // "Now" by the store's clock (unix seconds).
  double Now() const {
    return clock_();
  }

  // A job became claimable: wakes the listeners (WaitForQueued) when the transaction commits.
  Status NotifyQueued();

  // The job with its documents, or kNotFound naming it.
  Result<JobRecord> LoadJob(const std::string& job_id);

  // Ok when the job exists, else kNotFound naming it.
  Status RequireJob(const std::string& job_id);

  // A required row kept from deletion until the commit (StoreCore::InsertJob).
  Status LockRequired(const std::string& id);

  // The rows of a queued job with its documents and references, drawing rec.id (inside the
  // caller's transaction).
  Status InsertJobRows(JobRecord& rec);

  // One dataset row as it is (id, times and all), checked by the caller.
  Status InsertDataset(const Dataset& d);

  // What a job's spec names: datasets, models and jobs ("JOBID/TRAJECTORY").
  Status InsertRefs(const std::string& job_id, const std::string& spec_json);

  // Inserts or replaces one artifact of a job (inside the caller's transaction).
  Status UpsertArtifact(const std::string& job_id, const Artifact& a, double now);

  // The metrics, trajectories and models of an outcome (inside the caller's transaction).
  Status InsertOutcomeRows(const std::string& job_id, const JobOutcome& o, double now);

  // One trajectory row (inside the caller's transaction).
  Status InsertTrajectory(const std::string& job_id, const Trajectory& t);

  // The models of an outcome, each under its own id or a new one; an id that exists
  // already is kFailedPrecondition (inside the caller's transaction).
  Status InsertModels(const std::string& job_id, const std::vector<Model>& models, double now);

  // Row i of a MODEL_COLUMNS query.
  Result<Model> ReadModel(const Res& r, int i);

  // Returns orphaned running jobs to the queue (or ends them), in one transaction.
  Result<std::vector<JobRecord>> Requeue(Orphans which, double now, const std::string& worker_id,
                                         const std::string& reason_in,
                                         const std::vector<std::string>* spare = nullptr);

  // The jobs that refer to `id` (a job, model or dataset), oldest first: its children,
  // the specs that name it and the specs that name one of its models.
  Result<std::vector<std::string>> ReferrerIds(const std::string& id);

  std::unique_ptr<Conn> c_;        // the one connection
  std::function<double()> clock_;  // "now", unix seconds
  bool listening_ = false;         // LISTEN jointlab_queued was sent (WaitForQueued)
  int listen_generation_ = 0;      // on the session of this Conn::Generation()
};

}  // namespace jointlab::storage::pg
