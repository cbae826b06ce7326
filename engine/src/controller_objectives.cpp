// The controller room's objectives: the models a controller is trained through (in its scaled
// units), cost (7), the optimal input and the least-squares fit of the network, and the
// whitening of the preview windows. TrainController (controller.cpp) runs them.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <string>
#include <variant>

#include "fast_math.h"
#include "jointlab/check.h"
#include "jointlab/engine/controller.h"

namespace jointlab::engine {
namespace {

// The preview windows s_k = r_{k0+k} .. r_{k0+k+preview}, k = 0..L-1, as the columns of S,
// whitened (transform (s - offset)) when a transform is given.
void FillWindows(const ControllerTrajectory& t, int k0, int L, int preview,
                 const Eigen::MatrixXd& transform, const Eigen::VectorXd& offset,
                 Eigen::MatrixXd& S) {
  for (int k = 0; k < L; ++k)
    for (int j = 0; j <= preview; ++j) S(j, k) = t.r[static_cast<size_t>(k0 + k + j)];
  if (transform.size() > 0) {
    const Eigen::MatrixXd centred = S.leftCols(L).colwise() - offset;
    S.leftCols(L).noalias() = transform * centred;
  }
}

// Every trajectory's preview windows over [k0(t), k0(t) + L(t)), whitened, held between
// evaluations (they depend on the reference alone) while they take at most kWindowCacheBytes;
// beyond that each evaluation fills them again into one scratch matrix.
constexpr size_t kWindowCacheBytes = size_t{64} << 20;

// Fills `cached` with trajectory t's windows over span(t) = (k0, L) for every t, or leaves it
// empty when they would take more than kWindowCacheBytes.
template <typename Span>
void CacheWindows(const std::vector<ControllerTrajectory>& set, int preview,
                  const Eigen::MatrixXd& transform, const Eigen::VectorXd& offset, Span span,
                  std::vector<Eigen::MatrixXd>& cached) {
  size_t bytes = 0;
  for (const ControllerTrajectory& t : set)
    bytes += static_cast<size_t>(preview + 1) * static_cast<size_t>(std::max(0, span(t).second)) *
             sizeof(double);
  cached.clear();
  if (bytes > kWindowCacheBytes) return;
  cached.resize(set.size());
  for (size_t i = 0; i < set.size(); ++i) {
    const auto [k0, L] = span(set[i]);
    cached[i].resize(preview + 1, std::max(L, 0));
    if (L > 0) FillWindows(set[i], k0, L, preview, transform, offset, cached[i]);
  }
}

// The tracking term of one trajectory: returns the sum of e^2 (1 + q e^2) over the samples past
// the washout (e = yhat - r, scaled) and writes its derivative, times 2 weight norm, into dy.
double TrackingTerm(const ControllerTrajectory& t, const std::vector<double>& yhat, double q,
                    double norm, std::vector<double>& dy) {
  const double we = 2.0 * t.weight * norm;
  double err = 0.0;
  for (int k = 0; k < t.length; ++k) {
    const double e =
        k < t.washout ? 0.0 : yhat[static_cast<size_t>(k)] - t.r[static_cast<size_t>(k)];
    err += e * e * (1.0 + q * e * e);
    dy[static_cast<size_t>(k)] = we * e * (1.0 + 2.0 * q * e * e);
  }
  return err;
}

// The paper's RKNN in its own scaled units (the controller's angle_scale is the model's).
class RknnTrainingRollout final : public TrainingRollout {
 public:
  explicit RknnTrainingRollout(const RknnModel& m) : m_(m), roll_(m.shape) {
    Eigen::VectorXd z = Eigen::VectorXd::Zero(m.shape.n1 + m.shape.n2), g;
    InitialForward(m.shape, m_.theta.data(), z, x0_, g);  // every trajectory starts at rest
  }
  void Forward(const double* u, int n, double* yhat) override {
    roll_.Forward(m_.theta.data(), m_.scaling.ScaledStep(), x0_, u, n, yhat);
  }
  void Backward(const double* dy, double* du) override {
    roll_.Backward(m_.theta.data(), m_.scaling.ScaledStep(), dy, nullptr, dx0_, du);
  }

