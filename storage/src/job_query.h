// Internal: the SELECT of ListJobs, written once for both stores. Every value is bound (never
// spliced): the SQL is fixed fragments chosen by the filter's shape, with placeholders ?N
// (SQLite) or $N (PostgreSQL) and each dialect's JSON and NaN handling.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"

namespace jointlab::storage::internal {

enum class SqlDialect { kSqlite, kPostgres };

/// One bound value of a built query.
struct SqlValue {
  enum class Kind { kText, kReal, kInt } kind = Kind::kText;
  std::string text;
  double real = 0.0;
  int64_t integer = 0;
};

/// A ListJobs query: `sql` with placeholder k (1-based) bound to values[k - 1].
struct JobQuery {
  std::string sql;
  std::vector<SqlValue> values;
  /// Sorted by a metric: the row's column after the job columns is the sort value (NULL: the
  /// job has none, or NaN).
  bool sorted_by_metric = false;
};

/// Checks `f` (status, limit, cursor, conditions, sort) and builds its SELECT of `columns` FROM
/// `from` (which names the jobs table `jobs` and its documents `d`); it asks for one row more
/// than the page, so that the caller knows whether another page follows.
Result<JobQuery> BuildJobQuery(const JobFilter& f, SqlDialect dialect, const std::string& columns,
                               const std::string& from);

/// The cursor of the page after `last`, the last row of this one; with a metric sort, its
/// sort value (`has_value` false: the job has none).
std::string NextJobCursor(const JobFilter& f, const JobRecord& last, bool has_value, double value);

/// Checks one condition (key syntax, operator against literal, sizes); names the field
/// "conditions[i]" with the index given.
Status ValidateJobCondition(const JobCondition& c, size_t index);

}  // namespace jointlab::storage::internal
