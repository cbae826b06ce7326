#include "jointlab/engine/experiment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <functional>
#include <limits>
#include <mutex>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/parallel.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

}  // namespace

const FieldTable<ExperimentPhases>& ExperimentPhases::Fields() {
  using P = ExperimentPhases;
  static const FieldTable<P> kTable = {
      {{"measure_from", &P::measure_from, Range::NonNegative(), "s"},
       {"measure_to", &P::measure_to, Range::Positive(), "s"},
       {"apply_from", &P::apply_from, Range::NonNegative(), "s"},
       {"window_to", &P::window_to, Range::Positive(), "s"},
       {"settled_from", &P::settled_from, Range::NonNegative(), "s"},
       {"settled_to", &P::settled_to, Range::NonNegative(), "s; 0 = the end of the run"}},
      {}};
  return kTable;
}

Status ExperimentPhases::Validate(double duration) const {
  auto bad = [](const char* f, const std::string& m) { return Status::Invalid(f, m); };
  JL_RETURN_IF_ERROR(Fields().Check(*this));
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

Status ExperimentOptions::Validate(double duration) const {
  JL_RETURN_IF_ERROR(phases.Validate(duration).WithFieldPrefix("phases"));
  JL_RETURN_IF_ERROR(rknn.Validate().WithFieldPrefix("rknn"));
  JL_RETURN_IF_ERROR(controller.Validate().WithFieldPrefix("controller"));
  if (linear_order < 0 || linear_order > 4)
    return Status::Invalid("linear_order", "must be an integer in 0..4 (0 = chosen)");
  if (linear_iterations < 1 || linear_iterations > 10000)
    return Status::Invalid("linear_iterations", "must be an integer in 1..10000");
  if (threads < 1 || threads > 64) return Status::Invalid("threads", "must be an integer in 1..64");
  JL_RETURN_IF_ERROR(joint.Validate().WithFieldPrefix("rknn.joint"));
  return Status::Ok();
}

namespace {

std::string Num(double v, const char* format = "%.4f") {
  char b[64];
  std::snprintf(b, sizeof b, format, v);
  return b;
}

// The guard's decision (phase 3) from its figures; the reason names every one of them.
GuardDecision Decide(GuardDecision g, const ExperimentPhases& ph, const ControllerOptions& c,
                     double window_max_deg, double holdout_tracking_deg, const char* model) {
  // The fit check's limit never drops below guard_floor x the tracking error: 3 x a window error
  // of almost nothing would refuse the model that knows the joint best.
  g.limit_fit_deg = std::max(c.guard_factor * window_max_deg, c.guard_floor * holdout_tracking_deg);
  g.limit_track_deg = c.guard_ratio * holdout_tracking_deg;
  // NaN compares false: a model that is not finite on the hold-out never passes.
  g.fit_ok = c.guard_factor == 0.0 || g.holdout_max_deg <= g.limit_fit_deg;
  g.track_ok = c.guard_ratio == 0.0 || g.holdout_max_deg <= g.limit_track_deg;
  // Both figures: a controller can lower the RMS and still add peaks the joint would feel. The
  // maximum is compared on the settled window, past the switch-on transient both runs share.
  g.prediction_ok = !c.guard_prediction || (std::isfinite(g.predicted_rmse_deg) &&
                                            g.predicted_rmse_deg < g.passthrough_rmse_deg &&
                                            g.predicted_max_deg < g.passthrough_max_deg);
  g.applied = g.fit_ok && g.track_ok && g.prediction_ok;
  g.reason = std::string(g.applied ? "applied: " : "not applied, u = r kept: ") + "the " + model +
             " model's error on " + Num(ph.measure_to, "%.3g") + ".." + Num(ph.apply_from, "%.3g") +
             " s (measured after its window, before switch-on) is " + Num(g.holdout_max_deg) +
             " deg; limits " + Num(g.limit_fit_deg) + " deg (guard_factor x its window error " +
             Num(window_max_deg) + ", at least guard_floor x the tracking error) and " +
             Num(g.limit_track_deg) + " deg (guard_ratio x the tracking error measured there, " +
             Num(holdout_tracking_deg) + "); the model predicts " + Num(g.predicted_rmse_deg) +
             " deg RMS from switch-on and " + Num(g.predicted_max_deg) +
             " deg max on the settled window with the controller, " + Num(g.passthrough_rmse_deg) +
             " / " + Num(g.passthrough_max_deg) + " deg with u = r" +
             (c.guard_prediction ? "" : " (not checked: guard_prediction is false)");
  return g;
}

}  // namespace

namespace {

// What phase 1 measured, as the identification sees it (rad, at the control period).
struct Measured {
  double dt = 1e-3;
  size_t n = 0;                    // samples of the run
  std::vector<double> u, y;        // the fitted window [measure_from, measure_to)
  std::vector<double> u_on, y_on;  // from measure_from to the end (y past the window unused)
  double window_s = 0.0;           // length of the window, s
};

// The grey-box candidates' hold-out figures as their fits end, for the RKNN's race (auto). The
// RKNN's fit is queued after every candidate's, and the candidates wait for nothing, so waiting
// here for the last of them cannot block, and the bar is the same for any thread count.
class JointBoard {
 public:
  explicit JointBoard(size_t candidates) : left_(candidates) {}
  /// One candidate ended: its hold-out RMS (deg; not finite when it failed).
  void Post(double holdout_rms_deg) {
    std::lock_guard<std::mutex> lock(mu_);
    if (std::isfinite(holdout_rms_deg)) best_ = std::min(best_, holdout_rms_deg);
    if (left_ > 0) --left_;
    cv_.notify_all();
  }
  /// The best candidate's hold-out RMS (deg; infinity when none is finite), once all ended.
  double Best() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return left_ == 0; });
    return best_;
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  size_t left_;
  double best_ = std::numeric_limits<double>::infinity();
};

