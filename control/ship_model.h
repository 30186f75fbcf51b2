// The 3-DOF underactuated ship model of paper eq. 1-6 (docs/design.md, "Model").
//
//   eta_dot = J(psi) nu + [V_c; 0]
//   M nu_dot + C(nu) nu + D(nu) nu = F (tau + d),     F = [[1,0],[0,0],[0,1]]
//
// nu is the velocity relative to the water; V_c is an earth-fixed ocean
// current (north, east), zero in the paper. d is the lumped disturbance of
// eq. 11 in the input channels (N, N m). There is no sway input.
//
// The paper's model is diagonal and linear: M = diag(m11, m22, m33),
// D = diag(d11, d22, d33). ShipParams' further terms give the full
// manoeuvring model in Fossen's form (Handbook of Marine Craft Hydrodynamics
// and Motion Control, 2011, ch. 6-7):
//   M = [[m11, 0, 0], [0, m22, m23], [0, m23, m33]]   (symmetric)
//   C(nu) = [[0, 0, -(m22 v + m23 r)], [0, 0, m11 u], [m22 v + m23 r, -m11 u, 0]]
//   D(nu) = [[d11, 0, 0], [0, d22, d23], [0, d32, d33]]
//           + diag(du_quad |u|, dv_quad |v|, dr_quad |r|)
// With those terms all 0 the functions below evaluate the diagonal model's
// own expressions (bit for bit what they computed before the full model).
#ifndef SHIPCTL_CONTROL_SHIP_MODEL_H_
#define SHIPCTL_CONTROL_SHIP_MODEL_H_

#include "control/types.h"

namespace shipctl::control {

// Rotation J(psi) from body to earth frame (yaw only).
Matrix3d RotationJ(double psi);

// Continuous dynamics x_dot = f(x, tau, d, V_c).
Vector6d ShipDynamics(const ShipParams& p, const Vector6d& x, const Vector2d& tau,
                      const Vector2d& d = Vector2d::Zero(),
                      const Vector2d& current = Vector2d::Zero());

// Analytic Jacobians of ShipDynamics: A = df/dx, B = df/dtau (= df/dd).
// They do not depend on tau, d or a constant current.
struct ShipJacobians {
  Matrix6d A;
  Matrix62d B;
};
ShipJacobians ShipDynamicsJacobians(const ShipParams& p, const Vector6d& x);

// The paper's bilinear (state-dependent-coefficient) factorisation, eq. 4-6:
// f(x, tau, 0, 0) = A(x) x + B tau with
//   A(x) = [[0, J(psi)], [0, -M^-1 (C(nu) + D)]],   B = [[0], [M^-1 F]].
Matrix6d BilinearA(const ShipParams& p, const Vector6d& x);
Matrix62d InputMatrixB(const ShipParams& p);

// The drift angle beta of a steady turn, rad: an underactuated hull that
// turns at `yaw_rate` (rad/s) with surge speed `speed` (m/s) slides sideways
// at the sway speed v that balances the sway equation with no sway input,
//   m11 u r + d22 v + d23 r + dv_quad |v| v = 0,
// and its course runs at beta = atan2(v, u) from its heading. A heading
// reference that follows a path's tangent (its course) asks the hull for
// heading - course = 0, which it cannot hold while turning; psi = tangent -
// beta is the heading it has there. Straight (r = 0): exactly 0. Speeds below
// 0.1 m/s are taken as 0.1 m/s (beta stays bounded as u -> 0).
double SteadyTurnDriftAngle(const ShipParams& p, double speed, double yaw_rate);

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_SHIP_MODEL_H_
