// The controller room's training: options, the network as applied, and the three stages
// (the objectives they minimise are in controller_objectives.cpp).
#include "jointlab/engine/controller.h"

#include "jointlab/check.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <variant>

#include "fast_math.h"
#include "jointlab/engine/metrics.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Linear interpolation of r (spacing dt) at fractional index s, holding the ends.
inline double At(const std::vector<double>& r, double s) {
  if (s <= 0.0) return r.front();
  const size_t i = static_cast<size_t>(s);
  if (i + 1 >= r.size()) return r.back();
  const double a = s - static_cast<double>(i);
  return (1.0 - a) * r[i] + a * r[i + 1];
}

}  // namespace

const FieldTable<ControllerOptions>& ControllerOptions::Fields() {
  using O = ControllerOptions;
  static const FieldTable<O> kTable = {
      {{"lambda2", &O::lambda2, Range::NonNegative()},
       {"distill_lambda2", &O::distill_lambda2, Range::Between(-1.0, 1e300), "-1 = lambda2"},
       {"lambda3", &O::lambda3, Range::NonNegative()},
       {"sharpen_factor", &O::sharpen_factor, Range::NonNegative(), "0 = never"},
       {"sharpen_lambda2", &O::sharpen_lambda2, Range::NonNegative()},
       {"lambda_u", &O::lambda_u, Range::NonNegative()},
       {"emphasis", &O::emphasis, Range::NonNegative()},
       {"emphasis_knee", &O::emphasis_knee, Range::Positive()},
       {"random_amplitude_deg", &O::random_amplitude_deg, Range::NonNegative(),
        "0 = the reference's peak"},
       {"random_bandwidth_hz", &O::random_bandwidth_hz, Range::NonNegative(), "0 = automatic"},
       {"random_weight", &O::random_weight, Range::NonNegative()},
       {"trajectory_duration", &O::trajectory_duration, {0.0, 600.0, true}, "s"},
       {"trajectory_periods", &O::trajectory_periods, Range::Between(0.0, 100.0),
        "of the reference after the washout; 0 = trajectory_duration alone"},
       {"washout", &O::washout, Range::NonNegative(), "s"},
       {"guard_factor", &O::guard_factor, Range::NonNegative()},
       {"guard_ratio", &O::guard_ratio, Range::NonNegative()},
       {"guard_floor", &O::guard_floor, Range::NonNegative()},
       {"optimal_smoothness", &O::optimal_smoothness, Range::NonNegative()},
       {"optimal_continuation", &O::optimal_continuation, Range::Between(1.0, 1e4),
        "x the grey-box model's smoothing at the start; 1 = none"},
       {"default_correction_factor", &O::default_correction_factor, Range::NonNegative(),
        "x the reference's peak; 0 = no bound"}},
      {{"preview", &O::preview, 1, 1000},
       {"hidden", &O::hidden, 1, 512},
       {"random_trajectories", &O::random_trajectories, 0, 64},
       {"optimal_iterations", &O::optimal_iterations, 0, 100000},
       {"optimal_continuation_iterations", &O::optimal_continuation_iterations, 0, 100000},
       {"distill_iterations", &O::distill_iterations, 0, 100000},
       {"distill_starts", &O::distill_starts, 1, 16},
       {"fine_tune_iterations", &O::fine_tune_iterations, 0, 100000}}};
  return kTable;
}

Status ControllerOptions::Validate() const {
  JL_RETURN_IF_ERROR(Fields().Check(*this));
  if (!(model_error >= 0.0) || !std::isfinite(model_error))
    return Status::Invalid("model_error", "must be finite and >= 0 (model unit; 0 = unknown)");
  if (washout >= trajectory_duration)
    return Status::Invalid("washout", "must be in [0, trajectory_duration) s");
  if (!(max_correction >= 0.0) || !std::isfinite(max_correction))
    return Status::Invalid("max_correction", "must be finite and >= 0 (0 = the default bound)");
  if (!(max_rate >= 0.0) || !std::isfinite(max_rate))
    return Status::Invalid("max_rate", "must be finite and >= 0 (0 = no bound)");
  return optimizer.Validate();
}

Eigen::VectorXd InitControllerParameters(const ControllerModel& c, uint64_t seed) {
  const MlpShape s = c.Shape();
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(s.ParameterCount());
  SplitMix64 rng(seed * 0x9E3779B97F4A7C15ull + 17);
  InitMlp(s, theta.data(), rng, 1.0, c.form == ControllerForm::kResidual ? 0.0 : 0.5);
  return theta;
}

