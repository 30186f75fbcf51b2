#include "control/ship_model.h"

#include <cmath>
#include <algorithm>

namespace shipctl::control {

absl::Status ShipParams::Validate() const {
  for (double v : {m11, m22, m33, d11, d22, d33}) {
    if (!std::isfinite(v) || v <= 0) {
      return absl::InvalidArgumentError("ship parameters must be finite and > 0");
    }
  }
  for (double v : {m23, d23, d32}) {
    if (!std::isfinite(v)) return absl::InvalidArgumentError("ship couplings must be finite");
  }
  for (double v : {du_quad, dv_quad, dr_quad}) {
    if (!std::isfinite(v) || v < 0) {
      return absl::InvalidArgumentError("quadratic damping must be finite and >= 0");
    }
  }
  if (!(m23 * m23 < m22 * m33)) {
    return absl::InvalidArgumentError(
        "the mass matrix must be positive definite (m23^2 < m22 m33)");
  }
  return absl::OkStatus();
}

namespace {

// The full model's kinetics: M nu_dot = g(nu, w) with w = tau + d, and
// M^-1 of the symmetric sway-yaw block.
struct FullKinetics {
  double det;  // m22 m33 - m23^2
  Vector3d Solve(const ShipParams& p, const Vector3d& g) const {
    return {g[0] / p.m11, (p.m33 * g[1] - p.m23 * g[2]) / det, (p.m22 * g[2] - p.m23 * g[1]) / det};
  }
};
FullKinetics Full(const ShipParams& p) { return {p.m22 * p.m33 - p.m23 * p.m23}; }

// g = F w - C(nu) nu - D(nu) nu.
Vector3d FullForces(const ShipParams& p, double u, double v, double r, double wu, double wr) {
  const double a = p.m22 * v + p.m23 * r;
  return {wu + a * r - p.d11 * u - p.du_quad * std::abs(u) * u,
          -p.m11 * u * r - p.d22 * v - p.d23 * r - p.dv_quad * std::abs(v) * v,
          wr - a * u + p.m11 * u * v - p.d32 * v - p.d33 * r - p.dr_quad * std::abs(r) * r};
}

}  // namespace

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
  if (!p.Diagonal()) {
    f.tail<3>() = Full(p).Solve(p, FullForces(p, u, v, r, tau[0] + d[0], tau[1] + d[1]));
    return f;
  }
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
  jac.B = InputMatrixB(p);
  if (!p.Diagonal()) {
    // M^-1 dg/dnu, g = F w - C(nu) nu - D(nu) nu (d(|u| u)/du = 2 |u|).
    const double m = p.m22 * v + p.m23 * r;
    Matrix3d dg;
    dg << -p.d11 - 2 * p.du_quad * std::abs(u), p.m22 * r, m + p.m23 * r,      //
        -p.m11 * r, -p.d22 - 2 * p.dv_quad * std::abs(v), -p.m11 * u - p.d23,  //
        -m + p.m11 * v, (p.m11 - p.m22) * u - p.d32,
        -p.m23 * u - p.d33 - 2 * p.dr_quad * std::abs(r);
    const FullKinetics k = Full(p);
    for (int j = 0; j < 3; ++j) a.block<3, 1>(kU, kU + j) = k.Solve(p, dg.col(j));
    return jac;
  }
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
  if (!p.Diagonal()) {
    // C(nu) + D(nu) of the full model, then M^-1 column by column.
    const double r = x[kR];
    const double m = p.m22 * v + p.m23 * r;
    cd << p.d11 + p.du_quad * std::abs(u), 0, -m,               //
        0, p.d22 + p.dv_quad * std::abs(v), p.m11 * u + p.d23,  //
        m, -p.m11 * u + p.d32, p.d33 + p.dr_quad * std::abs(r);
    const FullKinetics k = Full(p);
    for (int j = 0; j < 3; ++j) a.block<3, 1>(3, 3 + j) = -k.Solve(p, cd.col(j));
    return a;
  }
  const Vector3d minv(1.0 / p.m11, 1.0 / p.m22, 1.0 / p.m33);
  a.block<3, 3>(3, 3) = -(minv.asDiagonal() * cd);
  return a;
}

double SteadyTurnDriftAngle(const ShipParams& p, double speed, double yaw_rate) {
  const double u = std::max(speed, 0.1);
  const double c = (p.m11 * u + p.d23) * yaw_rate;  // Coriolis + the yaw rate's sway damping
  double v = -c / p.d22;
  if (p.dv_quad > 0) {
    // dv |v| v + d22 v + c = 0: the root with v of the opposite sign to c.
    const double a = std::abs(c);
    v = -std::copysign(2 * a / (p.d22 + std::sqrt(p.d22 * p.d22 + 4 * p.dv_quad * a)), c);
  }
  return std::atan2(v, u);
}

Matrix62d InputMatrixB(const ShipParams& p) {
  Matrix62d b = Matrix62d::Zero();
  b(kU, 0) = 1.0 / p.m11;
  if (!p.Diagonal()) {
    // M^-1 F: the yaw moment also turns into sway through m23.
    const FullKinetics k = Full(p);
    b(kV, 1) = -p.m23 / k.det;
    b(kR, 1) = p.m22 / k.det;
    return b;
  }
  b(kR, 1) = 1.0 / p.m33;
  return b;
}

}  // namespace shipctl::control
