#include "jointlab/engine/linear_oe.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace jointlab::engine {

namespace {

using Eigen::Index;

constexpr int kMaxOrder = 4;
// Radius given to a reflected start pole that lay on the unit circle (reflection keeps it there).
constexpr double kMaxStartRadius = 1.0 - 1e-6;
// Damping bounds (on the column-scaled problem, whose J^T J has a diagonal of at most 1).
constexpr double kMinDamping = 1e-15;
constexpr double kMaxDamping = 1e20;
// A fit whose optimum lies beyond the unit circle creeps towards it in steps halved to stay
// inside; it ends after this many such steps in a row that each lowered the cost by less than
// kPinnedDecrease (relative).
constexpr int kPinnedSteps = 5;
constexpr double kPinnedDecrease = 1e-6;

// The order the coefficient vectors support (a malformed model simulates as a lower order).
int OrderOf(const LinearOeModel& m) {
  const size_t n = std::min({static_cast<size_t>(std::max(m.order, 0)), m.b.size(), m.f.size(),
                             static_cast<size_t>(kMaxOrder)});
  return static_cast<int>(n);
}

// out[k] = sum_i b_i u[k-i] - sum_i f_i out[k-i] for k in [start, end); start >= n.
void Recur(int n, const double* b, const double* f, const double* u, double* out, Index start,
           Index end) {
  for (Index k = start; k < end; ++k) {
    double acc = 0.0;
    for (int i = 1; i <= n; ++i) acc += b[i - 1] * u[k - i] - f[i - 1] * out[k - i];
    out[k] = acc;
  }
}

// Reverse pass of Recur over [start, N) (the outputs before start fixed): dL/du[j], j in [0, N),
// from g = dL/dout. lam_k = g_k - sum_i f_i lam_{k+i}; du_j = sum_i b_i lam_{j+i}.
std::vector<double> RecurAdjoint(int n, const double* b, const double* f,
                                 const std::vector<double>& g, Index start) {
  const Index N = static_cast<Index>(g.size());
  std::vector<double> lam(g.size(), 0.0), du(g.size(), 0.0);
  for (Index k = N - 1; k >= start; --k) {
    double l = g[static_cast<size_t>(k)];
    for (int i = 1; i <= n && k + i < N; ++i) l -= f[i - 1] * lam[static_cast<size_t>(k + i)];
    lam[static_cast<size_t>(k)] = l;
  }
  for (Index j = 0; j < N; ++j) {
    double d = 0.0;
    for (int i = 1; i <= n; ++i) {
      const Index idx = j + i;
      if (idx >= start && idx < N) d += b[i - 1] * lam[static_cast<size_t>(idx)];
    }
    du[static_cast<size_t>(j)] = d;
  }
  return du;
}

// One record from its lead: yhat[0..N) and, for every k >= n, row k - n of the column-major
// block at A (leading dimension ld): [d yhat_k / d b_1..b_n, d yhat_k / d f_1..f_n,
// yhat_k - y_k]. The sensitivities obey the same filter 1/F: s_k = phi_k - sum_i f_i s_{k-i},
// phi_k = [u_{k-1..k-n}, -yhat_{k-1..k-n}], zero over the lead. Returns the sum of squared
// residuals.
double LineariseRecord(int n, const double* b, const double* f, const double* u, const double* y,
                       Index N, double* yhat, double* A, Index ld) {
  const int m = 2 * n;
  double hist[kMaxOrder][2 * kMaxOrder] = {};  // hist[i-1][c] = d yhat_{k-i} / d theta_c
  double s[2 * kMaxOrder];
  for (Index k = 0; k < std::min<Index>(n, N); ++k) yhat[k] = y[k];
  double cost = 0.0;
  for (Index k = n; k < N; ++k) {
    double acc = 0.0;
    for (int i = 1; i <= n; ++i) acc += b[i - 1] * u[k - i] - f[i - 1] * yhat[k - i];
    for (int j = 0; j < n; ++j) {
      s[j] = u[k - 1 - j];
      s[n + j] = -yhat[k - 1 - j];
    }
    for (int i = 0; i < n; ++i) {
      const double fi = f[i];
      for (int c = 0; c < m; ++c) s[c] -= fi * hist[i][c];
    }
    for (int i = n - 1; i > 0; --i)
      for (int c = 0; c < m; ++c) hist[i][c] = hist[i - 1][c];
    const Index r = k - n;
    for (int c = 0; c < m; ++c) {
      hist[0][c] = s[c];
      A[c * ld + r] = s[c];
    }
    yhat[k] = acc;
    const double e = acc - y[k];
    A[m * ld + r] = e;
    cost += e * e;
  }
  return cost;
}

// Roots of z^n + f_1 z^(n-1) + ... + f_n: eigenvalues of the companion matrix, which is upper
// Hessenberg already, from its real Schur form (1x1 blocks real roots, 2x2 blocks complex pairs).
std::vector<std::complex<double>> Roots(const double* f, int n) {
  if (n <= 0) return {};
  if (n == 1) return {std::complex<double>(-f[0], 0.0)};
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(n, n);
  for (int j = 0; j < n; ++j) C(0, j) = -f[j];
  for (int i = 1; i < n; ++i) C(i, i - 1) = 1.0;
  Eigen::RealSchur<Eigen::MatrixXd> schur(n);
  schur.computeFromHessenberg(C, Eigen::MatrixXd::Identity(n, n), false);
  std::vector<std::complex<double>> p;
  if (schur.info() != Eigen::Success) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    p.assign(static_cast<size_t>(n), std::complex<double>(nan, nan));
    return p;
  }
  const Eigen::MatrixXd& T = schur.matrixT();
  for (Index i = 0; i < n;) {
    if (i + 1 < n && T(i + 1, i) != 0.0) {  // as Eigen's EigenSolver reads a 2x2 block
      const double h = 0.5 * (T(i, i) - T(i + 1, i + 1));
      const double scale = std::max({std::abs(h), std::abs(T(i + 1, i)), std::abs(T(i, i + 1))});
      const double h0 = h / scale, t0 = T(i + 1, i) / scale, t1 = T(i, i + 1) / scale;
      const double z = scale * std::sqrt(std::abs(h0 * h0 + t0 * t1));
      p.emplace_back(T(i + 1, i + 1) + h, z);
      p.emplace_back(T(i + 1, i + 1) + h, -z);
      i += 2;
    } else {
      p.emplace_back(T(i, i), 0.0);
      ++i;
    }
  }
  return p;
}

