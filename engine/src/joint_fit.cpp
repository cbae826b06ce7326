// The grey-box joint model's fit: a linear stage, gap/friction starts, the full fit by simulation
// error through the exact RK4 adjoint, at each substep count and (lost motion) each spring.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>

#include "joint_terms.h"
#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/metrics.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {

using namespace joint_terms;  // NOLINT: the model's coefficient layout

const FieldTable<JointFitOptions>& JointFitOptions::Fields() {
  using O = JointFitOptions;
  static const FieldTable<O> kTable = {{{"emphasis", &O::emphasis, Range::NonNegative()},
                                        {"emphasis_knee", &O::emphasis_knee, Range::Positive()}},
                                       {{"drive_states", &O::drive_states, 2, 3},
                                        {"substeps", &O::substeps, 0, 64},
                                        {"linear_iterations", &O::linear_iterations, 0, 100000},
                                        {"iterations", &O::iterations, 1, 100000},
                                        {"restarts", &O::restarts, 1, 16},
                                        {"restart_iterations", &O::restart_iterations, 0, 100000}}};
  return kTable;
}

Status JointFitOptions::Validate() const {
  if (!std::isfinite(radians_per_unit) || radians_per_unit < 0)
    return Status::Invalid("radians_per_unit", "must be finite and >= 0");
  return Fields().Check(*this);
}

JointFitObjective::JointFitObjective(const JointModel& shape, std::vector<std::vector<double>> u,
                                     std::vector<std::vector<double>> y, double emphasis,
                                     double knee, std::vector<bool> mask,
                                     std::vector<double> offsets)
    : shape_(shape),
      u_(std::move(u)),
      y_(std::move(y)),
      q_(emphasis / (knee * knee)),
      mask_(std::move(mask)),
      offsets_(std::move(offsets)),
      roll_(shape) {
  size_t terms = 0, longest = 0;
  for (const auto& v : y_) {
    terms += v.size() > 2 ? v.size() - 2 : 0;
    longest = std::max(longest, v.size());
  }
  inv_terms_ = terms > 0 ? 1.0 / static_cast<double>(terms) : 1.0;
  yhat_.resize(longest);
  dy_.resize(longest);
}

bool JointFitObjective::Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) {
  grad.setZero(theta.size());
  const int nd = shape_.drive_states;
  const double tscale = 1.0 / shape_.ScaledSubstep() / shape_.substeps;  // samples per unit time
  double err = 0.0;
  for (size_t r = 0; r < y_.size(); ++r) {
    const std::vector<double>& y = y_[r];
    const int n = static_cast<int>(y.size());
    if (n < 3) continue;
    const std::vector<double> x0 = JointInitialState(nd, y[0], (y[1] - y[0]) * tscale);
    roll_.SetOffset(r < offsets_.size() ? offsets_[r] : 0.0);
    if (!roll_.Forward(theta.data(), x0.data(), u_[r].data(), n, yhat_.data())) return false;
    for (int k = 0; k < n; ++k) {
      if (k < JointModel::Lead()) {
        dy_[static_cast<size_t>(k)] = 0.0;
        continue;
      }
      const double e = yhat_[static_cast<size_t>(k)] - y[static_cast<size_t>(k)];
      err += e * e * (1.0 + q_ * e * e);
      dy_[static_cast<size_t>(k)] = 2.0 * e * (1.0 + 2.0 * q_ * e * e) * inv_terms_;
    }
    roll_.Backward(theta.data(), dy_.data(), grad.data(), nullptr, nullptr);
  }
  f = err * inv_terms_;
  for (size_t i = 0; i < mask_.size() && i < static_cast<size_t>(grad.size()); ++i)
    if (mask_[i]) grad[static_cast<Eigen::Index>(i)] = 0.0;
  return std::isfinite(f) && grad.allFinite();
}

// ---------------------------------------------------------------------------------------------

