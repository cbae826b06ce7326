#include "jointlab/engine/plant.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "jointlab/engine/rk4.h"

namespace jointlab::engine {
namespace {

bool Finite(double v) {
  return std::isfinite(v);
}

inline double Sign(double v) {
  return (v > 0.0) - (v < 0.0);
}

inline double StiffnessInline(const PlantParams& p, double dphi) {
  const double a = std::fabs(dphi);
  if (a <= p.phi_B) return 0.0;
  const double s = Sign(dphi);
  if (p.stiffness == StiffnessModel::kContinuous) {
    if (a <= p.phi_LM) return s * p.c_LM * (a - p.phi_B);
    return s * (p.tau_E0 + p.c_G * (a - p.phi_LM));
  }
  if (a <= p.phi_LM) return p.c_LM * dphi - p.c_LM * 0.5 * p.phi_B * s;
  return p.c_G * dphi + p.tau_E0 * s;
}

inline double FrictionInline(const PlantParams& p, double w_A) {
  if (w_A == 0.0) return 0.0;
  return p.R_G * w_A + p.tau_C0 * Sign(w_A);
}

// Coefficients of the derivative with the divisions folded in, so that the inner loop only
// multiplies and adds. DerivativeFast is THE derivative: Simulate, AdvancePeriod and the public
// Derivative all run it (eqs. (8)-(13); plant_test checks it against them term by term).
struct Coeffs {
  double inv_u_G, p1_jm, i1_jm, e_jm, inv_J_A, r_ja, c_ja;
  explicit Coeffs(const PlantParams& p)
      : inv_u_G(1.0 / p.u_G),
        p1_jm(p.P_1 / p.J_M),
        i1_jm(p.I_1 / p.J_M),
        e_jm(1.0 / (p.u_G * p.J_M)),
        inv_J_A(1.0 / p.J_A),
        r_ja(p.R_G / p.J_A),
        c_ja(p.tau_C0 / p.J_A) {}
};

inline PlantState DerivativeFast(const PlantParams& p, const Coeffs& c, const PlantState& x,
                                 double phi_R, double tau_L) {
  const double e = p.P_2 * (phi_R - x.phi_A) - x.w_M;
  const double tau_E = StiffnessInline(p, x.phi_M * c.inv_u_G - x.phi_A);
  const double fr = x.w_A == 0.0 ? 0.0 : c.r_ja * x.w_A + c.c_ja * Sign(x.w_A);
  return {x.w_M, c.p1_jm * e + c.i1_jm * x.z - c.e_jm * tau_E, x.w_A,
          (tau_E - tau_L) * c.inv_J_A - fr, e};
}

inline double LoadAt(const HeldSignal& load, double t) {
  const double idx = std::floor(t / load.dt + 1e-9);
  if (idx <= 0.0) return load.values.front();
  const size_t i = static_cast<size_t>(idx);
  return i < load.values.size() ? load.values[i] : load.values.back();
}

}  // namespace

const FieldTable<PlantParams>& PlantParams::Fields() {
  using P = PlantParams;
  static const FieldTable<P> kTable = {{{"J_M", &P::J_M, Range::Positive(), "kg m^2"},
                                        {"J_A", &P::J_A, Range::Positive(), "kg m^2"},
                                        {"u_G", &P::u_G, Range::Positive()},
                                        {"phi_B", &P::phi_B, Range::NonNegative(), "rad"},
                                        {"phi_LM", &P::phi_LM, Range::NonNegative(), "rad"},
                                        {"tau_E0", &P::tau_E0, Range::NonNegative(), "Nm"},
                                        {"c_LM", &P::c_LM, Range::Positive(), "Nm/rad"},
                                        {"c_G", &P::c_G, Range::Positive(), "Nm/rad"},
                                        {"tau_C0", &P::tau_C0, Range::NonNegative(), "Nm"},
                                        {"R_G", &P::R_G, Range::NonNegative(), "Nm s/rad"},
                                        {"P_1", &P::P_1, Range::Positive(), "Nm s/rad"},
                                        {"I_1", &P::I_1, Range::NonNegative(), "Nm s^2/rad"},
                                        {"P_2", &P::P_2, Range::Positive(), "1/s"}},
                                       {}};
  return kTable;
}

Status PlantParams::Validate() const {
  JL_RETURN_IF_ERROR(Fields().Check(*this));
  if (phi_LM < phi_B) return Status::Invalid("phi_LM", "must be >= phi_B");
  return Status::Ok();
}

const FieldTable<PlantOptions>& PlantOptions::Fields() {
  using O = PlantOptions;
  static const FieldTable<O> kTable = {
      {{"internal_step", &O::internal_step, Range::Positive(), "seconds"},
       {"control_period", &O::control_period, {0.0, 1.0, true}, "seconds"}},
      {}};
  return kTable;
}

Status PlantOptions::Validate() const {
  JL_RETURN_IF_ERROR(Fields().Check(*this));
  if (control_period < internal_step)
    return Status::Invalid("control_period", "must be >= internal_step");
  const double ratio = control_period / internal_step;
  if (std::fabs(ratio - std::round(ratio)) > 1e-6 * ratio)
    return Status::Invalid("control_period", "must be a whole multiple of internal_step (ratio " +
                                                 std::to_string(ratio) + ")");
  if (ratio > 1e7)
    return Status::Invalid("internal_step", "too small: more than 1e7 steps per period");
  return Status::Ok();
}

int PlantOptions::StepsPerPeriod() const {
  return static_cast<int>(std::lround(control_period / internal_step));
}

Status HeldSignal::Validate() const {
  if (!Finite(dt) || dt <= 0.0) return Status::Invalid("dt", "must be > 0 (seconds)");
  if (values.empty()) return Status::Invalid("values", "must hold at least one sample");
  for (size_t i = 0; i < values.size(); ++i)
    if (!Finite(values[i]))
      return Status::Invalid("values[" + std::to_string(i) + "]", "must be a finite number");
  return Status::Ok();
}

double StiffnessTorque(const PlantParams& p, double dphi) {
  return StiffnessInline(p, dphi);
}
double FrictionTorque(const PlantParams& p, double w_A) {
  return FrictionInline(p, w_A);
}
double MotorTorque(const PlantParams& p, const PlantState& x, double phi_R) {
  return p.P_1 * (p.P_2 * (phi_R - x.phi_A) - x.w_M) + p.I_1 * x.z;
}
PlantState Derivative(const PlantParams& p, const PlantState& x, double phi_R, double tau_L) {
  return DerivativeFast(p, Coeffs(p), x, phi_R, tau_L);
}

Result<Plant> Plant::Create(const PlantParams& params, const PlantOptions& options) {
  JL_RETURN_IF_ERROR(params.Validate());
  JL_RETURN_IF_ERROR(options.Validate());
  Plant plant(params, options);
  plant.steps_per_period_ = options.StepsPerPeriod();
  return plant;
}

PlantState Plant::AdvancePeriod(const PlantState& x0, double phi_R, const HeldSignal* load,
                                double t0) const {
  const PlantParams& p = params_;
  const Coeffs c(p);
  const double h = options_.internal_step;
  PlantState x = x0;
  if (load == nullptr) {
    const auto f = [&p, &c, phi_R](const PlantState& s) {
      return DerivativeFast(p, c, s, phi_R, 0.0);
    };
    for (int i = 0; i < steps_per_period_; ++i) x = Rk4Step(f, x, h);
  } else {
    for (int i = 0; i < steps_per_period_; ++i) {
      const double tau_L = LoadAt(*load, t0 + i * h);
      const auto f = [&p, &c, phi_R, tau_L](const PlantState& s) {
        return DerivativeFast(p, c, s, phi_R, tau_L);
      };
      x = Rk4Step(f, x, h);
    }
  }
  return x;
}

PlantRun Plant::Simulate(const std::vector<double>& u, const HeldSignal* load, const PlantState& x0,
                         const PeriodCallback& on_progress) const {
  PlantRun run;
  run.dt = options_.control_period;
  const size_t n = u.size();
  run.u = u;
  run.phi_A.resize(n);
  run.phi_M.resize(n);
  run.w_M.resize(n);
  run.w_A.resize(n);
  run.tau_M.resize(n);
  PlantState x = x0;
  // Internal RK4 steps between two progress calls: a few ms of work.
  const size_t every =
      std::max<size_t>(1, 65536 / static_cast<size_t>(std::max(1, steps_per_period_)));
  for (size_t k = 0; k < n; ++k) {
    if (on_progress && k % every == 0 && !on_progress(k, n)) {
      for (std::vector<double>* v :
           {&run.u, &run.phi_A, &run.phi_M, &run.w_M, &run.w_A, &run.tau_M})
        v->resize(k);
      run.cancelled = true;
      break;
    }
    run.phi_A[k] = x.phi_A;
    run.phi_M[k] = x.phi_M;
    run.w_M[k] = x.w_M;
    run.w_A[k] = x.w_A;
    run.tau_M[k] = MotorTorque(params_, x, u[k]);
    x = AdvancePeriod(x, u[k], load, static_cast<double>(k) * run.dt);
  }
  run.final_state = x;
  return run;
}

}  // namespace jointlab::engine
