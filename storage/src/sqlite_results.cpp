// The SQLite Store (sqlite_store_impl.h): a job's results, datasets, deletion and maintenance.
#include <limits>

#include "lifecycle.h"
#include "migrations.h"
#include "sqlite_store_impl.h"

namespace jointlab::storage::internal {

Result<Trajectory> SqliteStore::SqlGetTrajectory(const std::string& job_id,
                                                 const std::string& name) {
  ST_ASSIGN_OR_RETURN(Query q,
                      db_->Prepare("SELECT dt, n_columns, n_rows, columns, data, chunk_set "
                                   "FROM trajectories WHERE job_id = ?1 AND name = ?2"));
  q.Bind(1, job_id).Bind(2, name);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  if (!row) return MissingPart(job_id, "trajectory '" + name + "'");
  Trajectory t;
  t.job_id = job_id;
  t.name = name;
  t.dt = q.Real(0);
  JL_RETURN_IF_ERROR(ReadArray(q, 1, 2, 3, 4, 5, *db_, "trajectory '" + name + "' of job " + job_id,
                               &t.columns, &t.rows, &t.data));
  return t;
}

Result<std::vector<double>> SqliteStore::SqlReadTrajectoryColumn(const std::string& job_id,
                                                                 const std::string& name,
                                                                 int column, int64_t first_row,
                                                                 int64_t count) {
  ST_ASSIGN_OR_RETURN(Query q,
                      db_->Prepare("SELECT t.rowid, t.n_columns, t.n_rows, coalesce(s.bytes, "
                                   "length(t.data)), t.chunk_set FROM trajectories t LEFT JOIN "
                                   "chunk_sets s ON s.id = t.chunk_set WHERE t.job_id = ?1 AND "
                                   "t.name = ?2"));
  q.Bind(1, job_id).Bind(2, name);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  if (!row) return MissingPart(job_id, "trajectory '" + name + "'");
  const int64_t rowid = q.Int(0), cols = q.Int(1), rows = q.Int(2), bytes = q.Int(3);
  const bool chunked = !q.IsNull(4);
  const int64_t chunk_set = chunked ? q.Int(4) : 0;
  const std::string what = "trajectory '" + name + "' of job " + job_id;
  int64_t n = 0;
  JL_RETURN_IF_ERROR(CheckTrajectorySlice(what, cols, rows, bytes, column, first_row, count, n));
  std::vector<double> out(static_cast<size_t>(n));
  if (n == 0) return out;
  if (chunked) {  // only the chunks that hold the slice are read
    std::vector<uint8_t> buf(static_cast<size_t>(n) * 8);
    JL_RETURN_IF_ERROR(ReadChunks(*db_, chunk_set,
                                  static_cast<size_t>(column * rows + first_row) * 8, buf.size(),
                                  buf.data(), what));
    ST_ASSIGN_OR_RETURN(out, DecodeFloat64(buf.data(), buf.size(), n, what));
    return out;
  }
  // Incremental blob I/O: only the bytes asked for leave the database file.
  sqlite3_blob* blob = nullptr;
  int rc = sqlite3_blob_open(db_->raw(), "main", "trajectories", "data", rowid, 0, &blob);
  if (rc != SQLITE_OK) return SqliteStatus(rc, db_->raw(), "cannot open the trajectory");
  if ((column * rows + first_row + n) * 8 > std::numeric_limits<int>::max())
    return Status(StatusCode::kInternal, "trajectory '" + name + "' is larger than 2 GiB");
  std::vector<uint8_t> buf(static_cast<size_t>(n) * 8);
  rc = sqlite3_blob_read(blob, buf.data(), static_cast<int>(buf.size()),
                         static_cast<int>((column * rows + first_row) * 8));
  sqlite3_blob_close(blob);
  if (rc != SQLITE_OK) return SqliteStatus(rc, db_->raw(), "cannot read the trajectory");
  ST_ASSIGN_OR_RETURN(
      out, DecodeFloat64(buf.data(), buf.size(), n, "trajectory '" + name + "' of job " + job_id));
  return out;
}

Result<std::vector<Trajectory>> SqliteStore::SqlListTrajectories(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT name, dt, n_columns, n_rows, columns "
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
    JL_RETURN_IF_ERROR(ReadArray(q, 2, 3, 4, -1, -1, *db_,
                                 "trajectory '" + t.name + "' of job " + job_id, &t.columns,
                                 &t.rows, nullptr));
    out.push_back(std::move(t));
  }
  return out;
}

Result<Model> SqliteStore::SqlGetModel(const std::string& model_id) {
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT " MODEL_COLUMNS " FROM models WHERE id = ?1"));
  q.Bind(1, model_id);
  ST_ASSIGN_OR_RETURN(const bool row, q.Step());
  if (!row) return NotFound("model " + model_id);
  return ReadModel(q);
}

Result<std::vector<Model>> SqliteStore::SqlListModels(const std::string& job_id) {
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
}

Result<std::map<std::string, double>> SqliteStore::SqlGetMetrics(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("SELECT name, value FROM metrics WHERE job_id = ?1"));
  q.Bind(1, job_id);
  std::map<std::string, double> out;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    out[q.Text(0)] = q.IsNull(1) ? std::numeric_limits<double>::quiet_NaN() : q.Real(1);
  }
  return out;
}

