#include "jointlab/engine/experiment.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

}  // namespace

Status ExperimentPhases::Validate(double duration) const {
  auto bad = [](const char* f, const std::string& m) { return Status::Invalid(f, m); };
  for (auto [name, v] : {std::pair{"measure_from", measure_from},
                         {"measure_to", measure_to},
                         {"apply_from", apply_from},
                         {"window_to", window_to},
                         {"settled_from", settled_from},
                         {"settled_to", settled_to}})
    if (!std::isfinite(v) || v < 0.0) return bad(name, "must be a time >= 0 (s)");
  if (measure_to <= measure_from) return bad("measure_to", "must be after measure_from");
  if (apply_from < measure_to)
    return bad("apply_from", "must not be before measure_to (identify on measured data)");
  if (apply_from >= duration) return bad("apply_from", "must be before the end of the run");
  if (window_to <= apply_from) return bad("window_to", "must be after apply_from");
  if (window_to > duration + 1e-9) return bad("window_to", "is past the end of the run");
  if (settled_from < apply_from) return bad("settled_from", "must not be before apply_from");
  const double end = settled_to > 0.0 ? settled_to : duration;
  if (end > duration + 1e-9) return bad("settled_to", "is past the end of the run");
  if (end <= settled_from)
    return bad("settled_from", "must be before the end of the settled window");
  return Status::Ok();
}

