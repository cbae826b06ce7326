// One-hidden-layer tanh perceptron, eqs. (1)-(3) and (6): y = W_o tanh(W_h x + b_h) + b_o.
#pragma once

#include <Eigen/Core>

#include "jointlab/engine/reference.h"

namespace jointlab::engine {

/// Sizes of an MLP. Parameters are laid out as [W_h (hidden x inputs, column-major), b_h,
/// W_o (outputs x hidden, column-major), b_o].
struct MlpShape {
  int inputs = 1;
  int hidden = 1;
  int outputs = 1;
  int ParameterCount() const { return hidden * inputs + hidden + outputs * hidden + outputs; }
};

/// Read-only view of one MLP's parameters inside a flat parameter vector.
struct MlpView {
  MlpView(const MlpShape& s, const double* p)
      : shape(s),
        Wh(p, s.hidden, s.inputs),
        bh(p + s.hidden * s.inputs, s.hidden),
        Wo(p + s.hidden * s.inputs + s.hidden, s.outputs, s.hidden),
        bo(p + s.hidden * s.inputs + s.hidden + s.outputs * s.hidden, s.outputs) {}
  MlpShape shape;
  Eigen::Map<const Eigen::MatrixXd> Wh;
  Eigen::Map<const Eigen::VectorXd> bh;
  Eigen::Map<const Eigen::MatrixXd> Wo;
  Eigen::Map<const Eigen::VectorXd> bo;
};

/// Writable view of one MLP's gradient block (same layout).
struct MlpGradView {
  MlpGradView(const MlpShape& s, double* p)
      : Wh(p, s.hidden, s.inputs),
        bh(p + s.hidden * s.inputs, s.hidden),
        Wo(p + s.hidden * s.inputs + s.hidden, s.outputs, s.hidden),
        bo(p + s.hidden * s.inputs + s.hidden + s.outputs * s.hidden, s.outputs) {}
  Eigen::Map<Eigen::MatrixXd> Wh;
  Eigen::Map<Eigen::VectorXd> bh;
  Eigen::Map<Eigen::MatrixXd> Wo;
  Eigen::Map<Eigen::VectorXd> bo;
};

/// Fills an MLP's parameters: hidden weights N(0, gain_h^2 / inputs), output weights
/// N(0, gain_o^2 / hidden), biases zero; deterministic for a given generator state.
void InitMlp(const MlpShape& s, double* p, SplitMix64& rng, double gain_h, double gain_o);

}  // namespace jointlab::engine
