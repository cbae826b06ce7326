// The runners of simulate, experiment and train-controller jobs.
#include <algorithm>
#include <cmath>
#include <type_traits>
#include <variant>

#include "job_common.h"
#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/metrics.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"

namespace jointlab::server::jobs {

using nlohmann::json;

namespace {

// The optimal input of stage 1 and the model's output on it, beside the trained network's
// (columns u_optimal, yhat_optimal; only when the training computed one).
void AddOptimalInput(const engine::ControllerResult& c, engine::Trajectory& t) {
  if (c.optimal_u.size() != c.r.size() || c.optimal_yhat.size() != c.r.size()) return;
  t.Add("u_optimal", c.optimal_u);
  t.Add("yhat_optimal", c.optimal_yhat);
}

// A training's report: how it ended (the last stage's optimiser), the path and each stage with
// the model-predicted figures on the reference's trajectory (in `unit`, `factor` per model unit).
json ControllerReportJson(const engine::ControllerResult& c, double factor,
                          const std::string& unit) {
  json j = OptimizerReportJson(c.report);
  j["training"] = c.stages.size() == 1 && c.stages[0].name == "cost" ? "cost" : "optimal_input";
  json stages = json::array();
  for (const engine::ControllerStage& s : c.stages) {
    json st = {{"stage", s.name},
               {"termination", engine::TerminationName(s.report.termination)},
               {"iterations", s.report.iterations},
               {"wall_s", s.report.wall_s},
               {"predicted_max_error_" + unit, s.predicted_max_error * factor},
               {"predicted_rmse_" + unit, s.predicted_rmse * factor}};
    if (!s.start.empty()) st["start"] = s.start;
    stages.push_back(std::move(st));
  }
  j["stages"] = stages;
  j["trajectory_s"] = c.trajectory_s;
  j["max_correction_" + unit] = c.controller.max_correction * factor;
  j["max_rate_" + unit + "_s"] = c.controller.max_rate * factor;
  return j;
}

// The grey-box model's fit: its stages and its coefficients under readable names.
json JointReportJson(const engine::JointModel& m, const engine::JointFitReport& r) {
  json physical = json::object();
  for (const auto& [name, v] : m.Physical()) physical[name] = v;
  return {{"statement", r.statement},
          {"drive_states", m.drive_states},
          {"linear_stage", OptimizerReportJson(r.linear)},
          {"restart_objective", r.restart_objective},
          {"restart_kept", r.restart_kept},
          {"full_fit", OptimizerReportJson(r.full)},
          {"physical", physical}};
}

// A run whose state stopped being finite fails, naming when.
Status CheckFinite(const engine::PlantRun& run) {
  for (size_t k = 0; k < run.phi_A.size(); ++k)
    if (!std::isfinite(run.phi_A[k]))
      return Status(StatusCode::kDiverged,
                    "diverged: the joint's state is no longer finite at t = " +
                        std::to_string(static_cast<double>(k) * run.dt) + " s");
  return Status::Ok();
}

// The controller's options with the spec's bounds in the model's unit (figure unit / factor);
// a bound named in the other kind of unit is refused naming it.
Result<engine::ControllerOptions> WithBounds(const JobSpec& spec, Unit unit) {
  engine::ControllerOptions c = spec.controller;
  const bool angle = unit == Unit::kRad || unit == Unit::kDeg;
  const JobSpec::Bounds& b = spec.bounds;
  if (angle && (b.max_correction_mm > 0 || b.max_rate_mm_s > 0))
    return Status::Invalid(
        b.max_correction_mm > 0 ? "controller.max_correction_mm" : "controller.max_rate_mm_s",
        "the model is of an angle: give the bound in degrees (_deg)");
  if (!angle && (b.max_correction_deg > 0 || b.max_rate_deg_s > 0))
    return Status::Invalid(
        b.max_correction_deg > 0 ? "controller.max_correction_deg" : "controller.max_rate_deg_s",
        "the model is of a linear axis: give the bound in millimetres (_mm)");
  const double f = FigureFactor(unit);
  c.max_correction = (angle ? b.max_correction_deg : b.max_correction_mm) / f;
  c.max_rate = (angle ? b.max_rate_deg_s : b.max_rate_mm_s) / f;
  return c;
}

}  // namespace

Result<JobOutput> RunSimulate(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  const double dt = spec.plant_options.control_period;
  auto r = engine::SampleReference(spec.reference.spec, dt);
  if (!r.ok()) return r.status().WithFieldPrefix("reference");
  std::vector<double> u = *r;
  size_t saturated = 0, applied = 0;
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
    u = c->Apply(r_long, dt, from, r->size(), &saturated);
    u.resize(r->size());
    applied = r->size() > from ? r->size() - from : 0;
  }
  if (ctx.on_progress) ctx.on_progress({"simulate", 0, 0.0, 0, ""});
  const engine::PlantRun run = plant->Simulate(u, spec.load_torque ? &*spec.load_torque : nullptr,
                                               engine::PlantState{}, PlantRelay(ctx, "simulate"));
  if (run.cancelled) return Status(StatusCode::kCancelled, "cancelled during the simulation");
  JL_RETURN_IF_ERROR(CheckFinite(run));
  JobOutput out;
  const engine::SampleWindow w = engine::WindowOf(spec.apply_from, 1e300, dt, run.size());
  const engine::ErrorStats e = engine::ErrorOver(*r, run.phi_A, w);
  out.metrics.push_back({"tracking_max_error_deg", e.max_deg});
  out.metrics.push_back({"tracking_rmse_deg", e.rms_deg});
  if (!spec.controller_model.empty())
    out.metrics.push_back(
        {"controller_saturated_fraction",
         applied ? static_cast<double>(saturated) / static_cast<double>(applied) : 0.0});
  out.trajectories.push_back(RunTrajectory("run", *r, run));
  out.timing.push_back({"simulate_s", Seconds(t0, Clock::now())});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

// The experiment's reports: both optimisers', the linear model's, the model the controller went
// through, the guard's decision and the identification's attempts.
void AddExperimentReports(const engine::ExperimentResult& r, const JobSpec& spec, JobOutput& out) {
  out.reports["rknn"] = OptimizerReportJson(r.identification.report);
  {
    const engine::LinearOeModel& lin = r.linear.model.linear;
    std::vector<double> holdout_deg;
    for (double v : r.linear.order_holdout_rmse) holdout_deg.push_back(v * engine::kRadToDeg);
    out.reports["linear"] = {{"iterations", r.linear.report.iterations},
                             {"status", r.linear.report.status},
                             {"chosen_on_holdout", !holdout_deg.empty()},
                             {"holdout_rmse_deg_by_order", holdout_deg},
                             {"order", lin.order},
                             {"b", lin.b},
                             {"f", lin.f},
                             {"dc_gain", lin.DcGain()}};
  }
  out.reports["controller"] = ControllerReportJson(r.controller, engine::kRadToDeg, "deg");
  out.reports["joint"] = JointReportJson(r.joint.model, r.joint.report);
  out.reports["model"] = {{"kind", r.through_joint    ? "joint"
                                   : r.through_linear ? "linear_rknn"
                                                      : "rknn"},
                          {"linear_order", r.linear.model.linear.order},
                          {"correction", false},
                          {"structure", spec.structure},
                          {"rknn_holdout_rmse_deg", r.rknn_holdout_rmse_deg},
                          {"linear_holdout_rmse_deg", r.linear_holdout_rmse_deg},
                          {"joint_holdout_rmse_deg", r.joint_holdout_rmse_deg},
                          {"statement", r.model_statement}};
  out.reports["guard"] = {{"controller_applied", r.controller_applied}, {"reason", r.guard_reason}};
  json warnings = json::array();
  for (const std::string* w : {&r.loop_warning, &r.gain_warning})
    if (!w->empty()) warnings.push_back(*w);
  if (!warnings.empty()) out.reports["warnings"] = warnings;
  out.reports["identification"] = {{"attempts", r.identify_attempts},
                                   {"seed", r.identify_seed},
                                   {"free_run_gap_deg", r.plausibility_gap_deg},
                                   {"free_run_limit_deg", r.plausibility_limit_deg}};
  if (r.rknn_race_bar_deg > 0.0 || !r.rknn_race.empty()) {
    json checks = json::array();
    for (const auto& [stage, v] : r.rknn_race)
      checks.push_back({{"stage", stage}, {"holdout_rmse_deg", v}});
    out.reports["identification"]["race"] = {{"checks", checks},
                                             {"bar_deg", r.rknn_race_bar_deg},
                                             {"stopped", !r.rknn_race_stop.empty()},
                                             {"reason", r.rknn_race_stop}};
  }
}

Result<JobOutput> RunExperimentJob(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  std::vector<double> r, preview;
  JL_RETURN_IF_ERROR(SampleWithPreview(spec, spec.controller.preview * spec.rknn.step, r, preview));
  engine::ExperimentOptions xo;
  xo.phases = spec.phases;
  xo.rknn = spec.rknn;
  auto bounded = WithBounds(spec, Unit::kRad);
  if (!bounded.ok()) return bounded.status();
  xo.controller = *bounded;
  xo.structure = spec.structure == "rknn"     ? engine::ExperimentStructure::kRknn
                 : spec.structure == "linear" ? engine::ExperimentStructure::kLinear
                 : spec.structure == "joint"  ? engine::ExperimentStructure::kJoint
                                              : engine::ExperimentStructure::kAuto;
  xo.joint = spec.joint;
  xo.linear_order = spec.linear.linear_order;
  xo.linear_iterations = spec.linear.linear_iterations;
  xo.threads = spec.threads > 0 ? spec.threads : std::max(1, ctx.threads);
  auto x = engine::RunExperiment(
      *plant, r, preview, spec.load_torque ? &*spec.load_torque : nullptr, xo,
      engine::ExperimentCallbacks{PlantRelay(ctx, "baseline"), Relay(ctx, "identify"),
                                  Relay(ctx, "controller", xo.controller.ProgressTotal()),
                                  PlantRelay(ctx, "run")});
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
    AddOptimalInput(x->controller, t);
    out.trajectories.push_back(std::move(t));
  }
  out.models.push_back(RknnToOutput(x->identification.model));
  out.models.push_back(
      ControllerToOutput(x->controller.controller, Unit::kRad, spec.plant_options.control_period));
  // The linear model last: the RKNN and the controller keep their places for clients.
  out.models.push_back(LinearNeuralToOutput(x->linear.model, Unit::kRad));
  out.models.push_back(JointToOutput(x->joint.model, Unit::kRad));
  AddExperimentReports(*x, spec, out);
  out.timing.push_back({"plant_s", x->plant_s});
  out.timing.push_back({"identify_s", x->identify_s});
  out.timing.push_back({"linear_s", x->linear_s});
  out.timing.push_back({"joint_s", x->joint_s});
  out.timing.push_back({"controller_s", x->controller_s});
  out.timing.push_back({"train_s", x->identify_s + x->controller_s});
  out.timing.push_back({"phase_budget_s", spec.phases.apply_from - spec.phases.measure_to});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

// The reference a controller is trained on, with its preview, in the model's unit: a generated
// one (radians) scaled to it, samples taken as they are. unit_per_rad is 0 for a linear axis.
Status TrainingReference(const JobSpec& spec, double step, Unit unit, std::vector<double>& r,
                         double& unit_per_rad) {
  const double dt = spec.plant_options.control_period;
  std::vector<double> preview;
  JL_RETURN_IF_ERROR(SampleWithPreview(spec, spec.controller.preview * step, r, preview));
  if (spec.controller.preview * step >= static_cast<double>(r.size()) * dt)
    return Status::Invalid("controller.preview",
                           "reaches past the reference (N4 * model step >= its duration)");
  r.insert(r.end(), preview.begin(), preview.end());
  // A generated reference comes in radians; samples (a dataset's column) are in the model's unit.
  const bool angle = unit == Unit::kRad || unit == Unit::kDeg;
  unit_per_rad = unit == Unit::kRad ? 1.0 : unit == Unit::kDeg ? engine::kRadToDeg : 0.0;
  if (spec.reference.spec.kind != engine::ReferenceKind::kSamples) {
    if (!angle)
      return Status::Invalid(
          "reference", std::string("the model is of a linear axis (") + UnitName(unit) +
                           "): give the reference as samples or a dataset in " + UnitName(unit));
    for (double& v : r) v *= unit_per_rad;
  }
  return Status::Ok();
}

Result<JobOutput> RunTrainController(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  if (!ctx.load_model)
    return Status::Invalid("model", "no model store to load '" + spec.model + "' from");
  auto stored = ctx.load_model(spec.model);
  if (!stored.ok()) return Status::Invalid("model", stored.status().message());
  Unit unit = Unit::kRad;
  auto model = TrainingModelFromOutput(*stored, unit);
  if (!model.ok()) return Status::Invalid("model", model.status().message());
  const double step = std::visit(
      [](const auto& m) {
        using M = std::decay_t<decltype(m)>;
        if constexpr (std::is_same_v<M, engine::RknnModel>)
          return m.scaling.step;
        else
          return m.Step();
      },
      *model);
  const double dt = spec.plant_options.control_period;
  std::vector<double> r;
  double unit_per_rad = 0.0;
  JL_RETURN_IF_ERROR(TrainingReference(spec, step, unit, r, unit_per_rad));
  auto bounded = WithBounds(spec, unit);
  if (!bounded.ok()) return bounded.status();
  auto c = engine::TrainController(
      *model, r, dt, *bounded, Relay(ctx, "controller", bounded->ProgressTotal()), unit_per_rad);
  if (!c.ok()) return c.status().WithFieldPrefix("controller");
  if (c->report.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during controller training");
  JobOutput out;
  const std::string suffix = std::string("_") + FigureUnitName(unit);
  const double factor = FigureFactor(unit);
  out.metrics.push_back(
      {"controller_predicted_max_error" + suffix, c->predicted_max_error * factor});
  out.metrics.push_back({"controller_predicted_rmse" + suffix, c->predicted_rmse * factor});
  out.metrics.push_back(
      {"controller_passthrough_predicted_max_error" + suffix, c->passthrough_max_error * factor});
  out.metrics.push_back(
      {"controller_passthrough_predicted_rmse" + suffix, c->passthrough_rmse * factor});
  out.metrics.push_back({"controller_iterations", c->report.iterations});
  out.metrics.push_back({"controller_final_objective", c->report.final_objective});
  engine::Trajectory t;
  t.name = "controller_training";
  t.dt = c->dt;
  t.Add("t", engine::TimeColumn(c->r.size(), c->dt));
  t.Add("r", c->r);
  t.Add("u", c->u);
  t.Add("yhat", c->yhat);
  AddOptimalInput(*c, t);
  out.trajectories.push_back(std::move(t));
  out.models.push_back(ControllerToOutput(c->controller, unit, spec.plant_options.control_period));
  out.reports["controller"] = ControllerReportJson(*c, factor, FigureUnitName(unit));
  // Which model the controller was trained through, in words as well.
  json through = {{"model", spec.model}, {"kind", stored->kind}};
  if (const auto* ln = std::get_if<engine::LinearNeuralModel>(&*model)) {
    through["linear_order"] = ln->linear.order;
    through["neural_active"] = ln->neural_active;
    through["statement"] =
        std::string("trained through the linear + neural model ") + spec.model + " (OE(" +
        std::to_string(ln->linear.order) + ")" +
        (ln->neural_active ? " with its neural correction" : ", its correction off") + ")";
  } else if (std::holds_alternative<engine::JointModel>(*model)) {
    through["statement"] = "trained through the grey-box joint model " + spec.model;
  } else {
    through["statement"] = "trained through the RKNN " + spec.model;
  }
  out.reports["model"] = through;
  out.reports["unit"] = {{"data", UnitName(unit)}, {"figures", FigureUnitName(unit)}};
  out.timing.push_back({"controller_s", c->report.wall_s});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace jointlab::server::jobs
