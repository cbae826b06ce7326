#include "jointlab/engine/identify.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/parallel.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {

namespace {

// Appends the report of a run that continued where `into` stopped: counts and times add up,
// the history goes on (its first entry is the point `into` ended at), the end state is the new.
void AppendReport(OptimizerReport& into, const OptimizerReport& rep) {
  const bool first_report = into.objective_history.empty();
  into.iterations += rep.iterations;
  into.evaluations += rep.evaluations;
  into.wall_s += rep.wall_s;
  into.evaluation_s += rep.evaluation_s;
  if (first_report) into.initial_objective = rep.initial_objective;
  into.final_objective = rep.final_objective;
  // The last stage says how the whole ended.
  into.method = rep.method;
  into.termination = rep.termination;
  into.status = rep.status;
  into.converged = rep.converged;
  into.cancelled = rep.cancelled;
  into.objective_history.insert(into.objective_history.end(),
                                rep.objective_history.begin() + (first_report ? 0 : 1),
                                rep.objective_history.end());
}

}  // namespace

const FieldTable<IdentifyOptions>& IdentifyOptions::Fields() {
  using O = IdentifyOptions;
  static const FieldTable<O> kTable = {
      {{"step", &O::step, {0.0, 1.0, true}, "s"},
       {"time_scale", &O::time_scale, Range::Positive(), "s"},
       {"angle_scale", &O::angle_scale, Range::NonNegative(), "rad; 0 = automatic"},
       {"lambda1", &O::lambda1, Range::NonNegative()},
       {"emphasis", &O::emphasis, Range::NonNegative()},
       {"emphasis_knee", &O::emphasis_knee, Range::Positive()},
       {"first_stage", &O::first_stage, Range::Between(0.0, 1.0)},
       {"plausibility_factor", &O::plausibility_factor, Range::Positive()},
       {"race_factor", &O::race_factor, Range::NonNegative()}},
      {{"shooting_window", &O::shooting_window, 2, 1000000},
       {"restarts", &O::restarts, 1, 64},
       {"restart_iterations", &O::restart_iterations, 0, 1000000},
       {"attempts", &O::attempts, 1, 16}}};
  return kTable;
}

Status IdentifyOptions::Validate() const {
  JL_RETURN_IF_ERROR(shape.Validate());
  JL_RETURN_IF_ERROR(Fields().Check(*this));
  if (threads < 1 || threads > 64) return Status::Invalid("threads", "must be within 1..64");
  if (race_factor > 0.0 && race_factor < 1.0)
    return Status::Invalid("race_factor", "must be 0 (never stop) or >= 1");
  return optimizer.Validate();
}

std::vector<FitSequence> FitSequences(const IdentifyOptions& o, int n, bool with_full) {
  std::vector<FitSequence> seq;
  const int lead = o.shape.Lead();
  for (double sign : {1.0, -1.0}) {
    if (sign < 0 && !o.mirror) break;
    if (o.cost == FitCost::kSingleRollout || (o.full_rollout && with_full))
      seq.push_back({lead, n - lead, sign});
    if (o.cost == FitCost::kMultipleShooting)
      for (int s = lead; s < n - 1; s += o.shooting_window)
        seq.push_back({s, std::min(o.shooting_window, n - s), sign});
  }
  return seq;
}

RknnFitObjective::RknnFitObjective(const RknnShape& shape, double scaled_step,
                                   std::vector<double> u, std::vector<double> y,
                                   std::vector<FitSequence> sequences, double lambda1,
                                   double emphasis, double knee)
    : shape_(shape),
      hs_(scaled_step),
      u_(std::move(u)),
      y_(std::move(y)),
      seq_(std::move(sequences)),
      lambda1_(lambda1),
      roll_(shape),
      z_(shape.n1 + shape.n2),
      q_(emphasis > 0.0 ? emphasis / (knee * knee) : 0.0) {
  size_t terms = 0;
  for (const FitSequence& s : seq_) terms += static_cast<size_t>(s.length);
  inv_terms_ = terms ? 1.0 / static_cast<double>(terms) : 1.0;
  // Batches of sequences of similar length, rolled in lock step; shorter ones are padded at
  // their end, where zero output weights make the padding contribute nothing.
  std::vector<size_t> order(seq_.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return seq_[a].length > seq_[b].length; });
  for (size_t i = 0; i < order.size();) {
    Batch batch;
    batch.length = seq_[order[i]].length;
    while (i < order.size() && seq_[order[i]].length * 5 >= batch.length * 4)
      batch.members.push_back(order[i++]);
    batches_.push_back(std::move(batch));
  }
}