// Max and RMS error of a model run on past its window (from measure_from) over the hold-out.
ErrorStats HoldoutError(const ModelFit& extrapolation, const ExperimentPhases& ph) {
  return ErrorOver(extrapolation.y, extrapolation.yhat,
                   WindowOf(ph.measure_to - ph.measure_from, ph.apply_from - ph.measure_from,
                            extrapolation.dt, extrapolation.y.size()));
}

// Phase 2a: the RKNN on the measured window. A model whose free run on the (known) reference
// wanders off it is identified again from the next seed: a closed loop follows its input, so
// |yhat - u| far beyond the window's own |y - u| means the model has drifted.
// With a `board` (auto, race_factor > 0) the hold-out RMSE after the first stage is held against
// race_factor x the best grey-box candidate's (each initialisation's is recorded too): the RKNN
// only competes there, and one that far behind after its first stage has never caught up on the
// joints measured (README).
Status IdentifyWithRetry(const Measured& ms, const ExperimentOptions& o,
                         const IterationCallback& on_identify, JointBoard* board,
                         ExperimentResult& x) {
  const IdentifyOptions& rknn = o.rknn;
  IdentifyOptions attempt_options = rknn;
  // The restarts stay on this thread: the grey-box fits beside it already use the others
  // (on them, 2.63 s against 2.42 s for the paper experiment on 2 threads: README).
  attempt_options.threads = 1;
  double kept_gap = std::numeric_limits<double>::infinity();  // rad, of the model kept
  for (int attempt = 0; attempt < rknn.attempts; ++attempt) {
    attempt_options.seed = rknn.seed + static_cast<uint64_t>(attempt);
    std::vector<std::pair<std::string, double>> race;
    double bar = 0.0;
    std::string stop;
    IdentifyCheck check;
    if (board)
      check = [&](const std::string& stage, const RknnModel& m) -> std::string {
        auto e = EvaluateModel(m, ms.u_on, ms.y_on, ms.dt, ms.window_s);
        const double v =
            e.ok() ? HoldoutError(*e, o.phases).rms_deg : std::numeric_limits<double>::infinity();
        race.emplace_back(stage, v);
        // Only the first stage's figure decides: the initialisations are independent draws,
        // and a poor first one says nothing of the next (README: one that stopped there lost
        // the fallback model of the 0.3 deg 2 Hz sine).
        if (stage != "first stage") return std::string();
        bar = rknn.race_factor * board->Best();
        if (std::isfinite(v) && !(v > bar)) return std::string();
        stop = "stopped after its " + stage + ": hold-out RMSE " + Num(v, "%.4g") + " deg, over " +
               Num(rknn.race_factor, "%.3g") + " x the grey-box model's " +
               Num(bar / rknn.race_factor, "%.4g") + " deg";
        return stop;
      };
    auto id = Identify(ms.u, ms.y, ms.dt, attempt_options, on_identify, check);
    if (!id.ok()) return id.status().WithFieldPrefix("rknn");
    if (id->report.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    auto fit = EvaluateModel(id->model, ms.u, ms.y, ms.dt);
    if (!fit.ok()) return fit.status();
    // u_on's y past the window is not used: y only seeds the regression vector inside it.
    auto ex = EvaluateModel(id->model, ms.u_on, ms.y_on, ms.dt, ms.window_s);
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
      x.rknn_race = std::move(race);
      x.rknn_race_bar_deg = std::isfinite(bar) ? bar : 0.0;
      x.rknn_race_stop = stop;
    }
    // A model stopped by the race is not tried again: it only competes.
    if (!stop.empty() || free_gap <= rknn.plausibility_factor * window_gap) break;
  }
  return Status::Ok();
}

