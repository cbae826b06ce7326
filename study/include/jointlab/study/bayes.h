// The Bayesian method's model: a Gaussian process on the configurations' objective means
// (inputs scaled to [0, 1] per parameter, outputs standardised; Matern 5/2 kernel whose length
// scale and noise are chosen by the marginal likelihood), and the expected improvement.
#pragma once

#include <cstdint>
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

  /// Posterior mean and standard deviation at `p` (one row), in y's units.
  void Predict(const Eigen::RowVectorXd& p, double& mean, double& sd) const;

  double length_scale() const { return length_; }  ///< chosen length scale, input units
  double noise() const { return noise_; }          ///< chosen noise variance / signal variance

 private:
  GaussianProcess() = default;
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
/// candidate; otherwise 4000 random draws (seeded) and perturbations of the best.
std::vector<Configuration> ProposeBayesian(const StudySpec& spec,
                                           const std::vector<Configuration>& observed,
                                           const std::vector<double>& means,
                                           const std::vector<Configuration>& pending, int n,
                                           uint64_t seed);

}  // namespace jointlab::study
