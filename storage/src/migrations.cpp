#include "migrations.h"

#include <string>

#include "jointlab/storage/sqlite_store.h"

namespace jointlab::storage::internal {

namespace {

// 'JLAB' in the database header, so that another application's file is not migrated.
constexpr int64_t kApplicationId = 0x4a4c4142;

constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE jobs (
  id                TEXT PRIMARY KEY NOT NULL,
  type              TEXT NOT NULL,
  name              TEXT NOT NULL DEFAULT '',
  status            TEXT NOT NULL
                    CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  spec_json         TEXT NOT NULL DEFAULT '',
  result_json       TEXT NOT NULL DEFAULT '',
  error             TEXT NOT NULL DEFAULT '',
  attempt           INTEGER NOT NULL DEFAULT 0 CHECK (attempt >= 0),
  max_attempts      INTEGER NOT NULL CHECK (max_attempts >= 1),
  completed_attempt INTEGER NOT NULL DEFAULT 0,
  lease_owner       TEXT NOT NULL DEFAULT '',
  lease_deadline    REAL NOT NULL DEFAULT 0,
  progress_json     TEXT NOT NULL DEFAULT '',
  parent_id         TEXT REFERENCES jobs (id),
  cancel_requested  INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
  created_at        REAL NOT NULL,
  started_at        REAL NOT NULL DEFAULT 0,
  finished_at       REAL NOT NULL DEFAULT 0
);
-- ListJobs without filters (scanned backwards), with a status (also ClaimNextJob: the oldest
-- queued job, and the requeue scans of running jobs), with a type, with a parent.
CREATE INDEX jobs_by_created ON jobs (created_at, id);
CREATE INDEX jobs_by_status ON jobs (status, created_at, id);
CREATE INDEX jobs_by_type ON jobs (type, created_at, id);
CREATE INDEX jobs_by_parent ON jobs (parent_id, created_at, id) WHERE parent_id IS NOT NULL;

-- Array columns hold little-endian float64 values; the shape is beside them and is checked
-- against the length on every read. The BLOB is the last column so listings skip it.
CREATE TABLE trajectories (
  job_id    TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name      TEXT NOT NULL,
  dt        REAL NOT NULL,
  n_columns INTEGER NOT NULL,
  n_rows    INTEGER NOT NULL,
  columns   TEXT NOT NULL,
  data      BLOB NOT NULL,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE models (
  id             TEXT PRIMARY KEY NOT NULL,
  job_id         TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  kind           TEXT NOT NULL,
  structure_json TEXT NOT NULL DEFAULT '',
  scaling_json   TEXT NOT NULL DEFAULT '',
  created_at     REAL NOT NULL,
  n_weights      INTEGER NOT NULL,
  weights        BLOB NOT NULL
);
CREATE INDEX models_by_job ON models (job_id, created_at, id);

-- value NULL stands for NaN (SQLite stores a NaN REAL as NULL).
CREATE TABLE metrics (
  job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name   TEXT NOT NULL,
  value  REAL,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE artifacts (
  job_id       TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name         TEXT NOT NULL,
  content_type TEXT NOT NULL,
  updated_at   REAL NOT NULL,
  size_bytes   INTEGER NOT NULL,
  bytes        BLOB NOT NULL,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE datasets (
  id         TEXT PRIMARY KEY NOT NULL,
  name       TEXT NOT NULL DEFAULT '',
  dt         REAL NOT NULL,
  created_at REAL NOT NULL,
  n_columns  INTEGER NOT NULL,
  n_rows     INTEGER NOT NULL,
  columns    TEXT NOT NULL,
  data       BLOB NOT NULL
);
CREATE INDEX datasets_by_created ON datasets (created_at, id);
)sql";

// The job's documents (its spec, up to the API's limit, and its result) apart from the row
// that leases and progress reports update several times a second: an UPDATE rewrites the
// whole row, documents included.
constexpr const char* kSchemaV3 = R"sql(
CREATE TABLE job_documents (
  job_id      TEXT PRIMARY KEY NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  spec_json   TEXT NOT NULL DEFAULT '',
  result_json TEXT NOT NULL DEFAULT '',
  digest_json TEXT NOT NULL DEFAULT ''
);
-- The digest of the jobs of before: what the API's lists read (thresholds, iterations).
INSERT INTO job_documents (job_id, spec_json, result_json, digest_json)
  SELECT id, spec_json, result_json,
         CASE WHEN json_valid(spec_json) THEN json_object(
           'thresholds', json(coalesce(json_extract(spec_json, '$.thresholds'), '{}')),
           'rknn', json_object('iterations', json_extract(spec_json, '$.rknn.iterations')),
           'controller', json_object('iterations', json_extract(spec_json,
                                                                '$.controller.iterations')))
         ELSE '' END
  FROM jobs;
ALTER TABLE jobs DROP COLUMN spec_json;
ALTER TABLE jobs DROP COLUMN result_json;
)sql";

// The stable code of why a job failed or was cancelled, beside its message, so that lists
// (which read no documents) show it. Jobs finished before: from their result document, else
// what the store itself wrote (its workers lost, or cancelled).
constexpr const char* kSchemaV4 = R"sql(
ALTER TABLE jobs ADD COLUMN error_code TEXT NOT NULL DEFAULT '';
UPDATE jobs SET error_code = coalesce(
    (SELECT json_extract(d.result_json, '$.error.code') FROM job_documents d
      WHERE d.job_id = jobs.id AND json_valid(d.result_json)), '')
  WHERE status IN ('failed', 'cancelled');
UPDATE jobs SET error_code = CASE status WHEN 'cancelled' THEN 'cancelled' ELSE 'worker_lost' END
  WHERE status IN ('failed', 'cancelled') AND error_code = '';
)sql";

// What each job refers to: a dataset or a model whose id its spec holds as a string, or a job
// whose trajectory it names ("JOB/NAME"), so that none of them is deleted while a job needs
// it. Jobs of before: found the same way in their specs.
constexpr const char* kSchemaV5 = R"sql(
CREATE TABLE job_refs (
  job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  ref_id   TEXT NOT NULL,
  ref_kind TEXT NOT NULL CHECK (ref_kind IN ('dataset', 'model', 'job')),
  PRIMARY KEY (job_id, ref_id)
);
CREATE INDEX job_refs_by_ref ON job_refs (ref_id);
INSERT OR IGNORE INTO job_refs (job_id, ref_id, ref_kind)
  SELECT d.job_id, t.value, CASE WHEN t.value IN (SELECT id FROM datasets)
                                 THEN 'dataset' ELSE 'model' END
  FROM job_documents d,
       json_tree(CASE WHEN json_valid(d.spec_json) THEN d.spec_json ELSE '{}' END) t
  WHERE t.type = 'text' AND (t.value IN (SELECT id FROM datasets)
                             OR t.value IN (SELECT id FROM models WHERE job_id <> d.job_id));
INSERT OR IGNORE INTO job_refs (job_id, ref_id, ref_kind)
  SELECT d.job_id, substr(t.value, 1, instr(t.value, '/') - 1), 'job'
  FROM job_documents d,
       json_tree(CASE WHEN json_valid(d.spec_json) THEN d.spec_json ELSE '{}' END) t
  WHERE t.type = 'text' AND instr(t.value, '/') > 1
    AND substr(t.value, 1, instr(t.value, '/') - 1) IN (SELECT id FROM jobs WHERE id <> d.job_id);
)sql";

// Arrays larger than 4 MiB in 1 MiB chunks (chunks.h), so that deleting one never holds the
// write lock for long. Rows of before keep their data inline (chunk_set NULL).
constexpr const char* kSchemaV6 = R"sql(
CREATE TABLE chunk_sets (
  id        INTEGER PRIMARY KEY AUTOINCREMENT,
  bytes     INTEGER NOT NULL,
  staged_at REAL  -- written ahead of the transaction that will refer to it (NULL: not staged)
);
CREATE TABLE chunks (
  set_id INTEGER NOT NULL,
  seq    INTEGER NOT NULL,
  data   BLOB NOT NULL,
  PRIMARY KEY (set_id, seq)
);
ALTER TABLE trajectories ADD COLUMN chunk_set INTEGER;
ALTER TABLE datasets ADD COLUMN chunk_set INTEGER;
CREATE INDEX trajectories_by_chunk_set ON trajectories (chunk_set) WHERE chunk_set IS NOT NULL;
CREATE INDEX datasets_by_chunk_set ON datasets (chunk_set) WHERE chunk_set IS NOT NULL;
)sql";

}  // namespace

