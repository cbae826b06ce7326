// The store behind which jobs and their results live: an abstract interface so that callers
// (server, supervisor, workers) do not depend on the database behind it. OpenSqliteStore
// (sqlite_store.h) gives the SQLite implementation.
//
// Threads and processes: one Store object is one database connection. It must not be shared
// between threads, nor used after fork(): every process and every thread opens its own. Many
// stores (in many processes) may use one database at once; writes are serialised by the
// database, and every multi-row change is a single transaction.
//
// Errors: every fallible call returns Status or Result<T>, no exception leaves the store.
//   kInvalidArgument     bad input (the field names the culprit)
//   kNotFound            an id that does not exist; the message names it
//   kFailedPrecondition  the job is not in a state that allows the call (stale attempt,
//                        finished job, ...); nothing was written
//   kUnavailable         the database is busy beyond the timeout, the disk is full or
//                        unreadable: may pass on retry
//   kInternal            a corrupt row, a bug
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/records.h"

namespace jointlab::storage {

/// What the submitter gives to create a job.
struct NewJob {
  std::string type;  ///< non-empty
  std::string name;
  std::string spec_json;
  /// A small JSON the lists read instead of the spec (the caller decides what it holds:
  /// the API keeps the thresholds and iteration counts there); may be empty.
  std::string digest_json;
  int max_attempts = 3;   ///< 1..100
  std::string parent_id;  ///< an existing job, or empty
  /// Datasets, models and jobs the spec needs (the caller checked them): each must still exist
  /// when the job is created, or nothing is created (kFailedPrecondition naming it), so that a
  /// deletion racing with the submission cannot leave a job whose input is gone.
  std::vector<std::string>
  requires;
};

/// Filters for ListJobs; empty strings match everything.
/// One condition of a job search: a metric, a parameter of the (filled) spec or an attribute of
/// the job compared with a literal. Built by a caller's query parser; the store checks it again.
struct JobCondition {
  enum class Subject { kMetric, kParam, kAttribute };
  enum class Op { kLt, kLe, kGt, kGe, kEq, kNe, kLike };  ///< kLike: SQL LIKE, ASCII case ignored
  enum class Literal { kNumber, kText, kBool };
  Subject subject = Subject::kMetric;
  /// Metric name ([a-z0-9_], 1..64); spec path with dots ("rknn.seed": 1..8 segments of
  /// [A-Za-z0-9_]); or one of the attributes id, name, type, status, parent_id (text) and
  /// created_at, started_at, finished_at (Unix seconds).
  std::string key;
  Op op = Op::kEq;
  Literal literal = Literal::kNumber;
  double number = 0.0;  ///< kNumber (finite); kBool: 1 true, 0 false
  std::string text;     ///< kText (at most 256 bytes); a text that reads as a number also
                        ///< matches a numeric spec parameter equal to it
};

struct JobFilter {
  std::string status;         ///< one of the five statuses, or empty
  std::string type;           ///< exact type, or empty
  std::string name_contains;  ///< substring of the name, ASCII case ignored; or empty
  std::string parent_id;      ///< children of this job only, or empty
  bool top_level = false;     ///< only jobs that are no other job's children (a study's)
  int limit = 50;             ///< page size, 1..1000
  std::string cursor;         ///< JobPage::next_cursor of the previous page; empty = first page
  /// Every one must hold (AND); at most 16.
  std::vector<JobCondition> conditions;
  /// Empty: newest first (created_at, id descending). A metric name: by that metric over the
  /// whole store, `ascending` or not, ties by id, jobs without it (or with NaN) last.
  std::string sort_metric;
  /// Or one of the jobs' own fields: "name", "type", "status" (byte order) or "created_at",
  /// `ascending` or not, ties by id; never with sort_metric.
  std::string sort_attribute;
  bool ascending = false;  ///< with sort_metric or sort_attribute
  /// false: spec_json and result_json are left empty (a list that needs the digest only
  /// never reads a large spec).
  bool documents = true;
};

/// Which queued jobs a claim may take, by type (a study's coordinator claims studies, workers
/// everything else).
struct ClaimScope {
  std::vector<std::string> only_types;    ///< non-empty: only jobs of one of these types
  std::vector<std::string> except_types;  ///< never jobs of these types
};

/// One page of ListJobs, newest first.
struct JobPage {
  std::vector<JobRecord> jobs;
  std::string next_cursor;  ///< opaque; empty when this is the last page
};

/// Everything a worker hands in when a job ends; written in one transaction by CompleteJob.
struct JobOutcome {
  std::string status;  ///< succeeded, failed or cancelled
  std::string result_json;
  std::string error;
  /// Stable code of a failure or cancel (a StatusCodeName, "worker_lost"); "" for success.
  std::string error_code;
  /// By name. Kept as numbers: NaN and infinities survive, -0.0 reads back as 0.0 (arrays,
  /// unlike metrics, are bit-exact).
  std::map<std::string, double> metrics;
  std::vector<Trajectory> trajectories;
  std::vector<Model> models;
  std::vector<Artifact> artifacts;
};

/// Counts and run times of the jobs, for monitoring (GET /metrics).
struct JobStatistics {
  /// Number of jobs by (status, type); only pairs that occur.
  std::map<std::pair<std::string, std::string>, int64_t> by_status_type;
  /// Run times (finished_at - started_at) of the finished jobs that ran, by type.
  struct Durations {
    std::vector<int64_t> le;  ///< cumulative: jobs with a run time <= bounds[i], per bound
    int64_t count = 0;        ///< all of them (the +Inf bucket)
    double sum_seconds = 0;   ///< their total run time
  };
  std::map<std::string, Durations> durations_by_type;
};

/// What a deletion removed.
struct Deletion {
  std::vector<std::string> jobs;      ///< deleted jobs (with everything they stored), newest first
  std::vector<std::string> datasets;  ///< deleted datasets
  int64_t freed_bytes = 0;  ///< bytes of the pages the deletion freed (SQLite; 0 on PostgreSQL)
};

/// A new sortable unique id: 10 characters of milliseconds since the epoch, then 16 random
/// ones (80 bits), all in lowercase Crockford base32 (0-9, a-z without i, l, o, u); URL-safe.
/// Ids made in later milliseconds sort after earlier ones.
std::string GenerateId(double unix_seconds);

/// The job and result store. See the top of this file for threads, fork and errors.
class Store {
 public:
  virtual ~Store() = default;

