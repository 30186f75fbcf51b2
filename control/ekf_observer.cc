#include "control/ekf_observer.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <variant>
#include <vector>

#include "absl/strings/str_cat.h"
#include <Eigen/Cholesky>

#include "control/angles.h"
#include "control/discretization.h"
#include "control/ship_model.h"

namespace shipctl::control {
namespace {

using StateVector = EkfObserver::StateVector;
using Covariance = EkfObserver::Covariance;
using Matrix3x10d = Eigen::Matrix<double, 3, EkfObserver::kStates>;
using Matrix10x3d = Eigen::Matrix<double, EkfObserver::kStates, 3>;

// Longest RK4 sub-step of the prediction, s (fastest time constant: sway, 1 s).
constexpr double kMaxSubstep = 0.25;

constexpr double DegToRad(double deg) { return deg * std::numbers::pi / 180.0; }

StateVector AugmentedDynamics(const ShipParams& p, const StateVector& z, const Vector2d& tau) {
  StateVector f = StateVector::Zero();
  f.head<6>() = ShipDynamics(p, z.head<6>(), tau, kInputScale * z.segment<2>(6), z.segment<2>(8));
  return f;
}

Covariance AugmentedJacobian(const ShipParams& p, const StateVector& z) {
  const ShipJacobians jac = ShipDynamicsJacobians(p, z.head<6>());
  Covariance a = Covariance::Zero();
  a.topLeftCorner<6, 6>() = jac.A;
  a.block<6, 2>(0, 6) = jac.B * kInputScale;  // d in kInputScale units
  a(kX, 8) = 1.0;                             // the current adds to eta_dot
  a(kY, 9) = 1.0;
  return a;
}

bool Positive(double v) { return std::isfinite(v) && v > 0; }

}  // namespace

absl::Status EkfObserverConfig::Validate() const {
  if (absl::Status s = ship.Validate(); !s.ok()) return s;
  for (double v :
       {position_sigma_m, heading_sigma_deg, velocity_process_sigma, yaw_rate_process_sigma,
        disturbance_process_sigma, surge_disturbance_process_sigma, initial_velocity_sigma,
        initial_yaw_rate_sigma, initial_disturbance_sigma}) {
    if (!Positive(v)) {
      return absl::InvalidArgumentError("ekf: noise figures must be finite and > 0");
    }
  }
  if (std::isnan(innovation_gate) || innovation_gate <= 0) {
    return absl::InvalidArgumentError("ekf: innovation gate must be > 0 (+inf: off)");
  }
  if (measurement_noise == MeasurementNoise::kAdaptive) {
    for (double v : {noise_time_constant_s, min_position_sigma_m, max_position_sigma_m,
                     min_heading_sigma_deg, max_heading_sigma_deg}) {
      if (!Positive(v)) {
        return absl::InvalidArgumentError(
            "ekf: adaptive noise: time constant and sigma bounds must be finite and > 0");
      }
    }
    if (!(min_position_sigma_m < max_position_sigma_m) ||
        !(min_heading_sigma_deg < max_heading_sigma_deg)) {
      return absl::InvalidArgumentError(
          "ekf: adaptive noise: each sigma's lower bound must be below its upper bound");
    }
  }
  for (double v : {current_process_sigma, initial_current_sigma}) {
    if (!std::isfinite(v) || v < 0) {
      return absl::InvalidArgumentError("ekf: current noise figures must be finite and >= 0");
    }
  }
  return absl::OkStatus();
}

EkfObserver::EkfObserver(const EkfObserverConfig& config) : config_(config) {
  const double vs = config_.velocity_process_sigma;
  const double rs = config_.yaw_rate_process_sigma;
  const double dus = config_.surge_disturbance_process_sigma / kInputScale;
  const double drs = config_.disturbance_process_sigma / kInputScale;
  const double cs = config_.estimate_current ? config_.current_process_sigma : 0.0;
  qc_ << 0, 0, 0, vs * vs, vs * vs, rs * rs, dus * dus, drs * drs, cs * cs, cs * cs;
  const double hs = DegToRad(config_.heading_sigma_deg);
  r_diag_ << config_.position_sigma_m * config_.position_sigma_m,
      config_.position_sigma_m * config_.position_sigma_m, hs * hs;
  const double hmin = DegToRad(config_.min_heading_sigma_deg);
  const double hmax = DegToRad(config_.max_heading_sigma_deg);
  r_min_ << config_.min_position_sigma_m * config_.min_position_sigma_m,
      config_.min_position_sigma_m * config_.min_position_sigma_m, hmin * hmin;
  r_max_ << config_.max_position_sigma_m * config_.max_position_sigma_m,
      config_.max_position_sigma_m * config_.max_position_sigma_m, hmax * hmax;
  if (adaptive()) r_diag_ = r_diag_.cwiseMax(r_min_).cwiseMin(r_max_);
  r_start_ = r_diag_;
}

absl::StatusOr<std::unique_ptr<EkfObserver>> EkfObserver::Create(const EkfObserverConfig& config) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  return std::make_unique<EkfObserver>(config);
}

