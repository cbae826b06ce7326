// The PostgreSQL Store (pg_store.h): one libpq connection, parameters always bound (never
// spliced), text results (bytea as hex), every change of more than one row in one transaction.
// The rules are those of the SQLite store (sqlite_store.cpp); where the databases differ:
//   claims    FOR UPDATE SKIP LOCKED on the oldest queued row (concurrent claims skip each
//             other's row instead of waiting for it or taking it twice);
//   locking   a finishing, cancelled or requeued job's row is locked (FOR UPDATE) before its
//             state is judged, as SQLite's one writer did implicitly;
//   ids       an id clash is INSERT ... ON CONFLICT DO NOTHING and a new draw (a failed
//             statement would end the transaction);
//   NaN       metrics keep NaN (float8 has it; SQLite stored NULL);
//   space     a deletion frees rows for reuse; giving disk space back is VACUUM's (freed_bytes
//             is 0).
// This file: opening and the job life cycle; pg_results.cpp: results, datasets, copies,
// deletion and maintenance (the class: pg_store_impl.h).
#include "jointlab/storage/pg_store.h"

#include <libpq-fe.h>
#include <poll.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>

#include <nlohmann/json.hpp>

#include "job_query.h"
#include "pg_schema.h"
#include "pg_store_impl.h"

