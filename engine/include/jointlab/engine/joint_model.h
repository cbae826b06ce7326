// A grey-box model of a closed-loop joint: the structure a control engineer writes down knowing
// that a geared joint has a servo drive, backlash and friction, with every coefficient fitted to
// the measured (u, y) by simulation error (not the plant's equations with its true parameters).
//
// In scaled units (angles divided by `angle_scale`, time by `time_scale`), state
// x = [p, v, (z), q, w]: the drive's output p (motor side, in arm units) and its rate v, an
// optional third drive state z (the speed loop's integral), the arm angle q and its rate w:
//
//   e = u - q                       servo error (the loop closes on the arm: secondary encoder)
//   g = p - q                       drive-arm gap
//   tau = k D(g; b, s) + c (v - w)  spring through a smooth dead zone of half-width b, smoothing
//                                   s, and a damper on the gap
//   dp = v
//   dv = a_vv v + a_vz z + a_ve e + a_vg g + a_vt tau
//   dz = a_zv v + a_zz z + a_ze e + a_zg g + a_zt tau              (3 drive states only)
//   dq = w
//   dw = tau - F tanh(w / eps) - r w                              Coulomb + viscous friction
//        [- (a sin(th) + b cos(th))]    optional gravity load, th the absolute arm angle in rad
//
// D(g) = s/2 (softplus((g - b)/s) - softplus((-g - b)/s)) is odd, ~0 inside the gap and g -/+ b
// outside. Every term is odd and depends on differences of angles only, so the model keeps the
// joint's sign symmetry and does not care where zero is. k, c, b, F, r are softplus of their raw
// parameters, s = 1e-4 + softplus, and eps = F h / 2.5 + 1e-6 + softplus: the friction's
// smoothing can never make the RK4 substep h (scaled) unstable, whatever F the fit finds.
// The input is held over each model step (zero-order hold), integrated by `substeps` RK4 steps;
// y_k = q at the start of step k, like the plant's sample.
#pragma once

#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/optimizer.h"
#include "jointlab/status.h"

namespace jointlab::engine {

/// A fitted (or initial) grey-box joint model. Immutable.
struct JointModel {
  int drive_states = 3;       ///< 2 (p, v) or 3 (p, v, z)
  double angle_scale = 0.01;  ///< data unit (rad for an angle); signals are divided by it inside
  double time_scale = 0.02;   ///< s; rates are per time_scale seconds inside
  double step = 2e-3;         ///< s; the model step (the data are resampled to it)
  int substeps = 2;           ///< RK4 steps per model step, 1..64
  /// A gravity load a sin(th) + b cos(th) on the arm, th = y * radians_per_unit the absolute
  /// angle (rad): the data's angle origin matters, unlike for every other term. A linear axis
  /// (radians_per_unit 0) gets a constant load b.
  bool gravity = false;
  double radians_per_unit = 1.0;  ///< rad per data unit (1 for rad; 0: a linear axis)
  /// Lost motion: the spring stiffens by k2 beyond a second, wider half-width b + b2 (the
  /// torque k D(g; b, s) + k2 D(g; b + b2, s)), the soft contact a geared joint has between its
  /// backlash and full contact.
  bool lost_motion = false;
  Eigen::VectorXd theta;  ///< ParameterCount(drive_states, gravity, lost_motion) raw parameters

