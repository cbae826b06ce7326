// The PostgreSQL Store (pg_store_impl.h): a job's results, datasets, copies, deletion and
// maintenance.
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <set>

#include "pg_store_impl.h"

namespace jointlab::storage::pg {

Result<Trajectory> PgStore::SqlGetTrajectory(const std::string& job_id, const std::string& name) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT dt, n_columns, n_rows, columns, data FROM "
                                      "trajectories WHERE job_id = $1 AND name = $2",
                                      {P(job_id), P(name)}));
  if (r.Rows() == 0) return MissingPart(job_id, "trajectory '" + name + "'");
  Trajectory t;
  t.job_id = job_id;
  t.name = name;
  t.dt = r.Real(0, 0);
  JL_RETURN_IF_ERROR(ReadArray(r, 0, 1, 2, 3, 4, "trajectory '" + name + "' of job " + job_id,
                               &t.columns, &t.rows, &t.data));
  return t;
}

Result<std::vector<double>> PgStore::SqlReadTrajectoryColumn(const std::string& job_id,
                                                             const std::string& name, int column,
                                                             int64_t first_row, int64_t count) {
  PG_ASSIGN_OR_RETURN(Res h, c_->Exec("SELECT n_columns, n_rows, octet_length(data) FROM "
                                      "trajectories WHERE job_id = $1 AND name = $2",
                                      {P(job_id), P(name)}));
  if (h.Rows() == 0) return MissingPart(job_id, "trajectory '" + name + "'");
  const int64_t cols = h.Int(0, 0), rows = h.Int(0, 1), bytes = h.Int(0, 2);
  int64_t n = 0;
  JL_RETURN_IF_ERROR(internal::CheckTrajectorySlice("trajectory '" + name + "' of job " + job_id,
                                                    cols, rows, bytes, column, first_row, count,
                                                    n));
  if (n == 0) return std::vector<double>{};
  // substring of a bytea: only these bytes cross the connection.
  PG_ASSIGN_OR_RETURN(
      Res r, c_->Exec("SELECT substring(data FROM $3 FOR $4) FROM trajectories WHERE "
                      "job_id = $1 AND name = $2",
                      {P(job_id), P(name), P((column * rows + first_row) * 8 + 1), P(n * 8)}));
  if (r.Rows() == 0) return MissingPart(job_id, "trajectory '" + name + "'");
  const std::vector<uint8_t> b = r.Blob(0, 0);
  return internal::DecodeFloat64(b.data(), b.size(), n,
                                 "trajectory '" + name + "' of job " + job_id);
}

Result<std::vector<Trajectory>> PgStore::SqlListTrajectories(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT name, dt, n_columns, n_rows, columns FROM "
                                      "trajectories WHERE job_id = $1 ORDER BY name",
                                      {P(job_id)}));
  std::vector<Trajectory> out;
  for (int i = 0; i < r.Rows(); ++i) {
    Trajectory t;
    t.job_id = job_id;
    t.name = r.Text(i, 0);
    t.dt = r.Real(i, 1);
    JL_RETURN_IF_ERROR(ReadArray(r, i, 2, 3, 4, -1, "trajectory '" + t.name + "' of job " + job_id,
                                 &t.columns, &t.rows, nullptr));
    out.push_back(std::move(t));
  }
  return out;
}

Result<Model> PgStore::SqlGetModel(const std::string& model_id) {
  PG_ASSIGN_OR_RETURN(
      Res r, c_->Exec("SELECT " MODEL_COLUMNS " FROM models WHERE id = $1", {P(model_id)}));
  if (r.Rows() == 0) return NotFound("model " + model_id);
  return ReadModel(r, 0);
}

Result<std::vector<Model>> PgStore::SqlListModels(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT " MODEL_COLUMNS " FROM models WHERE job_id = $1 "
                                      "ORDER BY created_at, id",
                                      {P(job_id)}));
  std::vector<Model> out;
  for (int i = 0; i < r.Rows(); ++i) {
    PG_ASSIGN_OR_RETURN(Model m, ReadModel(r, i));
    out.push_back(std::move(m));
  }
  return out;
}