namespace {

// A generic start in scaled units: a servo of unit bandwidth (per time_scale) on a spring of
// twice that frequency, a small gap and little friction.
Eigen::VectorXd InitialTheta(const Layout& L, double bandwidth, double gap, double coulomb) {
  Eigen::VectorXd t = Eigen::VectorXd::Zero(L.count);
  auto set = [&](Phys p, double v) {
    if (L.raw[p] >= 0) t[L.raw[p]] = v;
  };
  const double w = bandwidth;
  set(kVv, -1.4 * w);
  set(kVe, w * w);
  set(kVg, 0.0);
  set(kVt, 0.0);
  set(kVz, 0.0);
  set(kZv, 0.0);
  set(kZz, -0.2 * w);
  set(kZe, 0.2 * w);
  set(kZg, 0.0);
  set(kZt, 0.0);
  set(kK, InvSoftplus(4.0 * w * w));
  set(kC, InvSoftplus(1.0 * w));
  set(kB, InvSoftplus(std::max(gap, 1e-6)));
  set(kS, InvSoftplus(std::max(0.25 * gap, 1e-6)));
  set(kF, InvSoftplus(std::max(coulomb, 1e-8)));
  set(kR, InvSoftplus(0.01 * w));
  set(kEps, InvSoftplus(1e-4));
  set(kK2, InvSoftplus(1e-9));  // no stiffening: the restarts with lost motion give it one
  set(kB2, InvSoftplus(std::max(gap, 1e-6)));
  return t;
}

double Rms(const std::vector<double>& a, const std::vector<double>& b, size_t from) {
  double s = 0.0;
  size_t n = 0;
  for (size_t k = from; k < a.size(); ++k) {
    s += (a[k] - b[k]) * (a[k] - b[k]);
    ++n;
  }
  return n ? std::sqrt(s / static_cast<double>(n)) : 0.0;
}

}  // namespace

std::vector<int> JointSubstepCandidates(const JointFitOptions& options) {
  if (options.substeps > 0) return {options.substeps};
  return {2, 4};
}

namespace {

// One structure (with lost motion or not) at one substep count (o.substeps > 0).
Result<JointFitResult> FitOneJointStructure(const std::vector<MeasuredRecord>& fit,
                                            const std::vector<MeasuredRecord>& validation,
                                            double step, double time_scale, double angle_scale,
                                            const JointFitOptions& o, bool lost_motion,
                                            const IterationCallback& on_iteration);

}  // namespace