namespace jointlab::storage {

Status PostgresOptions::Validate() const {
  if (connect_timeout_s < 1 || connect_timeout_s > 600)
    return Status::Invalid("connect_timeout_s", "must be within 1..600");
  if (lock_timeout_ms < 1 || lock_timeout_ms > 3600000)
    return Status::Invalid("lock_timeout_ms", "must be within 1..3600000");
  return Status::Ok();
}

bool IsPostgresUrl(const std::string& location) {
  return location.rfind("postgresql://", 0) == 0 || location.rfind("postgres://", 0) == 0;
}

Status CheckNoPassword(const std::string& location, const std::string& field) {
  if (!IsPostgresUrl(location)) return Status::Ok();
  const size_t start = location.find("://") + 3;
  const size_t end = location.find_first_of("/?", start);
  const std::string authority =
      location.substr(start, end == std::string::npos ? std::string::npos : end - start);
  const size_t at = authority.rfind('@');
  const bool in_user =
      at != std::string::npos && authority.substr(0, at).find(':') != std::string::npos;
  const bool in_query = location.find("password=") != std::string::npos;
  if (in_user || in_query)
    return Status::Invalid(field,
                           "carries a password; put it in PGPASSFILE, ~/.pgpass or "
                           "PGPASSWORD instead (a command line is visible to every user "
                           "of the machine)");
  return Status::Ok();
}

namespace pg {

namespace {

// Every string value of a JSON document (the ids a spec may name).
void Strings(const nlohmann::json& v, std::set<std::string>& out) {
  if (v.is_string()) {
    out.insert(v.get<std::string>());
  } else if (v.is_structured()) {
    for (const auto& e : v) Strings(e, out);
  }
}

// Trajectories up to this size in all go inside a completion's one statement; larger ones are
// inserted one by one (a bytea value is limited to 1 GiB).
constexpr size_t kInlineTrajectoryBytes = size_t{256} << 20;

}  // namespace

Result<JobPage> PgStore::SqlListJobs(const JobFilter& f) {
  // Fixed fragments with every value bound (job_query.cpp).
  PG_ASSIGN_OR_RETURN(
      internal::JobQuery jq,
      internal::BuildJobQuery(f, internal::SqlDialect::kPostgres,
                              f.documents ? JOB_COLUMNS : JOB_LIST_COLUMNS, JOB_FROM));
  std::vector<Param> ps;
  ps.reserve(jq.values.size());
  for (const internal::SqlValue& v : jq.values) {
    switch (v.kind) {
      case internal::SqlValue::Kind::kText:
        ps.push_back(P(v.text));
        break;
      case internal::SqlValue::Kind::kReal:
        ps.push_back(P(v.real));
        break;
      case internal::SqlValue::Kind::kInt:
        ps.push_back(P(v.integer));
        break;
    }
  }
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec(jq.sql, ps));
  JobPage page;
  for (int i = 0; i < r.Rows(); ++i) {
    if (static_cast<int>(page.jobs.size()) == f.limit) {
      const int prev = i - 1;
      const bool has = jq.sorted_by_metric && !r.IsNull(prev, kJobColumnCount);
      page.next_cursor = internal::NextJobCursor(f, page.jobs.back(), has,
                                                 has ? r.Real(prev, kJobColumnCount) : 0.0);
      break;
    }
    PG_ASSIGN_OR_RETURN(JobRecord rec, ReadJob(r, i));
    page.jobs.push_back(std::move(rec));
  }
  return page;
}

Result<std::optional<JobRecord>> PgStore::SqlClaimNextJob(const std::string& worker_id,
                                                          double lease_seconds, double now,
                                                          const ClaimScope& scope) {
  std::vector<Param> ps = {P(worker_id), P(now + lease_seconds), P(now)};
  std::string where = "status = 'queued'";
  if (!scope.only_types.empty()) {
    ps.push_back(P(TextArray({scope.only_types.begin(), scope.only_types.end()})));
    where += " AND type = ANY ($" + std::to_string(ps.size()) + "::text[])";
  }
  if (!scope.except_types.empty()) {
    ps.push_back(P(TextArray({scope.except_types.begin(), scope.except_types.end()})));
    where += " AND NOT (type = ANY ($" + std::to_string(ps.size()) + "::text[]))";
  }
  // One statement, its own transaction: the row is locked, claimed, committed and read
  // back with its documents at once (RETURNING gives the row as this claim made it).
  // Fair share: the oldest queued job, unless it is a study's child while that study already
  // runs one and a job of no study waits: then that job (both candidates locked, SKIP LOCKED:
  // concurrent claims never wait for each other, nor take the same row).
  PG_ASSIGN_OR_RETURN(
      Res r,
      c_->Exec("WITH oldest AS (SELECT id, parent_id FROM jobs WHERE " + where +
                   " ORDER BY created_at, id LIMIT 1 FOR UPDATE SKIP LOCKED), "
                   "top AS (SELECT id FROM jobs WHERE " +
                   where +
                   " AND parent_id IS NULL ORDER BY created_at, id LIMIT 1 FOR UPDATE SKIP "
                   "LOCKED), "
                   "pick AS (SELECT CASE WHEN o.parent_id IS NOT NULL AND EXISTS (SELECT 1 "
                   "FROM jobs x WHERE x.parent_id = o.parent_id AND x.status = 'running') AND "
                   "EXISTS (SELECT 1 FROM top) THEN (SELECT id FROM top) ELSE o.id END AS id "
                   "FROM oldest o), "
                   "c AS (UPDATE jobs SET status = 'running', attempt = attempt + 1, "
                   "lease_owner = $1, lease_deadline = $2, started_at = $3, "
                   "progress_json = '', finished_at = 0 WHERE id = (SELECT id FROM pick) "
                   "RETURNING *) SELECT " JOB_COLUMNS
                   " FROM c JOIN job_documents d ON d.job_id = c.id",
               ps));
  if (r.Rows() == 0) return std::optional<JobRecord>();
  PG_ASSIGN_OR_RETURN(JobRecord rec, ReadJob(r, 0));
  return std::optional<JobRecord>(std::move(rec));
}

Status PgStore::SqlRenewLease(const std::string& job_id, int attempt, const std::string& worker_id,
                              double new_deadline) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("UPDATE jobs SET lease_deadline = $4 WHERE id = $1 AND "
                                      "status = 'running' AND attempt = $2 AND "
                                      "lease_owner = $3",
                                      {P(job_id), P(attempt), P(worker_id), P(new_deadline)}));
  if (r.Affected() == 0) return NotRunningAs(job_id, attempt, &worker_id);
  return Status::Ok();
}