// Largest |root| (inf if a coefficient or root is not finite).
double MaxRadius(const double* f, int n) {
  double r = 0.0;
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(f[i])) return std::numeric_limits<double>::infinity();
  for (const std::complex<double>& z : Roots(f, n)) {
    const double a = std::abs(z);
    if (!std::isfinite(a)) return std::numeric_limits<double>::infinity();
    r = std::max(r, a);
  }
  return r;
}

// Reflects the roots of F on or outside the unit circle inside (z -> 1/conj(z)); returns whether
// any was.
bool ReflectInside(double* f, int n) {
  std::vector<std::complex<double>> p = Roots(f, n);
  bool changed = false;
  for (std::complex<double>& z : p) {
    const double r = std::abs(z);
    if (r < 1.0) continue;
    changed = true;
    z = std::polar(std::min(1.0 / r, kMaxStartRadius), std::arg(z));
  }
  if (!changed) return false;
  std::vector<std::complex<double>> c(static_cast<size_t>(n) + 1, 0.0);  // monic, c[0] = 1
  c[0] = 1.0;
  for (size_t j = 0; j < p.size(); ++j)
    for (size_t i = j + 1; i > 0; --i) c[i] -= p[j] * c[i - 1];
  for (int i = 0; i < n; ++i) f[i] = c[static_cast<size_t>(i) + 1].real();
  return true;
}

