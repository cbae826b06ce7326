#include "job_common.h"

#include <algorithm>
#include <cmath>

#include "jointlab/engine/reference.h"

namespace jointlab::server::jobs {

using nlohmann::json;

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

Result<engine::ControllerModel> LoadController(const std::string& id, const RunContext& ctx,
                                               const char* field) {
  if (!ctx.load_model) return Status::Invalid(field, "no model store to load '" + id + "' from");
  auto m = ctx.load_model(id);
  if (!m.ok()) return Status::Invalid(field, m.status().message());
  auto c = ControllerFromOutput(*m);
  if (!c.ok()) return Status::Invalid(field, c.status().message());
  return c;
}

// A cancellation-aware progress relay for the optimiser.
engine::IterationCallback Relay(const RunContext& ctx, const std::string& phase, int64_t total) {
  return [&ctx, phase, total](int it, double obj) {
    if (ctx.on_progress) ctx.on_progress({phase, it, obj, total, ""});
    return !(ctx.cancel && ctx.cancel->load());
  };
}

// The same for a plant run: the iteration is the control period reached, of `total`.
engine::PeriodCallback PlantRelay(const RunContext& ctx, const std::string& phase) {
  return [&ctx, phase](size_t done, size_t total) {
    if (ctx.on_progress)
      ctx.on_progress({phase, static_cast<int>(std::min<size_t>(done, 2000000000)), std::nan(""),
                       static_cast<int64_t>(total), ""});
    return !(ctx.cancel && ctx.cancel->load());
  };
}

json OptimizerReportJson(const engine::OptimizerReport& r) {
  return {{"method", r.method == engine::OptimizerMethod::kIpopt ? "ipopt" : "lbfgs"},
          {"termination", engine::TerminationName(r.termination)},
          {"summary", r.BriefReport()},
          {"iterations", r.iterations},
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

}  // namespace jointlab::server::jobs