Result<bool> PgStore::SqlUpdateProgress(const std::string& job_id, int attempt,
                                        const std::string& progress_json) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("UPDATE jobs SET progress_json = $3 WHERE id = $1 AND "
                                      "status = 'running' AND attempt = $2 "
                                      "RETURNING cancel_requested",
                                      {P(job_id), P(attempt), P(progress_json)}));
  if (r.Rows() == 0) return NotRunningAs(job_id, attempt, nullptr);
  return r.Bool(0, 0);
}

Status PgStore::SqlCompleteJob(const std::string& job_id, int attempt, const JobOutcome& o) {
  JL_RETURN_IF_ERROR(ValidateOutcome(job_id, o));
  const double now = Now();
  const std::string code =
      o.status == kStatusSucceeded ? std::string()
      : !o.error_code.empty()
          ? o.error_code
          : std::string(o.status == kStatusCancelled ? "cancelled" : "internal");
  // The state, the document, the metrics and the trajectories go in one statement, judged
  // by the update of the row itself: it ends only the attempt that runs, and writes nothing
  // otherwise. Alone it is its own transaction (a short job's whole completion is one
  // round trip and one commit); models and plots follow it in a transaction of their own.
  size_t trajectory_bytes = 0;
  for (const Trajectory& t : o.trajectories) trajectory_bytes += t.data.size() * sizeof(double);
  const bool inline_trajectories = trajectory_bytes <= kInlineTrajectoryBytes;
  const bool alone = inline_trajectories && o.models.empty() && o.artifacts.empty();
  std::optional<Txn> txn;
  if (!alone) {
    PG_ASSIGN_OR_RETURN(Txn t, Txn::Begin(*c_));
    txn.emplace(std::move(t));
  }
  std::vector<std::string> metric_names;
  std::vector<double> metric_values;
  for (const auto& [name, value] : o.metrics) {
    metric_names.push_back(name);
    metric_values.push_back(value);
  }
  std::vector<std::string> names, columns;
  std::vector<double> dts;
  std::vector<int64_t> n_columns, n_rows, offsets, lengths;
  std::vector<uint8_t> data;
  if (inline_trajectories) {
    data.reserve(trajectory_bytes);
    for (const Trajectory& t : o.trajectories) {
      const internal::Float64Bytes bytes(t.data);
      names.push_back(t.name);
      columns.push_back(internal::EncodeColumns(t.columns));
      dts.push_back(t.dt);
      n_columns.push_back(static_cast<int64_t>(t.columns.size()));
      n_rows.push_back(t.rows);
      offsets.push_back(static_cast<int64_t>(data.size()));
      lengths.push_back(static_cast<int64_t>(bytes.size));
      const auto* b = static_cast<const uint8_t*>(bytes.data);
      data.insert(data.end(), b, b + bytes.size);
    }
  }
  PG_ASSIGN_OR_RETURN(
      Res u,
      c_->Exec(
          "WITH u AS (UPDATE jobs SET status = $2, error = $4, error_code = $3, "
          "finished_at = $5, completed_attempt = $6, lease_deadline = 0 "
          "WHERE id = $1 AND status = 'running' AND attempt = $6 RETURNING id), "
          "d AS (UPDATE job_documents SET result_json = $7 WHERE job_id IN "
          "(SELECT id FROM u)), "
          "m AS (INSERT INTO metrics (job_id, name, value) SELECT u.id, n, v FROM u, "
          "unnest($8::text[], $9::double precision[]) AS m(n, v) ON CONFLICT "
          "(job_id, name) DO UPDATE SET value = excluded.value), "
          "t AS (INSERT INTO trajectories (job_id, name, dt, n_columns, n_rows, "
          "columns, data) SELECT u.id, n, dt, nc, nr, cols, "
          "substring($16::bytea FROM (o + 1)::int FOR l::int) FROM u, unnest($10::text[], "
          "$11::double precision[], $12::int8[], $13::int8[], $14::text[], "
          "$15::int8[], $17::int8[]) AS t(n, dt, nc, nr, cols, o, l)) "
          "SELECT 1 FROM u",
          {P(job_id), P(o.status), P(code), P(o.error), P(now), P(attempt), P(o.result_json),
           P(TextArrayOf(metric_names)), P(RealArray(metric_values)), P(TextArrayOf(names)),
           P(RealArray(dts)), P(IntArray(n_columns)), P(IntArray(n_rows)), P(TextArrayOf(columns)),
           P(IntArray(offsets)), Bytes(data.data(), data.size()), P(IntArray(lengths))}));
  if (u.Rows() == 0) {  // not running as this attempt: say what it is instead
    PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT status, attempt, completed_attempt FROM jobs "
                                        "WHERE id = $1",
                                        {P(job_id)}));
    if (r.Rows() == 0) return NotFound("job " + job_id);
    const std::string status = r.Text(0, 0);
    const int64_t current = r.Int(0, 1), completed = r.Int(0, 2);
    if (IsTerminalJobStatus(status) && completed == attempt && status == o.status)
      return Status::Ok();  // this attempt was completed already: the first write stands
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job_id + " is " + status + " at attempt " + std::to_string(current) +
                      ", not running as attempt " + std::to_string(attempt) +
                      "; the outcome was not stored");
  }
  if (alone) return Status::Ok();
  if (!inline_trajectories)
    for (const Trajectory& t : o.trajectories) JL_RETURN_IF_ERROR(InsertTrajectory(job_id, t));
  JL_RETURN_IF_ERROR(InsertModels(job_id, o.models, now));
  for (const Artifact& a : o.artifacts) JL_RETURN_IF_ERROR(UpsertArtifact(job_id, a, now));
  return txn->Commit();
}

