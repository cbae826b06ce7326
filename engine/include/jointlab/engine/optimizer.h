// Minimisation of a smooth objective with an exact gradient: Ipopt (limited-memory Hessian)
// behind an Eigen-only interface, so that no Ipopt header leaves the engine.
#pragma once

#include <Eigen/Core>
#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "jointlab/field_range.h"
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
  /// Every field in range (from Fields()); the status names the first that is not.
  Status Validate() const;
  /// The numeric fields with their ranges, under the job spec's names ("iterations").
  static const FieldTable<OptimizerOptions>& Fields();
};

/// Called once per iteration with the iteration number and objective; return false to stop.
using IterationCallback = std::function<bool(int iteration, double objective)>;

/// Why a minimisation ended (the kind of ending; OptimizerReport::status says it in words).
enum class Termination {
  kNotRun,            ///< max_iterations = 0: the start point was evaluated only
  kConverged,         ///< met its tolerance (or no further decrease is possible)
  kIterationLimit,    ///< max_iterations (or Ipopt's time limit) reached
  kNoProgress,        ///< no step lowers the objective short of the tolerance (line search,
                      ///< tiny steps, Ipopt's restoration): the best point is kept
  kCancelled,         ///< the callback asked to stop
  kStoppedEarly,      ///< its caller's rule stopped a fit that could not win (not a cancellation)
  kNumericalFailure,  ///< the objective could not be evaluated, or the solver failed on it
};

/// "not_run", "converged", "iteration_limit", "no_progress", "cancelled", "stopped_early",
/// "numerical_failure".
const char* TerminationName(Termination t);

/// How and why a minimisation ended.
struct OptimizerReport {
  OptimizerMethod method = OptimizerMethod::kLbfgs;  ///< which back end ran
  Termination termination = Termination::kNotRun;    ///< the kind of ending
  int iterations = 0;                                ///< iterations done
  int evaluations = 0;                               ///< objective+gradient evaluations
  double initial_objective = 0.0;
  double final_objective = 0.0;
  std::string status;         ///< the optimiser's status in words ("iteration limit reached")
  bool converged = false;     ///< termination == kConverged
  bool cancelled = false;     ///< termination == kCancelled
  double wall_s = 0.0;        ///< total wall time, s
  double evaluation_s = 0.0;  ///< of which in objective evaluations, s (the rest is the optimiser)
  std::vector<double> objective_history;  ///< objective after each iteration (iteration 0 first)
  /// Sets termination, converged and cancelled together, and status if it is empty.
  void End(Termination t, const std::string& words);
  /// One line: "L-BFGS: converged (...) after 120 iterations, 131 evaluations; objective 3.2 ->
  /// 1.1e-05; 0.41 s".
  std::string BriefReport() const;
  /// Several lines: the brief report, the time in evaluations and in the optimiser, and the
  /// objective's decrease over the last tenth of the iterations.
  std::string FullReport() const;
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
