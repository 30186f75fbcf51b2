// The 3-DOF ship model of eq. 1-6: analytic Jacobians against finite
// differences, the bilinear factorisation of eq. 4-6 against the dynamics,
// where the current and the disturbance enter, and the rotation J(psi).
#include "control/ship_model.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "tests/testing/model_checks.h"

namespace shipctl::control {
namespace {

using test_support::ExpectRowsNear;
using test_support::InputJacobianByDifferences;
using test_support::RandomInput;
using test_support::RandomState;
using test_support::StateJacobianByDifferences;

constexpr double kPi = std::numbers::pi;

Matrix6d NumericA(const ShipParams& p, const Vector6d& x, const Vector2d& tau, const Vector2d& d,
                  const Vector2d& current) {
  return StateJacobianByDifferences(
      [&](const Vector6d& s) { return ShipDynamics(p, s, tau, d, current); }, x);
}

TEST(ShipModelTest, JacobianAMatchesCentralDifferencesAtRandomStates) {
  const ShipParams p;
  std::mt19937_64 rng(42);
  for (int trial = 0; trial < 200; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng);
    const ShipJacobians jac = ShipDynamicsJacobians(p, x);
    ExpectRowsNear(jac.A, NumericA(p, x, tau, Vector2d::Zero(), Vector2d::Zero()), 1e-6, "A");
    if (HasFailure()) {
      ADD_FAILURE() << "at state " << x.transpose();
      return;
    }
  }
}

TEST(ShipModelTest, JacobianADoesNotDependOnInputDisturbanceOrCurrent) {
  const ShipParams p;
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng), d = 0.3 * RandomInput(rng);
    const Vector2d current(0.7, -0.4);
    ExpectRowsNear(ShipDynamicsJacobians(p, x).A, NumericA(p, x, tau, d, current), 1e-6, "A");
  }
}

TEST(ShipModelTest, JacobianBMatchesDifferencesInInputAndInDisturbance) {
  const ShipParams p;
  std::mt19937_64 rng(3);
  for (int trial = 0; trial < 50; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng);
    const Matrix62d b = ShipDynamicsJacobians(p, x).B;
    EXPECT_EQ(b, InputMatrixB(p));
    const double h = 1e3;  // N; f is affine in tau and d
    const Matrix62d b_tau = InputJacobianByDifferences(
        [&](const Vector2d& t) { return ShipDynamics(p, x, t); }, tau, h);
    const Matrix62d b_d = InputJacobianByDifferences(
        [&](const Vector2d& e) { return ShipDynamics(p, x, tau, e); }, Vector2d::Zero(), h);
    ExpectRowsNear(b, b_tau, 1e-6, "B(tau)");
    ExpectRowsNear(b, b_d, 1e-6, "B(d)");
  }
  // No sway input (underactuated), and the surge/yaw channels are 1/m11, 1/m33.
  const Matrix62d b = InputMatrixB(p);
  EXPECT_EQ(b.row(kV).norm(), 0.0);
  EXPECT_EQ((b.topRows<3>().norm()), 0.0);
  EXPECT_DOUBLE_EQ(b(kU, 0), 1.0 / p.m11);
  EXPECT_DOUBLE_EQ(b(kR, 1), 1.0 / p.m33);
  EXPECT_EQ(b(kU, 1), 0.0);
  EXPECT_EQ(b(kR, 0), 0.0);
}

TEST(ShipModelTest, BilinearFactorisationReproducesTheDynamics) {
  // eq. 4-6: f(x, tau, 0, 0) = A(x) x + B tau.
  const ShipParams p;
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 200; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng);
    const Vector6d f = ShipDynamics(p, x, tau, Vector2d::Zero(), Vector2d::Zero());
    const Vector6d g = BilinearA(p, x) * x + InputMatrixB(p) * tau;
    for (int i = 0; i < 6; ++i) {
      EXPECT_NEAR(g[i], f[i], 1e-12 * (1.0 + std::abs(f[i]))) << "component " << i;
    }
  }
}

TEST(ShipModelTest, BilinearAHasThePaperStructure) {
  // A(x) = [[0, J(psi)], [0, -M^-1 (C(nu) + D)]]: no dependence on position,
  // zero left column block.
  const ShipParams p;
  Vector6d x;
  x << 10, -20, 0.4, 3.0, -0.2, 0.05;
  const Matrix6d a = BilinearA(p, x);
  EXPECT_EQ(a.leftCols<3>().norm(), 0.0);
  EXPECT_TRUE((a.topRightCorner<3, 3>().isApprox(RotationJ(0.4), 1e-15)));
  // Damping on the diagonal.
  EXPECT_DOUBLE_EQ(a(kU, kU), -p.d11 / p.m11);
  EXPECT_DOUBLE_EQ(a(kV, kV), -p.d22 / p.m22);
  EXPECT_DOUBLE_EQ(a(kR, kR), -p.d33 / p.m33);
  Vector6d x2 = x;
  x2[kX] += 100;
  x2[kY] -= 50;
  EXPECT_EQ(BilinearA(p, x2), a);
}