Result<JobRecord> PgStore::SqlRequestCancel(const std::string& job_id) {
  const double now = Now();
  PG_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*c_));
  PG_ASSIGN_OR_RETURN(Res lock,
                      c_->Exec("SELECT status FROM jobs WHERE id = $1 FOR UPDATE", {P(job_id)}));
  if (lock.Rows() == 0) return NotFound("job " + job_id);
  const std::string status = lock.Text(0, 0);
  if (status == kStatusQueued) {
    PG_ASSIGN_OR_RETURN(Res r, c_->Exec("UPDATE jobs SET status = 'cancelled', "
                                        "cancel_requested = true, finished_at = $2, error = "
                                        "'cancelled before it started', error_code = "
                                        "'cancelled' WHERE id = $1",
                                        {P(job_id), P(now)}));
    (void)r;
  } else if (status == kStatusRunning) {
    PG_ASSIGN_OR_RETURN(
        Res r, c_->Exec("UPDATE jobs SET cancel_requested = true WHERE id = $1", {P(job_id)}));
    (void)r;
  } else {
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job_id + " has finished (" + status + "); it cannot be cancelled");
  }
  PG_ASSIGN_OR_RETURN(JobRecord job, LoadJob(job_id));
  JL_RETURN_IF_ERROR(txn.Commit());
  return job;
}

Result<std::vector<Lease>> PgStore::SqlRunningLeases() {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT id, attempt, lease_owner, lease_deadline FROM "
                                      "jobs WHERE status = 'running' ORDER BY created_at, id"));
  std::vector<Lease> out;
  for (int i = 0; i < r.Rows(); ++i)
    out.push_back(Lease{r.Text(i, 0), static_cast<int>(r.Int(i, 1)), r.Text(i, 2), r.Real(i, 3)});
  return out;
}

