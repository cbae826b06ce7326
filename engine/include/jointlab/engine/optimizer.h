// Minimisation of a smooth objective with an exact gradient: Ipopt (limited-memory Hessian)
// behind an Eigen-only interface, so that no Ipopt header leaves the engine.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::engine {

/// An objective f(x) with its gradient. Evaluated by the optimiser, possibly many times.
class Objective {
 public:
  virtual ~Objective() = default;
  /// Number of variables n.
  virtual int Dimension() const = 0;
  /// f(x); writes df/dx into `grad` (size n). Returns false if f cannot be evaluated at x.
  virtual bool Evaluate(const Eigen::VectorXd& x, double& f, Eigen::VectorXd& grad) = 0;
};

/// Which optimiser runs.
enum class OptimizerMethod {
  kIpopt,  ///< Ipopt, interior point with a limited-memory quasi-Newton Hessian (Armijo
           ///< backtracking)
  kLbfgs,  ///< L-BFGS with a Wolfe line search (jointlab's own, Eigen only)
};

/// How to minimise.
struct OptimizerOptions {
  OptimizerMethod method =
      OptimizerMethod::kLbfgs;  ///< L-BFGS: about 1.1 evaluations per iteration
                                ///< here, where Ipopt's backtracking takes 5-10
  int max_iterations = 500;     ///< iterations, 0..100000
  double tolerance = 1e-10;     ///< Ipopt's `tol` (scaled NLP error)
  int lbfgs_memory = 20;  ///< limited-memory history (Ipopt's limited_memory_max_history), 1..200
  Status Validate() const;
};

/// Called once per iteration with the iteration number and objective; return false to stop.
using IterationCallback = std::function<bool(int iteration, double objective)>;

/// How and why a minimisation ended.
struct OptimizerReport {
  int iterations = 0;   ///< iterations done
  int evaluations = 0;  ///< objective+gradient evaluations
  double initial_objective = 0.0;
  double final_objective = 0.0;
  std::string status;         ///< the optimiser's status in words ("iteration limit reached")
  bool converged = false;     ///< met its tolerance
  bool cancelled = false;     ///< stopped by the callback
  double wall_s = 0.0;        ///< total wall time, s
  double evaluation_s = 0.0;  ///< of which in objective evaluations, s (the rest is the optimiser)
  std::vector<double> objective_history;  ///< objective after each iteration (iteration 0 first)
};

/// Minimises `f` from `x` (in/out: the best point found). `lower`/`upper` (may be null) are
/// box bounds on x. Fails only if the optimiser could not run at all; a stop for any other
/// reason (iteration limit, cancellation) is reported in the report.
Result<OptimizerReport> Minimize(Objective& f, Eigen::VectorXd& x, const OptimizerOptions& options,
                                 const IterationCallback& on_iteration = {},
                                 const Eigen::VectorXd* lower = nullptr,
                                 const Eigen::VectorXd* upper = nullptr);

/// The two back ends behind Minimize (same contract).
Result<OptimizerReport> MinimizeIpopt(Objective& f, Eigen::VectorXd& x,
                                      const OptimizerOptions& options,
                                      const IterationCallback& on_iteration,
                                      const Eigen::VectorXd* lower, const Eigen::VectorXd* upper);
Result<OptimizerReport> MinimizeLbfgs(Objective& f, Eigen::VectorXd& x,
                                      const OptimizerOptions& options,
                                      const IterationCallback& on_iteration,
                                      const Eigen::VectorXd* lower, const Eigen::VectorXd* upper);

}  // namespace jointlab::engine
