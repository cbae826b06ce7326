// The SQLite implementation of Store (store.h). No SQLite type appears here.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"

namespace jointlab::storage {

/// The newest schema version this build knows; a database at a higher one is refused.
inline constexpr int kSqliteSchemaVersion = 6;

/// How to open a SQLite store.
struct SqliteOptions {
  /// How long a call waits for another connection's write lock before kUnavailable, ms.
  int busy_timeout_ms = 5000;
  /// Page cache of this connection, KiB (PRAGMA cache_size = -cache_kib), 64..1048576; SQLite's
  /// own default is 2000. A process with many connections (the server's pool) keeps it small:
  /// each cache fills up to this as the database grows.
  int cache_kib = 2000;
  /// Create the file when missing (else opening a missing file is kNotFound).
  bool create_if_missing = true;
  /// Source of "now" (unix seconds) for the times the caller does not pass: created_at,
  /// finished_at, applied_at. Empty = the system clock. Tests inject a fixed clock.
  std::function<double()> clock;
  /// Convert a database of before incremental vacuum (auto_vacuum NONE) with one VACUUM, so
  /// that deletions give space back. The one process that opens it first (the server) sets it.
  bool convert_to_incremental_vacuum = false;
  /// Told what did not work out but is no reason to fail (a conversion that could not run).
  std::function<void(const std::string&)> on_warning;

  /// busy_timeout_ms within [0, 3600000], cache_kib within [64, 1048576].
  Status Validate() const;
};

/// Opens (creating if allowed) the database at `path` and brings its schema up to date:
/// WAL journal, the busy timeout, foreign keys on, synchronous=FULL; pending migrations are
/// applied in order, each in its own transaction, and recorded in schema_migrations. A
/// database written by a newer schema version, or not a jointlab database, is
/// kFailedPrecondition. Safe to call from many processes at once on one file.
Result<std::unique_ptr<Store>> OpenSqliteStore(const std::string& path,
                                               const SqliteOptions& options = {});

}  // namespace jointlab::storage
