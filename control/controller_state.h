// The dynamic state of each controller component as plain typed values, for
// session snapshots: session/ converts these to and from the typed messages
// of shipctl/v1/controller_state.proto, so a snapshot names every field and a
// component that gains a field does not misread older snapshots. Each
// component's state() copies its members; SetState validates (sizes against
// the configuration, finite values, consistency) and on error returns
// InvalidArgument with the object unchanged.
#ifndef SHIPCTL_CONTROL_CONTROLLER_STATE_H_
#define SHIPCTL_CONTROL_CONTROLLER_STATE_H_

#include <optional>
#include <variant>
#include <vector>

#include "control/types.h"
#include <Eigen/Core>

namespace shipctl::control {

// DirectObserver (eq. 9-10).
struct DirectObserverState {
  bool initialized = false;
  double t = 0.0;                             // last update, valid sample or not
  double t_measured = 0.0;                    // last valid sample
  Vector3d last_measured = Vector3d::Zero();  // its pose, heading unwrapped
  Vector3d eta_dot = Vector3d::Zero();        // filter output (earth frame)
  Vector6d estimate = Vector6d::Zero();       // published [eta; nu]
};

// EkfObserver: the filter state z and its covariance P.
struct EkfState {
  static constexpr int kStates = 10;  // EkfObserver::kStates
  bool initialized = false;
  double t = 0.0;
  Eigen::Matrix<double, kStates, 1> x = Eigen::Matrix<double, kStates, 1>::Zero();
  Eigen::Matrix<double, kStates, kStates> p = Eigen::Matrix<double, kStates, kStates>::Zero();
  Vector3d innovation = Vector3d::Zero();
  // The estimated measurement variances [x m^2, y m^2, psi rad^2] of an
  // adaptive filter; absent when the configuration fixes them.
  std::optional<Vector3d> measurement_variance;
};

// What a StateObserver reports: monostate for one without snapshot support.
using ObserverState = std::variant<std::monostate, DirectObserverState, EkfState>;

// DisturbanceEstimator (eq. 15).
struct DisturbanceEstimatorState {
  Vector2d estimate = Vector2d::Zero();
  Vector2d raw = Vector2d::Zero();
  Vector3d prediction = Vector3d::Zero();
};

// DelayCompensatedEstimator.
struct DelayCompensatedEstimatorState {
  bool has_prev = false;
  Vector3d nu_lagged_prev = Vector3d::Zero();
  Vector2d applied_prev = Vector2d::Zero();
  bool applied_prev_known = false;
  Vector2d d_hat = Vector2d::Zero();
  Vector2d d_fit = Vector2d::Zero();
  Vector2d slope = Vector2d::Zero();
  bool has_fit = false;
  Vector3d nu_now = Vector3d::Zero();
  double gap = 0.0;
};

// PoseGate. phase is one of PoseGate's kNoFix, kSettling, kTracking.
struct PoseGateState {
  int phase = 0;
  double t_fix = 0.0;
  Vector3d p_fix = Vector3d::Zero();
  Vector3d velocity = Vector3d::Zero();
  double t_settle = 0.0;
  bool has_rejected = false;
  double t_rejected = 0.0;
  Vector3d rejected_pose = Vector3d::Zero();
};

// MpcController: the previous step, the last plan (the warm start, one input
// per prediction step), and its components' states. Exactly one of the
// estimators is present when the configuration has it.
struct MpcState {
  bool initialized = false;
  double t_prev = 0.0;
  Vector2d u_prev = Vector2d::Zero();
  Vector2d applied_prev = Vector2d::Zero();
  Vector2d d_hat_prev = Vector2d::Zero();
  Vector3d nu_prev = Vector3d::Zero();
  Vector3d error_prev = Vector3d::Zero();
  std::vector<Vector2d> plan;
  ObserverState observer;
  std::optional<DisturbanceEstimatorState> estimator;
  std::optional<DelayCompensatedEstimatorState> delay_compensated;
  PoseGateState gate;
};

// LosPidController.
struct LosPidState {
  bool started = false;
  double t = 0.0;
  Vector2d applied = Vector2d::Zero();
  double heading_integral = 0.0;
  double surge_integral = 0.0;
  double cross_track_integral = 0.0;
  double along_track_error = 0.0;
  double cross_track_error = 0.0;
  double desired_heading = 0.0;
  double desired_speed = 0.0;
  ObserverState observer;
  PoseGateState gate;
};

// What a Controller reports: monostate for one without snapshot support.
using ControllerState = std::variant<std::monostate, MpcState, LosPidState>;

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_CONTROLLER_STATE_H_
