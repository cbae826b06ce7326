// Small models the controller's tests train through: an RKNN of a few units and a linear +
// neural model built on it (shared by controller_test.cpp and controller_objectives_test.cpp).
#pragma once

#include "jointlab/engine/identify.h"
#include "jointlab/engine/linear_neural.h"

namespace jointlab::engine::test_models {

// A 3-state RKNN with a few units per network, scale 0.01 at a 2 ms step.
inline RknnModel SmallModel() {
  RknnModel m;
  m.shape.states = 3;
  m.shape.hidden_f = 5;
  m.shape.hidden_h = 4;
  m.shape.hidden_i = 3;
  m.shape.n1 = 2;
  m.shape.n2 = 2;
  m.scaling = {0.01, 2e-3, 0.02};
  m.theta = InitRknnParameters(m.shape, 11);
  return m;
}

// A second-order linear model of unit gain with SmallModel as its correction (`active` or not).
inline LinearNeuralModel SmallLinearNeural(bool active) {
  LinearNeuralModel m;
  m.linear.order = 2;
  m.linear.dt = 2e-3;
  m.linear.f = {-1.6, 0.65};  // poles 0.8 +- 0.1i
  m.linear.b = {0.03, 0.02};  // gain (0.05) / (1 - 1.6 + 0.65) = 1
  m.neural = SmallModel();
  m.neural.scaling.angle = 1.0;
  m.u_scale = 0.4;
  m.e_scale = 0.003;
  m.neural_active = active;
  return m;
}

}  // namespace jointlab::engine::test_models
