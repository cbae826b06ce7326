// The PostgreSQL implementation of Store (store.h), for a store shared by several machines:
// front ends and worker pools on one database. No libpq type appears here.
//
// Claims take the oldest queued job with FOR UPDATE SKIP LOCKED (two workers never wait for or
// take the same row); everything a finishing job writes is one transaction keyed by (job,
// attempt), as with SQLite. Trajectories, models, artifacts and datasets are bytea columns
// (little-endian float64 arrays). A password comes from libpq's own sources (PGPASSWORD,
// PGPASSFILE, ~/.pgpass), never from the URL this build is given on a command line.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "jointlab/status.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"

namespace jointlab::storage {

/// The newest schema version of the PostgreSQL store this build knows.
inline constexpr int kPostgresSchemaVersion = 1;

/// How to open a PostgreSQL store.
struct PostgresOptions {
  /// Source of "now" (unix seconds) for created_at, finished_at, applied_at; empty = the system
  /// clock. Times come from the client (as with SQLite), so that tests can inject a clock.
  std::function<double()> clock;
  int connect_timeout_s = 10;   ///< libpq connect_timeout, 1..600 s
  int lock_timeout_ms = 20000;  ///< a statement waiting this long for a row lock fails, ms
  std::string application_name = "jointlab";

  /// connect_timeout_s within 1..600, lock_timeout_ms within 1..3600000.
  Status Validate() const;
};

/// True for "postgresql://..." and "postgres://..." (libpq connection URIs).
bool IsPostgresUrl(const std::string& location);

/// kInvalidArgument naming `field` when a postgresql:// URL carries a password
/// ("user:secret@host" or "?password="): a command line is readable by every user of the
/// machine (ps), so the password belongs in PGPASSFILE, ~/.pgpass or PGPASSWORD.
Status CheckNoPassword(const std::string& location, const std::string& field);

/// Connects to the database of `url` and brings its schema up to date (each migration in its
/// own transaction under an advisory lock, recorded in schema_migrations). A database with
/// other tables and no jointlab schema, or a newer schema, is kFailedPrecondition; a server
/// that cannot be reached is kUnavailable.
Result<std::unique_ptr<Store>> OpenPostgresStore(const std::string& url,
                                                 const PostgresOptions& options = {});

/// Opens the store at `location`: a postgresql:// URL (OpenPostgresStore, with the clock of
/// `sqlite`), "sqlite:PATH" or a plain path (OpenSqliteStore with `sqlite`).
Result<std::unique_ptr<Store>> OpenStore(const std::string& location,
                                         const SqliteOptions& sqlite = {});

}  // namespace jointlab::storage
