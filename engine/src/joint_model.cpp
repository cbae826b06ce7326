#include "jointlab/engine/joint_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>

#include "joint_terms.h"
#include "jointlab/check.h"
#include "jointlab/engine/metrics.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {

using namespace joint_terms;  // NOLINT: the model's coefficient layout

namespace {
// The smooth dead zone and its partial derivatives.
struct DeadZone {
  double D, dg, db, ds;
};
// Softplus(x) and Sigmoid(x) from one exp: the softplus is the same double as Softplus's, the
// sigmoid t / (1 + t) within an ulp or two of Sigmoid's 1 / (1 + exp(-x)).
inline void SoftplusSigmoid(double x, double& sp, double& sg) {
  if (x > 30.0) {
    sp = x;
    sg = Sigmoid(x);
    return;
  }
  if (x < -37.0) {
    sp = x < -745.2 ? 0.0 : std::exp(x);
    sg = sp;  // 1 / (1 + exp(-x)) rounds to exp(x) here
    return;
  }
  const double t = std::exp(x);
  sp = std::log1p(t);
  sg = t / (1.0 + t);
}
inline DeadZone Dz(double g, double b, double s) {
  const double a1 = (g - b) / s, a2 = (-g - b) / s;
  double L1, L2, s1, s2;
  SoftplusSigmoid(a1, L1, s1);
  SoftplusSigmoid(a2, L2, s2);
  return {0.5 * s * (L1 - L2), 0.5 * (s1 + s2), 0.5 * (s2 - s1),
          0.5 * (L1 - L2 - a1 * s1 + a2 * s2)};
}

// dx = f(x, u) for nd drive states (x: p, v, [z], q, w).
inline void Rhs(int nd, const Coefs& c, const double* x, double u, double* dx) {
  const double* a = c.a;
  const int Q = nd, W = nd + 1;
  const double p = x[0], v = x[1], z = nd == 3 ? x[2] : 0.0, q = x[Q], w = x[W];
  const double e = u - q, g = p - q;
  const DeadZone dz = Dz(g, a[kB], a[kS]);
  double tau = a[kK] * dz.D + a[kC] * (v - w);
  if (c.lost_motion) tau += a[kK2] * Dz(g, a[kB] + a[kB2], a[kS]).D;
  dx[0] = v;
  dx[1] = a[kVv] * v + a[kVz] * z + a[kVe] * e + a[kVg] * g + a[kVt] * tau;
  if (nd == 3) dx[2] = a[kZv] * v + a[kZz] * z + a[kZe] * e + a[kZg] * g + a[kZt] * tau;
  dx[Q] = w;
  dx[W] = tau - a[kF] * std::tanh(w / a[kEps]) - a[kR] * w;
  if (c.gravity) {
    const double th = (q + c.g_offset) * c.g_angle;
    dx[W] -= a[kGs] * std::sin(th) + a[kGc] * std::cos(th);
  }
}

// What a stage's reverse pass needs of its transcendental functions, kept by the forward pass
// (the very values the reverse pass would compute again from the stage's state): the dead
// zone's D, dD/dg, dD/db, dD/ds, the friction's tanh(w / eps), then the lost motion's dead
// zone's four (with lost_motion only).
constexpr int kKeep = 9;

// Rhs, keeping the stage's dead zone and friction tanh in keep[0..kKeep).
template <int nd>
inline void RhsKeep(const Coefs& c, const double* x, double u, double* dx, double* keep) {
  const double* a = c.a;
  const int Q = nd, W = nd + 1;
  const double p = x[0], v = x[1], z = nd == 3 ? x[2] : 0.0, q = x[Q], w = x[W];
  const double e = u - q, g = p - q;
  const DeadZone dz = Dz(g, a[kB], a[kS]);
  keep[0] = dz.D;
  keep[1] = dz.dg;
  keep[2] = dz.db;
  keep[3] = dz.ds;
  double tau = a[kK] * dz.D + a[kC] * (v - w);
  if (c.lost_motion) {
    const DeadZone d2 = Dz(g, a[kB] + a[kB2], a[kS]);
    keep[5] = d2.D;
    keep[6] = d2.dg;
    keep[7] = d2.db;
    keep[8] = d2.ds;
    tau += a[kK2] * d2.D;
  }
  dx[0] = v;
  dx[1] = a[kVv] * v + a[kVz] * z + a[kVe] * e + a[kVg] * g + a[kVt] * tau;
  if (nd == 3) dx[2] = a[kZv] * v + a[kZz] * z + a[kZe] * e + a[kZg] * g + a[kZt] * tau;
  dx[Q] = w;
  keep[4] = std::tanh(w / a[kEps]);
  dx[W] = tau - a[kF] * keep[4] - a[kR] * w;
  if (c.gravity) {
    const double th = (q + c.g_offset) * c.g_angle;
    dx[W] -= a[kGs] * std::sin(th) + a[kGc] * std::cos(th);
  }
}

// Vector-Jacobian product: given cb = dL/d(dx), adds dL/dx to xb, returns dL/du, adds dL/d(phys
// coefficient) to pb. `kept`: the stage's values from RhsKeep (null: computed here).
template <int nd>
inline double RhsVjp(const Coefs& c, const double* x, double u, const double* cb, double* xb,
                     double* pb, const double* kept) {
  const double* a = c.a;
  const int Q = nd, W = nd + 1;
  const double p = x[0], v = x[1], z = nd == 3 ? x[2] : 0.0, q = x[Q], w = x[W];
  const double e = u - q, g = p - q;
  const DeadZone dz = kept ? DeadZone{kept[0], kept[1], kept[2], kept[3]} : Dz(g, a[kB], a[kS]);
  DeadZone d2{0.0, 0.0, 0.0, 0.0};
  if (c.lost_motion)
    d2 = kept ? DeadZone{kept[5], kept[6], kept[7], kept[8]} : Dz(g, a[kB] + a[kB2], a[kS]);
  const double tau = a[kK] * dz.D + a[kC] * (v - w) + (c.lost_motion ? a[kK2] * d2.D : 0.0);
  double vb = cb[0], zb = 0.0, eb = 0.0, gb = 0.0, taub = 0.0, wb = cb[Q];
  // The drive rows: d(row) = a[base + 0..4] . (v, z, e, g, tau), base kVv (dv) and kZv (dz).
  const double terms[5] = {v, z, e, g, tau};
  auto drive_row = [&](int base, double cr) {
    vb += cr * a[base];
    zb += cr * a[base + 1];
    eb += cr * a[base + 2];
    gb += cr * a[base + 3];
    taub += cr * a[base + 4];
    for (int i = 0; i < 5; ++i) pb[base + i] += cr * terms[i];
  };
  drive_row(kVv, cb[1]);
  if (nd == 3) drive_row(kZv, cb[2]);
  // dw row
  const double cw = cb[W];
  taub += cw;
  const double th = kept ? kept[4] : std::tanh(w / a[kEps]);
  const double sech2 = 1.0 - th * th;
  wb += -cw * (a[kF] * sech2 / a[kEps] + a[kR]);
  pb[kF] += -cw * th;
  pb[kEps] += cw * a[kF] * sech2 * w / (a[kEps] * a[kEps]);
  pb[kR] += -cw * w;
  double qb = 0.0;
  if (c.gravity) {
    const double ang = (q + c.g_offset) * c.g_angle;
    const double sn = std::sin(ang), cs = std::cos(ang);
    pb[kGs] += -cw * sn;
    pb[kGc] += -cw * cs;
    qb += -cw * (a[kGs] * cs - a[kGc] * sn) * c.g_angle;
  }
  // tau
  pb[kK] += taub * dz.D;
  pb[kC] += taub * (v - w);
  vb += taub * a[kC];
  wb -= taub * a[kC];
  const double Db = taub * a[kK];
  gb += Db * dz.dg;
  pb[kB] += Db * dz.db;
  pb[kS] += Db * dz.ds;
  if (c.lost_motion) {
    const double D2b = taub * a[kK2];
    pb[kK2] += taub * d2.D;
    gb += D2b * d2.dg;
    pb[kB] += D2b * d2.db;
    pb[kB2] += D2b * d2.db;
    pb[kS] += D2b * d2.ds;
  }
  // e, g
  xb[0] += gb;
  xb[1] += vb;
  if (nd == 3) xb[2] += zb;
  xb[Q] += -eb - gb + qb;
  xb[W] += wb;
  return eb;
}

// Physical-coefficient gradient to raw-parameter gradient (adds to grad).
void ChainToRaw(const Layout& L, const Coefs& c, const double* pb, double h, double* grad) {
  for (int p = 0; p < kPhys; ++p) {
    if (L.raw[p] < 0) continue;
    double g = pb[p];
    if (p == kF) g += pb[kEps] * kEpsPerFh * h;  // eps follows F
    grad[L.raw[p]] += g * c.d[p];
  }
}

}  // namespace