Result<ExperimentResult> RunExperiment(const Plant& plant, const std::vector<double>& r,
                                       const std::vector<double>& r_preview, const HeldSignal* load,
                                       const ExperimentPhases& ph, const IdentifyOptions& rknn,
                                       const ControllerOptions& copt,
                                       const ExperimentCallbacks& callbacks) {
  const IterationCallback& on_identify = callbacks.on_identify;
  const IterationCallback& on_controller = callbacks.on_controller;
  ExperimentResult x;
  x.dt = plant.options().control_period;
  const size_t n = r.size();
  const double duration = static_cast<double>(n) * x.dt;
  JL_RETURN_IF_ERROR(ph.Validate(duration));
  x.r = r;
  auto t0 = Clock::now();
  // Baseline: u = r throughout. Its first part is also the measurement of phase 1 (the plant
  // is deterministic, so the compensated run coincides with it until apply_from).
  x.baseline = plant.Simulate(r, load, PlantState{}, callbacks.on_baseline);
  x.plant_s = Since(t0);
  if (x.baseline.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during the baseline run");
  const SampleWindow mw = WindowOf(ph.measure_from, ph.measure_to, x.dt, n);
  const auto mb = static_cast<std::ptrdiff_t>(mw.begin), me = static_cast<std::ptrdiff_t>(mw.end);
  const std::vector<double> u_meas(x.baseline.u.begin() + mb, x.baseline.u.begin() + me);
  const std::vector<double> y_meas(x.baseline.phi_A.begin() + mb, x.baseline.phi_A.begin() + me);

  // Phase 2a: identification on the measured window. A model whose free run on the (known)
  // reference wanders off it is identified again from the next seed: a closed loop follows its
  // input, so |yhat - u| far beyond the window's own |y - u| means the model has drifted.
  t0 = Clock::now();
  const std::vector<double> u_on(x.baseline.u.begin() + mb, x.baseline.u.end());
  const std::vector<double> y_on(x.baseline.phi_A.begin() + mb, x.baseline.phi_A.end());
  const double window_s = static_cast<double>(mw.end - mw.begin) * x.dt;
  IdentifyOptions attempt_options = rknn;
  double kept_gap = std::numeric_limits<double>::infinity();  // rad, of the model kept
  for (int attempt = 0; attempt < rknn.attempts; ++attempt) {
    attempt_options.seed = rknn.seed + static_cast<uint64_t>(attempt);
    auto id = Identify(u_meas, y_meas, x.dt, attempt_options, on_identify);
    if (!id.ok()) return id.status().WithFieldPrefix("rknn");
    if (id->report.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    auto fit = EvaluateModel(id->model, u_meas, y_meas, x.dt);
    if (!fit.ok()) return fit.status();
    // u_on's y past the window is not used: y only seeds the regression vector inside it.
    auto ex = EvaluateModel(id->model, u_on, y_on, x.dt, window_s);
    if (!ex.ok()) return ex.status();
    double window_gap = 0.0, free_gap = 0.0;
    for (size_t k = static_cast<size_t>(fit->begin); k < fit->y.size(); ++k)
      window_gap = MaxKeepNan(window_gap, std::fabs(fit->y[k] - fit->u[k]));
    for (size_t k = static_cast<size_t>(ex->begin); k < ex->yhat.size(); ++k)
      free_gap = MaxKeepNan(free_gap, std::fabs(ex->yhat[k] - ex->u[k]));
    // A model whose free run is not finite has drifted as far as a model can.
    if (!std::isfinite(free_gap)) free_gap = std::numeric_limits<double>::infinity();
    x.identify_attempts = attempt + 1;
    // Keep the attempt that stays closest to its input (the last one that passes, or the best
    // of those that do not: the guard then decides whether it may drive the joint).
    if (attempt == 0 || free_gap < kept_gap) {
      kept_gap = free_gap;
      x.identify_seed = attempt_options.seed;
      x.plausibility_gap_deg = free_gap * kRadToDeg;
      x.plausibility_limit_deg = rknn.plausibility_factor * window_gap * kRadToDeg;
      x.identification = std::move(*id);
      x.fit = std::move(*fit);
      x.extrapolation = std::move(*ex);
    }
    if (free_gap <= rknn.plausibility_factor * window_gap) break;
  }
  x.identify_s = Since(t0);
  const RknnModel& model = x.identification.model;

  // Phase 2b: the controller, trained through the model on the reference (from its start).
  t0 = Clock::now();
  std::vector<double> r_long = r;
  r_long.insert(r_long.end(), r_preview.begin(), r_preview.end());
  auto ctrl = TrainController(model, r_long, x.dt, copt, on_controller);
  if (!ctrl.ok()) return ctrl.status().WithFieldPrefix("controller");
  x.controller = std::move(*ctrl);
  x.controller_s = Since(t0);
  if (x.controller.report.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during controller training");

  // Phase 3: the controller online from apply_from (u = r before) -- if the guard lets it.
  // At switch-on the plant has been measured on u = r past the fitted window; a model that
  // does not predict that data is not trusted with the joint.
  const size_t apply = WindowOf(ph.apply_from, 1e300, x.dt, n).begin;
  double holdout_max = 0.0, holdout_tracking = 0.0;
  {
    const SampleWindow hw =
        WindowOf(ph.measure_to - ph.measure_from, ph.apply_from - ph.measure_from,
                 x.extrapolation.dt, x.extrapolation.y.size());
    holdout_max = ErrorOver(x.extrapolation.y, x.extrapolation.yhat, hw).max_deg;
    holdout_tracking =
        ErrorOver(r, x.baseline.phi_A, WindowOf(ph.measure_to, ph.apply_from, x.dt, n)).max_deg;
  }
  const double limit_fit = copt.guard_factor * x.fit.max_error_deg;
  const double limit_track = copt.guard_ratio * holdout_tracking;
  const bool fit_ok = copt.guard_factor == 0.0 || holdout_max <= limit_fit;
  const bool track_ok = copt.guard_ratio == 0.0 || holdout_max <= limit_track;
  // The model's own prediction of a run on input u: from rest, rad at the control period.
  auto predict = [&](const std::vector<double>& u_in) {
    const double step = model.scaling.step;
    std::vector<double> us = ResampleLinear(u_in, x.dt, step);
    std::vector<double> pad_u(static_cast<size_t>(model.shape.Lead()), 0.0), pad_y = pad_u;
    pad_u.insert(pad_u.end(), us.begin(), us.end());
    pad_y.resize(pad_u.size(), 0.0);
    const std::vector<double> yh =
        model.Simulate(pad_u, pad_y, static_cast<size_t>(model.shape.Lead()), us.size());
    std::vector<double> y = ResampleLinear(yh, step, x.dt);
    y.resize(n, y.empty() ? 0.0 : y.back());
    return y;
  };
  std::vector<double> u_ctrl = x.controller.controller.Apply(r_long, x.dt, apply, n);
  u_ctrl.resize(n);
  const std::vector<double> pred_ctrl = predict(u_ctrl);
  const SampleWindow on_w{apply, n};
  const std::vector<double> pred_r = predict(r);
  const SampleWindow settled_w =
      WindowOf(ph.settled_from, ph.settled_to > 0 ? ph.settled_to : duration, x.dt, n);
  const ErrorStats pred_on = ErrorOver(r, pred_ctrl, on_w);
  const ErrorStats pred_pass = ErrorOver(r, pred_r, on_w);
  const double pred_on_max = ErrorOver(r, pred_ctrl, settled_w).max_deg;
  const double pred_pass_max = ErrorOver(r, pred_r, settled_w).max_deg;
  // Both figures: a controller can lower the RMS and still add peaks the joint would feel. The
  // maximum is compared on the settled window, past the switch-on transient both runs share.
  const bool pred_ok = !copt.guard_prediction ||
                       (std::isfinite(pred_on.rms_deg) && pred_on.rms_deg < pred_pass.rms_deg &&
                        pred_on_max < pred_pass_max);
  x.controller_applied = fit_ok && track_ok && pred_ok;
  char why[400];
  std::snprintf(
      why, sizeof why,
      "the model's error on %.3g..%.3g s (measured after its window, before switch-on) is %.4f "
      "deg; "
      "limits %.4f deg (guard_factor x its window error %.4f) and %.4f deg (guard_ratio x the "
      "tracking error measured there, %.4f)",
      ph.measure_to, ph.apply_from, holdout_max, limit_fit, x.fit.max_error_deg, limit_track,
      holdout_tracking);
  char why2[300];
  std::snprintf(why2, sizeof why2,
                "; the model predicts %.4f deg RMS from switch-on and %.4f deg max on the settled "
                "window with the controller, %.4f / %.4f deg with u = r%s",
                pred_on.rms_deg, pred_on_max, pred_pass.rms_deg, pred_pass_max,
                copt.guard_prediction ? "" : " (not checked: guard_prediction is false)");
  x.guard_reason =
      (x.controller_applied ? "applied: " : "not applied, u = r kept: ") + std::string(why) + why2;
  const std::vector<double> u = x.controller_applied ? u_ctrl : r;
  x.predicted = x.controller_applied ? pred_ctrl : pred_r;
  t0 = Clock::now();
  x.run = plant.Simulate(u, load, PlantState{}, callbacks.on_run);
  x.plant_s += Since(t0);
  if (x.run.cancelled) return Status(StatusCode::kCancelled, "cancelled during the final run");

  // Figures (paper-scenario.md section 4).
  const SampleWindow whole{0, n};
  const SampleWindow apply_w = WindowOf(ph.apply_from, ph.window_to, x.dt, n);
  const SampleWindow settled =
      WindowOf(ph.settled_from, ph.settled_to > 0 ? ph.settled_to : duration, x.dt, n);
  const ErrorStats b_apply = ErrorOver(r, x.baseline.phi_A, apply_w);
  const ErrorStats b_settled = ErrorOver(r, x.baseline.phi_A, settled);
  const ErrorStats b_whole = ErrorOver(r, x.baseline.phi_A, whole);
  const ErrorStats t_apply = ErrorOver(r, x.run.phi_A, apply_w);
  const ErrorStats t_settled = ErrorOver(r, x.run.phi_A, settled);
  const ErrorStats p_settled = ErrorOver(r, x.predicted, settled);
  const ErrorStats m_settled = ErrorOver(x.run.phi_A, x.predicted, settled);
  auto& m = x.metrics;
  m.push_back({"rknn_max_error_deg", x.fit.max_error_deg});
  m.push_back({"rknn_rmse_deg", x.fit.rmse_deg});
  m.push_back({"rknn_accuracy", x.fit.accuracy});
  m.push_back({"rknn_fit_percent", x.fit.fit_percent});
  m.push_back({"rknn_extrapolation_max_error_deg", x.extrapolation.max_error_deg});
  m.push_back({"rknn_extrapolation_rmse_deg", x.extrapolation.rmse_deg});
  m.push_back({"baseline_max_error_deg", b_apply.max_deg});
  m.push_back({"baseline_rmse_deg", b_apply.rms_deg});
  m.push_back({"baseline_settled_max_error_deg", b_settled.max_deg});
  m.push_back({"baseline_settled_rmse_deg", b_settled.rms_deg});
  m.push_back({"baseline_max_error_whole_deg", b_whole.max_deg});
  m.push_back({"tracking_max_error_deg", t_apply.max_deg});
  m.push_back({"tracking_rmse_deg", t_apply.rms_deg});
  m.push_back({"tracking_settled_max_error_deg", t_settled.max_deg});
  m.push_back({"tracking_settled_rmse_deg", t_settled.rms_deg});
  m.push_back(
      {"improvement", b_settled.max_deg > 0 ? 1.0 - t_settled.max_deg / b_settled.max_deg : 0.0});
  m.push_back({"improvement_vs_whole",
               b_whole.max_deg > 0 ? 1.0 - t_settled.max_deg / b_whole.max_deg : 0.0});
  m.push_back({"improvement_rmse",
               b_settled.rms_deg > 0 ? 1.0 - t_settled.rms_deg / b_settled.rms_deg : 0.0});
  m.push_back({"model_predicted_settled_max_error_deg", p_settled.max_deg});
  m.push_back({"model_predicted_settled_rmse_deg", p_settled.rms_deg});
  m.push_back({"model_error_on_applied_max_deg", m_settled.max_deg});
  m.push_back({"model_error_on_applied_rmse_deg", m_settled.rms_deg});
  m.push_back({"controller_predicted_max_error_deg", x.controller.predicted_max_error_deg});
  m.push_back({"controller_predicted_rmse_deg", x.controller.predicted_rmse_deg});
  m.push_back({"rknn_holdout_max_error_deg", holdout_max});
  m.push_back({"guard_predicted_rmse_deg", pred_on.rms_deg});
  m.push_back({"guard_predicted_max_error_deg", pred_on_max});
  m.push_back({"guard_predicted_passthrough_rmse_deg", pred_pass.rms_deg});
  m.push_back({"guard_predicted_passthrough_max_error_deg", pred_pass_max});
  m.push_back({"controller_applied", x.controller_applied ? 1.0 : 0.0});
  m.push_back({"switch_on_error_deg",
               apply < n ? std::fabs(r[apply] - x.run.phi_A[apply]) * kRadToDeg : 0.0});
  m.push_back({"rknn_iterations", x.identification.report.iterations});
  m.push_back({"rknn_attempts", x.identify_attempts});
  m.push_back({"rknn_free_run_gap_deg", x.plausibility_gap_deg});
  m.push_back({"controller_iterations", x.controller.report.iterations});
  return x;
}

}  // namespace jointlab::engine
