// The paper's three-phase experiment (paper section 6, paper-scenario.md section 2) as one
// library call: measure on u = r, identify an RKNN (and a linear output-error model beside it),
// train the controller through the one that predicts the data measured after the window best,
// apply the controller online if the guard lets it; plus the baseline run on u = r throughout,
// and every figure.
#pragma once

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/identify.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/plant.h"

namespace jointlab::engine {

/// Phase times, s, on the run's clock (0 = start, the plant at rest).
struct ExperimentPhases {
  double measure_from = 0.0;  ///< fitted window [measure_from, measure_to)
  double measure_to = 1.0;
  double apply_from = 1.5;    ///< controller on from here to the end of the run
  double window_to = 2.5;     ///< the paper's apply window [apply_from, window_to)
  double settled_from = 2.5;  ///< settled window [settled_from, settled_to)
  double settled_to = 0.0;    ///< 0 = the end of the run
  /// Checks the order measure_from < measure_to <= apply_from < window_to, settled_from >=
  /// apply_from, and that everything lies inside a run of `duration` seconds.
  Status Validate(double duration) const;
  /// The six times with their ranges, s (the order rules are Validate()'s).
  static const FieldTable<ExperimentPhases>& Fields();
};

/// Which identified model the controller is trained through.
enum class ExperimentStructure {
  kAuto,    ///< default: the paper's RKNN or the linear OE model, the one with the lower RMS error
            ///< on the hold-out (measured after the window, before switch-on) of the three: the
            ///< RKNN, the linear OE model and the grey-box joint model; the RKNN on a tie
  kRknn,    ///< the paper's RKNN (the linear model is still fitted and reported)
  kLinear,  ///< the linear output-error model alone
  kJoint,   ///< the grey-box joint model (joint_model.h)
};

/// Everything an experiment is run with (spec sections phases, rknn, controller).
struct ExperimentOptions {
  ExperimentPhases phases;
  IdentifyOptions rknn;
  ControllerOptions controller;
  ExperimentStructure structure = ExperimentStructure::kAuto;
  int linear_order = 0;         ///< 1..4 for the linear model; 0 = chosen on the hold-out (else 2)
  int linear_iterations = 200;  ///< Levenberg-Marquardt iterations per linear fit, 1..10000
  JointFitOptions joint;        ///< the grey-box model's fit (spec fields rknn.joint_*)
  /// Threads for the independent fits of phase 2a (the RKNN, the linear model, each grey-box
  /// candidate), 1..64; every figure is the same for any count (each fit is deterministic and
  /// alone on its thread).
  int threads = 1;
  /// Checks every field for a run of `duration` s; the status names it ("phases.measure_to",
  /// "rknn.step", "controller.preview", "linear_order").
  Status Validate(double duration) const;
};

/// Whether the controller may drive the joint (phase 3), the figures it was decided on and why.
struct GuardDecision {
  bool applied = false;          ///< all checks below passed
  bool fit_ok = true;            ///< hold-out error <= guard_factor x window error (or off)
  bool track_ok = true;          ///< hold-out error <= guard_ratio x tracking error (or off)
  bool prediction_ok = true;     ///< the model predicts the controller beats u = r (or off)
  double holdout_max_deg = 0.0;  ///< the model's max error on the hold-out
  double limit_fit_deg = 0.0;    ///< max(guard_factor x window max error, guard_floor x tracking)
  double limit_track_deg = 0.0;  ///< guard_ratio x max |r - phi_A| on the hold-out
  double predicted_rmse_deg = 0.0;    ///< the model's tracking RMS from switch-on, controller on
  double predicted_max_deg = 0.0;     ///< ... and its max on the settled window
  double passthrough_rmse_deg = 0.0;  ///< the same two with u = r
  double passthrough_max_deg = 0.0;
  std::string reason;  ///< in words, every figure above and the verdict
};

/// The linear output-error model of an experiment, fitted on the same window as the RKNN.
struct ExperimentLinear {
  LinearNeuralModel model;  ///< the linear model alone (correction off), at the model step
  LinearOeReport report;    ///< its fit
  std::vector<double> order_holdout_rmse;  ///< rad, orders 1..4 when the order was chosen
  ModelFit fit;                            ///< on the window
  ModelFit extrapolation;                  ///< run on past the window, from measure_from
};

/// The grey-box joint model of an experiment, fitted on the same window.
struct ExperimentJoint {
  JointModel model;
  JointFitReport report;
  ModelFit fit;            ///< on the window
  ModelFit extrapolation;  ///< run on past the window, from measure_from
};

/// The share of the error on u = r (max from switch-on) by which it changes from one period of
/// the reference to the next, above which an experiment warns (ExperimentResult::loop_warning).
inline constexpr double kLoopWarningRatio = 0.25;

/// The identified model's amplification of a small input difference after switch-on (see
/// ExperimentResult::model_input_gain) above which an experiment warns (gain_warning).
inline constexpr double kInputGainWarning = 1.0;

/// Everything an experiment produced.
struct ExperimentResult {
  double dt = 1e-3;                     ///< control period, s
  std::vector<double> r;                ///< reference, rad (n samples)
  PlantRun run;                         ///< the compensated run (u = r before apply_from)
  PlantRun baseline;                    ///< u = r throughout
  IdentifyResult identification;        ///< the attempt kept (the model used)
  int identify_attempts = 1;            ///< identifications run (see IdentifyOptions::attempts)
  uint64_t identify_seed = 1;           ///< rknn seed of the model kept
  double plausibility_gap_deg = 0.0;    ///< max |yhat - u| of the model's free run past its window
  double plausibility_limit_deg = 0.0;  ///< plausibility_factor x max |y - u| on the window
  ModelFit fit;                         ///< the model on its window
  ModelFit extrapolation;  ///< the model run on past its window (baseline data), from measure_from
  /// The RKNN's race against the grey-box model (structure auto): its hold-out RMSE (deg)
  /// after each first-stage initialisation ("restart 1", ...) and the first stage, of the
  /// attempt kept; the bar it was held to (race_factor x the best grey-box candidate's hold-out
  /// RMSE, deg; 0 when there was no race) and, when it was stopped, why.
  std::vector<std::pair<std::string, double>> rknn_race;
  double rknn_race_bar_deg = 0.0;
  std::string rknn_race_stop;
  ExperimentLinear linear;  ///< the linear model beside the RKNN
  ExperimentJoint joint;    ///< the grey-box model beside both
  double rknn_holdout_rmse_deg = 0.0, linear_holdout_rmse_deg = 0.0;  ///< the selection figures
  double rknn_holdout_max_deg = 0.0, linear_holdout_max_deg = 0.0;
  double joint_holdout_rmse_deg = 0.0, joint_holdout_max_deg = 0.0;
  bool through_linear = false;   ///< the controller was trained through the linear model
  bool through_joint = false;    ///< ... through the grey-box joint model
  int controller_attempts = 1;   ///< models a controller was trained through (auto: a controller
                                 ///< the guard refuses gives way to the next model on the hold-out)
  size_t saturated_samples = 0;  ///< applied samples where the correction met a bound
  double saturated_fraction = 0.0;  ///< of the samples from switch-on to the end
  std::string model_statement;      ///< which model the controller went through, and why
  /// The reference's period from switch-on (s; 0 when it does not repeat there), and how much
  /// the error on u = r changes from one period to the next (deg, max; NaN without a period):
  /// a large change is the loop's own motion (a limit cycle, a slow transient), which no
  /// feed-forward of the reference can cancel.
  double reference_period_s = 0.0;
  double baseline_period_change_deg = std::nan("");
  std::string loop_warning;  ///< set when that change is over kLoopWarningRatio of the error
  /// How much the model the controller went through amplifies a small input difference: the
  /// largest change of its output on the settled window per unit of a 20 ms bump (1e-5 deg)
  /// added to the applied input at 0, 0.1, 0.2 or 0.3 s after switch-on (1; NaN if not run).
  /// A joint that in motion does not forget what it was given (> 1) turns any small error of
  /// the model or the network into a larger one, and a feed-forward cannot be accurate on it.
  double model_input_gain = std::nan("");
  std::string gain_warning;  ///< set when model_input_gain is over kInputGainWarning
  ControllerResult controller;
  std::vector<double>
      predicted;  ///< the model's own prediction of y on the applied u, rad (n samples)
  bool controller_applied = false;  ///< false: the guard kept u = r (see guard_reason)
  std::string guard_reason;         ///< why the controller was or was not switched on
  GuardDecision guard;              ///< the same decision with its figures
  std::vector<std::pair<std::string, double>> metrics;  ///< interface.md names, in report order
  double identify_s = 0.0, controller_s = 0.0, plant_s = 0.0;  ///< wall time of each phase, s
  double linear_s = 0.0;  ///< of identify_s, the linear model's fits and evaluation, s
  double joint_s = 0.0;   ///< of identify_s, the grey-box model's fit and evaluation, s
};

/// Progress and stopping of each phase of an experiment (each may be empty). Any of them
/// returning false stops the experiment with kCancelled at that point.
struct ExperimentCallbacks {
  PeriodCallback on_baseline;       ///< the plant run on u = r (phase 1)
  IterationCallback on_identify;    ///< identification iterations (phase 2a)
  IterationCallback on_controller;  ///< controller training iterations (phase 2b)
  PeriodCallback on_run;            ///< the plant run with the controller (phase 3)
};

/// Runs the experiment on reference `r` (rad, one sample per control period; n = r.size()).
/// `r_preview` extends r past its end for the controller's preview (may be empty: r is held).
/// `load` (may be null) is the load torque.
Result<ExperimentResult> RunExperiment(const Plant& plant, const std::vector<double>& r,
                                       const std::vector<double>& r_preview, const HeldSignal* load,
                                       const ExperimentOptions& options,
                                       const ExperimentCallbacks& callbacks = {});

}  // namespace jointlab::engine
