#include "spec_runner.h"

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <map>
#include <optional>
#include <stdexcept>
#include <type_traits>
#include <variant>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/identify.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/linear_oe.h"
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
engine::IterationCallback Relay(const RunContext& ctx, const std::string& phase) {
  return [&ctx, phase](int it, double obj) {
    if (ctx.on_progress) ctx.on_progress({phase, it, obj});
    return !(ctx.cancel && ctx.cancel->load());
  };
}

// The same for a plant run: the iteration is the control period reached, of `total`.
engine::PeriodCallback PlantRelay(const RunContext& ctx, const std::string& phase) {
  return [&ctx, phase](size_t done, size_t total) {
    if (ctx.on_progress)
      ctx.on_progress({phase, static_cast<int>(std::min<size_t>(done, 2000000000)), std::nan(""),
                       static_cast<int64_t>(total)});
    return !(ctx.cancel && ctx.cancel->load());
  };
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
                                               engine::PlantState{}, PlantRelay(ctx, "simulate"));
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

// One measured record of an identify job, at its own spacing, in the job's unit.
struct Measured {
  std::string label;  // "data", "validation[1]", a dataset id
  std::string role;   // "fit", "validation", "test"
  double dt = 1e-3;
  std::vector<double> u, y;          // the record (plant: the window)
  std::vector<double> u_all, y_all;  // plant windows: from the window's start to the end
  double window_s = 0.0;             // length of the record, s
  std::optional<engine::PlantRun> run;
  std::vector<double> r;
  double from = 0.0;           // plant windows: start of the window in the run, s
  std::vector<double> us, ys;  // the record at the model step
};

Result<Measured> MeasureRecord(const JobSpec& spec, const RecordSection& rec, const std::string& at,
                               const RunContext& ctx) {
  Measured m;
  m.label = rec.name.empty() ? at : rec.name;
  if (rec.kind == RecordSection::Kind::kSamples) {
    m.dt = rec.dt;
    m.u = rec.u;
    m.y = rec.y;
    m.window_s = static_cast<double>(m.u.size()) * m.dt;
    return m;
  }
  if (rec.kind == RecordSection::Kind::kDataset)
    return Status::Invalid(at + ".id",
                           "dataset references need the server's store (jointlab serve)");
  auto plant = engine::Plant::Create(spec.plant, spec.plant_options);
  if (!plant.ok()) return plant.status().WithFieldPrefix("plant");
  m.dt = spec.plant_options.control_period;
  const bool window = rec.kind == RecordSection::Kind::kPlant;
  if (!window && !rec.reference.dataset_id.empty())
    return Status::Invalid(at + ".reference.id",
                           "dataset references need the server's store (jointlab serve)");
  auto r = engine::SampleReference(window ? spec.reference.spec : rec.reference.spec, m.dt);
  if (!r.ok()) return r.status().WithFieldPrefix(window ? "reference" : at + ".reference");
  m.r = *r;
  m.run = plant->Simulate(*r, spec.load_torque ? &*spec.load_torque : nullptr, engine::PlantState{},
                          PlantRelay(ctx, "simulate"));
  if (m.run->cancelled) return Status(StatusCode::kCancelled, "cancelled during the plant run");
  if (!window) {
    m.u = m.run->u;
    m.y = m.run->phi_A;
    m.window_s = static_cast<double>(m.u.size()) * m.dt;
    return m;
  }
  const engine::SampleWindow w = engine::WindowOf(rec.from, rec.to, m.dt, r->size());
  m.from = static_cast<double>(w.begin) * m.dt;
  const auto b = static_cast<std::ptrdiff_t>(w.begin), e = static_cast<std::ptrdiff_t>(w.end);
  m.u.assign(m.run->u.begin() + b, m.run->u.begin() + e);
  m.y.assign(m.run->phi_A.begin() + b, m.run->phi_A.begin() + e);
  m.u_all.assign(m.run->u.begin() + b, m.run->u.end());
  m.y_all.assign(m.run->phi_A.begin() + b, m.run->phi_A.end());
  m.window_s = static_cast<double>(w.end - w.begin) * m.dt;
  return m;
}

