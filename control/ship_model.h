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

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_SHIP_MODEL_H_