void EkfObserver::Reset(double t0, const Vector3d& pose) {
  initialized_ = true;
  t_ = t0;
  z_.setZero();
  z_.head<3>() = pose;
  const double vs = config_.initial_velocity_sigma;
  const double rs = config_.initial_yaw_rate_sigma;
  const double ds = config_.initial_disturbance_sigma / kInputScale;
  const double cs = config_.estimate_current ? config_.initial_current_sigma : 0.0;
  StateVector p0;
  p0 << r_diag_, vs * vs, vs * vs, rs * rs, ds * ds, ds * ds, cs * cs, cs * cs;
  p_ = p0.asDiagonal();
  innovation_.setZero();
  Publish();
}

StateVector EkfObserver::ProcessNoise() const {
  if (!adaptive()) return qc_;
  // The precision gains, from the estimated against the configured sigmas.
  const double gain_surge = std::clamp(std::sqrt(r_start_[kX] / std::max(r_diag_[kX], r_diag_[kY])),
                                       1.0, kMaxPrecisionGain);
  const double gain_yaw =
      std::clamp(std::sqrt(r_start_[kPsi] / r_diag_[kPsi]), 1.0, kMaxPrecisionGain);
  StateVector qc = qc_;
  qc[kU] /= gain_surge * gain_surge;
  qc[kV] /= gain_surge * gain_surge;
  qc[kDu] *= gain_surge * gain_surge;
  qc[kR] /= gain_yaw * gain_yaw;
  qc[kDr] *= gain_yaw * gain_yaw;
  return qc;
}

void EkfObserver::Predict(double dt, int substeps, const Vector2d& tau) {
  const ShipParams& sp = config_.ship;
  const StateVector qc_now = ProcessNoise();
  const int n = substeps;
  const double h = dt / n;
  for (int i = 0; i < n; ++i) {
    // RK4 of the mean and of the variational equation Phi' = A(z(t)) Phi.
    const StateVector k1 = AugmentedDynamics(sp, z_, tau);
    const Covariance l1 = AugmentedJacobian(sp, z_);
    const StateVector z2 = z_ + 0.5 * h * k1;
    const StateVector k2 = AugmentedDynamics(sp, z2, tau);
    const Covariance a2 = AugmentedJacobian(sp, z2);
    const Covariance l2 = a2 + 0.5 * h * (a2 * l1);
    const StateVector z3 = z_ + 0.5 * h * k2;
    const StateVector k3 = AugmentedDynamics(sp, z3, tau);
    const Covariance a3 = AugmentedJacobian(sp, z3);
    const Covariance l3 = a3 + 0.5 * h * (a3 * l2);
    const StateVector z4 = z_ + h * k3;
    const StateVector k4 = AugmentedDynamics(sp, z4, tau);
    const Covariance a4 = AugmentedJacobian(sp, z4);
    const Covariance l4 = a4 + h * (a4 * l3);
    // Phi = I + h/6 (l1 + 2 l2 + 2 l3 + l4), with l_i the stage slopes of Phi.
    Covariance phi = (h / 6.0) * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
    phi.diagonal().array() += 1.0;
    z_ += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    // Trapezoidal Q_d = (Phi Qc Phi^T + Qc) h / 2.
    const Covariance phi_qc = phi * qc_now.asDiagonal();
    p_ = phi * p_ * phi.transpose() + (0.5 * h) * (phi_qc * phi.transpose());
    p_.diagonal() += (0.5 * h) * qc_now;
  }
  p_ = (0.5 * (p_ + p_.transpose())).eval();  // eval: transpose aliasing
}

