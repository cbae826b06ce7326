// Internal: deleting jobs and datasets with what refers to them, and giving the space back.
// Not a public header; the Store methods of sqlite_store.cpp call these inside their guards.
#pragma once

#include <string>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "sqlite_db.h"

namespace jointlab::storage::internal {

/// Ids of the jobs that refer to `id` (Store::Referrers), oldest first, `id` itself excluded.
Result<std::vector<std::string>> ReferrerIds(Db& db, const std::string& id);

/// Deletes the job `job_id` (or, when `dataset_id` is not empty, that dataset) as
/// Store::DeleteJob / DeleteDataset say, in one transaction, then deletes the chunks of what
/// went and runs the incremental vacuum in short steps (CollectOrphanChunks; `dry_run`: only
/// says what would go).
Result<Deletion> DeleteWithReferrers(Db& db, const std::string& job_id,
                                     const std::string& dataset_id, bool cascade, bool dry_run,
                                     double now);

/// A database created before incremental vacuum was the default (auto_vacuum NONE) is
/// converted (auto_vacuum = INCREMENTAL, then VACUUM). Best effort: a failure (busy, disk full)
/// leaves it as it was and is returned for the caller to report.
Status ConvertToIncrementalVacuum(Db& db);

}  // namespace jointlab::storage::internal
