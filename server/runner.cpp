#include "runner.h"

#include <chrono>
#include <optional>

#include "jointlab/engine/identify.h"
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

json OptimizerReportJson(const engine::OptimizerReport& r) {
  return {{"iterations", r.iterations},
          {"evaluations", r.evaluations},
          {"initial_objective", r.initial_objective},
          {"final_objective", r.final_objective},
          {"status", r.status},
          {"converged", r.converged},
          {"cancelled", r.cancelled},
          {"wall_s", r.wall_s},
          {"evaluation_s", r.evaluation_s},
          {"optimizer_overhead_s", r.wall_s - r.evaluation_s},
          {"objective_history", r.objective_history}};
}

ModelOutput RknnToOutput(const engine::RknnModel& m) {
  ModelOutput o;
  o.kind = "rknn";
  o.structure = {{"states", m.shape.states},
                 {"hidden", {{"f", m.shape.hidden_f}, {"h", m.shape.hidden_h}, {"i", m.shape.hidden_i}}},
                 {"n1", m.shape.n1},
                 {"n2", m.shape.n2},
                 {"layout", "[i, f, h]; each MLP [W_h (column-major), b_h, W_o (column-major), b_o]"}};
  o.scaling = {{"angle_rad", m.scaling.angle}, {"step_s", m.scaling.step}, {"time_scale_s", m.scaling.time_scale}};
  o.weights.assign(m.theta.data(), m.theta.data() + m.theta.size());
  return o;
}

engine::Trajectory FitTrajectory(const std::string& name, const engine::ModelFit& f, double t0) {
  engine::Trajectory t;
  t.name = name;
  t.dt = f.dt;
  std::vector<double> time = engine::TimeColumn(f.u.size(), f.dt);
  for (double& v : time) v += t0;
  t.Add("t", std::move(time));
  t.Add("u", f.u);
  t.Add("y", f.y);
  t.Add("yhat", f.yhat);
  return t;
}

// A cancellation-aware progress relay for the optimiser.
engine::IterationCallback Relay(const RunContext& ctx, const std::string& phase) {
  return [&ctx, phase](int it, double obj) {
    if (ctx.on_progress) ctx.on_progress({phase, it, obj});
    return !(ctx.cancel && ctx.cancel->load());
  };
}

// Measured (u, y) of an identify job, plus the plant's whole run when the data comes from one.
struct Measured {
  double dt = 1e-3;
  std::vector<double> u, y;            // the fitted window
  std::vector<double> u_all, y_all;    // from the window's start to the end of the run (plant only)
  double window_s = 0.0;               // length of the window, s
  std::optional<engine::PlantRun> run;
  std::vector<double> r;
  double from = 0.0;
};

Result<Measured> MeasureForIdentify(const JobSpec& spec) {
  Measured m;
  if (spec.data.kind == DataSection::Kind::kSamples) {
    m.dt = spec.data.dt;
    m.u = spec.data.u;
    m.y = spec.data.y;
    m.window_s = static_cast<double>(m.u.size()) * m.dt;
    return m;
  }
  if (spec.data.kind == DataSection::Kind::kDataset)
    return Status::Invalid("data.id", "dataset references need the server's store (jointlab serve)");
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  m.dt = spec.plant_options.control_period;
  auto r = engine::SampleReference(spec.reference.spec, m.dt);
  if (!r.ok()) return r.status().WithFieldPrefix("reference");
  m.r = *r;
  m.run = plant->Simulate(*r, spec.load_torque ? &*spec.load_torque : nullptr);
  const engine::SampleWindow w = engine::WindowOf(spec.data.from, spec.data.to, m.dt, r->size());
  m.from = static_cast<double>(w.begin) * m.dt;
  const auto b = static_cast<std::ptrdiff_t>(w.begin), e = static_cast<std::ptrdiff_t>(w.end);
  m.u.assign(m.run->u.begin() + b, m.run->u.begin() + e);
  m.y.assign(m.run->phi_A.begin() + b, m.run->phi_A.begin() + e);
  m.u_all.assign(m.run->u.begin() + b, m.run->u.end());
  m.y_all.assign(m.run->phi_A.begin() + b, m.run->phi_A.end());
  m.window_s = static_cast<double>(w.end - w.begin) * m.dt;
  return m;
}

