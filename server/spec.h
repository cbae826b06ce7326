// Job specs: JSON in (strict: unknown fields, wrong types, non-finite numbers and out-of-range
// values are errors naming the JSON path), engine options out, and the spec back as JSON with
// every default filled in.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/identify.h"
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

/// Where an identify job's measured (u, y) come from.
struct DataSection {
  enum class Kind { kPlant, kSamples, kDataset } kind = Kind::kPlant;
  double from = 0.0;  ///< plant: the fitted window [from, to), s
  double to = 1.0;
  double dt = 1e-3;          ///< samples: spacing, s
  std::vector<double> u, y;  ///< samples: rad
  std::string dataset_id;    ///< dataset
};

/// Data the model was not fitted to: another reference through the same plant, or samples.
struct ValidationSection {
  bool samples = false;  ///< true: u/y below; false: `reference` through the plant
  ReferenceSection reference;
  double dt = 1e-3;
  std::vector<double> u, y;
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
  // identify (and the identification phase of an experiment)
  engine::IdentifyOptions rknn;
  DataSection data;
  std::optional<ValidationSection> validation;
  // train_controller (and the controller phase of an experiment)
  engine::ControllerOptions controller;
  std::string
      model;  ///< train_controller: the RKNN's model id (or, for `jointlab run`, a model file)
  // experiment
  engine::ExperimentPhases phases;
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
