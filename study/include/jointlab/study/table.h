// A study's results: per configuration each metric's summary over its seeds, the ranking by
// the objective (feasible configurations first), the best configuration's spec, and the whole
// table as CSV.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/study/stats.h"
#include "jointlab/study/study.h"

namespace jointlab::study {

/// The study object of a job document (interface: "study"):
///   {"method", "objective": {"metric", "goal"}, "parameters": [paths], "seeds": [...],
///    "configurations": [{"index", "parameters": {path: value}, "jobs": [ids], "seeds": [...],
///                        "status": "pending"|"ended", "failed": n, "errors": [...],
///                        "metrics": {name: {"mean", "std", "min", "max", "n"}},
///                        "objective": {"mean", "std", "n", "ci95": [lo, hi],
///                                      "values": [per child, seed order; null: none]} | null,
///                        "feasible": bool}],
///    "ranking": [indices, best first], "best": {"configuration": i, "spec": {...}} | null,
///    "constraints": {metric: {"limit", "kind", "value", "passed"}},
///    "counts": {"configurations", "jobs", "succeeded", "failed", "cancelled", "pending"}}
/// Non-finite figures are null. The best spec keeps the base's own seeds.
nlohmann::json StudyObject(const StudySpec& spec, const std::vector<ConfigState>& configs);

/// The ranking alone: indices of the configurations with an objective mean, feasible ones
/// first, each group by mean (ascending for "min", descending for "max").
std::vector<int> Ranking(const StudySpec& spec, const std::vector<ConfigState>& configs);

/// One row per configuration: index, rank, the parameters, n, then mean, std, min, max of every
/// metric any child reported (sorted by name). RFC 4180 quoting, "\n" line ends.
std::string StudyCsv(const StudySpec& spec, const std::vector<ConfigState>& configs);

/// The summary of `metric` over a configuration's succeeded children.
Summary MetricSummary(const ConfigState& c, const std::string& metric);

}  // namespace jointlab::study
