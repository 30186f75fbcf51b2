// Outlier rejection for measured poses, in front of every observer, and the
// recovery path that keeps one bad fix from disabling a session.
//
// A GNSS receiver or a compass occasionally reports a fix metres to
// kilometres off (multipath, a bad satellite geometry, a glitching serial
// line). A state observer that takes such a fix at face value differentiates
// it into an absurd velocity (5 m in 20 ms is 250 m/s), which the
// disturbance estimator and the model then integrate; one such fix could
// leave a session whose every later step failed. The gate works in three
// layers, the same for every observer (the EKF's chi-square gate sits
// behind it):
//
//  1. Range: a pose with |x| or |y| above kMaxAbsPositionM or |psi| above
//     kMaxAbsHeadingRad is never a fix of a ship and is never used; nor is
//     a fix that implies more than max_speed_mps (max_yaw_rate_radps) since
//     the last accepted one, beyond the gate's radius.
//  2. Innovation gate: the gate tracks the accepted fixes itself (the last
//     accepted fix, and the body-frame velocity and yaw rate low-passed
//     over velocity_time_constant_s(): constant through a steady turn), so that its judgement does
//     not depend on how noisy the protected observer's velocity is (the direct observer
//     differentiates raw fixes). A fix is rejected when it lies farther from
//     the fix predicted at its time than
//       position_gate_m + position_gate_growth_mps * (t - t_accepted),
//     or the analogous bound on the wrapped heading, t_accepted being the
//     time of the last accepted fix: the gate widens while fixes are missing
//     or rejected. A rejected fix is handled like a missing sample (the
//     observer predicts). After the session's first fix the velocity is
//     unknown: for one velocity time constant the fixes pass layer 1 only,
//     and the velocity is their running mean.
//  3. Recovery: when no fix has been accepted for reinitialize_after_s and
//     the current fix agrees with the previous rejected one (within the gate
//     of it, allowing max_speed_mps of motion in between: a persistent
//     shift, e.g. a receiver that changed its datum, not random outliers),
//     or whenever the observer's estimate leaves the plausible envelope
//     (|(u, v)| <= max_speed_mps, |r| <= max_yaw_rate_radps, positions in
//     range, all finite), the observer is re-initialised at the fix (at
//     rest) and the controller restarts its disturbance estimate. The step
//     says so (GateOutcome, StepResult::estimates_reset).
//
// The defaults reject a 5 m glitch at any interval up to 1 s. A genuine fix
// with 1 m (per axis) of white noise is rejected with a probability below
// 1 % at 2 Hz (its prediction is off by the noise of the last accepted fix as
// well); the session sets position_gate_m from the EKF's measurement sigma
// when it has one (4 sigma, at least 4 m).
#ifndef SHIPCTL_CONTROL_POSE_GATE_H_
#define SHIPCTL_CONTROL_POSE_GATE_H_

#include "absl/status/status.h"

#include "control/observer.h"
#include "control/controller_state.h"
#include "control/state_codec.h"
#include "control/types.h"

namespace shipctl::control {

// Largest plausible |x|, |y| of a pose, m: twice the Earth's circumference,
// far beyond any local tangent-plane or UTM coordinate, and small enough that
// squares and products of positions stay finite in every model.
inline constexpr double kMaxAbsPositionM = 1e8;
// Largest plausible |psi|, rad: an unwrapped heading of 1.6e5 turns.
inline constexpr double kMaxAbsHeadingRad = 1e6;

struct PoseGateConfig {
  double position_gate_m = 4.0;                  // innovation radius after an accepted fix, m, > 0
  double position_gate_growth_mps = 1.0;         // + per second since the last accepted fix, >= 0
  double heading_gate_rad = 0.5235987755982988;  // 30 deg, in (0, pi]
  double heading_gate_growth_radps = 0.17453292519943295;  // 10 deg/s, >= 0
  double reinitialize_after_s = 5.0;  // s without an accepted fix before a shift is believed, > 0
  // Plausible envelope of the estimate (speed over ground, yaw rate); > 0.
  double max_speed_mps = 25.0;
  double max_yaw_rate_radps = 1.0;
  // The observer filters the fixes (the EKF): layer 2 predicts the fix from
  // its estimate, dead-reckoned to the fix's time, which is closer to the
  // truth than the last raw fix (about 1.05 sigma of error instead of 1.4
  // with white noise), so fewer genuine fixes fall outside the gate.
  bool predict_from_estimate = false;

