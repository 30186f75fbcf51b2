// The classic baseline: line-of-sight guidance to the moving reference, a
// PID heading autopilot with feed-forward and a PI surge-speed loop. Same
// interface as the MPC (controller.h); what many users would pick instead.
//
// Per step at time t, with the observer's pose and velocity estimate and the
// reference sample at t (pose p_r, heading psi_r, speed U_r, yaw rate r_r)
// and at t + L, L = feedforward_lead_s (yaw rate r_L, yaw acceleration a_L):
//
//   path-frame errors (NED, x north, y east; the tangent at p_r):
//     along = cos(psi_r) dx + sin(psi_r) dy    > 0: the ship is ahead of the reference
//     cross = -sin(psi_r) dx + cos(psi_r) dy   > 0: the ship is to starboard of the path
//   course:     chi_d = psi_r - atan((cross + sigma y_int) / lookahead)   (sigma = 0: classic LOS)
//   heading:    psi_d = chi_d - beta_ss + crab
//   speed:      u_g = U_r - sat(along_track_gain * along, +-max_speed_correction), u_d = u_g
//   yaw:        tau_r = ff_r + kp e_psi + I_psi + kd (r_L - r_hat)
//               e_psi = WrapToPi(psi_d - psi_hat)
//   surge:      tau_u = ff_u + kp_u (u_d - u_hat) + I_u
//
// The feed-forward uses the reference only (no estimate, so no sensor
// noise): the steady turn of the nominal model, with sway v = -m11 U r / d22
// (beta_ss = atan2(v, U_r) at r_r, v_L at r_L):
//   ff_r = d33 r_L + m33 a_L - (m11 - m22) U_r v_L,    ff_u = d11 u_d - m22 v_L r_L.
// The lead (3 s) lets the yaw rate build up as the path starts to turn: on the
// paper path (no disturbance) it cuts the position error from 0.35 m RMS,
// 2.2 m max at the ends of the circle, to 0.045 m RMS, 0.21 m max.
// With an observer that estimates the current (EKF) and compensate_current,
// crab = atan2(-Vc_cross, u_g - Vc_along) in the frame of chi_d and u_d is the
// water speed that makes good u_g along chi_d. Integrals: conditional
// integration (an integrator does not move further into a saturated output),
// each capped to the bound range; the integral LOS state follows
// y' = L e / ((e + sigma y)^2 + L^2). Outputs are clipped to the bounds.
// applied = mpc_control = the PID output; no disturbance compensation
// (d_hat = 0); current_hat is the observer's when it estimates one; no
// prediction (`predicted` is cleared).
//
// Reference: the `Reference` object, or, when StepInput.preview is set, the
// preview: preview[0] is the reference pose at t + Ta (Ta = sample_time_s);
// the reference at t is extrapolated back from it along its tangent, with the
// speed and yaw rate taken from preview[0..1]; the lead values from the
// difference quotients of the preview nearest to t + L (clamped to its
// length; a_L = 0 with fewer than 3 entries). A one-entry preview takes speed
// and yaw rates from the Reference object, and without one is rejected.
//
// Start: Reset(t0, pose) resets the observer and the integrators; steps then
// need t > t0. Without Reset, the first Step resets the observer at its own
// (valid) pose and time.
//
// Measured with the defaults (RK4 plant, t >= 100 s): paper scenario with the
// paper's disturbances, direct observer, exact poses: position error RMS
// 0.13 m, max 0.39 m; without disturbances 0.045 / 0.21 m. With the EKF,
// GNSS 1 m and compass 0.5 deg: 0.69 m RMS; plus a 0.5 m/s slowly varying
// current: 1.06 m. From 10 m off a straight line: 0.21 m at 100 s, < 0.07 m
// after 150 s. Limitation: the lookahead (40 m) is shorter than the turning
// radius at full yaw moment (~110 m at 4 m/s): from far off (tens of metres)
// the approach overshoots and takes a few swings (it recovers from 160 m off
// with the default bounds), and with much reduced yaw bounds it may not
// capture the path at all.
#ifndef SHIPCTL_CONTROL_LOS_PID_CONTROLLER_H_
#define SHIPCTL_CONTROL_LOS_PID_CONTROLLER_H_

#include <memory>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "control/controller.h"
#include "control/limits.h"
#include "control/observer.h"
#include "control/pose_gate.h"
#include "control/reference.h"
#include "control/types.h"