Status ControllerModel::Validate() const {
  if (preview < 0 || preview > 1000) return Status::Invalid("preview", "must be within 0..1000");
  if (hidden < 1 || hidden > 512) return Status::Invalid("hidden", "must be within 1..512");
  if (!(angle_scale > 0) || !std::isfinite(angle_scale))
    return Status::Invalid("angle_scale", "must be finite and > 0");
  if (!(step > 0) || !std::isfinite(step)) return Status::Invalid("step", "must be finite and > 0");
  if (theta.size() != Shape().ParameterCount())
    return Status::Invalid("theta", "has " + std::to_string(theta.size()) +
                                        " weights; the shape needs " +
                                        std::to_string(Shape().ParameterCount()));
  for (Eigen::Index i = 0; i < theta.size(); ++i)
    if (!std::isfinite(theta[i])) return Status::Invalid("theta", "must be finite numbers");
  return Status::Ok();
}

std::vector<double> ControllerModel::Apply(const std::vector<double>& r, double dt, size_t from,
                                           size_t to, size_t* saturated) const {
  JL_DEMAND(Validate().ok(), "a controller is applied only with a valid structure and weights");
  JL_DEMAND(dt > 0, "the sample spacing is > 0");
  std::vector<double> u = r;
  const MlpShape s = Shape();
  const MlpView c(s, theta.data());
  Eigen::VectorXd in(s.inputs), g(s.hidden);
  const double ratio = step / dt;
  to = std::min(to, r.size());
  const double max_step = max_rate > 0.0 ? max_rate * dt : 0.0;
  double prev = 0.0;  // the correction of the sample before (0: u = r before `from`)
  size_t limited = 0;
  for (size_t k = from; k < to; ++k) {
    for (int j = 0; j <= preview; ++j)
      in[j] = At(r, static_cast<double>(k) + j * ratio) / angle_scale;
    g = c.Wh * in + c.bh;
    fastmath::TanhInPlace(g.data(), s.hidden);
    const double out = (c.Wo.row(0).dot(g) + c.bo[0]) * angle_scale;
    double d = (form == ControllerForm::kResidual ? r[k] : 0.0) + out - r[k];
    bool hit = false;
    // Saturated 1e-12 inside the bound, so that u - r read back (or converted to degrees) never
    // shows a value past it through rounding.
    const double inside = max_correction * (1.0 - 1e-12);
    if (max_correction > 0.0 && std::fabs(d) > inside) {
      d = std::copysign(inside, d);
      hit = true;
    }
    if (max_step > 0.0 && std::fabs(d - prev) > max_step) {
      d = prev + std::copysign(max_step, d - prev);
      hit = true;
    }
    if (hit) ++limited;
    prev = d;
    u[k] = r[k] + d;
  }
  if (saturated) *saturated = limited;
  return u;
}

namespace {

// Stage 1's start: through a grey-box model, its inverse along each trajectory (the best of four
// friction smoothings by the stage's own cost, clipped to the bound), kept only where it scores
// better than zero. Writes the start into d; returns what it is, in words.
std::string InverseStart(const TrainingModel& model, const ControllerModel& c,
                         const std::vector<ControllerTrajectory>& set, OptimalInputObjective& oi,
                         double dmax, bool enabled, Eigen::VectorXd& d) {
  d.setZero(oi.Dimension());
  const JointModel* jm = std::get_if<JointModel>(&model);
  if (!enabled || jm == nullptr || std::fabs(jm->step - c.step) > 1e-9 * c.step) return "zero";
  Eigen::VectorXd grad, cand(d.size());
  double best = std::numeric_limits<double>::infinity();
  if (double f = 0.0; oi.Evaluate(d, f, grad)) best = f;
  std::string kept = "zero";
  for (double factor : {1.0, 3.0, 10.0, 30.0}) {
    bool ok = true;
    for (size_t i = 0; i < set.size() && ok; ++i) {
      std::vector<double> r(set[i].r);
      for (double& v : r) v *= c.angle_scale;
      const std::vector<double> inv = jm->InverseCorrection(r, factor);
      ok = inv.size() == r.size();
      for (int k = 0; ok && k < set[i].length; ++k) {
        const double v = inv[static_cast<size_t>(k)] / c.angle_scale;
        cand[oi.Offset(i) + k] = dmax > 0.0 ? std::clamp(v, -dmax, dmax) : v;
      }
    }
    double f = 0.0;
    if (!ok || !oi.Evaluate(cand, f, grad) || !(f < best)) continue;
    best = f;
    d = cand;
    char text[64];
    std::snprintf(text, sizeof text, "inverse, friction smoothing x%g", factor);
    kept = text;
  }
  return kept;
}

}  // namespace

