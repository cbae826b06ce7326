#include "jointlab/study/bayes.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "sampling.h"

namespace jointlab::study {

using nlohmann::json;

double GaussianProcess::Kernel(const Eigen::RowVectorXd& a, const Eigen::RowVectorXd& b) const {
  const double r = (a - b).norm() / length_;
  const double s5 = std::sqrt(5.0) * r;
  return (1.0 + s5 + 5.0 / 3.0 * r * r) * std::exp(-s5);  // Matern 5/2, unit variance
}

// A process on x with y's mean and sample deviation (1 when not known) and no factor yet; z is
// y standardised by them.
GaussianProcess GaussianProcess::Unfitted(const Eigen::MatrixXd& x, const Eigen::VectorXd& y,
                                          Eigen::VectorXd& z) {
  GaussianProcess g;
  g.llt_.compute(Eigen::MatrixXd(0, 0));  // an LLT is only copied once it has computed
  g.x_ = x;
  const Eigen::Index m = x.rows();
  g.y_mean_ = m > 0 ? y.mean() : 0.0;
  double var = 0;
  for (Eigen::Index i = 0; i < m; ++i) var += (y(i) - g.y_mean_) * (y(i) - g.y_mean_);
  g.y_scale_ = m > 1 && var > 0 ? std::sqrt(var / static_cast<double>(m - 1)) : 1.0;
  z = (y.array() - g.y_mean_) / g.y_scale_;
  return g;
}

bool GaussianProcess::Factor(const Eigen::VectorXd& z) {
  const Eigen::Index m = x_.rows();
  Eigen::MatrixXd k(m, m);
  for (Eigen::Index i = 0; i < m; ++i)
    for (Eigen::Index j = 0; j <= i; ++j) k(i, j) = k(j, i) = Kernel(x_.row(i), x_.row(j));
  k.diagonal().array() += noise_;
  llt_.compute(k);
  if (llt_.info() != Eigen::Success) return false;
  alpha_ = llt_.solve(z);
  return true;
}

GaussianProcess GaussianProcess::Fit(const Eigen::MatrixXd& x, const Eigen::VectorXd& y) {
  Eigen::VectorXd z;
  const GaussianProcess start = Unfitted(x, y, z);
  GaussianProcess best = start;
  double best_lml = -std::numeric_limits<double>::infinity();
  bool any = false;
  for (double length : {0.05, 0.08, 0.12, 0.18, 0.27, 0.4, 0.6, 0.9, 1.4, 2.0}) {
    for (double noise : {1e-6, 1e-4, 1e-3, 1e-2, 0.05, 0.2}) {
      GaussianProcess g = start;  // not best: its factor need not be copied 60 times
      g.length_ = length;
      g.noise_ = noise;
      if (!g.Factor(z)) continue;
      const Eigen::MatrixXd l = g.llt_.matrixL();
      const double lml = -0.5 * z.dot(g.alpha_) - l.diagonal().array().log().sum();
      if (!std::isfinite(lml) || (any && lml <= best_lml)) continue;
      best_lml = lml;
      best = std::move(g);
      any = true;
    }
  }
  return best;
}

GaussianProcess GaussianProcess::FitWith(const Eigen::MatrixXd& x, const Eigen::VectorXd& y,
                                         double length_scale, double noise) {
  Eigen::VectorXd z;
  GaussianProcess g = Unfitted(x, y, z);
  g.length_ = length_scale;
  g.noise_ = noise;
  if (x.rows() == 0) return g;
  if (!g.Factor(z)) return Fit(x, y);  // the grid finds one that factors
  return g;
}

void GaussianProcess::PredictMany(const Eigen::MatrixXd& p, Eigen::VectorXd& mean,
                                  Eigen::VectorXd& sd) const {
  const Eigen::Index m = x_.rows(), c = p.rows();
  mean.resize(c);
  sd.resize(c);
  if (m == 0 || alpha_.size() != m) {
    mean.setConstant(y_mean_);
    sd.setConstant(y_scale_);
    return;
  }
  Eigen::MatrixXd ks(m, c);
  for (Eigen::Index j = 0; j < c; ++j)
    for (Eigen::Index i = 0; i < m; ++i) ks(i, j) = Kernel(p.row(j), x_.row(i));
  const Eigen::VectorXd mu = ks.transpose() * alpha_;
  llt_.matrixL().solveInPlace(ks);  // L^-1 k: the variance is 1 - its squared norm
  for (Eigen::Index j = 0; j < c; ++j) {
    const double var = std::max(1e-12, 1.0 - ks.col(j).squaredNorm());
    mean(j) = y_mean_ + y_scale_ * mu(j);
    sd(j) = y_scale_ * std::sqrt(var);
  }
}

void GaussianProcess::Predict(const Eigen::RowVectorXd& p, double& mean, double& sd) const {
  const Eigen::Index m = x_.rows();
  if (m == 0 || alpha_.size() != m) {
    mean = y_mean_;
    sd = y_scale_;
    return;
  }
  Eigen::VectorXd ks(m);
  for (Eigen::Index i = 0; i < m; ++i) ks(i) = Kernel(p, x_.row(i));
  const double mu = ks.dot(alpha_);
  const double var = std::max(1e-12, 1.0 - ks.dot(llt_.solve(ks)));
  mean = y_mean_ + y_scale_ * mu;
  sd = y_scale_ * std::sqrt(var);
}

double ExpectedImprovement(double mean, double sd, double best) {
  if (!(sd > 0)) return std::max(0.0, best - mean);
  const double z = (best - mean) / sd;
  const double pdf = std::exp(-0.5 * z * z) / std::sqrt(2.0 * M_PI);
  const double cdf = 0.5 * std::erfc(-z / std::sqrt(2.0));
  return (best - mean) * cdf + sd * pdf;
}

Eigen::RowVectorXd Encode(const StudySpec& spec, const Configuration& c) {
  Eigen::RowVectorXd e(static_cast<Eigen::Index>(spec.parameters.size()));
  for (size_t i = 0; i < spec.parameters.size(); ++i) {
    const Domain& d = spec.parameters[i].domain;
    const json& v = i < c.values.size() ? c.values[i] : json(nullptr);
    double u = 0.5;
    switch (d.kind) {
      case Domain::Kind::kValues:
      case Domain::Kind::kChoice:
      case Domain::Kind::kRange: {
        const std::vector<json> g = d.GridValues();
        const auto it = std::find(g.begin(), g.end(), v);
        if (it != g.end() && g.size() > 1)
          u = static_cast<double>(it - g.begin()) / static_cast<double>(g.size() - 1);
        break;
      }
      case Domain::Kind::kUniform:
      case Domain::Kind::kInt:
        if (v.is_number()) u = (v.get<double>() - d.lo) / (d.hi - d.lo);
        break;
      case Domain::Kind::kLogUniform:
        if (v.is_number() && v.get<double>() > 0)
          u = (std::log(v.get<double>()) - std::log(d.lo)) / (std::log(d.hi) - std::log(d.lo));
        break;
    }
    e(static_cast<Eigen::Index>(i)) = std::clamp(u, 0.0, 1.0);
  }
  return e;
}

namespace {

// Every configuration of a finite space (at most `limit`; empty when it has more).
std::vector<Configuration> Enumerate(const StudySpec& spec, size_t limit) {
  std::vector<std::vector<json>> axes;
  double size = 1;
  for (const Parameter& p : spec.parameters) {
    axes.push_back(detail::AllValues(p.domain));
    if (axes.back().empty()) return {};  // a continuous parameter
    size *= static_cast<double>(axes.back().size());
  }
  if (size > static_cast<double>(limit) || axes.empty()) return {};
  std::vector<Configuration> out;
  std::vector<size_t> at(axes.size(), 0);
  for (;;) {
    Configuration c;
    for (size_t i = 0; i < axes.size(); ++i) c.values.push_back(axes[i][at[i]]);
    out.push_back(std::move(c));
    size_t k = axes.size();
    for (;;) {
      if (k == 0) return out;
      --k;
      if (++at[k] < axes[k].size()) break;
      at[k] = 0;
    }
  }
}

bool Contains(const std::vector<Configuration>& v, const Configuration& c) {
  return std::find(v.begin(), v.end(), c) != v.end();
}

}  // namespace

std::vector<Configuration> ProposeBayesian(const StudySpec& spec,
                                           const std::vector<Configuration>& observed,
                                           const std::vector<double>& means,
                                           const std::vector<Configuration>& pending, int n,
                                           uint64_t seed, const std::function<bool()>& keep_going,
                                           bool* interrupted) {
  if (interrupted) *interrupted = false;
  std::mt19937_64 rng(seed * 0xD1B54A32D192ED03ull + 7);
  std::vector<Configuration> candidates = Enumerate(spec, 20000);
  size_t best_i = 0;
  for (size_t i = 1; i < means.size(); ++i)
    if (means[i] < means[best_i]) best_i = i;
  if (candidates.empty()) {
    for (int k = 0; k < 4000; ++k) {
      Configuration c;
      for (const Parameter& p : spec.parameters) c.values.push_back(detail::Draw(p.domain, rng));
      candidates.push_back(std::move(c));
    }
    // Around the best so far: one parameter drawn anew at a time.
    for (int k = 0; k < 1000 && !observed.empty(); ++k) {
      Configuration c = observed[best_i];
      const size_t i = static_cast<size_t>(rng() % spec.parameters.size());
      c.values[i] = detail::Draw(spec.parameters[i].domain, rng);
      candidates.push_back(std::move(c));
    }
  }
  std::vector<Configuration> xs = observed;
  std::vector<double> ys = means;
  const double liar = means.empty() ? 0.0 : means[best_i];
  for (const Configuration& p : pending) {
    xs.push_back(p);
    ys.push_back(liar);
  }
  std::vector<Configuration> chosen;
  auto go_on = [&] {
    if (!keep_going || keep_going()) return true;
    if (interrupted) *interrupted = true;
    return false;
  };
  // Candidates encoded once, in blocks: each block is one triangular solve (m x block).
  constexpr Eigen::Index kBlock = 1024;
  Eigen::MatrixXd enc(static_cast<Eigen::Index>(candidates.size()),
                      static_cast<Eigen::Index>(spec.parameters.size()));
  for (size_t i = 0; i < candidates.size(); ++i)
    enc.row(static_cast<Eigen::Index>(i)) = Encode(spec, candidates[i]);
  std::vector<char> taken(candidates.size(), 0);
  for (size_t i = 0; i < candidates.size(); ++i) taken[i] = Contains(xs, candidates[i]) ? 1 : 0;
  double length = -1, noise = -1;
  while (static_cast<int>(chosen.size()) < n) {
    if (!go_on()) break;
    Eigen::MatrixXd x(static_cast<Eigen::Index>(xs.size()),
                      static_cast<Eigen::Index>(spec.parameters.size()));
    Eigen::VectorXd y(static_cast<Eigen::Index>(xs.size()));
    for (size_t i = 0; i < xs.size(); ++i) {
      x.row(static_cast<Eigen::Index>(i)) = Encode(spec, xs[i]);
      y(static_cast<Eigen::Index>(i)) = ys[i];
    }
    const GaussianProcess gp =
        length > 0 ? GaussianProcess::FitWith(x, y, length, noise) : GaussianProcess::Fit(x, y);
    length = gp.length_scale();
    noise = gp.noise();
    const double best = means.empty() ? 0.0 : means[best_i];
    double top = -1, top_sd = -1;
    Eigen::Index pick = -1;
    bool stopped = false;
    Eigen::VectorXd mu, sd;
    for (Eigen::Index b = 0; b < enc.rows(); b += kBlock) {
      if (b > 0 && !go_on()) {
        stopped = true;
        break;
      }
      const Eigen::Index len = std::min(kBlock, enc.rows() - b);
      gp.PredictMany(enc.middleRows(b, len), mu, sd);
      for (Eigen::Index j = 0; j < len; ++j) {
        if (taken[static_cast<size_t>(b + j)]) continue;
        const double ei = ExpectedImprovement(mu(j), sd(j), best);
        if (ei > top || (ei == top && sd(j) > top_sd)) {
          top = ei;
          top_sd = sd(j);
          pick = b + j;
        }
      }
    }
    if (stopped || pick < 0) break;  // stopped, or the space is exhausted
    const Configuration& c = candidates[static_cast<size_t>(pick)];
    chosen.push_back(c);
    xs.push_back(c);
    ys.push_back(liar);
    // Equal candidates (a perturbation may repeat a draw) are all taken now.
    for (size_t i = 0; i < candidates.size(); ++i)
      if (!taken[i] && candidates[i] == c) taken[i] = 1;
  }
  return chosen;
}

}  // namespace jointlab::study