  /// Raw parameters: 17 for 3 drive states, 11 for 2; 2 more with gravity (a, b), then 2 more
  /// with lost motion (raw k2, raw b2, last).
  static int ParameterCount(int drive_states, bool gravity = false, bool lost_motion = false);
  /// State size: drive_states + 2.
  int StateCount() const { return drive_states + 2; }
  /// First simulated sample: 2 (the initial state reads y at samples 0 and 1).
  static constexpr int Lead() { return 2; }
  /// The model step, s (as the other models name it).
  double Step() const { return step; }
  /// The RK4 substep in scaled time.
  double ScaledSubstep() const { return step / (substeps * time_scale); }
  /// Every field in range and theta of the right size and finite; the status names the field.
  Status Validate() const;
  /// yhat over a record at the model step (data unit; u, y of equal length >= 3), from the
  /// state p = q = y_0, v = w = (y_1 - y_0) / step, z = 0; yhat[k] = y[k] for k < Lead().
  std::vector<double> Simulate(const std::vector<double>& u, const std::vector<double>& y) const;
  /// yhat from rest at the first input (p = q = u_0, every rate 0), data unit.
  std::vector<double> SimulateFromRest(const std::vector<double>& u) const;
  /// The model inverted along a reference: the correction d = u - r (data unit, one per model
  /// step) under which the model's arm would follow `r` (data unit, at the model step, >= 3
  /// samples) exactly, in continuous time: the arm's torque from r's acceleration and friction,
  /// the gap giving it through the dead zone, the drive's motion, the servo error driving it.
  /// `eps_factor` (>= 1) widens the friction's smoothing for it (a sharp reversal asks a spike of
  /// the drive). Empty when the inverse does not exist (a drive state unstable along it).
  /// An approximation (differences on the model grid, the input held over each step): a start
  /// for the optimal input, not the optimum.
  std::vector<double> InverseCorrection(const std::vector<double>& r, double eps_factor) const;
  /// The same model with its friction smoothing eps and its gap smoothing widened `factor`
  /// (>= 1) times: a smoother problem for an input optimised through it (its gradient does not
  /// vanish where the arm sticks). Every other coefficient as fitted.
  JointModel Smoothed(double factor) const;
  /// The fitted coefficients under readable names, in physical units where they have one
  /// ("backlash_half_width" in the data unit, "coulomb" in data unit / s^2, "spring" in 1/s^2...).
  std::vector<std::pair<std::string, double>> Physical() const;
  /// The coefficients the right-hand side uses (scaled units), decoded from theta: a_vv, a_vz,
  /// a_ve, a_vg, a_vt, a_zv, a_zz, a_ze, a_zg, a_zt, k, c, b, s, F, r, eps (17 values; the
  /// 2-state model's a_vz and z row are 0), then with gravity a, b (19), then with lost motion
  /// k2, b2 (21; a, b 0 without gravity). An export writes these.
  std::vector<double> ScaledCoefficients() const;
  /// The gravity term's angle per scaled unit, rad (angle_scale x radians_per_unit).
  double GravityAngle() const { return angle_scale * radians_per_unit; }
  /// The raw parameters' names in layout order ("a_vv", ..., "raw_eps"[, "gravity_sin", ...]).
  static std::vector<std::string> ParameterNames(int drive_states, bool gravity = false,
                                                 bool lost_motion = false);
};

/// Forward and reverse pass of one rollout in scaled units (preallocated; no allocation per
/// step once reserved). The reverse pass is the exact discrete adjoint of the RK4 substeps.
class JointRollout {
 public:
  /// Without gravity.
  explicit JointRollout(int drive_states, int substeps, double scaled_substep);
  /// The shape of `shape` (drive states, substeps, step, gravity and its angle scale).
  explicit JointRollout(const JointModel& shape);
  /// The scaled angle added to q in the gravity term (a record measured from its first sample
  /// passes that sample here); 0 for absolute angles. No effect without gravity.
  void SetOffset(double scaled_offset) { offset_ = scaled_offset; }
  /// Rolls x_0 = x0 (StateCount values) over inputs u[0..n): yhat[k] = q_k. Keeps what Backward
  /// needs. `theta`: the raw parameters. Returns false if a state became non-finite.
  bool Forward(const double* theta, const double* x0, const double* u, int n, double* yhat);
  /// Given dL/dyhat[0..n) of the last Forward: adds dL/dtheta to grad (if not null), writes
  /// dL/dx0 into dx0 (if not null) and dL/du[0..n) into du (if not null).
  void Backward(const double* theta, const double* dy, double* grad, double* dx0, double* du);
  /// Derivative dx/dt (scaled) at state x and input u, for tests.
  void Derivative(const double* theta, const double* x, double u, double* dx) const;