 private:
  RknnModel m_;
  RknnRollout roll_;
  Eigen::VectorXd x0_, dx0_;
};

// The linear + neural model driven by a controller at scale a: U = a u (data unit),
// yhat = (y_lin(U) + e_scale c(rate(U) / u_scale)) / a, the linear part settled at U_0 (its past
// inputs and outputs U_0), the correction from rest (rate 0 before sample 1, residual 0).
class LinearNeuralTrainingRollout final : public TrainingRollout {
 public:
  LinearNeuralTrainingRollout(const LinearNeuralModel& m, double a)
      : m_(m), a_(a), roll_(m.neural.shape) {
    Eigen::VectorXd z = Eigen::VectorXd::Zero(m.neural.shape.n1 + m.neural.shape.n2), g;
    InitialForward(m.neural.shape, m_.neural.theta.data(), z, x0_, g);
  }
  void Forward(const double* u, int n, double* yhat) override {
    const size_t N = static_cast<size_t>(n);
    U_.assign(u, u + n);
    for (double& v : U_) v *= a_;
    std::vector<double> ylin = m_.linear.SimulateHeld(U_);
    if (m_.neural_active) {
      rate_.assign(N, 0.0);
      const double k = 1.0 / (m_.Step() * m_.u_scale);
      for (size_t i = 1; i < N; ++i) rate_[i] = (U_[i] - U_[i - 1]) * k;
      corr_.resize(N);
      roll_.Forward(m_.neural.theta.data(), m_.neural.scaling.ScaledStep(), x0_, rate_.data(), n,
                    corr_.data());
      for (size_t i = 0; i < N; ++i) ylin[i] += m_.e_scale * corr_[i];
    }
    for (size_t i = 0; i < N; ++i) yhat[i] = ylin[i] / a_;
  }
  void Backward(const double* dy, double* du) override {
    const size_t N = U_.size();
    std::vector<double> dylin(dy, dy + N);
    for (double& v : dylin) v /= a_;
    std::vector<double> dU = m_.linear.SimulateFromPastAdjoint(dylin);
    if (N > 0) {
      // The held past is U_0 too: yhat_lin = S(U; past 0) + U_0 g, g the response to a past of
      // ones under zero input.
      const size_t n = static_cast<size_t>(m_.linear.order);
      const std::vector<double> g = m_.linear.SimulateFromPast(
          std::vector<double>(N, 0.0), std::vector<double>(n, 1.0), std::vector<double>(n, 1.0));
      double s = 0.0;
      for (size_t i = 0; i < N; ++i) s += dylin[i] * g[i];
      dU[0] += s;
    }
    if (m_.neural_active) {
      std::vector<double> dc(N), drate(N, 0.0);
      for (size_t i = 0; i < N; ++i) dc[i] = dylin[i] * m_.e_scale;
      roll_.Backward(m_.neural.theta.data(), m_.neural.scaling.ScaledStep(), dc.data(), nullptr,
                     dx0_, drate.data());
      const double k = 1.0 / (m_.Step() * m_.u_scale);
      for (size_t i = 1; i < N; ++i) {
        dU[i] += drate[i] * k;
        dU[i - 1] -= drate[i] * k;
      }
    }
    for (size_t i = 0; i < N; ++i) du[i] = dU[i] * a_;
  }

 private:
  LinearNeuralModel m_;
  double a_;
  RknnRollout roll_;
  Eigen::VectorXd x0_, dx0_;
  std::vector<double> U_, rate_, corr_;
};

// The grey-box joint model driven by a controller at scale a: from rest at the first input.
class JointTrainingRollout final : public TrainingRollout {
 public:
  JointTrainingRollout(const JointModel& m, double a) : m_(m), k_(a / m.angle_scale), roll_(m) {}
  void Forward(const double* u, int n, double* yhat) override {
    U_.assign(u, u + n);
    for (double& v : U_) v *= k_;
    const std::vector<double> x0 = JointInitialState(m_.drive_states, n > 0 ? U_[0] : 0.0, 0.0);
    dx0_.resize(x0.size());
    roll_.Forward(m_.theta.data(), x0.data(), U_.data(), n, yhat);
    for (int i = 0; i < n; ++i) yhat[i] /= k_;
  }
  void Backward(const double* dy, double* du) override {
    const int n = static_cast<int>(U_.size());
    dy_.assign(dy, dy + n);
    for (double& v : dy_) v /= k_;
    roll_.Backward(m_.theta.data(), dy_.data(), nullptr, dx0_.data(), du);
    // The start state p = q = u_0 follows the first input.
    if (n > 0) du[0] += dx0_[0] + dx0_[static_cast<size_t>(m_.drive_states)];
    for (int i = 0; i < n; ++i) du[i] *= k_;
  }