Result<Artifact> SqliteStore::SqlGetArtifact(const std::string& job_id, const std::string& name) {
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
}

Result<std::vector<ArtifactInfo>> SqliteStore::SqlListArtifacts(const std::string& job_id) {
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
}

Result<Dataset> SqliteStore::SqlGetDataset(const std::string& dataset_id) {
  ST_ASSIGN_OR_RETURN(Query q,
                      db_->Prepare("SELECT name, dt, created_at, n_columns, n_rows, columns, "
                                   "data, unit, chunk_set FROM datasets WHERE id = ?1"));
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
      ReadArray(q, 3, 4, 5, 6, 8, *db_, "dataset " + dataset_id, &d.columns, &d.rows, &d.data));
  return d;
}

Result<std::vector<Dataset>> SqliteStore::SqlListDatasets() {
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
        ReadArray(q, 4, 5, 6, -1, -1, *db_, "dataset " + d.id, &d.columns, &d.rows, nullptr));
    out.push_back(std::move(d));
  }
  return out;
}

Status SqliteStore::SqlImportJob(const JobRecord& j, const JobOutcome& r) {
  ST_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*db_));
  {
    ST_ASSIGN_OR_RETURN(
        Query q,
        db_->Prepare("INSERT INTO jobs (id, type, name, status, error, attempt, max_attempts, "
                     "completed_attempt, lease_owner, lease_deadline, progress_json, parent_id, "
                     "cancel_requested, created_at, started_at, finished_at, error_code) "
                     "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, "
                     "?16, ?17)"));
    q.Bind(1, j.id)
        .Bind(2, j.type)
        .Bind(3, j.name)
        .Bind(4, j.status)
        .Bind(5, j.error)
        .Bind(6, j.attempt)
        .Bind(7, j.max_attempts)
        .Bind(8, IsTerminalJobStatus(j.status) ? j.attempt : 0)
        .Bind(9, j.lease_owner)
        .Bind(10, j.lease_deadline)
        .Bind(11, j.progress_json)
        .Bind(13, j.cancel_requested ? 1 : 0)
        .Bind(14, j.created_at)
        .Bind(15, j.started_at)
        .Bind(16, j.finished_at)
        .Bind(17, j.error_code);
    if (j.parent_id.empty())
      q.BindNull(12);
    else
      q.Bind(12, j.parent_id);
    Status st = q.Run();
    if (st.code() == StatusCode::kFailedPrecondition)
      return Status(st.code(), "job " + j.id + " exists already, or its parent does not (" +
                                   st.message() + ")");
    JL_RETURN_IF_ERROR(st);
  }
  {
    ST_ASSIGN_OR_RETURN(Query d, db_->Prepare("INSERT INTO job_documents (job_id, spec_json, "
                                              "result_json, digest_json) VALUES (?1, ?2, ?3, ?4)"));
    JL_RETURN_IF_ERROR(
        d.Bind(1, j.id).Bind(2, j.spec_json).Bind(3, j.result_json).Bind(4, j.digest_json).Run());
  }
  {
    ST_ASSIGN_OR_RETURN(Query refs, db_->Prepare(internal::JobRefsInsertSql()));
    JL_RETURN_IF_ERROR(refs.Bind(1, j.id).Bind(2, j.spec_json).Run());
  }
  if (IsTerminalJobStatus(j.status)) {
    JL_RETURN_IF_ERROR(InsertOutcomeRows(j.id, r, j.finished_at));
    for (const Artifact& a : r.artifacts)
      JL_RETURN_IF_ERROR(UpsertArtifact(j.id, a, j.finished_at));
  }
  return txn.Commit();
}

Status SqliteStore::InsertDataset(const Dataset& d) {
  const Float64Bytes bytes(d.data);
  const bool chunked = bytes.size > kInlineBytes;
  int64_t chunk_set = 0;
  if (chunked) {
    ST_ASSIGN_OR_RETURN(chunk_set, WriteChunks(*db_, bytes.data, bytes.size));
  }
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("INSERT INTO datasets (id, name, dt, created_at, "
                                            "n_columns, n_rows, columns, data, unit, chunk_set) "
                                            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)"));
  if (chunked) {
    q.Bind(10, chunk_set);
  } else {
    q.BindNull(10);
  }
  q.Bind(1, d.id)
      .Bind(2, d.name)
      .Bind(3, d.dt)
      .Bind(4, d.created_at)
      .Bind(5, static_cast<int64_t>(d.columns.size()))
      .Bind(6, d.rows)
      .Bind(7, internal::EncodeColumns(d.columns))
      .BindBlobStatic(8, bytes.data, chunked ? 0 : bytes.size)
      .Bind(9, d.unit);
  return q.Run();
}

Result<int> SqliteStore::SqlSchemaVersion() {
  return internal::CurrentSchemaVersion(*db_);
}

Result<std::string> SqliteStore::SqlIntegrityCheck() {
  ST_ASSIGN_OR_RETURN(Query q, db_->Prepare("PRAGMA integrity_check"));
  std::string out;
  for (;;) {
    ST_ASSIGN_OR_RETURN(const bool row, q.Step());
    if (!row) break;
    if (!out.empty()) out += '\n';
    out += q.Text(0);
  }
  return out;
}

}  // namespace jointlab::storage::internal
