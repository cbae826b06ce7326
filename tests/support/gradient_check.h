// The one finite-difference checker of the tests: central differences of a scalar function of a
// vector (Eigen::VectorXd or std::vector<double>), and the relative error of an Objective's
// analytic gradient against them. Every gradient and adjoint test uses it.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "jointlab/engine/optimizer.h"

namespace jointlab::testing {

/// d f / d x_i by central differences (f(x + h e_i) - f(x - h e_i)) / 2h for every `stride`-th i
/// (the others are 0). Vec: Eigen::VectorXd or std::vector<double>.
template <typename Vec, typename F>
Vec CentralDifferences(F&& f, Vec x, double h = 1e-6, int stride = 1) {
  Vec fd = x;
  const size_t n = static_cast<size_t>(x.size());
  for (size_t i = 0; i < n; ++i) fd[static_cast<decltype(x.size())>(i)] = 0.0;
  for (size_t i = 0; i < n; i += static_cast<size_t>(stride)) {
    auto& xi = x[static_cast<decltype(x.size())>(i)];
    const double v = xi;
    xi = v + h;
    const double fp = f(x);
    xi = v - h;
    const double fm = f(x);
    xi = v;
    fd[static_cast<decltype(x.size())>(i)] = (fp - fm) / (2.0 * h);
  }
  return fd;
}

/// ||a - b|| / ||b|| over the entries central differences were taken of (every `stride`-th).
template <typename Vec>
double RelativeError(const Vec& analytic, const Vec& fd, int stride = 1) {
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < static_cast<size_t>(fd.size()); i += static_cast<size_t>(stride)) {
    const auto j = static_cast<decltype(fd.size())>(i);
    num += (analytic[j] - fd[j]) * (analytic[j] - fd[j]);
    den += fd[j] * fd[j];
  }
  return std::sqrt(num) / std::max(1e-30, std::sqrt(den));
}

/// Relative error of obj's analytic gradient at x against central differences of its value.
inline double ObjectiveGradientError(engine::Objective& obj, const Eigen::VectorXd& x,
                                     double h = 1e-6, int stride = 1) {
  Eigen::VectorXd g(x.size()), scratch(x.size());
  double f = 0.0;
  obj.Evaluate(x, f, g);
  const Eigen::VectorXd fd = CentralDifferences(
      [&](const Eigen::VectorXd& p) {
        double v = 0.0;
        obj.Evaluate(p, v, scratch);
        return v;
      },
      x, h, stride);
  return RelativeError(g, fd, stride);
}

}  // namespace jointlab::testing
