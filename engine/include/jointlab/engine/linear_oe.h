// Linear output-error (OE) models: the strongest simple alternative an identification reports
// beside its neural model (what MATLAB's oe + compare give). Discrete time, step dt, nb = nf = n,
// nk = 1:
//   yhat_k = sum_{i=1..n} b_i u_{k-i} - sum_{i=1..n} f_i yhat_{k-i}.
// Fitted by an ARX least-squares start (unstable poles reflected inside) and Levenberg-Marquardt
// on the simulation error, with the exact Jacobian from the sensitivity recursion, steps taken in
// delta-operator coordinates (well conditioned at high sampling rates) and every pole kept
// strictly inside the unit circle. Each iteration costs O(samples x order^2), with no allocation
// per sample.
#pragma once

#include <Eigen/Core>
#include <complex>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::engine {

/// Fit settings.
struct LinearOeOptions {
  int order = 2;                   ///< n = nb = nf, 1..4
  int max_iterations = 200;        ///< Levenberg-Marquardt iterations (Jacobians), 1..10000
  double tolerance = 1e-12;        ///< relative cost decrease (achieved, or predicted by the
                                   ///< Gauss-Newton model) below which the fit ends, [0, 1)
  int max_order = 4;               ///< SelectLinearOe only: orders 1..max_order are fitted, 1..4
  double selection_margin = 0.01;  ///< SelectLinearOe only: a higher order replaces the one chosen
                                   ///< so far only if its validation RMSE is lower by more than
                                   ///< this share, [0, 1) (0 = the lowest RMSE wins)

  /// Checks every field; the status names it ("order", "tolerance").
  Status Validate() const;
};

/// A linear OE model (immutable: every method is const and nothing changes it after the fit).
/// A default-constructed model has order 0 and simulates to zero.
struct LinearOeModel {
  int order = 0;             ///< n, 0..4
  std::vector<double> b, f;  ///< b_1..b_n, f_1..f_n (n values each, unitless)
  double dt = 0.0;           ///< sample step, s

  /// Checks the fields (order 1..4, n finite b and f, dt > 0); the status names the field.
  Status Validate() const;

  /// yhat over a record (size of u): yhat_k = y_k for k < order (the lead, like the neural
  /// model's initial window), then the recursion on simulated outputs alone. Same unit as u and
  /// y; y is read only for k < order (it must hold min(order, size of u) samples at least).
  std::vector<double> Simulate(const std::vector<double>& u, const std::vector<double>& y) const;
  /// dL/du (size of dl_dyhat) of a loss L of Simulate(u, y) over u with y fixed, given dL/dyhat
  /// (one value per sample). Exact (the model is linear, so u itself is not needed); O(size x
  /// order).
  std::vector<double> SimulateAdjoint(const std::vector<double>& dl_dyhat) const;
  /// d yhat / d(b, f) of Simulate(u, y): size of u x 2 order, columns b_1..b_n then f_1..f_n; the
  /// lead's rows are zero. From the sensitivity recursion (each column obeys the filter 1/F).
  Eigen::MatrixXd SimulateJacobian(const std::vector<double>& u,
                                   const std::vector<double>& y) const;

  /// yhat over u alone (size of u), every sample simulated, for a reference with no measurement.
  /// u_past, y_past: the input and output before sample 0 in time order (the last is k = -1);
  /// missing older values are 0 (empty = at rest at zero), values beyond `order` are ignored.
  std::vector<double> SimulateFromPast(const std::vector<double>& u,
                                       const std::vector<double>& u_past = {},
                                       const std::vector<double>& y_past = {}) const;
  /// SimulateFromPast with past inputs and outputs all u[0]: the loop waiting, settled, at the
  /// start of its reference (a position loop's output equals its input at rest).
  std::vector<double> SimulateHeld(const std::vector<double>& u) const;
  /// dL/du of a loss of SimulateFromPast(u, u_past, y_past) over u (past values fixed), given
  /// dL/dyhat (one value per sample).
  std::vector<double> SimulateFromPastAdjoint(const std::vector<double>& dl_dyhat) const;