Status PgStore::SqlReleaseJob(const std::string& job_id, int attempt, const std::string& worker_id,
                              const std::string& note) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("UPDATE jobs SET status = 'queued', attempt = attempt - 1, "
                                      "error = $4, lease_deadline = 0, lease_owner = '', "
                                      "started_at = 0, progress_json = '' WHERE id = $1 AND "
                                      "status = 'running' AND attempt = $2 AND "
                                      "lease_owner = $3",
                                      {P(job_id), P(attempt), P(worker_id), P(note)}));
  if (r.Affected() == 0) return NotRunningAs(job_id, attempt, &worker_id);
  return NotifyQueued();
}

Result<std::map<std::string, int64_t>> PgStore::SqlCountJobsByStatus() {
  std::map<std::string, int64_t> out = internal::ZeroStatusCounts();
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT status, count(*) FROM jobs GROUP BY status"));
  for (int i = 0; i < r.Rows(); ++i) out[r.Text(i, 0)] = r.Int(i, 1);
  return out;
}

Result<int64_t> PgStore::SqlQueueDepth() {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT count(*) FROM jobs WHERE status = 'queued'"));
  return r.Int(0, 0);
}

Result<JobStatistics> PgStore::SqlJobStats(const std::vector<double>& bounds) {
  JobStatistics out;
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT status, type, count(*) FROM jobs GROUP BY "
                                      "status, type"));
  for (int i = 0; i < r.Rows(); ++i) out.by_status_type[{r.Text(i, 0), r.Text(i, 1)}] = r.Int(i, 2);
  PG_ASSIGN_OR_RETURN(Res d, c_->Exec("SELECT type, finished_at - started_at FROM jobs WHERE "
                                      "finished_at > 0 AND started_at > 0"));
  for (int i = 0; i < d.Rows(); ++i) {
    JobStatistics::Durations& h = out.durations_by_type[d.Text(i, 0)];
    if (h.le.empty()) h.le.assign(bounds.size(), 0);
    const double s = std::max(0.0, d.Real(i, 1));
    for (size_t k = 0; k < bounds.size(); ++k)
      if (s <= bounds[k]) ++h.le[k];
    ++h.count;
    h.sum_seconds += s;
  }
  return out;
}

Result<bool> PgStore::WaitForQueued(double timeout_seconds) {
  return Guard<Result<bool>>([&]() -> Result<bool> {
    if (!std::isfinite(timeout_seconds) || timeout_seconds < 0)
      return Status::Invalid("timeout_seconds", "must be finite and >= 0");
    // A new session (after a reconnect) listens again, and says "maybe": what was notified
    // while no session listened is lost, and a caller that looks finds nothing at worst.
    auto listen = [&]() -> Result<bool> {
      JL_RETURN_IF_ERROR(c_->EnsureConnected());
      if (listening_ && listen_generation_ == c_->Generation()) return false;
      const bool again = listening_;
      JL_RETURN_IF_ERROR(c_->ExecScript("LISTEN jointlab_queued"));
      listening_ = true;
      listen_generation_ = c_->Generation();
      return again;
    };
    PG_ASSIGN_OR_RETURN(const bool relistened, listen());
    if (relistened) return true;
    const auto until =
        std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_seconds);
    for (;;) {
      if (PQconsumeInput(c_->raw()) == 0 || PQstatus(c_->raw()) != CONNECTION_OK ||
          PQsocket(c_->raw()) < 0) {
        // The session ended under us (a restart, a killed backend): a new one listens.
        PG_ASSIGN_OR_RETURN(const bool again, listen());
        (void)again;
        return true;
      }
      bool any = false;
      while (PGnotify* n = PQnotifies(c_->raw())) {
        any = true;
        PQfreemem(n);
      }
      if (any) return true;
      const double left =
          std::chrono::duration<double>(until - std::chrono::steady_clock::now()).count();
      if (left <= 0) return false;
      pollfd p = {PQsocket(c_->raw()), POLLIN, 0};
      const int rc = ::poll(&p, 1, static_cast<int>(std::ceil(left * 1000)));
      if (rc < 0 && errno != EINTR)
        return Status(StatusCode::kUnavailable, "poll on the PostgreSQL socket failed");
    }
  });
}

