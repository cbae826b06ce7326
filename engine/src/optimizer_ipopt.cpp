// Ipopt adapter: an unconstrained (box-bounded) NLP with a limited-memory Hessian.
#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "jointlab/engine/optimizer.h"

namespace jointlab::engine {
namespace {

using Clock = std::chrono::steady_clock;
using Ipopt::Index;
using Ipopt::Number;

Termination TerminationOf(Ipopt::SolverReturn s, bool cancelled) {
  switch (s) {
    case Ipopt::SUCCESS:
    case Ipopt::STOP_AT_ACCEPTABLE_POINT:
      return Termination::kConverged;
    case Ipopt::MAXITER_EXCEEDED:
    case Ipopt::CPUTIME_EXCEEDED:
      return Termination::kIterationLimit;
    case Ipopt::STOP_AT_TINY_STEP:
    case Ipopt::RESTORATION_FAILURE:
    case Ipopt::LOCAL_INFEASIBILITY:
    case Ipopt::FEASIBLE_POINT_FOUND:
      return Termination::kNoProgress;
    case Ipopt::USER_REQUESTED_STOP:
      return cancelled ? Termination::kCancelled : Termination::kNumericalFailure;
    default:
      return Termination::kNumericalFailure;
  }
}

const char* SolverReturnText(Ipopt::SolverReturn s) {
  switch (s) {
    case Ipopt::SUCCESS:
      return "converged to the tolerance";
    case Ipopt::MAXITER_EXCEEDED:
      return "iteration limit reached";
    case Ipopt::CPUTIME_EXCEEDED:
      return "time limit reached";
    case Ipopt::STOP_AT_TINY_STEP:
      return "stopped: steps became tiny";
    case Ipopt::STOP_AT_ACCEPTABLE_POINT:
      return "converged to the acceptable tolerance";
    case Ipopt::LOCAL_INFEASIBILITY:
      return "locally infeasible";
    case Ipopt::USER_REQUESTED_STOP:
      return "stopped on request";
    case Ipopt::FEASIBLE_POINT_FOUND:
      return "feasible point found";
    case Ipopt::DIVERGING_ITERATES:
      return "iterates diverged";
    case Ipopt::RESTORATION_FAILURE:
      return "restoration phase failed";
    case Ipopt::ERROR_IN_STEP_COMPUTATION:
      return "error in step computation";
    case Ipopt::INVALID_NUMBER_DETECTED:
      return "invalid number (NaN or inf) in the objective";
    case Ipopt::TOO_FEW_DEGREES_OF_FREEDOM:
      return "too few degrees of freedom";
    case Ipopt::INVALID_OPTION:
      return "invalid option";
    case Ipopt::OUT_OF_MEMORY:
      return "out of memory";
    case Ipopt::INTERNAL_ERROR:
      return "internal error";
    case Ipopt::UNASSIGNED:
      return "unassigned";
  }
  return "unknown";
}

class Problem : public Ipopt::TNLP {
 public:
  Problem(Objective& f, Eigen::VectorXd& x, const Eigen::VectorXd* lo, const Eigen::VectorXd* hi,
          const IterationCallback& cb, OptimizerReport& report)
      : f_(f), x_(x), lo_(lo), hi_(hi), cb_(cb), report_(report), grad_(x.size()), best_x_(x) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = static_cast<Index>(x_.size());
    m = 0;
    nnz_jac_g = 0;
    nnz_h_lag = 0;
    index_style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index, Number*, Number*) override {
    for (Index i = 0; i < n; ++i) {
      x_l[i] = lo_ ? (*lo_)[i] : -2e19;
      x_u[i] = hi_ ? (*hi_)[i] : 2e19;
    }
    return true;
  }
  bool get_starting_point(Index n, bool init_x, Number* x, bool, Number*, Number*, Index, bool,
                          Number*) override {
    if (init_x)
      for (Index i = 0; i < n; ++i) x[i] = x_[i];
    return true;
  }
  bool eval_f(Index n, const Number* x, bool new_x, Number& obj) override {
    if (!Ensure(n, x, new_x)) return false;
    obj = value_;
    return true;
  }
  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* g) override {
    if (!Ensure(n, x, new_x)) return false;
    for (Index i = 0; i < n; ++i) g[i] = grad_[i];
    return true;
  }
  bool eval_g(Index, const Number*, bool, Index, Number*) override { return true; }
  bool eval_jac_g(Index, const Number*, bool, Index, Index, Index*, Index*, Number*) override {
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number*,
                         const Number*, Index, const Number*, const Number*, Number obj_value,
                         const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    report_.End(TerminationOf(status, report_.cancelled), SolverReturnText(status));
    // Keep the best point seen at an iteration: Ipopt's last iterate is that point except
    // after an aborted line search.
    Eigen::Map<const Eigen::VectorXd> xf(x, n);
    if (std::isfinite(obj_value) && obj_value <= best_f_) {
      x_ = xf;
      report_.final_objective = obj_value;
    } else {
      x_ = best_x_;
      report_.final_objective = best_f_;
    }
  }
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number obj_value, Number, Number,
                             Number, Number, Number, Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    report_.iterations = iter;
    report_.objective_history.push_back(obj_value);
    if (iter == 0) report_.initial_objective = obj_value;
    if (std::isfinite(obj_value) && obj_value <= best_f_ && have_current_) {
      best_f_ = obj_value;
      best_x_ = current_x_;
    }
    if (cb_ && !cb_(iter, obj_value)) {
      report_.cancelled = true;
      return false;
    }
    return true;
  }

 private:
  bool Ensure(Index n, const Number* x, bool new_x) {
    if (!new_x && have_value_) return value_ok_;
    Eigen::Map<const Eigen::VectorXd> xm(x, n);
    current_x_ = xm;
    have_current_ = true;
    const auto t0 = Clock::now();
    value_ok_ =
        f_.Evaluate(current_x_, value_, grad_) && std::isfinite(value_) && grad_.allFinite();
    report_.evaluation_s += std::chrono::duration<double>(Clock::now() - t0).count();
    ++report_.evaluations;
    have_value_ = true;
    return value_ok_;
  }

  Objective& f_;
  Eigen::VectorXd& x_;
  const Eigen::VectorXd* lo_;
  const Eigen::VectorXd* hi_;
  const IterationCallback& cb_;
  OptimizerReport& report_;
  Eigen::VectorXd grad_;
  Eigen::VectorXd current_x_;
  Eigen::VectorXd best_x_;
  double best_f_ = std::numeric_limits<double>::infinity();
  double value_ = 0.0;
  bool value_ok_ = false;
  bool have_value_ = false;
  bool have_current_ = false;
};

}  // namespace

