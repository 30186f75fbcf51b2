// The uncertainty estimator of eq. 15, made consistent with the timing of
// the direct observer's velocity (used by `ltv` mode).
//
// The direct observer (eq. 9-10) differentiates measured poses: its velocity
// at t_k is the mean over the last interval, further lagged by the filter,
// i.e. nu(t_k - L) with L = h/2 + T. Eq. 15 taken literally compares two such
// lagged velocities with the input applied over [t_{k-1}, t_k) and
// attributes the part of an input step that the lagged velocity has not yet
// seen to the disturbance. Fed back through the compensation u - d_hat this
// closes a positive loop: in the paper scenario it sustains a +-1 m/s surge
// limit cycle unless the MPC is detuned (measured: docs/tracking.md).
//
// Here the residual is formed at the right times instead. Between
// t_{k-1} - L and t_k - L the plant felt the input of the previous interval
// for L seconds and then the current one; the model (RK4 of the velocity part
// of ShipDynamics) is integrated over exactly that, and d_hat is the least
// squares fit of eq. 15 (through the model's sensitivity to d, one
// Gauss-Newton refinement). The velocity at t_k itself, which the MPC needs
// as its initial state, is the observer's lagged velocity propagated over L
// with the applied input plus d_hat.
//
// The fit is the mean of d over [t_{k-1} - L, t_k - L], centred L + h/2
// before t_k; for a disturbance that changes at 0.3 rad/s that lag alone is
// an error of ~17 % of its RMS. With `extrapolate` (default) d_hat is moved
// to t_k along the slope of the last two fits, which is the estimate the
// compensation of the next interval needs.
//
// After a missing sample the history restarts and the velocity is propagated
// by the model. The first valid velocity after the gap (the observer's mean
// slope over the whole gap) gives the velocity at t_k but starts no fit:
// d_hat is held until two consecutive valid samples follow it. No heap
// allocation.
#ifndef SHIPCTL_CONTROL_DELAY_COMPENSATED_ESTIMATOR_H_
#define SHIPCTL_CONTROL_DELAY_COMPENSATED_ESTIMATOR_H_

#include "absl/status/statusor.h"

#include "control/discretization.h"
#include "control/controller_state.h"
#include "control/state_codec.h"
#include "control/types.h"

namespace shipctl::control {

struct DelayCompensatedEstimatorConfig {
  ShipParams ship;
  // T of the direct observer's D_T(s); the lag is h/2 + T (capped at h).
  double observer_time_constant_s = 0.0;
  // Optional first-order low-pass on d_hat (0 = off), discretised exactly.
  double lowpass_time_constant_s = 0.0;
  // Extrapolate the fit from its centre time to t_k (first order).
  bool extrapolate = true;
  // The slope used to extrapolate is smoothed with this time constant, s
  // (> 0): differentiating the fits sample by sample would feed the
  // compensation a high-frequency gain that destabilises the loop. A time of
  // the hull's own scale (config: estimator.slope_time_constant_s; 2 s is the
  // paper's ship's).
  double slope_time_constant_s = 2.0;

  absl::Status Validate() const;
};

class DelayCompensatedEstimator {
 public:
  explicit DelayCompensatedEstimator(const DelayCompensatedEstimatorConfig& config);

  void Reset();

  // One sample at t_k. nu_observed: the observer's velocity at t_k;
  // valid: whether this sample carried a measurement; applied: the input
  // held over [t_{k-1}, t_k); dt = t_k - t_{k-1} > 0. Returns d_hat_k.
  // InvalidArgument (nothing changes) on dt <= 0, dt > kMaxIntegrationSpanS
  // (discretization.h), non-finite input, or an estimate that would not be
  // finite. The time since the last valid sample is capped at
  // kMaxIntegrationSpanS (the model velocity has settled long before), so a
  // long dropout never makes the work unbounded.
  absl::StatusOr<Vector2d> Update(const Vector3d& nu_observed, bool valid, const Vector2d& applied,
                                  double dt);

  const Vector2d& estimate() const { return d_hat_; }
  // The velocity at t_k (observer velocity propagated over the lag).
  const Vector3d& velocity() const { return nu_now_; }

  // Snapshot support (see StateWriter). RestoreState: InvalidArgument, and
  // nothing changes, on non-finite values or a gap outside [0,
  // kMaxIntegrationSpanS].
  void SaveState(StateWriter& w) const;
  // The same state, typed (controller_state.h); SetState validates as
  // RestoreState does.
  DelayCompensatedEstimatorState GetState() const;
  absl::Status SetState(const DelayCompensatedEstimatorState& s);
  absl::Status RestoreState(StateReader& r);

 private:
  absl::Status UpdateInPlace(const Vector3d& nu_observed, bool valid, const Vector2d& applied,
                             double dt);

  DelayCompensatedEstimatorConfig config_;
  bool has_prev_ = false;  // a valid sample at t_{k-1}
  Vector3d nu_lagged_prev_ = Vector3d::Zero();
  Vector2d applied_prev_ = Vector2d::Zero();  // input over [t_{k-2}, t_{k-1})
  bool applied_prev_known_ = false;
  Vector2d d_hat_ = Vector2d::Zero();  // reported estimate (at t_k)
  Vector2d d_fit_ = Vector2d::Zero();  // last fit, at its centre time
  Vector2d slope_ = Vector2d::Zero();  // smoothed d/dt of the fits
  bool has_fit_ = false;
  Vector3d nu_now_ = Vector3d::Zero();
  double gap_ = 0.0;  // time since the last valid sample, before this one
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_DELAY_COMPENSATED_ESTIMATOR_H_
