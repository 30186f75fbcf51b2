#include "control/ship_model.h"

#include <cmath>

namespace shipctl::control {

absl::Status ShipParams::Validate() const {
  for (double v : {m11, m22, m33, d11, d22, d33}) {
    if (!std::isfinite(v) || v <= 0) {
      return absl::InvalidArgumentError("ship parameters must be finite and > 0");
    }
  }
  return absl::OkStatus();
}

absl::Status InputBounds::Validate() const {
  if (!min.allFinite() || !max.allFinite()) {
    return absl::InvalidArgumentError("input bounds must be finite");
  }
  if ((min.array() >= max.array()).any()) {
    return absl::InvalidArgumentError("input bounds need min < max in each channel");
  }
  return absl::OkStatus();
}

Matrix3d RotationJ(double psi) {
  const double c = std::cos(psi), s = std::sin(psi);
  Matrix3d j;
  j << c, -s, 0, s, c, 0, 0, 0, 1;
  return j;
}

Vector6d ShipDynamics(const ShipParams& p, const Vector6d& x, const Vector2d& tau,
                      const Vector2d& d, const Vector2d& current) {
  const double psi = x[kPsi], u = x[kU], v = x[kV], r = x[kR];
  const double c = std::cos(psi), s = std::sin(psi);
  Vector6d f;
  f[kX] = u * c - v * s + current[0];
  f[kY] = u * s + v * c + current[1];
  f[kPsi] = r;
  // M nu_dot = -C(nu) nu - D nu + F (tau + d); C(nu) nu = [-m22 v r, m11 u r, (m22 - m11) u v].
  f[kU] = (p.m22 * v * r - p.d11 * u + tau[0] + d[0]) / p.m11;
  f[kV] = (-p.m11 * u * r - p.d22 * v) / p.m22;
  f[kR] = ((p.m11 - p.m22) * u * v - p.d33 * r + tau[1] + d[1]) / p.m33;
  return f;
}

ShipJacobians ShipDynamicsJacobians(const ShipParams& p, const Vector6d& x) {
  const double psi = x[kPsi], u = x[kU], v = x[kV], r = x[kR];
  const double c = std::cos(psi), s = std::sin(psi);
  ShipJacobians jac;
  Matrix6d& a = jac.A;
  a.setZero();
  // Kinematics, including d(J(psi) nu)/d psi.
  a(kX, kPsi) = -u * s - v * c;
  a(kX, kU) = c;
  a(kX, kV) = -s;
  a(kY, kPsi) = u * c - v * s;
  a(kY, kU) = s;
  a(kY, kV) = c;
  a(kPsi, kR) = 1.0;
  // Kinetics.
  a(kU, kU) = -p.d11 / p.m11;
  a(kU, kV) = p.m22 * r / p.m11;
  a(kU, kR) = p.m22 * v / p.m11;
  a(kV, kU) = -p.m11 * r / p.m22;
  a(kV, kV) = -p.d22 / p.m22;
  a(kV, kR) = -p.m11 * u / p.m22;
  a(kR, kU) = (p.m11 - p.m22) * v / p.m33;
  a(kR, kV) = (p.m11 - p.m22) * u / p.m33;
  a(kR, kR) = -p.d33 / p.m33;
  jac.B = InputMatrixB(p);
  return jac;
}

Matrix6d BilinearA(const ShipParams& p, const Vector6d& x) {
  const double u = x[kU], v = x[kV];
  Matrix6d a = Matrix6d::Zero();
  a.block<3, 3>(0, 3) = RotationJ(x[kPsi]);
  // C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]].
  Matrix3d cd;
  cd << p.d11, 0, -p.m22 * v,  //
      0, p.d22, p.m11 * u,     //
      p.m22 * v, -p.m11 * u, p.d33;
  const Vector3d minv(1.0 / p.m11, 1.0 / p.m22, 1.0 / p.m33);
  a.block<3, 3>(3, 3) = -(minv.asDiagonal() * cd);
  return a;
}

Matrix62d InputMatrixB(const ShipParams& p) {
  Matrix62d b = Matrix62d::Zero();
  b(kU, 0) = 1.0 / p.m11;
  b(kR, 1) = 1.0 / p.m33;
  return b;
}

}  // namespace shipctl::control