const char* TerminationName(Termination t) {
  switch (t) {
    case Termination::kNotRun:
      return "not_run";
    case Termination::kConverged:
      return "converged";
    case Termination::kIterationLimit:
      return "iteration_limit";
    case Termination::kNoProgress:
      return "no_progress";
    case Termination::kCancelled:
      return "cancelled";
    case Termination::kStoppedEarly:
      return "stopped_early";
    case Termination::kNumericalFailure:
      return "numerical_failure";
  }
  return "numerical_failure";
}

void OptimizerReport::End(Termination t, const std::string& words) {
  termination = t;
  converged = t == Termination::kConverged;
  cancelled = t == Termination::kCancelled;
  if (status.empty()) status = words;
}

std::string OptimizerReport::BriefReport() const {
  char b[320];
  std::snprintf(b, sizeof b,
                "%s: %s (%s) after %d iterations, %d evaluations; objective %.6g -> %.6g; %.3g s",
                method == OptimizerMethod::kIpopt ? "Ipopt" : "L-BFGS",
                TerminationName(termination), status.c_str(), iterations, evaluations,
                initial_objective, final_objective, wall_s);
  return b;
}

std::string OptimizerReport::FullReport() const {
  std::string out = BriefReport() + "\n";
  char b[320];
  std::snprintf(b, sizeof b, "time: %.3g s in objective evaluations, %.3g s in the optimiser\n",
                evaluation_s, wall_s - evaluation_s);
  out += b;
  if (objective_history.size() >= 2) {
    const size_t n = objective_history.size();
    const size_t k = n - 1 - std::max<size_t>(1, (n - 1) / 10);
    std::snprintf(b, sizeof b, "last %zu iterations: objective %.6g -> %.6g (%.3g %% lower)\n",
                  n - 1 - k, objective_history[k], objective_history[n - 1],
                  objective_history[k] != 0.0
                      ? 100.0 * (1.0 - objective_history[n - 1] / objective_history[k])
                      : 0.0);
    out += b;
  }
  return out;
}

