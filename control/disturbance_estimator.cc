#include "control/disturbance_estimator.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include <Eigen/LU>

#include "control/discretization.h"

namespace shipctl::control {
namespace {

using Matrix32d = Eigen::Matrix<double, 3, 2>;

// Longest RK4 sub-step, s: well below the fastest time constant (sway, 1 s).
constexpr double kMaxSubstep = 0.125;

// nu-part of ShipDynamics with the total input-channel force w = tau + d.
Vector3d VelocityDynamics(const ShipParams& p, const Vector3d& nu, const Vector2d& w) {
  const double u = nu[0], v = nu[1], r = nu[2];
  return Vector3d((p.m22 * v * r - p.d11 * u + w[0]) / p.m11, (-p.m11 * u * r - p.d22 * v) / p.m22,
                  ((p.m11 - p.m22) * u * v - p.d33 * r + w[1]) / p.m33);
}

// d(VelocityDynamics)/d nu.
Matrix3d VelocityJacobian(const ShipParams& p, const Vector3d& nu) {
  const double u = nu[0], v = nu[1], r = nu[2];
  Matrix3d g;
  g << -p.d11 / p.m11, p.m22 * r / p.m11, p.m22 * v / p.m11,   //
      -p.m11 * r / p.m22, -p.d22 / p.m22, -p.m11 * u / p.m22,  //
      (p.m11 - p.m22) * v / p.m33, (p.m11 - p.m22) * u / p.m33, -p.d33 / p.m33;
  return g;
}

// Integrates nu over dt with the force w held, and the sensitivity
// S = d nu(dt) / d w (variational equation S' = G(nu) S + M^-1 F, S(0) = 0).
// `n` RK4 substeps (SubstepCount: bounded).
void IntegrateVelocity(const ShipParams& p, const Vector3d& nu0, const Vector2d& w, double dt,
                       int n, Vector3d* nu_out, Matrix32d* s_out) {
  Matrix32d bm = Matrix32d::Zero();
  bm(0, 0) = 1.0 / p.m11;
  bm(2, 1) = 1.0 / p.m33;
  const double h = dt / n;
  Vector3d nu = nu0;
  Matrix32d s = Matrix32d::Zero();
  for (int i = 0; i < n; ++i) {
    const Vector3d k1 = VelocityDynamics(p, nu, w);
    const Matrix32d l1 = VelocityJacobian(p, nu) * s + bm;
    const Vector3d n2 = nu + 0.5 * h * k1;
    const Matrix32d s2 = s + 0.5 * h * l1;
    const Vector3d k2 = VelocityDynamics(p, n2, w);
    const Matrix32d l2 = VelocityJacobian(p, n2) * s2 + bm;
    const Vector3d n3 = nu + 0.5 * h * k2;
    const Matrix32d s3 = s + 0.5 * h * l2;
    const Vector3d k3 = VelocityDynamics(p, n3, w);
    const Matrix32d l3 = VelocityJacobian(p, n3) * s3 + bm;
    const Vector3d n4 = nu + h * k3;
    const Matrix32d s4 = s + h * l3;
    const Vector3d k4 = VelocityDynamics(p, n4, w);
    const Matrix32d l4 = VelocityJacobian(p, n4) * s4 + bm;
    nu += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    s += (h / 6.0) * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
  }
  *nu_out = nu;
  *s_out = s;
}

// Eq. 15 on the surge and yaw rows: solves [B_u; B_r] d = [e_u; e_r]. With
// the Euler B_hat (zero sway row) this is exactly (B^T B)^-1 B^T e. With the
// exact sensitivity the sway row is not zero (d_r reaches v through r within
// the interval), but it is left out: v is the component observers get least
// accurately (it also absorbs any unmodelled current) and, in m/s next to
// rad/s, it would dominate an unweighted fit.
Vector2d FitInputChannels(const Matrix32d& b, const Vector3d& e) {
  Eigen::Matrix2d b2;
  b2 << b(0, 0) * kInputScale, b(0, 1) * kInputScale, b(2, 0) * kInputScale, b(2, 1) * kInputScale;
  return kInputScale * b2.partialPivLu().solve(Vector2d(e[0], e[2]));
}

}  // namespace

absl::Status DisturbanceEstimatorConfig::Validate() const {
  if (absl::Status s = ship.Validate(); !s.ok()) return s;
  if (!std::isfinite(lowpass_time_constant_s) || lowpass_time_constant_s < 0) {
    return absl::InvalidArgumentError("estimator: low-pass time constant must be finite, >= 0");
  }
  return absl::OkStatus();
}

DisturbanceEstimator::DisturbanceEstimator(const DisturbanceEstimatorConfig& config)
    : config_(config) {}

void DisturbanceEstimator::Reset() {
  estimate_.setZero();
  raw_.setZero();
  prediction_.setZero();
}

absl::StatusOr<Vector2d> DisturbanceEstimator::Update(const Vector3d& nu_prev, const Vector3d& nu,
                                                      const Vector2d& applied_prev, double dt) {
  if (!std::isfinite(dt) || dt <= 0) {
    return absl::InvalidArgumentError("estimator: dt must be finite and > 0");
  }
  if (!nu_prev.allFinite() || !nu.allFinite() || !applied_prev.allFinite()) {
    return absl::InvalidArgumentError("estimator: velocities and input must be finite");
  }
  // Bounded work: a span above kMaxIntegrationSpanS is rejected here.
  const absl::StatusOr<int> substeps = SubstepCount(dt, kMaxSubstep);
  if (!substeps.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("estimator: dt ", dt, " s is above ", kMaxIntegrationSpanS, " s"));
  }
  const ShipParams& p = config_.ship;
  Vector3d nu_m;
  Vector2d d;
  if (config_.discretization == Discretization::kEuler) {
    // nu_m = A_hat(nu_{k-1}) nu_{k-1} + B_hat tau_{k-1}, B_hat = dt M^-1 F.
    nu_m = nu_prev + dt * VelocityDynamics(p, nu_prev, applied_prev);
    Matrix32d b_hat = Matrix32d::Zero();
    b_hat(0, 0) = dt / p.m11;
    b_hat(2, 1) = dt / p.m33;
    d = FitInputChannels(b_hat, nu - nu_m);
  } else {
    Matrix32d sens;
    IntegrateVelocity(p, nu_prev, applied_prev, dt, *substeps, &nu_m, &sens);
    d = FitInputChannels(sens, nu - nu_m);
    // One Gauss-Newton refinement around the first estimate.
    Vector3d nu_d;
    IntegrateVelocity(p, nu_prev, applied_prev + d, dt, *substeps, &nu_d, &sens);
    d += FitInputChannels(sens, nu - nu_d);
  }
  Vector2d estimate = d;
  if (config_.lowpass_time_constant_s > 0) {
    const double alpha = 1.0 - std::exp(-dt / config_.lowpass_time_constant_s);
    estimate = estimate_ + alpha * (d - estimate_);
  }
  if (!nu_m.allFinite() || !d.allFinite() || !estimate.allFinite()) {
    return absl::InvalidArgumentError("estimator: the estimate would not be finite");
  }
  prediction_ = nu_m;
  raw_ = d;
  estimate_ = estimate;
  return estimate_;
}