int JointModel::ParameterCount(int drive_states, bool gravity, bool lost_motion) {
  return Layout(drive_states, gravity, lost_motion).count;
}

std::vector<std::string> JointModel::ParameterNames(int nd, bool gravity, bool lost_motion) {
  static const char* kNames[kPhys] = {
      "a_vv",        "a_vz",           "a_ve",           "a_vg",        "a_vt",       "a_zv",
      "a_zz",        "a_ze",           "a_zg",           "a_zt",        "raw_spring", "raw_damper",
      "raw_gap",     "raw_smoothing",  "raw_coulomb",    "raw_viscous", "raw_eps",    "gravity_sin",
      "gravity_cos", "raw_stiffening", "raw_lost_motion"};
  const Layout L(nd, gravity, lost_motion);
  std::vector<std::string> out(static_cast<size_t>(L.count));
  for (int p = 0; p < kPhys; ++p)
    if (L.raw[p] >= 0) out[static_cast<size_t>(L.raw[p])] = kNames[p];
  return out;
}

Status JointModel::Validate() const {
  if (drive_states != 2 && drive_states != 3)
    return Status::Invalid("drive_states", "must be 2 or 3");
  if (!(angle_scale > 0) || !std::isfinite(angle_scale))
    return Status::Invalid("angle_scale", "must be finite and > 0");
  if (!(time_scale > 0) || !std::isfinite(time_scale))
    return Status::Invalid("time_scale", "must be finite and > 0");
  if (!(step > 0) || !std::isfinite(step)) return Status::Invalid("step", "must be finite and > 0");
  if (substeps < 1 || substeps > 64) return Status::Invalid("substeps", "must be in 1..64");
  if (!std::isfinite(radians_per_unit) || radians_per_unit < 0)
    return Status::Invalid("radians_per_unit", "must be finite and >= 0");
  if (theta.size() != ParameterCount(drive_states, gravity, lost_motion))
    return Status::Invalid(
        "theta", "has " + std::to_string(theta.size()) + " values; " +
                     std::to_string(drive_states) + " drive states" +
                     (gravity ? " with gravity" : "") + (lost_motion ? " with lost motion" : "") +
                     " need " + std::to_string(ParameterCount(drive_states, gravity, lost_motion)));
  for (Eigen::Index i = 0; i < theta.size(); ++i)
    if (!std::isfinite(theta[i])) return Status::Invalid("theta", "must be finite numbers");
  return Status::Ok();
}