 private:
  JointModel m_;
  double k_;  // controller-scaled input to the model's scaled units
  JointRollout roll_;
  std::vector<double> U_, dy_, dx0_;
};

}  // namespace

std::unique_ptr<TrainingRollout> TrainingRollout::Create(const TrainingModel& model,
                                                         double angle_scale) {
  JL_DEMAND(angle_scale > 0.0 && std::isfinite(angle_scale), "a controller scale is > 0");
  if (const auto* rknn = std::get_if<RknnModel>(&model))
    return std::make_unique<RknnTrainingRollout>(*rknn);
  if (const auto* joint = std::get_if<JointModel>(&model))
    return std::make_unique<JointTrainingRollout>(*joint, angle_scale);
  return std::make_unique<LinearNeuralTrainingRollout>(std::get<LinearNeuralModel>(model),
                                                       angle_scale);
}

ControllerObjective::ControllerObjective(const TrainingModel& model, const ControllerModel& shape,
                                         std::vector<ControllerTrajectory> set,
                                         const ControllerOptions& options)
    : shape_(shape),
      set_(std::move(set)),
      o_(options),
      roll_(TrainingRollout::Create(model, shape.angle_scale)) {
  double werr = 0.0, steps = 0.0;
  int longest = 0;
  for (const ControllerTrajectory& t : set_) {
    werr += t.weight * (t.length - t.washout);
    steps += t.weight * std::max(0, t.length - 1);
    longest = std::max(longest, t.length);
  }
  err_norm_ = werr > 0 ? 1.0 / werr : 1.0;
  du_norm_ = steps > 0 ? 1.0 / steps : 1.0;
  max_out_ = shape_.max_correction > 0.0 ? shape_.max_correction / shape_.angle_scale : 0.0;
  const MlpShape s = shape_.Shape();
  S_.resize(s.inputs, longest);
  G_.resize(s.hidden, longest);
  DA_.resize(s.hidden, longest);
  u_.resize(static_cast<size_t>(longest));
  yhat_.resize(static_cast<size_t>(longest));
  dy_.resize(static_cast<size_t>(longest));
  du_.resize(static_cast<size_t>(longest));
  CacheWindows(
      set_, shape_.preview, transform_, offset_,
      [](const ControllerTrajectory& t) { return std::pair<int, int>(0, t.length); }, windows_);
}

void ControllerObjective::SetInputTransform(Eigen::MatrixXd transform, Eigen::VectorXd offset) {
  transform_ = std::move(transform);
  offset_ = std::move(offset);
  CacheWindows(
      set_, shape_.preview, transform_, offset_,
      [](const ControllerTrajectory& t) { return std::pair<int, int>(0, t.length); }, windows_);
}

void ControllerObjective::Predict(const Eigen::VectorXd& theta, size_t i, std::vector<double>& u,
                                  std::vector<double>& yhat) {
  const ControllerTrajectory& t = set_[i];
  ControllerModel c = shape_;
  c.theta = theta;
  if (transform_.size() > 0) FoldInputTransform(c.Shape(), transform_, offset_, c.theta);
  c.angle_scale = 1.0;  // trajectories are already scaled
  c.step = 1.0;
  c.max_correction = max_out_;
  c.max_rate = shape_.max_rate > 0.0 ? shape_.max_rate * shape_.step / shape_.angle_scale : 0.0;
  std::vector<double> full = c.Apply(t.r, 1.0, 0, static_cast<size_t>(t.length));
  u.assign(full.begin(), full.begin() + t.length);
  yhat.resize(u.size());
  roll_->Forward(u.data(), t.length, yhat.data());
}

std::vector<double> ControllerObjective::PredictPassThrough(size_t i) {
  const ControllerTrajectory& t = set_[i];
  std::vector<double> yhat(static_cast<size_t>(t.length));
  roll_->Forward(t.r.data(), t.length, yhat.data());
  return yhat;
}

bool ControllerObjective::Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) {
  const MlpShape s = shape_.Shape();
  const MlpView c(s, theta.data());
  grad.setZero(theta.size());
  MlpGradView gc(s, grad.data());
  const bool residual = shape_.form == ControllerForm::kResidual;
  double err = 0.0, smooth = 0.0, corr = 0.0;
  const double q = o_.emphasis / (o_.emphasis_knee * o_.emphasis_knee);
  for (const ControllerTrajectory& t : set_) {
    const int L = t.length;
    // Controller forward over the trajectory (columns of S: preview windows).
    if (windows_.empty()) FillWindows(t, 0, L, shape_.preview, transform_, offset_, S_);
    const Eigen::MatrixXd& S =
        windows_.empty() ? S_ : windows_[static_cast<size_t>(&t - set_.data())];
    G_.leftCols(L).noalias() = c.Wh * S.leftCols(L);
    G_.leftCols(L).colwise() += c.bh;
    for (int k = 0; k < L; ++k) fastmath::TanhInPlace(G_.col(k).data(), s.hidden);
    clamped_.assign(static_cast<size_t>(L), 0);
    for (int k = 0; k < L; ++k) {
      const double out = c.Wo.row(0).dot(G_.col(k)) + c.bo[0];
      const double rk = t.r[static_cast<size_t>(k)];
      double uk = (residual ? rk : 0.0) + out;
      if (max_out_ > 0.0 && std::fabs(uk - rk) > max_out_) {
        uk = rk + std::copysign(max_out_, uk - rk);
        clamped_[static_cast<size_t>(k)] = 1;
      }
      u_[static_cast<size_t>(k)] = uk;
    }
    roll_->Forward(u_.data(), L, yhat_.data());
    err += t.weight * TrackingTerm(t, yhat_, q, err_norm_, dy_);
    roll_->Backward(dy_.data(), du_.data());
    const double ws = 2.0 * o_.lambda3 * t.weight * du_norm_;
    for (int k = 0; k + 1 < L; ++k) {
      const double d = u_[static_cast<size_t>(k + 1)] - u_[static_cast<size_t>(k)];
      smooth += t.weight * d * d;
      du_[static_cast<size_t>(k + 1)] += ws * d;
      du_[static_cast<size_t>(k)] -= ws * d;
    }
    if (o_.lambda_u > 0.0) {
      const double wu = 2.0 * o_.lambda_u * t.weight * err_norm_;
      for (int k = 0; k < L; ++k) {
        const double d = u_[static_cast<size_t>(k)] - t.r[static_cast<size_t>(k)];
        corr += t.weight * d * d;
        du_[static_cast<size_t>(k)] += wu * d;
      }
    }
    // Controller reverse: dL/du_k -> weights (none through a saturated output).
    for (int k = 0; k < L; ++k)
      if (clamped_[static_cast<size_t>(k)]) du_[static_cast<size_t>(k)] = 0.0;
    Eigen::Map<const Eigen::RowVectorXd> du(du_.data(), L);
    gc.Wo.noalias() += du * G_.leftCols(L).transpose();
    gc.bo[0] += du.sum();
    for (int k = 0; k < L; ++k)
      DA_.col(k) = (c.Wo.row(0).transpose() * du_[static_cast<size_t>(k)]).array() *
                   (1.0 - G_.col(k).array().square());
    gc.Wh.noalias() += DA_.leftCols(L) * S.leftCols(L).transpose();
    gc.bh += DA_.leftCols(L).rowwise().sum();
  }
  // The weight term: toward zero, or toward the anchor (a fitted network) when one is set.
  const bool anchored = anchor_.size() == theta.size();
  f = err * err_norm_ + o_.lambda3 * smooth * du_norm_ + o_.lambda_u * corr * err_norm_ +
      o_.lambda2 * (anchored ? (theta - anchor_).squaredNorm() : theta.squaredNorm());
  grad += 2.0 * o_.lambda2 * (anchored ? Eigen::VectorXd(theta - anchor_) : theta);
  return std::isfinite(f);
}

