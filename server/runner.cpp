#include "runner.h"

#include <chrono>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"
#include "jointlab/engine/version.h"

namespace jointlab::server {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

engine::Trajectory RunTrajectory(const std::string& name, const std::vector<double>& r,
                                 const engine::PlantRun& run) {
  engine::Trajectory t;
  t.name = name;
  t.dt = run.dt;
  t.Add("t", engine::TimeColumn(run.size(), run.dt));
  t.Add("r", r);
  t.Add("u", run.u);
  t.Add("y", run.phi_A);
  t.Add("phi_M", run.phi_M);
  t.Add("w_M", run.w_M);
  t.Add("w_A", run.w_A);
  t.Add("tau_M", run.tau_M);
  return t;
}

Result<JobOutput> RunSimulate(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  const double dt = spec.plant_options.control_period;
  auto r = engine::SampleReference(spec.reference.spec, dt);
  if (!r.ok()) return r.status().WithFieldPrefix("reference");
  std::vector<double> u = *r;
  if (!spec.controller_model.empty())
    return Status::Invalid("controller", "controller models are not supported yet");
  if (ctx.on_progress) ctx.on_progress({"simulate", 0, 0.0});
  const engine::PlantRun run = plant->Simulate(u, spec.load_torque ? &*spec.load_torque : nullptr);
  JobOutput out;
  const engine::SampleWindow w = engine::WindowOf(spec.apply_from, 1e300, dt, run.size());
  const engine::ErrorStats e = engine::ErrorOver(*r, run.phi_A, w);
  out.metrics.push_back({"tracking_max_error_deg", e.max_deg});
  out.metrics.push_back({"tracking_rmse_deg", e.rms_deg});
  out.trajectories.push_back(RunTrajectory("run", *r, run));
  out.timing.push_back({"simulate_s", Seconds(t0, Clock::now())});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace

Result<JobOutput> RunJob(const JobSpec& spec, const RunContext& ctx) {
  if (!spec.reference.dataset_id.empty())
    return Status::Invalid("reference.id", "dataset references need the server's store (jointlab serve)");
  switch (spec.type) {
    case JobType::kSimulate: return RunSimulate(spec, ctx);
    case JobType::kIdentify:
    case JobType::kTrainController:
    case JobType::kExperiment:
      return Status(StatusCode::kFailedPrecondition,
                    std::string("job type ") + JobTypeName(spec.type) + " is not implemented yet", "type");
  }
  return Status(StatusCode::kInternal, "unknown job type");
}

std::vector<ThresholdResult> EvaluateThresholds(const JobSpec& spec, const JobOutput& out) {
  std::vector<ThresholdResult> res;
  for (const Threshold& t : spec.thresholds) {
    ThresholdResult r{t, 0.0, false, false};
    for (const auto& [name, value] : out.metrics)
      if (name == t.metric) {
        r.found = true;
        r.value = value;
      }
    r.passed = r.found && (t.upper ? r.value <= t.limit : r.value >= t.limit);
    res.push_back(r);
  }
  return res;
}

json Versions() {
  const engine::LibraryVersions v = engine::Versions();
  return {{"jointlab", v.jointlab}, {"ipopt", v.ipopt}, {"eigen", v.eigen}};
}

json ResultDocument(const std::string& id, const JobSpec& spec, const JobOutput& out,
                    const std::string& status) {
  json doc;
  doc["id"] = id;
  doc["type"] = JobTypeName(spec.type);
  doc["status"] = status;
  doc["spec"] = JobSpecToJson(spec);
  json metrics = json::object();
  for (const auto& [k, v] : out.metrics) metrics[k] = v;
  doc["metrics"] = metrics;
  json trajs = json::array();
  for (const engine::Trajectory& t : out.trajectories)
    trajs.push_back({{"name", t.name}, {"dt", t.dt}, {"columns", t.columns}, {"samples", t.samples()}});
  doc["trajectories"] = trajs;
  json models = json::array();
  for (const ModelOutput& m : out.models) models.push_back({{"id", m.id}, {"kind", m.kind}});
  doc["models"] = models;
  json th = json::object();
  for (const ThresholdResult& r : EvaluateThresholds(spec, out)) {
    json e = {{"limit", r.threshold.limit}, {"passed", r.passed},
              {"kind", r.threshold.upper ? "max" : "min"}};
    e["value"] = r.found ? json(r.value) : json(nullptr);
    th[r.threshold.metric] = e;
  }
  doc["thresholds"] = th;
  json timing = json::object();
  for (const auto& [k, v] : out.timing) timing[k] = v;
  doc["timing"] = timing;
  if (!out.reports.empty()) doc["reports"] = out.reports;
  doc["versions"] = Versions();
  return doc;
}

}  // namespace jointlab::server