std::vector<double> JointInitialState(int nd, double y0, double slope) {
  std::vector<double> x(static_cast<size_t>(nd + 2), 0.0);
  x[0] = y0;
  x[1] = slope;
  x[static_cast<size_t>(nd)] = y0;
  x[static_cast<size_t>(nd + 1)] = slope;
  return x;
}

std::vector<double> JointModel::Simulate(const std::vector<double>& u,
                                         const std::vector<double>& y) const {
  JL_DEMAND(u.size() == y.size() && u.size() >= 3, "a record of 3 samples or more");
  const double inv = 1.0 / angle_scale;
  const double slope = (y[1] - y[0]) * inv * time_scale / step;
  const std::vector<double> x0 = JointInitialState(drive_states, y[0] * inv, slope);
  std::vector<double> us(u.size()), yh(u.size());
  for (size_t k = 0; k < u.size(); ++k) us[k] = u[k] * inv;
  JointRollout roll(*this);
  roll.Forward(theta.data(), x0.data(), us.data(), static_cast<int>(us.size()), yh.data());
  for (double& v : yh) v *= angle_scale;
  yh[0] = y[0];
  yh[1] = y[1];
  return yh;
}

std::vector<double> JointModel::SimulateFromRest(const std::vector<double>& u) const {
  if (u.empty()) return {};
  const double inv = 1.0 / angle_scale;
  const std::vector<double> x0 = JointInitialState(drive_states, u[0] * inv, 0.0);
  std::vector<double> us(u.size()), yh(u.size());
  for (size_t k = 0; k < u.size(); ++k) us[k] = u[k] * inv;
  JointRollout roll(*this);
  roll.Forward(theta.data(), x0.data(), us.data(), static_cast<int>(us.size()), yh.data());
  for (double& v : yh) v *= angle_scale;
  return yh;
}