const FieldTable<OptimizerOptions>& OptimizerOptions::Fields() {
  using O = OptimizerOptions;
  static const FieldTable<O> kTable = {
      {{"tolerance", &O::tolerance, Range::Positive()}},
      {{"iterations", &O::max_iterations, 0, 100000}, {"lbfgs_memory", &O::lbfgs_memory, 1, 200}}};
  return kTable;
}

Status OptimizerOptions::Validate() const {
  return Fields().Check(*this);
}

Result<OptimizerReport> Minimize(Objective& f, Eigen::VectorXd& x, const OptimizerOptions& options,
                                 const IterationCallback& on_iteration,
                                 const Eigen::VectorXd* lower, const Eigen::VectorXd* upper) {
  JL_RETURN_IF_ERROR(options.Validate());
  if (options.method == OptimizerMethod::kLbfgs)
    return MinimizeLbfgs(f, x, options, on_iteration, lower, upper);
  return MinimizeIpopt(f, x, options, on_iteration, lower, upper);
}

Result<OptimizerReport> MinimizeIpopt(Objective& f, Eigen::VectorXd& x,
                                      const OptimizerOptions& options,
                                      const IterationCallback& on_iteration,
                                      const Eigen::VectorXd* lower, const Eigen::VectorXd* upper) {
  if (x.size() != f.Dimension())
    return Status(StatusCode::kInternal, "start point has the wrong size");
  OptimizerReport report;
  report.method = OptimizerMethod::kIpopt;
  const auto t0 = Clock::now();
  if (options.max_iterations == 0) {
    Eigen::VectorXd g(x.size());
    double v = 0.0;
    if (!f.Evaluate(x, v, g))
      return Status(StatusCode::kInternal, "objective cannot be evaluated at the start");
    report.evaluations = 1;
    report.initial_objective = report.final_objective = v;
    report.objective_history = {v};
    report.End(Termination::kNotRun, "no iterations requested");
    report.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    return report;
  }
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  app->RethrowNonIpoptException(false);
  Ipopt::SmartPtr<Ipopt::OptionsList> o = app->Options();
  o->SetIntegerValue("print_level", 0);
  o->SetStringValue("sb", "yes");
  o->SetStringValue("hessian_approximation", "limited-memory");
  o->SetIntegerValue("limited_memory_max_history", options.lbfgs_memory);
  o->SetIntegerValue("max_iter", options.max_iterations);
  o->SetNumericValue("tol", options.tolerance);
  o->SetNumericValue("acceptable_tol", options.tolerance);
  o->SetStringValue("mu_strategy", "adaptive");
  o->SetStringValue("honor_original_bounds", "yes");
  if (app->Initialize("") != Ipopt::Solve_Succeeded)
    return Status(StatusCode::kInternal, "Ipopt could not be initialised");
  Ipopt::SmartPtr<Problem> problem = new Problem(f, x, lower, upper, on_iteration, report);
  const Ipopt::ApplicationReturnStatus st =
      app->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(problem)));
  report.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  if (st == Ipopt::Invalid_Option || st == Ipopt::Internal_Error ||
      st == Ipopt::Insufficient_Memory || st == Ipopt::NonIpopt_Exception_Thrown ||
      st == Ipopt::Unrecoverable_Exception || st == Ipopt::Invalid_Problem_Definition) {
    if (report.status.empty())
      return Status(StatusCode::kInternal,
                    "Ipopt failed with status " + std::to_string(static_cast<int>(st)));
  }
  if (report.status.empty())
    report.End(Termination::kNumericalFailure,
               "ended without a solution (status " + std::to_string(static_cast<int>(st)) + ")");
  return report;
}

}  // namespace jointlab::engine
