#include "plots.h"

#include <cmath>

#include "jointlab/engine/metrics.h"

namespace jointlab::server {
namespace {

using engine::kRadToDeg;
using render::Band;
using render::Color;
using render::Panel;
using render::Series;

const Color kReference{20, 20, 20};
const Color kArm{31, 119, 180};
const Color kBaseline{255, 127, 14};
const Color kModel{214, 39, 40};
const Color kController{44, 160, 44};
const Color kBandOn{44, 160, 44};
const Color kBandSettled{148, 103, 189};
const Color kBandWindow{255, 187, 120};

const engine::Trajectory* Find(const JobOutput& out, const std::string& name) {
  for (const engine::Trajectory& t : out.trajectories)
    if (t.name == name) return &t;
  return nullptr;
}

std::vector<double> Deg(const std::vector<double>& v) {
  std::vector<double> d(v.size());
  for (size_t i = 0; i < v.size(); ++i) d[i] = v[i] * kRadToDeg;
  return d;
}

std::vector<double> DiffDeg(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> d(a.size());
  for (size_t i = 0; i < a.size(); ++i) d[i] = (a[i] - b[i]) * kRadToDeg;
  return d;
}

Series Line(const std::vector<double>& x, std::vector<double> y, Color c, const std::string& label,
            float width = 1.6f, bool dashed = false) {
  Series s;
  s.x = x;
  s.y = std::move(y);
  s.color = c;
  s.label = label;
  s.width_px = width;
  s.dashed = dashed;
  return s;
}

// Controller-on and settled-window bands of a run that ends at t_end.
std::vector<Band> RunBands(const JobSpec& spec, double t_end) {
  std::vector<Band> b;
  if (spec.type == JobType::kExperiment) {
    b.push_back({spec.phases.apply_from, spec.phases.settled_from, kBandOn, "controller on"});
    const double s_to = spec.phases.settled_to > 0 ? spec.phases.settled_to : t_end;
    b.push_back({spec.phases.settled_from, s_to, kBandSettled, "controller on, settled window"});
  } else if (spec.type == JobType::kSimulate && !spec.controller_model.empty()) {
    b.push_back({spec.apply_from, t_end, kBandOn, "controller on"});
  }
  return b;
}

}  // namespace

std::vector<std::string> StandardPlotNames(JobType type) {
  switch (type) {
    case JobType::kSimulate:
      return {"tracking", "error"};
    case JobType::kIdentify:
      return {"identification", "validation", "objective"};
    case JobType::kTrainController:
      return {"tracking", "objective"};
    case JobType::kExperiment:
      return {"tracking", "error", "identification", "objective"};
  }
  return {};
}

std::vector<StandardPlot> StandardPlots(const JobSpec& spec, const JobOutput& out, int width,
                                        int height) {
  std::vector<StandardPlot> plots;
  auto add = [&](const std::string& name, const std::string& title, std::vector<Panel> panels) {
    StandardPlot p;
    p.name = name;
    p.title = title;
    p.spec.width = width;
    p.spec.height = height;
    p.spec.title = title;
    p.spec.panels = std::move(panels);
    plots.push_back(std::move(p));
  };
  const std::string label = spec.name.empty() ? std::string(JobTypeName(spec.type)) : spec.name;

  if (const engine::Trajectory* run = Find(out, "run"); run && spec.type != JobType::kIdentify) {
    const auto& t = *run->Column("t");
    const auto& r = *run->Column("r");
    const auto& u = *run->Column("u");
    const auto& y = *run->Column("y");
    const double t_end = t.empty() ? 0.0 : t.back() + run->dt;
    const std::vector<Band> bands = RunBands(spec, t_end);
    Panel angles;
    angles.title = "reference and arm angle";
    angles.x_label = "time [s]";
    angles.y_label = "angle [deg]";
    angles.bands = bands;
    angles.series.push_back(Line(t, Deg(r), kReference, "reference r", 1.4f));
    if (const auto* yb = run->Column("y_baseline"))
      angles.series.push_back(
          Line(t, Deg(*yb), kBaseline, "arm angle, u = r (baseline)", 1.4f, true));
    angles.series.push_back(Line(t, Deg(y), kArm, "arm angle y", 1.6f));
    Panel corr;
    corr.title = "controller correction";
    corr.x_label = "time [s]";
    corr.y_label = "u - r [deg]";
    corr.bands = bands;
    corr.series.push_back(Line(t, DiffDeg(u, r), kController, "u - r"));
    add("tracking", "Tracking: " + label, {angles, corr});

    Panel err;
    err.title = "tracking error r - y";
    err.x_label = "time [s]";
    err.y_label = "error [deg]";
    err.bands = bands;
    if (const auto* yb = run->Column("y_baseline"))
      err.series.push_back(Line(t, DiffDeg(r, *yb), kBaseline, "without controller (u = r)", 1.4f));
    err.series.push_back(Line(t, DiffDeg(r, y), kArm,
                              spec.type == JobType::kExperiment || !spec.controller_model.empty()
                                  ? "with controller"
                                  : "r - y"));
    if (const auto* yp = run->Column("y_predicted"))
      err.series.push_back(
          Line(t, DiffDeg(r, *yp), kModel, "with controller, as the model predicts", 1.2f, true));
    add("error", "Tracking error: " + label, {err});
  }

  if (spec.type == JobType::kTrainController) {
    if (const engine::Trajectory* ct = Find(out, "controller_training")) {
      const auto& t = *ct->Column("t");
      // In the model's unit: deg for an angle, mm for a linear axis (reports.unit).
      double k = kRadToDeg;
      std::string fu = "deg";
      if (out.reports.contains("unit") && out.reports["unit"].contains("figures")) {
        fu = out.reports["unit"]["figures"].get<std::string>();
        const std::string du = out.reports["unit"].value("data", "rad");
        k = du == "rad" ? kRadToDeg : du == "m" ? 1000.0 : 1.0;
      }
      auto in_unit = [k](const std::vector<double>& v) {
        std::vector<double> d(v.size());
        for (size_t i = 0; i < v.size(); ++i) d[i] = v[i] * k;
        return d;
      };
      const std::vector<double> r = in_unit(*ct->Column("r")), yh = in_unit(*ct->Column("yhat"));
      std::vector<double> e(r.size());
      for (size_t i = 0; i < r.size(); ++i) e[i] = r[i] - yh[i];
      Panel p;
      p.title = "training trajectory through the model";
      p.x_label = "time [s]";
      p.y_label = (fu == "deg" ? "angle [" : "position [") + fu + "]";
      p.series.push_back(Line(t, r, kReference, "reference r", 1.4f));
      p.series.push_back(
          Line(t, in_unit(*ct->Column("u")), kController, "controller output u", 1.4f, true));
      p.series.push_back(Line(t, yh, kModel, "model output yhat"));
      Panel pe;
      pe.title = "model-predicted tracking error";
      pe.x_label = "time [s]";
      pe.y_label = "r - yhat [" + fu + "]";
      pe.series.push_back(Line(t, e, kModel, "r - yhat"));
      add("tracking", "Controller training: " + label, {p, pe});
    }
  }

  // Identification plots in the data's unit: measured, the model, the linear model (where the job
  // fitted one) and their errors; one for the fitted window and one per validation record.
  double factor = kRadToDeg;
  std::string unit = "deg";
  if (out.reports.contains("unit") && out.reports["unit"].contains("figures")) {
    unit = out.reports["unit"]["figures"].get<std::string>();
    const std::string data_unit = out.reports["unit"].value("data", "rad");
    factor = data_unit == "rad" ? kRadToDeg : data_unit == "m" ? 1000.0 : 1.0;
  }
  const bool angle = unit == "deg";
  auto scaled = [factor](const std::vector<double>& v) {
    std::vector<double> d(v.size());
    for (size_t i = 0; i < v.size(); ++i) d[i] = v[i] * factor;
    return d;
  };
  auto diff = [factor](const std::vector<double>& a, const std::vector<double>& b) {
    std::vector<double> d(a.size());
    for (size_t i = 0; i < a.size(); ++i) d[i] = (a[i] - b[i]) * factor;
    return d;
  };
  auto fit_plot = [&](const engine::Trajectory& tr, std::vector<Band> bands,
                      const std::string& name, const std::string& title) {
    const auto& t = *tr.Column("t");
    const auto& y = *tr.Column("y");
    const auto& yh = *tr.Column("yhat");
    const std::vector<double>* yl = tr.Column("ylin");
    Panel p;
    p.title = angle ? "measured and simulated arm angle" : "measured and simulated position";
    p.x_label = "time [s]";
    p.y_label = (angle ? "angle [" : "position [") + unit + "]";
    p.bands = bands;
    p.series.push_back(Line(t, scaled(y), kArm, "measured y", 2.0f));
    if (yl) p.series.push_back(Line(t, scaled(*yl), kBaseline, "linear model", 1.2f, true));
    p.series.push_back(Line(t, scaled(yh), kModel, "model yhat", 1.4f, true));
    Panel d;
    d.title = "model error";
    d.x_label = "time [s]";
    d.y_label = "y - yhat [" + unit + "]";
    d.bands = bands;
    if (yl) d.series.push_back(Line(t, diff(y, *yl), kBaseline, "y - linear"));
    d.series.push_back(Line(t, diff(y, yh), kModel, "y - yhat"));
    add(name, title, {p, d});
  };
  const engine::Trajectory* fit = Find(out, "extrapolation");
  if (!fit) fit = Find(out, "identification");
  if (fit && (spec.type == JobType::kIdentify || spec.type == JobType::kExperiment)) {
    std::vector<Band> bands;
    const engine::Trajectory* win = Find(out, "identification");
    if (win && win != fit && !win->Column("t")->empty())
      bands.push_back({win->Column("t")->front(), win->Column("t")->back() + win->dt, kBandWindow,
                       "fitted window"});
    fit_plot(*fit, bands, "identification", "Identification: " + label);
  }
  if (spec.type == JobType::kIdentify)
    for (const engine::Trajectory& tr : out.trajectories)
      if (tr.name.rfind("validation", 0) == 0 && tr.Column("yhat"))
        fit_plot(tr, {}, tr.name, "Validation (" + tr.name + "): " + label);

  Panel obj;
  obj.title = "training objective per iteration";
  obj.x_label = "iteration";
  obj.y_label = "objective (scaled units)";
  obj.log_y = true;
  const std::pair<const char*, Color> reports[] = {{"rknn", kModel}, {"controller", kController}};
  for (const auto& [name, color] : reports) {
    if (!out.reports.contains(name)) continue;
    const auto& h = out.reports[name]["objective_history"];
    if (!h.is_array() || h.empty()) continue;
    std::vector<double> x(h.size()), y(h.size());
    for (size_t i = 0; i < h.size(); ++i) {
      x[i] = static_cast<double>(i);
      y[i] = h[i].get<double>();
    }
    obj.series.push_back(Line(
        x, y, color, name == std::string("rknn") ? "RKNN identification" : "controller training"));
  }
  bool positive = false;
  for (const Series& s : obj.series)
    for (double v : s.y) positive = positive || (v > 0 && std::isfinite(v));
  if (out.reports.contains("rknn") && spec.rknn.cost == engine::FitCost::kMultipleShooting &&
      spec.rknn.full_rollout && spec.rknn.first_stage > 0.0 && spec.rknn.first_stage < 1.0)
    obj.title += " (RKNN: the full rollout joins the short windows at iteration " +
                 std::to_string(static_cast<int>(
                     std::lround(spec.rknn.first_stage * spec.rknn.optimizer.max_iterations))) +
                 ")";
  if (!obj.series.empty() && positive) add("objective", "Training objective: " + label, {obj});
  return plots;
}

}  // namespace jointlab::server
