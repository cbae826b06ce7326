// The runner of identify jobs: measures every record (a plant run or given samples), fits the
// linear + neural model, the paper's RKNN or both and keeps one, and scores each record
// against the linear model and y = u.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <optional>

#include "job_common.h"
#include "jointlab/engine/identify.h"
#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/linear_oe.h"
#include "jointlab/engine/metrics.h"
#include "jointlab/engine/parallel.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"

namespace jointlab::server::jobs {
namespace {

using nlohmann::json;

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
// The paper's RKNN under "auto" stops after its first stage (the short windows, every
// initialisation) when its selection RMSE there is over this many times the linear model's
// bar ((1 - min_gain) x its RMSE). Measured: EMPS 3.8 x after the first stage, 2.5 x at the
// end (never kept); examples/identify.json 1.3 x, then kept at 0.94 x. A single
// initialisation says too little (identify.json: 45 x after the first, 1.3 x after the second),
// so the looks after each are reported, not acted on.
constexpr double kPureGiveUpFactor = 2.0;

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

// The records of an identify job, measured and at the model step.
struct IdentifyInputs {
  std::vector<Measured> recs;                              // data, validation, test in order
  std::vector<engine::MeasuredRecord> fit_recs, val_recs;  // at the model step
  Unit unit = Unit::kRad;                                  // of the data
  double factor = 1.0;                                     // data unit to figure unit
  std::string suffix;                                      // "_deg", "_mm", ...
  double step = 1e-3;                                      // the model step, s
};

Result<IdentifyInputs> MeasureInputs(const JobSpec& spec, const RunContext& ctx) {
  IdentifyInputs in;
  JL_RETURN_IF_ERROR(ForEachRecord(
      spec, [&](const RecordSection& r, const std::string& at, const char* role) -> Status {
        auto m = MeasureRecord(spec, r, at, ctx);
        if (!m.ok()) return m.status();
        m->role = std::string(role) == "data" ? "fit" : role;
        in.recs.push_back(std::move(*m));
        return Status::Ok();
      }));
  const RecordSection& first = spec.data.front();
  in.unit = first.kind == RecordSection::Kind::kSamples ? first.unit : Unit::kRad;
  in.factor = FigureFactor(in.unit);
  in.suffix = std::string("_") + FigureUnitName(in.unit);
  // Never finer than the data: a 4 ms log is fitted at 4 ms (a quarter of the work of 2 ms on a
  // 2 500-sample record, 15 s against 32 s, the kept model within 2 %), unless rknn.step says.
  in.step = spec.rknn.step;
  if (!spec.rknn_step_given)
    for (const Measured& m : in.recs)
      if (m.role == "fit") in.step = std::max(in.step, m.dt);
  // Every record at the model step, once: the fits and the figures below all read these.
  for (Measured& m : in.recs) {
    m.us = engine::ResampleLinear(m.u, m.dt, in.step);
    m.ys = engine::ResampleLinear(m.y, m.dt, in.step);
    if (m.role == "fit") in.fit_recs.push_back({m.label, in.step, m.us, m.ys});
    if (m.role == "validation") in.val_recs.push_back({m.label, in.step, m.us, m.ys});
  }
  return in;
}

// The models an identify job fitted: linear + neural, the paper's RKNN, or both until one is
// chosen; the linear model either way.
struct Fitted {
  std::optional<engine::LinearNeuralResult> hybrid;
  std::optional<engine::IdentifyResult> pure;
  std::optional<engine::JointFitResult> joint;  // the grey-box joint model
  engine::LinearOeModel linear;
  json linear_report;
  json candidates = json::object();  // both fitted: the figures they were chosen by
  int pure_lead = 0;
  double identify_s = 0.0, linear_s = 0.0;
  double hybrid_s = 0.0, rknn_s = 0.0, joint_s = 0.0;       // each fit's own wall time (0: not run)
  std::vector<std::pair<std::string, double>> pure_checks;  // the RKNN's looks: stage, RMSE