Result<std::map<std::string, double>> PgStore::SqlGetMetrics(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  PG_ASSIGN_OR_RETURN(Res r,
                      c_->Exec("SELECT name, value FROM metrics WHERE job_id = $1", {P(job_id)}));
  std::map<std::string, double> out;
  for (int i = 0; i < r.Rows(); ++i)
    out[r.Text(i, 0)] = r.IsNull(i, 1) ? std::numeric_limits<double>::quiet_NaN() : r.Real(i, 1);
  return out;
}

Result<Artifact> PgStore::SqlGetArtifact(const std::string& job_id, const std::string& name) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT content_type, size_bytes, bytes FROM artifacts "
                                      "WHERE job_id = $1 AND name = $2",
                                      {P(job_id), P(name)}));
  if (r.Rows() == 0) return MissingPart(job_id, "artifact '" + name + "'");
  Artifact a;
  a.job_id = job_id;
  a.name = name;
  a.content_type = r.Text(0, 0);
  a.bytes = r.Blob(0, 2);
  if (r.Int(0, 1) < 0 || static_cast<uint64_t>(r.Int(0, 1)) != a.bytes.size())
    return Status(StatusCode::kInternal, "artifact '" + name + "' of job " + job_id +
                                             ": stored size does not match its bytes");
  return a;
}

Result<std::vector<ArtifactInfo>> PgStore::SqlListArtifacts(const std::string& job_id) {
  JL_RETURN_IF_ERROR(RequireJob(job_id));
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT name, content_type, size_bytes FROM artifacts "
                                      "WHERE job_id = $1 ORDER BY name",
                                      {P(job_id)}));
  std::vector<ArtifactInfo> out;
  for (int i = 0; i < r.Rows(); ++i)
    out.push_back(ArtifactInfo{job_id, r.Text(i, 0), r.Text(i, 1), r.Int(i, 2)});
  return out;
}

Status PgStore::InsertDataset(const Dataset& d) {
  const internal::Float64Bytes bytes(d.data);
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("INSERT INTO datasets (id, name, dt, created_at, "
                                      "n_columns, n_rows, columns, data, unit) VALUES ($1, "
                                      "$2, $3, $4, $5, $6, $7, $8, $9)",
                                      {P(d.id), P(d.name), P(d.dt), P(d.created_at),
                                       P(static_cast<int64_t>(d.columns.size())), P(d.rows),
                                       P(internal::EncodeColumns(d.columns)),
                                       Bytes(bytes.data, bytes.size), P(d.unit)}));
  (void)r;
  return Status::Ok();
}

Result<Dataset> PgStore::SqlGetDataset(const std::string& dataset_id) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT name, dt, created_at, n_columns, n_rows, "
                                      "columns, data, unit FROM datasets WHERE id = $1",
                                      {P(dataset_id)}));
  if (r.Rows() == 0) return NotFound("dataset " + dataset_id);
  Dataset d;
  d.id = dataset_id;
  d.name = r.Text(0, 0);
  d.dt = r.Real(0, 1);
  d.created_at = r.Real(0, 2);
  d.unit = r.Text(0, 7);
  JL_RETURN_IF_ERROR(
      ReadArray(r, 0, 3, 4, 5, 6, "dataset " + dataset_id, &d.columns, &d.rows, &d.data));
  return d;
}

Result<std::vector<Dataset>> PgStore::SqlListDatasets() {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT id, name, dt, created_at, n_columns, n_rows, "
                                      "columns, unit FROM datasets ORDER BY created_at DESC, "
                                      "id DESC"));
  std::vector<Dataset> out;
  for (int i = 0; i < r.Rows(); ++i) {
    Dataset d;
    d.id = r.Text(i, 0);
    d.name = r.Text(i, 1);
    d.dt = r.Real(i, 2);
    d.created_at = r.Real(i, 3);
    d.unit = r.Text(i, 7);
    JL_RETURN_IF_ERROR(
        ReadArray(r, i, 4, 5, 6, -1, "dataset " + d.id, &d.columns, &d.rows, nullptr));
    out.push_back(std::move(d));
  }
  return out;
}