namespace shipctl::control {

struct LosPidConfig {
  ShipParams ship;
  InputBounds bounds;
  // Ta, s (preview spacing, first-step dt), in [kMinSampleTimeS, kMaxSampleTimeS].
  double sample_time_s = kDefaultSampleTimeS;
  double lookahead_m = 40;  // LOS lookahead distance, m
  // Heading loop: natural frequency sqrt(kp/m33) = 0.25 rad/s, damping
  // (d33 + kd) / (2 sqrt(kp m33)) = 0.8, faster than the guidance loop
  // (lookahead/U = 10 s).
  double heading_kp = 4e6;            // N m / rad
  double heading_ki = 8e4;            // N m / (rad s)
  double heading_kd = 2e7;            // N m s / rad
  double surge_kp = 2e5;              // N / (m/s)
  double surge_ki = 2e4;              // N / m
  double along_track_gain = 0.2;      // (m/s) / m
  double max_speed_correction = 1.0;  // m/s, saturation of the along-track term
  // The feed-forward (and the yaw-rate target of the D term) reads the
  // reference this far ahead, s, >= 0, so that the yaw rate has built up when
  // the path turns (yaw time constant m33/d33 = 7.9 s; the moment saturates).
  double feedforward_lead_s = 3.0;
  // Integral LOS gain sigma (Borhaug, Pavlov, Pettersen 2008), >= 0; 0 is
  // the classic LOS. Removes the cross-track offset of a steady beam current
  // that the observer does not estimate (the direct observer).
  double cross_track_integral_gain = 0.0;
  // With an observer that estimates the current (ObserverEstimate.has_current),
  // crab into it and correct the water speed for it.
  bool compensate_current = true;
  // Outlier rejection and recovery in front of the observer (pose_gate.h).
  PoseGateConfig gate;

  // OK when ship and bounds are valid, the sample time in its range,
  // lookahead > 0 and the gains finite and >= 0.
  absl::Status Validate() const;
};

class LosPidController : public Controller {
 public:
  // `config` must be valid and `observer` non-null (see Create). `reference`
  // may be null if every step carries a preview.
  LosPidController(const LosPidConfig& config, std::unique_ptr<StateObserver> observer,
                   std::shared_ptr<const Reference> reference);

  static absl::StatusOr<std::unique_ptr<LosPidController>> Create(
      const LosPidConfig& config, std::unique_ptr<StateObserver> observer,
      std::shared_ptr<const Reference> reference);

  // Replaces the reference (null: every step must then carry a preview).
  // Takes effect at the next Step.
  void SetReference(std::shared_ptr<const Reference> reference) {
    reference_ = std::move(reference);
  }

  // Replaces the configuration (gains, bounds, ...) after validating it;
  // InvalidArgument and no change when invalid. The controller's state is
  // kept; the integrals are clipped into the new bounds.
  absl::Status SetConfig(const LosPidConfig& config);

  // Restarts at `pose` at time t0: observer reset there, integrators and the
  // held input zeroed.
  void Reset(double t0, const Vector3d& pose);

  // InvalidArgument (nothing changes) on a null `out`, non-finite time or
  // pose, time not increasing, an empty or non-finite preview, no reference
  // at all, a sample the observer rejects (e.g. a time step above
  // kMaxIntegrationSpanS), or an estimate or control that would not be
  // finite (the state is rolled back from a snapshot taken at the start).
  // FailedPrecondition when the very first step (no Reset) has no pose.
  absl::Status Step(const StepInput& in, StepResult* out) override;

  // Snapshot support (controller.h): the controller's state, then the
  // observer's. RestoreState rejects (InvalidArgument, nothing changes)
  // non-finite values, integrals outside the bounds and an observer time
  // other than the last step's.
  void SaveState(StateWriter& w) const override;
  absl::Status RestoreState(StateReader& r) override;
  ControllerState GetState() const override;
  absl::Status SetState(const ControllerState& state) override;

  const StateObserver& observer() const { return *observer_; }
  const LosPidConfig& config() const { return config_; }

  // Guidance and loop quantities of the last step.
  struct Guidance {
    double along_track_error = 0;     // m, > 0 ahead of the reference
    double cross_track_error = 0;     // m, > 0 to starboard of the path
    double desired_heading = 0;       // rad (continuous)
    double desired_speed = 0;         // m/s, relative to the water
    double heading_integral = 0;      // N m, the heading loop's I term
    double surge_integral = 0;        // N, the surge loop's I term
    double cross_track_integral = 0;  // m, integral LOS state
  };
  const Guidance& guidance() const { return guidance_; }

 private:
  struct RefState {
    Vector3d pose;        // at t
    double speed;         // at t
    double yaw_rate;      // at t
    double ff_yaw_rate;   // at t + feedforward_lead_s
    double ff_yaw_accel;  // at t + feedforward_lead_s
  };
  absl::Status Validate(const StepInput& in, const StepResult* out) const;
  RefState ReferenceAt(const StepInput& in) const;

  LosPidConfig config_;
  std::unique_ptr<StateObserver> observer_;
  std::shared_ptr<const Reference> reference_;
  bool started_ = false;
  double t_ = 0.0;
  Vector2d applied_ = Vector2d::Zero();  // held since the last step
  double heading_integral_ = 0.0;        // N m
  double surge_integral_ = 0.0;          // N
  double cross_track_integral_ = 0.0;    // m (integral LOS state)
  Guidance guidance_;
  PoseGate gate_;
  std::vector<double> rollback_;  // Step's rollback snapshot, capacity reserved once
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_LOS_PID_CONTROLLER_H_
