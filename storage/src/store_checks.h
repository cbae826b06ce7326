// Internal: the rules both stores check the same way (SQLite: sqlite_store_impl.h, PostgreSQL:
// pg_store.cpp): ids, finite numbers, array shapes, what a new job and a finishing outcome may
// hold, and the wording of a requeue. Not a public header.
#pragma once

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "codec.h"
#include "jointlab/status.h"
#include "jointlab/storage/store.h"

namespace jointlab::storage::internal {

constexpr size_t kMaxIdLength = 200;

inline Status NotFound(const std::string& what) {
  return Status(StatusCode::kNotFound, what + " not found");
}

inline Status CheckId(const std::string& id, const std::string& field) {
  if (id.empty()) return Status::Invalid(field, "is empty");
  if (id.size() > kMaxIdLength) return Status::Invalid(field, "is longer than 200 characters");
  return Status::Ok();
}

inline Status CheckFinite(double v, const std::string& field) {
  if (!std::isfinite(v)) return Status::Invalid(field, "must be finite");
  return Status::Ok();
}

inline int64_t CheckedProduct(int64_t a, int64_t b) {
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
/// A column slice of a stored trajectory (ReadTrajectoryColumn): the column and first row inside
/// it, the stored bytes columns x rows doubles; `n` gets the samples to read (clipped at the end).
inline Status CheckTrajectorySlice(const std::string& what, int64_t cols, int64_t rows,
                                   int64_t bytes, int column, int64_t first_row, int64_t count,
                                   int64_t& n) {
  if (column < 0 || column >= cols) return Status::Invalid("column", "is not a column of " + what);
  if (first_row < 0 || first_row > rows || count < 0)
    return Status::Invalid("row", "is outside " + what);
  if (bytes != cols * rows * 8)
    return Status(StatusCode::kInternal, what + ": its data is not columns x rows doubles");
  n = std::min(count, rows - first_row);
  return Status::Ok();
}

inline Status CheckArray(double dt, const std::vector<std::string>& columns, int64_t rows,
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

inline Status ValidateNewJob(const NewJob& job) {
  if (job.type.empty()) return Status::Invalid("type", "is empty");
  if (job.type.size() > kMaxIdLength) return Status::Invalid("type", "is longer than 200 bytes");
  if (job.max_attempts < 1 || job.max_attempts > 100) {
    return Status::Invalid("max_attempts", "must be within [1, 100]");
  }
  if (!job.parent_id.empty()) JL_RETURN_IF_ERROR(CheckId(job.parent_id, "parent_id"));
  if (job.requires.size() > 1000) return Status::Invalid("requires", "more than 1000 ids");
  for (const std::string& id : job.requires) JL_RETURN_IF_ERROR(CheckId(id, "requires"));
  return Status::Ok();
}

// The refusal to delete a child of a study that still runs (the study counts its children).
inline Status ChildOfRunningStudy(const std::string& id, const std::string& parent,
                                  const std::string& parent_status) {
  return Status(StatusCode::kFailedPrecondition,
                "job " + id + " is a child of " + parent + ", which is " + parent_status +
                    ": cancel it first, or delete it with cascade when it has ended");
}

// The refusal of a job whose required dataset, model or job is gone.
inline Status RequiredGone(const std::string& id) {
  return Status(StatusCode::kFailedPrecondition,
                "'" + id +
                    "' no longer exists (deleted while this job was submitted); nothing was "
                    "queued",
                "requires");
}

inline Status ValidateOutcome(const std::string& job_id, const JobOutcome& o) {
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

inline std::string Times(int n) {
  return std::to_string(n) + (n == 1 ? " time" : " times");
}

// Which running jobs a requeue call is about.
enum class Orphans { kExpired, kOfWorker, kAll };

/// What becomes of a running job whose worker was lost (`why`): cancelled when a cancel was
/// asked, queued again while attempts remain, else failed; with the error text it keeps.
struct RequeueVerdict {
  std::string status, error;
};
inline RequeueVerdict JudgeLostAttempt(bool cancel, int64_t attempt, int64_t max_attempts,
                                       const std::string& why) {
  const int n = static_cast<int>(attempt);
  if (cancel) return {kStatusCancelled, "cancelled; its worker was lost (" + why + ")"};
  if (attempt < max_attempts)
    return {kStatusQueued, "attempt " + std::to_string(n) + " lost (" + why + "); requeued"};
  return {kStatusFailed, "worker died " + Times(n) + " (last: " + why + ")"};
}

/// "3 jobs (a, b, c)" for the first few of `ids` (deletion refusals).
inline std::string NamingJobs(const std::vector<std::string>& ids) {
  std::string s = std::to_string(ids.size()) + (ids.size() == 1 ? " job (" : " jobs (");
  for (size_t i = 0; i < ids.size() && i < 5; ++i) s += (i ? ", " : "") + ids[i];
  return s + (ids.size() > 5 ? ", ...)" : ")");
}

/// ClaimNextJob's arguments.
inline Status CheckClaim(const std::string& worker_id, double lease_seconds, double now,
                         const ClaimScope& scope) {
  JL_RETURN_IF_ERROR(CheckId(worker_id, "worker_id"));
  if (!std::isfinite(lease_seconds) || lease_seconds <= 0)
    return Status::Invalid("lease_seconds", "must be finite and > 0");
  JL_RETURN_IF_ERROR(CheckFinite(now, "now"));
  if (scope.only_types.size() > 8 || scope.except_types.size() > 8)
    return Status::Invalid("scope", "at most 8 types in each list");
  return Status::Ok();
}

/// JobStats' histogram bounds: finite and strictly ascending.
inline Status CheckBounds(const std::vector<double>& bounds) {
  for (size_t i = 0; i < bounds.size(); ++i)
    if (!std::isfinite(bounds[i]) || (i > 0 && !(bounds[i] > bounds[i - 1])))
      return Status::Invalid("bounds", "must be finite and strictly ascending");
  return Status::Ok();
}

/// Every status with a count of 0 (CountJobsByStatus fills in the ones there are).
inline std::map<std::string, int64_t> ZeroStatusCounts() {
  std::map<std::string, int64_t> out;
  for (const char* s :
       {kStatusQueued, kStatusRunning, kStatusSucceeded, kStatusFailed, kStatusCancelled})
    out[s] = 0;
  return out;
}

/// A new dataset's array and creation time.
inline Status CheckNewDataset(const Dataset& d) {
  JL_RETURN_IF_ERROR(CheckArray(d.dt, d.columns, d.rows, d.data));
  if (!std::isfinite(d.created_at) || d.created_at < 0)
    return Status::Invalid("created_at", "must be finite and >= 0");
  return Status::Ok();
}

/// A job copied from another store (ImportJob): its id, a known status that is not running,
/// the shape of a new job, and its outcome when it finished.
inline Status CheckImportedJob(const JobRecord& j, const JobOutcome& r) {
  JL_RETURN_IF_ERROR(CheckId(j.id, "id"));
  if (!IsValidJobStatus(j.status)) return Status::Invalid("status", "unknown '" + j.status + "'");
  if (j.status == kStatusRunning)
    return Status::Invalid("status", "job " + j.id + " is running: stop its server first");
  NewJob shape{j.type, j.name, j.spec_json, j.digest_json, j.max_attempts, j.parent_id, {}};
  JL_RETURN_IF_ERROR(ValidateNewJob(shape));
  if (IsTerminalJobStatus(j.status) && j.status == r.status)
    JL_RETURN_IF_ERROR(ValidateOutcome(j.id, r));
  return Status::Ok();
}

/// The record of a job queued at `now` (its id is drawn when it is inserted).
inline JobRecord QueuedRecord(const NewJob& job, double now) {
  JobRecord rec;
  rec.type = job.type;
  rec.name = job.name;
  rec.status = kStatusQueued;
  rec.spec_json = job.spec_json;
  rec.digest_json = job.digest_json;
  rec.max_attempts = job.max_attempts;
  rec.parent_id = job.parent_id;
  rec.created_at = now;
  return rec;
}

}  // namespace jointlab::storage::internal
