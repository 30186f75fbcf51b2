// Core value types of the shipctl control library.
//
// Units are SI throughout (m, rad, s, N, N m). State vector x = [x, y, psi,
// u, v, r] (docs/design.md, "Model"): earth-fixed NED position and heading, then the
// body-fixed velocity relative to the water. Input tau = [tau_u, tau_r].
// Nothing in control/ does I/O or knows about protobuf or gRPC.
#ifndef SHIPCTL_CONTROL_TYPES_H_
#define SHIPCTL_CONTROL_TYPES_H_

#include "absl/status/status.h"
#include <Eigen/Core>

namespace shipctl::control {

using Vector2d = Eigen::Vector2d;
using Vector3d = Eigen::Vector3d;
using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix3d = Eigen::Matrix3d;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
using Matrix62d = Eigen::Matrix<double, 6, 2>;

// Index names into the state vector.
enum StateIndex : int { kX = 0, kY = 1, kPsi = 2, kU = 3, kV = 4, kR = 5 };

// The scale of the inputs (1e5 N and 1e5 N m): the paper's GA bounds and
// disturbance signals are in these units (docs/design.md, "Model"). Solvers work in
// scaled inputs internally so that forces and moments are O(1).
inline constexpr double kInputScale = 1e5;

// Parameters of the 3-DOF model, eq. 1-3, defaulting to Table 1.
struct ShipParams {
  double m11 = 120e3;    // kg
  double m22 = 177.9e3;  // kg
  double m33 = 636e5;    // kg m^2
  double d11 = 215e2;    // kg/s
  double d22 = 177e3;    // kg/s
  double d33 = 802e4;    // kg m^2/s
  // The full 3-DOF manoeuvring model (Fossen's form, ship_model.h); all 0 is
  // the paper's diagonal linear model.
  double m23 = 0;      // sway-yaw added mass, M symmetric (m32 = m23), kg m
  double d23 = 0;      // sway damping from the yaw rate, kg m/s
  double d32 = 0;      // yaw damping from the sway speed, kg m/s
  double du_quad = 0;  // quadratic surge damping (on |u| u), kg/m
  double dv_quad = 0;  // quadratic sway damping (on |v| v), kg/m
  double dr_quad = 0;  // quadratic yaw damping (on |r| r), kg m^2

  // Whether the coupling and quadratic terms are all 0.
  bool Diagonal() const {
    return m23 == 0 && d23 == 0 && d32 == 0 && du_quad == 0 && dv_quad == 0 && dr_quad == 0;
  }

  // OK when the six diagonal parameters are finite and > 0, the couplings
  // finite, the quadratic terms finite and >= 0, and M positive definite
  // (m23^2 < m22 m33).
  absl::Status Validate() const;
};

// Box bounds on the applied input (notes' reading of Table 1 by default).
struct InputBounds {
  Vector2d min{-2e5, -3e5};
  Vector2d max{2e5, 3e5};

  // OK when finite and min < max componentwise.
  absl::Status Validate() const;
  Vector2d Clip(const Vector2d& tau) const { return tau.cwiseMax(min).cwiseMin(max); }
  bool Contains(const Vector2d& tau, double tol = 0.0) const {
    return (tau.array() >= min.array() - tol).all() && (tau.array() <= max.array() + tol).all();
  }
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_TYPES_H_