  /// Roots of z^n + f_1 z^(n-1) + ... + f_n (companion-matrix eigenvalues), n values.
  std::vector<std::complex<double>> Poles() const;
  /// Steady-state gain B(1) / F(1) = sum b / (1 + sum f) (inf or nan if F(1) = 0).
  double DcGain() const;
  /// Every pole strictly inside the unit circle (|z| < 1).
  bool Stable() const;
};

/// One measured record the fit sums over: input u and output y (same length, same unit, sampled
/// every dt). The vectors are borrowed and must outlive the call.
struct LinearOeRecord {
  const std::vector<double>* u = nullptr;
  const std::vector<double>* y = nullptr;
};

/// How and why a fit ended. Costs are sums of squared simulation errors over every record (each
/// simulated from its own lead) in the data's unit squared.
struct LinearOeReport {
  int order = 0;                 ///< n of the fit
  int iterations = 0;            ///< Levenberg-Marquardt iterations (Jacobian evaluations)
  int evaluations = 0;           ///< simulations of trial steps (accepted or not)
  int samples = 0;               ///< samples of all records, the lead's included
  bool start_reflected = false;  ///< the ARX start had poles on or outside the unit circle,
                                 ///< reflected inside (z -> 1/conj(z)) before the fit
  double initial_cost = 0.0;     ///< cost of the stable start (b refitted to the start's poles)
  double final_cost = 0.0;
  double rmse = 0.0;             ///< sqrt(final_cost / samples), data unit
  double max_pole_radius = 0.0;  ///< largest |z| of the fitted poles, < 1
  /// Why it ended, in words: "relative cost decrease below tolerance", "predicted cost decrease
  /// below tolerance", "no stable step lowers the cost" (also "step below round-off: ..."), all
  /// converged; "held at the unit circle: ..." (the cost falls only as a pole creeps to |z| = 1:
  /// the data asks for an integrator or worse) or "iteration limit reached", not converged.
  std::string status;
  bool converged = false;            ///< ended on the tolerance or at a (constrained) minimum
  double wall_s = 0.0;               ///< wall time of the fit, s
  std::vector<double> cost_history;  ///< cost at the start and after each accepted step
};

/// Model and report.
struct LinearOeFit {
  LinearOeModel model;
  LinearOeReport report;
};

/// Fits one OE model of options.order to several records together: the cost is the sum of the
/// squared simulation errors over all records, each simulated from its own lead. Each record
/// must hold more than order + 1 samples, u and y of equal length and finite; a bad record is
/// named by index ("records[1].y"). dt (s, > 0) is stored in the model.
Result<LinearOeFit> FitLinearOe(const std::vector<LinearOeRecord>& records, double dt,
                                const LinearOeOptions& options);

/// RMS simulation error of `model` over records (each simulated from its lead) over all their
/// samples, the lead's included (its error is zero), data unit. Each record must hold more than
/// order samples, u and y of equal length and finite (named as for FitLinearOe).
Result<double> LinearOeRmse(const LinearOeModel& model, const std::vector<LinearOeRecord>& records);

/// What an order selection produced.
struct LinearOeSelection {
  LinearOeFit chosen;                   ///< the fit of the chosen order
  std::vector<LinearOeFit> fits;        ///< orders 1..max_order
  std::vector<double> fit_rmse;         ///< per order 1..max_order on the fitted records
  std::vector<double> validation_rmse;  ///< per order on the validation records; empty if none
  bool chosen_on_validation = false;    ///< false: options.order (no validation records)
};

/// Fits orders 1..options.max_order to the `fit` records and chooses the one with the lowest
/// RMSE on the `validation` records, a higher order winning only by more than
/// options.selection_margin; with no validation records, options.order (<= max_order).
/// Records are named "records[i]" and "validation[i]".
Result<LinearOeSelection> SelectLinearOe(const std::vector<LinearOeRecord>& fit,
                                         const std::vector<LinearOeRecord>& validation, double dt,
                                         const LinearOeOptions& options);

}  // namespace jointlab::engine