 private:
  template <int kNd>
  bool ForwardImpl(const double* theta, const double* x0, const double* u, int n, double* yhat);
  template <int kNd>
  void BackwardImpl(const double* theta, const double* dy, double* grad, double* dx0, double* du);
  int nd_, nx_, m_;
  double h_;
  bool gravity_ = false;
  bool lost_motion_ = false;
  double g_angle_ = 0.0;
  double offset_ = 0.0;
  int n_ = 0;
  std::vector<double> stages_;  // per step, substep and stage: the stage state (nx)
  std::vector<double> keep_;    // per step, substep and stage: its dead zone and friction tanh
  std::vector<double> u_;
};

/// Whether a fit gives the spring lost motion (JointModel::lost_motion).
enum class JointLostMotion {
  kOff,   ///< the spring through one dead zone
  kOn,    ///< with lost motion
  kAuto,  ///< both fitted; the one that predicts the selection records better is kept (the
          ///< experiment: the one that predicts its hold-out better)
};

/// How a grey-box joint model is fitted (spec fields rknn.joint_*).
struct JointFitOptions {
  int drive_states = 3;         ///< 2 or 3
  int substeps = 0;             ///< RK4 steps per model step, 1..64; 0 = both 2 and 4 are
                                ///< fitted and the one that predicts the selection records
                                ///< better is kept (a finer step lets the friction be sharper,
                                ///< and which fits a joint better differs from joint to joint)
  int linear_iterations = 150;  ///< first stage: gap and friction held near zero, 0..100000
  int iterations = 800;         ///< the full fit, shared by the restarts, 1..100000
  int restarts = 6;             ///< (gap, friction) initialisations of the full fit, 1..16
                                ///< (with lost motion the first half of them)
  int restart_iterations = 60;  ///< each restart's iterations before the best continues
  /// A gravity load on the arm (see JointModel::gravity); spec field rknn.joint_gravity.
  bool gravity = false;
  /// Lost motion in the spring (JointModel::lost_motion); spec field rknn.joint_lost_motion
  /// ("off", "on", "auto"). With it the fit has half the restarts (see restarts).
  JointLostMotion lost_motion = JointLostMotion::kAuto;
  /// rad per data unit, for the gravity term: 1 for rad, pi/180 for deg, 0 for a linear axis
  /// (set from the data's unit, not a spec field).
  double radians_per_unit = 1.0;
  double emphasis = 30.0;        ///< quartic term as in IdentifyOptions::emphasis
  double emphasis_knee = 0.015;  ///< as a share of the angle scale
  /// Checks every field; the status names it.
  Status Validate() const;
  /// The numeric fields with their bounds, under the job spec's names (without "joint_").
  static const FieldTable<JointFitOptions>& Fields();
};

/// How a grey-box fit went.
struct JointFitReport {
  OptimizerReport linear;                 ///< the first stage
  std::vector<double> restart_objective;  ///< each restart's objective after its iterations
  int restart_kept = 0;                   ///< the restart the full fit continued
  OptimizerReport full;                   ///< the full fit (continued from the restart kept)
  double fitted_rmse = 0.0;               ///< data unit, on the fitted records
  double selection_rmse = 0.0;            ///< on the validation records (else the fitted ones)
  std::string statement;                  ///< in words
};

/// Model and report.
struct JointFitResult {
  JointModel model;
  JointFitReport report;
};

/// The RK4 substeps FitJointModel tries for these options: {substeps}, or {2, 4} for 0.
std::vector<int> JointSubstepCandidates(const JointFitOptions& options);

/// Fits the grey-box model to `fit` records together (each in the data unit, all of one spacing
/// dt; resampled to `step`), scaled by `angle_scale` (0: the largest |y| of the records) and
/// `time_scale`. `validation` records score the result, and choose between the substep
/// candidates and (lost_motion kAuto) between the spring without and with lost motion (the
/// latter fitted at the substeps kept without it; a failed fit with it leaves the other).
/// `on_iteration` sees 0..(linear + full iterations) per substep candidate; returning false
/// stops (the reports say cancelled).
Result<JointFitResult> FitJointModel(const std::vector<MeasuredRecord>& fit,
                                     const std::vector<MeasuredRecord>& validation, double step,
                                     double time_scale, double angle_scale,
                                     const JointFitOptions& options,
                                     const IterationCallback& on_iteration = {});

/// Simulation-error objective of the grey-box model over records in scaled units at the model
/// step, each from its measured initial state; mean of e^2 (1 + q e^2) over samples >= Lead().
/// `mask` (may be empty): raw parameters whose gradient is zeroed (held fixed). `offsets` (may
/// be empty): each record's scaled angle origin, for the gravity term (JointRollout::SetOffset).
class JointFitObjective : public Objective {
 public:
  JointFitObjective(const JointModel& shape, std::vector<std::vector<double>> u,
                    std::vector<std::vector<double>> y, double emphasis, double knee,
                    std::vector<bool> mask = {}, std::vector<double> offsets = {});
  int Dimension() const override {
    return JointModel::ParameterCount(shape_.drive_states, shape_.gravity, shape_.lost_motion);
  }
  bool Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) override;

 private:
  JointModel shape_;
  std::vector<std::vector<double>> u_, y_;
  double q_;
  std::vector<bool> mask_;
  std::vector<double> offsets_;
  JointRollout roll_;
  std::vector<double> yhat_, dy_;
  double inv_terms_ = 1.0;
};

/// The scaled initial state of a record: p = q = y0, v = w = slope (both already scaled).
std::vector<double> JointInitialState(int drive_states, double y0, double slope);

}  // namespace jointlab::engine