namespace {
// The positional layout (state_codec.h), in the order RestoreState reads.
void Put(StateWriter& w, const DisturbanceEstimatorState& s) {
  w.Put(s.estimate);
  w.Put(s.raw);
  w.Put(s.prediction);
}
}  // namespace

DisturbanceEstimatorState DisturbanceEstimator::GetState() const {
  DisturbanceEstimatorState s;
  s.estimate = estimate_;
  s.raw = raw_;
  s.prediction = prediction_;
  return s;
}

absl::Status DisturbanceEstimator::SetState(const DisturbanceEstimatorState& s) {
  std::vector<double> v;
  StateWriter w(&v);
  Put(w, s);
  StateReader r(v);
  return RestoreState(r);
}

void DisturbanceEstimator::SaveState(StateWriter& w) const { Put(w, GetState()); }

absl::Status DisturbanceEstimator::RestoreState(StateReader& r) {
  Vector2d estimate, raw;
  Vector3d prediction;
  r.Get(&estimate);
  r.Get(&raw);
  r.Get(&prediction);
  if (!r.ok()) return r.Finish();
  if (!estimate.allFinite() || !raw.allFinite() || !prediction.allFinite()) {
    return absl::InvalidArgumentError("estimator: restored state is not finite");
  }
  estimate_ = estimate;
  raw_ = raw;
  prediction_ = prediction;
  return absl::OkStatus();
}

}  // namespace shipctl::control
