#include "control/delay_compensated_estimator.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "absl/strings/str_cat.h"
#include "control/discretization.h"
#include <Eigen/Dense>

namespace shipctl::control {
namespace {

// Longest RK4 sub-step of the propagation, s.
constexpr double kMaxSubstep = 0.125;

// Velocity after dt under constant tau + d (the velocity dynamics do not
// depend on the pose, nor on a current in the relative formulation). Update
// keeps dt <= kMaxIntegrationSpanS; a longer (or NaN) span gives NaN, which
// Update rejects, never unbounded work.
Vector3d Propagate(const ShipParams& p, const Vector3d& nu, const Vector2d& tau, const Vector2d& d,
                   double dt) {
  if (dt <= 0) return nu;
  const absl::StatusOr<int> substeps = SubstepCount(dt, kMaxSubstep);
  if (!substeps.ok()) return Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  Vector6d x;
  x << 0, 0, 0, nu;
  return Rk4Step(p, x, tau, d, Vector2d::Zero(), dt, *substeps).tail<3>();
}

}  // namespace

absl::Status DelayCompensatedEstimatorConfig::Validate() const {
  if (absl::Status s = ship.Validate(); !s.ok()) return s;
  if (!std::isfinite(observer_time_constant_s) || observer_time_constant_s < 0 ||
      !std::isfinite(lowpass_time_constant_s) || lowpass_time_constant_s < 0) {
    return absl::InvalidArgumentError("estimator time constants must be finite and >= 0");
  }
  if (!std::isfinite(slope_time_constant_s) || slope_time_constant_s <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "estimator slope time constant must be finite and > 0 s, got ", slope_time_constant_s));
  }
  return absl::OkStatus();
}

DelayCompensatedEstimator::DelayCompensatedEstimator(const DelayCompensatedEstimatorConfig& config)
    : config_(config) {}

void DelayCompensatedEstimator::Reset() {
  has_prev_ = false;
  applied_prev_known_ = false;
  gap_ = 0.0;
  d_hat_.setZero();
  d_fit_.setZero();
  slope_.setZero();
  has_fit_ = false;
  nu_now_.setZero();
}

absl::StatusOr<Vector2d> DelayCompensatedEstimator::Update(const Vector3d& nu_observed, bool valid,
                                                           const Vector2d& applied, double dt) {
  if (!std::isfinite(dt) || dt <= 0) return absl::InvalidArgumentError("estimator: dt must be > 0");
  if (dt > kMaxIntegrationSpanS) {
    return absl::InvalidArgumentError(
        absl::StrCat("estimator: dt ", dt, " s is above ", kMaxIntegrationSpanS, " s"));
  }
  if (!nu_observed.allFinite() || !applied.allFinite()) {
    return absl::InvalidArgumentError("estimator: non-finite input");
  }
  // Work on a copy, committed only when every estimate is finite: a rejected
  // update changes nothing.
  DelayCompensatedEstimator next = *this;
  if (absl::Status s = next.UpdateInPlace(nu_observed, valid, applied, dt); !s.ok()) return s;
  *this = next;
  return d_hat_;
}

