// Internal: deleting jobs and datasets with what refers to them, and giving the space back.
// Not a public header; the Store methods of sqlite_store.cpp call these inside their guards.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "sqlite_db.h"

namespace jointlab::storage::internal {

// The primitives of a deletion (store_core.h's walk decides what goes), in SQLite.

/// The status of a job, or "" when there is none.
Result<std::string> StatusOf(Db& db, const std::string& job_id);

/// The parent of a job and its status ("" and "" for a top-level job).
Result<std::pair<std::string, std::string>> ParentOf(Db& db, const std::string& job_id);

/// Whether the dataset exists.
Result<bool> DatasetExists(Db& db, const std::string& id);

/// Ids of the jobs that refer to `id` (Store::Referrers), oldest first, `id` itself excluded.
Result<std::vector<std::string>> ReferrerIds(Db& db, const std::string& id);

/// Deletes the rows of d.jobs and d.datasets (inside the caller's transaction, foreign keys
/// deferred to its commit); d.freed_bytes = the pages that freed.
Status DeleteRows(Db& db, Deletion& d);

/// After the deletion committed: deletes the chunks of what went and runs the incremental
/// vacuum in short steps (CollectOrphanChunks), adding what they freed to d.freed_bytes.
Status AfterDeletion(Db& db, double now, Deletion& d);

/// A database created before incremental vacuum was the default (auto_vacuum NONE) is
/// converted (auto_vacuum = INCREMENTAL, then VACUUM). Best effort: a failure (busy, disk full)
/// leaves it as it was and is returned for the caller to report.
Status ConvertToIncrementalVacuum(Db& db);

}  // namespace jointlab::storage::internal
