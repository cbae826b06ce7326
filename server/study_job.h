// A study as a job: its document checked against the job specs it will make (before anything
// is queued), its children as store records (each child's digest says which configuration and
// seed it runs), what the children did read back from the store, and the study's outcome (the
// "study" object, the table as CSV and JSON, its plots).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/render/plot.h"
#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "jointlab/study/study.h"
#include "plots.h"

namespace jointlab::server {

/// The job type of a study.
inline constexpr const char* kStudyType = "study";

/// True when a spec document is a study's ({"type": "study", ...}).
bool IsStudyDocument(const nlohmann::json& doc);

/// A study ready to queue: parsed, its base checked, its seed fields found.
struct PreparedStudy {
  study::StudySpec spec;
  std::vector<std::string> seed_paths;  ///< every "seed" field of the base (filled)
  nlohmann::json filled;                ///< the study document with its base filled in
};

/// Parses and checks a study document: the base is a valid job spec; every value of every
/// parameter (a grid's values, a distribution's ends) gives a valid child, the error naming
/// "parameters.PATH" and the child's field; the objective and constraints are metrics of the
/// base's type; seeds need a seed field in the base. kInvalidArgument naming the path.
Result<PreparedStudy> PrepareStudy(const nlohmann::json& doc);

/// The stored spec of a study job, read back.
Result<PreparedStudy> LoadStudy(const std::string& spec_json);

/// The store records of the children of new configurations: indices `first_index` on, one per
/// seed, parent `study_id`, filled specs, digests with {"study": {"id", "configuration",
/// "seed", "parameters"}}. kInvalidArgument naming the configuration when a child does not parse
/// (a Bayesian proposal outside a field's range, say).
Result<std::vector<storage::NewJob>> ChildJobs(const PreparedStudy& study,
                                               const std::string& study_id,
                                               const std::vector<study::Configuration>& add,
                                               int first_index, int max_attempts);

/// The children of a study, grouped by configuration (index order), with their status, error
/// and (when succeeded) metrics. `cache` keeps what never changes again (a finished child's
/// record) across calls; may be null.
struct ChildCache {
  std::map<std::string, study::ChildState> ended;  ///< by job id
};
Result<std::vector<study::ConfigState>> ReadChildren(storage::Store& store,
                                                     const PreparedStudy& study,
                                                     const std::string& study_id,
                                                     ChildCache* cache = nullptr);

/// Draws a plot to PNG (the caller's renderer); empty: no plots.
using PlotDrawer = std::function<Result<std::vector<uint8_t>>(const render::PlotSpec&)>;

/// The study's plots: "study_parameters" (the objective's mean, min and max against each
/// parameter), "study_progress" (each configuration's mean in the order run, and the best so
/// far) and "study_seeds" (the best configuration's objective per seed, sorted), from the study
/// object alone (so they can be drawn again at another size).
std::vector<StandardPlot> StudyPlots(const study::StudySpec& spec, const nlohmann::json& object,
                                     int width = 1200, int height = 600);

/// The outcome of a study that ended: succeeded when a configuration has an objective value,
/// else failed ("no child succeeded: ..."); cancelled when `cancelled`. The result document
/// holds "study" (StudyObject), "thresholds" (the constraints against the best configuration),
/// "metrics" (study_best_objective, its interval, counts) and "plots"; artifacts: study.csv,
/// study.json and the plots' PNGs.
storage::JobOutcome StudyOutcome(const std::string& study_id, const PreparedStudy& study,
                                 const std::vector<study::ConfigState>& configs, bool cancelled,
                                 const PlotDrawer& draw);

/// Runs a study in this process, its children one after another (`jointlab run`): `run_child`
/// runs one child spec and says how it ended (status, error, metrics); `on_child` (may be
/// empty) hears of each as it ends; a set `cancel` stops before the next child. Returns the
/// configurations with their children (ids "local-N").
std::vector<study::ConfigState> RunStudyInProcess(
    const PreparedStudy& study,
    const std::function<study::ChildState(const nlohmann::json& child_spec)>& run_child,
    const std::function<void(const study::ChildState&, int done, int64_t total)>& on_child,
    const std::atomic<bool>* cancel = nullptr);

}  // namespace jointlab::server