OptimalInputObjective::OptimalInputObjective(const TrainingModel& model, double angle_scale,
                                             std::vector<ControllerTrajectory> set,
                                             const ControllerOptions& options, double max_step)
    : set_(std::move(set)),
      o_(options),
      roll_(TrainingRollout::Create(model, angle_scale)),
      max_step_(max_step) {
  double werr = 0.0, steps = 0.0;
  int longest = 0;
  for (const ControllerTrajectory& t : set_) {
    offsets_.push_back(total_);
    total_ += t.length;
    werr += t.weight * (t.length - t.washout);
    steps += t.weight * std::max(0, t.length - 1);
    longest = std::max(longest, t.length);
  }
  err_norm_ = werr > 0 ? 1.0 / werr : 1.0;
  du_norm_ = steps > 0 ? 1.0 / steps : 1.0;
  const size_t n = static_cast<size_t>(longest);
  u_.resize(n);
  yhat_.resize(n);
  dy_.resize(n);
  du_.resize(n);
}

std::vector<double> OptimalInputObjective::Predict(const Eigen::VectorXd& d, size_t i) {
  const ControllerTrajectory& t = set_[i];
  std::vector<double> u(static_cast<size_t>(t.length)), y(u.size());
  for (int k = 0; k < t.length; ++k)
    u[static_cast<size_t>(k)] = t.r[static_cast<size_t>(k)] + d[offsets_[i] + k];
  roll_->Forward(u.data(), t.length, y.data());
  return y;
}