  // OK when every field is finite and in its range.
  absl::Status Validate() const;
};

// What the gate did at one step.
struct GateOutcome {
  bool pose_rejected = false;    // the fix was not used (outlier or out of range)
  bool estimates_reset = false;  // the observer was re-initialised at this step
};

class PoseGate {
 public:
  // Time constant of the tracker's velocity low-pass, s: 1.25 x
  // position_gate_m / position_gate_growth_mps (5 s by default), within
  // [1, 30] s. One accepted fix at the gate's edge then moves the velocity by
  // less than the gate grows per second, so a noisy fix cannot lock the gate
  // out of the fixes that follow. For as long after the session's first fix,
  // the gate checks plausibility only, and the velocity is the running mean.
  double velocity_time_constant_s() const { return velocity_tau_; }

  // `config` must be valid (config.Validate()).
  explicit PoseGate(const PoseGateConfig& config = {});

  // The observer was started at `pose` at time t (a session's first step):
  // the tracker starts there, velocity unknown.
  void Reset(double t, const Vector3d& pose);

  // One control cycle's observation: judges the sample `z` (if valid),
  // then updates, dead-reckons (rejected fix) or re-initialises `observer`
  // accordingly, and checks the resulting estimate's envelope
  // (re-initialising at the fix, or at the estimate's own pose when there is
  // no usable fix, if it left it). `applied_prev` is the input held since
  // the observer's last update. Returns the observer's error
  // (the caller rolls the observer and the gate back) or OK with `outcome`
  // filled. A non-finite pose must be refused by the caller before (it is
  // bad input, not an outlier).
  absl::Status Observe(const PoseMeasurement& z, const Vector2d& applied_prev,
                       StateObserver& observer, GateOutcome* outcome);

  // Whether an estimate [x, y, psi, u, v, r] lies in the plausible envelope.
  bool Plausible(const Vector6d& x) const;
  // Whether a pose lies in the plausible range (layer 1).
  static bool InRange(const Vector3d& pose);
  // A pose a session starts from (its first sample, its initial pose) must be
  // in range: OK, or InvalidArgument naming `what` and the range.
  static absl::Status CheckStartPose(const Vector3d& pose, const char* what);

  const PoseGateConfig& config() const { return config_; }

  // Snapshot support (state_codec.h). RestoreState: InvalidArgument, and
  // nothing changes, on non-finite values or a phase out of range.
  void SaveState(StateWriter& w) const;
  // The same state, typed (controller_state.h); SetState validates as
  // RestoreState does.
  PoseGateState GetState() const;
  absl::Status SetState(const PoseGateState& s);
  absl::Status RestoreState(StateReader& r);
  // The state of a gate that knows nothing yet but the time t: what a
  // snapshot written before the gate existed restores to (its next fix is
  // taken like a session's first).
  static void WriteUnknownStateAt(double t, StateWriter& w);

 private:
  enum class Verdict { kAccept, kReject, kReinitialize };
  enum Phase { kNoFix = 0, kSettling = 1, kTracking = 2 };
  Verdict Judge(double t, const Vector3d& pose, const StateObserver& observer) const;
  void Accept(double t, const Vector3d& pose);  // pose's heading unwrapped
  // The heading of `pose` unwrapped near the tracker's.
  Vector3d Unwrapped(const Vector3d& pose) const;
  // The fix the tracker expects at time t.
  Vector3d Predict(double t) const;
  // Mean velocity between two fixes dt apart, in the mid-interval body frame.
  static Vector2d BodyVelocity(const Vector3d& from, const Vector3d& to, double dt);

  PoseGateConfig config_;
  double velocity_tau_;
  int phase_ = kNoFix;
  double t_fix_ = 0.0;                    // last accepted fix
  Vector3d p_fix_ = Vector3d::Zero();     // its pose, heading unwrapped
  Vector3d velocity_ = Vector3d::Zero();  // [u, v] in the body frame, psi_dot
  double t_settle_ = 0.0;                 // first fix of the settling phase
  bool has_rejected_ = false;             // the previous valid fix was rejected
  double t_rejected_ = 0.0;
  Vector3d rejected_pose_ = Vector3d::Zero();
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_POSE_GATE_H_
