// The default model of an identification on measured records: a linear output-error model with a
// neural correction on top. The linear part (linear_oe.h) is fitted first; the RKNN then learns
// what it leaves, y - y_lin, from the input, each signal at its own scale, starting from zero
// output, so training starts exactly at the linear model's error. The neural parameters kept are
// those that validate best (early stopping) among those that do no worse than the linear part on
// any selection record, the zero correction (the linear model alone) included: on each of its
// selection records the model never does worse than its linear part.
#pragma once

#include <string>
#include <vector>

#include "jointlab/engine/identify.h"
#include "jointlab/engine/linear_oe.h"
#include "jointlab/engine/rknn.h"

namespace jointlab::engine {

/// One measured record: input u and output y sampled every dt seconds, in the data's unit.
struct MeasuredRecord {
  std::string name;          ///< for messages and reports ("data[0]", a dataset id)
  double dt = 1e-3;          ///< s, > 0
  std::vector<double> u, y;  ///< same length
};

/// How the linear + neural model is fitted (spec fields rknn.linear_order, rknn.check_every;
/// the neural part takes shape, step, time_scale, lambda1, shooting_window, seed and optimizer of
/// the IdentifyOptions it is given).
struct LinearNeuralOptions {
  int linear_order = 0;         ///< 1..4; 0 = chosen on the validation records (else 2)
  int linear_iterations = 200;  ///< Levenberg-Marquardt iterations per linear fit, 1..10000
  int check_every = 25;         ///< iterations between checks of the selection error, 1..100000
  /// A nonlinear model (the correction here; the paper's RKNN and the grey-box model in an
  /// identify job's choice) is kept only if its selection RMSE is at most (1 - min_gain) x the
  /// linear model's: a smaller gain on the selection records did not carry over to held-out ones
  /// (EMPS: 0.1 % better on validation, 4.8 % worse on a test record). 0..0.5.
  double min_gain = 0.05;
  /// After this share of the neural iterations, a correction whose best check so far is not
  /// below (1 - min_gain / 2) x the linear model's selection RMSE is stopped (it has not found
  /// half the gain it must show to be kept; EMPS: 0.1 % in 200 of 500 iterations); its report
  /// ends "stopped_early". 0 = never (every iteration is run), 0..1.
  double give_up_at = 0.4;
  /// Checks every field; the status names it.
  Status Validate() const;
  /// The fields with their bounds, under the job spec's names.
  static const FieldTable<LinearNeuralOptions>& Fields();
};

/// Linear output-error model + neural correction (immutable). Simulation on a record at the
/// model step: yhat = y_lin + e_scale h(x), the RKNN run on the input's rate,
/// du/dt / u_scale, from the residual's first Lead() samples.
struct LinearNeuralModel {
  LinearOeModel linear;       ///< at the model step
  RknnModel neural;           ///< scaling.angle = 1: its signals are scaled here, not inside
  double u_scale = 1.0;       ///< of du/dt, data unit / s, > 0: its RMS on the fitted records
  double e_scale = 1.0;       ///< data unit, > 0: the RMS of the linear model's fitted residual
  bool neural_active = true;  ///< false: the correction is zero (the linear model alone)

  /// First simulated sample: max(linear order, N1, N2).
  int Lead() const;
  /// The model step, s.
  double Step() const { return neural.scaling.step; }
  /// yhat over a record at the model step (u, y of equal length >= Lead() + 1, data unit);
  /// yhat[k] = y[k] for k < Lead(); y is read only there.
  std::vector<double> Simulate(const std::vector<double>& u, const std::vector<double>& y) const;
  /// The linear part alone over the same record, same lead.
  std::vector<double> SimulateLinear(const std::vector<double>& u,
                                     const std::vector<double>& y) const;
};

/// How a linear + neural identification went.
struct LinearNeuralReport {
  int linear_order = 0;
  bool order_chosen_on_validation = false;
  std::vector<double> order_validation_rmse;  ///< orders 1..4 (data unit); empty if not chosen
  LinearOeReport linear;                      ///< the kept linear fit
  OptimizerReport neural;                     ///< the neural fit
  bool selected_on_validation = false;        ///< false: the selection records are the fitted ones
  double linear_selection_rmse = 0.0;         ///< data unit, over the selection records
  double selection_rmse = 0.0;                ///< of the model returned
  int kept_iteration = 0;  ///< neural iteration kept (0 = the linear model alone)
  std::vector<std::pair<int, double>> checks;  ///< (iteration, selection RMSE)
  std::vector<bool> check_no_worse_on_each;    ///< per check: no selection record above the linear
                                               ///< model alone (else the check is never kept)
  int checks_worse_on_a_record = 0;  ///< checks that would have been kept on the combined RMSE
                                     ///< but did worse than the linear model on some record
  std::string statement;             ///< in words: what was kept and why
};

/// Model and report.
struct LinearNeuralResult {
  LinearNeuralModel model;
  LinearNeuralReport report;
};

/// Samples a record needs at the model step: the initial window of the largest model a job can
/// fit, max(N1, N2, 4) (4: the highest linear order), + 10.
int MinRecordSamples(const RknnShape& shape);

/// Fits the linear + neural model to `fit` records together (all of one unit and spacing dt;
/// resampled to rknn.step), choosing the linear order and the neural iteration on `validation`
/// records when there are any, else on the fitted ones. Records shorter than the model's lead +
/// 10 samples are refused naming them ("data[1]", "validation[0]"). `on_iteration` sees
/// 0..rknn.optimizer.max_iterations; returning false stops (the report says cancelled).
Result<LinearNeuralResult> IdentifyLinearNeural(const std::vector<MeasuredRecord>& fit,
                                                const std::vector<MeasuredRecord>& validation,
                                                const IdentifyOptions& rknn,
                                                const LinearNeuralOptions& options,
                                                const IterationCallback& on_iteration = {});

/// The linear model alone as a linear + neural model: correction off (zero weights of `shape`,
/// which sets the lead with the linear order), at the linear model's own step (its dt).
LinearNeuralModel LinearModelAlone(const LinearOeModel& linear, const RknnShape& shape,
                                   double time_scale);

/// Runs `model` on measured (u, y) at spacing dt (resampled to the model step) and compares from
/// time `from` (s from the data's start; clamped to the lead) to the end; figures in degrees for
/// a record in radians (ModelFit's unit).
Result<ModelFit> EvaluateModel(const LinearNeuralModel& model, const std::vector<double>& u,
                               const std::vector<double>& y, double dt, double from = 0.0);

/// Fits a linear output-error model to `fit` records at spacing dt; order 0 = the one of 1..4
/// with the lowest simulation RMSE on `validation` (2 when there is none).
/// `order_rmse` (optional) receives the validation RMSE per order 1..4.
Result<LinearOeFit> FitLinearOeChosen(const std::vector<MeasuredRecord>& fit,
                                      const std::vector<MeasuredRecord>& validation, int order,
                                      int iterations, std::vector<double>* order_rmse = nullptr);

}  // namespace jointlab::engine
