// Job specs: JSON in (strict: unknown fields, wrong types, non-finite numbers and out-of-range
// values are errors naming the JSON path), engine options out, and the spec back as JSON with
// every default filled in.
#pragma once

#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/identify.h"
#include "jointlab/engine/linear_neural.h"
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

/// The units a measured record may be in; u and y share it.
enum class Unit { kRad, kDeg, kM, kMm };

/// "rad", "deg", "m", "mm".
const char* UnitName(Unit u);
/// Parses a unit name; false when it is not one of the four.
bool ParseUnit(const std::string& name, Unit& unit);
/// The unit error figures are reported in: degrees for angles, millimetres for lengths.
const char* FigureUnitName(Unit u);
/// Factor from the data's unit to the figure unit (rad -> deg: 180/pi, m -> mm: 1000).
double FigureFactor(Unit u);

/// One measured record of an identify job (its `data`, `validation` or `test` lists).
struct RecordSection {
  enum class Kind {
    kPlant,      ///< the window [from, to) of the spec's reference run through the plant
    kReference,  ///< another reference run through the same plant
    kSamples,    ///< u, y given inline
    kDataset,    ///< a stored dataset (or JOBID/TRAJECTORY), resolved by the server
  } kind = Kind::kPlant;
  double from = 0.0;  ///< plant: the fitted window [from, to), s
  double to = 1.0;
  ReferenceSection reference;  ///< reference
  double dt = 1e-3;            ///< samples: spacing, s
  std::vector<double> u, y;    ///< samples, in `unit`
  Unit unit = Unit::kRad;      ///< samples (a dataset's own unit once resolved; plant runs: rad)
  std::string dataset_id;      ///< dataset
  std::string name;            ///< a label for tables and plots (a dataset: its id)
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
  /// identify: rknn.step was given. Without it the model step is the larger of rknn.step's
  /// default (2 ms) and the fitted records' spacing: a model is never fitted finer than its data.
  bool rknn_step_given = false;
  /// identify: "linear_rknn" (a linear output-error model with a neural correction), "rknn"
  /// (the paper's network alone, one record) or "auto" (default: both where there is one
  /// fitted record, the one with the lower RMSE on the validation records, else the fitted ones,
  /// kept; linear_rknn for several records). experiment: the model the controller is trained
  /// through, "auto" (default: the RKNN, the linear OE model or the grey-box joint model, the
  /// best on the hold-out), "rknn", "linear" or "joint".
  std::string structure = "auto";
  engine::LinearNeuralOptions linear;  ///< identify, experiment: rknn.linear_order etc.
  std::vector<RecordSection> data{RecordSection{}};  ///< fitted together; >= 1
  std::vector<RecordSection> validation;             ///< model selection (kind default "reference")
  std::vector<RecordSection> test;                   ///< reported, never used for a choice
  engine::JointFitOptions joint;  ///< experiment: rknn.joint_* (the grey-box model's fit)
  // train_controller (and the controller phase of an experiment)
  engine::ControllerOptions controller;
  /// controller.max_correction_deg / _mm and max_rate_deg_s / _mm_s as written (0 = none): the
  /// engine's bounds are in the model's unit, set from these where the unit is known.
  struct Bounds {
    double max_correction_deg = 0.0, max_correction_mm = 0.0;
    double max_rate_deg_s = 0.0, max_rate_mm_s = 0.0;
  } bounds;
  std::string
      model;  ///< train_controller: the RKNN's model id (or, for `jointlab run`, a model file)
  // experiment
  engine::ExperimentPhases phases;
  std::vector<Threshold> thresholds;
  /// Draw the job's standard plots when it ends (PNG artifacts). false: none are drawn or stored
  /// (many short jobs, a study's children): the job's figures and trajectories are the same.
  bool plots = true;
  /// Threads for an experiment's or identify job's independent fits, 0..64; 0 = the runner's
  /// default (a worker's share of the cores, all cores for `jointlab run`). Figures do not depend
  /// on it.
  int threads = 0;
};

/// Calls f(record, path, role) for every record of an identify job, data first, then
/// validation, then test; role is "data", "validation" or "test", path the record's field
/// ("data" for a list of one, "data[1]" in a longer one). Stops at the first error f returns.
/// Spec is JobSpec or const JobSpec.
template <typename Spec, typename F>
Status ForEachRecord(Spec& spec, F f) {
  for (const auto& [recs, role] :
       {std::pair{&spec.data, "data"}, {&spec.validation, "validation"}, {&spec.test, "test"}})
    for (size_t i = 0; i < recs->size(); ++i) {
      const std::string at =
          recs->size() > 1 ? std::string(role) + "[" + std::to_string(i) + "]" : std::string(role);
      JL_RETURN_IF_ERROR(f((*recs)[i], at, role));
    }
  return Status::Ok();
}

/// What a record is measured in, for the check that a job's records agree.
struct RecordFacts {
  std::string unit;      ///< "rad", "deg", "m", "mm"
  double dt = 0.0;       ///< s
  int64_t samples = -1;  ///< at dt; -1: not known (a reference run through the plant)
};
/// The facts of a dataset record, looked up by whoever holds the store; `field` names the id.
using DatasetFactsFn =
    std::function<Result<RecordFacts>(const RecordSection& record, const std::string& field)>;

/// Checks that every record of an identify job shares one unit and one step and is long enough
/// for the model (engine::MinRecordSamples at rknn.step); the status names the record. Dataset
/// records are looked up with `dataset_facts`, or skipped when it is empty.
Status CheckRecordsAgree(const JobSpec& spec, const DatasetFactsFn& dataset_facts);

/// Parses a spec document. Errors are kInvalidArgument with the field path ("plant.J_A").
Result<JobSpec> ParseJobSpec(const nlohmann::json& doc);

/// Parses JSON text; syntax errors name the line and column.
Result<nlohmann::json> ParseJsonText(const std::string& text, int max_depth = 64);

/// The spec as JSON with every default filled in (parsing it again gives the same spec).
nlohmann::json JobSpecToJson(const JobSpec& spec);

/// The filled-in default spec of every job type, by type name ({"simulate": {...}, ...}): what a
/// spec of only {"type": T} becomes (train_controller with "model": ""). Clients diff a job's
/// spec against it to show the parameters a run changed.
nlohmann::json JobSpecDefaults();
/// What each field of `spec`'s type accepts, as JSON Schema keywords nested like
/// JobSpecToJson's fields (an object's under "properties"): the ranges and names the parser
/// checks, for the OpenAPI document.
nlohmann::json JobSpecConstraints(const JobSpec& spec);

/// What the job lists read of a filled spec (JobSpecToJson), stored beside it at submission
/// (storage NewJob::digest_json) so that no list parses a spec: {"thresholds": {...},
/// "rknn": {"iterations": N}, "controller": {"iterations": N}}.
nlohmann::json SpecDigest(const nlohmann::json& spec);

/// The metric names a job of this type reports (for threshold validation), from
/// MetricCatalogue (metric_catalogue.h).
std::vector<std::string> MetricNames(JobType type);

/// Whether a larger value of the metric is better (accuracy, fit, improvement), from
/// MetricCatalogue; false for a name not in it.
bool HigherIsBetter(const std::string& metric);

}  // namespace jointlab::server