std::vector<double> JointModel::ScaledCoefficients() const {
  const Coefs c = Decode(Layout(drive_states, gravity, lost_motion), theta.data(), ScaledSubstep());
  return std::vector<double>(c.a, c.a + (lost_motion ? kPhys
                                         : gravity   ? kPhysNoLostMotion
                                                     : kPhysNoGravity));
}

std::vector<double> JointModel::InverseCorrection(const std::vector<double>& r,
                                                  double eps_factor) const {
  const int n = static_cast<int>(r.size());
  if (n < 3 || !(eps_factor >= 1.0)) return {};
  const Coefs c = Decode(Layout(drive_states, gravity, lost_motion), theta.data(), ScaledSubstep());
  const double* a = c.a;
  if (!(std::fabs(a[kVe]) > 0.0)) return {};
  const double H = step / time_scale, inv = 1.0 / angle_scale, g_angle = GravityAngle();
  const double eps = a[kEps] * eps_factor;
  // Central differences on the model grid (one-sided at the ends).
  auto rate = [&](const std::vector<double>& x, int k) {
    const int lo = std::max(k - 1, 0), hi = std::min(k + 1, n - 1);
    return (x[static_cast<size_t>(hi)] - x[static_cast<size_t>(lo)]) / (H * (hi - lo));
  };
  std::vector<double> q(static_cast<size_t>(n)), w(q.size()), dw(q.size()), g(q.size()),
      p(q.size()), v(q.size()), dv(q.size());
  for (int k = 0; k < n; ++k) q[static_cast<size_t>(k)] = r[static_cast<size_t>(k)] * inv;
  for (int k = 0; k < n; ++k) w[static_cast<size_t>(k)] = rate(q, k);
  for (int k = 0; k < n; ++k) dw[static_cast<size_t>(k)] = rate(w, k);
  // The arm: the spring torque that moves it along q, then the gap that gives that torque,
  // c g' + k D(g) = tau (implicit Euler; algebraic for c = 0), by Newton on the monotone D.
  double g_prev = 0.0;
  for (int k = 0; k < n; ++k) {
    const size_t i = static_cast<size_t>(k);
    double tau = dw[i] + a[kF] * std::tanh(w[i] / eps) + a[kR] * w[i];
    if (c.gravity) {
      const double th = q[i] * g_angle;
      tau += a[kGs] * std::sin(th) + a[kGc] * std::cos(th);
    }
    const double cd = k > 0 ? a[kC] / H : 0.0;
    double x = g_prev;
    for (int it = 0; it < 60; ++it) {
      const DeadZone dz = Dz(x, a[kB], a[kS]);
      double spring = a[kK] * dz.D, slope = a[kK] * dz.dg;
      if (c.lost_motion) {
        const DeadZone d2 = Dz(x, a[kB] + a[kB2], a[kS]);
        spring += a[kK2] * d2.D;
        slope += a[kK2] * d2.dg;
      }
      const double f = cd * (x - g_prev) + spring - tau;
      const double step_x = f / (cd + slope + 1e-300);
      x -= step_x;
      if (std::fabs(step_x) <= 1e-13 * (1.0 + std::fabs(x))) break;
    }
    g[i] = x;
    g_prev = x;
    p[i] = q[i] + x;
  }
  for (int k = 0; k < n; ++k) v[static_cast<size_t>(k)] = rate(p, k);
  for (int k = 0; k < n; ++k) dv[static_cast<size_t>(k)] = rate(v, k);
  // The drive: the servo error e = u - q that gives that drive acceleration; the third state
  // (if any) integrated along (its zero dynamics; a model where it is unstable has no inverse).
  std::vector<double> e(q.size());
  double z = 0.0;
  for (int k = 0; k < n; ++k) {
    const size_t i = static_cast<size_t>(k);
    const DeadZone dz = Dz(g[i], a[kB], a[kS]);
    double tau = a[kK] * dz.D + a[kC] * (v[i] - w[i]);
    if (c.lost_motion) tau += a[kK2] * Dz(g[i], a[kB] + a[kB2], a[kS]).D;
    e[i] = (dv[i] - a[kVv] * v[i] - a[kVz] * z - a[kVg] * g[i] - a[kVt] * tau) / a[kVe];
    if (drive_states == 3)
      z += H * (a[kZv] * v[i] + a[kZz] * z + a[kZe] * e[i] + a[kZg] * g[i] + a[kZt] * tau);
    if (!std::isfinite(e[i]) || !std::isfinite(z)) return {};
  }
  // The input is held over each step: the mean of the step's two ends.
  std::vector<double> d(q.size());
  for (int k = 0; k < n; ++k) {
    const size_t i = static_cast<size_t>(k);
    d[i] = (k + 1 < n ? 0.5 * (e[i] + e[i + 1]) : e[i]) * angle_scale;
  }
  return d;
}