bool EkfObserver::Correct(const Vector3d& pose, double dt) {
  // H = [I_3, 0]: the covariance blocks can be read off directly.
  Vector3d innovation = pose - z_.head<3>();
  innovation[2] = WrapToPi(pose[2] - z_[kPsi]);
  Matrix3d s = p_.topLeftCorner<3, 3>();
  s.diagonal() += r_diag_;
  const Eigen::LDLT<Matrix3d> ldlt(s);
  // Gate: written so that a NaN or infinite distance is gated too.
  const double d2 = innovation.dot(ldlt.solve(innovation));
  if (!(d2 <= config_.innovation_gate)) return false;
  innovation_ = innovation;
  // The adaptive estimate from this fix, applied after the update (which
  // uses the R that gated it). diag(H P- H^T) = diag(S) - R.
  Vector3d r_next = r_diag_;
  // Not after a gap longer than the forgetting time: the prediction's
  // covariance has grown with it, the innovation then measures the drift of
  // the state, not the sensor, and with a weight near 1 one fix would replace
  // the whole estimate (nu^2 - H P- H^T, usually clamped to the floor).
  if (adaptive() && dt <= config_.noise_time_constant_s) {
    const double w = -std::expm1(-dt / config_.noise_time_constant_s);
    const Vector3d sd = s.diagonal();
    const Vector3d nu2 = innovation.cwiseAbs2().cwiseMin(
        (EkfObserver::kAdaptiveClip * EkfObserver::kAdaptiveClip) * sd);
    // R + w (R_sample - R), R_sample = nu^2 - H P- H^T (H P- H^T = S - R).
    // Where the state is less certain than the sensor (H P- H^T > R, after
    // dropouts) the sample is held at the floor, so that such a fix lowers R
    // by at most the factor (1 - w) instead of sending it to the floor at
    // once (the gate would then refuse every later fix, and R never rise
    // again). Elsewhere it is not: holding it would bias R upwards.
    const Vector3d hph = sd - r_diag_;
    Vector3d sample = nu2 - hph;
    for (int i = 0; i < 3; ++i) {
      if (hph[i] > r_diag_[i]) sample[i] = std::max(sample[i], r_min_[i]);
    }
    r_next = r_diag_ + w * (sample - r_diag_);
    r_next = r_next.cwiseMax(r_min_).cwiseMin(r_max_);
  }
  const Matrix10x3d pht = p_.leftCols<3>();
  const Matrix10x3d k = ldlt.solve(pht.transpose()).transpose();
  z_ += k * innovation_;
  // Joseph form: P = (I - K H) P (I - K H)^T + K R K^T.
  Covariance ikh = -k * Matrix3x10d::Identity();
  ikh.diagonal().array() += 1.0;
  p_ = ikh * p_ * ikh.transpose() + k * r_diag_.asDiagonal() * k.transpose();
  p_ = (0.5 * (p_ + p_.transpose())).eval();  // eval: transpose aliasing
  r_diag_ = r_next;
  return true;
}

void EkfObserver::Publish() {
  estimate_.measurement_gated = false;
  estimate_.state = z_.head<6>();
  estimate_.disturbance = kInputScale * z_.segment<2>(6);
  estimate_.has_disturbance = true;
  estimate_.current = z_.segment<2>(8);
  estimate_.has_current = config_.estimate_current;
  estimate_.measurement_sigma = r_diag_.cwiseSqrt();
  estimate_.has_measurement_sigma = true;
  estimate_.disturbance_sigma =
      kInputScale * Vector2d(p_(kDu, kDu), p_(kDr, kDr)).cwiseMax(0.0).cwiseSqrt();
}

