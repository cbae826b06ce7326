// Runge-Kutta neural network (paper section 3): state network f(x, u) (eq. 1), output network
// h(x) (eq. 2), initial network i(z) (eq. 3), integrated with the RK4 step of eq. (4). Inside,
// angles are divided by `scaling.angle` and time by `scaling.time_scale`, so that every signal
// and rate is of order one.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "jointlab/engine/mlp.h"
#include "jointlab/field_range.h"
#include "jointlab/status.h"

namespace jointlab::engine {

/// Sizes of the three networks and of the regression vector z = [u_{k-N1}..u_{k-1},
/// y_{k-N2}..y_{k-1}]. Parameters are laid out as [i, f, h] (the paper's Theta_M order).
struct RknnShape {
  int states = 4;     ///< dimension of the model state x
  int hidden_f = 16;  ///< hidden units of f
  int hidden_h = 8;   ///< hidden units of h
  int hidden_i = 8;   ///< hidden units of i
  int n1 = 5;         ///< past inputs in z (N1)
  int n2 = 5;         ///< past outputs in z (N2)

  MlpShape f() const { return {states + 1, hidden_f, states}; }
  MlpShape h() const { return {states, hidden_h, 1}; }
  MlpShape i() const { return {n1 + n2, hidden_i, states}; }
  int OffsetI() const { return 0; }
  int OffsetF() const { return i().ParameterCount(); }
  int OffsetH() const { return OffsetF() + f().ParameterCount(); }
  int ParameterCount() const { return OffsetH() + h().ParameterCount(); }
  /// First sample index with a full regression vector: max(N1, N2).
  int Lead() const { return n1 > n2 ? n1 : n2; }
  /// Sizes in 1..512, states in 1..64, N1/N2 in 1..1000; messages name the field.
  Status Validate() const;
  /// Those bounds, by field name ("hidden_f"; a job spec nests it as hidden.f).
  static const FieldTable<RknnShape>& Fields();
};

/// Signal scaling and the integration step.
struct RknnScaling {
  double angle = 0.01;       ///< rad; u and y are divided by this inside the model
  double step = 2e-3;        ///< s; the RK4 step h (the training period)
  double time_scale = 0.02;  ///< s; f is the rate of x per time_scale seconds
  double ScaledStep() const { return step / time_scale; }
  Status Validate() const;
};

/// A trained (or initial) RKNN: shape, scaling and parameters. Immutable.
struct RknnModel {
  RknnShape shape;
  RknnScaling scaling;
  Eigen::VectorXd theta;  ///< ParameterCount() values, layout [i, f, h]

  /// Simulates from the regression vector of measured u, y (radians) before sample `start`:
  /// returns yhat (radians) for inputs u[start .. start+n) at the model step.
  /// u and y must hold at least `start` samples (start >= Lead()); y is read only before start.
  std::vector<double> Simulate(const std::vector<double>& u, const std::vector<double>& y,
                               size_t start, size_t n) const;
};

/// Draws initial parameters (seeded).
Eigen::VectorXd InitRknnParameters(const RknnShape& shape, uint64_t seed);

/// Forward and reverse pass of one rollout of the state and output networks, in scaled units,
/// with preallocated storage (no allocation per step once reserved).
class RknnRollout {
 public:
  explicit RknnRollout(const RknnShape& shape);

  /// Rolls x_0 = x0 over inputs u[0..n) with scaled step hs: yhat[k] = h(x_k), k = 0..n-1.
  /// Keeps the forward values the reverse pass needs. `theta` is the full parameter vector.
  void Forward(const double* theta, double hs, const Eigen::VectorXd& x0, const double* u, int n,
               double* yhat);
  /// A batch of `batch` sequences of n steps in lock step: X0 is nx x batch, u and yhat hold
  /// sample k of sequence b at [k*batch + b]. Same results as `batch` separate Forward calls.
  void ForwardBatch(const double* theta, double hs, const Eigen::MatrixXd& X0, const double* u,
                    int n, int batch, double* yhat);
  /// Reverse pass of the last ForwardBatch: dy and du as u above; dX0 becomes nx x batch.
  void BackwardBatch(const double* theta, double hs, const double* dy, double* grad,
                     Eigen::MatrixXd& dX0, double* du);
  /// States after the last forward step (x_n), nx x batch.
  const Eigen::MatrixXd& FinalStates() const { return x_; }
  /// Reverse pass of the last Forward: given dL/dyhat_k in dy, adds dL/dtheta (f and h blocks)
  /// to grad (skipped when grad is null), writes dL/dx0, and, if du is not null, dL/du_k into
  /// du[0..n).
  void Backward(const double* theta, double hs, const double* dy, double* grad,
                Eigen::VectorXd& dx0, double* du);

 private:
  RknnShape s_;
  int n_ = 0;
  int b_ = 1;
  Eigen::MatrixXd x_;
  // Per step k and stage q (column 4k+q): stage inputs, hidden activations, input u.
  Eigen::MatrixXd S_, G_;
  Eigen::VectorXd U_;
  // Per step k: state x_k and output-network activations.
  Eigen::MatrixXd X_, GH_;
  // Reverse-pass storage for batched weight gradients.
  Eigen::MatrixXd DA_, DV_, DAH_;
  Eigen::RowVectorXd DY_;
  // Scratch: transposed output weights of f, per-step temporaries.
  Eigen::MatrixXd WoT_;
  Eigen::VectorXd base_, v_, acc_, lam_next_, ds_, du_k_;
  void Reserve(int columns);
  template <bool kAvx2>
  void ForwardImpl(const double* theta, double hs, const Eigen::MatrixXd& X0, const double* u,
                   int n, int batch, double* yhat);
  template <bool kAvx2>
  void BackwardImpl(const double* theta, double hs, const double* dy, double* grad,
                    Eigen::MatrixXd& dX0, double* du);
  void ForwardAvx2(const double* theta, double hs, const Eigen::MatrixXd& X0, const double* u,
                   int n, int batch, double* yhat);
  void BackwardAvx2(const double* theta, double hs, const double* dy, double* grad,
                    Eigen::MatrixXd& dX0, double* du);
};

/// Initial network forward: x0 = i(z) (scaled units); keeps the hidden activations in g.
void InitialForward(const RknnShape& s, const double* theta, const Eigen::VectorXd& z,
                    Eigen::VectorXd& x0, Eigen::VectorXd& g);
/// Initial network reverse: adds dL/dtheta_i for dL/dx0 to grad.
void InitialBackward(const RknnShape& s, const double* theta, const Eigen::VectorXd& z,
                     const Eigen::VectorXd& g, const Eigen::VectorXd& dx0, double* grad);

}  // namespace jointlab::engine