JointModel JointModel::Smoothed(double factor) const {
  JL_DEMAND(factor >= 1.0 && std::isfinite(factor), "a smoothing factor is >= 1");
  JointModel m = *this;
  const Layout L(drive_states, gravity, lost_motion);
  const Coefs c = Decode(L, theta.data(), ScaledSubstep());
  // Each smoothing is a floor plus a softplus of its raw parameter: the softplus takes what
  // the widened value needs above the floor.
  const double eps_floor = c.a[kEps] - Softplus(theta[L.raw[kEps]]);
  m.theta[L.raw[kEps]] = InvSoftplus(factor * c.a[kEps] - eps_floor);
  m.theta[L.raw[kS]] = InvSoftplus(factor * c.a[kS] - kSmoothingFloor);
  return m;
}

std::vector<std::pair<std::string, double>> JointModel::Physical() const {
  const Layout L(drive_states, gravity, lost_motion);
  const Coefs c = Decode(L, theta.data(), ScaledSubstep());
  const double T = time_scale, T2 = T * T, a = angle_scale;
  std::vector<std::pair<std::string, double>> out = {
      {"backlash_half_width", c.a[kB] * a},      {"gap_smoothing", c.a[kS] * a},
      {"spring_per_inertia_1_s2", c.a[kK] / T2}, {"damper_per_inertia_1_s", c.a[kC] / T},
      {"coulomb_per_inertia", c.a[kF] * a / T2}, {"coulomb_smoothing_rate", c.a[kEps] * a / T},
      {"viscous_per_inertia_1_s", c.a[kR] / T},  {"drive_error_gain_1_s2", c.a[kVe] / T2},
      {"drive_rate_gain_1_s", c.a[kVv] / T},
  };
  if (gravity) {
    out.push_back({"gravity_sin_per_inertia", c.a[kGs] * a / T2});
    out.push_back({"gravity_cos_per_inertia", c.a[kGc] * a / T2});
  }
  if (lost_motion) {
    out.push_back({"lost_motion_half_width", (c.a[kB] + c.a[kB2]) * a});
    out.push_back({"stiffening_per_inertia_1_s2", c.a[kK2] / T2});
  }
  return out;
}