bool OptimalInputObjective::Evaluate(const Eigen::VectorXd& d, double& f, Eigen::VectorXd& grad) {
  grad.setZero(d.size());
  const double q = o_.emphasis / (o_.emphasis_knee * o_.emphasis_knee);
  constexpr double kRatePenalty = 1e4;  // per squared excess step, against the smoothness's 1
  double err = 0.0, smooth = 0.0, excess = 0.0;
  for (size_t i = 0; i < set_.size(); ++i) {
    const ControllerTrajectory& t = set_[i];
    const int L = t.length;
    const double* di = d.data() + offsets_[i];
    double* gi = grad.data() + offsets_[i];
    for (int k = 0; k < L; ++k) u_[static_cast<size_t>(k)] = t.r[static_cast<size_t>(k)] + di[k];
    roll_->Forward(u_.data(), L, yhat_.data());
    err += t.weight * TrackingTerm(t, yhat_, q, err_norm_, dy_);
    roll_->Backward(dy_.data(), du_.data());
    for (int k = 0; k < L; ++k) gi[k] = du_[static_cast<size_t>(k)];
    const double ws = 2.0 * o_.optimal_smoothness * t.weight * du_norm_;
    const double wp = 2.0 * kRatePenalty * o_.optimal_smoothness * t.weight * du_norm_;
    for (int k = 0; k + 1 < L; ++k) {
      const double s = di[k + 1] - di[k];
      smooth += t.weight * s * s;
      gi[k + 1] += ws * s;
      gi[k] -= ws * s;
      if (max_step_ > 0.0 && std::fabs(s) > max_step_) {
        const double x = s - std::copysign(max_step_, s);
        excess += t.weight * x * x;
        gi[k + 1] += wp * x;
        gi[k] -= wp * x;
      }
    }
  }
  f = err * err_norm_ + o_.optimal_smoothness * du_norm_ * (smooth + kRatePenalty * excess);
  return std::isfinite(f) && grad.allFinite();
}

DistillObjective::DistillObjective(const ControllerModel& shape,
                                   std::vector<ControllerTrajectory> set,
                                   std::vector<std::vector<double>> targets, double lambda2,
                                   int tail, Eigen::MatrixXd transform, Eigen::VectorXd offset)
    : shape_(shape),
      set_(std::move(set)),
      targets_(std::move(targets)),
      lambda2_(lambda2),
      tail_(std::max(0, tail)),
      transform_(std::move(transform)),
      offset_(std::move(offset)) {
  double w = 0.0;
  int longest = 0;
  for (const ControllerTrajectory& t : set_) {
    w += t.weight * std::max(0, t.length - tail_ - t.washout);
    longest = std::max(longest, t.length);
  }
  norm_ = w > 0 ? 1.0 / w : 1.0;
  const MlpShape s = shape_.Shape();
  S_.resize(s.inputs, longest);
  G_.resize(s.hidden, longest);
  DA_.resize(s.hidden, longest);
  const int judged_tail = tail_;
  CacheWindows(
      set_, shape_.preview, transform_, offset_,
      [judged_tail](const ControllerTrajectory& t) {
        return std::pair<int, int>(t.washout, std::max(0, t.length - judged_tail - t.washout));
      },
      windows_);
}

