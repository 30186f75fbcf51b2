// The interface every controller (MPC in both linearisation modes, the
// LOS+PID baseline) offers to a session: one call per control cycle.
#ifndef SHIPCTL_CONTROL_CONTROLLER_H_
#define SHIPCTL_CONTROL_CONTROLLER_H_

#include <vector>

#include "absl/status/status.h"

#include "control/controller_state.h"
#include "control/qp.h"
#include "control/state_codec.h"
#include "control/types.h"

namespace shipctl::control {

struct StepInput {
  double t = 0.0;          // sample time t_k, strictly increasing
  bool pose_valid = true;  // false: the sensor sample is missing
  Vector3d pose = Vector3d::Zero();
  // Optional reference poses at t + i*Ta, i = 1..N; when non-null it must
  // hold exactly N entries and overrides the controller's reference.
  const std::vector<Vector3d>* preview = nullptr;
  bool want_prediction = false;
};

struct StepResult {
  Vector2d applied = Vector2d::Zero();      // input to hold until the next sample; within bounds
  Vector2d mpc_control = Vector2d::Zero();  // u_k before compensation (eq. 19)
  Vector2d d_hat = Vector2d::Zero();        // estimated input-channel disturbance
  Vector3d nu_hat = Vector3d::Zero();       // estimated [u, v, r]
  Vector3d eta_hat = Vector3d::Zero();      // estimated pose (continuous heading)
  Vector2d current_hat = Vector2d::Zero();  // estimated ocean current (north, east)
  Vector3d reference = Vector3d::Zero();    // reference pose at t
  // Predicted outputs y_{k+1..k+N} (filled when want_prediction; the
  // vector keeps its capacity between steps).
  std::vector<Vector3d> predicted;
  QpStatus solver_status = QpStatus::kNotRun;
  int solver_iterations = 0;
  bool fallback = false;       // solver failed: previous input kept (clipped)
  // The measured pose was judged an outlier and not used (pose_gate.h).
  bool pose_rejected = false;
  // The observer and the estimators were re-initialised at this step.
  bool estimates_reset = false;
  double compute_time_us = 0;  // wall time of Step, microseconds
};

class Controller {
 public:
  virtual ~Controller() = default;

  // Runs one control cycle. On error (non-finite input, time not increasing,
  // a time step above kMaxIntegrationSpanS, preview of the wrong size, an
  // estimate or a control that would not be finite) returns InvalidArgument
  // and changes nothing. An OK result's `applied` is finite and within the
  // bounds.
  virtual absl::Status Step(const StepInput& in, StepResult* out) = 0;

  // Snapshot support (session persistence and migration): SaveState appends
  // the complete dynamic state; RestoreState reads it back into a freshly
  // built object of the same configuration. RestoreState validates what it
  // reads (layout, finite values, consistency between the parts) and on
  // error returns InvalidArgument with the object unchanged.
  // Implementations that cannot do this keep the default, which reports
  // Unimplemented.
  virtual void SaveState(StateWriter& w) const {}
  virtual absl::Status RestoreState(StateReader& r) {
    return absl::UnimplementedError("this component has no snapshot support");
  }
  // The same state, typed (controller_state.h), for snapshots. SetState
  // validates as RestoreState does, and also rejects another controller's
  // (or observer's) state and parts that do not fit the configuration.
  virtual ControllerState GetState() const { return std::monostate{}; }
  virtual absl::Status SetState(const ControllerState& state) {
    return absl::UnimplementedError("this component has no snapshot support");
  }
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_CONTROLLER_H_
