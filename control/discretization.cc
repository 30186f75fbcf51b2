#include "control/discretization.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "control/ship_model.h"

namespace shipctl::control {

absl::StatusOr<int> SubstepCount(double span_s, double max_substep_s) {
  // Far below INT_MAX, and far above what the library's substep lengths need.
  constexpr double kMaxSubsteps = 1e6;
  if (!std::isfinite(max_substep_s) || max_substep_s <= 0) {
    return absl::InvalidArgumentError("substep length must be finite and > 0");
  }
  if (!std::isfinite(span_s) || span_s < 0 || span_s > kMaxIntegrationSpanS) {
    return absl::InvalidArgumentError(
        absl::StrCat("time span ", span_s, " s is not in [0, ", kMaxIntegrationSpanS, "] s"));
  }
  const double n = std::max(1.0, std::ceil(span_s / max_substep_s));  // in double: no overflow
  if (n > kMaxSubsteps) {
    return absl::InvalidArgumentError(
        absl::StrCat("time span ", span_s, " s needs more than 1e6 substeps"));
  }
  return static_cast<int>(n);
}

Vector6d Rk4Step(const ShipParams& p, const Vector6d& x, const Vector2d& tau, const Vector2d& d,
                 const Vector2d& current, double dt, int substeps) {
  const double h = dt / substeps;
  Vector6d xs = x;
  for (int s = 0; s < substeps; ++s) {
    const Vector6d k1 = ShipDynamics(p, xs, tau, d, current);
    const Vector6d k2 = ShipDynamics(p, xs + 0.5 * h * k1, tau, d, current);
    const Vector6d k3 = ShipDynamics(p, xs + 0.5 * h * k2, tau, d, current);
    const Vector6d k4 = ShipDynamics(p, xs + h * k3, tau, d, current);
    xs += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return xs;
}

namespace {

// The sensitivities that can change: W = [dx/dpsi0, dx/du0, dx/dv0, dx/dr0,
// dx/dtau] (6 x 6). f does not depend on the position, so dx/dx0 and dx/dy0
// stay the unit vectors e1, e2 and are not integrated.
using Sensitivity = Eigen::Matrix<double, 6, 6>;

// out = A(x) w + [0 | B], with A = df/dx applied through its 16 non-zeros
// (ShipDynamicsJacobians) instead of a dense 6 x 6 product.
void SensitivityRate(const ShipParams& p, const Vector6d& x, const Sensitivity& w,
                     Sensitivity* out) {
  if (!p.Diagonal()) {
    // The full model's kinetics block is dense: the plain product.
    const ShipJacobians jac = ShipDynamicsJacobians(p, x);
    out->noalias() = jac.A * w;
    out->rightCols<2>() += jac.B;
    return;
  }
  const double psi = x[kPsi], u = x[kU], v = x[kV], r = x[kR];
  const double c = std::cos(psi), s = std::sin(psi);
  const double a_x_psi = -u * s - v * c, a_y_psi = u * c - v * s;
  const double a_uu = -p.d11 / p.m11, a_uv = p.m22 * r / p.m11, a_ur = p.m22 * v / p.m11;
  const double a_vu = -p.m11 * r / p.m22, a_vv = -p.d22 / p.m22, a_vr = -p.m11 * u / p.m22;
  const double a_ru = (p.m11 - p.m22) * v / p.m33, a_rv = (p.m11 - p.m22) * u / p.m33,
               a_rr = -p.d33 / p.m33;
  out->row(kX) = a_x_psi * w.row(kPsi) + c * w.row(kU) - s * w.row(kV);
  out->row(kY) = a_y_psi * w.row(kPsi) + s * w.row(kU) + c * w.row(kV);
  out->row(kPsi) = w.row(kR);
  out->row(kU) = a_uu * w.row(kU) + a_uv * w.row(kV) + a_ur * w.row(kR);
  out->row(kV) = a_vu * w.row(kU) + a_vv * w.row(kV) + a_vr * w.row(kR);
  out->row(kR) = a_ru * w.row(kU) + a_rv * w.row(kV) + a_rr * w.row(kR);
  (*out)(kU, 4) += 1.0 / p.m11;  // + B
  (*out)(kR, 5) += 1.0 / p.m33;
}

}  // namespace

void Rk4StepWithJacobians(const ShipParams& p, const Vector6d& x, const Vector2d& tau,
                          const Vector2d& d, const Vector2d& current, double dt, int substeps,
                          DiscreteStep* out) {
  // RK4 applied to x' = f(x) and W' = A(x) W + [0 | B]: the result is the
  // exact Jacobian of the RK4 map (the chain rule through its stages).
  const double h = dt / substeps;
  Vector6d xs = x;
  Sensitivity w = Sensitivity::Zero();
  w.block<4, 4>(2, 0).setIdentity();
  Sensitivity l1, l2, l3, l4;
  for (int step = 0; step < substeps; ++step) {
    const Vector6d k1 = ShipDynamics(p, xs, tau, d, current);
    SensitivityRate(p, xs, w, &l1);
    const Vector6d x2 = xs + 0.5 * h * k1;
    const Vector6d k2 = ShipDynamics(p, x2, tau, d, current);
    SensitivityRate(p, x2, w + 0.5 * h * l1, &l2);
    const Vector6d x3 = xs + 0.5 * h * k2;
    const Vector6d k3 = ShipDynamics(p, x3, tau, d, current);
    SensitivityRate(p, x3, w + 0.5 * h * l2, &l3);
    const Vector6d x4 = xs + h * k3;
    const Vector6d k4 = ShipDynamics(p, x4, tau, d, current);
    SensitivityRate(p, x4, w + h * l3, &l4);
    xs += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    w += (h / 6.0) * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
  }
  out->x_next = xs;
  out->A.setZero();
  out->A(kX, kX) = 1.0;
  out->A(kY, kY) = 1.0;
  out->A.rightCols<4>() = w.leftCols<4>();
  out->B = w.rightCols<2>();
}

}  // namespace shipctl::control
