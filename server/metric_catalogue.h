// The one list of the metrics jobs report: name, unit, which way is better, the job types
// that report it, and what it means. Producers (the runner), thresholds, key figures, JUnit
// reports and the OpenAPI document all read it; a test checks that every metric a job
// produces is in it.
#pragma once

#include <string>
#include <vector>

#include "spec.h"

namespace jointlab::server {

/// Which way a metric improves.
enum class Better {
  kLower,    ///< errors, iteration counts
  kHigher,   ///< accuracy, fit percent, improvement
  kNeither,  ///< a fact (an order, a flag)
};

/// One metric.
struct MetricInfo {
  std::string name;  ///< e.g. "rknn_validation_rmse_mm"
  std::string unit;  ///< "deg", "mm", "%", "1" (a ratio), "count", "flag" or "" (objective)
  Better better = Better::kLower;
  std::vector<JobType> types;  ///< the job types that report it
  std::string definition;      ///< one sentence
};

/// Every metric, in a stable order (by job type, then as reported).
const std::vector<MetricInfo>& MetricCatalogue();

/// The entry of `name`, or nullptr.
const MetricInfo* FindMetric(const std::string& name);

/// "lower", "higher" or "neither".
const char* BetterName(Better b);

}  // namespace jointlab::server