// Sums of an error over records: RMS and maximum, in the figure unit.
// Max and RMS of y - yhat over several records; both NaN once any sample is not finite.
struct ErrorSum {
  double sq = 0.0, max = 0.0;
  size_t n = 0;
  size_t nonfinite = 0;        // samples where y - yhat is NaN or infinite
  size_t first_nonfinite = 0;  // index of the first (of the first record that has one)
  void Add(const std::vector<double>& y, const std::vector<double>& yhat, size_t from,
           double factor) {
    for (size_t k = from; k < y.size() && k < yhat.size(); ++k) {
      const double e = (y[k] - yhat[k]) * factor;
      ++n;
      if (!std::isfinite(e)) {
        if (nonfinite++ == 0) first_nonfinite = k;
        continue;
      }
      sq += e * e;
      max = std::max(max, std::fabs(e));
    }
  }
  void Merge(const ErrorSum& o) {
    if (nonfinite == 0 && o.nonfinite > 0) first_nonfinite = o.first_nonfinite;
    sq += o.sq;
    max = std::max(max, o.max);
    n += o.n;
    nonfinite += o.nonfinite;
  }
  double Max() const { return nonfinite ? std::nan("") : max; }
  double Rms() const {
    if (nonfinite) return std::nan("");
    return n ? std::sqrt(sq / static_cast<double>(n)) : 0.0;
  }
};

// True when a is the better (lower) error figure: a finite one beats a NaN.
bool Lower(double a, double b) {
  if (!std::isfinite(b)) return std::isfinite(a);
  return std::isfinite(a) && a < b;
}

// Fit percent 100 (1 - ||y - yhat|| / ||y - mean y||) over [from, n) of several records.
struct FitSum {
  double err = 0.0, s = 0.0, ss = 0.0;
  size_t n = 0;
  void Add(const std::vector<double>& y, const std::vector<double>& yhat, size_t from) {
    for (size_t k = from; k < y.size(); ++k) {
      err += (y[k] - yhat[k]) * (y[k] - yhat[k]);
      s += y[k];
      ss += y[k] * y[k];
      ++n;
    }
  }
  void Merge(const FitSum& o) {
    err += o.err;
    s += o.s;
    ss += o.ss;
    n += o.n;
  }
  double Percent() const {
    if (!n) return 0.0;
    const double var = ss - s * s / static_cast<double>(n);
    return var > 0.0 ? 100.0 * (1.0 - std::sqrt(err / var)) : 0.0;
  }
};

// A fit trajectory at the model step: t, u, y, yhat (the job's model), ylin (the linear model).
engine::Trajectory RecordTrajectory(const std::string& name, double dt, double t0,
                                    const std::vector<double>& u, const std::vector<double>& y,
                                    const std::vector<double>& yhat,
                                    const std::vector<double>& ylin) {
  engine::Trajectory t;
  t.name = name;
  t.dt = dt;
  std::vector<double> time = engine::TimeColumn(u.size(), dt);
  for (double& v : time) v += t0;
  t.Add("t", std::move(time));
  t.Add("u", u);
  t.Add("y", y);
  t.Add("yhat", yhat);
  t.Add("ylin", ylin);
  return t;
}