const char* JobRefsInsertSql() {
  return "INSERT OR IGNORE INTO job_refs (job_id, ref_id, ref_kind) "
         "SELECT ?1, t.value, CASE WHEN t.value IN (SELECT id FROM datasets) "
         "THEN 'dataset' ELSE 'model' END "
         "FROM json_tree(CASE WHEN json_valid(?2) THEN ?2 ELSE '{}' END) t "
         "WHERE t.type = 'text' AND (t.value IN (SELECT id FROM datasets) "
         "OR t.value IN (SELECT id FROM models)) "
         "UNION SELECT ?1, substr(t.value, 1, instr(t.value, '/') - 1), 'job' "
         "FROM json_tree(CASE WHEN json_valid(?2) THEN ?2 ELSE '{}' END) t "
         "WHERE t.type = 'text' AND instr(t.value, '/') > 1 "
         "AND substr(t.value, 1, instr(t.value, '/') - 1) IN (SELECT id FROM jobs WHERE id <> ?1)";
}

const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> kAll = {
      {1, "jobs, trajectories, models, metrics, artifacts, datasets", kSchemaV1},
      {2, "datasets.unit", "ALTER TABLE datasets ADD COLUMN unit TEXT NOT NULL DEFAULT 'rad';"},
      {3, "job documents apart from the jobs row", kSchemaV3},
      {4, "jobs.error_code", kSchemaV4},
      {5, "job references (datasets and models a job's spec names)", kSchemaV5},
      {6, "large arrays in chunks", kSchemaV6},
  };
  return kAll;
}

