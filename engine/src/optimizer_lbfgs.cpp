// L-BFGS (two-loop recursion) with a Wolfe line search (cubic/quadratic interpolation,
// expansion), projected onto box bounds when they are given.
#include <chrono>
#include <cmath>
#include <deque>
#include <limits>

#include "jointlab/engine/optimizer.h"

namespace jointlab::engine {
namespace {

using Clock = std::chrono::steady_clock;
using Eigen::VectorXd;

struct Evaluator {
  Objective& f;
  OptimizerReport& report;
  const VectorXd* lo;
  const VectorXd* hi;
  bool operator()(const VectorXd& x, double& v, VectorXd& g) {
    const auto t0 = Clock::now();
    const bool ok = f.Evaluate(x, v, g) && std::isfinite(v) && g.allFinite();
    report.evaluation_s += std::chrono::duration<double>(Clock::now() - t0).count();
    ++report.evaluations;
    return ok;
  }
  void Project(VectorXd& x) const {
    if (lo) x = x.cwiseMax(*lo);
    if (hi) x = x.cwiseMin(*hi);
  }
};

// Minimiser of the cubic through (a, fa, ga), (b, fb, gb), safeguarded into [lo, hi].
double CubicMin(double a, double fa, double ga, double b, double fb, double gb, double lo,
                double hi) {
  const double d1 = ga + gb - 3.0 * (fa - fb) / (a - b);
  const double disc = d1 * d1 - ga * gb;
  double t;
  if (disc >= 0.0) {
    const double d2 = std::copysign(std::sqrt(disc), b - a);
    t = b - (b - a) * (gb + d2 - d1) / (gb - ga + 2.0 * d2);
  } else {
    t = 0.5 * (a + b);
  }
  if (!std::isfinite(t)) t = 0.5 * (lo + hi);
  return std::min(std::max(t, lo), hi);
}

}  // namespace

Result<OptimizerReport> MinimizeLbfgs(Objective& obj, VectorXd& x, const OptimizerOptions& options,
                                      const IterationCallback& on_iteration, const VectorXd* lower,
                                      const VectorXd* upper) {
  OptimizerReport report;
  report.method = OptimizerMethod::kLbfgs;
  const auto t_start = Clock::now();
  Evaluator eval{obj, report, lower, upper};
  eval.Project(x);
  const int n = static_cast<int>(x.size());
  VectorXd g(n), xn(n), gn(n), d(n);
  double fx = 0.0;
  if (!eval(x, fx, g))
    return Status(StatusCode::kInternal, "objective cannot be evaluated at the start point");
  report.initial_objective = report.final_objective = fx;
  report.objective_history.push_back(fx);
  if (on_iteration && !on_iteration(0, fx))
    report.End(Termination::kCancelled, "stopped on request");
  std::deque<VectorXd> S, Y;
  std::deque<double> Rho;
  std::vector<double> alpha(static_cast<size_t>(options.lbfgs_memory));
  const double c1 = 1e-4, c2 = 0.9;
  int it = 0;
  while (!report.cancelled && it < options.max_iterations) {
    // Direction: two-loop recursion.
    d = -g;
    const int m = static_cast<int>(S.size());
    for (int i = m - 1; i >= 0; --i) {
      alpha[static_cast<size_t>(i)] =
          Rho[static_cast<size_t>(i)] * S[static_cast<size_t>(i)].dot(d);
      d -= alpha[static_cast<size_t>(i)] * Y[static_cast<size_t>(i)];
    }
    if (m > 0)
      d *= 1.0 / (Rho[static_cast<size_t>(m - 1)] * Y[static_cast<size_t>(m - 1)].squaredNorm());
    for (int i = 0; i < m; ++i) {
      const double beta = Rho[static_cast<size_t>(i)] * Y[static_cast<size_t>(i)].dot(d);
      d += (alpha[static_cast<size_t>(i)] - beta) * S[static_cast<size_t>(i)];
    }
    double dg0 = g.dot(d);
    if (!(dg0 < 0.0)) {  // not a descent direction: restart from steepest descent
      S.clear();
      Y.clear();
      Rho.clear();
      d = -g;
      dg0 = -g.squaredNorm();
    }
    const double gnorm = g.norm();
    if (gnorm <= options.tolerance * std::max(1.0, std::fabs(fx))) {
      report.End(Termination::kConverged, "converged: gradient below the tolerance");
      break;
    }
    // Line search for the weak Wolfe conditions.
    double step = m == 0 ? std::min(1.0, 1.0 / gnorm) : 1.0;
    double lo = 0.0, f_lo = fx, g_lo = dg0, hi = std::numeric_limits<double>::infinity(),
           f_hi = 0.0, g_hi = 0.0;
    double fn = 0.0;
    bool accepted = false;
    for (int ls = 0; ls < 30; ++ls) {
      xn = x + step * d;
      eval.Project(xn);
      const bool ok = eval(xn, fn, gn);
      const double dg = ok ? gn.dot(d) : 0.0;
      if (!ok || fn > fx + c1 * step * dg0 || (ls > 0 && fn >= f_lo && lo > 0.0)) {
        hi = step;
        f_hi = ok ? fn : std::numeric_limits<double>::infinity();
        g_hi = dg;
        step = ok && std::isfinite(f_hi) ? CubicMin(lo, f_lo, g_lo, hi, f_hi, g_hi,
                                                    lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
                                         : 0.5 * (lo + hi);
        continue;
      }
      if (dg >= c2 * dg0) {  // curvature condition (weak Wolfe)
        accepted = true;
        break;
      }
      lo = step;
      f_lo = fn;
      g_lo = dg;
      step = std::isfinite(hi) ? CubicMin(lo, f_lo, g_lo, hi, f_hi, g_hi, lo + 0.1 * (hi - lo),
                                          hi - 0.1 * (hi - lo))
                               : 2.0 * step;
    }
    if (!accepted) {
      // Take the best point with sufficient decrease, if any.
      if (lo > 0.0) {
        xn = x + lo * d;
        eval.Project(xn);
        if (!eval(xn, fn, gn)) {
          report.End(Termination::kNumericalFailure,
                     "stopped: the objective could not be evaluated at the line search's point");
          break;
        }
      } else {
        report.End(Termination::kNoProgress, "stopped: the line search found no decrease");
        break;
      }
    }
    // A step that moves nowhere or does not lower f (the line search shrank it below
    // round-off, e.g. along a direction that is not downhill) is no progress, not convergence.
    if (!(fn < fx) && (xn - x).squaredNorm() == 0.0) {
      report.End(Termination::kNoProgress,
                 "stopped: the line search found no decrease (the step fell below round-off)");
      break;
    }
    const VectorXd s = xn - x, y = gn - g;
    const double sy = s.dot(y);
    if (sy > 1e-12 * s.norm() * y.norm()) {
      if (static_cast<int>(S.size()) == options.lbfgs_memory) {
        S.pop_front();
        Y.pop_front();
        Rho.pop_front();
      }
      S.push_back(s);
      Y.push_back(y);
      Rho.push_back(1.0 / sy);
    }
    const double f_prev = fx;
    x = xn;
    g = gn;
    fx = fn;
    ++it;
    report.iterations = it;
    report.objective_history.push_back(fx);
    report.final_objective = fx;
    if (on_iteration && !on_iteration(it, fx)) {
      report.End(Termination::kCancelled, "stopped on request");
      break;
    }
    if (std::fabs(f_prev - fx) <= 1e-16 * std::max(1.0, std::fabs(fx))) {
      report.End(Termination::kConverged, "converged: no further decrease");
      break;
    }
  }
  if (report.status.empty()) {
    if (options.max_iterations == 0)
      report.End(Termination::kNotRun, "no iterations requested");
    else
      report.End(Termination::kIterationLimit, "iteration limit reached");
  }
  report.final_objective = fx;
  report.wall_s = std::chrono::duration<double>(Clock::now() - t_start).count();
  return report;
}

}  // namespace jointlab::engine