bool RknnFitObjective::Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) {
  grad.setZero(theta.size());
  double sum = 0.0;
  const int nz = shape_.n1 + shape_.n2;
  for (const Batch& batch : batches_) {
    const int B = static_cast<int>(batch.members.size()), L = batch.length;
    Z_.resize(nz, B);
    G0_.resize(shape_.hidden_i, B);
    X0_.resize(shape_.states, B);
    us_.assign(static_cast<size_t>(L) * B, 0.0);
    yhat_.resize(static_cast<size_t>(L) * B);
    dy_.assign(static_cast<size_t>(L) * B, 0.0);
    for (int b = 0; b < B; ++b) {
      const FitSequence& s = seq_[batch.members[static_cast<size_t>(b)]];
      for (int j = 0; j < shape_.n1; ++j)
        z_[j] = s.sign * u_[static_cast<size_t>(s.start - shape_.n1 + j)];
      for (int j = 0; j < shape_.n2; ++j)
        z_[shape_.n1 + j] = s.sign * y_[static_cast<size_t>(s.start - shape_.n2 + j)];
      InitialForward(shape_, theta.data(), z_, x0_, g_);
      Z_.col(b) = z_;
      G0_.col(b) = g_;
      X0_.col(b) = x0_;
      for (int k = 0; k < s.length; ++k)
        us_[static_cast<size_t>(k) * B + b] = s.sign * u_[static_cast<size_t>(s.start + k)];
    }
    roll_.ForwardBatch(theta.data(), hs_, X0_, us_.data(), L, B, yhat_.data());
    for (int b = 0; b < B; ++b) {
      const FitSequence& s = seq_[batch.members[static_cast<size_t>(b)]];
      for (int k = 0; k < s.length; ++k) {
        const size_t kb = static_cast<size_t>(k) * B + b;
        const double e = yhat_[kb] - s.sign * y_[static_cast<size_t>(s.start + k)];
        const double e2 = e * e;
        sum += e2 + q_ * e2 * e2;
        dy_[kb] = (2.0 * e + 4.0 * q_ * e2 * e) * inv_terms_;
      }
    }
    roll_.BackwardBatch(theta.data(), hs_, dy_.data(), grad.data(), dX0_, nullptr);
    for (int b = 0; b < B; ++b) {
      z_ = Z_.col(b);
      g_ = G0_.col(b);
      dx0_ = dX0_.col(b);
      InitialBackward(shape_, theta.data(), z_, g_, dx0_, grad.data());
    }
  }
  f = sum * inv_terms_ + lambda1_ * theta.squaredNorm();
  grad += 2.0 * lambda1_ * theta;
  return std::isfinite(f);
}