// A job became claimable: wakes the listeners (WaitForQueued) when the transaction commits.
Status PgStore::NotifyQueued() {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT pg_notify('jointlab_queued', '')"));
  (void)r;
  return Status::Ok();
}

Result<JobRecord> PgStore::LoadJob(const std::string& job_id) {
  PG_ASSIGN_OR_RETURN(
      Res r, c_->Exec("SELECT " JOB_COLUMNS " FROM " JOB_FROM " WHERE id = $1", {P(job_id)}));
  if (r.Rows() == 0) return NotFound("job " + job_id);
  return ReadJob(r, 0);
}

Status PgStore::RequireJob(const std::string& job_id) {
  JL_RETURN_IF_ERROR(CheckId(job_id, "job_id"));
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT 1 FROM jobs WHERE id = $1", {P(job_id)}));
  return r.Rows() > 0 ? Status::Ok() : NotFound("job " + job_id);
}

// One queued job with its documents and references (inside the caller's transaction).
// Each required row locked against deletion until this transaction ends (a deletion locks it
// FOR UPDATE first, then looks for referrers: it waits, then sees this job, or it went first and
// the row is gone here).
Status PgStore::LockRequired(const std::string& id) {
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec("SELECT 1 FROM datasets WHERE id = $1 FOR SHARE", {P(id)}));
  if (r.Rows() > 0) return Status::Ok();
  // A model goes with its job: that row is what a deletion locks.
  PG_ASSIGN_OR_RETURN(Res m, c_->Exec("SELECT 1 FROM jobs WHERE id = (SELECT job_id FROM "
                                      "models WHERE id = $1) FOR SHARE",
                                      {P(id)}));
  if (m.Rows() > 0) return Status::Ok();
  PG_ASSIGN_OR_RETURN(Res j, c_->Exec("SELECT 1 FROM jobs WHERE id = $1 FOR SHARE", {P(id)}));
  return j.Rows() == 0 ? internal::RequiredGone(id) : Status::Ok();
}

Status PgStore::InsertJobRows(JobRecord& rec) {
  for (int tries = 0;; ++tries) {
    rec.id = GenerateId(rec.created_at);
    PG_ASSIGN_OR_RETURN(
        Res r, c_->Exec("INSERT INTO jobs (id, type, name, status, max_attempts, parent_id, "
                        "created_at) VALUES ($1, $2, $3, 'queued', $4, $5, $6) "
                        "ON CONFLICT (id) DO NOTHING",
                        {P(rec.id), P(rec.type), P(rec.name), P(rec.max_attempts),
                         rec.parent_id.empty() ? Null() : P(rec.parent_id), P(rec.created_at)}));
    if (r.Affected() == 0) {
      if (tries < 3) continue;  // 80 random bits clashed within one millisecond
      return Status(StatusCode::kInternal, "could not draw a new job id");
    }
    break;
  }
  PG_ASSIGN_OR_RETURN(Res d, c_->Exec("INSERT INTO job_documents (job_id, spec_json, "
                                      "digest_json) VALUES ($1, $2, $3)",
                                      {P(rec.id), P(rec.spec_json), P(rec.digest_json)}));
  (void)d;
  JL_RETURN_IF_ERROR(NotifyQueued());
  return InsertRefs(rec.id, rec.spec_json);
}

