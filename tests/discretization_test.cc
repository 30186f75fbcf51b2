// RK4 discretisation of the ship model with zero-order hold, and the exact
// Jacobians of the RK4 map (variational equations) that the LTV prediction
// uses.
#include "control/discretization.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "control/ship_model.h"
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

struct Case {
  double dt;
  int substeps;
};

TEST(DiscretizationTest, StepWithJacobiansReturnsTheSameStateAsRk4Step) {
  const ShipParams p;
  std::mt19937_64 rng(1);
  for (const Case c : {Case{0.5, 1}, Case{0.5, 4}, Case{2.0, 10}, Case{0.05, 1}}) {
    for (int trial = 0; trial < 20; ++trial) {
      const Vector6d x = RandomState(rng);
      const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
      const Vector2d current(0.3, -0.6);
      DiscreteStep step;
      Rk4StepWithJacobians(p, x, tau, d, current, c.dt, c.substeps, &step);
      const Vector6d ref = Rk4Step(p, x, tau, d, current, c.dt, c.substeps);
      for (int i = 0; i < 6; ++i) {
        EXPECT_NEAR(step.x_next[i], ref[i], 1e-12 * (1 + std::abs(ref[i])))
            << "dt " << c.dt << " substeps " << c.substeps << " component " << i;
      }
    }
  }
}

TEST(DiscretizationTest, JacobiansMatchFiniteDifferencesOfRk4Step) {
  const ShipParams p;
  std::mt19937_64 rng(2);
  for (const Case c : {Case{0.5, 1}, Case{0.5, 3}, Case{1.0, 2}}) {
    for (int trial = 0; trial < 20; ++trial) {
      const Vector6d x = RandomState(rng);
      const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
      const Vector2d current(-0.4, 0.5);
      DiscreteStep step;
      Rk4StepWithJacobians(p, x, tau, d, current, c.dt, c.substeps, &step);

      const Matrix6d a_num = StateJacobianByDifferences(
          [&](const Vector6d& s) { return Rk4Step(p, s, tau, d, current, c.dt, c.substeps); }, x);
      const double h = 10.0;  // N, N m (inputs are ~1e5)
      const Matrix62d b_num = InputJacobianByDifferences(
          [&](const Vector2d& t) { return Rk4Step(p, x, t, d, current, c.dt, c.substeps); }, tau,
          h);
      const Matrix62d bd_num = InputJacobianByDifferences(
          [&](const Vector2d& e) { return Rk4Step(p, x, tau, e, current, c.dt, c.substeps); }, d,
          h);
      ExpectRowsNear(step.A, a_num, 1e-6, "A");
      ExpectRowsNear(step.B, b_num, 1e-6, "B");
      ExpectRowsNear(step.B, bd_num, 1e-6, "B(d)");
      if (HasFailure()) {
        ADD_FAILURE() << "dt " << c.dt << " substeps " << c.substeps << " x " << x.transpose();
        return;
      }
    }
  }
}

TEST(DiscretizationTest, JacobiansOfAZeroStepAreTheIdentity) {
  const ShipParams p;
  Vector6d x;
  x << 1, 2, 0.3, 4, 0.1, 0.01;
  DiscreteStep step;
  Rk4StepWithJacobians(p, x, Vector2d(1e5, 0), Vector2d::Zero(), Vector2d::Zero(), 0.0, 1, &step);
  EXPECT_EQ(step.x_next, x);
  EXPECT_EQ(step.A, Matrix6d::Identity());
  EXPECT_EQ(step.B, Matrix62d::Zero());
}

TEST(DiscretizationTest, Rk4ConvergesAtFourthOrder) {
  // A turning, accelerating manoeuvre over 10 s; the reference is RK4 with a
  // step 64 times finer than the finest one measured.
  const ShipParams p;
  Vector6d x0;
  x0 << 0, 0, 0.2, 1.0, 0.3, 0.05;
  const Vector2d tau(2e5, 3e5), d(-1e4, 2e4);
  const Vector2d current(0.5, 0.2);
  const double t = 10.0;
  const Vector6d ref = Rk4Step(p, x0, tau, d, current, t, 80 * 64);
  double prev_err = 0;
  for (int n : {10, 20, 40, 80}) {
    const double err = (Rk4Step(p, x0, tau, d, current, t, n) - ref).norm();
    ASSERT_GT(err, 0.0);
    if (prev_err > 0) {
      const double order = std::log2(prev_err / err);
      EXPECT_GT(order, 3.7) << "n " << n << " err " << err << " prev " << prev_err;
      EXPECT_LT(order, 4.3) << "n " << n << " err " << err << " prev " << prev_err;
    }
    prev_err = err;
  }
}

TEST(DiscretizationTest, Rk4StepAgreesWithTheSteadyTurnAndHeldInput) {
  // Held input (ZOH): one 5 s step of 50 substeps equals ten 0.5 s steps of 5.
  const ShipParams p;
  Vector6d x;
  x << 3, -2, 0.1, 3.5, 0.0, 0.0;
  const Vector2d tau(86e3, 1.4e5), d(5e3, -1e4), c(0.2, 0.1);
  Vector6d y = x;
  for (int k = 0; k < 10; ++k) y = Rk4Step(p, y, tau, d, c, 0.5, 5);
  const Vector6d z = Rk4Step(p, x, tau, d, c, 5.0, 50);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(y[i], z[i], 1e-9 * (1 + std::abs(z[i])));
  // The steady surge speed tau_u / d11 is a fixed point of the surge equation.
  Vector6d s = Vector6d::Zero();
  s[kU] = 4.0;
  const Vector6d s1 =
      Rk4Step(p, s, Vector2d(p.d11 * 4.0, 0), Vector2d::Zero(), Vector2d::Zero(), 0.5, 1);
  EXPECT_NEAR(s1[kU], 4.0, 1e-14);
  EXPECT_NEAR(s1[kX], 2.0, 1e-12);
}

TEST(SubstepCountTest, ComputesInDoubleAndBoundsTheWork) {
  EXPECT_EQ(*SubstepCount(0.5, 0.125), 4);
  EXPECT_EQ(*SubstepCount(0.51, 0.125), 5);
  EXPECT_EQ(*SubstepCount(0.0, 0.25), 1);
  EXPECT_EQ(*SubstepCount(kMaxIntegrationSpanS, 0.25), 2400);
  // static_cast<int>(ceil(1e300 / 0.125)) was undefined behaviour.
  for (double span : {1e300, 1e6, kMaxIntegrationSpanS * (1 + 1e-12), -1.0, std::nan(""),
                      std::numeric_limits<double>::infinity()}) {
    EXPECT_EQ(SubstepCount(span, 0.125).status().code(), absl::StatusCode::kInvalidArgument)
        << span;
  }
  EXPECT_EQ(SubstepCount(1.0, 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SubstepCount(600.0, 1e-300).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl::control
