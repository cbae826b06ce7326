// The Bayesian method's model: a Gaussian process on the configurations' objective means
// (inputs scaled to [0, 1] per parameter, outputs standardised; Matern 5/2 kernel whose length
// scale and noise are chosen by the marginal likelihood), and the expected improvement.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Dense>

#include "jointlab/study/study.h"

namespace jointlab::study {

/// A fitted Gaussian process. Immutable once made.
class GaussianProcess {
 public:
  /// Fits the points `x` (one row per observation, columns in [0, 1]) with values `y` (one per
  /// row, finite). The hyperparameters maximise the log marginal likelihood over a grid.
  static GaussianProcess Fit(const Eigen::MatrixXd& x, const Eigen::VectorXd& y);
  /// The same with the hyperparameters given (a length scale in input units, a noise variance
  /// over the signal's); one factorisation instead of the grid's 60.
  static GaussianProcess FitWith(const Eigen::MatrixXd& x, const Eigen::VectorXd& y,
                                 double length_scale, double noise);

  /// Posterior mean and standard deviation at `p` (one row), in y's units.
  void Predict(const Eigen::RowVectorXd& p, double& mean, double& sd) const;
  /// The same at every row of `p` at once (one triangular solve for them all): mean and sd get
  /// p.rows() values.
  void PredictMany(const Eigen::MatrixXd& p, Eigen::VectorXd& mean, Eigen::VectorXd& sd) const;

  double length_scale() const { return length_; }  ///< chosen length scale, input units
  double noise() const { return noise_; }          ///< chosen noise variance / signal variance

 private:
  GaussianProcess() = default;
  static GaussianProcess Unfitted(const Eigen::MatrixXd& x, const Eigen::VectorXd& y,
                                  Eigen::VectorXd& z);
  bool Factor(const Eigen::VectorXd& z);  ///< the kernel matrix's factor and alpha; false if none
  double Kernel(const Eigen::RowVectorXd& a, const Eigen::RowVectorXd& b) const;
  Eigen::MatrixXd x_;
  Eigen::VectorXd alpha_;
  Eigen::LLT<Eigen::MatrixXd> llt_;
  double y_mean_ = 0, y_scale_ = 1, length_ = 0.3, noise_ = 1e-6;
};

/// Expected improvement below `best` of a normal prediction (mean, sd): a minimisation.
double ExpectedImprovement(double mean, double sd, double best);

/// Where a configuration lies in [0, 1]^parameters (list values by their position in the list,
/// ranges and distributions by value, log ones by log value).
Eigen::RowVectorXd Encode(const StudySpec& spec, const Configuration& c);

/// `n` new configurations (none equal to one in `observed` or `pending`) that maximise the
/// expected improvement of a GP fitted to `observed` with objective means `means` (minimised:
/// the caller negates a maximised metric). Pending ones count as the best mean so far (the
/// "constant liar"), so a batch spreads out. Over a finite space every unseen configuration is a
/// candidate; otherwise 4000 random draws (seeded) and perturbations of the best. The GP's
/// hyperparameters are chosen once, on the observed and pending ones; each further proposal of
/// the batch refits it with them.
/// `keep_going` (may be empty) is asked between proposals and between blocks of candidates (a
/// fraction of a second apart at the largest budget); when it answers false the proposals made
/// so far are returned at once and `interrupted` (if not null) is set (a caller that stops or
/// is cancelled; it may also renew a lease there and answer true).
std::vector<Configuration> ProposeBayesian(
    const StudySpec& spec, const std::vector<Configuration>& observed,
    const std::vector<double>& means, const std::vector<Configuration>& pending, int n,
    uint64_t seed, const std::function<bool()>& keep_going = {}, bool* interrupted = nullptr);

}  // namespace jointlab::study
