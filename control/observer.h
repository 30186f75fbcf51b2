// State observers fed with measured pose only (GNSS position, compass
// heading). One interface so that the controller step does not care which.
#ifndef SHIPCTL_CONTROL_OBSERVER_H_
#define SHIPCTL_CONTROL_OBSERVER_H_

#include <optional>

#include "absl/status/status.h"

#include "control/controller_state.h"
#include "control/state_codec.h"
#include "control/types.h"

namespace shipctl::control {

// One pose sample at time t. `valid == false` means the sample is missing
// (sensor dropout); `pose` is then ignored.
struct PoseMeasurement {
  double t = 0.0;
  bool valid = true;
  Vector3d pose = Vector3d::Zero();  // [x, y, psi]; psi may be wrapped
};

struct ObserverEstimate {
  // [x, y, psi, u, v, r]; psi is continuous (unwrapped) across calls.
  Vector6d state = Vector6d::Zero();
  // Input-channel disturbance (N, N m), when the observer estimates it.
  Vector2d disturbance = Vector2d::Zero();
  bool has_disturbance = false;
  // Earth-fixed ocean current (north, east, m/s), when estimated.
  Vector2d current = Vector2d::Zero();
  bool has_current = false;
  // The measurement noise the observer assumes, as standard deviations
  // [x m, y m, psi rad] (the EKF's R, configured or estimated), when it has one.
  Vector3d measurement_sigma = Vector3d::Zero();
  bool has_measurement_sigma = false;
  // The observer's own standard deviation of `disturbance` (N, N m), when it
  // has one (the EKF's covariance); 0 otherwise.
  Vector2d disturbance_sigma = Vector2d::Zero();
  // The last update's valid sample was rejected by the observer's own gate
  // (the EKF's chi-square test) and not used.
  bool measurement_gated = false;
};

class StateObserver {
 public:
  virtual ~StateObserver() = default;

  // Restarts the observer at rest at `pose` at time t0.
  virtual void Reset(double t0, const Vector3d& pose) = 0;

  // Advances to the measurement time z.t, given the input that was applied
  // (held constant) since the previous update. z.t must exceed the previous
  // update's time; otherwise InvalidArgument and nothing changes. A missing
  // sample (z.valid == false) propagates the model only.
  virtual absl::Status Update(const PoseMeasurement& z, const Vector2d& applied_input) = 0;

  virtual const ObserverEstimate& estimate() const = 0;

  // Time of the last Reset or Update; nullopt before the first one (or when
  // the observer does not track it). Lets a controller check that a
  // restored snapshot is consistent.
  virtual std::optional<double> time() const { return std::nullopt; }

  // Snapshot support (session persistence and migration): SaveState appends
  // the complete dynamic state; RestoreState reads it back into a freshly
  // built object of the same configuration. RestoreState validates what it
  // reads (layout, finite values, consistency) and on error returns
  // InvalidArgument with the object unchanged. Implementations that cannot
  // do this keep the default, which reports Unimplemented.
  virtual void SaveState(StateWriter& w) const {}
  virtual absl::Status RestoreState(StateReader& r) {
    return absl::UnimplementedError("this component has no snapshot support");
  }
  // The same state, typed (controller_state.h); SetState validates as
  // RestoreState does, and also rejects another observer's state.
  virtual ObserverState GetState() const { return std::monostate{}; }
  virtual absl::Status SetState(const ObserverState& state) {
    return absl::UnimplementedError("this component has no snapshot support");
  }
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_OBSERVER_H_