Result<IdentifyResult> Identify(const std::vector<double>& u_in, const std::vector<double>& y_in,
                                double dt, const IdentifyOptions& o,
                                const IterationCallback& on_iteration, const IdentifyCheck& check) {
  JL_RETURN_IF_ERROR(o.Validate());
  if (u_in.size() != y_in.size())
    return Status::Invalid("data", "u and y must have the same length");
  if (!(dt > 0.0) || !std::isfinite(dt)) return Status::Invalid("data.dt", "must be > 0 (seconds)");
  for (size_t k = 0; k < u_in.size(); ++k) {
    if (!std::isfinite(u_in[k]))
      return Status::Invalid("data.u[" + std::to_string(k) + "]", "must be finite");
    if (!std::isfinite(y_in[k]))
      return Status::Invalid("data.y[" + std::to_string(k) + "]", "must be finite");
  }
  IdentifyResult r;
  r.dt = o.step;
  r.u = ResampleLinear(u_in, dt, o.step);
  r.y = ResampleLinear(y_in, dt, o.step);
  const int n = static_cast<int>(r.u.size());
  const int lead = o.shape.Lead();
  if (n < lead + 10)
    return Status::Invalid("data", "has " + std::to_string(n) +
                                       " samples at the model step; needs at least " +
                                       std::to_string(lead + 10) + " (max(N1, N2) + 10)");
  double scale = o.angle_scale;
  if (scale == 0.0) {
    for (double v : r.y) scale = std::max(scale, std::fabs(v));
    for (double v : r.u) scale = std::max(scale, std::fabs(v));
  }
  if (!(scale > 0.0)) return Status::Invalid("data", "is all zeros: nothing to identify");
  r.lead = lead;
  r.model.shape = o.shape;
  r.model.scaling = {scale, o.step, o.time_scale};
  std::vector<double> us(r.u), ys(r.y);
  for (double& v : us) v /= scale;
  for (double& v : ys) v /= scale;
  // Multiple shooting in two stages: the short windows alone (well conditioned), then with the
  // full rollout, which makes the model hold over the whole window. The first stage is run from
  // `restarts` initialisations; the second continues the one whose second-stage cost is lowest.
  const bool staged = o.cost == FitCost::kMultipleShooting && o.full_rollout && o.first_stage > 0.0;
  const int first =
      staged ? static_cast<int>(std::lround(o.first_stage * o.optimizer.max_iterations)) : 0;
  const double hs = r.model.scaling.ScaledStep();
  RknnFitObjective second(o.shape, hs, us, ys, FitSequences(o, n, true), o.lambda1, o.emphasis,
                          o.emphasis_knee);
  OptimizerReport total;
  std::string stop_reason;  // set when `check` stops the fit
  Eigen::VectorXd theta = InitRknnParameters(o.shape, o.seed);
  // Progress: the iterations of every initialisation and stage, in the order they run, scaled
  // to 0..max_iterations, so a progress bar never steps back.
  const int trial = staged && first > 0 && o.restarts > 1 && o.restart_iterations > 0
                        ? std::min(first, o.restart_iterations)
                        : first;
  const int first_units = staged && first > 0 ? o.restarts * trial + (first - trial) : 0;
  const double unit_scale = static_cast<double>(o.optimizer.max_iterations) /
                            std::max(1, first_units + o.optimizer.max_iterations - first);
  auto report_progress = [&](int units, double obj) {
    if (!on_iteration) return true;
    return on_iteration(static_cast<int>(std::lround(units * unit_scale)), obj);
  };
  if (staged && first > 0) {
    RknnFitObjective windows(o.shape, hs, us, ys, FitSequences(o, n, false), o.lambda1, o.emphasis,
                             o.emphasis_knee);
    OptimizerOptions oo = o.optimizer;
    oo.max_iterations = trial;
    double best = std::numeric_limits<double>::infinity();
    Eigen::VectorXd best_theta = theta, grad(theta.size());
    OptimizerReport best_report;
    // The initialisations are independent: on o.threads threads, each with its own objective
    // (their scratch is not shared); the choice below goes through them in order, as a serial
    // run would. Progress: the iterations of all of them together, reported one at a time.
    const int par = std::min(o.threads, o.restarts);
    double parallel_wall = 0.0;  // s, of the initialisations run side by side
    std::vector<Eigen::VectorXd> starts(static_cast<size_t>(o.restarts));
    std::vector<Result<OptimizerReport>> reps(static_cast<size_t>(o.restarts),
                                              Status(StatusCode::kInternal, "not run"));
    std::mutex progress_mu;
    std::vector<int> units(static_cast<size_t>(o.restarts), 0);
    bool stop_all = false;
    auto run_restart = [&](int k, RknnFitObjective& obj) {
      Eigen::VectorXd& t = starts[static_cast<size_t>(k)];
      t = InitRknnParameters(o.shape, o.seed + 1000u * static_cast<uint64_t>(k));
      // A stop request is honoured in every restart.
      reps[static_cast<size_t>(k)] = Minimize(obj, t, oo, [&, k](int it, double f) {
        if (par <= 1) return report_progress(k * trial + it, f);
        std::lock_guard<std::mutex> lock(progress_mu);
        if (stop_all) return false;
        units[static_cast<size_t>(k)] = it;
        int sum = 0;
        for (int u : units) sum += u;
        if (!report_progress(sum, f)) stop_all = true;
        return !stop_all;
      });
    };
    if (par > 1) {
      std::vector<std::unique_ptr<RknnFitObjective>> objs;
      std::vector<std::function<void()>> tasks;
      for (int k = 0; k < o.restarts; ++k) {
        objs.push_back(std::make_unique<RknnFitObjective>(o.shape, hs, us, ys,
                                                          FitSequences(o, n, false), o.lambda1,
                                                          o.emphasis, o.emphasis_knee));
        tasks.push_back([&, k] { run_restart(k, *objs[static_cast<size_t>(k)]); });
      }
      const auto t0 = std::chrono::steady_clock::now();
      RunInParallel(tasks, par);
      // Side by side, the initialisations' wall time is the section's, not their sum.
      parallel_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    for (int k = 0; k < o.restarts; ++k) {
      if (par <= 1) run_restart(k, windows);
      const Eigen::VectorXd& t = starts[static_cast<size_t>(k)];
      auto& rep = reps[static_cast<size_t>(k)];
      if (!rep.ok()) return rep.status();
      double v = 0.0;
      if (second.Evaluate(t, v, grad) && v < best) {
        best = v;
        best_theta = t;
        best_report = *rep;
      }
      total.evaluations += rep->evaluations;
      total.evaluation_s += rep->evaluation_s;
      if (par <= 1) total.wall_s += rep->wall_s;
      if (rep->cancelled) {
        best_report = *rep;
        break;
      }
      if (check) {
        r.model.theta = best_theta;
        stop_reason = check("restart " + std::to_string(k + 1), r.model);
        if (!stop_reason.empty()) break;
      }
    }
    total.wall_s += parallel_wall;
    theta = best_theta;
    if (trial < first && !best_report.cancelled && stop_reason.empty()) {
      // The chosen initialisation continues the first stage alone.
      OptimizerOptions rest = o.optimizer;
      rest.max_iterations = first - trial;
      auto rep = Minimize(windows, theta, rest, [&](int it, double obj) {
        return report_progress(o.restarts * trial + it, obj);
      });
      if (!rep.ok()) return rep.status();
      AppendReport(best_report, *rep);
      total.evaluations += rep->evaluations;
      total.evaluation_s += rep->evaluation_s;
      total.wall_s += rep->wall_s;
    }
    const int ev = total.evaluations;
    const double es = total.evaluation_s, ws = total.wall_s;
    total.evaluations = total.iterations = 0;
    total.evaluation_s = total.wall_s = 0.0;
    AppendReport(total, best_report);
    total.evaluations = ev;
    total.evaluation_s = es;
    total.wall_s = ws;
    if (check && stop_reason.empty() && !total.cancelled) {
      r.model.theta = theta;
      stop_reason = check("first stage", r.model);
    }
    if (!stop_reason.empty()) {
      total.status.clear();
      total.End(Termination::kStoppedEarly, stop_reason);
    }
  }
  if (!total.cancelled && stop_reason.empty()) {
    OptimizerOptions oo = o.optimizer;
    oo.max_iterations = o.optimizer.max_iterations - first;
    auto rep = Minimize(second, theta, oo,
                        [&](int it, double obj) { return report_progress(first_units + it, obj); });
    if (!rep.ok()) return rep.status();
    AppendReport(total, *rep);
  }
  r.report = std::move(total);
  r.model.theta = theta;
  r.yhat.assign(static_cast<size_t>(lead), 0.0);
  const std::vector<double> tail =
      r.model.Simulate(r.u, r.y, static_cast<size_t>(lead), static_cast<size_t>(n - lead));
  r.yhat.insert(r.yhat.end(), tail.begin(), tail.end());
  for (int k = 0; k < lead; ++k) r.yhat[static_cast<size_t>(k)] = r.y[static_cast<size_t>(k)];
  return r;
}

Result<ModelFit> EvaluateModel(const RknnModel& model, const std::vector<double>& u,
                               const std::vector<double>& y, double dt, double from) {
  if (u.size() != y.size()) return Status::Invalid("y", "must have as many samples as u");
  ModelFit fit;
  fit.dt = model.scaling.step;
  fit.u = ResampleLinear(u, dt, fit.dt);
  fit.y = ResampleLinear(y, dt, fit.dt);
  const int n = static_cast<int>(fit.u.size());
  fit.lead = model.shape.Lead();
  if (n < fit.lead + 2)
    return Status::Invalid("", "has " + std::to_string(n) +
                                   " samples at the model step; needs at least " +
                                   std::to_string(fit.lead + 2));
  fit.yhat = fit.y;
  const std::vector<double> tail = model.Simulate(fit.u, fit.y, static_cast<size_t>(fit.lead),
                                                  static_cast<size_t>(n - fit.lead));
  std::copy(tail.begin(), tail.end(), fit.yhat.begin() + fit.lead);
  ScoreModelFit(fit, from);
  return fit;
}

void ScoreModelFit(ModelFit& fit, double from) {
  SampleWindow w = WindowOf(from, 1e300, fit.dt, fit.y.size());
  w.begin = std::max(w.begin, static_cast<size_t>(fit.lead));
  fit.begin = static_cast<int>(w.begin);
  const ErrorStats e = ErrorOver(fit.y, fit.yhat, w);
  fit.max_error_deg = e.max_deg;
  fit.rmse_deg = e.rms_deg;
  const double amp = HalfPeakToPeakDeg(fit.y, w);
  fit.accuracy = amp > 0.0 ? 1.0 - e.max_deg / amp : 0.0;
  fit.fit_percent = FitPercent(fit.y, fit.yhat, w);
  fit.nonfinite = e.nonfinite;
  fit.first_nonfinite_s = static_cast<double>(e.first_nonfinite) * fit.dt;
}

}  // namespace jointlab::engine