Status PgStore::SqlImportJob(const JobRecord& j, const JobOutcome& r) {
  const bool finished = IsTerminalJobStatus(j.status);
  PG_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*c_));
  auto ins = c_->Exec(
      "INSERT INTO jobs (id, type, name, status, error, attempt, max_attempts, "
      "completed_attempt, lease_owner, lease_deadline, progress_json, parent_id, "
      "cancel_requested, created_at, started_at, finished_at, error_code) VALUES ($1, $2, "
      "$3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17)",
      {P(j.id), P(j.type), P(j.name), P(j.status), P(j.error), P(j.attempt), P(j.max_attempts),
       P(finished ? j.attempt : 0), P(j.lease_owner), P(j.lease_deadline), P(j.progress_json),
       j.parent_id.empty() ? Null() : P(j.parent_id), Param{j.cancel_requested ? "true" : "false"},
       P(j.created_at), P(j.started_at), P(j.finished_at), P(j.error_code)});
  if (!ins.ok() && ins.status().code() == StatusCode::kFailedPrecondition)
    return Status(
        StatusCode::kFailedPrecondition,
        "job " + j.id + " exists already, or its parent does not (" + ins.status().message() + ")");
  if (!ins.ok()) return ins.status();
  PG_ASSIGN_OR_RETURN(Res d,
                      c_->Exec("INSERT INTO job_documents (job_id, spec_json, "
                               "result_json, digest_json) VALUES ($1, $2, $3, $4)",
                               {P(j.id), P(j.spec_json), P(j.result_json), P(j.digest_json)}));
  (void)d;
  JL_RETURN_IF_ERROR(InsertRefs(j.id, j.spec_json));
  if (finished) {
    JL_RETURN_IF_ERROR(InsertOutcomeRows(j.id, r, j.finished_at));
    for (const Artifact& a : r.artifacts)
      JL_RETURN_IF_ERROR(UpsertArtifact(j.id, a, j.finished_at));
  }
  if (j.status == kStatusQueued) JL_RETURN_IF_ERROR(NotifyQueued());
  return txn.Commit();
}

Result<int> PgStore::SqlSchemaVersion() {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT coalesce(max(version), 0) FROM schema_migrations"));
  return static_cast<int>(r.Int(0, 0));
}

// PostgreSQL checks its own pages; this checks what the store promises about its rows.
Result<std::string> PgStore::SqlIntegrityCheck() {
  std::string out;
  const auto check = [&](const char* sql, const char* what) -> Status {
    PG_ASSIGN_OR_RETURN(Res r, c_->Exec(sql));
    if (r.Int(0, 0) > 0) {
      if (!out.empty()) out += '\n';
      out += std::to_string(r.Int(0, 0)) + " " + what;
    }
    return Status::Ok();
  };
  JL_RETURN_IF_ERROR(
      check("SELECT count(*) FROM jobs j WHERE NOT EXISTS (SELECT 1 FROM "
            "job_documents d WHERE d.job_id = j.id)",
            "jobs without their documents"));
  JL_RETURN_IF_ERROR(
      check("SELECT count(*) FROM trajectories WHERE length(data) <> "
            "8 * n_columns * n_rows",
            "trajectories whose data does not match their shape"));
  JL_RETURN_IF_ERROR(
      check("SELECT count(*) FROM datasets WHERE length(data) <> "
            "8 * n_columns * n_rows",
            "datasets whose data does not match their shape"));
  JL_RETURN_IF_ERROR(check("SELECT count(*) FROM models WHERE length(weights) <> 8 * n_weights",
                           "models whose weights do not match their count"));
  JL_RETURN_IF_ERROR(check("SELECT count(*) FROM artifacts WHERE length(bytes) <> size_bytes",
                           "artifacts whose bytes do not match their size"));
  return out.empty() ? std::string("ok") : out;
}

