#include "jointlab/engine/rknn.h"

#include "jointlab/check.h"

#include <cmath>
#include <cstddef>
#include <string>

#include "fast_math.h"

namespace jointlab::engine {

const FieldTable<RknnShape>& RknnShape::Fields() {
  using S = RknnShape;
  static const FieldTable<S> kTable = {{},
                                       {{"states", &S::states, 1, 64},
                                        {"hidden_f", &S::hidden_f, 1, 512},
                                        {"hidden_h", &S::hidden_h, 1, 512},
                                        {"hidden_i", &S::hidden_i, 1, 512},
                                        {"n1", &S::n1, 1, 1000},
                                        {"n2", &S::n2, 1, 1000}}};
  return kTable;
}

Status RknnShape::Validate() const {
  return Fields().Check(*this);
}

Status RknnScaling::Validate() const {
  if (!std::isfinite(angle) || angle <= 0.0)
    return Status::Invalid("angle_scale", "must be > 0 (rad)");
  if (!std::isfinite(step) || step <= 0.0 || step > 1.0)
    return Status::Invalid("step", "must be in (0, 1] s");
  if (!std::isfinite(time_scale) || time_scale <= 0.0)
    return Status::Invalid("time_scale", "must be > 0 (s)");
  return Status::Ok();
}

Eigen::VectorXd InitRknnParameters(const RknnShape& s, uint64_t seed) {
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(s.ParameterCount());
  SplitMix64 rng(seed);
  InitMlp(s.i(), theta.data() + s.OffsetI(), rng, 1.0, 0.5);
  InitMlp(s.f(), theta.data() + s.OffsetF(), rng, 1.0, 0.5);
  InitMlp(s.h(), theta.data() + s.OffsetH(), rng, 1.0, 0.5);
  return theta;
}

void InitialForward(const RknnShape& s, const double* theta, const Eigen::VectorXd& z,
                    Eigen::VectorXd& x0, Eigen::VectorXd& g) {
  const MlpView i(s.i(), theta + s.OffsetI());
  g = i.Wh * z + i.bh;
  fastmath::TanhInPlace(g.data(), static_cast<int>(g.size()));
  x0 = i.Wo * g + i.bo;
}

void InitialBackward(const RknnShape& s, const double* theta, const Eigen::VectorXd& z,
                     const Eigen::VectorXd& g, const Eigen::VectorXd& dx0, double* grad) {
  const MlpView i(s.i(), theta + s.OffsetI());
  MlpGradView gi(s.i(), grad + s.OffsetI());
  gi.Wo.noalias() += dx0 * g.transpose();
  gi.bo += dx0;
  const Eigen::VectorXd da =
      ((i.Wo.transpose() * dx0).array() * (1.0 - g.array().square())).matrix();
  gi.Wh.noalias() += da * z.transpose();
  gi.bh += da;
}

RknnRollout::RknnRollout(const RknnShape& shape) : s_(shape), x_(shape.states, 1) {}

void RknnRollout::Reserve(int n) {
  if (S_.cols() >= 4 * n) return;
  const int nx = s_.states, nf = s_.hidden_f, nh = s_.hidden_h;
  S_.resize(nx, 4 * n);
  G_.resize(nf, 4 * n);
  U_.resize(4 * n);
  DA_.resize(nf, 4 * n);
  DV_.resize(nx, 4 * n);
  X_.resize(nx, n);
  GH_.resize(nh, n);
  DAH_.resize(nh, n);
  DY_.resize(n);
}

// The kernels below are written as plain loops over contiguous columns (column-major storage),
// which the compiler vectorises; Eigen's general products cost more than the work at these sizes.
// Forward and Backward are compiled twice: for the baseline x86-64 and, selected at run time,
// for CPUs with AVX2 and FMA (the same loops, wider vectors). A batch of B sequences is rolled in
// lock step, so that the B independent dependency chains of each RK4 stage overlap.
void RknnRollout::Forward(const double* theta, double hs, const Eigen::VectorXd& x0,
                          const double* u, int n, double* yhat) {
  ForwardBatch(theta, hs, x0, u, n, 1, yhat);
}

void RknnRollout::Backward(const double* theta, double hs, const double* dy, double* grad,
                           Eigen::VectorXd& dx0, double* du) {
  Eigen::MatrixXd dX0;
  BackwardBatch(theta, hs, dy, grad, dX0, du);
  dx0 = dX0.col(0);
}

void RknnRollout::ForwardBatch(const double* theta, double hs, const Eigen::MatrixXd& X0,
                               const double* u, int n, int batch, double* yhat) {
#if defined(JOINTLAB_HAVE_AVX2_KERNELS)
  if (fastmath::HaveAvx2()) return ForwardAvx2(theta, hs, X0, u, n, batch, yhat);
#endif
  ForwardImpl<false>(theta, hs, X0, u, n, batch, yhat);
}

void RknnRollout::BackwardBatch(const double* theta, double hs, const double* dy, double* grad,
                                Eigen::MatrixXd& dX0, double* du) {
#if defined(JOINTLAB_HAVE_AVX2_KERNELS)
  if (fastmath::HaveAvx2()) return BackwardAvx2(theta, hs, dy, grad, dX0, du);
#endif
  BackwardImpl<false>(theta, hs, dy, grad, dX0, du);
}

#if defined(JOINTLAB_HAVE_AVX2_KERNELS)
__attribute__((target("avx2,fma"))) void RknnRollout::ForwardAvx2(const double* theta, double hs,
                                                                  const Eigen::MatrixXd& X0,
                                                                  const double* u, int n, int batch,
                                                                  double* yhat) {
  ForwardImpl<true>(theta, hs, X0, u, n, batch, yhat);
}
__attribute__((target("avx2,fma"))) void RknnRollout::BackwardAvx2(const double* theta, double hs,
                                                                   const double* dy, double* grad,
                                                                   Eigen::MatrixXd& dX0,
                                                                   double* du) {
  BackwardImpl<true>(theta, hs, dy, grad, dX0, du);
}
#endif

template <bool kAvx2>
__attribute__((always_inline)) inline void RknnRollout::ForwardImpl(const double* theta, double hs,
                                                                    const Eigen::MatrixXd& X0,
                                                                    const double* u, int n, int B,
                                                                    double* yhat) {
  Reserve(n * B);
  n_ = n;
  b_ = B;
  const int nx = s_.states, nf = s_.hidden_f, nh = s_.hidden_h;
  const MlpView f(s_.f(), theta + s_.OffsetF());
  const MlpView h(s_.h(), theta + s_.OffsetH());
  const double* Wx = f.Wh.data();            // nf x nx, column c at Wx + c*nf
  const double* Wu = f.Wh.data() + nx * nf;  // nf
  const double* bf = f.bh.data();
  const double* Wo = f.Wo.data();  // nx x nf
  const double* bo = f.bo.data();
  const double* Hx = h.Wh.data();  // nh x nx
  const double* hb = h.bh.data();
  const double* Ho = h.Wo.data();  // 1 x nh
  const double hbo = h.bo[0];
  WoT_.resize(nf, nx);
  for (int r = 0; r < nx; ++r)
    for (int i = 0; i < nf; ++i) WoT_(i, r) = Wo[i * nx + r];
  x_ = X0;
  base_.resize(nf * B);
  v_.resize(nx * B);
  acc_.resize(nx * B);
  double* base = base_.data();
  double* vv = v_.data();
  double* acc = acc_.data();
  const double* WoT = WoT_.data();
  const double c[4] = {0.0, 0.5 * hs, 0.5 * hs, hs};
  const double w[4] = {hs / 6.0, hs / 3.0, hs / 3.0, hs / 6.0};
  for (int k = 0; k < n; ++k) {
    for (int b = 0; b < B; ++b) {
      const double* x = x_.data() + static_cast<ptrdiff_t>(b) * nx;
      const ptrdiff_t kb = static_cast<ptrdiff_t>(k) * B + b;
      double* xk = X_.data() + kb * nx;
      for (int r = 0; r < nx; ++r) xk[r] = x[r];
      double* gh = GH_.data() + kb * nh;
      for (int i = 0; i < nh; ++i) gh[i] = hb[i];
      for (int cc = 0; cc < nx; ++cc) {
        const double xc = x[cc];
        const double* col = Hx + cc * nh;
        for (int i = 0; i < nh; ++i) gh[i] += col[i] * xc;
      }
      fastmath::TanhIn<kAvx2>(gh, nh);
      double y = hbo;
      for (int i = 0; i < nh; ++i) y += Ho[i] * gh[i];
      yhat[kb] = y;
      const double uk = u[kb];
      double* bs = base + static_cast<ptrdiff_t>(b) * nf;
      for (int i = 0; i < nf; ++i) bs[i] = bf[i] + Wu[i] * uk;
      double* ac = acc + static_cast<ptrdiff_t>(b) * nx;
      for (int r = 0; r < nx; ++r) ac[r] = 0.0;
    }
    for (int q = 0; q < 4; ++q) {
      for (int b = 0; b < B; ++b) {
        const double* x = x_.data() + static_cast<ptrdiff_t>(b) * nx;
        double* v = vv + static_cast<ptrdiff_t>(b) * nx;
        double* ac = acc + static_cast<ptrdiff_t>(b) * nx;
        const ptrdiff_t col = (4 * static_cast<ptrdiff_t>(k) + q) * B + b;
        double* sq = S_.data() + col * nx;
        for (int r = 0; r < nx; ++r) sq[r] = q == 0 ? x[r] : x[r] + c[q] * v[r];
        double* g = G_.data() + col * nf;
        const double* bs = base + static_cast<ptrdiff_t>(b) * nf;
        for (int i = 0; i < nf; ++i) g[i] = bs[i];
        for (int cc = 0; cc < nx; ++cc) {
          const double sc = sq[cc];
          const double* wc = Wx + cc * nf;
          for (int i = 0; i < nf; ++i) g[i] += wc[i] * sc;
        }
        fastmath::TanhIn<kAvx2>(g, nf);
        for (int r = 0; r < nx; ++r) {
          const double* wr = WoT + r * nf;
          double a = bo[r];
          for (int i = 0; i < nf; ++i) a += wr[i] * g[i];
          v[r] = a;
          ac[r] += w[q] * a;
        }
        U_[col] = u[static_cast<ptrdiff_t>(k) * B + b];
      }
    }
    for (int b = 0; b < B; ++b) {
      double* x = x_.data() + static_cast<ptrdiff_t>(b) * nx;
      const double* ac = acc + static_cast<ptrdiff_t>(b) * nx;
      for (int r = 0; r < nx; ++r) x[r] += ac[r];
    }
  }
}

template <bool kAvx2>
__attribute__((always_inline)) inline void RknnRollout::BackwardImpl(const double* theta, double hs,
                                                                     const double* dy, double* grad,
                                                                     Eigen::MatrixXd& dX0,
                                                                     double* du) {
  const int n = n_, B = b_, nx = s_.states, nf = s_.hidden_f, nh = s_.hidden_h;
  const MlpView f(s_.f(), theta + s_.OffsetF());
  const MlpView h(s_.h(), theta + s_.OffsetH());
  const double* Wx = f.Wh.data();
  const double* Wu = f.Wh.data() + nx * nf;
  const double* WoT = WoT_.data();  // from Forward
  const double* Hx = h.Wh.data();
  const double* Ho = h.Wo.data();
  dX0.setZero(nx, B);  // holds dL/dx_{k+1} per sequence during the sweep, dL/dx_0 at its end
  lam_next_.resize(nx * B);
  ds_.resize(nx * B);
  du_k_.resize(B);
  double* lam_all = dX0.data();
  double* lam_next_all = lam_next_.data();
  double* ds_all = ds_.data();
  const double w[4] = {hs / 6.0, hs / 3.0, hs / 3.0, hs / 6.0};
  const double c[4] = {0.0, 0.5 * hs, 0.5 * hs, hs};
  for (int k = n - 1; k >= 0; --k) {
    for (int b = 0; b < B; ++b) {
      const double* lam = lam_all + static_cast<ptrdiff_t>(b) * nx;
      double* lam_next = lam_next_all + static_cast<ptrdiff_t>(b) * nx;
      double* ds = ds_all + static_cast<ptrdiff_t>(b) * nx;
      for (int r = 0; r < nx; ++r) {
        lam_next[r] = lam[r];
        ds[r] = 0.0;
      }
      du_k_[b] = 0.0;
    }
    // Through the RK4 step: x_{k+1} = x_k + sum_q w_q v_q, s_q = x_k + c_q v_{q-1}.
    for (int q = 3; q >= 0; --q) {
      for (int b = 0; b < B; ++b) {
        const double* lam = lam_all + static_cast<ptrdiff_t>(b) * nx;
        double* lam_next = lam_next_all + static_cast<ptrdiff_t>(b) * nx;
        double* ds = ds_all + static_cast<ptrdiff_t>(b) * nx;
        const ptrdiff_t col = (4 * static_cast<ptrdiff_t>(k) + q) * B + b;
        double* dv = DV_.data() + col * nx;
        for (int r = 0; r < nx; ++r) dv[r] = w[q] * lam[r] + (q < 3 ? c[q + 1] * ds[r] : 0.0);
        const double* g = G_.data() + col * nf;
        double* da = DA_.data() + col * nf;
        for (int i = 0; i < nf; ++i) da[i] = 0.0;
        for (int r = 0; r < nx; ++r) {
          const double d = dv[r];
          const double* wr = WoT + r * nf;
          for (int i = 0; i < nf; ++i) da[i] += wr[i] * d;
        }
        for (int i = 0; i < nf; ++i) da[i] *= 1.0 - g[i] * g[i];
        for (int cc = 0; cc < nx; ++cc) {
          const double* wc = Wx + cc * nf;
          double a = 0.0;
          for (int i = 0; i < nf; ++i) a += wc[i] * da[i];
          ds[cc] = a;
          lam_next[cc] += a;
        }
        double a = 0.0;
        for (int i = 0; i < nf; ++i) a += Wu[i] * da[i];
        du_k_[b] += a;
      }
    }
    // Output network at x_k.
    for (int b = 0; b < B; ++b) {
      const ptrdiff_t kb = static_cast<ptrdiff_t>(k) * B + b;
      double* lam = lam_all + static_cast<ptrdiff_t>(b) * nx;
      double* lam_next = lam_next_all + static_cast<ptrdiff_t>(b) * nx;
      DY_[kb] = dy[kb];
      const double* gh = GH_.data() + kb * nh;
      double* dah = DAH_.data() + kb * nh;
      for (int i = 0; i < nh; ++i) dah[i] = Ho[i] * dy[kb] * (1.0 - gh[i] * gh[i]);
      for (int cc = 0; cc < nx; ++cc) {
        const double* col = Hx + cc * nh;
        double a = 0.0;
        for (int i = 0; i < nh; ++i) a += col[i] * dah[i];
        lam_next[cc] += a;
      }
      for (int r = 0; r < nx; ++r) lam[r] = lam_next[r];
      if (du) du[kb] = du_k_[b];
    }
  }
  if (grad == nullptr) return;  // only dL/dx0 and dL/du wanted
  // Batched weight gradients over every step and stage of every sequence.
  const int m = 4 * n * B, mk = n * B;
  MlpGradView gf(s_.f(), grad + s_.OffsetF());
  gf.Wh.leftCols(nx).noalias() += DA_.leftCols(m) * S_.leftCols(m).transpose();
  gf.Wh.col(nx).noalias() += DA_.leftCols(m) * U_.head(m);
  gf.bh += DA_.leftCols(m).rowwise().sum();
  gf.Wo.noalias() += DV_.leftCols(m) * G_.leftCols(m).transpose();
  gf.bo += DV_.leftCols(m).rowwise().sum();
  MlpGradView gh(s_.h(), grad + s_.OffsetH());
  gh.Wo.noalias() += DY_.head(mk) * GH_.leftCols(mk).transpose();
  gh.bo[0] += DY_.head(mk).sum();
  gh.Wh.noalias() += DAH_.leftCols(mk) * X_.leftCols(mk).transpose();
  gh.bh += DAH_.leftCols(mk).rowwise().sum();
}

std::vector<double> RknnModel::Simulate(const std::vector<double>& u, const std::vector<double>& y,
                                        size_t start, size_t n) const {
  JL_DEMAND(start >= static_cast<size_t>(std::max(shape.n1, shape.n2)),
            "a simulation starts after the regression vector's lead");
  JL_DEMAND(start + n <= u.size() && start <= y.size(), "u and y cover the simulated samples");
  JL_DEMAND(scaling.angle > 0 && theta.size() == shape.ParameterCount(),
            "the model's scaling and weights are set");
  const double a = scaling.angle;
  Eigen::VectorXd z(shape.n1 + shape.n2), x0, g;
  for (int j = 0; j < shape.n1; ++j)
    z[j] = u[start - static_cast<size_t>(shape.n1) + static_cast<size_t>(j)] / a;
  for (int j = 0; j < shape.n2; ++j)
    z[shape.n1 + j] = y[start - static_cast<size_t>(shape.n2) + static_cast<size_t>(j)] / a;
  InitialForward(shape, theta.data(), z, x0, g);
  std::vector<double> us(n), yhat(n);
  for (size_t k = 0; k < n; ++k) us[k] = u[start + k] / a;
  RknnRollout roll(shape);
  roll.Forward(theta.data(), scaling.ScaledStep(), x0, us.data(), static_cast<int>(n), yhat.data());
  for (double& v : yhat) v *= a;
  return yhat;
}

}  // namespace jointlab::engine