absl::Status DelayCompensatedEstimator::UpdateInPlace(const Vector3d& nu_observed, bool valid,
                                                      const Vector2d& applied, double dt) {
  const ShipParams& p = config_.ship;
  if (!valid) {
    // No measurement: hold d_hat, propagate the velocity by the model.
    nu_now_ = Propagate(p, nu_now_, applied, d_hat_, dt);
    if (!nu_now_.allFinite()) {
      return absl::InvalidArgumentError("estimator: the propagated velocity is not finite");
    }
    // Capped: beyond kMaxIntegrationSpanS the model velocity has long settled
    // (time constants <= 8 s), so a longer lag after the gap changes nothing
    // and would only be unbounded work (and gap_ stays finite).
    gap_ = std::min(gap_ + dt, kMaxIntegrationSpanS);
    has_prev_ = false;
    has_fit_ = false;  // the slope would span the gap
    d_fit_ = d_hat_;
    applied_prev_ = applied;
    applied_prev_known_ = true;
    return absl::OkStatus();
  }
  // After missing samples the observer differentiates over the whole gap.
  const double span = gap_ + dt;
  const bool spans_gap = gap_ > 0.0;
  gap_ = 0.0;
  // Capped as gap_ is (see above): the propagations stay bounded.
  const double lag =
      std::min({span, 0.5 * span + config_.observer_time_constant_s, kMaxIntegrationSpanS});
  if (has_prev_ && applied_prev_known_) {
    // Model velocity at t_k - lag from nu(t_{k-1} - lag): the previous input
    // for `lag` seconds, then the current one for dt - lag.
    auto model = [&](const Vector2d& d) {
      return Propagate(p, Propagate(p, nu_lagged_prev_, applied_prev_, d, lag), applied, d,
                       dt - lag);
    };
    // Finite-difference steps sized by the vessel: the force that gives
    // 0.01 m/s^2 of surge and the moment that gives 1e-4 rad/s^2 of yaw
    // acceleration (1.2 kN and 6.4 kN m on the paper's ship, 0.9 N and
    // 0.004 N m on a 2 m boat). A fixed step sized for one hull is, on a
    // small one, many times its input bounds: with quadratic damping the
    // difference then measures another regime, not the slope here.
    const Vector2d delta(p.m11 * 1e-2, p.m33 * 1e-4);
    Vector2d d = d_fit_;  // linearise around the last fit
    for (int iter = 0; iter < 2; ++iter) {
      const Vector3d base = model(d);
      Eigen::Matrix<double, 3, 2> sens;
      for (int c = 0; c < 2; ++c) {
        Vector2d dp = d;
        dp[c] += delta[c];
        sens.col(c) = (model(dp) - base) / delta[c];
      }
      // eq. 15 on the u and r rows: like eq. 15, the sway residual (which
      // carries the observer's sway error, not d) is discarded.
      Eigen::Matrix2d s2;
      s2 << sens(0, 0), sens(0, 1), sens(2, 0), sens(2, 1);
      const Vector2d e2(nu_observed[0] - base[0], nu_observed[2] - base[2]);
      d += s2.partialPivLu().solve(e2);
    }
    if (config_.lowpass_time_constant_s > 0 && has_fit_) {
      const double alpha = 1.0 - std::exp(-dt / config_.lowpass_time_constant_s);
      d = d_fit_ + alpha * (d - d_fit_);
    }
    // Centre of the fit window: lag + dt/2 before t_k.
    if (has_fit_) {
      const double beta = 1.0 - std::exp(-dt / config_.slope_time_constant_s);
      slope_ += beta * ((d - d_fit_) / dt - slope_);
    }
    d_hat_ = config_.extrapolate ? Vector2d(d + slope_ * (lag + 0.5 * dt)) : d;
    d_fit_ = d;
    has_fit_ = true;
  }
  nu_now_ = Propagate(p, nu_observed, applied, d_hat_, lag);
  nu_lagged_prev_ = nu_observed;
  // The first velocity after a gap is the mean slope over the whole gap,
  // centred span/2 before t_k. The next fit would take it as centred at its
  // own (shorter) lag and integrate only one input from there: it is used
  // for nu_now only and starts no fit (d_hat is held one sample longer).
  has_prev_ = !spans_gap;
  applied_prev_ = applied;
  applied_prev_known_ = true;
  if (!d_hat_.allFinite() || !d_fit_.allFinite() || !slope_.allFinite() || !nu_now_.allFinite()) {
    return absl::InvalidArgumentError("estimator: the estimate would not be finite");
  }
  return absl::OkStatus();
}

namespace {
// The positional layout (state_codec.h), in the order RestoreState reads.
void Put(StateWriter& w, const DelayCompensatedEstimatorState& s) {
  w.Put(s.has_prev);
  w.Put(s.nu_lagged_prev);
  w.Put(s.applied_prev);
  w.Put(s.applied_prev_known);
  w.Put(s.d_hat);
  w.Put(s.d_fit);
  w.Put(s.slope);
  w.Put(s.has_fit);
  w.Put(s.nu_now);
  w.Put(s.gap);
}
}  // namespace

DelayCompensatedEstimatorState DelayCompensatedEstimator::GetState() const {
  DelayCompensatedEstimatorState s;
  s.has_prev = has_prev_;
  s.nu_lagged_prev = nu_lagged_prev_;
  s.applied_prev = applied_prev_;
  s.applied_prev_known = applied_prev_known_;
  s.d_hat = d_hat_;
  s.d_fit = d_fit_;
  s.slope = slope_;
  s.has_fit = has_fit_;
  s.nu_now = nu_now_;
  s.gap = gap_;
  return s;
}

absl::Status DelayCompensatedEstimator::SetState(const DelayCompensatedEstimatorState& s) {
  std::vector<double> v;
  StateWriter w(&v);
  Put(w, s);
  StateReader r(v);
  return RestoreState(r);
}

void DelayCompensatedEstimator::SaveState(StateWriter& w) const { Put(w, GetState()); }

absl::Status DelayCompensatedEstimator::RestoreState(StateReader& r) {
  DelayCompensatedEstimator next(config_);  // read into a copy: nothing changes on error
  r.Get(&next.has_prev_);
  r.Get(&next.nu_lagged_prev_);
  r.Get(&next.applied_prev_);
  r.Get(&next.applied_prev_known_);
  r.Get(&next.d_hat_);
  r.Get(&next.d_fit_);
  r.Get(&next.slope_);
  r.Get(&next.has_fit_);
  r.Get(&next.nu_now_);
  r.Get(&next.gap_);
  if (!r.ok()) return r.Finish();
  if (!next.nu_lagged_prev_.allFinite() || !next.applied_prev_.allFinite() ||
      !next.d_hat_.allFinite() || !next.d_fit_.allFinite() || !next.slope_.allFinite() ||
      !next.nu_now_.allFinite()) {
    return absl::InvalidArgumentError("estimator: restored state is not finite");
  }
  // Update keeps the gap in [0, kMaxIntegrationSpanS].
  if (!(next.gap_ >= 0.0 && next.gap_ <= kMaxIntegrationSpanS)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "estimator: restored gap ", next.gap_, " s is not in [0, ", kMaxIntegrationSpanS, "] s"));
  }
  *this = next;
  return absl::OkStatus();
}

}  // namespace shipctl::control
