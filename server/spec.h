// Job specs: JSON in (strict: unknown fields, wrong types, non-finite numbers and out-of-range
// values are errors naming the JSON path), engine options out, and the spec back as JSON with
// every default filled in.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"
#include "jointlab/status.h"

namespace jointlab::server {

/// The kinds of job.
enum class JobType { kSimulate, kIdentify, kTrainController, kExperiment };

/// "simulate", "identify", ...
const char* JobTypeName(JobType t);

/// One threshold: a metric and its limit. `upper` limits are maxima (errors), others minima.
struct Threshold {
  std::string metric;
  double limit = 0.0;
  bool upper = true;  ///< value <= limit passes; false: value >= limit passes
};

/// A reference section: either given in full, or a stored dataset to be resolved by the caller.
struct ReferenceSection {
  engine::ReferenceSpec spec;
  std::string dataset_id;  ///< non-empty for {"kind": "dataset", "id": ...}
};

/// A parsed, validated job spec.
struct JobSpec {
  JobType type = JobType::kSimulate;
  std::string name;
  engine::PlantParams plant;
  engine::PlantOptions plant_options;
  std::optional<engine::HeldSignal> load_torque;  ///< tau_L in Nm, held per sample
  ReferenceSection reference;
  // simulate
  std::string controller_model;  ///< model id of a trained controller ("" = u = r)
  double apply_from = 0.0;       ///< s; controller on and metrics from here
  std::vector<Threshold> thresholds;
};

/// Parses a spec document. Errors are kInvalidArgument with the field path ("plant.J_A").
Result<JobSpec> ParseJobSpec(const nlohmann::json& doc);

/// Parses JSON text; syntax errors name the line and column.
Result<nlohmann::json> ParseJsonText(const std::string& text, int max_depth = 64);

/// The spec as JSON with every default filled in (parsing it again gives the same spec).
nlohmann::json JobSpecToJson(const JobSpec& spec);

/// The metric names a job of this type reports (for threshold validation).
std::vector<std::string> MetricNames(JobType type);

/// Whether a larger value of the metric is better (accuracy, fit, improvement).
bool HigherIsBetter(const std::string& metric);

}  // namespace jointlab::server