// What a job's spec names: datasets, models and jobs ("JOBID/TRAJECTORY").
Status PgStore::InsertRefs(const std::string& job_id, const std::string& spec_json) {
  std::set<std::string> strings;
  const nlohmann::json spec = nlohmann::json::parse(spec_json, nullptr, false);
  if (!spec.is_discarded()) Strings(spec, strings);
  std::set<std::string> job_prefixes;
  for (const std::string& s : strings) {
    const size_t slash = s.find('/');
    if (slash != std::string::npos && slash > 0) job_prefixes.insert(s.substr(0, slash));
  }
  if (strings.empty()) return Status::Ok();
  PG_ASSIGN_OR_RETURN(
      Res refs, c_->Exec("INSERT INTO job_refs (job_id, ref_id, ref_kind) "
                         "SELECT $1, v, CASE WHEN v IN (SELECT id FROM datasets) THEN 'dataset' "
                         "ELSE 'model' END FROM unnest($2::text[]) v "
                         "WHERE v IN (SELECT id FROM datasets) OR v IN (SELECT id FROM models) "
                         "UNION SELECT $1, v, 'job' FROM unnest($3::text[]) v "
                         "WHERE v IN (SELECT id FROM jobs WHERE id <> $1) "
                         "ON CONFLICT DO NOTHING",
                         {P(job_id), P(TextArray(strings)), P(TextArray(job_prefixes))}));
  (void)refs;
  return Status::Ok();
}

Status PgStore::UpsertArtifact(const std::string& job_id, const Artifact& a, double now) {
  PG_ASSIGN_OR_RETURN(
      Res r,
      c_->Exec("INSERT INTO artifacts (job_id, name, content_type, updated_at, "
               "size_bytes, bytes) VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (job_id, "
               "name) DO UPDATE SET content_type = excluded.content_type, updated_at = "
               "excluded.updated_at, size_bytes = excluded.size_bytes, bytes = "
               "excluded.bytes",
               {P(job_id), P(a.name), P(a.content_type), P(now),
                P(static_cast<int64_t>(a.bytes.size())), Bytes(a.bytes.data(), a.bytes.size())}));
  (void)r;
  return Status::Ok();
}

Status PgStore::InsertTrajectory(const std::string& job_id, const Trajectory& t) {
  const internal::Float64Bytes bytes(t.data);
  PG_ASSIGN_OR_RETURN(
      Res r,
      c_->Exec("INSERT INTO trajectories (job_id, name, dt, n_columns, "
               "n_rows, columns, data) VALUES ($1, $2, $3, $4, $5, "
               "$6, $7)",
               {P(job_id), P(t.name), P(t.dt), P(static_cast<int64_t>(t.columns.size())), P(t.rows),
                P(internal::EncodeColumns(t.columns)), Bytes(bytes.data, bytes.size)}));
  (void)r;
  return Status::Ok();
}

Status PgStore::InsertModels(const std::string& job_id, const std::vector<Model>& models,
                             double now) {
  for (const Model& m : models) {
    const internal::Float64Bytes bytes(m.weights);
    const std::string id = m.id.empty() ? GenerateId(now) : m.id;
    auto r = c_->Exec(
        "INSERT INTO models (id, job_id, kind, structure_json, scaling_json, "
        "created_at, n_weights, weights) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        {P(id), P(job_id), P(m.kind), P(m.structure_json), P(m.scaling_json),
         P(m.created_at > 0 ? m.created_at : now), P(static_cast<int64_t>(m.weights.size())),
         Bytes(bytes.data, bytes.size)});
    if (!r.ok() && r.status().code() == StatusCode::kFailedPrecondition)
      return Status(StatusCode::kFailedPrecondition,
                    "model id " + id + " exists already (" + r.status().message() + ")");
    if (!r.ok()) return r.status();
  }
  return Status::Ok();
}

