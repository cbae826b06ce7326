// Internal: the versioned schema migrations of the SQLite store and the code that applies them.
#pragma once

#include <functional>
#include <vector>

#include "jointlab/status.h"
#include "sqlite_db.h"

namespace jointlab::storage::internal {

/// One step of the schema: applied once, in version order, inside its own transaction.
struct Migration {
  int version;       ///< 1, 2, 3... without gaps
  const char* name;  ///< short description, stored in schema_migrations
  const char* sql;   ///< statements without values
};

/// All migrations of this build, in order; the last one's version is kSqliteSchemaVersion.
const std::vector<Migration>& Migrations();

/// The highest version recorded in schema_migrations (0 for a fresh database).
/// Refuses a file that is another application's: a foreign application_id, or tables without
/// jointlab's migrations table. Reads only (run before anything writes, the journal mode included).
Status CheckJointlabDatabase(Db& db);

Result<int> CurrentSchemaVersion(Db& db);

/// The statement that records a new job's references (?1 its id, ?2 its spec JSON): every
/// string of the spec that is the id of a stored dataset or model, or "JOB/NAME" of a stored
/// job's trajectory (schema version 5).
const char* JobRefsInsertSql();

/// Applies the pending migrations of `migrations` (each in a BEGIN IMMEDIATE transaction that
/// re-reads the version, so concurrent openers apply each step once). kFailedPrecondition when
/// the database is at a newer version than the last of `migrations`, or belongs to another
/// application.
Status Migrate(Db& db, const std::vector<Migration>& migrations,
               const std::function<double()>& now);

}  // namespace jointlab::storage::internal
