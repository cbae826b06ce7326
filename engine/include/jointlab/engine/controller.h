// The feed-forward controller network of paper section 4: u_k = c(r_k .. r_{k+N4}) (eq. 6),
// trained through an identified model (the paper's RKNN, or the linear + neural model of a
// measured record) with cost (7), and applied online.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <variant>
#include <vector>

#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/optimizer.h"
#include "jointlab/engine/rknn.h"

namespace jointlab::engine {

/// How the network's output becomes the input u of the closed loop.
enum class ControllerForm {
  kResidual,  ///< default: u = r_k + c(s_k); with zero output weights it starts as the pass-through
              ///< u = r
  kDirect,    ///< the paper's eq. (6) literally: u = c(s_k)
};

/// A controller network: preview window and sizes, the scaling it was trained with, weights.
struct ControllerModel {
  int preview = 40;  ///< N4: future reference samples after r_k (N4 + 1 inputs)
  int hidden = 16;   ///< hidden tanh units
  ControllerForm form = ControllerForm::kResidual;
  double angle_scale = 0.01;  ///< data unit (rad for the paper's joint); inputs and output are
                              ///< divided by this
  double step = 2e-3;     ///< s; spacing of the preview samples (the model step it was trained at)
  Eigen::VectorXd theta;  ///< MLP parameters (MlpShape{N4+1, hidden, 1} layout)
  double max_correction = 0.0;  ///< data unit; the applied |u - r| saturates here (0 = no bound)
  double max_rate = 0.0;        ///< data unit / s; |d(u - r)/dt| saturates here (0 = no bound)