namespace {

Result<bool> HasMigrationsTable(Db& db) {
  Result<Query> q = db.Prepare(
      "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations'");
  if (!q.ok()) return q.status();
  Result<bool> row = q->Step();
  if (!row.ok()) return row.status();
  return *row && q->Int(0) > 0;
}

Status CheckApplicationId(Db& db) {
  Result<Query> q = db.Prepare("PRAGMA application_id");
  if (!q.ok()) return q.status();
  Result<bool> row = q->Step();
  if (!row.ok()) return row.status();
  const int64_t id = *row ? q->Int(0) : 0;
  if (id != 0 && id != kApplicationId) {
    return Status(StatusCode::kFailedPrecondition,
                  "the database belongs to another application (application_id " +
                      std::to_string(id) + "), not jointlab");
  }
  return Status::Ok();
}

// A file without jointlab's application id and without its migrations table, but with tables of
// its own, is another application's database: it is refused, never migrated into. One
// statement reads both (one snapshot): another process's first migration committing between two
// reads would otherwise show its tables without their migrations table.
Status CheckNotForeign(Db& db) {
  Result<Query> q = db.Prepare(
      "SELECT name FROM sqlite_master WHERE type IN ('table', 'view') AND name NOT LIKE 'sqlite_%' "
      "ORDER BY name = 'schema_migrations' DESC, name");
  if (!q.ok()) return q.status();
  std::string names;
  int n = 0;
  for (;;) {
    Result<bool> row = q->Step();
    if (!row.ok()) return row.status();
    if (!*row) break;
    const std::string name = q->Text(0);
    if (name == "schema_migrations") return Status::Ok();  // ordered first when there
    if (++n <= 3) names += (names.empty() ? "" : ", ") + name;
    if (n > 3) break;
  }
  if (n == 0) return Status::Ok();  // empty: a new database
  return Status(StatusCode::kFailedPrecondition,
                "the file is an SQLite database of another application (tables " + names +
                    (n > 3 ? ", ..." : "") +
                    "), not a jointlab database; it was left as it is (give another --db path)");
}

Status CheckNotNewer(int current, int latest) {
  if (current > latest) {
    return Status(StatusCode::kFailedPrecondition,
                  "the database has schema version " + std::to_string(current) +
                      ", newer than the " + std::to_string(latest) +
                      " this build supports; use a newer jointlab (or another database file)");
  }
  return Status::Ok();
}

}  // namespace

