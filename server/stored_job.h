// What a worker does with one claimed job, as functions of a spec and a Store: resolving stored
// inputs (datasets, trajectories of finished jobs, models), checking references at submission,
// running the engine and turning its output into one storage::JobOutcome.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::server {

/// A stored series named by an id in a spec: a dataset id ("01h...") or "JOBID/TRAJECTORY", the
/// trajectory of a finished job.
struct SeriesRef {
  std::string dataset_id;  ///< set for a dataset
  std::string job_id;      ///< set (with trajectory) for a job's trajectory
  std::string trajectory;
};

/// Splits a reference id; kInvalidArgument naming `field` when it is neither form.
Result<SeriesRef> ParseSeriesRef(const std::string& id, const std::string& field);

/// Checks, without loading any samples, that every stored thing the spec names exists and has
/// the columns the job needs: reference/data datasets or trajectories and model ids
/// (`controller` of a simulate job, `model` of a train_controller job, with the right kind).
/// kInvalidArgument naming the field ("reference.id", "data.id", "model") otherwise.
Status CheckStoredReferences(const JobSpec& spec, storage::Store& store);

/// The ids of the stored things the spec names (datasets, models, the jobs whose trajectories it
/// reads), each once: what must still exist when the job is created (storage::NewJob::requires).
std::vector<std::string> StoredReferenceIds(const JobSpec& spec);

/// The spec with every stored series filled in as samples: a dataset reference becomes a
/// `samples` reference (column `r` if the dataset has one, else `u`, at the dataset's dt); a
/// dataset `data` of an identify job becomes samples of its `u` and `y` columns. The result is
/// validated again as a whole (durations, windows). Errors name the spec field.
Result<JobSpec> ResolveStoredInputs(const JobSpec& spec, storage::Store& store);

/// A stored model in the runner's form (structure and scaling parsed from their JSON text).
Result<ModelOutput> ModelFromRecord(const storage::Model& m);

/// The error object of the API: {"code", "message", "field"} ("field" only when set).
nlohmann::json StatusToErrorJson(const Status& st);

/// A standard plot rendered at the end of a job (stored as the artifact `name`.png).
struct RenderedPlot {
  std::string name;   ///< "tracking", "error", ...
  std::string title;  ///< the figure's title
  int width = 0, height = 0;
  std::vector<uint8_t> png;
};

/// Everything CompleteJob needs from a successful run: result document (with the job id and the
/// model ids assigned here, and the list of `plots`), metrics, trajectories (column-major),
/// models and the plots as PNG artifacts. `spec` is the job as submitted (dataset references
/// kept), `now` the clock used for model ids.
storage::JobOutcome SucceededOutcome(const std::string& job_id, const JobSpec& spec, JobOutput out,
                                     double now, std::vector<RenderedPlot> plots = {});

/// The objectives a job's optimisers reported, in order, per phase and stage (thread-safe): at
/// most kPointsPerStage of each (a long run keeps every 2nd, 4th... report) and kMaxStages
/// stages. Kept in the document of a job that is cancelled or fails, so that its page still
/// shows how far the fits had come.
class ProgressHistory {
 public:
  static constexpr size_t kPointsPerStage = 1000;
  static constexpr size_t kMaxStages = 16;
  /// Records p when it carries an objective (plant runs do not).
  void Add(const Progress& p);
  bool Empty() const;
  /// [{"phase", "stage", "iteration": [...], "objective": [...]}]: one entry per phase and stage
  /// (fits that run side by side report in turns), in the order they first reported.
  nlohmann::json Json() const;

 private:
  struct Stage {
    std::string phase, stage;
    int64_t seen = 0, stride = 1;
    std::vector<int> iteration;
    std::vector<double> objective;
  };
  mutable std::mutex mu_;
  std::vector<Stage> stages_;
};

/// The outcome of a run that ended with `st`: cancelled for kCancelled, failed otherwise; the
/// result document is {"id", "type", "status", "error": {...}}, with "progress_history" when
/// `history` holds any report.
storage::JobOutcome UnsuccessfulOutcome(const std::string& job_id, const std::string& type,
                                        const Status& st, const ProgressHistory* history = nullptr);

/// How RunStoredJob reports and stops.
struct StoredJobHooks {
  /// Progress of the run (called from the running thread); may be empty.
  std::function<void(const Progress&)> on_progress;
  /// Set to stop the run at its next safe point.
  const std::atomic<bool>* cancel = nullptr;
  /// Renders the standard plots of a successful run (spec as run, its output); may be empty.
  std::function<std::vector<RenderedPlot>(const JobSpec&, const JobOutput&)> render_plots;
  /// Threads a job gets when its spec leaves them to the runner, >= 1.
  int threads = 1;
};

/// Parses the stored spec of `job`, resolves its stored inputs, runs it and returns its outcome
/// (never an error: a failure is a failed outcome). `cancelled_by_stop`, when given, is set when
/// the run stopped on the cancel flag (the caller decides whether that is a user's cancel or a
/// shutdown).
storage::JobOutcome RunStoredJob(const storage::JobRecord& job, storage::Store& store,
                                 const StoredJobHooks& hooks, double now_for_ids,
                                 bool* cancelled_by_stop = nullptr);

}  // namespace jointlab::server