// Samples [from, to) s of v (at spacing dt), resampled to `step`.
std::vector<double> Slice(const std::vector<double>& v, double dt, double from, double to,
                          double step) {
  const SampleWindow w = WindowOf(from, to, dt, v.size());
  const std::vector<double> part(v.begin() + static_cast<std::ptrdiff_t>(w.begin),
                                 v.begin() + static_cast<std::ptrdiff_t>(w.end));
  return ResampleLinear(part, dt, step);
}

// The linear output-error model beside the RKNN, on the same window at the same step (a few
// ms), its order chosen on the hold-out unless fixed; scored like the RKNN.
Status FitLinearBeside(const Measured& ms, const ExperimentOptions& o, ExperimentResult& x) {
  const ExperimentPhases& ph = o.phases;
  const double step = o.rknn.step;
  const MeasuredRecord window{"window", step, ResampleLinear(ms.u, ms.dt, step),
                              ResampleLinear(ms.y, ms.dt, step)};
  MeasuredRecord holdout{"holdout", step,
                         Slice(x.baseline.u, ms.dt, ph.measure_to, ph.apply_from, step),
                         Slice(x.baseline.phi_A, ms.dt, ph.measure_to, ph.apply_from, step)};
  std::vector<MeasuredRecord> val;
  if (holdout.u.size() > 6) val.push_back(std::move(holdout));
  auto lf = FitLinearOeChosen({window}, val, o.linear_order, o.linear_iterations,
                              &x.linear.order_holdout_rmse);
  if (!lf.ok()) return lf.status().WithFieldPrefix("linear");
  x.linear.report = lf->report;
  x.linear.model = LinearModelAlone(lf->model, o.rknn.shape, o.rknn.time_scale);
  auto fit = EvaluateModel(x.linear.model, ms.u, ms.y, ms.dt);
  if (!fit.ok()) return fit.status();
  auto ex = EvaluateModel(x.linear.model, ms.u_on, ms.y_on, ms.dt, ms.window_s);
  if (!ex.ok()) return ex.status();
  x.linear.fit = std::move(*fit);
  x.linear.extrapolation = std::move(*ex);
  return Status::Ok();
}

// The grey-box model's figures on a record (rad, spacing dt), compared from `from` s.
ModelFit JointFitOf(const JointModel& m, const std::vector<double>& u, const std::vector<double>& y,
                    double dt, double from) {
  ModelFit f;
  f.dt = m.step;
  f.u = ResampleLinear(u, dt, m.step);
  f.y = ResampleLinear(y, dt, m.step);
  f.lead = JointModel::Lead();
  f.yhat = f.y.size() >= 3 ? m.Simulate(f.u, f.y) : f.y;
  ScoreModelFit(f, from);
  return f;
}

// One grey-box candidate (its RK4 substeps), fitted on the window and run past it.
struct JointCandidate {
  int substeps = 0;
  bool lost_motion = false;
  Status status;
  JointFitResult fit;
  ModelFit extrapolation;
  double holdout_rms_deg = 0.0;
};

void FitJointCandidate(const Measured& ms, const ExperimentOptions& o, JointCandidate& c) {
  const MeasuredRecord window{"window", ms.dt, ms.u, ms.y};
  JointFitOptions one = o.joint;
  one.substeps = c.substeps;
  one.lost_motion = c.lost_motion ? JointLostMotion::kOn : JointLostMotion::kOff;
  auto jf = FitJointModel({window}, {}, o.rknn.step, o.rknn.time_scale, o.rknn.angle_scale, one);
  if (!jf.ok()) {
    c.status = jf.status().WithFieldPrefix("rknn.joint");
    return;
  }
  c.extrapolation = JointFitOf(jf->model, ms.u_on, ms.y_on, ms.dt, ms.window_s);
  c.holdout_rms_deg = HoldoutError(c.extrapolation, o.phases).rms_deg;
  c.fit = std::move(*jf);
}

