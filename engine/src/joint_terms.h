// The grey-box joint model's coefficient layout, shared by its rollout (joint_model.cpp) and its
// fit (joint_fit.cpp): the raw parameters' order, their decoding through softplus with floors,
// and the softplus family itself. Internal to the engine (not under include/).
#pragma once

#include <cmath>

namespace jointlab::engine::joint_terms {

constexpr double kSmoothingFloor = 1e-4;  // s, scaled angle
constexpr double kEpsFloor = 1e-6;        // eps, scaled rate
constexpr double kEpsPerFh = 1.0 / 2.5;   // eps >= F h / 2.5 keeps RK4 stable at the stick

// Far out on either side these short cuts give the same doubles as the formulas (checked on 28
// million arguments, the borders included): log1p(t) == t for t = exp(x) < 2^-53 (x < -37),
// 1 + exp(-x) == 1 for x > 37, exp(x) == 0 below -745.2 and exp(-x) == inf below x = -709.79.
// They skip exp's slow underflow path (3 % of a grey-box fit on a 10 s record); most dead-zone
// arguments lie within +-37, where log1p and exp still take about 35 %.
inline double Softplus(double x) {
  if (x > 30.0) return x;
  if (x < -37.0) return x < -745.2 ? 0.0 : std::exp(x);
  return std::log1p(std::exp(x));
}
inline double Sigmoid(double x) {
  if (x > 37.0) return 1.0;
  if (x < -709.79) return 0.0;
  return 1.0 / (1.0 + std::exp(-x));
}
inline double InvSoftplus(double y) {
  return y > 30.0 ? y : std::log(std::expm1(y));
}

// Physical (scaled) coefficients decoded from the raw parameters, with d(coef)/d(raw) of those
// that pass through softplus. Layout of the physical vector (kPhys entries, the 2-state model
// leaves a_vz and the z row zero):
enum Phys {
  kVv,
  kVz,
  kVe,
  kVg,
  kVt,
  kZv,
  kZz,
  kZe,
  kZg,
  kZt,
  kK,
  kC,
  kB,
  kS,
  kF,
  kR,
  kEps,
  kGs,
  kGc,  // gravity: a sin(angle) + b cos(angle) on the arm (with `gravity` only)
  kK2,  // lost motion: the stiffening k2 beyond the gap's half-width b + b2 (`lost_motion` only)
  kB2,
  kPhys
};
constexpr int kPhysNoGravity = kGs;
constexpr int kPhysNoLostMotion = kK2;
static_assert(kZv == kVv + 5 && kVt == kVv + 4, "each drive row is 5 consecutive coefficients");

struct Coefs {
  double a[kPhys] = {};
  double d[kPhys] = {};  // d a / d raw for softplus coefficients
  bool gravity = false;
  bool lost_motion = false;
  double g_angle = 0.0;   // rad per scaled angle unit (0: a linear axis, the load is constant)
  double g_offset = 0.0;  // scaled angle added to q for the gravity term (a record's origin)
};

// Raw index of each physical coefficient (-1: not in this layout).
struct Layout {
  int raw[kPhys];
  int count;
  bool gravity;
  bool lost_motion;
  explicit Layout(int nd, bool with_gravity = false, bool with_lost_motion = false)
      : gravity(with_gravity), lost_motion(with_lost_motion) {
    for (int& r : raw) r = -1;
    int i = 0;
    if (nd == 3) {
      for (Phys p : {kVv, kVz, kVe, kVg, kVt, kZv, kZz, kZe, kZg, kZt}) raw[p] = i++;
    } else {
      for (Phys p : {kVv, kVe, kVg, kVt}) raw[p] = i++;
    }
    for (Phys p : {kK, kC, kB, kS, kF, kR, kEps}) raw[p] = i++;
    if (gravity)
      for (Phys p : {kGs, kGc}) raw[p] = i++;
    if (lost_motion)
      for (Phys p : {kK2, kB2}) raw[p] = i++;
    count = i;
  }
};

inline Coefs Decode(const Layout& L, const double* theta, double h) {
  Coefs c;
  c.gravity = L.gravity;
  c.lost_motion = L.lost_motion;
  for (int p : {kGs, kGc})
    if (L.raw[p] >= 0) {
      c.a[p] = theta[L.raw[p]];
      c.d[p] = 1.0;
    }
  for (int p = 0; p < kK; ++p)
    if (L.raw[p] >= 0) {
      c.a[p] = theta[L.raw[p]];
      c.d[p] = 1.0;
    }
  for (int p : {kK, kC, kB, kF, kR, kK2, kB2}) {
    if (L.raw[p] < 0) continue;
    const double x = theta[L.raw[p]];
    c.a[p] = Softplus(x);
    c.d[p] = Sigmoid(x);
  }
  const double xs = theta[L.raw[kS]];
  c.a[kS] = kSmoothingFloor + Softplus(xs);
  c.d[kS] = Sigmoid(xs);
  const double xe = theta[L.raw[kEps]];
  c.a[kEps] = kEpsPerFh * c.a[kF] * h + kEpsFloor + Softplus(xe);
  c.d[kEps] = Sigmoid(xe);
  return c;
}

}  // namespace jointlab::engine::joint_terms
