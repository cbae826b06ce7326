#include "pg_schema.h"

#include <string>
#include <vector>

namespace jointlab::storage::pg {

namespace {

// --- The schema ------------------------------------------------------------------------------

constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE jobs (
  id                TEXT COLLATE "C" PRIMARY KEY,
  type              TEXT NOT NULL,
  name              TEXT NOT NULL DEFAULT '',
  status            TEXT NOT NULL
                    CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  error             TEXT NOT NULL DEFAULT '',
  error_code        TEXT NOT NULL DEFAULT '',
  attempt           INTEGER NOT NULL DEFAULT 0 CHECK (attempt >= 0),
  max_attempts      INTEGER NOT NULL CHECK (max_attempts >= 1),
  completed_attempt INTEGER NOT NULL DEFAULT 0,
  lease_owner       TEXT NOT NULL DEFAULT '',
  lease_deadline    DOUBLE PRECISION NOT NULL DEFAULT 0,
  progress_json     TEXT NOT NULL DEFAULT '',
  parent_id         TEXT COLLATE "C" REFERENCES jobs (id) DEFERRABLE INITIALLY IMMEDIATE,
  cancel_requested  BOOLEAN NOT NULL DEFAULT false,
  created_at        DOUBLE PRECISION NOT NULL,
  started_at        DOUBLE PRECISION NOT NULL DEFAULT 0,
  finished_at       DOUBLE PRECISION NOT NULL DEFAULT 0
);
CREATE INDEX jobs_by_created ON jobs (created_at, id);
CREATE INDEX jobs_by_status ON jobs (status, created_at, id);
CREATE INDEX jobs_by_type ON jobs (type, created_at, id);
CREATE INDEX jobs_by_parent ON jobs (parent_id, created_at, id) WHERE parent_id IS NOT NULL;

CREATE TABLE job_documents (
  job_id      TEXT COLLATE "C" PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
  spec_json   TEXT NOT NULL DEFAULT '',
  result_json TEXT NOT NULL DEFAULT '',
  digest_json TEXT NOT NULL DEFAULT ''
);

CREATE TABLE job_refs (
  job_id   TEXT COLLATE "C" NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  ref_id   TEXT COLLATE "C" NOT NULL,
  ref_kind TEXT NOT NULL CHECK (ref_kind IN ('dataset', 'model', 'job')),
  PRIMARY KEY (job_id, ref_id)
);
CREATE INDEX job_refs_by_ref ON job_refs (ref_id);

CREATE TABLE trajectories (
  job_id    TEXT COLLATE "C" NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name      TEXT COLLATE "C" NOT NULL,
  dt        DOUBLE PRECISION NOT NULL,
  n_columns INTEGER NOT NULL,
  n_rows    BIGINT NOT NULL,
  columns   TEXT NOT NULL,
  data      BYTEA NOT NULL,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE models (
  id             TEXT COLLATE "C" PRIMARY KEY,
  job_id         TEXT COLLATE "C" NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  kind           TEXT NOT NULL,
  structure_json TEXT NOT NULL DEFAULT '',
  scaling_json   TEXT NOT NULL DEFAULT '',
  created_at     DOUBLE PRECISION NOT NULL,
  n_weights      BIGINT NOT NULL,
  weights        BYTEA NOT NULL
);
CREATE INDEX models_by_job ON models (job_id, created_at, id);

CREATE TABLE metrics (
  job_id TEXT COLLATE "C" NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name   TEXT COLLATE "C" NOT NULL,
  value  DOUBLE PRECISION,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE artifacts (
  job_id       TEXT COLLATE "C" NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
  name         TEXT COLLATE "C" NOT NULL,
  content_type TEXT NOT NULL,
  updated_at   DOUBLE PRECISION NOT NULL,
  size_bytes   BIGINT NOT NULL,
  bytes        BYTEA NOT NULL,
  PRIMARY KEY (job_id, name)
);

CREATE TABLE datasets (
  id         TEXT COLLATE "C" PRIMARY KEY,
  name       TEXT NOT NULL DEFAULT '',
  unit       TEXT NOT NULL DEFAULT 'rad',
  dt         DOUBLE PRECISION NOT NULL,
  created_at DOUBLE PRECISION NOT NULL,
  n_columns  INTEGER NOT NULL,
  n_rows     BIGINT NOT NULL,
  columns    TEXT NOT NULL,
  data       BYTEA NOT NULL
);
CREATE INDEX datasets_by_created ON datasets (created_at, id);
)sql";

struct Migration {
  int version;
  const char* description;
  const char* sql;
};

const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> kAll = {
      {1, "jobs, documents, references, trajectories, models, metrics, artifacts, datasets",
       kSchemaV1},
  };
  return kAll;
}

// An advisory lock key of our own ('JLAB' and 1): concurrent first opens migrate once.
constexpr int64_t kMigrationLock = 0x4a4c414201;

}  // namespace

Status Migrate(Conn& c, const std::function<double()>& clock) {
  for (int tries = 0;; ++tries) {
    Status st = [&]() -> Status {
      PG_ASSIGN_OR_RETURN(Txn txn, Txn::Begin(c));
      PG_ASSIGN_OR_RETURN(Res lock,
                          c.Exec("SELECT pg_advisory_xact_lock($1)", {P(kMigrationLock)}));
      (void)lock;
      PG_ASSIGN_OR_RETURN(
          Res has, c.Exec("SELECT count(*) FROM information_schema.tables WHERE table_schema = "
                          "current_schema() AND table_name = 'schema_migrations'"));
      if (has.Int(0, 0) == 0) {
        PG_ASSIGN_OR_RETURN(Res others,
                            c.Exec("SELECT count(*) FROM information_schema.tables WHERE "
                                   "table_schema = current_schema()"));
        if (others.Int(0, 0) > 0)
          return Status(StatusCode::kFailedPrecondition,
                        "the database has " + std::to_string(others.Int(0, 0)) +
                            " tables and no jointlab schema: it belongs to another application");
        JL_RETURN_IF_ERROR(c.ExecScript(
            "CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, description TEXT NOT "
            "NULL, applied_at DOUBLE PRECISION NOT NULL)"));
      }
      PG_ASSIGN_OR_RETURN(Res v, c.Exec("SELECT coalesce(max(version), 0) FROM schema_migrations"));
      const int64_t current = v.Int(0, 0);
      const int64_t newest = Migrations().back().version;
      if (current > newest)
        return Status(StatusCode::kFailedPrecondition,
                      "the database's schema is version " + std::to_string(current) +
                          ", newer than this build's " + std::to_string(newest) +
                          "; use a newer jointlab");
      for (const Migration& m : Migrations()) {
        if (m.version <= current) continue;
        JL_RETURN_IF_ERROR(c.ExecScript(m.sql));
        PG_ASSIGN_OR_RETURN(Res ins, c.Exec("INSERT INTO schema_migrations (version, description, "
                                            "applied_at) VALUES ($1, $2, $3)",
                                            {P(m.version), P(m.description), P(clock())}));
        (void)ins;
      }
      return txn.Commit();
    }();
    // Two first opens may both create schema_migrations before either holds the lock.
    if (st.code() == StatusCode::kFailedPrecondition && tries < 3 &&
        st.message().find("already exists") != std::string::npos)
      continue;
    return st;
  }
}

}  // namespace jointlab::storage::pg