// The grey-box joint model beside the others: of the candidates (substeps 0: 2 and 4), the one
// that predicts the hold-out better (the same hold-out that chooses between the structures).
Status KeepJointCandidate(std::vector<JointCandidate>& cands, const Measured& ms,
                          ExperimentResult& x) {
  double best = std::numeric_limits<double>::infinity();
  std::string tried;
  size_t kept = 0;
  for (size_t i = 0; i < cands.size(); ++i) {
    // A fit with lost motion that fails leaves the others standing (auto only adds it).
    if (!cands[i].status.ok() && cands[i].lost_motion && i > 0) {
      tried += (tried.empty() ? "" : ", ") + std::to_string(cands[i].substeps) +
               " substeps with lost motion failed (" + cands[i].status.message() + ")";
      continue;
    }
    JL_RETURN_IF_ERROR(cands[i].status);
    tried += (tried.empty() ? "" : ", ") + std::to_string(cands[i].substeps) + " substeps " +
             (cands[i].lost_motion ? "with lost motion " : "") +
             Num(cands[i].holdout_rms_deg, "%.4g") + " deg";
    if (i == 0 || cands[i].holdout_rms_deg < best || !std::isfinite(best)) {
      best = cands[i].holdout_rms_deg;
      kept = i;
    }
  }
  x.joint.model = cands[kept].fit.model;
  x.joint.report = cands[kept].fit.report;
  x.joint.extrapolation = std::move(cands[kept].extrapolation);
  if (cands.size() > 1)
    x.joint.report.statement +=
        "; kept " + std::to_string(x.joint.model.substeps) + " RK4 substeps" +
        (x.joint.model.lost_motion ? " with lost motion" : "") + " of " + tried + " (hold-out RMS)";
  x.joint.fit = JointFitOf(x.joint.model, ms.u, ms.y, ms.dt, 0.0);
  return Status::Ok();
}

// Which model the controller goes through, and the statement saying why.
void ChooseModel(const ExperimentOptions& o, ExperimentResult& x) {
  const ExperimentPhases& ph = o.phases;
  x.through_linear = x.through_joint = false;
  switch (o.structure) {
    case ExperimentStructure::kRknn:
      break;
    case ExperimentStructure::kLinear:
      x.through_linear = true;
      break;
    case ExperimentStructure::kJoint:
      x.through_joint = true;
      break;
    case ExperimentStructure::kAuto: {
      // NaN compares false: a model that is not finite on the hold-out gives way.
      double best = std::isfinite(x.rknn_holdout_rmse_deg)
                        ? x.rknn_holdout_rmse_deg
                        : std::numeric_limits<double>::infinity();
      if (x.linear_holdout_rmse_deg < best) {
        best = x.linear_holdout_rmse_deg;
        x.through_linear = true;
      }
      if (x.joint_holdout_rmse_deg < best) {
        x.through_linear = false;
        x.through_joint = true;
      }
      break;
    }
  }
  const std::string holdout =
      " on the hold-out " + Num(ph.measure_to, "%.3g") + ".." + Num(ph.apply_from, "%.3g") +
      " s (RKNN " + Num(x.rknn_holdout_rmse_deg, "%.5f") + " deg RMS" +
      (x.rknn_race_stop.empty() ? "" : " when stopped after its first stage by the race") +
      ", linear OE(" + std::to_string(x.linear.model.linear.order) + ") " +
      Num(x.linear_holdout_rmse_deg, "%.5f") + ", grey-box joint " +
      Num(x.joint_holdout_rmse_deg, "%.5f") + ")";
  const std::string name = x.through_joint    ? "grey-box joint model"
                           : x.through_linear ? "linear OE model"
                                              : "paper's RKNN";
  if (o.structure == ExperimentStructure::kAuto)
    x.model_statement = "trained through the " + name + ": it predicts best" + holdout;
  else
    x.model_statement =
        "trained through the " + name + " (rknn.structure); for comparison" + holdout;
}

// The chosen model's own prediction of a run on input u (rad, at the control period dt, n
// samples): from rest, as the controller saw it in training.
std::vector<double> PredictFromRest(const ExperimentResult& x, const TrainingModel& model,
                                    double step, const std::vector<double>& u_in, size_t n) {
  std::vector<double> us = ResampleLinear(u_in, x.dt, step);
  std::vector<double> yh;
  if (x.through_joint) {
    yh = x.joint.model.SimulateFromRest(us);
  } else if (x.through_linear) {
    // Settled at the first input.
    yh.resize(us.size());
    TrainingRollout::Create(model, 1.0)->Forward(us.data(), static_cast<int>(us.size()), yh.data());
  } else {
    const RknnModel& m = x.identification.model;
    std::vector<double> pad_u(static_cast<size_t>(m.shape.Lead()), 0.0), pad_y = pad_u;
    pad_u.insert(pad_u.end(), us.begin(), us.end());
    pad_y.resize(pad_u.size(), 0.0);
    yh = m.Simulate(pad_u, pad_y, static_cast<size_t>(m.shape.Lead()), us.size());
  }
  std::vector<double> y = ResampleLinear(yh, step, x.dt);
  y.resize(n, y.empty() ? 0.0 : y.back());
  return y;
}

// The model the controller is trained through (x.through_joint, x.through_linear, else the
// RKNN).
TrainingModel ChosenModel(const ExperimentResult& x) {
  return x.through_joint    ? TrainingModel{x.joint.model}
         : x.through_linear ? TrainingModel{x.linear.model}
                            : TrainingModel{x.identification.model};
}