absl::Status EkfObserver::Update(const PoseMeasurement& z, const Vector2d& applied_input) {
  if (!std::isfinite(z.t)) return absl::InvalidArgumentError("ekf: time not finite");
  if (z.valid && !z.pose.allFinite()) return absl::InvalidArgumentError("ekf: pose not finite");
  if (!applied_input.allFinite()) {
    return absl::InvalidArgumentError("ekf: applied input not finite");
  }
  if (!initialized_) {
    if (!z.valid) return absl::FailedPreconditionError("ekf: no pose yet to start from");
    Reset(z.t, z.pose);
    return absl::OkStatus();
  }
  if (!(z.t > t_)) return absl::InvalidArgumentError("ekf: time not increasing");
  const double dt = z.t - t_;
  const absl::StatusOr<int> substeps = SubstepCount(dt, kMaxSubstep);
  if (!substeps.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("ekf: time step ", dt, " s is above ", kMaxIntegrationSpanS, " s"));
  }
  // Kept to undo an update whose result would not be finite (a snapshot
  // must always restore).
  const StateVector z_before = z_;
  const Covariance p_before = p_;
  const Vector3d innovation_before = innovation_;
  const Vector3d r_before = r_diag_;
  Predict(dt, *substeps, applied_input);
  bool gated = false;
  if (!z.valid || !Correct(z.pose, dt)) {
    gated = z.valid;
    innovation_.setZero();
  }
  if (!z_.allFinite() || !p_.allFinite() || !innovation_.allFinite() || !r_diag_.allFinite()) {
    z_ = z_before;
    p_ = p_before;
    innovation_ = innovation_before;
    r_diag_ = r_before;
    return absl::InvalidArgumentError("ekf: the updated estimate would not be finite");
  }
  t_ = z.t;
  if (gated) ++gated_samples_;
  Publish();
  estimate_.measurement_gated = gated;
  return absl::OkStatus();
}

namespace {
// The positional layout (state_codec.h), in the order RestoreState reads.
// The adaptive noise estimate comes last, and only with kAdaptive, so that
// the layout of kFixed (and of the snapshots written before it) is unchanged.
void Put(StateWriter& w, const EkfState& s) {
  w.Put(s.initialized);
  w.Put(s.t);
  w.Put(s.x);
  w.Put(s.p);
  w.Put(s.innovation);
  if (s.measurement_variance.has_value()) w.Put(*s.measurement_variance);
}
}  // namespace

ObserverState EkfObserver::GetState() const {
  EkfState s;
  s.initialized = initialized_;
  s.t = t_;
  s.x = z_;
  s.p = p_;
  s.innovation = innovation_;
  if (adaptive()) s.measurement_variance = r_diag_;
  return s;
}

absl::Status EkfObserver::SetState(const ObserverState& state) {
  const EkfState* s = std::get_if<EkfState>(&state);
  if (s == nullptr) {
    return absl::InvalidArgumentError("ekf: the snapshot holds another observer's state");
  }
  if (s->measurement_variance.has_value() != adaptive()) {
    return absl::InvalidArgumentError(
        adaptive() ? "ekf: the snapshot has no measurement-noise estimate, the configuration is "
                     "adaptive"
                   : "ekf: the snapshot has a measurement-noise estimate, the configuration "
                     "fixes the noise");
  }
  std::vector<double> v;
  StateWriter w(&v);
  Put(w, *s);
  StateReader r(v);
  return RestoreState(r);
}

void EkfObserver::SaveState(StateWriter& w) const { Put(w, std::get<EkfState>(GetState())); }

absl::Status EkfObserver::RestoreState(StateReader& r) {
  bool initialized = false;
  double t = 0.0;
  StateVector z;
  Covariance p;
  Vector3d innovation;
  Vector3d r_diag = r_diag_;
  r.Get(&initialized);
  r.Get(&t);
  r.Get(&z);
  r.Get(&p);
  r.Get(&innovation);
  if (adaptive()) r.Get(&r_diag);
  if (!r.ok()) return r.Finish();
  if (!std::isfinite(t) || !z.allFinite() || !p.allFinite() || !innovation.allFinite()) {
    return absl::InvalidArgumentError("ekf: restored state is not finite");
  }
  // NaN fails both comparisons.
  if (adaptive() &&
      !((r_diag.array() >= r_min_.array()).all() && (r_diag.array() <= r_max_.array()).all())) {
    return absl::InvalidArgumentError(
        "ekf: restored measurement-noise estimate is outside its configured bounds");
  }
  // Predict and Correct leave P exactly symmetric; allow for rounding only.
  const double scale = p.cwiseAbs().maxCoeff();
  if ((p - p.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale ||
      (p.diagonal().array() < 0).any()) {
    return absl::InvalidArgumentError(
        "ekf: restored covariance is not symmetric with a non-negative diagonal");
  }
  initialized_ = initialized;
  t_ = t;
  z_ = z;
  p_ = p;
  innovation_ = innovation;
  r_diag_ = r_diag;
  Publish();
  return absl::OkStatus();
}

}  // namespace shipctl::control
