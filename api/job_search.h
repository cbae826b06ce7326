// The job list's search syntax (MLflow's, over jointlab's jobs): conditions joined by AND,
//   metrics.tracking_settled_max_error_deg < 0.015 and params.rknn.seed = 3
//   and attributes.type = "experiment"
// parsed into the store's JobConditions. A key is metrics.NAME, params.PATH (the filled spec,
// dotted) or attributes.NAME (id, name, type, status, parent_id, created_at, started_at,
// finished_at); a name may be quoted in backticks or double quotes. Operators < <= > >= = ==
// != LIKE ILIKE (LIKE ignores ASCII case); values are numbers, 'text' or "text", true, false.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "jointlab/storage/store.h"

namespace jointlab::api {

/// A parsed search: the conditions and where each begins in the text (1-based characters).
struct JobSearch {
  std::vector<storage::JobCondition> conditions;
  std::vector<size_t> positions;
};

/// Parses `text` (at most 2000 bytes, 16 conditions). On failure `error` says what was
/// expected at which 1-based position ("at position 27: expected an operator ...").
bool ParseJobSearch(std::string_view text, JobSearch& out, std::string& error);

}  // namespace jointlab::api
