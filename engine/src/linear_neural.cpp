#include "jointlab/engine/linear_neural.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "jointlab/engine/reference.h"

namespace jointlab::engine {

namespace {

// The neural part's input: the rate of u (data unit per second), u[1] - u[0] at k = 0.
std::vector<double> Rate(const std::vector<double>& u, double step) {
  std::vector<double> r(u.size(), 0.0);
  for (size_t k = 1; k < u.size(); ++k) r[k] = (u[k] - u[k - 1]) / step;
  if (r.size() > 1) r[0] = r[1];
  return r;
}

// RMS of the simulation error over several records together, from `from` in each; `each`
// (optional) receives every record's own RMS.
template <typename Sim>
double RecordsRms(const std::vector<MeasuredRecord>& recs, size_t from, Sim simulate,
                  std::vector<double>* each = nullptr) {
  double s = 0.0;
  size_t n = 0;
  if (each) each->clear();
  for (const MeasuredRecord& r : recs) {
    const std::vector<double> yhat = simulate(r);
    double sr = 0.0;
    size_t nr = 0;
    for (size_t k = from; k < r.y.size(); ++k, ++nr) sr += (r.y[k] - yhat[k]) * (r.y[k] - yhat[k]);
    if (each) each->push_back(nr ? std::sqrt(sr / static_cast<double>(nr)) : 0.0);
    s += sr;
    n += nr;
  }
  return n ? std::sqrt(s / static_cast<double>(n)) : 0.0;
}

Result<std::vector<MeasuredRecord>> Resampled(const std::vector<MeasuredRecord>& in, double step,
                                              size_t min_samples, const std::string& role) {
  std::vector<MeasuredRecord> out;
  for (size_t i = 0; i < in.size(); ++i) {
    const MeasuredRecord& r = in[i];
    const std::string field = role + "[" + std::to_string(i) + "]";
    if (r.u.size() != r.y.size())
      return Status::Invalid(field, "u and y must have the same length");
    if (!(r.dt > 0.0) || !std::isfinite(r.dt)) return Status::Invalid(field, "dt must be > 0 s");
    for (size_t k = 0; k < r.u.size(); ++k)
      if (!std::isfinite(r.u[k]) || !std::isfinite(r.y[k]))
        return Status::Invalid(field, "sample " + std::to_string(k) + " is not finite");
    MeasuredRecord m;
    m.name = r.name;
    m.dt = step;
    m.u = ResampleLinear(r.u, r.dt, step);
    m.y = ResampleLinear(r.y, r.dt, step);
    if (m.u.size() < min_samples)
      return Status::Invalid(
          field, (r.name.empty() ? "the record" : r.name) + " has " + std::to_string(m.u.size()) +
                     " samples at the model step; needs at least " + std::to_string(min_samples) +
                     " (the model's initial window + 10)");
    out.push_back(std::move(m));
  }
  return out;
}

}  // namespace

const FieldTable<LinearNeuralOptions>& LinearNeuralOptions::Fields() {
  using O = LinearNeuralOptions;
  static const FieldTable<O> kTable = {{{"min_gain", &O::min_gain, Range::Between(0.0, 0.5)},
                                        {"give_up_at", &O::give_up_at, Range::Between(0.0, 1.0)}},
                                       {{"linear_order", &O::linear_order, 0, 4},
                                        {"linear_iterations", &O::linear_iterations, 1, 10000},
                                        {"check_every", &O::check_every, 1, 100000}}};
  return kTable;
}

Status LinearNeuralOptions::Validate() const {
  return Fields().Check(*this);
}

int MinRecordSamples(const RknnShape& shape) {
  return std::max(4, shape.Lead()) + 10;
}

int LinearNeuralModel::Lead() const {
  return std::max(linear.order, neural.shape.Lead());
}

std::vector<double> LinearNeuralModel::SimulateLinear(const std::vector<double>& u,
                                                      const std::vector<double>& y) const {
  std::vector<double> yl = linear.Simulate(u, y);
  const size_t lead = std::min(static_cast<size_t>(Lead()), y.size());
  std::copy(y.begin(), y.begin() + static_cast<std::ptrdiff_t>(lead), yl.begin());
  return yl;
}

std::vector<double> LinearNeuralModel::Simulate(const std::vector<double>& u,
                                                const std::vector<double>& y) const {
  const size_t lead = static_cast<size_t>(Lead());
  if (!neural_active || u.size() <= lead) return SimulateLinear(u, y);
  // The linear simulation itself (its residual before the lead starts the neural part), once.
  const std::vector<double> ylin = linear.Simulate(u, y);
  std::vector<double> yhat = ylin;
  std::copy(y.begin(), y.begin() + static_cast<std::ptrdiff_t>(lead), yhat.begin());
  std::vector<double> us = Rate(u, Step()), es(u.size());
  for (size_t k = 0; k < u.size(); ++k) {
    us[k] /= u_scale;
    es[k] = (y[k] - ylin[k]) / e_scale;  // read only before the lead
  }
  const std::vector<double> corr = neural.Simulate(us, es, lead, u.size() - lead);
  for (size_t k = lead; k < u.size(); ++k) yhat[k] = ylin[k] + e_scale * corr[k - lead];
  return yhat;
}

LinearNeuralModel LinearModelAlone(const LinearOeModel& linear, const RknnShape& shape,
                                   double time_scale) {
  LinearNeuralModel m;
  m.linear = linear;
  m.neural.shape = shape;
  m.neural.scaling = {1.0, linear.dt, time_scale};
  m.neural.theta = Eigen::VectorXd::Zero(shape.ParameterCount());
  m.neural_active = false;
  return m;
}

Result<ModelFit> EvaluateModel(const LinearNeuralModel& model, const std::vector<double>& u,
                               const std::vector<double>& y, double dt, double from) {
  if (u.size() != y.size()) return Status::Invalid("y", "must have as many samples as u");
  ModelFit fit;
  fit.dt = model.Step();
  fit.u = ResampleLinear(u, dt, fit.dt);
  fit.y = ResampleLinear(y, dt, fit.dt);
  fit.lead = model.Lead();
  if (fit.u.size() < static_cast<size_t>(fit.lead) + 2)
    return Status::Invalid("", "has " + std::to_string(fit.u.size()) +
                                   " samples at the model step; needs at least " +
                                   std::to_string(fit.lead + 2));
  fit.yhat = model.Simulate(fit.u, fit.y);
  ScoreModelFit(fit, from);
  return fit;
}

Result<LinearOeFit> FitLinearOeChosen(const std::vector<MeasuredRecord>& fit,
                                      const std::vector<MeasuredRecord>& validation, int order,
                                      int iterations, std::vector<double>* order_rmse) {
  if (fit.empty()) return Status::Invalid("data", "needs at least one record");
  std::vector<LinearOeRecord> recs, vals;
  for (const MeasuredRecord& r : fit) recs.push_back({&r.u, &r.y});
  for (const MeasuredRecord& r : validation) vals.push_back({&r.u, &r.y});
  LinearOeOptions lo;
  lo.max_iterations = iterations;
  // The linear fit names records "records[i]"; here they are the job's "data[i]".
  auto renamed = [](const Status& st) {
    std::string f = st.field();
    if (f.rfind("records", 0) == 0) f = "data" + f.substr(7);
    return Status(st.code(), st.message(), f.empty() ? "data" : f);
  };
  if (order > 0) {
    lo.order = order;
    auto f = FitLinearOe(recs, fit.front().dt, lo);
    if (!f.ok()) return renamed(f.status());
    return f;
  }
  auto sel = SelectLinearOe(recs, vals, fit.front().dt, lo);
  if (!sel.ok()) return renamed(sel.status());
  if (order_rmse) *order_rmse = sel->validation_rmse;
  return std::move(sel->chosen);
}

Result<LinearNeuralResult> IdentifyLinearNeural(const std::vector<MeasuredRecord>& fit_in,
                                                const std::vector<MeasuredRecord>& val_in,
                                                const IdentifyOptions& o,
                                                const LinearNeuralOptions& lo,
                                                const IterationCallback& on_iteration) {
  JL_RETURN_IF_ERROR(o.Validate());
  JL_RETURN_IF_ERROR(lo.Validate());
  if (fit_in.empty()) return Status::Invalid("data", "needs at least one record");
  const size_t min_samples = static_cast<size_t>(MinRecordSamples(o.shape));
  auto fit_r = Resampled(fit_in, o.step, min_samples, "data");
  if (!fit_r.ok()) return fit_r.status();
  auto val_r = Resampled(val_in, o.step, min_samples, "validation");
  if (!val_r.ok()) return val_r.status();
  const std::vector<MeasuredRecord>& fit = *fit_r;
  const std::vector<MeasuredRecord>& val = *val_r;

  LinearNeuralResult res;
  LinearNeuralReport& rep = res.report;
  LinearNeuralModel& m = res.model;
  auto lin = FitLinearOeChosen(fit, val, lo.linear_order, lo.linear_iterations,
                               &rep.order_validation_rmse);
  if (!lin.ok()) return lin.status();
  m.linear = lin->model;
  rep.linear = lin->report;
  rep.linear_order = m.linear.order;
  rep.order_chosen_on_validation = lo.linear_order == 0 && !val.empty();

  m.neural.shape = o.shape;
  m.neural.scaling = {1.0, o.step, o.time_scale};
  const int L = m.Lead();

  // Per-signal scales: the input's rate by its RMS (about zero), the residual by its RMS. The
  // correction sees how the input moves, not where it is: what a closed loop leaves to a linear
  // model (friction, backlash, lost motion) follows the motion, and a rate input carries over
  // to records that visit other positions.
  double suu = 0.0, see = 0.0;
  size_t nu = 0, ne = 0;
  std::vector<std::vector<double>> resid, rates;
  for (const MeasuredRecord& r : fit) {
    std::vector<double> yl = m.linear.Simulate(r.u, r.y);
    rates.push_back(Rate(r.u, o.step));
    for (size_t k = 0; k < r.u.size(); ++k) {
      yl[k] = r.y[k] - yl[k];
      const double v = rates.back()[k];
      suu += v * v;
      ++nu;
      if (k >= static_cast<size_t>(L)) {
        see += yl[k] * yl[k];
        ++ne;
      }
    }
    resid.push_back(std::move(yl));
  }
  const double var = suu / static_cast<double>(nu);
  m.u_scale = var > 0.0 ? std::sqrt(var) : 1.0;
  m.e_scale = ne && see > 0.0 ? std::sqrt(see / static_cast<double>(ne)) : 1.0;

  // The scaled records end to end; each rollout stays within its record.
  std::vector<double> us, es;
  std::vector<FitSequence> seq;
  for (size_t i = 0; i < fit.size(); ++i) {
    const int off = static_cast<int>(us.size());
    const int n = static_cast<int>(fit[i].u.size());
    for (int k = 0; k < n; ++k) {
      us.push_back(rates[i][static_cast<size_t>(k)] / m.u_scale);
      es.push_back(resid[i][static_cast<size_t>(k)] / m.e_scale);
    }
    if (o.full_rollout || o.cost == FitCost::kSingleRollout) seq.push_back({off + L, n - L, 1.0});
    if (o.cost == FitCost::kMultipleShooting)
      for (int s = L; s < n - 1; s += o.shooting_window)
        seq.push_back({off + s, std::min(o.shooting_window, n - s), 1.0});
  }
  // The mean square error (the figure compared with the linear model's): no emphasis, no mirror.
  RknnFitObjective objective(o.shape, m.neural.scaling.ScaledStep(), us, es, seq, o.lambda1);

  Eigen::VectorXd theta = InitRknnParameters(o.shape, o.seed);
  // Zero output layer of h: the correction starts at zero, the model at the linear one.
  const int tail = o.shape.hidden_h + 1;
  theta.tail(tail).setZero();

  const std::vector<MeasuredRecord>& sel = val.empty() ? fit : val;
  rep.selected_on_validation = !val.empty();
  auto selection_rms = [&](bool active, std::vector<double>* each) {
    m.neural_active = active;
    return RecordsRms(
        sel, static_cast<size_t>(L), [&](const MeasuredRecord& r) { return m.Simulate(r.u, r.y); },
        each);
  };
  m.neural.theta = theta;
  std::vector<double> linear_each, each;
  rep.linear_selection_rmse = selection_rms(false, &linear_each);
  double best = rep.linear_selection_rmse;
  Eigen::VectorXd best_theta = theta;
  rep.kept_iteration = 0;
  rep.checks.push_back({0, best});
  rep.check_no_worse_on_each.push_back(true);
  auto check = [&](int it, const Eigen::VectorXd& t) {
    if (!t.allFinite()) return;
    m.neural.theta = t;
    const double v = selection_rms(true, &each);
    // Kept only if no selection record does worse than with the linear model alone: a
    // correction that helps one record at another's expense is not kept.
    bool each_ok = true;
    for (size_t i = 0; i < each.size(); ++i)
      if (!(each[i] <= linear_each[i] * (1.0 + 1e-12))) each_ok = false;
    rep.checks.push_back({it, v});
    rep.check_no_worse_on_each.push_back(each_ok);
    if (!each_ok && std::isfinite(v) && v < best) ++rep.checks_worse_on_a_record;
    const bool gains = v <= (1.0 - lo.min_gain) * rep.linear_selection_rmse;
    if (std::isfinite(v) && v < best && each_ok && gains) {
      best = v;
      best_theta = t;
      rep.kept_iteration = it;
    }
  };
  // L-BFGS updates theta in place before each callback, so the checks see the current point;
  // Ipopt writes it only at the end, where the last check below looks at it.
  int last_checked = 0;
  // A correction that has not found half the gain it needs by give_up_at of its iterations
  // stops there (it is not kept anyway unless the rest of its fit found the other half and more).
  const double give_up_rmse = (1.0 - 0.5 * lo.min_gain) * rep.linear_selection_rmse;
  const int give_up_it =
      lo.give_up_at > 0.0 ? static_cast<int>(std::ceil(lo.give_up_at * o.optimizer.max_iterations))
                          : std::numeric_limits<int>::max();
  double best_check = rep.linear_selection_rmse;
  bool gave_up = false;
  auto rep_n = Minimize(objective, theta, o.optimizer, [&](int it, double obj) {
    if (it > 0 && it % lo.check_every == 0 && o.optimizer.method == OptimizerMethod::kLbfgs) {
      check(it, theta);
      last_checked = it;
      if (std::isfinite(rep.checks.back().second))
        best_check = std::min(best_check, rep.checks.back().second);
      if (it >= give_up_it && it < o.optimizer.max_iterations && !(best_check < give_up_rmse)) {
        gave_up = true;
        return false;
      }
    }
    return on_iteration ? on_iteration(it, obj) : true;
  });
  if (!rep_n.ok()) return rep_n.status();
  rep.neural = *rep_n;
  if (gave_up) {
    char b[256];
    std::snprintf(b, sizeof b,
                  "stopped at iteration %d of %d: its best selection RMSE %.4g (data unit) is not "
                  "below %.4g, half the gain (rknn.min_gain) it must show over the linear model",
                  rep.neural.iterations, o.optimizer.max_iterations, best_check, give_up_rmse);
    rep.neural.status.clear();
    rep.neural.End(Termination::kStoppedEarly, b);
  }
  if (rep.neural.iterations != last_checked) check(rep.neural.iterations, theta);

  m.neural.theta = best_theta;
  m.neural_active = rep.kept_iteration > 0;
  rep.selection_rmse = best;
  const char* on = rep.selected_on_validation ? "validation" : "fitted";
  char buf[400];
  if (m.neural_active) {
    std::snprintf(buf, sizeof buf,
                  "the neural correction lowers the %s RMSE from %.6g to %.6g (%.1f %%) over the "
                  "linear OE(%d) model; kept at iteration %d of %d",
                  on, rep.linear_selection_rmse, best,
                  100.0 * (1.0 - best / rep.linear_selection_rmse), m.linear.order,
                  rep.kept_iteration, rep.neural.iterations);
  } else {
    std::snprintf(buf, sizeof buf,
                  "the neural correction did not beat the linear OE(%d) model on the %s records "
                  "by %.0f %% (%.6g); the model returned is the linear one",
                  m.linear.order, on, 100.0 * lo.min_gain, rep.linear_selection_rmse);
  }
  rep.statement = buf;
  if (rep.checks_worse_on_a_record > 0)
    rep.statement += "; " + std::to_string(rep.checks_worse_on_a_record) +
                     " checked iterations lowered the combined RMSE but did worse than the linear "
                     "model on some record and were not kept";
  return res;
}

}  // namespace jointlab::engine
