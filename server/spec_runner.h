// Runs one job spec with the engine, in this process, and gathers what the job produced.
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/trajectory.h"
#include "jointlab/status.h"
#include "model_io.h"
#include "spec.h"

namespace jointlab::server {

/// Everything one job produced.
struct JobOutput {
  std::vector<std::pair<std::string, double>> metrics;  ///< in report order
  std::vector<engine::Trajectory> trajectories;
  std::vector<ModelOutput> models;
  std::vector<std::pair<std::string, double>> timing;  ///< "identify_s", ..., "total_s"
  nlohmann::json reports = nlohmann::json::object();   ///< training reports by name
};

/// Progress of a running job.
struct Progress {
  std::string phase;       ///< "simulate", "baseline", "identify", "controller", "run", ...
  int iteration = 0;       ///< optimiser iteration, or control period reached in a plant run
  double objective = 0.0;  ///< NaN for plant runs
  int64_t total = 0;       ///< control periods of a plant run (0: not known here)
  /// Which fit the objective is of, where a phase runs several ("grey-box", "linear + neural",
  /// "RKNN"); "" for one.
  std::string stage;
};

/// What a job may ask of whoever runs it.
struct RunContext {
  /// Called at least once per optimiser iteration; may be empty.
  std::function<void(const Progress&)> on_progress;
  /// Set to stop the job at the next safe point (cancelled status).
  const std::atomic<bool>* cancel = nullptr;
  /// Loads a stored model by id (kNotFound if there is none); may be empty.
  std::function<Result<ModelOutput>(const std::string& id)> load_model;
  /// Threads a job whose spec says `threads: 0` gets, >= 1.
  int threads = 1;
};

/// Runs the job. A bad reference to stored data is kInvalidArgument naming the field.
Result<JobOutput> RunJob(const JobSpec& spec, const RunContext& ctx);

/// Threshold verdicts for the metrics of an output.
struct ThresholdResult {
  Threshold threshold;
  double value = 0.0;
  bool found = false;
  bool passed = false;
};
std::vector<ThresholdResult> EvaluateThresholds(const JobSpec& spec, const JobOutput& out);

/// The result document of interface.md ("id", "type", "status", "spec", "metrics", ...).
nlohmann::json ResultDocument(const std::string& id, const JobSpec& spec, const JobOutput& out,
                              const std::string& status);

/// Library versions ("jointlab", "ipopt", "eigen").
nlohmann::json Versions();

}  // namespace jointlab::server