Status CheckJointlabDatabase(Db& db) {
  JL_RETURN_IF_ERROR(CheckApplicationId(db));
  return CheckNotForeign(db);
}

Result<int> CurrentSchemaVersion(Db& db) {
  Result<bool> has = HasMigrationsTable(db);
  if (!has.ok()) return has.status();
  if (!*has) return 0;
  Result<Query> q = db.Prepare("SELECT coalesce(max(version), 0) FROM schema_migrations");
  if (!q.ok()) return q.status();
  Result<bool> row = q->Step();
  if (!row.ok()) return row.status();
  return static_cast<int>(*row ? q->Int(0) : 0);
}

Status Migrate(Db& db, const std::vector<Migration>& migrations,
               const std::function<double()>& now) {
  const int latest = migrations.empty() ? 0 : migrations.back().version;
  JL_RETURN_IF_ERROR(CheckApplicationId(db));
  JL_RETURN_IF_ERROR(CheckNotForeign(db));
  {
    // Fast path without the write lock: already up to date (or newer, which is refused).
    Result<int> current = CurrentSchemaVersion(db);
    if (!current.ok()) return current.status();
    JL_RETURN_IF_ERROR(CheckNotNewer(*current, latest));
    if (*current == latest) return Status::Ok();
  }
  for (const Migration& m : migrations) {
    Result<Txn> txn = Txn::Begin(db);
    if (!txn.ok()) return txn.status();
    // Another process may have migrated since: decide again under the write lock.
    JL_RETURN_IF_ERROR(
        db.Exec("CREATE TABLE IF NOT EXISTS schema_migrations (\n"
                "  version    INTEGER PRIMARY KEY NOT NULL,\n"
                "  name       TEXT NOT NULL DEFAULT '',\n"
                "  applied_at REAL NOT NULL\n"
                ")"));
    JL_RETURN_IF_ERROR(CheckApplicationId(db));
    Result<int> current = CurrentSchemaVersion(db);
    if (!current.ok()) return current.status();
    JL_RETURN_IF_ERROR(CheckNotNewer(*current, latest));
    if (m.version <= *current) continue;  // the Txn rolls back the no-op
    if (m.version != *current + 1) {
      return Status(StatusCode::kInternal, "schema migration " + std::to_string(m.version) +
                                               " follows version " + std::to_string(*current));
    }
    Status st = db.Exec(m.sql);
    if (!st.ok()) {
      return Status(st.code(),
                    "schema migration " + std::to_string(m.version) + " failed: " + st.message());
    }
    JL_RETURN_IF_ERROR(db.Exec("PRAGMA application_id = " + std::to_string(kApplicationId)));
    {
      Result<Query> q = db.Prepare(
          "INSERT INTO schema_migrations (version, name, applied_at) VALUES (?1, ?2, ?3)");
      if (!q.ok()) return q.status();
      JL_RETURN_IF_ERROR(q->Bind(1, m.version).Bind(2, std::string(m.name)).Bind(3, now()).Run());
    }
    JL_RETURN_IF_ERROR(txn->Commit());
  }
  return Status::Ok();
}

}  // namespace jointlab::storage::internal
