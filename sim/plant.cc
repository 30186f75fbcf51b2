#include "sim/plant.h"

#include <cmath>

#include "control/ship_model.h"

namespace shipctl::sim {

absl::StatusOr<Plant> Plant::Create(const ShipParams& params, const InputBounds& saturation,
                                    const Vector6d& initial_state) {
  if (absl::Status s = params.Validate(); !s.ok()) return s;
  if (absl::Status s = saturation.Validate(); !s.ok()) return s;
  if (!initial_state.allFinite()) {
    return absl::InvalidArgumentError("plant initial state must be finite");
  }
  return Plant(params, saturation, initial_state);
}

absl::Status Plant::SetState(const Vector6d& state) {
  if (!state.allFinite()) return absl::InvalidArgumentError("plant state must be finite");
  state_ = state;
  return absl::OkStatus();
}

absl::StatusOr<Vector2d> Plant::Advance(const Vector2d& tau_applied, double dt, int substeps,
                                        DisturbanceSource& dist, double t) {
  if (!tau_applied.allFinite()) {
    return absl::InvalidArgumentError("plant input must be finite");
  }
  if (!std::isfinite(dt) || dt <= 0) {
    return absl::InvalidArgumentError("plant step dt must be finite and > 0");
  }
  if (!std::isfinite(t)) {
    return absl::InvalidArgumentError("plant time must be finite");
  }
  if (substeps < 1) {
    return absl::InvalidArgumentError("plant RK4 substeps must be >= 1");
  }
  dist.AdvanceTo(t + dt);

  const Vector2d tau = saturation_.Clip(tau_applied);  // ZOH over [t, t + dt]
  const bool clipped[2] = {tau[0] != tau_applied[0], tau[1] != tau_applied[1]};

  const double h = dt / substeps;
  auto f = [&](const Vector6d& x, double ts) {
    return control::ShipDynamics(params_, x, tau, dist.Force(ts), dist.Current(ts));
  };
  Vector6d x = state_;
  for (int i = 0; i < substeps; ++i) {
    const double ts = t + i * h;  // from the sample start: no drift over substeps
    const Vector6d k1 = f(x, ts);
    const Vector6d k2 = f(x + 0.5 * h * k1, ts + 0.5 * h);
    const Vector6d k3 = f(x + 0.5 * h * k2, ts + 0.5 * h);
    const Vector6d k4 = f(x + h * k3, ts + h);
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  if (!x.allFinite()) {
    return absl::InternalError("plant state became non-finite");
  }
  state_ = x;
  last_saturated_ = clipped[0] || clipped[1];
  if (last_saturated_) ++saturation_events_;
  for (int c = 0; c < 2; ++c) channel_saturation_events_[c] += clipped[c] ? 1 : 0;
  return tau;
}

}  // namespace shipctl::sim