Result<JobOutput> RunIdentify(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  std::vector<Measured> recs;
  JL_RETURN_IF_ERROR(ForEachRecord(
      spec, [&](const RecordSection& r, const std::string& at, const char* role) -> Status {
        auto m = MeasureRecord(spec, r, at, ctx);
        if (!m.ok()) return m.status();
        m->role = std::string(role) == "data" ? "fit" : role;
        recs.push_back(std::move(*m));
        return Status::Ok();
      }));
  const RecordSection& first = spec.data.front();
  const Unit unit = first.kind == RecordSection::Kind::kSamples ? first.unit : Unit::kRad;
  const double factor = FigureFactor(unit);
  const std::string suffix = std::string("_") + FigureUnitName(unit);
  const double step = spec.rknn.step;
  // Every record at the model step, once: the fits and the figures below all read these.
  std::vector<engine::MeasuredRecord> fit_recs, val_recs;
  for (Measured& m : recs) {
    m.us = engine::ResampleLinear(m.u, m.dt, step);
    m.ys = engine::ResampleLinear(m.y, m.dt, step);
    if (m.role == "fit") fit_recs.push_back({m.label, step, m.us, m.ys});
    if (m.role == "validation") val_recs.push_back({m.label, step, m.us, m.ys});
  }
  JobOutput out;
  const auto t1 = Clock::now();

  // The model: linear + neural, the paper's RKNN alone, or (auto, the default) both, the one
  // that validates best kept; the linear model either way.
  std::optional<engine::LinearNeuralResult> hybrid;
  std::optional<engine::IdentifyResult> pure;
  engine::LinearOeModel linear;
  json linear_report;
  const bool try_hybrid = spec.structure != "rknn";
  const bool try_pure =
      spec.structure == "rknn" || (spec.structure == "auto" && fit_recs.size() == 1);
  const int parts = (try_hybrid ? 1 : 0) + (try_pure ? 1 : 0);
  const engine::IterationCallback relay = Relay(ctx, "identify");
  // Progress over every fit in turn on one 0..iterations scale.
  auto part_relay = [&](int part) -> engine::IterationCallback {
    const int n = spec.rknn.optimizer.max_iterations;
    return [&relay, part, n, parts](int it, double obj) {
      return relay((part * n + it) / parts, obj);
    };
  };
  if (try_hybrid) {
    auto h =
        engine::IdentifyLinearNeural(fit_recs, val_recs, spec.rknn, spec.linear, part_relay(0));
    if (!h.ok()) {
      const std::string f = h.status().field();
      const bool record = f.rfind("data", 0) == 0 || f.rfind("validation", 0) == 0;
      return h.status().WithFieldPrefix(record ? "" : "rknn");
    }
    if (h->report.neural.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    hybrid = std::move(*h);
    linear = hybrid->model.linear;
  }
  if (try_pure) {
    auto id = engine::Identify(recs.front().u, recs.front().y, recs.front().dt, spec.rknn,
                               part_relay(try_hybrid ? 1 : 0));
    if (!id.ok())
      return id.status().WithFieldPrefix(id.status().field().rfind("data", 0) == 0 ? "" : "rknn");
    if (id->report.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    pure = std::move(*id);
  }
  const auto t2 = Clock::now();
  if (!hybrid) {
    std::vector<double> order_rmse;
    auto lf = engine::FitLinearOeChosen(fit_recs, val_recs, spec.linear.linear_order,
                                        spec.linear.linear_iterations, &order_rmse);
    if (!lf.ok()) return lf.status().WithFieldPrefix(lf.status().field().empty() ? "data" : "");
    linear = lf->model;
    linear_report = {{"iterations", lf->report.iterations},
                     {"status", lf->report.status},
                     {"validation_rmse_by_order", order_rmse}};
  }
  const auto t3 = Clock::now();
  const double linear_s = hybrid ? hybrid->report.linear.wall_s : Seconds(t2, t3);
  if (hybrid) {
    const engine::LinearNeuralReport& r = hybrid->report;
    linear_report = {{"iterations", r.linear.iterations},
                     {"status", r.linear.status},
                     {"chosen_on_validation", r.order_chosen_on_validation},
                     {"validation_rmse_by_order", r.order_validation_rmse}};
  }
  const int pure_lead = spec.rknn.shape.Lead();
  auto simulate_pure = [&](const std::vector<double>& u, const std::vector<double>& y) {
    std::vector<double> yhat = y;
    const std::vector<double> tail =
        pure->model.Simulate(u, y, static_cast<size_t>(pure_lead), u.size() - pure_lead);
    std::copy(tail.begin(), tail.end(), yhat.begin() + pure_lead);
    return yhat;
  };
  // Both fitted: the one with the lower RMSE on the selection records (validation, else the
  // fitted ones), over the samples both simulate.
  json candidates = json::object();
  if (hybrid && pure) {
    const std::vector<engine::MeasuredRecord>& sel = val_recs.empty() ? fit_recs : val_recs;
    const size_t from = static_cast<size_t>(std::max(hybrid->model.Lead(), pure_lead));
    ErrorSum eh, ep, el;
    // The paper's RKNN has no linear part to fall back on: it is kept only if it also does no
    // worse than the linear model on every selection record, as the linear + neural one does.
    bool pure_each_ok = true;
    for (const engine::MeasuredRecord& r : sel) {
      ErrorSum epr, elr;
      epr.Add(r.y, simulate_pure(r.u, r.y), from, factor);
      elr.Add(r.y, linear.Simulate(r.u, r.y), from, factor);
      if (!(epr.Rms() <= elr.Rms() * (1.0 + 1e-12))) pure_each_ok = false;
      eh.Add(r.y, hybrid->model.Simulate(r.u, r.y), from, factor);
      ep.Merge(epr);
      el.Merge(elr);
    }
    candidates = {{"on", val_recs.empty() ? "fitted" : "validation"},
                  {"unit", FigureUnitName(unit)},
                  {"linear_rknn_rmse", eh.Rms()},
                  {"rknn_rmse", ep.Rms()},
                  {"linear_rmse", el.Rms()},
                  {"rknn_no_worse_than_linear_on_each_record", pure_each_ok},
                  {"rknn_refused_on_a_record", !pure_each_ok && Lower(ep.Rms(), eh.Rms())}};
    if (pure_each_ok && Lower(ep.Rms(), eh.Rms()))
      hybrid.reset();
    else
      pure.reset();
  }
  const int model_lead = hybrid ? hybrid->model.Lead() : pure_lead;
  const size_t begin = static_cast<size_t>(std::max(model_lead, linear.order));

  // The job's model over a record at the model step; yhat[k] = y[k] before its lead.
  auto simulate = [&](const std::vector<double>& u, const std::vector<double>& y) {
    return hybrid ? hybrid->model.Simulate(u, y) : simulate_pure(u, y);
  };
  // Every record through the model, the linear model and y = u, at the model step.
  std::map<std::string, ErrorSum> sums;  // "{model}|{role}"
  std::map<std::string, FitSum> fits;
  std::map<std::string, double> half_range;  // role -> max over records of half the peak-to-peak
  json per_record = json::array();
  std::vector<std::string> nonfinite_warnings;
  std::map<std::string, int> count;
  for (const Measured& m : recs) {
    const std::vector<double>& u = m.us;
    const std::vector<double>& y = m.ys;
    if (u.size() < begin + 2)
      return Status::Invalid(m.label, "is too short for the model (" + std::to_string(u.size()) +
                                          " samples at its step)");
    const std::vector<double> yhat = simulate(u, y);
    std::vector<double> ylin = linear.Simulate(u, y);
    for (size_t k = 0; k < begin && k < y.size(); ++k) ylin[k] = y[k];
    ErrorSum e_model, e_lin, e_id;
    e_model.Add(y, yhat, begin, factor);
    e_lin.Add(y, ylin, begin, factor);
    e_id.Add(y, u, begin, factor);
    FitSum fm, fl;
    fm.Add(y, yhat, begin);
    fl.Add(y, ylin, begin);
    sums["rknn|" + m.role].Merge(e_model);
    sums["linear|" + m.role].Merge(e_lin);
    sums["identity|" + m.role].Merge(e_id);
    fits["rknn|" + m.role].Merge(fm);
    fits["linear|" + m.role].Merge(fl);
    double lo = 1e300, hi = -1e300;
    for (size_t k = begin; k < y.size(); ++k) {
      lo = std::min(lo, y[k]);
      hi = std::max(hi, y[k]);
    }
    half_range[m.role] = std::max(half_range[m.role], 0.5 * (hi - lo) * factor);
    per_record.push_back({{"name", m.label},
                          {"role", m.role},
                          {"samples", y.size()},
                          {"unit", FigureUnitName(unit)},
                          {"rknn_rmse", e_model.Rms()},
                          {"rknn_max_error", e_model.Max()},
                          {"rknn_nonfinite", e_model.nonfinite},
                          {"rknn_fit_percent", fm.Percent()},
                          {"linear_rmse", e_lin.Rms()},
                          {"linear_max_error", e_lin.Max()},
                          {"linear_fit_percent", fl.Percent()},
                          {"identity_rmse", e_id.Rms()},
                          {"identity_max_error", e_id.Max()}});
    if (e_model.nonfinite > 0) {
      char nf[300];
      std::snprintf(nf, sizeof nf,
                    "the model's prediction of %s is not finite at %zu of %zu samples (the "
                    "first at t = %.6g s): its figures there are NaN and fail every threshold",
                    m.label.c_str(), e_model.nonfinite, e_model.n,
                    static_cast<double>(e_model.first_nonfinite) * step);
      nonfinite_warnings.push_back(nf);
    }
    // Trajectories: the first record of each role keeps today's names; others are numbered.
    const std::string base = m.role == "fit" ? "identification" : m.role;
    const int c = count[base]++;
    if (c < 8)
      out.trajectories.push_back(RecordTrajectory(c ? base + "_" + std::to_string(c) : base, step,
                                                  m.role == "fit" ? m.from : 0.0, u, y, yhat,
                                                  ylin));
  }
  for (const char* role : {"fit", "validation", "test"}) {
    if (!sums.count(std::string("rknn|") + role)) continue;
    const std::string infix = std::string(role) == "fit" ? "" : std::string(role) + "_";
    for (const char* model : {"rknn", "linear", "identity"}) {
      const ErrorSum& s = sums[std::string(model) + "|" + role];
      out.metrics.push_back({std::string(model) + "_" + infix + "rmse" + suffix, s.Rms()});
      out.metrics.push_back({std::string(model) + "_" + infix + "max_error" + suffix, s.Max()});
    }
    const double amp = half_range[role];
    const double acc = amp > 0.0 ? 1.0 - sums[std::string("rknn|") + role].Max() / amp : 0.0;
    if (std::string(role) != "test") out.metrics.push_back({"rknn_" + infix + "accuracy", acc});
    out.metrics.push_back(
        {"rknn_" + infix + "fit_percent", fits[std::string("rknn|") + role].Percent()});
    if (std::string(role) != "test")
      out.metrics.push_back(
          {"linear_" + infix + "fit_percent", fits[std::string("linear|") + role].Percent()});
  }
  // The plant's run past a fitted window: how the model extrapolates.
  const Measured& m0 = recs.front();
  if (m0.u_all.size() > m0.u.size() + 1) {
    const std::vector<double> u = engine::ResampleLinear(m0.u_all, m0.dt, step);
    const std::vector<double> y = engine::ResampleLinear(m0.y_all, m0.dt, step);
    const std::vector<double> yhat = simulate(u, y);
    const std::vector<double> ylin = linear.Simulate(u, y);
    const size_t from = std::max(begin, static_cast<size_t>(std::lround(m0.window_s / step)));
    ErrorSum e;
    e.Add(y, yhat, from, factor);
    out.metrics.push_back({"rknn_extrapolation_max_error" + suffix, e.Max()});
    out.metrics.push_back({"rknn_extrapolation_rmse" + suffix, e.Rms()});
    out.trajectories.push_back(RecordTrajectory("extrapolation", step, m0.from, u, y, yhat, ylin));
  }
  out.metrics.push_back({"linear_order", linear.order});
  if (hybrid) {
    const engine::LinearNeuralReport& r = hybrid->report;
    out.metrics.push_back({"rknn_iterations", r.neural.iterations});
    out.metrics.push_back({"rknn_final_objective", r.neural.final_objective});
    out.models.push_back(LinearNeuralToOutput(hybrid->model, unit));
    out.reports["rknn"] = OptimizerReportJson(r.neural);
    json checks = json::array();
    for (const auto& [it, v] : r.checks) checks.push_back({it, v * factor});
    out.reports["selection"] = {{"structure", "linear_rknn"},
                                {"candidates", candidates},
                                {"on", r.selected_on_validation ? "validation" : "fitted"},
                                {"linear_rmse", r.linear_selection_rmse * factor},
                                {"model_rmse", r.selection_rmse * factor},
                                {"kept_iteration", r.kept_iteration},
                                {"neural_active", hybrid->model.neural_active},
                                {"checks", checks},
                                {"checks_worse_on_a_record", r.checks_worse_on_a_record}};
    // The engine's statement in words, here in the figure unit (mm, deg) the job reports.
    char buf[400];
    const char* on = r.selected_on_validation ? "validation" : "fitted";
    if (hybrid->model.neural_active)
      std::snprintf(buf, sizeof buf,
                    "the neural correction lowers the %s RMSE from %.4g to %.4g %s (%.1f %%) over "
                    "the linear OE(%d) model; kept at iteration %d of %d",
                    on, r.linear_selection_rmse * factor, r.selection_rmse * factor,
                    FigureUnitName(unit),
                    100.0 * (1.0 - r.selection_rmse / r.linear_selection_rmse),
                    hybrid->model.linear.order, r.kept_iteration, r.neural.iterations);
    else
      std::snprintf(buf, sizeof buf,
                    "the neural correction did not beat the linear OE(%d) model on the %s records "
                    "(RMSE %.4g %s); the model returned is the linear one",
                    hybrid->model.linear.order, on, r.linear_selection_rmse * factor,
                    FigureUnitName(unit));
    std::string statement = buf;
    if (r.checks_worse_on_a_record > 0)
      statement += "; " + std::to_string(r.checks_worse_on_a_record) +
                   " checked iterations lowered the combined RMSE but did worse than the "
                   "linear model on some " +
                   on + " record and were not kept";
    if (!candidates.empty() && candidates["rknn_refused_on_a_record"].get<bool>())
      statement += "; the paper's RKNN, lower overall, did worse than the linear model on some " +
                   std::string(on) + " record and was not kept";
    out.reports["selection"]["statement"] = statement;
  } else {
    out.metrics.push_back({"rknn_iterations", pure->report.iterations});
    out.metrics.push_back({"rknn_final_objective", pure->report.final_objective});
    out.models.push_back(RknnToOutput(pure->model));
    out.reports["rknn"] = OptimizerReportJson(pure->report);
    out.reports["selection"] = {{"structure", "rknn"}, {"candidates", candidates}};
    if (!candidates.empty()) {
      char buf[300];
      std::snprintf(buf, sizeof buf,
                    "the paper's RKNN validates better than the linear + neural model on the %s "
                    "records (RMSE %.4g vs %.4g %s; linear alone %.4g)",
                    candidates["on"].get<std::string>().c_str(),
                    candidates["rknn_rmse"].get<double>(),
                    candidates["linear_rknn_rmse"].get<double>(), FigureUnitName(unit),
                    candidates["linear_rmse"].get<double>());
      out.reports["selection"]["statement"] = buf;
    }
  }
  linear_report["order"] = linear.order;
  linear_report["b"] = linear.b;
  linear_report["f"] = linear.f;
  linear_report["dc_gain"] = linear.DcGain();
  out.reports["linear"] = linear_report;
  // Plain warnings: a model worse than the linear one, or than doing nothing, where it counts.
  json warnings = json::array();
  const std::string judge = sums.count("rknn|validation") ? "validation" : "fit";
  const double e_model = sums["rknn|" + judge].Rms(), e_lin = sums["linear|" + judge].Rms(),
               e_id = sums["identity|" + judge].Rms();
  const std::string on = judge == "fit" ? "the fitted records" : "validation";
  char buf[300];
  for (const std::string& w : nonfinite_warnings) warnings.push_back(w);
  if (e_model > e_lin * (1 + 1e-9)) {
    std::snprintf(buf, sizeof buf,
                  "the model is worse than the linear OE(%d) model on %s: RMSE %.4g vs %.4g %s",
                  linear.order, on.c_str(), e_model, e_lin, FigureUnitName(unit));
    warnings.push_back(buf);
  }
  if (e_model > e_id) {
    std::snprintf(buf, sizeof buf,
                  "the model is worse than doing nothing (y = u) on %s: RMSE %.4g vs %.4g %s",
                  on.c_str(), e_model, e_id, FigureUnitName(unit));
    warnings.push_back(buf);
  }
  out.reports["warnings"] = warnings;
  out.reports["records"] = per_record;
  out.reports["unit"] = {{"data", UnitName(unit)}, {"figures", FigureUnitName(unit)}};
  if (recs.front().run)
    out.trajectories.push_back(RunTrajectory("run", recs.front().r, *recs.front().run));
  out.timing.push_back({"measure_s", Seconds(t0, t1)});
  out.timing.push_back({"identify_s", Seconds(t1, t2)});
  out.timing.push_back({"linear_s", linear_s});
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
  engine::ExperimentOptions xo;
  xo.phases = spec.phases;
  xo.rknn = spec.rknn;
  xo.controller = spec.controller;
  xo.structure = spec.structure == "rknn"     ? engine::ExperimentStructure::kRknn
                 : spec.structure == "linear" ? engine::ExperimentStructure::kLinear
                                              : engine::ExperimentStructure::kAuto;
  xo.linear_order = spec.linear.linear_order;
  xo.linear_iterations = spec.linear.linear_iterations;
  auto x = engine::RunExperiment(
      *plant, r, preview, spec.load_torque ? &*spec.load_torque : nullptr, xo,
      engine::ExperimentCallbacks{PlantRelay(ctx, "baseline"), Relay(ctx, "identify"),
                                  Relay(ctx, "controller"), PlantRelay(ctx, "run")});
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
  // The linear model last: the RKNN and the controller keep their places for clients.
  out.models.push_back(LinearNeuralToOutput(x->linear.model, Unit::kRad));
  out.reports["rknn"] = OptimizerReportJson(x->identification.report);
  {
    const engine::LinearOeModel& lin = x->linear.model.linear;
    std::vector<double> holdout_deg;
    for (double v : x->linear.order_holdout_rmse) holdout_deg.push_back(v * engine::kRadToDeg);
    out.reports["linear"] = {{"iterations", x->linear.report.iterations},
                             {"status", x->linear.report.status},
                             {"chosen_on_holdout", !holdout_deg.empty()},
                             {"holdout_rmse_deg_by_order", holdout_deg},
                             {"order", lin.order},
                             {"b", lin.b},
                             {"f", lin.f},
                             {"dc_gain", lin.DcGain()}};
  }
  out.reports["controller"] = OptimizerReportJson(x->controller.report);
  out.reports["model"] = {{"kind", x->through_linear ? "linear_rknn" : "rknn"},
                          {"linear_order", x->linear.model.linear.order},
                          {"correction", false},
                          {"structure", spec.structure},
                          {"rknn_holdout_rmse_deg", x->rknn_holdout_rmse_deg},
                          {"linear_holdout_rmse_deg", x->linear_holdout_rmse_deg},
                          {"statement", x->model_statement}};
  out.reports["guard"] = {{"controller_applied", x->controller_applied},
                          {"reason", x->guard_reason}};
  out.reports["identification"] = {{"attempts", x->identify_attempts},
                                   {"seed", x->identify_seed},
                                   {"free_run_gap_deg", x->plausibility_gap_deg},
                                   {"free_run_limit_deg", x->plausibility_limit_deg}};
  out.timing.push_back({"plant_s", x->plant_s});
  out.timing.push_back({"identify_s", x->identify_s});
  out.timing.push_back({"linear_s", x->linear_s});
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
  std::vector<double> r, preview;
  JL_RETURN_IF_ERROR(SampleWithPreview(spec, spec.controller.preview * step, r, preview));
  if (spec.controller.preview * step >= static_cast<double>(r.size()) * dt)
    return Status::Invalid("controller.preview",
                           "reaches past the reference (N4 * model step >= its duration)");
  r.insert(r.end(), preview.begin(), preview.end());
  // A generated reference comes in radians; samples (a dataset's column) are in the model's unit.
  const bool angle = unit == Unit::kRad || unit == Unit::kDeg;
  const double unit_per_rad = unit == Unit::kRad   ? 1.0
                              : unit == Unit::kDeg ? engine::kRadToDeg
                                                   : 0.0;
  if (spec.reference.spec.kind != engine::ReferenceKind::kSamples) {
    if (!angle)
      return Status::Invalid(
          "reference", std::string("the model is of a linear axis (") + UnitName(unit) +
                           "): give the reference as samples or a dataset in " + UnitName(unit));
    for (double& v : r) v *= unit_per_rad;
  }
  auto c = engine::TrainController(*model, r, dt, spec.controller, Relay(ctx, "controller"),
                                   unit_per_rad);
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
  out.trajectories.push_back(std::move(t));
  out.models.push_back(ControllerToOutput(c->controller));
  out.reports["controller"] = OptimizerReportJson(c->report);
  // Which model the controller was trained through, in words as well.
  json through = {{"model", spec.model}, {"kind", stored->kind}};
  if (const auto* ln = std::get_if<engine::LinearNeuralModel>(&*model)) {
    through["linear_order"] = ln->linear.order;
    through["neural_active"] = ln->neural_active;
    through["statement"] =
        std::string("trained through the linear + neural model ") + spec.model + " (OE(" +
        std::to_string(ln->linear.order) + ")" +
        (ln->neural_active ? " with its neural correction" : ", its correction off") + ")";
  } else {
    through["statement"] = "trained through the RKNN " + spec.model;
  }
  out.reports["model"] = through;
  out.reports["unit"] = {{"data", UnitName(unit)}, {"figures", FigureUnitName(unit)}};
  out.timing.push_back({"controller_s", c->report.wall_s});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace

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
    // A non-finite figure (a model that output NaN) fails every threshold, either way.
    r.passed =
        r.found && std::isfinite(r.value) && (t.upper ? r.value <= t.limit : r.value >= t.limit);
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
  json reports = out.reports;
  if (reports.contains("records")) {
    doc["records"] = reports["records"];  // per record figures (interface.md, measured records)
    reports.erase("records");
  }
  if (reports.contains("warnings")) {
    doc["warnings"] = reports["warnings"];
    reports.erase("warnings");
  }
  if (!reports.empty()) doc["reports"] = reports;
  doc["versions"] = Versions();
  return doc;
}

}  // namespace jointlab::server