TEST(ShipModelTest, CurrentOnlyEntersTheKinematics) {
  const ShipParams p;
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 50; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
    const Vector2d current(std::uniform_real_distribution<double>(-2, 2)(rng),
                           std::uniform_real_distribution<double>(-2, 2)(rng));
    const Vector6d diff = ShipDynamics(p, x, tau, d, current) - ShipDynamics(p, x, tau, d);
    EXPECT_NEAR(diff[kX], current[0], 1e-12);
    EXPECT_NEAR(diff[kY], current[1], 1e-12);
    EXPECT_EQ(diff[kPsi], 0.0);
    EXPECT_EQ(diff[kU], 0.0);
    EXPECT_EQ(diff[kV], 0.0);
    EXPECT_EQ(diff[kR], 0.0);
  }
}

TEST(ShipModelTest, DisturbanceEntersThroughTheInputChannels) {
  // M nu_dot + C nu + D nu = F (tau + d).
  const ShipParams p;
  std::mt19937_64 rng(6);
  for (int trial = 0; trial < 50; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
    const Vector6d a = ShipDynamics(p, x, tau, d), b = ShipDynamics(p, x, tau + d);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(a[i], b[i], 1e-12 * (1 + std::abs(b[i])));
  }
}

TEST(ShipModelTest, SteadyStatesMatchTheClosedForm) {
  const ShipParams p;
  // Steady surge at tau_u / d11 (notes: 86 kN holds 4 m/s).
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  const Vector6d f = ShipDynamics(p, x, Vector2d(p.d11 * 4.0, 0.0));
  EXPECT_NEAR(f[kU], 0.0, 1e-15);
  EXPECT_NEAR(f[kX], 4.0, 1e-15);
  EXPECT_EQ(f[kY], 0.0);
  // Heading 90 degrees: the surge speed moves the ship east (NED).
  x[kPsi] = kPi / 2;
  const Vector6d g = ShipDynamics(p, x, Vector2d::Zero());
  EXPECT_NEAR(g[kX], 0.0, 1e-14);
  EXPECT_NEAR(g[kY], 4.0, 1e-14);
  // A yaw rate turns the heading.
  x[kR] = 0.02;
  EXPECT_EQ(ShipDynamics(p, x, Vector2d::Zero())[kPsi], 0.02);
}

TEST(ShipModelTest, RotationJIsAProperRotationAboutTheVertical) {
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> ang(-10.0, 10.0);
  for (int trial = 0; trial < 100; ++trial) {
    const double a = ang(rng), b = ang(rng);
    const Matrix3d j = RotationJ(a);
    EXPECT_TRUE((j.transpose() * j).isApprox(Matrix3d::Identity(), 1e-14));
    EXPECT_NEAR(j.determinant(), 1.0, 1e-14);
    EXPECT_EQ(j(2, 2), 1.0);
    EXPECT_EQ(j(0, 2), 0.0);
    EXPECT_EQ(j(2, 0), 0.0);
    // Body x axis -> (cos psi, sin psi) in NED; composition adds angles.
    EXPECT_NEAR(j(0, 0), std::cos(a), 1e-15);
    EXPECT_NEAR(j(1, 0), std::sin(a), 1e-15);
    EXPECT_TRUE((RotationJ(a) * RotationJ(b)).isApprox(RotationJ(a + b), 1e-12));
  }
}

TEST(ShipModelTest, ParameterAndBoundValidation) {
  EXPECT_TRUE(ShipParams{}.Validate().ok());
  ShipParams p;
  p.m33 = 0;
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);
  p = ShipParams{};
  p.d22 = -1;
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);
  p = ShipParams{};
  p.m11 = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);

  InputBounds b;
  EXPECT_TRUE(b.Validate().ok());
  EXPECT_EQ(b.min, Vector2d(-2e5, -3e5));
  EXPECT_EQ(b.max, Vector2d(2e5, 3e5));
  EXPECT_EQ(b.Clip(Vector2d(5e5, -5e5)), Vector2d(2e5, -3e5));
  EXPECT_TRUE(b.Contains(Vector2d(2e5, -3e5)));
  EXPECT_FALSE(b.Contains(Vector2d(2e5 + 1, 0)));
  b.min[1] = b.max[1];
  EXPECT_EQ(b.Validate().code(), absl::StatusCode::kInvalidArgument);
  b = InputBounds{};
  b.max[0] = std::numeric_limits<double>::infinity();
  EXPECT_EQ(b.Validate().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl::control