Result<std::vector<JobRecord>> PgStore::Requeue(Orphans which, double now,
                                                const std::string& worker_id,
                                                const std::string& reason_in,
                                                const std::vector<std::string>* spare) {
  const std::string reason = reason_in.empty() ? std::string("worker lost") : reason_in;
  PG_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(*c_));
  std::string sql =
      "SELECT id, lease_owner, attempt, max_attempts, cancel_requested FROM jobs WHERE status "
      "= 'running'";
  std::vector<Param> ps;
  if (which == Orphans::kExpired) {
    sql += " AND lease_deadline < $1";
    ps.push_back(P(now));
  }
  if (which == Orphans::kOfWorker) {
    sql += " AND lease_owner = $1";
    ps.push_back(P(worker_id));
  }
  sql += " ORDER BY created_at, id FOR UPDATE";
  PG_ASSIGN_OR_RETURN(Res r, c_->Exec(sql, ps));
  std::vector<JobRecord> out;
  for (int i = 0; i < r.Rows(); ++i) {
    const std::string id = r.Text(i, 0), owner = r.Text(i, 1);
    const int64_t attempt = r.Int(i, 2), max_attempts = r.Int(i, 3);
    const bool cancel = r.Bool(i, 4);
    if (spare && std::find(spare->begin(), spare->end(), owner) != spare->end()) continue;
    const std::string why =
        which == Orphans::kExpired ? "lease of worker " + owner + " expired" : reason;
    const auto [status, error] = JudgeLostAttempt(cancel, attempt, max_attempts, why);
    PG_ASSIGN_OR_RETURN(
        Res u, c_->Exec("UPDATE jobs SET status = $3, error = $4, lease_deadline = 0, "
                        "error_code = CASE $3 WHEN 'failed' THEN 'worker_lost' "
                        "WHEN 'cancelled' THEN 'cancelled' ELSE '' END, "
                        "lease_owner = CASE WHEN $3 = 'queued' THEN '' ELSE lease_owner END, "
                        "started_at = CASE WHEN $3 = 'queued' THEN 0 ELSE started_at END, "
                        "progress_json = CASE WHEN $3 = 'queued' THEN '' ELSE progress_json "
                        "END, finished_at = CASE WHEN $3 = 'queued' THEN 0 ELSE $5::float8 END "
                        "WHERE id = $1 AND status = 'running' AND attempt = $2",
                        {P(id), P(attempt), P(status), P(error), P(now)}));
    (void)u;
    if (status == kStatusQueued) JL_RETURN_IF_ERROR(NotifyQueued());
    PG_ASSIGN_OR_RETURN(JobRecord rec, LoadJob(id));
    out.push_back(std::move(rec));
  }
  JL_RETURN_IF_ERROR(txn.Commit());
  return out;
}

}  // namespace pg

Result<std::unique_ptr<Store>> OpenPostgresStore(const std::string& url,
                                                 const PostgresOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  if (!IsPostgresUrl(url)) return Status::Invalid("url", "is not a postgresql:// URL");
  const std::string timeout = std::to_string(options.connect_timeout_s);
  const char* keys[] = {"dbname", "connect_timeout", "application_name", nullptr};
  const char* values[] = {url.c_str(), timeout.c_str(), options.application_name.c_str(), nullptr};
  PGconn* raw = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  auto conn = std::make_unique<pg::Conn>(raw);
  if (raw == nullptr || PQstatus(raw) != CONNECTION_OK) {
    std::string msg = raw ? PQerrorMessage(raw) : "out of memory";
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    return Status(StatusCode::kUnavailable, "cannot connect to PostgreSQL: " + msg);
  }
  std::function<double()> clock =
      options.clock ? options.clock : std::function<double()>(internal::WallClockSeconds);
  const std::string setup = "SET lock_timeout = " + std::to_string(options.lock_timeout_ms) +
                            "; SET client_min_messages = warning";
  JL_RETURN_IF_ERROR(conn->ExecScript(setup));
  conn->SetSessionSetup(setup);
  JL_RETURN_IF_ERROR(pg::Migrate(*conn, clock));
  return std::unique_ptr<Store>(new pg::PgStore(std::move(conn), std::move(clock)));
}

Result<std::unique_ptr<Store>> OpenStore(const std::string& location, const SqliteOptions& sqlite) {
  if (IsPostgresUrl(location)) {
    PostgresOptions o;
    o.clock = sqlite.clock;
    return OpenPostgresStore(location, o);
  }
  const std::string path = location.rfind("sqlite:", 0) == 0 ? location.substr(7) : location;
  return OpenSqliteStore(path, sqlite);
}

}  // namespace jointlab::storage