bool DistillObjective::Evaluate(const Eigen::VectorXd& theta, double& f, Eigen::VectorXd& grad) {
  const MlpShape s = shape_.Shape();
  const MlpView c(s, theta.data());
  grad.setZero(theta.size());
  MlpGradView gc(s, grad.data());
  double err = 0.0;
  Eigen::RowVectorXd dout;
  for (size_t i = 0; i < set_.size(); ++i) {
    const ControllerTrajectory& t = set_[i];
    const int k0 = t.washout;
    const int L = std::max(0, t.length - tail_ - k0);  // columns: samples k0 .. k0 + L
    if (L == 0) continue;
    if (windows_.empty()) FillWindows(t, k0, L, shape_.preview, transform_, offset_, S_);
    const Eigen::MatrixXd& S = windows_.empty() ? S_ : windows_[i];
    G_.leftCols(L).noalias() = c.Wh * S.leftCols(L);
    G_.leftCols(L).colwise() += c.bh;
    for (int k = 0; k < L; ++k) fastmath::TanhInPlace(G_.col(k).data(), s.hidden);
    dout.resize(L);
    const double w = 2.0 * t.weight * norm_;
    for (int k = 0; k < L; ++k) {
      const double e =
          c.Wo.row(0).dot(G_.col(k)) + c.bo[0] - targets_[i][static_cast<size_t>(k0 + k)];
      err += t.weight * e * e;
      dout[k] = w * e;
    }
    gc.Wo.noalias() += dout * G_.leftCols(L).transpose();
    gc.bo[0] += dout.sum();
    for (int k = 0; k < L; ++k)
      DA_.col(k) = (c.Wo.row(0).transpose() * dout[k]).array() * (1.0 - G_.col(k).array().square());
    gc.Wh.noalias() += DA_.leftCols(L) * S.leftCols(L).transpose();
    gc.bh += DA_.leftCols(L).rowwise().sum();
  }
  f = err * norm_ + lambda2_ * theta.squaredNorm();
  grad += 2.0 * lambda2_ * theta;
  return std::isfinite(f);
}

void WhiteningOf(const std::vector<ControllerTrajectory>& set, int preview, int tail,
                 Eigen::MatrixXd& transform, Eigen::VectorXd& offset) {
  const int n = preview + 1;
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(n), s(n);
  Eigen::MatrixXd outer = Eigen::MatrixXd::Zero(n, n);
  double count = 0.0;
  for (const ControllerTrajectory& t : set)
    for (int k = t.washout; k < t.length - tail; ++k) {
      for (int j = 0; j < n; ++j) s[j] = t.r[static_cast<size_t>(k + j)];
      sum += s;
      outer.noalias() += s * s.transpose();
      count += 1.0;
    }
  offset = count > 0 ? Eigen::VectorXd(sum / count) : Eigen::VectorXd::Zero(n);
  Eigen::MatrixXd cov =
      count > 0 ? Eigen::MatrixXd(outer / count - offset * offset.transpose()) : outer;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(cov);
  const double top = std::max(es.eigenvalues().maxCoeff(), 1e-300);
  Eigen::VectorXd scale(n);
  for (int i = 0; i < n; ++i)
    scale[i] = 1.0 / std::sqrt(std::max(es.eigenvalues()[i], 0.0) + 1e-9 * top);
  transform = scale.asDiagonal() * es.eigenvectors().transpose();
}

void FoldInputTransform(const MlpShape& shape, const Eigen::MatrixXd& transform,
                        const Eigen::VectorXd& offset, Eigen::VectorXd& theta) {
  MlpGradView v(shape, theta.data());
  const Eigen::MatrixXd wh = v.Wh * transform;
  v.bh -= wh * offset;
  v.Wh = wh;
}

}  // namespace jointlab::engine
