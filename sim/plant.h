// The "true" ship of the simulator: the 3-DOF model of
// docs/design.md, "Model" (shipctl::control::ShipDynamics) with its own parameters,
// which may differ from the controller's nominal ones (model mismatch), and
// its own actuator saturation. It is the world, not the controller's model.
#ifndef SHIPCTL_SIM_PLANT_H_
#define SHIPCTL_SIM_PLANT_H_

#include <cstdint>

#include "absl/status/statusor.h"

#include "control/types.h"
#include "sim/disturbances.h"

namespace shipctl::sim {

using control::InputBounds;
using control::ShipParams;
using control::Vector6d;

class Plant {
 public:
  // InvalidArgument when the parameters or bounds do not validate or the
  // initial state is not finite.
  static absl::StatusOr<Plant> Create(const ShipParams& params, const InputBounds& saturation,
                                      const Vector6d& initial_state);

  // State [x, y, psi, u, v, r]; psi is continuous (never wrapped).
  const Vector6d& state() const { return state_; }
  const ShipParams& params() const { return params_; }
  const InputBounds& saturation() const { return saturation_; }
  // Replaces the state (e.g. a scenario restart). InvalidArgument if not finite.
  absl::Status SetState(const Vector6d& state);

  // Integrates over [t, t + dt] with `substeps` classical RK4 steps of
  // dt / substeps. The input is held constant over the sample (ZOH) after
  // clipping to the saturation bounds; the disturbance force d and current
  // V_c are evaluated at every RK4 stage time. Calls dist.AdvanceTo(t + dt)
  // first. Returns the input actually applied (after saturation).
  // InvalidArgument (state unchanged) when tau is not finite, dt is not
  // finite and > 0, t is not finite or substeps < 1; Internal (state
  // unchanged) if the integration produced a non-finite state.
  absl::StatusOr<Vector2d> Advance(const Vector2d& tau_applied, double dt, int substeps,
                                   DisturbanceSource& dist, double t);

  // Number of Advance calls whose input was clipped (in any channel), and
  // per channel (surge, yaw).
  int64_t saturation_events() const { return saturation_events_; }
  int64_t surge_saturation_events() const { return channel_saturation_events_[0]; }
  int64_t yaw_saturation_events() const { return channel_saturation_events_[1]; }
  // Whether the input of the last successful Advance was clipped.
  bool last_saturated() const { return last_saturated_; }

 private:
  Plant(const ShipParams& params, const InputBounds& saturation, const Vector6d& initial_state)
      : params_(params), saturation_(saturation), state_(initial_state) {}

  ShipParams params_;
  InputBounds saturation_;
  Vector6d state_;
  int64_t saturation_events_ = 0;
  int64_t channel_saturation_events_[2] = {0, 0};
  bool last_saturated_ = false;
};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_PLANT_H_