  // --- Jobs -------------------------------------------------------------------------------

  /// Creates a queued job with a new id and created_at = now; returns the stored record.
  virtual Result<JobRecord> CreateJob(const NewJob& job) = 0;
  /// Creates several jobs in one transaction: all of them or none. Records in input order.
  virtual Result<std::vector<JobRecord>> CreateJobs(const std::vector<NewJob>& jobs) = 0;
  /// The job with this id; kNotFound if there is none.
  virtual Result<JobRecord> GetJob(const std::string& job_id) = 0;
  /// One page of the jobs matching the filter, newest first (created_at, then id, descending).
  /// Keyset pagination: following next_cursor visits every matching job exactly once, even
  /// while new jobs are created. A malformed cursor is kInvalidArgument.
  virtual Result<JobPage> ListJobs(const JobFilter& filter) = 0;

  /// Claims the oldest queued job within `scope` for `worker_id`: it becomes running,
  /// attempt+1, leased to the worker until now + lease_seconds, started_at = now. Empty when
  /// nothing is queued there. At most 8 types in each list of the scope.
  virtual Result<std::optional<JobRecord>> ClaimNextJob(const std::string& worker_id,
                                                        double lease_seconds, double now,
                                                        const ClaimScope& scope) = 0;
  /// The same for any type.
  Result<std::optional<JobRecord>> ClaimNextJob(const std::string& worker_id, double lease_seconds,
                                                double now) {
    return ClaimNextJob(worker_id, lease_seconds, now, ClaimScope{});
  }
  /// Moves the lease deadline of a running attempt. kFailedPrecondition when the job is no
  /// longer running as this attempt of this worker (requeued, finished, taken by another).
  virtual Status RenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                            double new_deadline) = 0;
  /// Stores a progress report of a running attempt; returns whether a cancel was requested.
  /// kFailedPrecondition when the job is no longer running as this attempt.
  virtual Result<bool> UpdateProgress(const std::string& job_id, int attempt,
                                      const std::string& progress_json) = 0;
  /// Ends a running attempt: status, result, error, metrics, trajectories, models and artifacts
  /// in ONE transaction. If the job is not running as `attempt`, nothing is written and the
  /// answer is kFailedPrecondition (a stale worker does no harm); completing the same attempt
  /// again with the same status is a no-op returning Ok (the first completion stands).
  virtual Status CompleteJob(const std::string& job_id, int attempt, const JobOutcome& outcome) = 0;
  /// Cancels a job: queued -> cancelled at once; running -> cancel_requested is set, the
  /// worker learns it from UpdateProgress and ends the job; finished -> kFailedPrecondition.
  /// Returns the record after the change.
  virtual Result<JobRecord> RequestCancel(const std::string& job_id) = 0;

