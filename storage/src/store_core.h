// Internal: what both stores do alike, once. StoreCore<Backend> implements the Store methods
// whose shape is the same on SQLite and PostgreSQL (the guard, the checks of store_checks.h,
// the transaction around each write, the walk that decides what a deletion takes) in terms of a
// few primitives each back end writes in its own SQL over its own connection. Not a public
// header.
//
// A Backend (the class deriving from StoreCore<Backend>, which befriends it) provides the
// SQL of every Store method not written here, unguarded and with its arguments checked
// (SqlListJobs, SqlClaimNextJob, ..., declared once in store_backend.inc), and:
//   Result<Txn> Begin();                    a write transaction, rolled back unless committed
//   double Now() const;                     "now" by the store's clock, unix seconds
//   Result<JobRecord> LoadJob(id);          the job with its documents, or kNotFound naming it
//   Status RequireJob(id);                  Ok when the job exists, else kNotFound naming it
//   Status LockRequired(id);                a row a new job requires exists (a dataset, model
//                                           or job), kept from deletion until the commit
//   Status InsertJobRows(JobRecord& rec);   the rows of a queued job, drawing rec.id
//   Status InsertDataset(const Dataset& d); one dataset row as it is
//   Status UpsertArtifact(job_id, Artifact, now);          (inside the caller's transaction)
//   Result<std::vector<std::string>> ReferrerIds(id);      Store::Referrers' ids, oldest first
//   Result<std::vector<JobRecord>> Requeue(Orphans, now, worker_id, reason, spare owners*);
// and for a deletion, inside its transaction:
//   Result<bool> LockDataset(id);           the dataset exists (locked against writers)
//   Result<std::string> LockJobStatus(id);  the job's status ("" when there is none), locked
//   Result<std::pair<std::string, std::string>> ParentOf(id);  parent id and status, or "", ""
//   Status DeleteRows(Deletion& d);         deletes d.jobs and d.datasets; may set freed_bytes
// and after it has committed:
//   Status AfterDeletion(Deletion& d);      gives space back (may add to freed_bytes)
#pragma once

#include <unistd.h>

#include <algorithm>
#include <exception>
#include <functional>
#include <new>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "store_checks.h"

namespace jointlab::storage::internal {

template <class Backend>
class StoreCore : public Store {
 public:
  Result<JobPage> ListJobs(const JobFilter& filter) final {
    return Guard<Result<JobPage>>([&]() -> Result<JobPage> { return B().SqlListJobs(filter); });
  }

  using Store::ClaimNextJob;
  Result<std::optional<JobRecord>> ClaimNextJob(const std::string& worker_id, double lease_seconds,
                                                double now, const ClaimScope& scope) final {
    return Guard<Result<std::optional<JobRecord>>>([&]() -> Result<std::optional<JobRecord>> {
      JL_RETURN_IF_ERROR(internal::CheckClaim(worker_id, lease_seconds, now, scope));
      return B().SqlClaimNextJob(worker_id, lease_seconds, now, scope);
    });
  }

