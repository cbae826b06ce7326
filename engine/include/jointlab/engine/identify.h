// Black-box identification of the closed loop with an RKNN: cost (5) and its exact gradient,
// the multiple-shooting variant that generalises, and training with the optimiser.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <string>
#include <vector>

#include "jointlab/engine/optimizer.h"
#include "jointlab/engine/rknn.h"

namespace jointlab::engine {

/// How the fit is posed.
enum class FitCost {
  kMultipleShooting,  ///< default: windows of `shooting_window` steps, each from i(z), + the full
                      ///< rollout
  kSingleRollout,     ///< the paper's cost (5): one rollout over the whole window
};

/// Identification settings (spec section `rknn`).
struct IdentifyOptions {
  RknnShape shape;
  double step = 2e-3;        ///< s; RK4 step h = training period (data resampled to it)
  double time_scale = 0.02;  ///< s; see RknnScaling
  double angle_scale = 0.0;  ///< rad; 0 = max |y| over the window
  double emphasis = 30.0;    ///< weight of the quartic error term: each sample costs e^2 + emphasis
                             ///< e^4 / knee^2, so errors above the knee weigh more (the paper's
                             ///< figure of merit is the maximum error)
  double emphasis_knee = 0.015;  ///< knee of that term, as a share of the angle scale
  double lambda1 = 1e-6;         ///< weight of ||Theta_M||^2 (the cost's error term is a mean)
  FitCost cost = FitCost::kMultipleShooting;
  int shooting_window = 100;  ///< steps per shooting window
  bool full_rollout = true;   ///< multiple shooting: also fit the full rollout (second stage)
  double first_stage = 0.5;   ///< multiple shooting: share of the iterations on the short windows
                              ///< alone, before the full rollout joins, 0..1
  bool mirror = true;         ///< also fit the sign-mirrored window (-u, -y)
  uint64_t seed = 1;          ///< parameter initialisation
  int restarts = 3;  ///< multiple shooting: initialisations tried in the first stage (seeds
                     ///< seed, seed+1000, seed+2000, ...); the second stage continues the one whose
                     ///< full-rollout cost is lowest, 1..64
  int restart_iterations = 0;  ///< first-stage iterations each initialisation gets before the
                               ///< best is chosen and continues the first stage alone;
                               ///< 0 = the whole first stage for every initialisation
  OptimizerOptions optimizer;  ///< iterations etc. (default 500)
  /// Experiment only: identifications tried (seeds seed, seed+1, ...) until the model, run
  /// freely on the whole reference from the start of its window, stays within
  /// `plausibility_factor` x the largest |y - u| of the window (a closed loop follows its
  /// input; a model that wanders off it has drifted). Uses the known reference, no data measured
  /// after the window. 1..16.
  int attempts = 3;
  double plausibility_factor = 2.0;  ///< > 0
  /// Experiment with structure auto only: the RKNN, fitted there to be compared, is stopped
  /// after its first stage (multiple shooting in two stages) when its hold-out RMSE exceeds
  /// `race_factor` x the best grey-box candidate's (those fits end first); 0 = never stop
  /// (default: a stopped RKNN reports its own figures, rknn_accuracy among them, as they were
  /// when it stopped), >= 1 otherwise. README: over 48 runs, every RKNN stopped at 4 ended >= 4.6x
  /// behind, and the model trained through was the same.
  double race_factor = 0.0;
  /// Threads the first stage's initialisations run on (1..64; the result is the same for any
  /// count). Set by the caller from the job's `threads`, not a field of the spec's section.
  int threads = 1;

  /// Checks every field; the status names it ("shape.hidden_f", "step").
  Status Validate() const;
  /// The numeric fields of these options (not of shape or optimizer) with their ranges, under
  /// the job spec's names; angle_scale is in rad here (the spec shows angle_scale_deg).
  static const FieldTable<IdentifyOptions>& Fields();
};

/// One rollout the cost sums over: samples [start, start+length) of the (resampled) data,
/// started from i(z_start), with the signals multiplied by `sign`.
struct FitSequence {
  int start = 0;
  int length = 0;
  double sign = 1.0;
};

/// Cost (5) over a set of rollouts: mean squared scaled output error + lambda1 ||theta||^2.
class RknnFitObjective : public Objective {
 public:
  /// `u`, `y` are scaled (divided by the angle scale), at the model step.
  RknnFitObjective(const RknnShape& shape, double scaled_step, std::vector<double> u,
                   std::vector<double> y, std::vector<FitSequence> sequences, double lambda1,
                   double emphasis = 0.0, double knee = 0.03);
  int Dimension() const override { return shape_.ParameterCount(); }
  bool Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) override;