// ExperimentResult::model_input_gain: the model's response on the settled window to a 20 ms bump
// of 1e-5 deg on input u, placed 0, 0.1, 0.2 and 0.3 s after switch-on (before the window),
// per unit of the bump; NaN where no bump fits before the window.
double ModelInputGain(const ExperimentResult& x, const TrainingModel& model, double step,
                      const std::vector<double>& u, size_t apply, const SampleWindow& settled) {
  const size_t n = u.size();
  const std::vector<double> base = PredictFromRest(x, model, step, u, n);
  const double bump = 1e-5 / kRadToDeg;
  const size_t width = static_cast<size_t>(std::lround(0.02 / x.dt));
  double gain = std::nan("");
  for (double t : {0.0, 0.1, 0.2, 0.3}) {
    const size_t k0 = apply + static_cast<size_t>(std::lround(t / x.dt));
    if (k0 + width > settled.begin) break;
    std::vector<double> ub = u;
    for (size_t k = k0; k < k0 + width; ++k) ub[k] += bump;
    const std::vector<double> yb = PredictFromRest(x, model, step, ub, n);
    double g = 0.0;
    for (size_t k = settled.begin; k < settled.end && k < n; ++k)
      g = std::max(g, std::fabs(yb[k] - base[k]) / bump);
    gain = std::isnan(gain) ? g : std::max(gain, g);
  }
  return gain;
}

// Every figure of the experiment (paper-scenario.md section 4), in report order.
void AddMetrics(const ExperimentPhases& ph, ExperimentResult& x) {
  const std::vector<double>& r = x.r;
  const size_t n = r.size();
  const double duration = static_cast<double>(n) * x.dt;
  const size_t apply = WindowOf(ph.apply_from, 1e300, x.dt, n).begin;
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
  // Is the error on u = r a function of the reference? Compared over whole periods from
  // switch-on (at least half a period of them), for a reference that repeats there.
  const double period = PeriodOf(r, apply, static_cast<size_t>(std::ceil(0.05 / x.dt)));
  if (period > 0.0 && static_cast<double>(n - apply) >= 1.5 * period) {
    x.reference_period_s = period * x.dt;
    x.baseline_period_change_deg = PeriodChangeMaxDeg(r, x.baseline.phi_A, apply, period);
    const double from_on = ErrorOver(r, x.baseline.phi_A, SampleWindow{apply, n}).max_deg;
    const double ratio = from_on > 0.0 ? x.baseline_period_change_deg / from_on : 0.0;
    m.push_back({"baseline_period_change_deg", x.baseline_period_change_deg});
    m.push_back({"baseline_period_change_ratio", ratio});
    if (ratio > kLoopWarningRatio) {
      char buf[512];
      std::snprintf(buf, sizeof buf,
                    "the joint's error on u = r changes by %.3g deg from one period of the "
                    "reference (%.3g s) to the next after switch-on, %.0f %% of its %.3g deg "
                    "maximum there: part of the joint's motion is its own (a limit cycle of its "
                    "loop, or a slow transient), not a function of the reference, and a "
                    "feed-forward of the reference cannot cancel it; the settled cut is limited "
                    "by it (damp the loop, or let the transient die out before measuring)",
                    x.baseline_period_change_deg, x.reference_period_s, 100.0 * ratio, from_on);
      x.loop_warning = buf;
    }
  }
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
  m.push_back({"model_input_gain", x.model_input_gain});
  m.push_back({"controller_predicted_max_error_deg", x.controller.predicted_max_error_deg});
  m.push_back({"controller_predicted_rmse_deg", x.controller.predicted_rmse_deg});
  m.push_back({"rknn_holdout_max_error_deg", x.rknn_holdout_max_deg});
  m.push_back({"rknn_holdout_rmse_deg", x.rknn_holdout_rmse_deg});
  m.push_back({"linear_max_error_deg", x.linear.fit.max_error_deg});
  m.push_back({"linear_rmse_deg", x.linear.fit.rmse_deg});
  m.push_back({"linear_holdout_max_error_deg", x.linear_holdout_max_deg});
  m.push_back({"linear_holdout_rmse_deg", x.linear_holdout_rmse_deg});
  m.push_back({"linear_order", x.linear.model.linear.order});
  m.push_back({"controller_through_linear", x.through_linear ? 1.0 : 0.0});
  m.push_back({"joint_max_error_deg", x.joint.fit.max_error_deg});
  m.push_back({"joint_rmse_deg", x.joint.fit.rmse_deg});
  m.push_back({"joint_holdout_max_error_deg", x.joint_holdout_max_deg});
  m.push_back({"joint_holdout_rmse_deg", x.joint_holdout_rmse_deg});
  m.push_back({"controller_through_joint", x.through_joint ? 1.0 : 0.0});
  m.push_back({"controller_saturated_fraction", x.saturated_fraction});
  m.push_back({"guard_predicted_rmse_deg", x.guard.predicted_rmse_deg});
  m.push_back({"guard_predicted_max_error_deg", x.guard.predicted_max_deg});
  m.push_back({"guard_predicted_passthrough_rmse_deg", x.guard.passthrough_rmse_deg});
  m.push_back({"guard_predicted_passthrough_max_error_deg", x.guard.passthrough_max_deg});
  m.push_back({"controller_applied", x.controller_applied ? 1.0 : 0.0});
  m.push_back({"switch_on_error_deg",
               apply < n ? std::fabs(r[apply] - x.run.phi_A[apply]) * kRadToDeg : 0.0});
  m.push_back({"rknn_iterations", x.identification.report.iterations});
  m.push_back({"rknn_attempts", x.identify_attempts});
  m.push_back({"rknn_free_run_gap_deg", x.plausibility_gap_deg});
  m.push_back({"controller_iterations", x.controller.report.iterations});
  m.push_back({"controller_attempts", x.controller_attempts});
}

}  // namespace