  /// Recovers running jobs whose lease deadline is before `now` (their worker is presumed
  /// gone), except those leased to one of `spare_owners` (workers known to be alive, whose
  /// end the caller sees for itself). Each goes back to queued if attempt < max_attempts, else
  /// becomes failed with a reason like "worker died 3 times (last: lease of worker w1
  /// expired)"; a job whose cancel was requested becomes cancelled. Returns the changed records.
  virtual Result<std::vector<JobRecord>> RequeueExpired(
      double now, const std::vector<std::string>& spare_owners) = 0;
  /// The leases of every running job, oldest job first.
  virtual Result<std::vector<Lease>> RunningLeases() = 0;
  /// As RequeueExpired, for every running job leased to `worker_id`, with `reason` for the error
  /// text
  /// ("killed by signal 9"). Used by the supervisor when it reaps a worker.
  virtual Result<std::vector<JobRecord>> RequeueWorkerJobs(const std::string& worker_id,
                                                           const std::string& reason) = 0;
  /// Hands a running job back to the queue without spending its attempt (a worker that stops it
  /// for a shutdown, at a safe point): only while `worker_id` holds it at `attempt`, otherwise
  /// kFailedPrecondition. `note` goes into the job's error text.
  virtual Status ReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                            const std::string& note) = 0;
  /// The same for every running job (at supervisor start, no worker of before survives).
  virtual Result<std::vector<JobRecord>> RequeueAllRunning(const std::string& reason) = 0;

  /// Number of jobs in each status; all five statuses are present, zero included.
  virtual Result<std::map<std::string, int64_t>> CountJobsByStatus() = 0;
  /// Number of queued jobs.
  virtual Result<int64_t> QueueDepth() = 0;
  /// Jobs by status and type, and the run-time histogram of finished jobs by type with the
  /// given ascending bucket bounds (seconds). kInvalidArgument for unsorted bounds.
  virtual Result<JobStatistics> JobStats(const std::vector<double>& bounds) = 0;

  /// Waits up to `timeout_seconds` for a job to be queued by any process (true), for stores
  /// that can tell (PostgreSQL: LISTEN/NOTIFY; a claim, a requeue and a release notify);
  /// false when the time passed. kFailedPrecondition for a store that cannot tell (SQLite:
  /// its processes share one machine and are woken by their supervisor).
  virtual Result<bool> WaitForQueued(double timeout_seconds) {
    (void)timeout_seconds;
    return Status(StatusCode::kFailedPrecondition, "this store cannot wait for queued jobs");
  }

  // --- Results of a job (kNotFound names the job, or the job and the name) ----------------

  /// One trajectory with its data.
  virtual Result<Trajectory> GetTrajectory(const std::string& job_id, const std::string& name) = 0;
  /// The job's trajectories without data (name, dt, columns, rows), by name.
  virtual Result<std::vector<Trajectory>> ListTrajectories(const std::string& job_id) = 0;
  /// Samples [first_row, first_row + count) of column `column` (0-based) of one trajectory,
  /// clipped to its end, read without loading the rest of it (answers are streamed in chunks of
  /// these). kInvalidArgument for a column or first row outside it (field "column", "row").
  virtual Result<std::vector<double>> ReadTrajectoryColumn(const std::string& job_id,
                                                           const std::string& name, int column,
                                                           int64_t first_row, int64_t count) = 0;
  /// One model with its weights.
  virtual Result<Model> GetModel(const std::string& model_id) = 0;
  /// The job's models, weights included (they are small), oldest first.
  virtual Result<std::vector<Model>> ListModels(const std::string& job_id) = 0;
  /// The job's metrics by name (empty for a job without any).
  virtual Result<std::map<std::string, double>> GetMetrics(const std::string& job_id) = 0;
  /// One artifact with its bytes.
  virtual Result<Artifact> GetArtifact(const std::string& job_id, const std::string& name) = 0;
  /// The job's artifacts without bytes, by name.
  virtual Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& job_id) = 0;
  /// Adds or replaces an artifact of an existing job (a re-rendered plot), in any status.
  virtual Status PutArtifact(const Artifact& artifact) = 0;

  // --- Datasets ---------------------------------------------------------------------------

  /// Stores an uploaded log under a new id; returns it with id (and created_at) filled.
  virtual Result<Dataset> CreateDataset(Dataset dataset) = 0;
  /// One dataset with its data.
  virtual Result<Dataset> GetDataset(const std::string& dataset_id) = 0;
  /// All datasets without data, newest first.
  virtual Result<std::vector<Dataset>> ListDatasets() = 0;

  // --- Copies between stores (jointlab db copy) -----------------------------------------------

  /// Writes a job as another store holds it: its record as it is (id, status, attempts, times,
  /// error, progress, parent) with its spec, digest and result documents, and, for a finished
  /// job, its metrics, trajectories, models (ids kept) and artifacts, in one transaction; what
  /// its spec refers to is recorded as at creation (import what it refers to first). A running
  /// job is refused (kInvalidArgument): copy a store whose server is stopped. kFailedPrecondition
  /// when the id exists.
  virtual Status ImportJob(const JobRecord& job, const JobOutcome& results) = 0;
  /// Writes a dataset with its own id and creation time; kFailedPrecondition when the id exists.
  virtual Status ImportDataset(const Dataset& dataset) = 0;

  // --- Deletion ---------------------------------------------------------------------------
  // A job refers to a dataset or a model when its spec holds that id as a string, and to a job
  // when it names one of its trajectories ("JOB/NAME") (recorded at creation); a child job
  // refers to its parent. What is referred to is not deleted without its referrers.

  /// The jobs that refer to `id` (a job: its children, the jobs naming one of its models or
  /// trajectories;
  /// a dataset: the jobs naming it), oldest first; empty for an unknown id.
  virtual Result<std::vector<JobRecord>> Referrers(const std::string& id) = 0;
  /// Deletes a finished job with its trajectories, models, metrics, artifacts and documents,
  /// and gives the space back. kNotFound for no such job; kFailedPrecondition for a queued or
  /// running job ("cancel it first") and for a job others refer to, naming them, unless
  /// `cascade`: then they (and theirs, every one finished) go too, in one transaction.
  /// `dry_run`: the same checks and the same answer (what would go), and nothing is deleted.
  virtual Result<Deletion> DeleteJob(const std::string& job_id, bool cascade, bool dry_run) = 0;
  Result<Deletion> DeleteJob(const std::string& job_id, bool cascade) {
    return DeleteJob(job_id, cascade, false);
  }
  /// The same for a dataset and the jobs that refer to it.
  virtual Result<Deletion> DeleteDataset(const std::string& dataset_id, bool cascade,
                                         bool dry_run) = 0;
  Result<Deletion> DeleteDataset(const std::string& dataset_id, bool cascade) {
    return DeleteDataset(dataset_id, cascade, false);
  }

  // --- Maintenance ------------------------------------------------------------------------

  /// The schema version of the database (the last migration applied).
  virtual Result<int> SchemaVersion() = 0;
  /// The database's own consistency check: "ok", or its findings one per line.
  virtual Result<std::string> IntegrityCheck() = 0;
};

}  // namespace jointlab::storage