Result<JointFitResult> FitJointModel(const std::vector<MeasuredRecord>& fit,
                                     const std::vector<MeasuredRecord>& validation, double step,
                                     double time_scale, double angle_scale,
                                     const JointFitOptions& o,
                                     const IterationCallback& on_iteration) {
  JL_RETURN_IF_ERROR(o.Validate());
  if (o.lost_motion == JointLostMotion::kAuto) {
    // Without lost motion first (every substep candidate), then with it at the substeps kept;
    // the one that predicts the selection records better is kept. Progress: the first's.
    JointFitOptions plain = o;
    plain.lost_motion = JointLostMotion::kOff;
    auto a = FitJointModel(fit, validation, step, time_scale, angle_scale, plain, on_iteration);
    if (!a.ok()) return a.status();
    if (a->report.full.cancelled || a->report.linear.cancelled) return a;
    JointFitOptions lm = o;
    lm.substeps = a->model.substeps;
    const int total = static_cast<int>(JointSubstepCandidates(plain).size()) *
                      (o.linear_iterations + o.iterations);
    IterationCallback cb;
    if (on_iteration) cb = [&on_iteration, total](int, double f) { return on_iteration(total, f); };
    auto b = FitOneJointStructure(fit, validation, step, time_scale, angle_scale, lm, true, cb);
    if (!b.ok()) {  // the spring without lost motion stands; the statement says why
      a->report.statement += "; the fit with lost motion failed (" + b.status().message() + ")";
      return a;
    }
    char text[160];
    const bool with = b->report.selection_rmse < a->report.selection_rmse;
    std::snprintf(text, sizeof text,
                  "; %s lost motion (selection RMSE %.4g with it, %.4g without, data unit)",
                  with ? "kept the spring with" : "kept the spring without",
                  b->report.selection_rmse, a->report.selection_rmse);
    JointFitResult& kept = with ? *b : *a;
    kept.report.statement += text;
    if (b->report.full.cancelled) a->report.full.cancelled = true;
    return std::move(kept);
  }
  const bool lm = o.lost_motion == JointLostMotion::kOn;
  if (o.substeps > 0)
    return FitOneJointStructure(fit, validation, step, time_scale, angle_scale, o, lm,
                                on_iteration);
  {
    // Each candidate in turn; progress runs on over both, and the selection RMSE decides.
    const std::vector<int> cands = JointSubstepCandidates(o);
    const int per = o.linear_iterations + o.iterations;
    std::optional<JointFitResult> kept;
    std::string tried;
    for (size_t i = 0; i < cands.size(); ++i) {
      JointFitOptions one = o;
      one.substeps = cands[i];
      const int base = static_cast<int>(i) * per;
      IterationCallback cb;
      if (on_iteration)
        cb = [&on_iteration, base](int it, double f) { return on_iteration(base + it, f); };
      auto r = FitOneJointStructure(fit, validation, step, time_scale, angle_scale, one, lm, cb);
      if (!r.ok()) return r.status();
      char b[96];
      std::snprintf(b, sizeof b, "%s%d substeps %.4g", tried.empty() ? "" : ", ", cands[i],
                    r->report.selection_rmse);
      tried += b;
      const bool cancelled = r->report.full.cancelled || r->report.linear.cancelled;
      // NaN compares false: a candidate that is not finite never displaces a finite one.
      if (!kept || r->report.selection_rmse < kept->report.selection_rmse ||
          !std::isfinite(kept->report.selection_rmse))
        kept = std::move(*r);
      if (cancelled) break;
    }
    kept->report.statement += "; kept " + std::to_string(kept->model.substeps) +
                              " RK4 substeps of " + tried + " (selection RMSE, data unit)";
    return std::move(*kept);
  }
}