  Status RenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                    double new_deadline) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      JL_RETURN_IF_ERROR(CheckFinite(new_deadline, "deadline"));
      return B().SqlRenewLease(job_id, attempt, worker_id, new_deadline);
    });
  }

  Result<bool> UpdateProgress(const std::string& job_id, int attempt,
                              const std::string& progress_json) final {
    return Guard<Result<bool>>([&]() -> Result<bool> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlUpdateProgress(job_id, attempt, progress_json);
    });
  }

  Status CompleteJob(const std::string& job_id, int attempt, const JobOutcome& o) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlCompleteJob(job_id, attempt, o);
    });
  }

  Result<JobRecord> RequestCancel(const std::string& job_id) final {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlRequestCancel(job_id);
    });
  }

  Result<std::vector<Lease>> RunningLeases() final {
    return Guard<Result<std::vector<Lease>>>(
        [&]() -> Result<std::vector<Lease>> { return B().SqlRunningLeases(); });
  }

  Status ReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                    const std::string& note) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      return B().SqlReleaseJob(job_id, attempt, worker_id, note);
    });
  }

  Result<std::map<std::string, int64_t>> CountJobsByStatus() final {
    return Guard<Result<std::map<std::string, int64_t>>>(
        [&]() -> Result<std::map<std::string, int64_t>> { return B().SqlCountJobsByStatus(); });
  }

  Result<int64_t> QueueDepth() final {
    return Guard<Result<int64_t>>([&]() -> Result<int64_t> { return B().SqlQueueDepth(); });
  }

  Result<JobStatistics> JobStats(const std::vector<double>& bounds) final {
    return Guard<Result<JobStatistics>>([&]() -> Result<JobStatistics> {
      JL_RETURN_IF_ERROR(internal::CheckBounds(bounds));
      return B().SqlJobStats(bounds);
    });
  }

  Result<Trajectory> GetTrajectory(const std::string& job_id, const std::string& name) final {
    return Guard<Result<Trajectory>>([&]() -> Result<Trajectory> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlGetTrajectory(job_id, name);
    });
  }

  Result<std::vector<Trajectory>> ListTrajectories(const std::string& job_id) final {
    return Guard<Result<std::vector<Trajectory>>>(
        [&]() -> Result<std::vector<Trajectory>> { return B().SqlListTrajectories(job_id); });
  }

  Result<std::vector<double>> ReadTrajectoryColumn(const std::string& job_id,
                                                   const std::string& name, int column,
                                                   int64_t first_row, int64_t count) final {
    return Guard<Result<std::vector<double>>>([&]() -> Result<std::vector<double>> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlReadTrajectoryColumn(job_id, name, column, first_row, count);
    });
  }

  Result<Model> GetModel(const std::string& model_id) final {
    return Guard<Result<Model>>([&]() -> Result<Model> {
      JL_RETURN_IF_ERROR(CheckId(model_id, "model_id"));
      return B().SqlGetModel(model_id);
    });
  }

  Result<std::vector<Model>> ListModels(const std::string& job_id) final {
    return Guard<Result<std::vector<Model>>>(
        [&]() -> Result<std::vector<Model>> { return B().SqlListModels(job_id); });
  }

  Result<std::map<std::string, double>> GetMetrics(const std::string& job_id) final {
    return Guard<Result<std::map<std::string, double>>>(
        [&]() -> Result<std::map<std::string, double>> { return B().SqlGetMetrics(job_id); });
  }

  Result<Artifact> GetArtifact(const std::string& job_id, const std::string& name) final {
    return Guard<Result<Artifact>>([&]() -> Result<Artifact> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().SqlGetArtifact(job_id, name);
    });
  }

  Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& job_id) final {
    return Guard<Result<std::vector<ArtifactInfo>>>(
        [&]() -> Result<std::vector<ArtifactInfo>> { return B().SqlListArtifacts(job_id); });
  }

  Result<Dataset> GetDataset(const std::string& dataset_id) final {
    return Guard<Result<Dataset>>([&]() -> Result<Dataset> {
      JL_RETURN_IF_ERROR(CheckId(dataset_id, "dataset_id"));
      return B().SqlGetDataset(dataset_id);
    });
  }

  Result<std::vector<Dataset>> ListDatasets() final {
    return Guard<Result<std::vector<Dataset>>>(
        [&]() -> Result<std::vector<Dataset>> { return B().SqlListDatasets(); });
  }

  Status ImportJob(const JobRecord& job, const JobOutcome& results) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(internal::CheckImportedJob(job, results));
      return B().SqlImportJob(job, results);
    });
  }

  Status ImportDataset(const Dataset& d) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(d.id, "id"));
      JL_RETURN_IF_ERROR(CheckArray(d.dt, d.columns, d.rows, d.data));
      return B().InsertDataset(d);
    });
  }

  Result<int> SchemaVersion() final {
    return Guard<Result<int>>([&]() -> Result<int> { return B().SqlSchemaVersion(); });
  }

  Result<std::string> IntegrityCheck() final {
    return Guard<Result<std::string>>(
        [&]() -> Result<std::string> { return B().SqlIntegrityCheck(); });
  }

  Result<JobRecord> CreateJob(const NewJob& job) final {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(ValidateNewJob(job));
      JL_ASSIGN_OR_RETURN(auto txn, B().Begin());
      JL_ASSIGN_OR_RETURN(JobRecord rec, InsertJob(job));
      JL_RETURN_IF_ERROR(txn.Commit());
      return rec;
    });
  }

  Result<std::vector<JobRecord>> CreateJobs(const std::vector<NewJob>& jobs) final {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      for (size_t i = 0; i < jobs.size(); ++i)
        JL_RETURN_IF_ERROR(ValidateNewJob(jobs[i]).WithFieldPrefix("[" + std::to_string(i) + "]"));
      std::vector<JobRecord> out;
      out.reserve(jobs.size());
      JL_ASSIGN_OR_RETURN(auto txn, B().Begin());
      for (const NewJob& job : jobs) {
        JL_ASSIGN_OR_RETURN(JobRecord rec, InsertJob(job));
        out.push_back(std::move(rec));
      }
      JL_RETURN_IF_ERROR(txn.Commit());
      return out;
    });
  }

  Result<JobRecord> GetJob(const std::string& job_id) final {
    return Guard<Result<JobRecord>>([&]() -> Result<JobRecord> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return B().LoadJob(job_id);
    });
  }

  Status PutArtifact(const Artifact& a) final {
    return Guard<Status>([&]() -> Status {
      JL_RETURN_IF_ERROR(CheckId(a.job_id, "job_id"));
      if (a.name.empty()) return Status::Invalid("name", "is empty");
      if (a.content_type.empty()) return Status::Invalid("content_type", "is empty");
      const double now = B().Now();
      JL_ASSIGN_OR_RETURN(auto txn, B().Begin());
      JL_RETURN_IF_ERROR(B().RequireJob(a.job_id));
      JL_RETURN_IF_ERROR(B().UpsertArtifact(a.job_id, a, now));
      return txn.Commit();
    });
  }

  Result<Dataset> CreateDataset(Dataset d) final {
    return Guard<Result<Dataset>>([&]() -> Result<Dataset> {
      JL_RETURN_IF_ERROR(CheckNewDataset(d));
      const double now = B().Now();
      if (d.created_at == 0) d.created_at = now;
      d.id = GenerateId(now);
      JL_RETURN_IF_ERROR(B().InsertDataset(d));
      return std::move(d);
    });
  }

  Result<std::vector<JobRecord>> RequeueExpired(
      double now, const std::vector<std::string>& spare_owners) final {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckFinite(now, "now"));
      return B().Requeue(Orphans::kExpired, now, std::string(), std::string(), &spare_owners);
    });
  }

  Result<std::vector<JobRecord>> RequeueWorkerJobs(const std::string& worker_id,
                                                   const std::string& reason) final {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
      return B().Requeue(Orphans::kOfWorker, B().Now(), worker_id, reason, nullptr);
    });
  }

  Result<std::vector<JobRecord>> RequeueAllRunning(const std::string& reason) final {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      return B().Requeue(Orphans::kAll, B().Now(), std::string(), reason, nullptr);
    });
  }

  Result<std::vector<JobRecord>> Referrers(const std::string& id) final {
    return Guard<Result<std::vector<JobRecord>>>([&]() -> Result<std::vector<JobRecord>> {
      JL_RETURN_IF_ERROR(CheckId(id, "id"));
      JL_ASSIGN_OR_RETURN(const std::vector<std::string> ids, B().ReferrerIds(id));
      std::vector<JobRecord> out;
      for (const std::string& r : ids) {
        JL_ASSIGN_OR_RETURN(JobRecord rec, B().LoadJob(r));
        out.push_back(std::move(rec));
      }
      return out;
    });
  }

  using Store::DeleteDataset;
  using Store::DeleteJob;
  Result<Deletion> DeleteJob(const std::string& job_id, bool cascade, bool dry_run) final {
    return Guard<Result<Deletion>>([&]() -> Result<Deletion> {
      JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
      return DeleteWithReferrers(job_id, "", cascade, dry_run);
    });
  }

  Result<Deletion> DeleteDataset(const std::string& dataset_id, bool cascade, bool dry_run) final {
    return Guard<Result<Deletion>>([&]() -> Result<Deletion> {
      JL_RETURN_IF_ERROR(CheckId(dataset_id, "dataset_id"));
      return DeleteWithReferrers("", dataset_id, cascade, dry_run);
    });
  }

 protected:
  StoreCore() : pid_(getpid()) {}

  // Runs `body` in the process that opened the store only, turning an escaping exception into
  // kInternal.
  template <typename R, typename F>
  R Guard(F&& body) {
    if (getpid() != pid_)
      return Status(StatusCode::kFailedPrecondition,
                    "this store was opened by process " + std::to_string(pid_) +
                        " and cannot be used after fork; open a new one");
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

  // One queued job, its parent and what it requires checked (inside the caller's transaction).
  Result<JobRecord> InsertJob(const NewJob& job) {
    if (!job.parent_id.empty()) {
      Status st = B().RequireJob(job.parent_id);
      if (st.code() == StatusCode::kNotFound)
        return Status(StatusCode::kNotFound, "parent job " + job.parent_id + " not found",
                      "parent_id");
      JL_RETURN_IF_ERROR(st);
    }
    for (const std::string& id : job.requires) JL_RETURN_IF_ERROR(B().LockRequired(id));
    JobRecord rec = QueuedRecord(job, B().Now());
    JL_RETURN_IF_ERROR(CheckFinite(rec.created_at, "clock"));
    JL_RETURN_IF_ERROR(B().InsertJobRows(rec));
    return rec;
  }

  // kNotFound for a part of a job: names the job when it is the job that is missing.
  Status MissingPart(const std::string& job_id, const std::string& part) {
    JL_RETURN_IF_ERROR(B().RequireJob(job_id));
    return NotFound(part + " of job " + job_id);
  }

  // Why a guarded update of a running attempt touched no row (inside the caller's txn).
  Status NotRunningAs(const std::string& job_id, int attempt, const std::string* worker_id) {
    JL_ASSIGN_OR_RETURN(JobRecord job, B().LoadJob(job_id));
    std::string as = "attempt " + std::to_string(attempt);
    if (worker_id != nullptr) as += " of worker " + *worker_id;
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job_id + " is no longer running as " + as + " (it is " + job.status +
                      ", attempt " + std::to_string(job.attempt) +
                      (job.lease_owner.empty() ? std::string() : ", worker " + job.lease_owner) +
                      ")");
  }

  // Deletes a job (job_id) or a dataset (dataset_id) and, with `cascade`, every job that
  // refers to it, in one transaction; `dry_run`: only what would go, nothing deleted. A queued
  // or running job, or a child of a running study, is never deleted.
  Result<Deletion> DeleteWithReferrers(const std::string& job_id, const std::string& dataset_id,
                                       bool cascade, bool dry_run) {
    Deletion d;
    {
      JL_ASSIGN_OR_RETURN(auto txn, B().Begin());
      std::vector<std::string> queue;
      if (!dataset_id.empty()) {
        JL_ASSIGN_OR_RETURN(const bool exists, B().LockDataset(dataset_id));
        if (!exists) return Status(StatusCode::kNotFound, "dataset " + dataset_id + " not found");
        JL_ASSIGN_OR_RETURN(queue, B().ReferrerIds(dataset_id));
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
        JL_ASSIGN_OR_RETURN(const std::string status, B().LockJobStatus(id));
        if (status.empty()) return Status(StatusCode::kNotFound, "job " + id + " not found");
        if (status == kStatusQueued || status == kStatusRunning)
          return Status(StatusCode::kFailedPrecondition,
                        "job " + id + " is " + status + ": cancel it first" +
                            (id == job_id ? "" : " (it refers to what is to be deleted)"));
        JL_ASSIGN_OR_RETURN(const auto parent, B().ParentOf(id));
        if (!parent.first.empty() && !doomed.count(parent.first) &&
            (parent.second == kStatusQueued || parent.second == kStatusRunning))
          return ChildOfRunningStudy(id, parent.first, parent.second);
        JL_ASSIGN_OR_RETURN(std::vector<std::string> refs, B().ReferrerIds(id));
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
      // Newest first (ids sort by creation time): the order in which a client would have had
      // to delete them one by one, referrers before what they refer to.
      std::sort(d.jobs.begin(), d.jobs.end(), std::greater<std::string>());
      if (dry_run) return d;  // the transaction rolls back: nothing was changed
      JL_RETURN_IF_ERROR(B().DeleteRows(d));
      JL_RETURN_IF_ERROR(txn.Commit());
    }
    JL_RETURN_IF_ERROR(B().AfterDeletion(d));
    return d;
  }

  pid_t pid_;  // the process that opened the store (Guard refuses every other)

 private:
  Backend& B() { return static_cast<Backend&>(*this); }
};

}  // namespace jointlab::storage::internal