// The linear map T from the coordinates the steps are taken in to theta = [b; f]: with the
// delta operator d = 1 - q^-1, B = q^-1 sum_{j<n} beta_j d^j and F = sum_{j<=n} c_j d^j, where
// c_n = 1 - sum_{j<n} c_j (F is monic in q^-1). At a high sampling rate the poles crowd near
// z = 1 and the columns of d yhat / d theta are nearly collinear; in these coordinates they are
// far apart, so the column scaling and the damping act on well-separated directions (the
// Gauss-Newton step itself is the same in any coordinates).
Eigen::MatrixXd DeltaBasis(int n) {
  auto binom = [](int a, int k) {
    if (k < 0 || k > a) return 0.0;
    double r = 1.0;
    for (int i = 1; i <= k; ++i) r = r * (a - k + i) / i;
    return r;
  };
  Eigen::MatrixXd T = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  for (int l = 0; l < n; ++l) {  // b_{l+1} = sum_j beta_j (-1)^l C(j, l)
    const double sign = l % 2 ? -1.0 : 1.0;
    for (int j = 0; j < n; ++j) T(l, j) = sign * binom(j, l);
  }
  for (int i = 1; i <= n; ++i) {  // f_i = sum_j c_j (-1)^i C(j, i), c_n eliminated
    const double sign = i % 2 ? -1.0 : 1.0;
    for (int j = 0; j < n; ++j) T(n + i - 1, n + j) = sign * (binom(j, i) - binom(n, i));
  }
  return T;
}

// argmin_d ||R d + q||^2 + lambda ||D d||^2, solved for eta = D d with Rs = R D^-1.
Eigen::VectorXd DampedStep(const Eigen::MatrixXd& Rs, const Eigen::VectorXd& q, double lambda) {
  const Index m = Rs.cols();
  Eigen::MatrixXd M(2 * m, m);
  M.topRows(m) = Rs;
  M.bottomRows(m) = std::sqrt(lambda) * Eigen::MatrixXd::Identity(m, m);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(2 * m);
  rhs.head(m) = -q;
  return M.colPivHouseholderQr().solve(rhs);
}

// R (c x c, c = A.cols()) of A = Q R by Householder reflections in place (A is overwritten).
// Unblocked: A has at most 9 columns, and each pass streams two of them.
Eigen::MatrixXd TriangularFactor(Eigen::MatrixXd& A) {
  const Index rows = A.rows(), c = A.cols(), r = std::min(rows, c);
  for (Index j = 0; j < r; ++j) {
    auto v = A.col(j).tail(rows - j);
    const double alpha = v.norm();
    if (!(alpha > 0.0)) continue;
    const double beta = v[0] > 0.0 ? -alpha : alpha;
    v[0] -= beta;  // v = x - beta e1; H = I - 2 v v^T / (v^T v) maps x to beta e1
    const double inv = 2.0 / v.squaredNorm();
    for (Index k = j + 1; k < c; ++k) {
      auto w = A.col(k).tail(rows - j);
      w -= (inv * v.dot(w)) * v;
    }
    v[0] = beta;  // the rest of v stays below the diagonal, unread
  }
  Eigen::MatrixXd R = Eigen::MatrixXd::Zero(c, c);
  for (Index j = 0; j < c; ++j)
    for (Index i = 0; i <= std::min(j, r - 1); ++i) R(i, j) = A(i, j);
  return R;
}

// The records, scaled, with the buffers a fit reuses (no allocation per sample or iteration
// beyond the small factors).
class OeProblem {
 public:
  OeProblem(int n, const std::vector<LinearOeRecord>& records, double inv_scale) : n_(n) {
    for (const LinearOeRecord& r : records) {
      std::vector<double> u(*r.u), y(*r.y);
      for (double& v : u) v *= inv_scale;
      for (double& v : y) v *= inv_scale;
      rows_ += static_cast<Index>(u.size()) - n;
      yhat_.emplace_back(u.size());
      u_.push_back(std::move(u));
      y_.push_back(std::move(y));
    }
    A_.resize(rows_, 2 * n + 1);
  }

  Index rows() const { return rows_; }
  Eigen::MatrixXd& A() { return A_; }

  // A = [u_{k-1..k-n}, -y_{k-1..k-n}, y_k] for k >= n of every record (the ARX regression).
  void ArxRows() {
    Index row = 0;
    for (size_t r = 0; r < u_.size(); ++r) {
      const Index N = static_cast<Index>(u_[r].size());
      const double* u = u_[r].data();
      const double* y = y_[r].data();
      for (Index k = n_; k < N; ++k, ++row) {
        for (int j = 0; j < n_; ++j) {
          A_(row, j) = u[k - 1 - j];
          A_(row, n_ + j) = -y[k - 1 - j];
        }
        A_(row, 2 * n_) = y[k];
      }
    }
  }