  // The paper's RKNN over a record at the model step; yhat[k] = y[k] before its lead.
  std::vector<double> SimulatePure(const std::vector<double>& u,
                                   const std::vector<double>& y) const {
    std::vector<double> yhat = y;
    const std::vector<double> tail =
        pure->model.Simulate(u, y, static_cast<size_t>(pure_lead), u.size() - pure_lead);
    std::copy(tail.begin(), tail.end(), yhat.begin() + pure_lead);
    return yhat;
  }
  // The job's model (after the choice) over a record at the model step.
  std::vector<double> Simulate(const std::vector<double>& u, const std::vector<double>& y) const {
    if (joint) return joint->model.Simulate(u, y);
    return hybrid ? hybrid->model.Simulate(u, y) : SimulatePure(u, y);
  }
  // The first sample every model simulates (before it, yhat = y).
  size_t Begin() const {
    const int lead = joint ? engine::JointModel::Lead() : hybrid ? hybrid->model.Lead() : pure_lead;
    return static_cast<size_t>(std::max(lead, linear.order));
  }
};

// Fits what spec.structure asks for: the linear + neural model unless "rknn", the paper's RKNN
// for "rknn" and for "auto" on one fit record; the linear model alone when there is no hybrid.
Result<Fitted> FitModels(const JobSpec& spec, const IdentifyInputs& in, const RunContext& ctx) {
  Fitted f;
  const bool try_hybrid = spec.structure == "linear_rknn" || spec.structure == "auto";
  const bool try_pure =
      spec.structure == "rknn" || (spec.structure == "auto" && in.fit_recs.size() == 1);
  const bool try_joint = spec.structure == "joint" || spec.structure == "auto";
  const int parts = (try_hybrid ? 1 : 0) + (try_pure ? 1 : 0) + (try_joint ? 1 : 0);
  // The fits are independent and run on `threads` threads (each alone on its thread: the same
  // models for any count). Progress is the sum of the parts' on one 0..iterations scale; the
  // relay is called under a lock.
  const int n = spec.rknn.optimizer.max_iterations;
  engine::IdentifyOptions rknn = spec.rknn;  // at the job's model step
  rknn.step = in.step;
  // The RKNN's first-stage initialisations on the job's threads where it is fitted alone
  // (beside the other fits they would only crowd the same cores).
  const int job_threads = std::clamp(spec.threads > 0 ? spec.threads : ctx.threads, 1, 64);
  rknn.threads = parts == 1 && try_pure ? job_threads : 1;
  std::mutex progress_mu;
  std::vector<int> at(3, 0);
  // Each report names the fit its objective is of (the fits' objectives are not comparable).
  static const char* const kStages[] = {"linear + neural", "RKNN", "grey-box"};
  auto part_relay = [&](int part, int scale_total) -> engine::IterationCallback {
    return [&, part, scale_total](int it, double obj) {
      std::lock_guard<std::mutex> lock(progress_mu);
      // A fit whose count starts again (the next restart or stage) holds its mark: the sum never
      // steps back.
      const int mark = scale_total > 0 ? it * n / std::max(1, scale_total) : it;
      at[static_cast<size_t>(part)] = std::max(at[static_cast<size_t>(part)], mark);
      if (ctx.on_progress) {
        Progress p{"identify", (at[0] + at[1] + at[2]) / parts, obj, 0, ""};
        if (parts > 1) p.stage = kStages[part];
        ctx.on_progress(p);
      }
      return !(ctx.cancel && ctx.cancel->load());
    };
  };
  const auto t1 = Clock::now();
  // Under "auto" the paper's RKNN is fitted to be compared: once its first-stage
  // initialisations show it cannot pass the linear model's bar (the same bar the choice
  // applies), it stops there. The linear model is fitted first for that bar.
  std::function<std::string(const std::string&, const engine::RknnModel&)> pure_check;
  double pure_bar = 0.0;
  if (try_pure && spec.structure == "auto" && spec.linear.give_up_at > 0.0) {
    auto lf = engine::FitLinearOeChosen(in.fit_recs, in.val_recs, spec.linear.linear_order,
                                        spec.linear.linear_iterations, nullptr);
    if (lf.ok()) {
      const std::vector<engine::MeasuredRecord>& sel =
          in.val_recs.empty() ? in.fit_recs : in.val_recs;
      const int lead = spec.rknn.shape.Lead();
      const size_t from = static_cast<size_t>(std::max(lead, lf->model.order));
      ErrorSum el;
      for (const engine::MeasuredRecord& r : sel)
        el.Add(r.y, lf->model.Simulate(r.u, r.y), from, in.factor);
      pure_bar = (1.0 - spec.linear.min_gain) * el.Rms();
      pure_check = [&f, &in, &sel, lead, from, pure_bar](const std::string& stage,
                                                         const engine::RknnModel& m) {
        ErrorSum ep;
        for (const engine::MeasuredRecord& r : sel) {
          std::vector<double> yhat = r.y;
          const std::vector<double> tail =
              m.Simulate(r.u, r.y, static_cast<size_t>(lead), r.u.size() - lead);
          std::copy(tail.begin(), tail.end(), yhat.begin() + lead);
          ep.Add(r.y, yhat, from, in.factor);
        }
        const double v = ep.Rms();
        f.pure_checks.push_back({stage, v});
        if (stage != "first stage" || (std::isfinite(v) && v <= kPureGiveUpFactor * pure_bar))
          return std::string();
        char b[256];
        std::snprintf(b, sizeof b,
                      "stopped after its %s: selection RMSE %.4g %s, over %.3g x the %.4g the "
                      "linear model's bar asks",
                      stage.c_str(), v, FigureUnitName(in.unit), kPureGiveUpFactor, pure_bar);
        return std::string(b);
      };
    }
  }
  Result<engine::LinearNeuralResult> h = Status(StatusCode::kInternal, "not fitted");
  Result<engine::IdentifyResult> id = Status(StatusCode::kInternal, "not fitted");
  Result<engine::JointFitResult> j = Status(StatusCode::kInternal, "not fitted");
  std::vector<std::function<void()>> tasks;
  // The grey-box fits first: the longest on measured records.
  if (try_joint)
    tasks.push_back([&] {
      // The gravity term reads the absolute angle in rad; a linear axis gets a constant load.
      engine::JointFitOptions jo = spec.joint;
      jo.radians_per_unit = in.unit == Unit::kRad   ? 1.0
                            : in.unit == Unit::kDeg ? 3.14159265358979323846 / 180.0
                                                    : 0.0;
      const int total = (spec.joint.linear_iterations + spec.joint.iterations) *
                        static_cast<int>(engine::JointSubstepCandidates(spec.joint).size());
      const auto t = Clock::now();
      j = engine::FitJointModel(in.fit_recs, in.val_recs, in.step, spec.rknn.time_scale,
                                spec.rknn.angle_scale, jo, part_relay(2, total));
      f.joint_s = Seconds(t, Clock::now());
    });
  if (try_hybrid)
    tasks.push_back([&] {
      const auto t = Clock::now();
      h = engine::IdentifyLinearNeural(in.fit_recs, in.val_recs, rknn, spec.linear,
                                       part_relay(0, 0));
      f.hybrid_s = Seconds(t, Clock::now());
    });
  if (try_pure)
    tasks.push_back([&] {
      const Measured& m = in.recs.front();
      const auto t = Clock::now();
      id = engine::Identify(m.u, m.y, m.dt, rknn, part_relay(1, 0), pure_check);
      f.rknn_s = Seconds(t, Clock::now());
    });
  engine::RunInParallel(tasks, spec.threads > 0 ? spec.threads : std::max(1, ctx.threads));
  // Errors and cancellations in the serial order.
  if (try_hybrid) {
    if (!h.ok()) {
      const std::string field = h.status().field();
      const bool record = field.rfind("data", 0) == 0 || field.rfind("validation", 0) == 0;
      return h.status().WithFieldPrefix(record ? "" : "rknn");
    }
    if (h->report.neural.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    f.hybrid = std::move(*h);
    f.linear = f.hybrid->model.linear;
  }
  if (try_pure) {
    if (!id.ok())
      return id.status().WithFieldPrefix(id.status().field().rfind("data", 0) == 0 ? "" : "rknn");
    if (id->report.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    f.pure = std::move(*id);
  }
  if (try_joint) {
    if (!j.ok()) {
      const std::string field = j.status().field();
      const bool record = field.rfind("data", 0) == 0 || field.rfind("validation", 0) == 0;
      return j.status().WithFieldPrefix(record ? "" : "rknn.joint");
    }
    if (j->report.full.cancelled || j->report.linear.cancelled)
      return Status(StatusCode::kCancelled, "cancelled during identification");
    f.joint = std::move(*j);
  }
  const auto t2 = Clock::now();
  f.identify_s = Seconds(t1, t2);
  f.pure_lead = spec.rknn.shape.Lead();
  if (f.hybrid) {
    const engine::LinearNeuralReport& r = f.hybrid->report;
    f.linear_s = r.linear.wall_s;
    f.linear_report = {{"iterations", r.linear.iterations},
                       {"status", r.linear.status},
                       {"chosen_on_validation", r.order_chosen_on_validation},
                       {"validation_rmse_by_order", r.order_validation_rmse}};
    return f;
  }
  std::vector<double> order_rmse;
  auto lf = engine::FitLinearOeChosen(in.fit_recs, in.val_recs, spec.linear.linear_order,
                                      spec.linear.linear_iterations, &order_rmse);
  if (!lf.ok()) return lf.status().WithFieldPrefix(lf.status().field().empty() ? "data" : "");
  f.linear = lf->model;
  f.linear_report = {{"iterations", lf->report.iterations},
                     {"status", lf->report.status},
                     {"validation_rmse_by_order", order_rmse}};
  f.linear_s = Seconds(t2, Clock::now());
  return f;
}

// Two or three fitted: keeps the one with the lower RMSE on the selection records (validation,
// else the fitted ones), over the samples all simulate, and says why in f.candidates. The paper's
// RKNN and the grey-box model have no linear part to fall back on: each is kept only if it also
// does no worse than the linear model on every selection record, as the linear + neural one does.
void ChooseFitted(Fitted& f, const IdentifyInputs& in, double min_gain) {
  const int fitted = (f.hybrid ? 1 : 0) + (f.pure ? 1 : 0) + (f.joint ? 1 : 0);
  if (fitted < 2) return;
  const std::vector<engine::MeasuredRecord>& sel = in.val_recs.empty() ? in.fit_recs : in.val_recs;
  int lead = std::max(f.pure ? f.pure_lead : 0, f.joint ? engine::JointModel::Lead() : 0);
  if (f.hybrid) lead = std::max(lead, f.hybrid->model.Lead());
  const size_t from = static_cast<size_t>(std::max(lead, f.linear.order));
  ErrorSum eh, ep, ej, el;
  bool pure_each_ok = true, joint_each_ok = true;
  for (const engine::MeasuredRecord& r : sel) {
    ErrorSum elr;
    elr.Add(r.y, f.linear.Simulate(r.u, r.y), from, in.factor);
    if (f.pure) {
      ErrorSum epr;
      epr.Add(r.y, f.SimulatePure(r.u, r.y), from, in.factor);
      if (!(epr.Rms() <= elr.Rms() * (1.0 + 1e-12))) pure_each_ok = false;
      ep.Merge(epr);
    }
    if (f.joint) {
      ErrorSum ejr;
      ejr.Add(r.y, f.joint->model.Simulate(r.u, r.y), from, in.factor);
      if (!(ejr.Rms() <= elr.Rms() * (1.0 + 1e-12))) joint_each_ok = false;
      ej.Merge(ejr);
    }
    if (f.hybrid) eh.Add(r.y, f.hybrid->model.Simulate(r.u, r.y), from, in.factor);
    el.Merge(elr);
  }
  // The linear + neural model is never worse than its linear part; without it the linear model
  // is the bar the others must pass.
  const double inf = std::numeric_limits<double>::infinity();
  const double h_rmse = f.hybrid ? eh.Rms() : inf;
  // ... and by min_gain overall: a smaller gain did not carry over to held-out records.
  const double bar = (1.0 - min_gain) * el.Rms();
  const bool pure_ok = pure_each_ok && ep.Rms() <= bar;
  const bool joint_ok = joint_each_ok && ej.Rms() <= bar;
  const double p_rmse = f.pure && pure_ok ? ep.Rms() : inf;
  const double j_rmse = f.joint && joint_ok ? ej.Rms() : inf;
  std::string kept = f.hybrid ? "linear_rknn" : "";
  double best = h_rmse;
  if (f.pure && pure_ok && (kept.empty() || Lower(p_rmse, best))) {
    kept = "rknn";
    best = p_rmse;
  }
  if (f.joint && joint_ok && (kept.empty() || Lower(j_rmse, best))) kept = "joint";
  f.candidates = {{"on", in.val_recs.empty() ? "fitted" : "validation"},
                  {"unit", FigureUnitName(in.unit)},
                  {"linear_rmse", el.Rms()},
                  {"min_gain", min_gain},
                  {"kept", kept}};
  if (f.hybrid) f.candidates["linear_rknn_rmse"] = eh.Rms();
  if (f.pure) {
    f.candidates["rknn_rmse"] = ep.Rms();
    if (!f.pure_checks.empty()) {
      json looks = json::array();
      for (const auto& [stage, v] : f.pure_checks) looks.push_back({{"after", stage}, {"rmse", v}});
      f.candidates["rknn_checks"] = looks;
      f.candidates["rknn_stopped_early"] =
          f.pure->report.termination == engine::Termination::kStoppedEarly;
    }
    f.candidates["rknn_no_worse_than_linear_on_each_record"] = pure_each_ok;
    f.candidates["rknn_gains_min_gain"] = ep.Rms() <= bar;
    f.candidates["rknn_refused_on_a_record"] =
        !pure_each_ok && (!f.hybrid || Lower(ep.Rms(), eh.Rms()));
  } else {
    f.candidates["rknn_refused_on_a_record"] = false;
  }
  if (f.joint) {
    f.candidates["joint_rmse"] = ej.Rms();
    f.candidates["joint_no_worse_than_linear_on_each_record"] = joint_each_ok;
    f.candidates["joint_gains_min_gain"] = ej.Rms() <= bar;
  }
  if (kept.empty()) kept = f.pure ? "rknn" : "joint";  // none passed: the linear bar decides
  if (kept != "linear_rknn") f.hybrid.reset();
  if (kept != "rknn") f.pure.reset();
  if (kept != "joint") f.joint.reset();
}

// Every record through the model, the linear model and y = u, summed by role.
struct Scores {
  std::map<std::string, ErrorSum> sums;  // "{model}|{role}"
  std::map<std::string, FitSum> fits;
  std::map<std::string, double> half_range;  // role -> max over records of half the peak-to-peak
  json per_record = json::array();
  std::vector<std::string> nonfinite_warnings;
};

// One record's row of `records` in the result document.
json RecordRow(const Measured& m, Unit unit, const ErrorSum& e_model, const FitSum& fm,
               const ErrorSum& e_lin, const FitSum& fl, const ErrorSum& e_id) {
  return {{"name", m.label},
          {"role", m.role},
          {"samples", m.ys.size()},
          {"unit", FigureUnitName(unit)},
          {"rknn_rmse", e_model.Rms()},
          {"rknn_max_error", e_model.Max()},
          {"rknn_nonfinite", e_model.nonfinite},
          {"rknn_fit_percent", fm.Percent()},
          {"linear_rmse", e_lin.Rms()},
          {"linear_max_error", e_lin.Max()},
          {"linear_fit_percent", fl.Percent()},
          {"identity_rmse", e_id.Rms()},
          {"identity_max_error", e_id.Max()}};
}

// Scores every record and adds its trajectory (at most 8 per role) to `out`.
Result<Scores> ScoreRecords(const Fitted& f, const IdentifyInputs& in, JobOutput& out) {
  Scores s;
  const size_t begin = f.Begin();
  std::map<std::string, int> count;
  for (const Measured& m : in.recs) {
    const std::vector<double>& u = m.us;
    const std::vector<double>& y = m.ys;
    if (u.size() < begin + 2)
      return Status::Invalid(m.label, "is too short for the model (" + std::to_string(u.size()) +
                                          " samples at its step)");
    const std::vector<double> yhat = f.Simulate(u, y);
    std::vector<double> ylin = f.linear.Simulate(u, y);
    for (size_t k = 0; k < begin && k < y.size(); ++k) ylin[k] = y[k];
    ErrorSum e_model, e_lin, e_id;
    e_model.Add(y, yhat, begin, in.factor);
    e_lin.Add(y, ylin, begin, in.factor);
    e_id.Add(y, u, begin, in.factor);
    FitSum fm, fl;
    fm.Add(y, yhat, begin);
    fl.Add(y, ylin, begin);
    s.sums["rknn|" + m.role].Merge(e_model);
    s.sums["linear|" + m.role].Merge(e_lin);
    s.sums["identity|" + m.role].Merge(e_id);
    s.fits["rknn|" + m.role].Merge(fm);
    s.fits["linear|" + m.role].Merge(fl);
    double lo = 1e300, hi = -1e300;
    for (size_t k = begin; k < y.size(); ++k) {
      lo = std::min(lo, y[k]);
      hi = std::max(hi, y[k]);
    }
    s.half_range[m.role] = std::max(s.half_range[m.role], 0.5 * (hi - lo) * in.factor);
    s.per_record.push_back(RecordRow(m, in.unit, e_model, fm, e_lin, fl, e_id));
    if (e_model.nonfinite > 0) {
      char nf[300];
      std::snprintf(nf, sizeof nf,
                    "the model's prediction of %s is not finite at %zu of %zu samples (the "
                    "first at t = %.6g s): its figures there are NaN and fail every threshold",
                    m.label.c_str(), e_model.nonfinite, e_model.n,
                    static_cast<double>(e_model.first_nonfinite) * in.step);
      s.nonfinite_warnings.push_back(nf);
    }
    // Trajectories: the first record of each role keeps today's names; others are numbered.
    const std::string base = m.role == "fit" ? "identification" : m.role;
    const int c = count[base]++;
    if (c < 8)
      out.trajectories.push_back(RecordTrajectory(c ? base + "_" + std::to_string(c) : base,
                                                  in.step, m.role == "fit" ? m.from : 0.0, u, y,
                                                  yhat, ylin));
  }
  return s;
}

// The figures of each role: {model}_{role_}rmse_{unit}, max error, accuracy, fit percent.
void AddRoleMetrics(Scores& s, const IdentifyInputs& in, JobOutput& out) {
  for (const char* role : {"fit", "validation", "test"}) {
    if (!s.sums.count(std::string("rknn|") + role)) continue;
    const std::string infix = std::string(role) == "fit" ? "" : std::string(role) + "_";
    for (const char* model : {"rknn", "linear", "identity"}) {
      const ErrorSum& e = s.sums[std::string(model) + "|" + role];
      out.metrics.push_back({std::string(model) + "_" + infix + "rmse" + in.suffix, e.Rms()});
      out.metrics.push_back({std::string(model) + "_" + infix + "max_error" + in.suffix, e.Max()});
    }
    const double amp = s.half_range[role];
    const double acc = amp > 0.0 ? 1.0 - s.sums[std::string("rknn|") + role].Max() / amp : 0.0;
    if (std::string(role) != "test") out.metrics.push_back({"rknn_" + infix + "accuracy", acc});
    out.metrics.push_back(
        {"rknn_" + infix + "fit_percent", s.fits[std::string("rknn|") + role].Percent()});
    if (std::string(role) != "test")
      out.metrics.push_back(
          {"linear_" + infix + "fit_percent", s.fits[std::string("linear|") + role].Percent()});
  }
}

// The plant's run past a fitted window: how the model extrapolates.
void AddExtrapolation(const Fitted& f, const IdentifyInputs& in, JobOutput& out) {
  const Measured& m0 = in.recs.front();
  if (m0.u_all.size() <= m0.u.size() + 1) return;
  const std::vector<double> u = engine::ResampleLinear(m0.u_all, m0.dt, in.step);
  const std::vector<double> y = engine::ResampleLinear(m0.y_all, m0.dt, in.step);
  const std::vector<double> yhat = f.Simulate(u, y);
  const std::vector<double> ylin = f.linear.Simulate(u, y);
  const size_t from = std::max(f.Begin(), static_cast<size_t>(std::lround(m0.window_s / in.step)));
  ErrorSum e;
  e.Add(y, yhat, from, in.factor);
  out.metrics.push_back({"rknn_extrapolation_max_error" + in.suffix, e.Max()});
  out.metrics.push_back({"rknn_extrapolation_rmse" + in.suffix, e.Rms()});
  out.trajectories.push_back(RecordTrajectory("extrapolation", in.step, m0.from, u, y, yhat, ylin));
}

// The linear + neural model's selection, in words, in the figure unit (mm, deg) the job reports.
std::string HybridStatement(const Fitted& f, Unit unit) {
  const engine::LinearNeuralReport& r = f.hybrid->report;
  const double factor = FigureFactor(unit);
  char buf[400];
  const char* on = r.selected_on_validation ? "validation" : "fitted";
  if (f.hybrid->model.neural_active)
    std::snprintf(buf, sizeof buf,
                  "the neural correction lowers the %s RMSE from %.4g to %.4g %s (%.1f %%) over "
                  "the linear OE(%d) model; kept at iteration %d of %d",
                  on, r.linear_selection_rmse * factor, r.selection_rmse * factor,
                  FigureUnitName(unit), 100.0 * (1.0 - r.selection_rmse / r.linear_selection_rmse),
                  f.hybrid->model.linear.order, r.kept_iteration, r.neural.iterations);
  else
    std::snprintf(buf, sizeof buf,
                  "the neural correction did not beat the linear OE(%d) model on the %s records "
                  "by rknn.min_gain (RMSE %.4g %s); the model returned is the linear one",
                  f.hybrid->model.linear.order, on, r.linear_selection_rmse * factor,
                  FigureUnitName(unit));
  std::string statement = buf;
  if (r.checks_worse_on_a_record > 0)
    statement += "; " + std::to_string(r.checks_worse_on_a_record) +
                 " checked iterations lowered the combined RMSE but did worse than the "
                 "linear model on some " +
                 on + " record and were not kept";
  if (!f.candidates.empty() && f.candidates["rknn_refused_on_a_record"].get<bool>())
    statement += "; the paper's RKNN, lower overall, did worse than the linear model on some " +
                 std::string(on) + " record and was not kept";
  return statement;
}

// The chosen model: its metrics, the stored model, its optimiser report and the selection.
void AddModel(const Fitted& f, const IdentifyInputs& in, JobOutput& out) {
  out.metrics.push_back({"linear_order", f.linear.order});
  if (f.joint) {
    const engine::JointFitReport& r = f.joint->report;
    out.metrics.push_back({"rknn_iterations", r.linear.iterations + r.full.iterations});
    out.metrics.push_back({"rknn_final_objective", r.full.final_objective});
    out.models.push_back(JointToOutput(f.joint->model, in.unit));
    out.reports["rknn"] = OptimizerReportJson(r.full);
    json physical = json::object();
    for (const auto& [name, v] : f.joint->model.Physical()) physical[name] = v;
    out.reports["joint"] = {{"statement", r.statement},
                            {"linear_stage", OptimizerReportJson(r.linear)},
                            {"restart_objective", r.restart_objective},
                            {"restart_kept", r.restart_kept},
                            {"physical", physical}};
    out.reports["selection"] = {{"structure", "joint"}, {"candidates", f.candidates}};
    char buf[400];
    if (!f.candidates.empty() && f.candidates.contains("joint_rmse"))
      std::snprintf(buf, sizeof buf,
                    "the grey-box joint model validates best on the %s records (RMSE %.4g %s; "
                    "linear alone %.4g) and is no worse than the linear model on any of them",
                    f.candidates["on"].get<std::string>().c_str(),
                    f.candidates["joint_rmse"].get<double>(), FigureUnitName(in.unit),
                    f.candidates["linear_rmse"].get<double>());
    else
      std::snprintf(buf, sizeof buf, "the grey-box joint model (rknn.structure)");
    out.reports["selection"]["statement"] = buf;
  } else if (f.hybrid) {
    const engine::LinearNeuralReport& r = f.hybrid->report;
    out.metrics.push_back({"rknn_iterations", r.neural.iterations});
    out.metrics.push_back({"rknn_final_objective", r.neural.final_objective});
    out.models.push_back(LinearNeuralToOutput(f.hybrid->model, in.unit));
    out.reports["rknn"] = OptimizerReportJson(r.neural);
    json checks = json::array();
    for (const auto& [it, v] : r.checks) checks.push_back({it, v * in.factor});
    out.reports["selection"] = {{"structure", "linear_rknn"},
                                {"candidates", f.candidates},
                                {"on", r.selected_on_validation ? "validation" : "fitted"},
                                {"linear_rmse", r.linear_selection_rmse * in.factor},
                                {"model_rmse", r.selection_rmse * in.factor},
                                {"kept_iteration", r.kept_iteration},
                                {"neural_active", f.hybrid->model.neural_active},
                                {"checks", checks},
                                {"checks_worse_on_a_record", r.checks_worse_on_a_record},
                                {"statement", HybridStatement(f, in.unit)}};
  } else {
    out.metrics.push_back({"rknn_iterations", f.pure->report.iterations});
    out.metrics.push_back({"rknn_final_objective", f.pure->report.final_objective});
    out.models.push_back(RknnToOutput(f.pure->model));
    out.reports["rknn"] = OptimizerReportJson(f.pure->report);
    out.reports["selection"] = {{"structure", "rknn"}, {"candidates", f.candidates}};
    if (!f.candidates.empty()) {
      char buf[300];
      std::snprintf(buf, sizeof buf,
                    "the paper's RKNN validates better than the linear + neural model on the %s "
                    "records (RMSE %.4g vs %.4g %s; linear alone %.4g)",
                    f.candidates["on"].get<std::string>().c_str(),
                    f.candidates["rknn_rmse"].get<double>(),
                    f.candidates["linear_rknn_rmse"].get<double>(), FigureUnitName(in.unit),
                    f.candidates["linear_rmse"].get<double>());
      out.reports["selection"]["statement"] = buf;
    }
  }
  json linear_report = f.linear_report;
  linear_report["order"] = f.linear.order;
  linear_report["b"] = f.linear.b;
  linear_report["f"] = f.linear.f;
  linear_report["dc_gain"] = f.linear.DcGain();
  out.reports["linear"] = linear_report;
}

// Plain warnings: a non-finite prediction, a model worse than the linear one or than doing
// nothing, where it counts (validation, else the fitted records).
json Warnings(const Fitted& f, Scores& s, Unit unit) {
  json warnings = json::array();
  const std::string judge = s.sums.count("rknn|validation") ? "validation" : "fit";
  const double e_model = s.sums["rknn|" + judge].Rms(), e_lin = s.sums["linear|" + judge].Rms(),
               e_id = s.sums["identity|" + judge].Rms();
  const std::string on = judge == "fit" ? "the fitted records" : "validation";
  char buf[300];
  for (const std::string& w : s.nonfinite_warnings) warnings.push_back(w);
  if (e_model > e_lin * (1 + 1e-9)) {
    std::snprintf(buf, sizeof buf,
                  "the model is worse than the linear OE(%d) model on %s: RMSE %.4g vs %.4g %s",
                  f.linear.order, on.c_str(), e_model, e_lin, FigureUnitName(unit));
    warnings.push_back(buf);
  }
  if (e_model > e_id) {
    std::snprintf(buf, sizeof buf,
                  "the model is worse than doing nothing (y = u) on %s: RMSE %.4g vs %.4g %s",
                  on.c_str(), e_model, e_id, FigureUnitName(unit));
    warnings.push_back(buf);
  }
  return warnings;
}

}  // namespace

Result<JobOutput> RunIdentify(const JobSpec& spec, const RunContext& ctx) {
  const auto t0 = Clock::now();
  auto in = MeasureInputs(spec, ctx);
  if (!in.ok()) return in.status();
  const auto t1 = Clock::now();
  auto f = FitModels(spec, *in, ctx);
  if (!f.ok()) return f.status();
  ChooseFitted(*f, *in, spec.linear.min_gain);
  JobOutput out;
  auto s = ScoreRecords(*f, *in, out);
  if (!s.ok()) return s.status();
  AddRoleMetrics(*s, *in, out);
  AddExtrapolation(*f, *in, out);
  AddModel(*f, *in, out);
  out.reports["warnings"] = Warnings(*f, *s, in->unit);
  out.reports["records"] = s->per_record;
  out.reports["unit"] = {{"data", UnitName(in->unit)}, {"figures", FigureUnitName(in->unit)}};
  const Measured& m0 = in->recs.front();
  if (m0.run) out.trajectories.push_back(RunTrajectory("run", m0.r, *m0.run));
  out.timing.push_back({"measure_s", Seconds(t0, t1)});
  out.timing.push_back({"identify_s", f->identify_s});
  out.timing.push_back({"linear_s", f->linear_s});
  // Each fit's own wall time (they may run side by side, so these can add up to more).
  if (f->hybrid_s > 0) out.timing.push_back({"linear_neural_s", f->hybrid_s});
  if (f->rknn_s > 0) out.timing.push_back({"rknn_s", f->rknn_s});
  if (f->joint_s > 0) out.timing.push_back({"joint_s", f->joint_s});
  out.timing.push_back({"total_s", Seconds(t0, Clock::now())});
  return out;
}

}  // namespace jointlab::server::jobs