  MlpShape Shape() const { return {preview + 1, hidden, 1}; }
  /// Preview horizon N4 * step, s.
  double Horizon() const { return preview * step; }
  /// Every field in range and the weights finite and of the shape's count; the status names
  /// the first that is not.
  Status Validate() const;
  /// u at every sample of `r` (spacing dt > 0, rad) in [from, to); u = r elsewhere. The preview
  /// at t_k reads r(t_k + j*step) by linear interpolation, holding the last sample past the end.
  /// The correction u - r saturates at max_correction and its rate at max_rate (each when > 0);
  /// `saturated` (may be null) receives how many of the samples in [from, to) were limited.
  /// Demands a valid model (Validate).
  std::vector<double> Apply(const std::vector<double>& r, double dt, size_t from, size_t to,
                            size_t* saturated = nullptr) const;
};

/// How the controller network is trained.
enum class ControllerTraining {
  kCost,          ///< cost (7) through the model from u = r (the paper's)
  kOptimalInput,  ///< default: the optimal correction d = u - r through the model for each
                  ///< training trajectory, the network fitted to it by least squares, optionally
                  ///< fine-tuned by cost (7)
};

/// The longest training trajectory ControllerOptions::trajectory_periods may ask, as a multiple
/// of trajectory_duration.
inline constexpr double kTrajectoryStretch = 4.0;

/// Training settings (spec section `controller`).
struct ControllerOptions {
  int preview = 40;  ///< N4, 1..1000; preview * model step (80 ms) covers the loop's lag
  int hidden = 16;   ///< 1..512
  ControllerForm form = ControllerForm::kResidual;
  double lambda2 = 1e-6;  ///< weight of ||Theta_C||^2
  double lambda3 = 0.1;   ///< weight of the mean squared step of u (scaled units)
  double lambda_u = 0.0;  ///< weight of the mean squared correction (u - r), keeps u near the data
  double emphasis = 0.0;  ///< weight of a quartic tracking term: each sample costs e^2 + emphasis
                          ///< e^4 / knee^2, so the peaks (the figure of merit) weigh more
  double emphasis_knee = 0.015;  ///< knee of that term, as a share of the angle scale
  uint64_t seed = 1;             ///< initialisation and random trajectories
  int random_trajectories = 0;   ///< seeded smooth random references in the training set, 0..64
                                 ///< (the paper's 4 measured worse on the reference trained for:
                                 ///< the network's 16 units are shared with them)
  double random_amplitude_deg = 0.0;  ///< 0 = the reference's peak
  double random_bandwidth_hz = 0.0;   ///< 0 = 1.5 x the reference's mean frequency
  double random_weight = 0.5;        ///< weight of each random trajectory against the reference's 1
  double trajectory_duration = 2.0;  ///< s, each training trajectory (from rest); two periods
                                     ///< of the paper's reference, so the periodic regime the
                                     ///< controller is switched into dominates the cost
  /// At least this many periods of the reference (1 / its RMS frequency) after the washout:
  /// a slower reference gets a longer trajectory, at most kTrajectoryStretch x
  /// trajectory_duration and the reference's own length (1.5: what the paper's 2 s hold of its
  /// 1 Hz sine; a 0.5 Hz sine gets 3.5 s). 0 = trajectory_duration alone. 0..100.
  double trajectory_periods = 1.5;
  double washout = 0.5;  ///< s; tracking errors before this time of each trajectory do not count
                         ///< (the start from rest and its transient are not what is compensated)
  double guard_factor = 3.0;  ///< experiment: apply the controller only if the model's error on
                              ///< data measured after its window (up to switch-on) is at most this
                              ///< many times its error on the window; 0 = always apply
  double guard_ratio = 0.5;   ///< ... and at most this share of the tracking error measured on that
                              ///< data (a model must know the joint better than the error it is to
                              ///< remove); 0 = no such check
  double guard_floor = 0.1;   ///< the guard_factor check passes anyway when the hold-out error is
                              ///< at most this share of the tracking error there: a model whose
                              ///< window error is tiny is not refused for being 3x of almost
  ///< nothing when it knows the joint 10x better than the error; 0 = off
  bool guard_prediction = true;  ///< ... and the model must predict that the controller tracks the
                                 ///< reference better than u = r: lower RMS from switch-on to the
                                 ///< end, lower maximum on the settled window
  OptimizerOptions optimizer = [] {
    OptimizerOptions o;
    o.max_iterations = 100;
    return o;
  }();  ///< cost (7)'s optimiser: the whole training (kCost) or the fine-tuning (kOptimalInput)
  ControllerTraining training = ControllerTraining::kOptimalInput;
  int optimal_iterations = 300;     ///< L-BFGS iterations of the optimal input (all trajectories)
  double optimal_smoothness = 0.3;  ///< weight of the mean squared step of d in its cost (a
                                    ///< rougher optimum exploits the model's error)
  /// Through a grey-box joint model: start the optimal input from the model's inverse along each
  /// trajectory (JointModel::InverseCorrection, the best of four friction smoothings by the
  /// cost, inside the bounds), or from zero where that scores better. It reaches the model's
  /// optimum where the zero start stalls (the arm sticking and ringing), but that sharper input
  /// leans harder on the model's error away from its data: off by default, as it measured worse
  /// on joints other than the paper's (README).
  bool optimal_inverse_start = false;
  /// Through a grey-box joint model: stage 1 first optimises through the model with its friction
  /// and gap smoothing widened this many times, then through ones less widened (each a third of
  /// the last), the last through the model itself, each warm-started from the one before and
  /// given optimal_iterations; 1 = the model itself only. Where the arm sticks, the gradient
  /// through the sharp model vanishes and stage 1 from zero stalls; the smoothed models lead it
  /// past (README: the Coulomb 0.5 joint, 77-91 % -> 87-91 % over five seeds).
  double optimal_continuation = 30.0;
  /// L-BFGS iterations of each smoothed pass of that continuation, 0..100000; 0 =
  /// optimal_iterations (the last pass, through the model itself, has optimal_iterations).
  /// README: 100 held the Coulomb 0.5 joint at 87-91 % over five seeds, 50 did not (57-90 %).
  int optimal_continuation_iterations = 100;
  /// Weight of ||Theta_C||^2 in the least-squares fit to the optimal input (the fine-tuning
  /// keeps lambda2): the quick crossing at a reversal is a steep unit, which a weight as large
  /// as cost (7)'s rounds off; negative = lambda2.
  double distill_lambda2 = -1.0;
  int distill_iterations = 400;  ///< L-BFGS iterations of the least-squares fit of the network
  /// Networks fitted to the optimal input from as many seeded starts; the one that fits it
  /// best (the least-squares objective) goes on to the fine-tuning. 1..16.
  int distill_starts = 3;
  int fine_tune_iterations = 500;  ///< cost (7) iterations after the fit (0 = none)
  /// The sharpened refit: where the fine-tuned network's predicted maximum on the reference's
  /// trajectory exceeds this many times model_error, the network and not the model limits the
  /// tracking (the fit's weight term rounds off the quick crossing at a reversal); stages 2
  /// and 3 run again, the fit with sharpen_lambda2 and the fine-tuning's weight term pulling
  /// toward that fit (lambda2 ||theta - theta_fit||^2) instead of toward zero, and the result
  /// is kept if the model predicts it tracks better. 0 = never.
  double sharpen_factor = 2.0;
  double sharpen_lambda2 = 1e-8;  ///< weight of ||Theta_C||^2 in the sharpened refit's fit
  /// Model unit: the model's error on data it was not fitted to (the experiment passes the
  /// chosen model's hold-out maximum); 0 = unknown, no sharpened refit. Set by the caller, not
  /// a job spec's field.
  double model_error = 0.0;
  bool whiten = true;  ///< fit and fine-tune the network on whitened preview windows (folded
                       ///< back into the paper's network on r_k .. r_k+N4 afterwards)
  double max_correction = 0.0;  ///< model unit (rad for an angle model); |u - r| bound of both
                                ///< stages and of the applied controller; 0 = the default below
  double max_rate = 0.0;        ///< model unit / s; bound of |d(u - r)/dt|; 0 = none
  double default_correction_factor = 1.0;  ///< without max_correction, |u - r| <= this x the
                                           ///< reference's peak |r|