  // Sum of squared simulation errors of theta = [b; f].
  double Cost(const Eigen::VectorXd& theta) {
    const double* b = theta.data();
    const double* f = theta.data() + n_;
    double cost = 0.0;
    for (size_t r = 0; r < u_.size(); ++r) {
      const Index N = static_cast<Index>(u_[r].size());
      double* yh = yhat_[r].data();
      const double* y = y_[r].data();
      std::copy(y, y + n_, yh);
      Recur(n_, b, f, u_[r].data(), yh, n_, N);
      for (Index k = n_; k < N; ++k) cost += (yh[k] - y[k]) * (yh[k] - y[k]);
    }
    return cost;
  }

  // Cost of theta; A = [d yhat / d theta, yhat - y] over the simulated samples of every record.
  double Linearise(const Eigen::VectorXd& theta) {
    double cost = 0.0;
    Index row = 0;
    for (size_t r = 0; r < u_.size(); ++r) {
      const Index N = static_cast<Index>(u_[r].size());
      cost += LineariseRecord(n_, theta.data(), theta.data() + n_, u_[r].data(), y_[r].data(), N,
                              yhat_[r].data(), A_.data() + row, A_.rows());
      row += N - n_;
    }
    return cost;
  }

 private:
  int n_;
  Index rows_ = 0;
  std::vector<std::vector<double>> u_, y_, yhat_;
  Eigen::MatrixXd A_;
};

