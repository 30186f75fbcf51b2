// The uncertainty estimator of eq. 11-15 (docs/design.md, "Uncertainty estimator"). Per sample, the
// velocity part of the model predicts nu_m_k from nu_{k-1} and the input
// tau_{k-1} that was really applied over the interval; the residual is
// explained by an input-channel disturbance d held over the interval:
//
//   nu_k - nu_m_k = B_hat d          d_hat_k = (B_hat^T B_hat)^-1 B_hat^T (nu_k - nu_m_k)  (eq. 15)
//
// Two discretisations:
//  - kEuler, the paper's: nu_m = A_hat(nu_{k-1}) nu_{k-1} + B_hat tau_{k-1},
//    A_hat = I - dt M^-1 (C(nu_{k-1}) + D), B_hat = dt M^-1 F. Biased by the
//    O(dt) error of Euler over the velocity time constants (1-8 s).
//  - kExact (default): nu_m is the nu-part of ShipDynamics integrated with
//    RK4 over dt (4 sub-steps per 0.5 s), and B_hat = d nu_k / d d, the
//    sensitivity from the variational equation integrated alongside. The
//    model is nonlinear in nu, so the fit is refined by one Gauss-Newton step
//    (re-predicting with the first estimate). Measured on a simulated plant
//    with exact velocities (tests/disturbance_estimator_test.cc): a constant
//    d is recovered to 1e-8 relative; the paper's sinusoidal d to an RMS of
//    0.04 % (surge) and 0.11 % (yaw) of the signal against d at mid-interval,
//    where Euler is off by 7.5 % and 3.6 %.
// The fit uses the surge and yaw residuals only, which for the Euler B_hat
// (zero sway row) is eq. 15 exactly. The sway residual is left out in both
// modes: there is no sway input, v is what observers estimate least well (it
// also absorbs an unmodelled current), and in an unweighted fit its m/s would
// swamp the yaw rate's rad/s.
//
// Optional first-order low-pass on d_hat, time constant T (0 = off, the
// default), discretised exactly for the actual dt: d_f += (1 - exp(-dt/T))
// (d_raw - d_f), starting from 0 after Reset. No heap allocation.
#ifndef SHIPCTL_CONTROL_DISTURBANCE_ESTIMATOR_H_
#define SHIPCTL_CONTROL_DISTURBANCE_ESTIMATOR_H_

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#include "control/controller_state.h"
#include "control/state_codec.h"
#include "control/types.h"

namespace shipctl::control {

struct DisturbanceEstimatorConfig {
  enum class Discretization { kEuler, kExact };

  ShipParams ship;
  double lowpass_time_constant_s = 0.0;  // s, >= 0; 0 disables the low-pass
  Discretization discretization = Discretization::kExact;

  // OK when the ship parameters are valid and the time constant is finite, >= 0.
  absl::Status Validate() const;
};

class DisturbanceEstimator {
 public:
  using Discretization = DisturbanceEstimatorConfig::Discretization;

  // `config` must be valid (check with config.Validate()).
  explicit DisturbanceEstimator(const DisturbanceEstimatorConfig& config = {});

  // Forgets the filter state; estimate() becomes zero.
  void Reset();

  // One sample: nu_prev = nu_{k-1}, nu = nu_k (e.g. from an observer),
  // applied_prev = the input held over the interval (N, N m), dt = t_k -
  // t_{k-1} (s). Returns the (filtered) d_hat_k (N, N m), also kept as
  // estimate(). InvalidArgument (nothing changes) when dt <= 0, dt >
  // kMaxIntegrationSpanS (discretization.h; bounds the RK4 work) or any input
  // is not finite.
  absl::StatusOr<Vector2d> Update(const Vector3d& nu_prev, const Vector3d& nu,
                                  const Vector2d& applied_prev, double dt);

  // The last (filtered) estimate, zero after Reset.
  const Vector2d& estimate() const { return estimate_; }
  // The last unfiltered eq. 15 estimate.
  const Vector2d& raw_estimate() const { return raw_; }
  // The last disturbance-free prediction nu_m_k.
  const Vector3d& prediction() const { return prediction_; }
  const DisturbanceEstimatorConfig& config() const { return config_; }

  // Snapshot support (see state_codec.h): appends / reads back the state.
  // RestoreState: InvalidArgument, and nothing changes, when the values are
  // not finite or do not fit the layout.
  void SaveState(StateWriter& w) const;
  // The same state, typed (controller_state.h); SetState validates as
  // RestoreState does.
  DisturbanceEstimatorState GetState() const;
  absl::Status SetState(const DisturbanceEstimatorState& s);
  absl::Status RestoreState(StateReader& r);

 private:
  DisturbanceEstimatorConfig config_;
  Vector2d estimate_ = Vector2d::Zero();
  Vector2d raw_ = Vector2d::Zero();
  Vector3d prediction_ = Vector3d::Zero();
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_DISTURBANCE_ESTIMATOR_H_