JointRollout::JointRollout(int drive_states, int substeps, double scaled_substep)
    : nd_(drive_states), nx_(drive_states + 2), m_(substeps), h_(scaled_substep) {}

JointRollout::JointRollout(const JointModel& shape)
    : nd_(shape.drive_states),
      nx_(shape.drive_states + 2),
      m_(shape.substeps),
      h_(shape.ScaledSubstep()),
      gravity_(shape.gravity),
      lost_motion_(shape.lost_motion),
      g_angle_(shape.angle_scale * shape.radians_per_unit) {}

namespace {
Coefs DecodeFor(int nd, bool gravity, bool lost_motion, const double* theta, double h,
                double g_angle, double offset) {
  Coefs c = Decode(Layout(nd, gravity, lost_motion), theta, h);
  c.g_angle = g_angle;
  c.g_offset = offset;
  return c;
}
}  // namespace

void JointRollout::Derivative(const double* theta, const double* x, double u, double* dx) const {
  Rhs(nd_, DecodeFor(nd_, gravity_, lost_motion_, theta, h_, g_angle_, offset_), x, u, dx);
}

template <int kNd>
bool JointRollout::ForwardImpl(const double* theta, const double* x0, const double* u, int n,
                               double* yhat) {
  constexpr int ND = kNd, NX = kNd + 2;
  const Coefs c = DecodeFor(ND, gravity_, lost_motion_, theta, h_, g_angle_, offset_);
  n_ = n;
  const size_t per_step = static_cast<size_t>(m_) * 4 * static_cast<size_t>(NX);
  stages_.resize(static_cast<size_t>(std::max(n - 1, 0)) * per_step);
  const size_t keep_per_step = static_cast<size_t>(m_) * 4 * kKeep;
  keep_.resize(static_cast<size_t>(std::max(n - 1, 0)) * keep_per_step);
  u_.assign(u, u + n);
  double x[5], k1[5], k2[5], k3[5], k4[5];
  std::copy(x0, x0 + NX, x);
  bool finite = true;
  const double h = h_;
  for (int k = 0; k < n; ++k) {
    yhat[k] = x[ND];
    if (k + 1 == n) break;
    double* st = stages_.data() + static_cast<size_t>(k) * per_step;
    double* kp = keep_.data() + static_cast<size_t>(k) * keep_per_step;
    for (int j = 0; j < m_; ++j, st += 4 * NX, kp += 4 * kKeep) {
      double* s1 = st;
      double* s2 = st + NX;
      double* s3 = st + 2 * NX;
      double* s4 = st + 3 * NX;
      std::copy(x, x + NX, s1);
      RhsKeep<kNd>(c, s1, u[k], k1, kp);
      for (int i = 0; i < NX; ++i) s2[i] = x[i] + 0.5 * h * k1[i];
      RhsKeep<kNd>(c, s2, u[k], k2, kp + kKeep);
      for (int i = 0; i < NX; ++i) s3[i] = x[i] + 0.5 * h * k2[i];
      RhsKeep<kNd>(c, s3, u[k], k3, kp + 2 * kKeep);
      for (int i = 0; i < NX; ++i) s4[i] = x[i] + h * k3[i];
      RhsKeep<kNd>(c, s4, u[k], k4, kp + 3 * kKeep);
      for (int i = 0; i < NX; ++i) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    if (!std::isfinite(x[ND]) || !std::isfinite(x[ND + 1])) finite = false;
  }
  return finite;
}

template <int kNd>
void JointRollout::BackwardImpl(const double* theta, const double* dy, double* grad, double* dx0,
                                double* du) {
  constexpr int ND = kNd, NX = kNd + 2;
  const Layout L(ND, gravity_, lost_motion_);
  const Coefs c = DecodeFor(ND, gravity_, lost_motion_, theta, h_, g_angle_, offset_);
  const size_t per_step = static_cast<size_t>(m_) * 4 * static_cast<size_t>(NX);
  double lam[5] = {0, 0, 0, 0, 0};
  double pb[kPhys] = {};
  double dk1[5], dk2[5], dk3[5], dk4[5], xb[5];
  const double h = h_;
  if (du && n_ > 0) du[n_ - 1] = 0.0;  // the last input reaches no output
  for (int k = n_ - 1; k >= 0; --k) {
    lam[ND] += dy[k];
    if (k == 0) break;
    // lam is dL/dx_k; step k-1 maps x_{k-1} to x_k through m_ substeps, input u_{k-1}.
    const int s = k - 1;
    const double uk = u_[static_cast<size_t>(s)];
    double ub = 0.0;
    const double* st0 = stages_.data() + static_cast<size_t>(s) * per_step;
    const double* kp0 = keep_.data() + static_cast<size_t>(s) * static_cast<size_t>(m_) * 4 * kKeep;
    for (int j = m_ - 1; j >= 0; --j) {
      const double* st = st0 + static_cast<size_t>(j) * 4 * static_cast<size_t>(NX);
      const double* kp = kp0 + static_cast<size_t>(j) * 4 * kKeep;
      for (int i = 0; i < NX; ++i) {
        dk1[i] = h / 6.0 * lam[i];
        dk2[i] = h / 3.0 * lam[i];
        dk3[i] = h / 3.0 * lam[i];
        dk4[i] = h / 6.0 * lam[i];
      }
      // lam stays as the direct term dx += lam.
      std::fill(xb, xb + NX, 0.0);
      ub += RhsVjp<kNd>(c, st + 3 * NX, uk, dk4, xb, pb, kp + 3 * kKeep);
      for (int i = 0; i < NX; ++i) {
        lam[i] += xb[i];
        dk3[i] += h * xb[i];
      }
      std::fill(xb, xb + NX, 0.0);
      ub += RhsVjp<kNd>(c, st + 2 * NX, uk, dk3, xb, pb, kp + 2 * kKeep);
      for (int i = 0; i < NX; ++i) {
        lam[i] += xb[i];
        dk2[i] += 0.5 * h * xb[i];
      }
      std::fill(xb, xb + NX, 0.0);
      ub += RhsVjp<kNd>(c, st + NX, uk, dk2, xb, pb, kp + kKeep);
      for (int i = 0; i < NX; ++i) {
        lam[i] += xb[i];
        dk1[i] += 0.5 * h * xb[i];
      }
      std::fill(xb, xb + NX, 0.0);
      ub += RhsVjp<kNd>(c, st, uk, dk1, xb, pb, kp);
      for (int i = 0; i < NX; ++i) lam[i] += xb[i];
    }
    if (du) du[s] = ub;
  }
  if (dx0) std::copy(lam, lam + NX, dx0);
  if (grad) ChainToRaw(L, c, pb, h, grad);
}

bool JointRollout::Forward(const double* theta, const double* x0, const double* u, int n,
                           double* yhat) {
  return nd_ == 3 ? ForwardImpl<3>(theta, x0, u, n, yhat) : ForwardImpl<2>(theta, x0, u, n, yhat);
}

void JointRollout::Backward(const double* theta, const double* dy, double* grad, double* dx0,
                            double* du) {
  if (nd_ == 3)
    BackwardImpl<3>(theta, dy, grad, dx0, du);
  else
    BackwardImpl<2>(theta, dy, grad, dx0, du);
}

}  // namespace jointlab::engine