// Each record present, u and y of equal length > min_length - 1, finite.
Status CheckRecords(const std::vector<LinearOeRecord>& records, size_t min_length,
                    const std::string& name) {
  if (records.empty()) return Status::Invalid(name, "must hold at least one record");
  for (size_t i = 0; i < records.size(); ++i) {
    const LinearOeRecord& r = records[i];
    const std::string field = name + "[" + std::to_string(i) + "]";
    if (!r.u) return Status::Invalid(field + ".u", "is missing");
    if (!r.y) return Status::Invalid(field + ".y", "is missing");
    if (r.y->size() != r.u->size())
      return Status::Invalid(field + ".y", "has " + std::to_string(r.y->size()) +
                                               " samples where u has " +
                                               std::to_string(r.u->size()));
    if (r.u->size() < min_length)
      return Status::Invalid(field, "has " + std::to_string(r.u->size()) +
                                        " samples; needs at least " + std::to_string(min_length));
    for (size_t k = 0; k < r.u->size(); ++k) {
      if (!std::isfinite((*r.u)[k]))
        return Status::Invalid(field + ".u[" + std::to_string(k) + "]", "must be finite");
      if (!std::isfinite((*r.y)[k]))
        return Status::Invalid(field + ".y[" + std::to_string(k) + "]", "must be finite");
    }
  }
  return Status::Ok();
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

Status LinearOeOptions::Validate() const {
  if (order < 1 || order > kMaxOrder) return Status::Invalid("order", "must be an integer in 1..4");
  if (max_iterations < 1 || max_iterations > 10000)
    return Status::Invalid("max_iterations", "must be an integer in 1..10000");
  if (!std::isfinite(tolerance) || tolerance < 0.0 || tolerance >= 1.0)
    return Status::Invalid("tolerance", "must be in [0, 1)");
  if (max_order < 1 || max_order > kMaxOrder)
    return Status::Invalid("max_order", "must be an integer in 1..4");
  if (!std::isfinite(selection_margin) || selection_margin < 0.0 || selection_margin >= 1.0)
    return Status::Invalid("selection_margin", "must be in [0, 1)");
  return Status::Ok();
}

Status LinearOeModel::Validate() const {
  if (order < 1 || order > kMaxOrder) return Status::Invalid("order", "must be an integer in 1..4");
  if (b.size() != static_cast<size_t>(order))
    return Status::Invalid("b", "must hold order = " + std::to_string(order) + " values");
  if (f.size() != static_cast<size_t>(order))
    return Status::Invalid("f", "must hold order = " + std::to_string(order) + " values");
  for (size_t i = 0; i < b.size(); ++i) {
    if (!std::isfinite(b[i]))
      return Status::Invalid("b[" + std::to_string(i) + "]", "must be finite");
    if (!std::isfinite(f[i]))
      return Status::Invalid("f[" + std::to_string(i) + "]", "must be finite");
  }
  if (!std::isfinite(dt) || dt <= 0.0) return Status::Invalid("dt", "must be > 0 (s)");
  return Status::Ok();
}

std::vector<double> LinearOeModel::Simulate(const std::vector<double>& u,
                                            const std::vector<double>& y) const {
  const int n = OrderOf(*this);
  const Index N = static_cast<Index>(u.size());
  std::vector<double> yhat(u.size(), 0.0);
  for (Index k = 0; k < std::min<Index>(n, N); ++k)
    yhat[static_cast<size_t>(k)] =
        static_cast<size_t>(k) < y.size() ? y[static_cast<size_t>(k)] : 0.0;
  Recur(n, b.data(), f.data(), u.data(), yhat.data(), n, N);
  return yhat;
}

std::vector<double> LinearOeModel::SimulateAdjoint(const std::vector<double>& dl_dyhat) const {
  const int n = OrderOf(*this);
  return RecurAdjoint(n, b.data(), f.data(), dl_dyhat, n);
}

Eigen::MatrixXd LinearOeModel::SimulateJacobian(const std::vector<double>& u,
                                                const std::vector<double>& y) const {
  const int n = OrderOf(*this);
  const Index N = static_cast<Index>(u.size());
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(N, 2 * n + 1);
  if (N > n) {
    std::vector<double> yy(u.size(), 0.0), yhat(u.size());
    std::copy(y.begin(), y.begin() + static_cast<std::ptrdiff_t>(std::min(y.size(), u.size())),
              yy.begin());
    LineariseRecord(n, b.data(), f.data(), u.data(), yy.data(), N, yhat.data(), A.data() + n, N);
  }
  return A.leftCols(2 * n);
}

std::vector<double> LinearOeModel::SimulateFromPast(const std::vector<double>& u,
                                                    const std::vector<double>& u_past,
                                                    const std::vector<double>& y_past) const {
  const int n = OrderOf(*this);
  const size_t ns = static_cast<size_t>(n);
  std::vector<double> ue(ns + u.size(), 0.0), ye(ns + u.size(), 0.0);
  // ue[i], ye[i] hold the values at k = i - n.
  for (size_t i = 0; i < ns; ++i) {
    const size_t back = ns - i;  // k = -back
    if (back <= u_past.size()) ue[i] = u_past[u_past.size() - back];
    if (back <= y_past.size()) ye[i] = y_past[y_past.size() - back];
  }
  std::copy(u.begin(), u.end(), ue.begin() + static_cast<std::ptrdiff_t>(ns));
  Recur(n, b.data(), f.data(), ue.data(), ye.data(), n, static_cast<Index>(ue.size()));
  return std::vector<double>(ye.begin() + static_cast<std::ptrdiff_t>(ns), ye.end());
}

std::vector<double> LinearOeModel::SimulateHeld(const std::vector<double>& u) const {
  if (u.empty()) return {};
  const std::vector<double> past(static_cast<size_t>(OrderOf(*this)), u.front());
  return SimulateFromPast(u, past, past);
}

std::vector<double> LinearOeModel::SimulateFromPastAdjoint(
    const std::vector<double>& dl_dyhat) const {
  return RecurAdjoint(OrderOf(*this), b.data(), f.data(), dl_dyhat, 0);
}

std::vector<std::complex<double>> LinearOeModel::Poles() const {
  return Roots(f.data(), OrderOf(*this));
}

double LinearOeModel::DcGain() const {
  const int n = OrderOf(*this);
  double sb = 0.0, sf = 1.0;
  for (int i = 0; i < n; ++i) {
    sb += b[static_cast<size_t>(i)];
    sf += f[static_cast<size_t>(i)];
  }
  return sb / sf;
}

bool LinearOeModel::Stable() const {
  return MaxRadius(f.data(), OrderOf(*this)) < 1.0;
}

Result<LinearOeFit> FitLinearOe(const std::vector<LinearOeRecord>& records, double dt,
                                const LinearOeOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  JL_RETURN_IF_ERROR(o.Validate());
  if (!std::isfinite(dt) || dt <= 0.0) return Status::Invalid("dt", "must be > 0 (s)");
  JL_RETURN_IF_ERROR(CheckRecords(records, static_cast<size_t>(o.order) + 2, "records"));
  const int n = o.order, m = 2 * n;

  // One common scale for u and y (the RMS of y, else of u), nothing removed: the coefficients
  // are those of the unscaled data, and the DC gain near 1 of a position loop stays in them.
  double syy = 0.0, suu = 0.0;
  size_t total = 0;
  for (const LinearOeRecord& r : records) {
    for (double v : *r.y) syy += v * v;
    for (double v : *r.u) suu += v * v;
    total += r.u->size();
  }
  double scale = std::sqrt(syy / static_cast<double>(total));
  if (!(scale > 0.0)) scale = std::sqrt(suu / static_cast<double>(total));
  if (!(scale > 0.0) || !std::isfinite(scale))
    return Status::Invalid("records", "u and y are all zero: nothing to fit");
  const double s2 = scale * scale;
  OeProblem p(n, records, 1.0 / scale);

  LinearOeFit fit;
  LinearOeReport& rep = fit.report;
  rep.order = n;
  rep.samples = static_cast<int>(total);

  // ARX start: least squares of y_k on [u_{k-1..k-n}, -y_{k-1..k-n}].
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(m);
  {
    p.ArxRows();
    const Eigen::MatrixXd R = TriangularFactor(p.A());
    theta = R.topLeftCorner(m, m).colPivHouseholderQr().solve(R.col(m).head(m));
    if (!theta.allFinite()) theta.setZero();
  }
  rep.start_reflected = ReflectInside(theta.data() + n, n);
  if (!(MaxRadius(theta.data() + n, n) < 1.0)) {  // reflection failed: start from an FIR model
    theta.tail(n).setZero();
    rep.start_reflected = true;
  }
  // With the poles fixed, yhat is affine in b: refit b by linear least squares.
  double cost = p.Linearise(theta);
  {
    Eigen::VectorXd trial = theta;
    trial.head(n) += p.A().leftCols(n).colPivHouseholderQr().solve(-p.A().col(m));
    const double c = trial.allFinite() ? p.Cost(trial) : std::numeric_limits<double>::infinity();
    ++rep.evaluations;
    if (c < cost) {
      theta = trial;
      cost = c;
    }
  }
  rep.initial_cost = cost * s2;
  rep.cost_history.push_back(rep.initial_cost);

  // Levenberg-Marquardt on the simulation error in the delta coordinates (DeltaBasis),
  // column-scaled (Marquardt), with Nielsen's damping update. A step that would put a pole on or
  // outside the unit circle is halved until it does not; it is accepted only if it then lowers
  // the cost.
  const Eigen::MatrixXd T = DeltaBasis(n);
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> T_qr(T);
  Eigen::VectorXd D = Eigen::VectorXd::Zero(m);
  double lambda = -1.0, nu = 2.0;
  int pinned = 0;  // consecutive stability-limited steps of little gain
  bool done = false;
  while (!done && rep.iterations < o.max_iterations) {
    ++rep.iterations;
    cost = p.Linearise(theta);
    const Eigen::MatrixXd R = TriangularFactor(p.A());
    const Eigen::MatrixXd Rj = R.topLeftCorner(m, m) * T;  // J T = Q (R T)
    const Eigen::VectorXd q = R.col(m).head(m);
    for (int j = 0; j < m; ++j) D[j] = std::max(D[j], Rj.col(j).norm());
    for (int j = 0; j < m; ++j)
      if (!(D[j] > 0.0)) D[j] = 1.0;
    if (q.squaredNorm() <= o.tolerance * cost) {
      rep.status = "predicted cost decrease below tolerance";
      rep.converged = true;
      break;
    }
    const Eigen::MatrixXd Rs = Rj * D.cwiseInverse().asDiagonal();
    if (lambda < 0.0) lambda = std::max(kMinDamping, 1e-6 * Rs.colwise().squaredNorm().maxCoeff());
    const double scaled_norm = D.cwiseProduct(T_qr.solve(theta)).norm();
    while (true) {
      const Eigen::VectorXd eta = DampedStep(Rs, q, lambda);
      const Eigen::VectorXd delta = eta.cwiseQuotient(D);
      const Eigen::VectorXd step = T * delta;
      Eigen::VectorXd trial = theta + step;
      double alpha = 1.0;
      for (int h = 0; h < 40 && trial.allFinite() && !(MaxRadius(trial.data() + n, n) < 1.0); ++h) {
        alpha *= 0.5;
        trial = theta + alpha * step;
      }
      double c = std::numeric_limits<double>::infinity();
      if (trial.allFinite() && MaxRadius(trial.data() + n, n) < 1.0) {
        c = p.Cost(trial);
        ++rep.evaluations;
      }
      if (c < cost) {
        const double predicted = q.squaredNorm() - (q + alpha * (Rj * delta)).squaredNorm();
        const double rho = predicted > 0.0 ? (cost - c) / predicted : 0.5;
        const double t = 2.0 * rho - 1.0;
        lambda = std::max(kMinDamping, lambda * std::max(0.1, 1.0 - t * t * t));
        nu = 2.0;
        const double decrease = (cost - c) / cost;
        theta = trial;
        cost = c;
        rep.cost_history.push_back(cost * s2);
        pinned = alpha < 1.0 && decrease < kPinnedDecrease ? pinned + 1 : 0;
        if (decrease < o.tolerance) {
          rep.status = "relative cost decrease below tolerance";
          rep.converged = true;
          done = true;
        } else if (pinned >= kPinnedSteps) {
          rep.status = "held at the unit circle: the cost falls only as a pole approaches |z| = 1";
          done = true;
        }
        break;
      }
      if (eta.norm() <= 1e-15 * scaled_norm) {
        rep.status = "step below round-off: no stable step lowers the cost";
        rep.converged = true;
        done = true;
        break;
      }
      lambda *= nu;
      nu *= 2.0;
      if (lambda > kMaxDamping) {
        rep.status = "no stable step lowers the cost";
        rep.converged = true;
        done = true;
        break;
      }
    }
  }
  if (rep.status.empty()) rep.status = "iteration limit reached";

  fit.model.order = n;
  fit.model.b.assign(theta.data(), theta.data() + n);
  fit.model.f.assign(theta.data() + n, theta.data() + m);
  fit.model.dt = dt;
  rep.final_cost = cost * s2;
  rep.rmse = std::sqrt(rep.final_cost / static_cast<double>(total));
  rep.max_pole_radius = MaxRadius(theta.data() + n, n);
  rep.wall_s = SecondsSince(t0);
  return fit;
}

Result<double> LinearOeRmse(const LinearOeModel& model,
                            const std::vector<LinearOeRecord>& records) {
  JL_RETURN_IF_ERROR(model.Validate().WithFieldPrefix("model"));
  JL_RETURN_IF_ERROR(CheckRecords(records, static_cast<size_t>(model.order) + 1, "records"));
  double sum = 0.0;
  size_t total = 0;
  for (const LinearOeRecord& r : records) {
    const std::vector<double> yhat = model.Simulate(*r.u, *r.y);
    for (size_t k = 0; k < yhat.size(); ++k) sum += (yhat[k] - (*r.y)[k]) * (yhat[k] - (*r.y)[k]);
    total += yhat.size();
  }
  return std::sqrt(sum / static_cast<double>(total));
}

Result<LinearOeSelection> SelectLinearOe(const std::vector<LinearOeRecord>& fit,
                                         const std::vector<LinearOeRecord>& validation, double dt,
                                         const LinearOeOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  if (validation.empty() && options.order > options.max_order)
    return Status::Invalid("order", "must be <= max_order when no validation records choose it");
  const size_t longest = static_cast<size_t>(options.max_order);
  JL_RETURN_IF_ERROR(CheckRecords(fit, longest + 2, "records"));
  if (!validation.empty()) JL_RETURN_IF_ERROR(CheckRecords(validation, longest + 1, "validation"));
  LinearOeSelection sel;
  sel.chosen_on_validation = !validation.empty();
  int chosen = options.order;
  for (int n = 1; n <= options.max_order; ++n) {
    LinearOeOptions o = options;
    o.order = n;
    auto f = FitLinearOe(fit, dt, o);
    if (!f.ok()) return f.status();
    sel.fit_rmse.push_back(f->report.rmse);
    if (!validation.empty()) {
      auto v = LinearOeRmse(f->model, validation);
      if (!v.ok()) return v.status();
      sel.validation_rmse.push_back(*v);
      // A higher order must earn its place: lower by more than the margin.
      if (n == 1 || *v < sel.validation_rmse[static_cast<size_t>(chosen - 1)] *
                             (1.0 - options.selection_margin))
        chosen = n;
    }
    sel.fits.push_back(std::move(f).value());
  }
  sel.chosen = sel.fits[static_cast<size_t>(chosen - 1)];
  return sel;
}

}  // namespace jointlab::engine