namespace {

Result<JointFitResult> FitOneJointStructure(const std::vector<MeasuredRecord>& fit,
                                            const std::vector<MeasuredRecord>& validation,
                                            double step, double time_scale, double angle_scale,
                                            const JointFitOptions& o, bool lost_motion,
                                            const IterationCallback& on_iteration) {
  if (fit.empty()) return Status::Invalid("data", "needs at least one record");
  if (!(step > 0) || !std::isfinite(step)) return Status::Invalid("step", "must be > 0 s");
  if (!(time_scale > 0) || !std::isfinite(time_scale))
    return Status::Invalid("time_scale", "must be > 0 s");
  // Records at the model step.
  std::vector<std::vector<double>> us, ys;
  double peak = 0.0;
  for (const MeasuredRecord& r : fit) {
    us.push_back(ResampleLinear(r.u, r.dt, step));
    ys.push_back(ResampleLinear(r.y, r.dt, step));
    if (ys.back().size() < 10)
      return Status::Invalid(r.name, "is shorter than 10 samples at the model step");
    for (double v : ys.back()) peak = std::max(peak, std::fabs(v));
  }
  JointModel m;
  m.drive_states = o.drive_states;
  m.substeps = o.substeps;
  m.gravity = o.gravity;
  m.lost_motion = lost_motion;
  m.radians_per_unit = o.radians_per_unit;
  m.step = step;
  m.time_scale = time_scale;
  m.angle_scale = angle_scale > 0 ? angle_scale : (peak > 0 ? peak : 1.0);
  const double inv = 1.0 / m.angle_scale;
  // Angles are measured from each record's first sample: the model depends on differences only.
  // The gravity term alone sees the absolute angle: each record's origin goes to the rollout.
  std::vector<std::vector<double>> su = us, sy = ys;
  std::vector<double> offsets(sy.size(), 0.0);
  double acc2 = 0.0;
  size_t nacc = 0;
  const double Ts = step / time_scale;  // model step in scaled time
  for (size_t r = 0; r < sy.size(); ++r) {
    const double off = sy[r][0];
    offsets[r] = off * inv;
    for (double& v : su[r]) v = (v - off) * inv;
    for (double& v : sy[r]) v = (v - off) * inv;
    for (size_t k = 1; k + 1 < sy[r].size(); ++k) {
      const double a = (sy[r][k + 1] - 2 * sy[r][k] + sy[r][k - 1]) / (Ts * Ts);
      acc2 += a * a;
      ++nacc;
    }
  }
  const double acc_rms = nacc ? std::sqrt(acc2 / static_cast<double>(nacc)) : 1.0;
  JointFitResult res;
  JointFitReport& rep = res.report;
  int done = 0;  // progress for on_iteration
  const int total = o.linear_iterations + o.iterations;
  auto progress = [&](int base) -> IterationCallback {
    return [&, base](int it, double f) {
      return !on_iteration || on_iteration(std::min(total, base + it), f);
    };
  };
  // Stage 0: the servo bandwidth of the start, by simulation error of the linear structure.
  const int np = JointModel::ParameterCount(o.drive_states, o.gravity, lost_motion);
  const Layout L(o.drive_states, o.gravity, lost_motion);
  std::vector<bool> lin_mask(static_cast<size_t>(np), false);
  for (Phys p : {kB, kS, kF, kEps, kK2, kB2})
    if (L.raw[p] >= 0) lin_mask[static_cast<size_t>(L.raw[p])] = true;
  JointFitObjective lin(m, su, sy, o.emphasis, o.emphasis_knee, lin_mask, offsets);
  Eigen::VectorXd best;
  double best_f = std::numeric_limits<double>::infinity();
  Eigen::VectorXd g;
  for (double w : {0.25, 0.5, 1.0, 2.0, 4.0}) {
    Eigen::VectorXd t = InitialTheta(L, w, 1e-4, 1e-8);
    double f = 0.0;
    if (lin.Evaluate(t, f, g) && f < best_f) {
      best_f = f;
      best = t;
    }
  }
  if (!std::isfinite(best_f))
    return Status(StatusCode::kInternal, "the grey-box model cannot be evaluated at any start");
  // Stage 1: the linear structure (gap and friction held near zero).
  OptimizerOptions oo;
  oo.method = OptimizerMethod::kLbfgs;
  oo.max_iterations = o.linear_iterations;
  oo.tolerance = 1e-12;
  auto r1 = Minimize(lin, best, oo, progress(done));
  if (!r1.ok()) return r1.status();
  rep.linear = *r1;
  done += o.linear_iterations;
  if (rep.linear.cancelled) {
    rep.full.End(Termination::kCancelled, "stopped on request");
    m.theta = best;
    res.model = m;
    return res;
  }
  // Stage 2: restarts over the gap and the friction, then the best continues.
  JointFitObjective full(m, su, sy, o.emphasis, o.emphasis_knee, {}, offsets);
  const double gaps[] = {0.01, 0.03,  0.003, 0.06, 0.001, 0.02,  0.1,  0.005,
                         0.04, 0.015, 0.002, 0.08, 0.007, 0.025, 0.05, 0.012};
  const double fr[] = {0.5, 1.0, 0.2, 0.5, 0.1, 2.0, 0.5, 1.0,
                       0.3, 0.7, 0.2, 1.0, 0.5, 0.5, 1.0, 0.3};
  const int each = o.restarts > 1 ? std::min(o.restart_iterations, o.iterations) : 0;
  // With lost motion (the structure's second fit, see FitJointModel) half the starts, each
  // with a stiffening of a tenth of the linear stage's spring: the fit finds what it is.
  const int starts = L.lost_motion ? (o.restarts + 1) / 2 : o.restarts;
  int kept = 0;
  double kept_f = std::numeric_limits<double>::infinity();
  Eigen::VectorXd kept_t = best;
  for (int i = 0; i < starts; ++i) {
    Eigen::VectorXd t = best;
    t[L.raw[kB]] = InvSoftplus(gaps[i]);
    t[L.raw[kS]] = InvSoftplus(0.25 * gaps[i]);
    t[L.raw[kF]] = InvSoftplus(std::max(1e-8, fr[i] * acc_rms));
    if (L.lost_motion) {
      t[L.raw[kB2]] = InvSoftplus(gaps[i]);
      t[L.raw[kK2]] = InvSoftplus(std::max(0.1 * Softplus(best[L.raw[kK]]), 1e-9));
    }
    if (each > 0) {
      OptimizerOptions oi = oo;
      oi.max_iterations = each;
      auto ri = Minimize(full, t, oi, progress(done));
      if (!ri.ok()) return ri.status();
      if (ri->cancelled) {
        rep.full = *ri;
        break;
      }
    }
    double f = 0.0;
    if (!full.Evaluate(t, f, g)) f = std::numeric_limits<double>::infinity();
    rep.restart_objective.push_back(f);
    if (f < kept_f || i == 0) {
      kept_f = f;
      kept = i;
      kept_t = t;
    }
  }
  done += each;
  // The figures of a fitted theta in the data unit: on the fitted records and on the selection
  // records (the validation records, else the fitted ones).
  auto score = [&](const JointModel& mm, double& fitted, double& selection) {
    double ss = 0.0;
    size_t cnt = 0;
    for (size_t r = 0; r < ys.size(); ++r) {
      const std::vector<double> yh = mm.Simulate(us[r], ys[r]);
      const double e = Rms(ys[r], yh, 2);
      ss += e * e * static_cast<double>(ys[r].size() - 2);
      cnt += ys[r].size() - 2;
    }
    fitted = cnt ? std::sqrt(ss / static_cast<double>(cnt)) : 0.0;
    selection = fitted;
    if (validation.empty()) return;
    ss = 0.0;
    cnt = 0;
    for (const MeasuredRecord& v : validation) {
      const std::vector<double> u = ResampleLinear(v.u, v.dt, step);
      const std::vector<double> y = ResampleLinear(v.y, v.dt, step);
      if (y.size() < 3) continue;
      const std::vector<double> yh = mm.Simulate(u, y);
      const double e = Rms(y, yh, 2);
      ss += e * e * static_cast<double>(y.size() - 2);
      cnt += y.size() - 2;
    }
    selection = cnt ? std::sqrt(ss / static_cast<double>(cnt)) : fitted;
  };
  rep.restart_kept = kept;
  if (!rep.full.cancelled) {
    OptimizerOptions of = oo;
    of.max_iterations = std::max(0, o.iterations - each);
    auto r2 = Minimize(full, kept_t, of, progress(done));
    if (!r2.ok()) return r2.status();
    rep.full = *r2;
  }
  m.theta = kept_t;
  score(m, rep.fitted_rmse, rep.selection_rmse);
  res.model = m;
  rep.statement = "grey-box joint model (" + std::to_string(o.drive_states) + " drive states" +
                  (o.gravity ? " and a gravity load" : "") +
                  (lost_motion ? (o.gravity ? ", lost motion, " : " and lost motion, ") : ", ") +
                  std::to_string(np) + " parameters): linear stage " +
                  TerminationName(rep.linear.termination) + ", " + std::to_string(starts) +
                  " gap/friction starts, #" + std::to_string(rep.restart_kept) +
                  " continued, full fit " + TerminationName(rep.full.termination);
  return res;
}

}  // namespace

}  // namespace jointlab::engine