// The metrics, trajectories and models of an outcome (inside the caller's transaction).
Status PgStore::InsertOutcomeRows(const std::string& job_id, const JobOutcome& o, double now) {
  if (!o.metrics.empty()) {  // one statement for them all: names and values as two arrays
    std::vector<std::string> names;
    std::vector<double> values;
    for (const auto& [name, value] : o.metrics) {
      names.push_back(name);
      values.push_back(value);
    }
    PG_ASSIGN_OR_RETURN(
        Res r, c_->Exec("INSERT INTO metrics (job_id, name, value) SELECT $1, n, v FROM "
                        "unnest($2::text[], $3::double precision[]) AS m(n, v) ON CONFLICT "
                        "(job_id, name) DO UPDATE SET value = excluded.value",
                        {P(job_id), P(TextArrayOf(names)), P(RealArray(values))}));
    (void)r;
  }
  for (const Trajectory& t : o.trajectories) JL_RETURN_IF_ERROR(InsertTrajectory(job_id, t));
  return InsertModels(job_id, o.models, now);
}

Result<Model> PgStore::ReadModel(const Res& r, int i) {
  Model m;
  m.id = r.Text(i, 0);
  m.job_id = r.Text(i, 1);
  m.kind = r.Text(i, 2);
  m.structure_json = r.Text(i, 3);
  m.scaling_json = r.Text(i, 4);
  m.created_at = r.Real(i, 5);
  const std::vector<uint8_t> blob = r.Blob(i, 7);
  auto w = internal::DecodeFloat64(blob.data(), blob.size(), r.Int(i, 6), "model " + m.id);
  if (!w.ok()) return w.status();
  m.weights = std::move(*w);
  return m;
}

Result<std::vector<std::string>> PgStore::ReferrerIds(const std::string& id) {
  PG_ASSIGN_OR_RETURN(
      Res r, c_->Exec("SELECT j.id FROM jobs j WHERE j.id <> $1 AND j.id IN ("
                      "SELECT id FROM jobs WHERE parent_id = $1 "
                      "UNION SELECT job_id FROM job_refs WHERE ref_id = $1 "
                      "UNION SELECT r.job_id FROM job_refs r JOIN models m ON r.ref_id = m.id "
                      "WHERE m.job_id = $1) ORDER BY j.created_at, j.id",
                      {P(id)}));
  std::vector<std::string> out;
  for (int i = 0; i < r.Rows(); ++i) out.push_back(r.Text(i, 0));
  return out;
}

Result<bool> PgStore::LockDataset(const std::string& id) {
  PG_ASSIGN_OR_RETURN(Res e, c_->Exec("SELECT 1 FROM datasets WHERE id = $1 FOR UPDATE", {P(id)}));
  return e.Rows() > 0;
}

Result<std::string> PgStore::LockJobStatus(const std::string& id) {
  PG_ASSIGN_OR_RETURN(Res s, c_->Exec("SELECT status FROM jobs WHERE id = $1 FOR UPDATE", {P(id)}));
  return s.Rows() > 0 ? s.Text(0, 0) : std::string();
}

Result<std::pair<std::string, std::string>> PgStore::ParentOf(const std::string& id) {
  PG_ASSIGN_OR_RETURN(Res parent, c_->Exec("SELECT p.id, p.status FROM jobs c JOIN jobs p ON "
                                           "p.id = c.parent_id WHERE c.id = $1",
                                           {P(id)}));
  if (parent.Rows() == 0) return std::pair<std::string, std::string>{};
  return std::pair<std::string, std::string>{parent.Text(0, 0), parent.Text(0, 1)};
}

Status PgStore::DeleteRows(Deletion& d) {
  JL_RETURN_IF_ERROR(c_->ExecScript("SET CONSTRAINTS ALL DEFERRED"));
  for (const std::string& id : d.jobs) {
    PG_ASSIGN_OR_RETURN(Res r, c_->Exec("DELETE FROM jobs WHERE id = $1", {P(id)}));
    (void)r;
  }
  for (const std::string& id : d.datasets) {
    PG_ASSIGN_OR_RETURN(Res r, c_->Exec("DELETE FROM datasets WHERE id = $1", {P(id)}));
    (void)r;
  }
  d.freed_bytes = 0;  // rows are free for reuse; VACUUM gives the space back
  return Status::Ok();
}

Status PgStore::AfterDeletion(Deletion&) {
  return Status::Ok();
}

}  // namespace jointlab::storage::pg
