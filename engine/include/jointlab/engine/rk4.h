// Classic fixed-step fourth-order Runge-Kutta step, generic over the state type.
#pragma once

namespace jointlab::engine {

/// One RK4 step of dx/dt = f(x) with step `h` (seconds). `State` must support
/// `State + State`, `double * State`; `f` is called four times, nothing is allocated.
template <typename State, typename F>
inline State Rk4Step(const F& f, const State& x, double h) {
  const State k1 = f(x);
  const State k2 = f(x + (0.5 * h) * k1);
  const State k3 = f(x + (0.5 * h) * k2);
  const State k4 = f(x + h * k3);
  return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

}  // namespace jointlab::engine
