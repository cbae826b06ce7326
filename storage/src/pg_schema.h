// Internal: the PostgreSQL store's schema and its versioned migrations. Not a public header.
#pragma once

#include <functional>

#include "jointlab/status.h"
#include "pg_conn.h"

namespace jointlab::storage::pg {

/// Brings the schema up to date under an advisory lock (concurrent first opens migrate once),
/// each migration recorded in schema_migrations; a foreign or newer database is
/// kFailedPrecondition.
Status Migrate(Conn& c, const std::function<double()>& clock);

}  // namespace jointlab::storage::pg
