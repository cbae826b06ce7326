// The paper's three-phase experiment (paper section 6, paper-scenario.md section 2) as one
// library call: measure on u = r, identify an RKNN and train the controller through it, apply
// the controller online; plus the baseline run on u = r throughout, and every figure.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/identify.h"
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
};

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
  ControllerResult controller;
  std::vector<double>
      predicted;  ///< the model's own prediction of y on the applied u, rad (n samples)
  bool controller_applied = false;  ///< false: the guard kept u = r (see guard_reason)
  std::string guard_reason;         ///< why the controller was or was not switched on
  std::vector<std::pair<std::string, double>> metrics;  ///< interface.md names, in report order
  double identify_s = 0.0, controller_s = 0.0, plant_s = 0.0;  ///< wall time of each phase, s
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
                                       const ExperimentPhases& phases, const IdentifyOptions& rknn,
                                       const ControllerOptions& controller,
                                       const ExperimentCallbacks& callbacks = {});

}  // namespace jointlab::engine
