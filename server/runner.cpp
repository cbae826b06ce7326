#include "runner.h"

#include <chrono>
#include <cmath>
#include <optional>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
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

ModelOutput ControllerToOutput(const engine::ControllerModel& c) {
  ModelOutput o;
  o.kind = "controller";
  o.structure = {{"preview", c.preview},
                 {"hidden", c.hidden},
                 {"form", c.form == engine::ControllerForm::kResidual ? "residual" : "direct"},
                 {"layout", "MLP [W_h (column-major, hidden x (preview+1)), b_h, W_o, b_o]"}};
  o.scaling = {{"angle_rad", c.angle_scale}, {"step_s", c.step}};
  o.weights.assign(c.theta.data(), c.theta.data() + c.theta.size());
  return o;
}

Result<engine::ControllerModel> LoadController(const std::string& id, const RunContext& ctx,
                                               const char* field) {
  if (!ctx.load_model) return Status::Invalid(field, "no model store to load '" + id + "' from");
  auto m = ctx.load_model(id);
  if (!m.ok()) return Status::Invalid(field, m.status().message());
  auto c = ControllerFromOutput(*m);
  if (!c.ok()) return Status::Invalid(field, c.status().message());
  return c;
}

Result<JobOutput> RunSimulate(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  const double dt = spec.plant_options.control_period;
  auto r = engine::SampleReference(spec.reference.spec, dt);
  if (!r.ok()) return r.status().WithFieldPrefix("reference");
  std::vector<double> u = *r;
  if (!spec.controller_model.empty()) {
    auto c = LoadController(spec.controller_model, ctx, "controller");
    if (!c.ok()) return c.status();
    // The preview reads the reference past its end: sample it further where it is a function.
    std::vector<double> r_long = *r;
    if (spec.reference.spec.kind != engine::ReferenceKind::kSamples) {
      engine::ReferenceSpec longer = spec.reference.spec;
      longer.duration += c->Horizon() + 2 * dt;
      auto rl = engine::SampleReference(longer, dt);
      if (rl.ok()) r_long = *rl;
    }
    const size_t from = engine::WindowOf(spec.apply_from, 1e300, dt, r->size()).begin;
    u = c->Apply(r_long, dt, from, r->size());
    u.resize(r->size());
  }
  if (ctx.on_progress) ctx.on_progress({"simulate", 0, 0.0});
  const engine::PlantRun run = plant->Simulate(u, spec.load_torque ? &*spec.load_torque : nullptr,
                                               engine::PlantState{}, ctx.cancel);
  if (run.cancelled) return Status(StatusCode::kCancelled, "cancelled during the simulation");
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
  o.structure = {
      {"states", m.shape.states},
      {"hidden", {{"f", m.shape.hidden_f}, {"h", m.shape.hidden_h}, {"i", m.shape.hidden_i}}},
      {"n1", m.shape.n1},
      {"n2", m.shape.n2},
      {"layout", "[i, f, h]; each MLP [W_h (column-major), b_h, W_o (column-major), b_o]"}};
  o.scaling = {{"angle_rad", m.scaling.angle},
               {"step_s", m.scaling.step},
               {"time_scale_s", m.scaling.time_scale}};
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
  std::vector<double> u, y;          // the fitted window
  std::vector<double> u_all, y_all;  // from the window's start to the end of the run (plant only)
  double window_s = 0.0;             // length of the window, s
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
    return Status::Invalid("data.id",
                           "dataset references need the server's store (jointlab serve)");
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
  if (!id.ok())
    return id.status().WithFieldPrefix(id.status().field().rfind("data", 0) == 0 ? "" : "rknn");
  if (id->report.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during identification");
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
      const engine::PlantRun run =
          plant->Simulate(*r, spec.load_torque ? &*spec.load_torque : nullptr);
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

// The reference of a job, sampled over its duration, and past it for a preview of `horizon` s.
Status SampleWithPreview(const JobSpec& spec, double horizon, std::vector<double>& r,
                         std::vector<double>& preview) {
  const double dt = spec.plant_options.control_period;
  auto rr = engine::SampleReference(spec.reference.spec, dt);
  if (!rr.ok()) return rr.status().WithFieldPrefix("reference");
  r = std::move(*rr);
  preview.clear();
  if (spec.reference.spec.kind != engine::ReferenceKind::kSamples) {
    engine::ReferenceSpec longer = spec.reference.spec;
    longer.duration += horizon + 2 * dt;
    auto rl = engine::SampleReference(longer, dt);
    if (rl.ok() && rl->size() > r.size())
      preview.assign(rl->begin() + static_cast<std::ptrdiff_t>(r.size()), rl->end());
  }
  return Status::Ok();
}

Result<JobOutput> RunExperimentJob(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  std::vector<double> r, preview;
  JL_RETURN_IF_ERROR(SampleWithPreview(spec, spec.controller.preview * spec.rknn.step, r, preview));
  auto x = engine::RunExperiment(
      *plant, r, preview, spec.load_torque ? &*spec.load_torque : nullptr, spec.phases, spec.rknn,
      spec.controller, Relay(ctx, "identify"), Relay(ctx, "controller"));
  if (!x.ok()) return x.status();
  JobOutput out;
  out.metrics = x->metrics;
  engine::Trajectory run = RunTrajectory("run", r, x->run);
  run.Add("y_baseline", x->baseline.phi_A);
  run.Add("y_predicted", x->predicted);
  out.trajectories.push_back(std::move(run));
  out.trajectories.push_back(RunTrajectory("baseline", r, x->baseline));
  out.trajectories.push_back(FitTrajectory("identification", x->fit, spec.phases.measure_from));
  out.trajectories.push_back(
      FitTrajectory("extrapolation", x->extrapolation, spec.phases.measure_from));
  {
    engine::Trajectory t;
    t.name = "controller_training";
    t.dt = x->controller.dt;
    t.Add("t", engine::TimeColumn(x->controller.r.size(), x->controller.dt));
    t.Add("r", x->controller.r);
    t.Add("u", x->controller.u);
    t.Add("yhat", x->controller.yhat);
    out.trajectories.push_back(std::move(t));
  }
  out.models.push_back(RknnToOutput(x->identification.model));
  out.models.push_back(ControllerToOutput(x->controller.controller));
  out.reports["rknn"] = OptimizerReportJson(x->identification.report);
  out.reports["controller"] = OptimizerReportJson(x->controller.report);
  out.reports["guard"] = {{"controller_applied", x->controller_applied},
                          {"reason", x->guard_reason}};
  out.reports["identification"] = {{"attempts", x->identify_attempts},
                                   {"seed", x->identify_seed},
                                   {"free_run_gap_deg", x->plausibility_gap_deg},
                                   {"free_run_limit_deg", x->plausibility_limit_deg}};
  out.timing.push_back({"plant_s", x->plant_s});
  out.timing.push_back({"identify_s", x->identify_s});
  out.timing.push_back({"controller_s", x->controller_s});
  out.timing.push_back({"train_s", x->identify_s + x->controller_s});
  out.timing.push_back({"phase_budget_s", spec.phases.apply_from - spec.phases.measure_to});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

Result<JobOutput> RunTrainController(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  if (!ctx.load_model)
    return Status::Invalid("model", "no model store to load '" + spec.model + "' from");
  auto stored = ctx.load_model(spec.model);
  if (!stored.ok()) return Status::Invalid("model", stored.status().message());
  auto model = RknnFromOutput(*stored);
  if (!model.ok()) return Status::Invalid("model", model.status().message());
  const double dt = spec.plant_options.control_period;
  std::vector<double> r, preview;
  JL_RETURN_IF_ERROR(
      SampleWithPreview(spec, spec.controller.preview * model->scaling.step, r, preview));
  if (spec.controller.preview * model->scaling.step >= static_cast<double>(r.size()) * dt)
    return Status::Invalid("controller.preview",
                           "reaches past the reference (N4 * model step >= its duration)");
  r.insert(r.end(), preview.begin(), preview.end());
  auto c = engine::TrainController(*model, r, dt, spec.controller, Relay(ctx, "controller"));
  if (!c.ok()) return c.status().WithFieldPrefix("controller");
  if (c->report.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during controller training");
  JobOutput out;
  out.metrics.push_back({"controller_predicted_max_error_deg", c->predicted_max_error_deg});
  out.metrics.push_back({"controller_predicted_rmse_deg", c->predicted_rmse_deg});
  out.metrics.push_back({"controller_iterations", c->report.iterations});
  out.metrics.push_back({"controller_final_objective", c->report.final_objective});
  engine::Trajectory t;
  t.name = "controller_training";
  t.dt = c->dt;
  t.Add("t", engine::TimeColumn(c->r.size(), c->dt));
  t.Add("r", c->r);
  t.Add("u", c->u);
  t.Add("yhat", c->yhat);
  out.trajectories.push_back(std::move(t));
  out.models.push_back(ControllerToOutput(c->controller));
  out.reports["controller"] = OptimizerReportJson(c->report);
  out.timing.push_back({"controller_s", c->report.wall_s});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace

Result<engine::RknnModel> RknnFromOutput(const ModelOutput& m) {
  if (m.kind != "rknn") return Status::Invalid("kind", "is '" + m.kind + "', not an RKNN model");
  engine::RknnModel r;
  try {
    r.shape.states = m.structure.at("states").get<int>();
    r.shape.hidden_f = m.structure.at("hidden").at("f").get<int>();
    r.shape.hidden_h = m.structure.at("hidden").at("h").get<int>();
    r.shape.hidden_i = m.structure.at("hidden").at("i").get<int>();
    r.shape.n1 = m.structure.at("n1").get<int>();
    r.shape.n2 = m.structure.at("n2").get<int>();
    r.scaling.angle = m.scaling.at("angle_rad").get<double>();
    r.scaling.step = m.scaling.at("step_s").get<double>();
    r.scaling.time_scale = m.scaling.at("time_scale_s").get<double>();
  } catch (const json::exception& e) {
    return Status::Invalid("structure", std::string("malformed RKNN model: ") + e.what());
  }
  JL_RETURN_IF_ERROR(r.shape.Validate().WithFieldPrefix("structure"));
  JL_RETURN_IF_ERROR(r.scaling.Validate().WithFieldPrefix("scaling"));
  if (static_cast<int>(m.weights.size()) != r.shape.ParameterCount())
    return Status::Invalid("weights", "has " + std::to_string(m.weights.size()) +
                                          " values; the structure needs " +
                                          std::to_string(r.shape.ParameterCount()));
  r.theta = Eigen::Map<const Eigen::VectorXd>(m.weights.data(),
                                              static_cast<Eigen::Index>(m.weights.size()));
  return r;
}

Result<engine::ControllerModel> ControllerFromOutput(const ModelOutput& m) {
  if (m.kind != "controller")
    return Status::Invalid("kind", "is '" + m.kind + "', not a controller model");
  engine::ControllerModel c;
  try {
    c.preview = m.structure.at("preview").get<int>();
    c.hidden = m.structure.at("hidden").get<int>();
    const std::string form = m.structure.at("form").get<std::string>();
    if (form != "residual" && form != "direct")
      return Status::Invalid("structure.form", "must be residual or direct");
    c.form =
        form == "residual" ? engine::ControllerForm::kResidual : engine::ControllerForm::kDirect;
    c.angle_scale = m.scaling.at("angle_rad").get<double>();
    c.step = m.scaling.at("step_s").get<double>();
  } catch (const json::exception& e) {
    return Status::Invalid("structure", std::string("malformed controller model: ") + e.what());
  }
  if (c.preview < 1 || c.preview > 1000 || c.hidden < 1 || c.hidden > 512)
    return Status::Invalid("structure", "preview or hidden out of range");
  if (!(c.angle_scale > 0) || !(c.step > 0)) return Status::Invalid("scaling", "must be positive");
  if (static_cast<int>(m.weights.size()) != c.Shape().ParameterCount())
    return Status::Invalid("weights", "has " + std::to_string(m.weights.size()) +
                                          " values; the structure needs " +
                                          std::to_string(c.Shape().ParameterCount()));
  c.theta = Eigen::Map<const Eigen::VectorXd>(m.weights.data(),
                                              static_cast<Eigen::Index>(m.weights.size()));
  return c;
}

json ModelToJson(const ModelOutput& m) {
  return {{"id", m.id},
          {"kind", m.kind},
          {"structure", m.structure},
          {"scaling", m.scaling},
          {"weights", m.weights}};
}

Result<ModelOutput> ModelFromJson(const json& j) {
  ModelOutput m;
  try {
    m.id = j.value("id", "");
    m.kind = j.at("kind").get<std::string>();
    m.structure = j.at("structure");
    m.scaling = j.at("scaling");
    m.weights = j.at("weights").get<std::vector<double>>();
  } catch (const json::exception& e) {
    return Status::Invalid("", std::string("not a jointlab model document: ") + e.what());
  }
  for (double w : m.weights)
    if (!std::isfinite(w)) return Status::Invalid("weights", "must be finite numbers");
  return m;
}

Result<JobOutput> RunJob(const JobSpec& spec, const RunContext& ctx) {
  if (!spec.reference.dataset_id.empty())
    return Status::Invalid("reference.id",
                           "dataset references need the server's store (jointlab serve)");
  switch (spec.type) {
    case JobType::kSimulate:
      return RunSimulate(spec, ctx);
    case JobType::kIdentify:
      return RunIdentify(spec, ctx);
    case JobType::kTrainController:
      return RunTrainController(spec, ctx);
    case JobType::kExperiment:
      return RunExperimentJob(spec, ctx);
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
    trajs.push_back(
        {{"name", t.name}, {"dt", t.dt}, {"columns", t.columns}, {"samples", t.samples()}});
  doc["trajectories"] = trajs;
  json models = json::array();
  for (const ModelOutput& m : out.models) models.push_back({{"id", m.id}, {"kind", m.kind}});
  doc["models"] = models;
  json th = json::object();
  for (const ThresholdResult& r : EvaluateThresholds(spec, out)) {
    json e = {{"limit", r.threshold.limit},
              {"passed", r.passed},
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