Result<ExperimentResult> RunExperiment(const Plant& plant, const std::vector<double>& r,
                                       const std::vector<double>& r_preview, const HeldSignal* load,
                                       const ExperimentOptions& options,
                                       const ExperimentCallbacks& callbacks) {
  const ExperimentPhases& ph = options.phases;
  ExperimentResult x;
  x.dt = plant.options().control_period;
  const size_t n = r.size();
  const double duration = static_cast<double>(n) * x.dt;
  JL_RETURN_IF_ERROR(options.Validate(duration));
  x.r = r;
  auto t0 = Clock::now();
  // Baseline: u = r throughout. Its first part is also the measurement of phase 1 (the plant
  // is deterministic, so the compensated run coincides with it until apply_from).
  x.baseline = plant.Simulate(r, load, PlantState{}, callbacks.on_baseline);
  x.plant_s = Since(t0);
  if (x.baseline.cancelled)
    return Status(StatusCode::kCancelled, "cancelled during the baseline run");
  Measured ms;
  ms.dt = x.dt;
  ms.n = n;
  {
    const SampleWindow mw = WindowOf(ph.measure_from, ph.measure_to, x.dt, n);
    const auto mb = static_cast<std::ptrdiff_t>(mw.begin);
    const auto me = static_cast<std::ptrdiff_t>(mw.end);
    ms.u.assign(x.baseline.u.begin() + mb, x.baseline.u.begin() + me);
    ms.y.assign(x.baseline.phi_A.begin() + mb, x.baseline.phi_A.begin() + me);
    ms.u_on.assign(x.baseline.u.begin() + mb, x.baseline.u.end());
    ms.y_on.assign(x.baseline.phi_A.begin() + mb, x.baseline.phi_A.end());
    ms.window_s = static_cast<double>(mw.end - mw.begin) * x.dt;
  }

  // Phase 2a: both models on the window, both scored on the hold-out (measured on u = r after
  // the window, before switch-on), which neither has seen.
  // The fits are independent: the longest first, on options.threads threads.
  t0 = Clock::now();
  std::vector<JointCandidate> cands;
  // Each substep count without lost motion (unless it is "on"), and with it (unless "off") at
  // each (on) or at the first (auto: 2, where the joints tried kept it as often as at 4, for
  // half the cost).
  const JointLostMotion lmo = options.joint.lost_motion;
  const std::vector<int> subs = JointSubstepCandidates(options.joint);
  for (int sub : subs)
    if (lmo != JointLostMotion::kOn) cands.push_back({sub, false, {}, {}, {}, 0.0});
  for (int sub : subs)
    if (lmo == JointLostMotion::kOn || (lmo == JointLostMotion::kAuto && sub == subs.front()))
      cands.push_back({sub, true, {}, {}, {}, 0.0});
  Status rknn_status, linear_status;
  std::vector<double> joint_task_s(cands.size(), 0.0);
  std::vector<std::function<void()>> tasks;
  // The race needs the candidates' figures: their tasks are queued before the RKNN's.
  const bool race =
      options.structure == ExperimentStructure::kAuto && options.rknn.race_factor > 0.0;
  JointBoard board(cands.size());
  for (size_t i = cands.size(); i-- > 0;)  // 4 substeps first: the longest fit
    tasks.push_back([&, i] {
      const auto tj = Clock::now();
      FitJointCandidate(ms, options, cands[i]);
      joint_task_s[i] = Since(tj);
      board.Post(cands[i].status.ok() ? cands[i].holdout_rms_deg
                                      : std::numeric_limits<double>::infinity());
    });
  tasks.push_back([&] {
    rknn_status = IdentifyWithRetry(ms, options, callbacks.on_identify, race ? &board : nullptr, x);
  });
  tasks.push_back([&] {
    const auto tl = Clock::now();
    linear_status = FitLinearBeside(ms, options, x);
    x.linear_s = Since(tl);
  });
  RunInParallel(tasks, options.threads);
  JL_RETURN_IF_ERROR(rknn_status);
  JL_RETURN_IF_ERROR(linear_status);
  JL_RETURN_IF_ERROR(KeepJointCandidate(cands, ms, x));
  for (double v : joint_task_s) x.joint_s += v;
  x.identify_s = Since(t0);
  const ErrorStats rknn_holdout = HoldoutError(x.extrapolation, ph);
  const ErrorStats linear_holdout = HoldoutError(x.linear.extrapolation, ph);
  x.rknn_holdout_max_deg = rknn_holdout.max_deg;
  x.rknn_holdout_rmse_deg = rknn_holdout.rms_deg;
  x.linear_holdout_max_deg = linear_holdout.max_deg;
  x.linear_holdout_rmse_deg = linear_holdout.rms_deg;
  const ErrorStats joint_holdout = HoldoutError(x.joint.extrapolation, ph);
  x.joint_holdout_max_deg = joint_holdout.max_deg;
  x.joint_holdout_rmse_deg = joint_holdout.rms_deg;
  ChooseModel(options, x);
  // auto: the models in the order of their hold-out RMSE (the chosen one first, NaN last); a
  // controller the guard refuses gives way to one trained through the next model.
  enum Kind { kRknnModel, kLinearModel, kJointModel };
  std::vector<std::pair<double, Kind>> ranked = {{x.rknn_holdout_rmse_deg, kRknnModel},
                                                 {x.linear_holdout_rmse_deg, kLinearModel},
                                                 {x.joint_holdout_rmse_deg, kJointModel}};
  for (auto& e : ranked)
    if (!std::isfinite(e.first)) e.first = std::numeric_limits<double>::infinity();
  const Kind chosen = x.through_joint ? kJointModel : x.through_linear ? kLinearModel : kRknnModel;
  std::stable_sort(ranked.begin(), ranked.end(), [&](const auto& a, const auto& b) {
    if (a.second == chosen) return b.second != chosen;
    if (b.second == chosen) return false;
    return a.first < b.first;
  });
  const size_t tries = options.structure == ExperimentStructure::kAuto ? ranked.size() : 1;
  std::vector<double> r_long = r;
  r_long.insert(r_long.end(), r_preview.begin(), r_preview.end());
  const size_t apply = WindowOf(ph.apply_from, 1e300, x.dt, n).begin;
  const SampleWindow on_w{apply, n};
  const SampleWindow settled_w =
      WindowOf(ph.settled_from, ph.settled_to > 0 ? ph.settled_to : duration, x.dt, n);
  const double holdout_tracking =
      ErrorOver(r, x.baseline.phi_A, WindowOf(ph.measure_to, ph.apply_from, x.dt, n)).max_deg;
  std::vector<double> u_ctrl, pred_ctrl, pred_r;
  std::string refused;  // the guard's refusals of earlier models, in words
  struct {
    ControllerResult controller;
    GuardDecision guard;
    bool through_joint = false, through_linear = false;
    std::vector<double> u_ctrl, pred_ctrl, pred_r;
  } first;
  t0 = Clock::now();
  for (size_t attempt = 0; attempt < tries; ++attempt) {
    const Kind kind = ranked[attempt].second;
    if (attempt > 0 && !std::isfinite(ranked[attempt].first)) break;
    x.through_joint = kind == kJointModel;
    x.through_linear = kind == kLinearModel;
    const TrainingModel model = ChosenModel(x);
    // Phase 2b: the controller, trained through the model on the reference (from its start).
    // The model's own error on the hold-out (rad) tells the training where the network, not
    // the model, limits the tracking (ControllerOptions::sharpen_factor).
    ControllerOptions co = options.controller;
    const double holdout_max_deg = x.through_joint    ? x.joint_holdout_max_deg
                                   : x.through_linear ? x.linear_holdout_max_deg
                                                      : x.rknn_holdout_max_deg;
    co.model_error = std::isfinite(holdout_max_deg) ? holdout_max_deg / kRadToDeg : 0.0;
    auto ctrl = TrainController(model, r_long, x.dt, co, callbacks.on_controller);
    if (!ctrl.ok()) return ctrl.status().WithFieldPrefix("controller");
    x.controller = std::move(*ctrl);
    if (x.controller.report.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during controller training");
    // Phase 3: the controller online from apply_from (u = r before) -- if the guard lets it.
    // At switch-on the plant has been measured on u = r past the fitted window; a model that
    // does not predict that data is not trusted with the joint.
    u_ctrl = x.controller.controller.Apply(r_long, x.dt, apply, n, &x.saturated_samples);
    u_ctrl.resize(n);
    pred_ctrl = PredictFromRest(x, model, options.rknn.step, u_ctrl, n);
    pred_r = PredictFromRest(x, model, options.rknn.step, r, n);
    GuardDecision g;
    g.holdout_max_deg = x.through_joint    ? x.joint_holdout_max_deg
                        : x.through_linear ? x.linear_holdout_max_deg
                                           : x.rknn_holdout_max_deg;
    g.predicted_rmse_deg = ErrorOver(r, pred_ctrl, on_w).rms_deg;
    g.passthrough_rmse_deg = ErrorOver(r, pred_r, on_w).rms_deg;
    g.predicted_max_deg = ErrorOver(r, pred_ctrl, settled_w).max_deg;
    g.passthrough_max_deg = ErrorOver(r, pred_r, settled_w).max_deg;
    const char* name = x.through_joint ? "grey-box joint" : x.through_linear ? "linear" : "RKNN";
    x.guard = Decide(g, ph, options.controller,
                     x.through_joint    ? x.joint.fit.max_error_deg
                     : x.through_linear ? x.linear.fit.max_error_deg
                                        : x.fit.max_error_deg,
                     holdout_tracking, name);
    x.controller_attempts = static_cast<int>(attempt) + 1;
    if (x.guard.applied) break;
    if (attempt == 0) {  // kept to report should every model's controller be refused
      first.controller = x.controller;
      first.guard = x.guard;
      first.through_joint = x.through_joint;
      first.through_linear = x.through_linear;
      first.u_ctrl = u_ctrl;
      first.pred_ctrl = pred_ctrl;
      first.pred_r = pred_r;
    }
    refused += std::string(refused.empty() ? "" : "; ") + "the " + name +
               " model's controller was refused (" + x.guard.reason + ")";
  }
  x.controller_s = Since(t0);
  if (!x.guard.applied && x.controller_attempts > 1) {
    // None applied: the job reports the chosen model's controller and the guard's verdict on it.
    x.controller = std::move(first.controller);
    x.guard = first.guard;
    x.through_joint = first.through_joint;
    x.through_linear = first.through_linear;
    u_ctrl = std::move(first.u_ctrl);
    pred_ctrl = std::move(first.pred_ctrl);
    pred_r = std::move(first.pred_r);
  }
  if (x.controller_attempts > 1)
    x.model_statement += x.guard.applied
                             ? "; the guard refused the better models' controllers, so it was "
                               "trained through the " +
                                   std::string(x.through_joint    ? "grey-box joint model"
                                               : x.through_linear ? "linear OE model"
                                                                  : "paper's RKNN") +
                                   " instead: " + refused
                             : "; the guard refused every model's controller: " + refused;
  x.controller_applied = x.guard.applied;
  x.guard_reason = x.guard.reason;
  {
    const TrainingModel model = ChosenModel(x);
    x.model_input_gain = ModelInputGain(x, model, options.rknn.step,
                                        x.controller_applied ? u_ctrl : r, apply, settled_w);
    if (x.model_input_gain > kInputGainWarning) {
      char buf[640];
      std::snprintf(buf, sizeof buf,
                    "the identified model amplifies a small difference of the input: a 20 ms "
                    "bump shortly after switch-on moves the arm on the settled window by up to "
                    "%.3g x the bump (model_input_gain): in motion this joint does not forget "
                    "what it was given, so any small error of the model or of the controller "
                    "grows instead of dying out, and a feed-forward of the reference cannot be "
                    "accurate on it; the settled cut is limited by it (damp the arm, or close a "
                    "loop on it)",
                    x.model_input_gain);
      x.gain_warning = buf;
    }
  }
  x.predicted = x.controller_applied ? pred_ctrl : pred_r;
  t0 = Clock::now();
  if (!x.controller_applied) x.saturated_samples = 0;
  x.saturated_fraction =
      n > apply ? static_cast<double>(x.saturated_samples) / static_cast<double>(n - apply) : 0.0;
  x.run = plant.Simulate(x.controller_applied ? u_ctrl : r, load, PlantState{}, callbacks.on_run);
  x.plant_s += Since(t0);
  if (x.run.cancelled) return Status(StatusCode::kCancelled, "cancelled during the final run");
  for (size_t k = 0; k < x.run.phi_A.size(); ++k)
    if (!std::isfinite(x.run.phi_A[k]))
      return Status(StatusCode::kDiverged,
                    "diverged: the joint's state is no longer finite at t = " +
                        Num(static_cast<double>(k) * x.dt, "%.4g") + " s of the run");
  AddMetrics(ph, x);
  return x;
}

}  // namespace jointlab::engine