 private:
  RknnShape shape_;
  double hs_;
  std::vector<double> u_, y_;
  std::vector<FitSequence> seq_;
  double lambda1_;
  double inv_terms_ = 1.0;
  RknnRollout roll_;
  Eigen::VectorXd z_;
  double q_ = 0.0;  // emphasis / knee^2
  struct Batch {
    int length = 0;               // longest member
    std::vector<size_t> members;  // indices into seq_
  };
  std::vector<Batch> batches_;
  std::vector<double> us_, yhat_, dy_;
  Eigen::VectorXd x0_, g_, dx0_;
  Eigen::MatrixXd Z_, G0_, X0_, dX0_;
};

/// The sequences of a cost on n samples (multiple shooting or single rollout, mirrored or not).
/// `with_full`: include the full rollout (multiple shooting's second stage).
std::vector<FitSequence> FitSequences(const IdentifyOptions& o, int n, bool with_full = true);

/// What an identification produced.
struct IdentifyResult {
  RknnModel model;
  OptimizerReport report;
  double dt = 0.0;           ///< model step, s
  std::vector<double> u, y;  ///< the fitted data at the model step, rad
  std::vector<double> yhat;  ///< the model's single rollout over it from i(z_lead), rad
  int lead = 0;              ///< first fitted sample, max(N1, N2)
};

/// A look at a fit in progress: `model` holds the parameters after `stage` ("restart 1",
/// "restart 2", ..., "first stage"); returns the reason to stop the fit there, or "" to go on.
/// A stop ends the fit with Termination::kStoppedEarly (not a cancellation), that reason as its
/// status and those parameters.
using IdentifyCheck = std::function<std::string(const std::string& stage, const RknnModel& model)>;

/// Fits an RKNN to measured (u, y) sampled every `dt` seconds (radians). The data is resampled
/// linearly to options.step when that differs from dt. `on_iteration` sees the progress as an
/// iteration count 0..optimizer.max_iterations that never steps back: the iterations of every
/// initialisation and stage, in the order they run, scaled to that range; returning false stops.
/// `check` (may be empty) is asked after each first-stage initialisation and after the first
/// stage (multiple shooting in two stages only).
Result<IdentifyResult> Identify(const std::vector<double>& u, const std::vector<double>& y,
                                double dt, const IdentifyOptions& options,
                                const IterationCallback& on_iteration = {},
                                const IdentifyCheck& check = {});

/// How a model follows measured data it is run on (from i(z) on the first max(N1, N2) samples).
struct ModelFit {
  double dt = 0.0;                 ///< model step, s
  std::vector<double> u, y, yhat;  ///< at the model step, rad; yhat[k] = y[k] for k < lead
  int lead = 0;                    ///< first simulated sample
  int begin = 0;                   ///< first sample the figures below cover (>= lead)
  double max_error_deg = 0.0;      ///< max |y - yhat| over [begin, n)
  double rmse_deg = 0.0;
  double accuracy = 0.0;     ///< 1 - max error / (half the peak-to-peak of y over [begin, n))
  double fit_percent = 0.0;  ///< 100 (1 - ||y - yhat|| / ||y - mean y||) over [begin, n)
  /// Samples of [begin, n) where yhat is NaN or infinite; the figures above are then NaN.
  size_t nonfinite = 0;
  double first_nonfinite_s = 0.0;  ///< time of the first of them, s from the data's start
};

/// Sets the figures of `fit` (begin, errors, accuracy, fit percent, non-finite samples) from its
/// dt, y, yhat and lead, comparing from time `from` (s from the data's start; clamped to the lead).
void ScoreModelFit(ModelFit& fit, double from);

/// Runs `model` on measured (u, y) at spacing dt (resampled to the model step) and compares
/// from time `from` (s, relative to the data's start; clamped to the lead) to the end.
Result<ModelFit> EvaluateModel(const RknnModel& model, const std::vector<double>& u,
                               const std::vector<double>& y, double dt, double from = 0.0);

}  // namespace jointlab::engine