Result<JobOutput> RunIdentify(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto meas = MeasureForIdentify(spec);
  if (!meas.ok()) return meas.status();
  JobOutput out;
  const auto t1 = Clock::now();
  auto id = engine::Identify(meas->u, meas->y, meas->dt, spec.rknn, Relay(ctx, "identify"));
  if (!id.ok()) return id.status().WithFieldPrefix(id.status().field().rfind("data", 0) == 0 ? "" : "rknn");
  if (id->report.cancelled) return Status(StatusCode::kCancelled, "cancelled during identification");
  const auto t2 = Clock::now();
  auto fit = engine::EvaluateModel(id->model, meas->u, meas->y, meas->dt);
  if (!fit.ok()) return fit.status().WithFieldPrefix("data");
  out.metrics.push_back({"rknn_max_error_deg", fit->max_error_deg});
  out.metrics.push_back({"rknn_rmse_deg", fit->rmse_deg});
  out.metrics.push_back({"rknn_accuracy", fit->accuracy});
  out.metrics.push_back({"rknn_fit_percent", fit->fit_percent});
  out.trajectories.push_back(FitTrajectory("identification", *fit, meas->from));
  if (meas->u_all.size() > meas->u.size() + 1) {
    auto ex = engine::EvaluateModel(id->model, meas->u_all, meas->y_all, meas->dt, meas->window_s);
    if (ex.ok()) {
      out.metrics.push_back({"rknn_extrapolation_max_error_deg", ex->max_error_deg});
      out.metrics.push_back({"rknn_extrapolation_rmse_deg", ex->rmse_deg});
      out.trajectories.push_back(FitTrajectory("extrapolation", *ex, meas->from));
    }
  }
  if (spec.validation) {
    std::vector<double> vu, vy;
    double vdt = spec.validation->dt;
    if (spec.validation->samples) {
      vu = spec.validation->u;
      vy = spec.validation->y;
    } else {
      auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
      if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
      vdt = spec.plant_options.control_period;
      auto r = engine::SampleReference(spec.validation->reference.spec, vdt);
      if (!r.ok()) return r.status().WithFieldPrefix("validation.reference");
      const engine::PlantRun run = plant->Simulate(*r, spec.load_torque ? &*spec.load_torque : nullptr);
      vu = run.u;
      vy = run.phi_A;
    }
    auto v = engine::EvaluateModel(id->model, vu, vy, vdt);
    if (!v.ok()) return v.status().WithFieldPrefix("validation");
    out.metrics.push_back({"rknn_validation_max_error_deg", v->max_error_deg});
    out.metrics.push_back({"rknn_validation_rmse_deg", v->rmse_deg});
    out.metrics.push_back({"rknn_validation_accuracy", v->accuracy});
    out.metrics.push_back({"rknn_validation_fit_percent", v->fit_percent});
    out.trajectories.push_back(FitTrajectory("validation", *v, 0.0));
  }
  out.metrics.push_back({"rknn_iterations", id->report.iterations});
  out.metrics.push_back({"rknn_final_objective", id->report.final_objective});
  if (meas->run) out.trajectories.push_back(RunTrajectory("run", meas->r, *meas->run));
  out.models.push_back(RknnToOutput(id->model));
  out.reports["rknn"] = OptimizerReportJson(id->report);
  out.timing.push_back({"measure_s", Seconds(t0, t1)});
  out.timing.push_back({"identify_s", Seconds(t1, t2)});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace

Result<JobOutput> RunJob(const JobSpec& spec, const RunContext& ctx) {
  if (!spec.reference.dataset_id.empty())
    return Status::Invalid("reference.id", "dataset references need the server's store (jointlab serve)");
  switch (spec.type) {
    case JobType::kSimulate: return RunSimulate(spec, ctx);
    case JobType::kIdentify: return RunIdentify(spec, ctx);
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
