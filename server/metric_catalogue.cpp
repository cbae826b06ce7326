#include "metric_catalogue.h"

#include <algorithm>
#include <map>

namespace jointlab::server {

namespace {

using T = JobType;

void Add(std::vector<MetricInfo>& all, std::string name, std::string unit, Better better,
         std::vector<JobType> types, std::string definition) {
  // A name reported by several job types is one entry with all of them.
  for (MetricInfo& m : all)
    if (m.name == name) {
      for (JobType t : types)
        if (std::find(m.types.begin(), m.types.end(), t) == m.types.end()) m.types.push_back(t);
      return;
    }
  all.push_back(
      {std::move(name), std::move(unit), better, std::move(types), std::move(definition)});
}

// The catalogue itself: one entry per metric, in one place on purpose (long as a table is).
std::vector<MetricInfo> Build() {
  std::vector<MetricInfo> m;
  const Better lo = Better::kLower, hi = Better::kHigher, none = Better::kNeither;
  // simulate
  Add(m, "tracking_max_error_deg", "deg", lo, {T::kSimulate, T::kExperiment},
      "max |r - phi_A| of the run (experiments: on the paper's window 1.5..2.5 s, controller on)");
  Add(m, "tracking_rmse_deg", "deg", lo, {T::kSimulate, T::kExperiment},
      "RMS of r - phi_A over the same samples");
  // identify: every error figure in the data's unit (deg for angles, mm for lengths)
  const std::map<std::string, std::string> who = {
      {"rknn", "the identified model's free run"},
      {"linear", "the linear output-error baseline's free run"},
      {"identity", "doing nothing (y = u)"}};
  const std::map<std::string, std::string> where = {
      {"", "the fitted records"},
      {"validation_", "the validation records"},
      {"test_", "the test records (never used for a choice)"}};
  for (const char* unit : {"deg", "mm"}) {
    for (const char* model : {"rknn", "linear", "identity"})
      for (const char* role : {"", "validation_", "test_"}) {
        const std::string base = std::string(model) + "_" + role;
        Add(m, base + "rmse_" + unit, unit, lo, {T::kIdentify},
            "RMS of y - yhat of " + who.at(model) + " on " + where.at(role));
        Add(m, base + "max_error_" + unit, unit, lo, {T::kIdentify},
            "max |y - yhat| of " + who.at(model) + " on " + where.at(role));
      }
    // Experiments are on the simulated joint: angles only.
    std::vector<JobType> types = {T::kIdentify};
    if (std::string(unit) == "deg") types.push_back(T::kExperiment);
    Add(m, std::string("rknn_extrapolation_max_error_") + unit, unit, lo, types,
        "max |y - yhat| of the model run on past its fitted window (how it extrapolates)");
    Add(m, std::string("rknn_extrapolation_rmse_") + unit, unit, lo, types,
        "RMS of y - yhat past the fitted window");
  }
  Add(m, "rknn_accuracy", "1", hi, {T::kIdentify, T::kExperiment},
      "1 - max error / half the peak-to-peak of y, on the fitted records (the paper's figure)");
  Add(m, "rknn_validation_accuracy", "1", hi, {T::kIdentify}, "the same on the validation records");
  Add(m, "rknn_fit_percent", "%", hi, {T::kIdentify, T::kExperiment},
      "100 (1 - ||y - yhat|| / ||y - mean y||) on the fitted records");
  Add(m, "rknn_validation_fit_percent", "%", hi, {T::kIdentify}, "the same on validation");
  Add(m, "rknn_test_fit_percent", "%", hi, {T::kIdentify}, "the same on the test records");
  Add(m, "linear_fit_percent", "%", hi, {T::kIdentify},
      "the linear baseline's fit percent on the fitted records");
  Add(m, "linear_validation_fit_percent", "%", hi, {T::kIdentify},
      "the linear baseline's fit percent on validation");
  Add(m, "rknn_iterations", "count", lo, {T::kIdentify, T::kExperiment},
      "optimiser iterations of the identification");
  Add(m, "rknn_final_objective", "", lo, {T::kIdentify}, "the fit cost (5) at the end");
  Add(m, "linear_order", "count", none, {T::kIdentify},
      "order of the linear output-error model chosen on validation");
  // train_controller
  Add(m, "controller_predicted_max_error_deg", "deg", lo, {T::kTrainController, T::kExperiment},
      "max |r - yhat| the model predicts with the controller on the training reference");
  Add(m, "controller_predicted_rmse_deg", "deg", lo, {T::kTrainController, T::kExperiment},
      "RMS of the same");
  Add(m, "controller_predicted_max_error_mm", "mm", lo, {T::kTrainController},
      "the same, through the model of a linear axis (a linear_rknn model in m or mm)");
  Add(m, "controller_predicted_rmse_mm", "mm", lo, {T::kTrainController}, "RMS of the same");
  for (const char* unit : {"deg", "mm"}) {
    Add(m, std::string("controller_passthrough_predicted_max_error_") + unit, unit, lo,
        {T::kTrainController},
        "max |r - yhat| the model predicts with u = r (no controller) on the same window: what "
        "the controller improves on");
    Add(m, std::string("controller_passthrough_predicted_rmse_") + unit, unit, lo,
        {T::kTrainController}, "RMS of the same");
  }
  Add(m, "controller_iterations", "count", lo, {T::kTrainController, T::kExperiment},
      "optimiser iterations of the controller training");
  Add(m, "controller_final_objective", "", lo, {T::kTrainController},
      "the training cost at the end");
  // experiment
  Add(m, "rknn_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| of the model on its measured window");
  Add(m, "rknn_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of y - yhat on the window");
  Add(m, "baseline_max_error_deg", "deg", lo, {T::kExperiment},
      "max |r - phi_A| with u = r on the paper's window");
  Add(m, "baseline_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "baseline_settled_max_error_deg", "deg", lo, {T::kExperiment},
      "max |r - phi_A| with u = r on the settled window");
  Add(m, "baseline_settled_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "baseline_max_error_whole_deg", "deg", lo, {T::kExperiment},
      "max |r - phi_A| with u = r over the whole run");
  Add(m, "baseline_period_change_deg", "deg", lo, {T::kExperiment},
      "max |e(t + T) - e(t)| of e = r - phi_A with u = r from switch-on, T the reference's "
      "period (only for a reference that repeats there): the loop's own motion");
  Add(m, "baseline_period_change_ratio", "1", lo, {T::kExperiment},
      "the same over max |e| from switch-on; over 0.25 the job warns that a feed-forward "
      "cannot cancel that part");
  Add(m, "tracking_settled_max_error_deg", "deg", lo, {T::kExperiment},
      "max |r - phi_A| with the controller on the settled window");
  Add(m, "tracking_settled_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "improvement", "1", hi, {T::kExperiment},
      "1 - settled max error with the controller / without it (the paper's 90 %)");
  Add(m, "improvement_vs_whole", "1", hi, {T::kExperiment},
      "1 - settled max error with the controller / the max error of u = r over the whole run");
  Add(m, "improvement_rmse", "1", hi, {T::kExperiment}, "1 - settled RMS with / without");
  Add(m, "model_predicted_settled_max_error_deg", "deg", lo, {T::kExperiment},
      "max |r - yhat| the model predicts on the settled window for the applied u");
  Add(m, "model_predicted_settled_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "model_error_on_applied_max_deg", "deg", lo, {T::kExperiment},
      "max |phi_A - yhat| on the settled window: the model against the plant on the applied u");
  Add(m, "model_error_on_applied_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "model_input_gain", "1", lo, {T::kExperiment},
      "largest change of the model's output on the settled window per unit of a 20 ms input "
      "bump shortly after switch-on (over 1: the joint amplifies, a warning)");
  Add(m, "rknn_holdout_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| measured after the window, before switch-on (the guard's hold-out)");
  Add(m, "rknn_holdout_rmse_deg", "deg", lo, {T::kExperiment},
      "RMS of y - yhat of the RKNN on the hold-out (the model choice's figure)");
  Add(m, "linear_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| of the linear OE model on the measured window");
  Add(m, "linear_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of y - yhat on the window");
  Add(m, "linear_holdout_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| of the linear OE model on the hold-out");
  Add(m, "linear_holdout_rmse_deg", "deg", lo, {T::kExperiment},
      "RMS of the same (compared with rknn_holdout_rmse_deg to choose the model)");
  Add(m, "linear_order", "count", none, {T::kExperiment},
      "order of the linear output-error model (chosen on the hold-out)");
  Add(m, "controller_through_linear", "flag", none, {T::kExperiment},
      "1 when the controller was trained through the linear model, 0 through the RKNN");
  Add(m, "joint_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| of the grey-box joint model on the measured window");
  Add(m, "joint_rmse_deg", "deg", lo, {T::kExperiment}, "RMS of the same");
  Add(m, "joint_holdout_max_error_deg", "deg", lo, {T::kExperiment},
      "max |y - yhat| of the grey-box joint model on the hold-out");
  Add(m, "joint_holdout_rmse_deg", "deg", lo, {T::kExperiment},
      "RMS of the same (compared with the RKNN's and the linear model's to choose the model)");
  Add(m, "controller_through_joint", "flag", none, {T::kExperiment},
      "1 when the controller was trained through the grey-box joint model");
  Add(m, "controller_attempts", "count", none, {T::kExperiment},
      "models a controller was trained through: auto tries the next model on the hold-out when "
      "the guard refuses a controller");
  Add(m, "controller_saturated_fraction", "1", lo, {T::kSimulate, T::kExperiment},
      "share of the applied samples where the correction |u - r| or its rate met a bound");
  Add(m, "guard_predicted_rmse_deg", "deg", lo, {T::kExperiment},
      "RMS tracking error the model predicts from switch-on with the controller");
  Add(m, "guard_predicted_max_error_deg", "deg", lo, {T::kExperiment},
      "max of the same on the settled window");
  Add(m, "guard_predicted_passthrough_rmse_deg", "deg", lo, {T::kExperiment},
      "RMS the model predicts from switch-on with u = r");
  Add(m, "guard_predicted_passthrough_max_error_deg", "deg", lo, {T::kExperiment},
      "max of the same on the settled window");
  Add(m, "controller_applied", "flag", none, {T::kExperiment},
      "1 when the guard switched the controller on, 0 when it kept u = r");
  Add(m, "switch_on_error_deg", "deg", lo, {T::kExperiment},
      "|r - phi_A| at the switch-on sample (phases.apply_from)");
  Add(m, "rknn_attempts", "count", lo, {T::kExperiment},
      "identifications run before a model stayed near its input");
  Add(m, "rknn_free_run_gap_deg", "deg", lo, {T::kExperiment},
      "max |yhat - u| of the kept model's free run (the drift check)");
  return m;
}

}  // namespace

const std::vector<MetricInfo>& MetricCatalogue() {
  static const std::vector<MetricInfo> kAll = Build();
  return kAll;
}

const MetricInfo* FindMetric(const std::string& name) {
  for (const MetricInfo& m : MetricCatalogue())
    if (m.name == name) return &m;
  return nullptr;
}

const char* BetterName(Better b) {
  switch (b) {
    case Better::kLower:
      return "lower";
    case Better::kHigher:
      return "higher";
    case Better::kNeither:
      return "neither";
  }
  return "?";
}

}  // namespace jointlab::server