  /// Every field in range (from Fields(), and washout < trajectory_duration); the status names
  /// the first that is not.
  Status Validate() const;
  /// The numeric fields (not the optimizer's) with their ranges, under the job spec's names.
  static const FieldTable<ControllerOptions>& Fields();
  /// The iteration count a training's progress runs up to (every stage and start in turn).
  int ProgressTotal() const {
    return training == ControllerTraining::kCost
               ? optimizer.max_iterations
               : (optimal_iterations + distill_iterations * distill_starts + fine_tune_iterations) +
                     (sharpen_factor > 0.0 && model_error > 0.0
                          ? distill_iterations * distill_starts + fine_tune_iterations
                          : 0);
  }
};

/// One training trajectory: a reference (scaled, at the model step) long enough for its preview.
struct ControllerTrajectory {
  std::vector<double> r;  ///< length + preview samples
  int length = 0;         ///< samples the rollout covers
  int washout = 0;        ///< first samples whose tracking error does not count
  double weight = 1.0;
};

/// The identified model a controller is trained through: the paper's RKNN (radians, its own
/// scaling) or a linear + neural model of measured records (in their unit). Either is run from
/// rest: the RKNN from a zero regression vector, the linear + neural model settled at the first
/// input (its linear part's past held at u_0, its correction's inputs zero).
using TrainingModel = std::variant<RknnModel, LinearNeuralModel, JointModel>;

/// One stage of a training, as the model predicts the reference's trajectory after it.
struct ControllerStage {
  std::string name;                  ///< "optimal_input", "distilled", "fine_tuned" or "cost"
  OptimizerReport report;            ///< how the stage's minimisation ended
  double predicted_max_error = 0.0;  ///< model unit, after the washout
  double predicted_rmse = 0.0;
  std::string start;  ///< where its optimiser started ("optimal_input": "zero" or "inverse, ...")
};

/// The model's response to an input sequence from rest, in the controller's scaled units
/// (signals divided by ControllerModel::angle_scale), and its reverse pass.
class TrainingRollout {
 public:
  virtual ~TrainingRollout() = default;
  /// yhat[0..n) for inputs u[0..n) (scaled units, model step); keeps what Backward needs.
  virtual void Forward(const double* u, int n, double* yhat) = 0;
  /// Given dL/dyhat[0..n) of the last Forward, writes dL/du[0..n) (exact).
  virtual void Backward(const double* dy, double* du) = 0;
  /// For `model` and a controller working at `angle_scale` (data unit, > 0).
  static std::unique_ptr<TrainingRollout> Create(const TrainingModel& model, double angle_scale);
};

/// Cost (7) through the model: weighted mean squared tracking error of the model output
/// + lambda2 ||theta||^2 + lambda3 mean (u_{k+1} - u_k)^2 + lambda_u mean (u_k - r_k)^2.
class ControllerObjective : public Objective {
 public:
  /// `shape` gives the controller's sizes and its angle_scale (the unit the trajectories of
  /// `set` are scaled by).
  ControllerObjective(const TrainingModel& model, const ControllerModel& shape,
                      std::vector<ControllerTrajectory> set, const ControllerOptions& options);
  int Dimension() const override { return shape_.Shape().ParameterCount(); }
  bool Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) override;
  /// Controller output u and model output yhat (scaled units) on trajectory i for parameters
  /// theta.
  void Predict(const Eigen::VectorXd& theta, size_t i, std::vector<double>& u,
               std::vector<double>& yhat);
  /// Model output (scaled units) on trajectory i with u = r, no controller.
  std::vector<double> PredictPassThrough(size_t i);
  /// From now on theta is the network on transform (s_k - offset) (see DistillObjective); the
  /// predictions fold it back first.
  void SetInputTransform(Eigen::MatrixXd transform, Eigen::VectorXd offset);
  /// From now on the weight term is lambda2 ||theta - anchor||^2 (empty: lambda2 ||theta||^2).
  void SetAnchor(Eigen::VectorXd anchor) { anchor_ = std::move(anchor); }