Result<ControllerResult> TrainController(const TrainingModel& model,
                                         const std::vector<double>& r_in, double dt,
                                         const ControllerOptions& o,
                                         const IterationCallback& on_iteration,
                                         double unit_per_rad) {
  JL_RETURN_IF_ERROR(o.Validate());
  if (r_in.size() < 2) return Status::Invalid("reference", "needs at least two samples");
  if (!(dt > 0.0) || !std::isfinite(dt)) return Status::Invalid("dt", "must be > 0 s");
  for (size_t k = 0; k < r_in.size(); ++k)
    if (!std::isfinite(r_in[k]))
      return Status::Invalid("reference", "sample " + std::to_string(k) + " is not finite");
  if (!(unit_per_rad >= 0.0) || !std::isfinite(unit_per_rad))
    return Status::Invalid("unit_per_rad", "must be finite and >= 0");
  if (unit_per_rad == 0.0 && o.random_amplitude_deg > 0.0)
    return Status::Invalid("random_amplitude_deg",
                           "is an angle; for a model of a linear axis leave it 0 (the "
                           "reference's peak)");
  ControllerResult res;
  ControllerModel& c = res.controller;
  c.preview = o.preview;
  c.hidden = o.hidden;
  c.form = o.form;
  double r_peak = 0.0;
  for (double v : r_in) r_peak = std::max(r_peak, std::fabs(v));
  if (const auto* rknn = std::get_if<RknnModel>(&model)) {
    c.angle_scale = rknn->scaling.angle;
    c.step = rknn->scaling.step;
  } else if (const auto* joint = std::get_if<JointModel>(&model)) {
    JL_RETURN_IF_ERROR(joint->Validate().WithFieldPrefix("model"));
    c.angle_scale = r_peak > 0.0 ? r_peak : 1.0;
    c.step = joint->step;
  } else {
    const LinearNeuralModel& ln = std::get<LinearNeuralModel>(model);
    c.angle_scale = r_peak > 0.0 ? r_peak : 1.0;
    c.step = ln.Step();
  }
  c.max_correction =
      o.max_correction > 0.0 ? o.max_correction : o.default_correction_factor * r_peak;
  c.max_rate = o.max_rate;
  res.dt = c.step;
  int L = static_cast<int>(std::lround(o.trajectory_duration / c.step));
  if (L < 10) return Status::Invalid("trajectory_duration", "gives fewer than 10 model steps");
  // The reference's training trajectory: from its start, at the model step, held past its end.
  std::vector<double> r = ResampleLinear(r_in, dt, c.step);
  if (r.size() < 2 + static_cast<size_t>(o.preview))
    return Status::Invalid("preview",
                           "reaches past the reference: N4 * step must be shorter than it");
  // A slow reference: as many of its periods after the washout as the paper's trajectory holds
  // of its own, within the reference (and its preview) and kTrajectoryStretch x the duration.
  // RMS frequency of r's first `count` samples, Hz (0 for a constant one, -1 for zeros).
  auto rms_frequency = [&](size_t count) {
    double ms = 0.0, msd = 0.0;
    for (size_t k = 0; k < count; ++k) {
      ms += r[k] * r[k];
      const double d = (r[k + 1] - r[k]) / c.step;
      msd += d * d;
    }
    return ms > 0.0 ? std::sqrt(msd / ms) / (2.0 * kPi) : -1.0;
  };
  if (o.trajectory_periods > 0.0) {
    const double f_ref = rms_frequency(r.size() - 1);
    if (f_ref > 0.0) {
      const double want = o.washout + o.trajectory_periods / f_ref;
      // Within a quarter period the trajectory stays as it is: the RMS frequency of a reference
      // that does not hold whole periods is off by a few per cent (the paper's sine over its 3.5
      // s), and the paper's trajectory, which the rule reproduces, should not move by it.
      if (want > o.trajectory_duration + 0.25 / f_ref) {
        const int avail = static_cast<int>(r.size()) - 1 - o.preview;
        const int cap = std::min(
            avail,
            static_cast<int>(std::lround(kTrajectoryStretch * o.trajectory_duration / c.step)));
        L = std::max(L, std::min(cap, static_cast<int>(std::lround(want / c.step))));
      }
    }
  }
  res.trajectory_s = static_cast<double>(L) * c.step;
  const size_t need = static_cast<size_t>(L + o.preview);
  r.resize(need, r.back());
  double peak = 0.0;
  for (size_t k = 0; k < static_cast<size_t>(L); ++k) peak = std::max(peak, std::fabs(r[k]));
  const double f_traj = rms_frequency(static_cast<size_t>(L));
  const double f_mean = f_traj >= 0.0 ? f_traj : 1.0;
  std::vector<ControllerTrajectory> set;
  const int washout = static_cast<int>(std::lround(o.washout / c.step));
  auto scaled = [&](std::vector<double> v, double w) {
    for (double& x : v) x /= c.angle_scale;
    set.push_back({std::move(v), L, washout, w});
  };
  scaled(r, 1.0);
  for (int i = 0; i < o.random_trajectories; ++i) {
    ReferenceSpec rs;
    rs.kind = ReferenceKind::kRandom;
    rs.duration = static_cast<double>(need) * c.step;
    // The generator works in degrees and returns radians; a peak in the model's unit goes
    // through it unchanged (peak * kRadToDeg "degrees" come back as peak).
    rs.amplitude_deg =
        o.random_amplitude_deg > 0 ? o.random_amplitude_deg * unit_per_rad : peak * kRadToDeg;
    rs.bandwidth_hz =
        o.random_bandwidth_hz > 0 ? o.random_bandwidth_hz : 1.5 * std::max(f_mean, 0.1);
    rs.seed = o.seed * 1000003ull + static_cast<uint64_t>(i);
    rs.fade_in = std::min(0.2, 0.2 * rs.duration);
    auto v = SampleReference(rs, c.step);
    if (!v.ok()) return v.status();
    v->resize(need, v->back());
    scaled(std::move(*v), o.random_weight);
  }
  ControllerObjective objective(model, c, set, o);
  c.theta = InitControllerParameters(c, o.seed);
  const SampleWindow judged{static_cast<size_t>(washout), static_cast<size_t>(L)};
  const std::vector<double> r_judged(r.begin(), r.begin() + L);
  // A stage's figures: the model's prediction of the reference's trajectory (scaled yhat).
  auto add_stage = [&](const char* name, const OptimizerReport& rep, std::vector<double> yh) {
    for (double& v : yh) v *= c.angle_scale;
    const ErrorStats e = ErrorOver(r_judged, yh, judged);
    res.stages.push_back({name, rep, e.max_deg / kRadToDeg, e.rms_deg / kRadToDeg, ""});
  };
  // Progress over every stage in turn, as one count that never steps back.
  int done = 0;
  const int total = o.ProgressTotal();
  auto progress = [&](int base) -> IterationCallback {
    if (!on_iteration) return {};
    return [&, base](int it, double f) { return on_iteration(std::min(total, base + it), f); };
  };
  std::vector<double> u, yhat;
  if (o.training == ControllerTraining::kCost) {
    auto report = Minimize(objective, c.theta, o.optimizer, progress(0));
    if (!report.ok()) return report.status();
    res.report = std::move(*report);
    objective.Predict(c.theta, 0, u, yhat);
    add_stage("cost", res.report, yhat);
  } else {
    // Stage 1: the optimal correction for every trajectory, inside the bounds.
    const double dmax = c.max_correction > 0.0 ? c.max_correction / c.angle_scale : 0.0;
    const double max_step = c.max_rate > 0.0 ? c.max_rate * c.step / c.angle_scale : 0.0;
    OptimalInputObjective oi(model, c.angle_scale, set, o, max_step);
    Eigen::VectorXd d = Eigen::VectorXd::Zero(oi.Dimension());
    Eigen::VectorXd lo, hi;
    if (dmax > 0.0) {
      lo = Eigen::VectorXd::Constant(oi.Dimension(), -dmax);
      hi = Eigen::VectorXd::Constant(oi.Dimension(), dmax);
    }
    const std::string start = InverseStart(model, c, set, oi, dmax, o.optimal_inverse_start, d);
    OptimizerOptions lb = o.optimizer;
    lb.method = OptimizerMethod::kLbfgs;  // box bounds by projection
    lb.max_iterations = o.optimal_iterations;
    // The continuation: through ever less smoothed copies of a grey-box model first.
    std::vector<double> factors;
    const JointModel* jm = std::get_if<JointModel>(&model);
    if (jm != nullptr)
      for (double f = o.optimal_continuation; f > 1.0 + 1e-9; f /= 3.0) factors.push_back(f);
    const int passes = static_cast<int>(factors.size()) + 1;
    // The smoothed passes' iterations (optimal_continuation_iterations, 0: optimal_iterations
    // each), then optimal_iterations through the model itself; the progress spreads them over
    // the stage's optimal_iterations, so the count never steps back.
    OptimizerOptions lp = lb;
    lp.max_iterations = o.optimal_continuation_iterations > 0 ? o.optimal_continuation_iterations
                                                              : o.optimal_iterations;
    const double all = static_cast<double>(lp.max_iterations) * (passes - 1) + o.optimal_iterations;
    auto pass_progress = [&](int pass) -> IterationCallback {
      if (!on_iteration) return {};
      const double before = static_cast<double>(lp.max_iterations) * pass;
      return [&, before](int it, double f) {
        const int shared =
            static_cast<int>(o.optimal_iterations * std::min(1.0, (before + it) / all));
        return on_iteration(std::min(total, done + shared), f);
      };
    };
    for (size_t i = 0; i < factors.size(); ++i) {
      OptimalInputObjective smooth(TrainingModel{jm->Smoothed(factors[i])}, c.angle_scale, set, o,
                                   max_step);
      auto rs = Minimize(smooth, d, lp, pass_progress(static_cast<int>(i)),
                         dmax > 0.0 ? &lo : nullptr, dmax > 0.0 ? &hi : nullptr);
      if (!rs.ok()) return rs.status();
      if (rs->cancelled) break;  // the last pass stops at once too and reports it
    }
    auto r1 = Minimize(oi, d, lb, pass_progress(passes - 1), dmax > 0.0 ? &lo : nullptr,
                       dmax > 0.0 ? &hi : nullptr);
    if (!r1.ok()) return r1.status();
    done += o.optimal_iterations;
    res.optimal_yhat = oi.Predict(d, 0);
    for (double& v : res.optimal_yhat) v *= c.angle_scale;
    add_stage("optimal_input", *r1, oi.Predict(d, 0));
    res.stages.back().start = start;
    res.optimal_u.resize(static_cast<size_t>(L));
    for (int k = 0; k < L; ++k)
      res.optimal_u[static_cast<size_t>(k)] =
          (set[0].r[static_cast<size_t>(k)] + d[oi.Offset(0) + k]) * c.angle_scale;
    res.report = *r1;
    if (!r1->cancelled) {
      // Stage 2: the network fitted to those corrections.
      std::vector<std::vector<double>> targets(set.size());  // kept for a sharpened refit
      for (size_t i = 0; i < set.size(); ++i) {
        targets[i].resize(static_cast<size_t>(set[i].length));
        for (int k = 0; k < set[i].length; ++k)
          targets[i][static_cast<size_t>(k)] =
              d[oi.Offset(i) + k] +
              (c.form == ControllerForm::kResidual ? 0.0 : set[i].r[static_cast<size_t>(k)]);
      }
      // In whitened coordinates: the preview's samples are nearly collinear, and the slope and
      // curvature that tell where a reversal is would be lost beside the level.
      Eigen::MatrixXd white;
      Eigen::VectorXd mean;
      if (o.whiten) {
        WhiteningOf(set, o.preview, o.preview, white, mean);
        objective.SetInputTransform(white, mean);
      }
      // Stages 2 and 3 with a given weight of the fit; `anchored`: the fine-tuning's weight
      // term pulls toward the fitted network instead of toward zero. Writes the network into
      // theta, its stages into res.stages (named fit_name, tune_name); false: cancelled.
      const Eigen::VectorXd theta0 = c.theta;
      auto fit_and_tune = [&](double fit_lambda2, bool anchored, const char* fit_name,
                              const char* tune_name, Eigen::VectorXd& theta) -> Result<bool> {
        DistillObjective dist(c, set, targets, fit_lambda2, o.preview, white, mean);
        lb.max_iterations = o.distill_iterations;
        // Each start from its own seeded weights; the one closest to the optimal input is kept
        // (by the fit itself, not by its cost through the model, which would favour the network
        // that leans hardest on the model's error).
        Result<OptimizerReport> r2 = Status(StatusCode::kInternal, "no distillation ran");
        double best_cost = std::numeric_limits<double>::infinity();
        Eigen::VectorXd kept = theta0;
        for (int k = 0; k < o.distill_starts; ++k) {
          Eigen::VectorXd th = k == 0 ? theta0 : InitControllerParameters(c, o.seed + 7919u * k);
          auto rk = Minimize(dist, th, lb, progress(done));
          if (!rk.ok()) return rk.status();
          done += o.distill_iterations;
          const bool cancelled = rk->cancelled;
          double f = 0.0;
          Eigen::VectorXd g;
          const bool finite = o.distill_starts == 1 || dist.Evaluate(th, f, g);
          if (k == 0 || (finite && f < best_cost)) {
            best_cost = finite ? f : best_cost;
            kept = th;
            r2 = std::move(rk);
          }
          if (cancelled) break;
        }
        theta = kept;
        objective.Predict(theta, 0, u, yhat);
        add_stage(fit_name, *r2, yhat);
        res.report = *r2;
        if (r2->cancelled) return false;
        // Stage 3 (option): cost (7) from the fitted network (in the same coordinates).
        if (o.fine_tune_iterations > 0) {
          OptimizerOptions ft = o.optimizer;
          ft.max_iterations = o.fine_tune_iterations;
          if (anchored) objective.SetAnchor(theta);
          auto r3 = Minimize(objective, theta, ft, progress(done));
          objective.SetAnchor({});
          if (!r3.ok()) return r3.status();
          done += o.fine_tune_iterations;
          objective.Predict(theta, 0, u, yhat);
          add_stage(tune_name, *r3, yhat);
          res.report = *r3;
          if (r3->cancelled) return false;
        }
        return true;
      };
      auto first = fit_and_tune(o.distill_lambda2 >= 0.0 ? o.distill_lambda2 : o.lambda2, false,
                                "distilled", "fine_tuned", c.theta);
      if (!first.ok()) return first.status();
      // The sharpened refit, where the network and not the model limits the tracking.
      const double reached = res.stages.back().predicted_max_error / c.angle_scale;
      const double floor = o.model_error / c.angle_scale;
      if (*first && o.sharpen_factor > 0.0 && floor > 0.0 && reached > o.sharpen_factor * floor) {
        const OptimizerReport before = res.report;
        Eigen::VectorXd sharp;
        auto second = fit_and_tune(o.sharpen_lambda2, true, "sharpened_fit", "sharpened", sharp);
        if (!second.ok()) return second.status();
        const bool better = *second && res.stages.back().name == std::string("sharpened") &&
                            res.stages.back().predicted_max_error / c.angle_scale < reached;
        char text[160];
        std::snprintf(text, sizeof text,
                      "%s: the fine-tuned network's predicted max %.3g > %g x the model's error "
                      "%.3g (model unit)",
                      better ? "kept" : "not kept (no better)", reached * c.angle_scale,
                      o.sharpen_factor, o.model_error);
        res.stages.back().start = text;
        if (better) {
          c.theta = sharp;
        } else {
          res.report = before;  // the stages stay in the report, the note says why
        }
      }
      if (o.whiten) {
        FoldInputTransform(c.Shape(), white, mean, c.theta);
        objective.SetInputTransform({}, {});
      }
    }
  }
  objective.Predict(c.theta, 0, u, yhat);
  res.r.assign(r.begin(), r.begin() + L);
  res.u = u;
  res.yhat = yhat;
  for (double& v : res.u) v *= c.angle_scale;
  for (double& v : res.yhat) v *= c.angle_scale;
  const ErrorStats e =
      ErrorOver(res.r, res.yhat, {static_cast<size_t>(washout), static_cast<size_t>(L)});
  res.predicted_max_error_deg = e.max_deg;
  res.predicted_rmse_deg = e.rms_deg;
  res.predicted_max_error = e.max_deg / kRadToDeg;
  res.predicted_rmse = e.rms_deg / kRadToDeg;
  std::vector<double> ypass = objective.PredictPassThrough(0);
  for (double& v : ypass) v *= c.angle_scale;
  const ErrorStats ep =
      ErrorOver(res.r, ypass, {static_cast<size_t>(washout), static_cast<size_t>(L)});
  res.passthrough_max_error = ep.max_deg / kRadToDeg;
  res.passthrough_rmse = ep.rms_deg / kRadToDeg;
  return res;
}

}  // namespace jointlab::engine
