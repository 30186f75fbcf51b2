// Discretisation of the ship model over one sample with the input held
// (zero-order hold, Figure 2): classic RK4 for the state, and the exact
// Jacobians of that RK4 map (RK4 applied to the variational equations), which
// the LTV prediction uses as its discrete A_i, B_i.
#ifndef SHIPCTL_CONTROL_DISCRETIZATION_H_
#define SHIPCTL_CONTROL_DISCRETIZATION_H_

#include "absl/status/statusor.h"

#include "control/types.h"

namespace shipctl::control {

struct DiscreteStep {
  Vector6d x_next;  // x(t + dt)
  Matrix6d A;       // d x_next / d x
  Matrix62d B;      // d x_next / d tau (equal to d x_next / d d)
};

// Longest time span, s, that one call of the library integrates the model
// over (a step's dt, an observer's or estimator's prediction): the RK4
// substep count grows with the span, so beyond it one step would be
// unbounded work (and the estimates stale anyway). Callers reject longer
// spans with InvalidArgument; the session's max_step_gap_s is at most this.
inline constexpr double kMaxIntegrationSpanS = 600.0;

// The number of RK4 substeps of at most `max_substep_s` that cover `span_s`
// (at least 1), computed in double so that no span is undefined behaviour.
// InvalidArgument when span_s is not finite, negative or above
// kMaxIntegrationSpanS, or max_substep_s is not finite and > 0. The result is
// at most ceil(kMaxIntegrationSpanS / max_substep_s).
absl::StatusOr<int> SubstepCount(double span_s, double max_substep_s);

// x(t + dt) under constant tau, d and current, with `substeps` RK4 steps.
Vector6d Rk4Step(const ShipParams& p, const Vector6d& x, const Vector2d& tau, const Vector2d& d,
                 const Vector2d& current, double dt, int substeps);

// As Rk4Step, and the Jacobians of the discrete map. Allocation-free.
void Rk4StepWithJacobians(const ShipParams& p, const Vector6d& x, const Vector2d& tau,
                          const Vector2d& d, const Vector2d& current, double dt, int substeps,
                          DiscreteStep* out);

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_DISCRETIZATION_H_