 private:
  ControllerModel shape_;
  Eigen::VectorXd anchor_;
  std::vector<ControllerTrajectory> set_;
  ControllerOptions o_;
  std::unique_ptr<TrainingRollout> roll_;
  double err_norm_ = 1.0, du_norm_ = 1.0;
  double max_out_ = 0.0;  // scaled bound of the correction (0 = none): clamped, gradient 0 there
  Eigen::MatrixXd transform_;  // empty: the raw preview window
  Eigen::VectorXd offset_;
  std::vector<Eigen::MatrixXd> windows_;  // each trajectory's (whitened) preview windows, or
                                          // empty: filled into S_ at each evaluation
  // Per-trajectory scratch.
  Eigen::MatrixXd S_, G_, DA_;
  std::vector<double> u_, yhat_, dy_, du_;
  std::vector<char> clamped_;
};

/// The whitening of the preview windows [washout, length - tail) of every trajectory: `offset`
/// their mean, `transform` D^-1/2 V^T of their covariance's eigen-decomposition, eigenvalues
/// floored at 1e-9 of the largest (inputs x inputs).
void WhiteningOf(const std::vector<ControllerTrajectory>& set, int preview, int tail,
                 Eigen::MatrixXd& transform, Eigen::VectorXd& offset);

/// Weights of a network on transform (s - offset) rewritten as the same network on s: W_h T,
/// b_h - W_h T offset (in place; `theta` in the MlpShape layout of `shape`).
void FoldInputTransform(const MlpShape& shape, const Eigen::MatrixXd& transform,
                        const Eigen::VectorXd& offset, Eigen::VectorXd& theta);

/// What a training produced.
struct ControllerResult {
  ControllerModel controller;
  OptimizerReport report;
  std::vector<double> r, u, yhat;        ///< the reference's training trajectory at the model step,
                                         ///< in the model's unit (rad for an RKNN)
  double dt = 0.0;                       ///< model step, s
  double trajectory_s = 0.0;             ///< s, the training trajectories' length (see
                                         ///< ControllerOptions::trajectory_periods)
  double predicted_max_error = 0.0;      ///< model-predicted tracking on it after the washout, in
                                         ///< the model's unit
  double predicted_rmse = 0.0;           ///< the same, RMS
  double predicted_max_error_deg = 0.0;  ///< predicted_max_error in degrees (radian models)
  double predicted_rmse_deg = 0.0;       ///< predicted_rmse in degrees (radian models)
  double passthrough_max_error = 0.0;    ///< the same window with u = r (no controller), model
                                         ///< unit: what the controller is to improve on
  double passthrough_rmse = 0.0;
  std::vector<ControllerStage> stages;  ///< each stage in the order run
  std::vector<double> optimal_u;        ///< kOptimalInput: the optimal input on the reference's
                                        ///< trajectory (model unit; empty otherwise)
  std::vector<double> optimal_yhat;     ///< the model's output on optimal_u (model unit)
};

