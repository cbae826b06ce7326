// The closed-loop robot joint of the paper (section 5, eqs. 8-13): a two-mass oscillator with
// backlash, lost motion and nonlinear stiffness, Coulomb and viscous gearbox friction, and a
// P-PI cascade controller. SI units throughout (rad, rad/s, Nm, s).
#pragma once

#include <atomic>
#include <functional>
#include <vector>

#include "jointlab/field_range.h"
#include "jointlab/status.h"

namespace jointlab::engine {

/// Which reading of the stiffness equation (11) to use (paper-scenario.md section 1).
enum class StiffnessModel {
  kContinuous,  ///< default: branches meet; tau_E0 + c_G*(|dphi|-phi_LM) beyond phi_LM
  kPrinted,     ///< eq. (11) exactly as printed (discontinuous at |dphi| = phi_LM)
};

/// Table 1 of the paper, under the symbols' names. Defaults are the printed values.
struct PlantParams {
  double J_M = 0.0145;      ///< motor inertia, kg m^2
  double J_A = 1092.0;      ///< arm inertia, kg m^2
  double u_G = 203.52;      ///< gearbox ratio, 1
  double phi_B = 0.15e-3;   ///< backlash angle, rad
  double phi_LM = 0.29e-3;  ///< lost-motion angle, rad
  double tau_E0 = 210.0;    ///< offset torque, Nm
  double c_LM = 1.44e6;     ///< lost-motion stiffness, Nm/rad
  double c_G = 8.94e6;      ///< linear (full-contact) stiffness, Nm/rad
  double tau_C0 = 500.0;    ///< Coulomb friction, Nm
  double R_G = 764.0;       ///< viscous friction, Nm s/rad
  double P_1 = 2.0;         ///< proportional speed gain, Nm s/rad
  double I_1 = 16.0;        ///< integral speed gain, Nm s^2/rad (per second of integral)
  double P_2 = 8192.0;      ///< proportional position gain, 1/s
  StiffnessModel stiffness = StiffnessModel::kContinuous;

  /// Checks every field; the status names the field by its symbol ("J_A").
  Status Validate() const;
  /// Every real field with its range, in Table 1's order (Validate(), the job spec parser and
  /// the OpenAPI document read it).
  static const FieldTable<PlantParams>& Fields();
};

/// Integration settings.
struct PlantOptions {
  double internal_step = 1e-5;  ///< RK4 step, s
  double control_period =
      1e-3;  ///< zero-order-hold and logging period, s; a whole multiple of the step

  /// Checks both fields and that the period is a whole multiple of the step.
  Status Validate() const;
  /// Both fields with their ranges (the period's multiple-of-step rule is Validate()'s alone).
  static const FieldTable<PlantOptions>& Fields();
  /// Internal steps per control period (valid options only).
  int StepsPerPeriod() const;
};

/// The five states of the closed loop: motor angle (rad) and speed (rad/s), arm angle (rad) and
/// speed (rad/s), and the integral z of the speed-loop error (rad).
struct PlantState {
  double phi_M = 0.0;
  double w_M = 0.0;
  double phi_A = 0.0;
  double w_A = 0.0;
  double z = 0.0;
};

/// Element-wise sum of two states (for the RK4 step).
inline PlantState operator+(const PlantState& a, const PlantState& b) {
  return {a.phi_M + b.phi_M, a.w_M + b.w_M, a.phi_A + b.phi_A, a.w_A + b.w_A, a.z + b.z};
}
/// A state scaled by s (for the RK4 step).
inline PlantState operator*(double s, const PlantState& a) {
  return {s * a.phi_M, s * a.w_M, s * a.phi_A, s * a.w_A, s * a.z};
}

/// A uniformly sampled signal: value k holds over [k*dt, (k+1)*dt); the last value holds on.
struct HeldSignal {
  double dt = 1e-3;            ///< sample spacing, s
  std::vector<double> values;  ///< samples, in the signal's SI unit

  /// dt positive and finite, at least one value, all values finite. `name` prefixes the field.
  Status Validate() const;
};

/// Everything logged from a run: sample k is at t_k = k * control_period; u_k is held over
/// [t_k, t_k+1), the states are taken at t_k (before the period's integration).
struct PlantRun {
  double dt = 1e-3;           ///< control period, s
  std::vector<double> u;      ///< input phi_R held over each period, rad
  std::vector<double> phi_A;  ///< arm angle y_k, rad
  std::vector<double> phi_M;  ///< motor angle, rad
  std::vector<double> w_M;    ///< motor speed, rad/s
  std::vector<double> w_A;    ///< arm speed, rad/s
  std::vector<double> tau_M;  ///< motor torque at t_k, Nm
  PlantState final_state;     ///< state at t_n, after the last period
  bool cancelled = false;     ///< stopped early on request; the vectors hold what was run
  size_t size() const { return u.size(); }
};

/// Elastic gearbox torque tau_E(dphi) of eq. (11), Nm, for torsion dphi (rad).
double StiffnessTorque(const PlantParams& p, double dphi);
/// Gearbox friction tau_F(w_A) of eq. (12), Nm, for arm speed w_A (rad/s).
double FrictionTorque(const PlantParams& p, double w_A);
/// Motor torque of the cascade controller (13), Nm, for reference phi_R (rad) in state x.
double MotorTorque(const PlantParams& p, const PlantState& x, double phi_R);
/// Time derivative of the state, eqs. (8)-(13), for held reference phi_R (rad), load tau_L (Nm):
/// the very function Simulate and AdvancePeriod integrate.
PlantState Derivative(const PlantParams& p, const PlantState& x, double phi_R, double tau_L);

/// The closed-loop joint. Immutable: the state lives outside it.
/// Progress of a plant run: (periods done, periods in all); return false to stop it.
using PeriodCallback = std::function<bool(size_t done, size_t total)>;

class Plant {
 public:
  /// A plant with validated parameters and options.
  static Result<Plant> Create(const PlantParams& params, const PlantOptions& options);

  const PlantParams& params() const { return params_; }
  const PlantOptions& options() const { return options_; }

  /// Advances `x` over one control period with phi_R held; `load` (may be null) gives tau_L
  /// by time, looked up at the start of each internal step. `t0` is the period's start time, s.
  PlantState AdvancePeriod(const PlantState& x, double phi_R, const HeldSignal* load,
                           double t0) const;

  /// Runs the plant on the inputs `u` (rad, one per control period) from `x0` (default: at
  /// rest). `load` (optional) is the load torque tau_L in Nm. Returns u.size() samples, or
  /// fewer with `cancelled` set when `on_progress` (optional) returns false: it is called with
  /// (periods done, u.size()) before the first period and then about every 65 536 internal
  /// steps (a few ms of work; at every period when a period is longer than that).
  PlantRun Simulate(const std::vector<double>& u, const HeldSignal* load = nullptr,
                    const PlantState& x0 = PlantState{},
                    const PeriodCallback& on_progress = {}) const;

 private:
  Plant(const PlantParams& p, const PlantOptions& o) : params_(p), options_(o) {}
  PlantParams params_;
  PlantOptions options_;
  int steps_per_period_ = 1;
};

}  // namespace jointlab::engine
