// What the job runners (spec_runner.cpp's RunJob and the per-type runners) share: clocks,
// progress relays that carry the cancel flag, and trajectories and reports in the result's
// shapes. Private to server/.
#pragma once

#include <chrono>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/optimizer.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/trajectory.h"
#include "jointlab/status.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::server::jobs {

using Clock = std::chrono::steady_clock;

/// Seconds from a to b.
double Seconds(Clock::time_point a, Clock::time_point b);

/// A plant run as a trajectory: t, r, u, y (= phi_A), phi_M, w_M, w_A, tau_M at run.dt.
engine::Trajectory RunTrajectory(const std::string& name, const std::vector<double>& r,
                                 const engine::PlantRun& run);

/// A stored controller by id; a bad id is kInvalidArgument on `field`.
Result<engine::ControllerModel> LoadController(const std::string& id, const RunContext& ctx,
                                               const char* field);

/// A progress relay for an optimiser of `phase`: reports each iteration, returns false (stop)
/// once the context's cancel flag is set.
engine::IterationCallback Relay(const RunContext& ctx, const std::string& phase, int64_t total = 0);

/// The same for a plant run: the iteration is the control period reached, of `total`.
engine::PeriodCallback PlantRelay(const RunContext& ctx, const std::string& phase);

/// An optimiser's report as the job's `reports.*` object (method, termination, summary, ...).
nlohmann::json OptimizerReportJson(const engine::OptimizerReport& r);

/// A model fit as a trajectory: t (from t0, s), u, y, yhat at f.dt.
engine::Trajectory FitTrajectory(const std::string& name, const engine::ModelFit& f, double t0);

/// The job's reference sampled over its duration into `r`, and past it for a preview of
/// `horizon` s into `preview` (empty for a reference given as samples).
Status SampleWithPreview(const JobSpec& spec, double horizon, std::vector<double>& r,
                         std::vector<double>& preview);

/// The runners of each job type (identify_job.cpp, control_jobs.cpp).
Result<JobOutput> RunSimulate(const JobSpec& spec, const RunContext& ctx);
Result<JobOutput> RunIdentify(const JobSpec& spec, const RunContext& ctx);
Result<JobOutput> RunTrainController(const JobSpec& spec, const RunContext& ctx);
Result<JobOutput> RunExperimentJob(const JobSpec& spec, const RunContext& ctx);

}  // namespace jointlab::server::jobs