/// The optimal correction through the model: variables d (every trajectory's L samples in
/// turn, scaled units), u = r + d; cost: the weighted mean of e^2 (1 + q e^2) after each washout
/// + smoothness x the mean squared step of d + a steep penalty on steps beyond `max_step`
/// (scaled units per sample; 0 = none).
class OptimalInputObjective : public Objective {
 public:
  OptimalInputObjective(const TrainingModel& model, double angle_scale,
                        std::vector<ControllerTrajectory> set, const ControllerOptions& options,
                        double max_step);
  int Dimension() const override { return total_; }
  bool Evaluate(const Eigen::VectorXd& d, double& f, Eigen::VectorXd& grad) override;
  /// Model output (scaled) on trajectory i with correction d (all trajectories' layout).
  std::vector<double> Predict(const Eigen::VectorXd& d, size_t i);
  /// Offset of trajectory i in the variables.
  int Offset(size_t i) const { return offsets_[i]; }

 private:
  std::vector<ControllerTrajectory> set_;
  ControllerOptions o_;
  std::unique_ptr<TrainingRollout> roll_;
  double max_step_;
  std::vector<int> offsets_;
  int total_ = 0;
  double err_norm_ = 1.0, du_norm_ = 1.0;
  std::vector<double> u_, yhat_, dy_, du_;
};

/// Least-squares fit of the network to target corrections: mean over the samples
/// [washout, length - tail) of every trajectory of w (c(s_k) - target_k)^2 + lambda2
/// ||theta||^2 (target: d for the residual form, r + d for the direct form; scaled units). The
/// washout (the start from rest) and the last `tail` samples (inputs no judged output follows)
/// hold corrections that no preview window explains.
/// `transform` / `offset` (may be empty: none): the network sees transform (s_k - offset)
/// instead of the preview window s_k (a whitening that conditions the fit; FoldInputTransform
/// turns the weights back into the paper's network on s_k).
class DistillObjective : public Objective {
 public:
  DistillObjective(const ControllerModel& shape, std::vector<ControllerTrajectory> set,
                   std::vector<std::vector<double>> targets, double lambda2, int tail,
                   Eigen::MatrixXd transform = {}, Eigen::VectorXd offset = {});
  int Dimension() const override { return shape_.Shape().ParameterCount(); }
  bool Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) override;

 private:
  ControllerModel shape_;
  std::vector<ControllerTrajectory> set_;
  std::vector<std::vector<double>> targets_;
  double lambda2_;
  int tail_;
  Eigen::MatrixXd transform_;
  Eigen::VectorXd offset_;
  double norm_ = 1.0;
  std::vector<Eigen::MatrixXd> windows_;  // as ControllerObjective's
  Eigen::MatrixXd S_, G_, DA_;
};

/// Trains a controller through `model` on the reference `r` (spacing dt, in the model's unit:
/// rad for an RKNN; held at its last value when shorter than needed) plus seeded random
/// trajectories. `unit_per_rad` converts options.random_amplitude_deg to the model's unit (1 for
/// rad, 180/pi for deg; 0 for a length unit, where only 0 = the reference's peak is accepted).
/// The controller's angle_scale is the RKNN's, or for a linear + neural model the reference's
/// peak |r| (its largest deviation from zero).
Result<ControllerResult> TrainController(const TrainingModel& model, const std::vector<double>& r,
                                         double dt, const ControllerOptions& options,
                                         const IterationCallback& on_iteration = {},
                                         double unit_per_rad = 1.0);

/// Initial controller parameters: hidden weights N(0, 1/inputs), output weights zero (residual
/// form: exactly u = r) or small (direct form).
Eigen::VectorXd InitControllerParameters(const ControllerModel& c, uint64_t seed);

}  // namespace jointlab::engine
