// The full 3-DOF manoeuvring model (control/ship_model.h, Fossen's form):
// symmetric M with the sway-yaw term, D with the sway-yaw couplings,
// quadratic damping, Coriolis from the full M. Its Jacobians against
// central differences, the paper's factorisation, the RK4 map's Jacobians,
// validation, the conversion from ShipParameters, and the simulator's plant.
#include <cmath>
#include <numbers>
#include <random>

#include "config/config_convert.h"
#include "control/discretization.h"
#include "control/ship_model.h"
#include <gtest/gtest.h>

#include "sim/control_link.h"
#include "sim/disturbances.h"
#include "sim/plant.h"
#include "sim/runner.h"
#include "sim/scenario.h"
#include "tests/testing/model_checks.h"

namespace shipctl::control {
namespace {

using test_support::ExpectRowsNear;
using test_support::InputJacobianByDifferences;
using test_support::RandomInput;
using test_support::RandomState;
using test_support::StateJacobianByDifferences;

constexpr double kPi = std::numbers::pi;

// The paper's ship with couplings and quadratic drag of plausible size: at
// 8 m/s the quadratic surge drag equals the linear one, m23 is 9 % of
// sqrt(m22 m33).
ShipParams FullShip() {
  ShipParams p;
  p.m23 = 3e5;
  p.d23 = 4e5;
  p.d32 = -2e5;
  p.du_quad = 2700;
  p.dv_quad = 2e4;
  p.dr_quad = 1e8;
  return p;
}

TEST(FullShipModelTest, IsNotTheDiagonalModel) {
  EXPECT_TRUE(ShipParams().Diagonal());
  EXPECT_FALSE(FullShip().Diagonal());
  EXPECT_TRUE(FullShip().Validate().ok()) << FullShip().Validate();
}

TEST(FullShipModelTest, JacobiansMatchCentralDifferencesAtRandomStates) {
  const ShipParams p = FullShip();
  std::mt19937_64 rng(42);
  for (int trial = 0; trial < 200; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
    const Vector2d current(0.4, -0.3);
    const ShipJacobians jac = ShipDynamicsJacobians(p, x);
    const Matrix6d a = StateJacobianByDifferences(
        [&](const Vector6d& s) { return ShipDynamics(p, s, tau, d, current); }, x);
    ExpectRowsNear(jac.A, a, 1e-6, "A");
    const Matrix62d b = InputJacobianByDifferences(  // f is affine in tau
        [&](const Vector2d& t) { return ShipDynamics(p, x, t, d, current); }, tau, 1e3);
    ExpectRowsNear(jac.B, b, 1e-6, "B");
    if (HasFailure()) {
      ADD_FAILURE() << "at state " << x.transpose();
      return;
    }
  }
  // The yaw moment also drives sway through m23 (M^-1 F); still no sway input.
  const Matrix62d b = InputMatrixB(p);
  EXPECT_EQ(b, ShipDynamicsJacobians(p, Vector6d::Zero()).B);
  EXPECT_NE(b(kV, 1), 0.0);
  EXPECT_EQ(b(kV, 0), 0.0);
  EXPECT_DOUBLE_EQ(b(kR, 1), p.m22 / (p.m22 * p.m33 - p.m23 * p.m23));
}

TEST(FullShipModelTest, BilinearFactorisationReproducesTheDynamics) {
  const ShipParams p = FullShip();
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 200; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng);
    const Vector6d f = ShipDynamics(p, x, tau);
    const Vector6d g = BilinearA(p, x) * x + InputMatrixB(p) * tau;
    for (int i = 0; i < 6; ++i) {
      EXPECT_NEAR(g[i], f[i], 1e-12 * (1.0 + std::abs(f[i]))) << "component " << i;
    }
  }
}

// With its terms vanishingly small the full model's expressions give the
// diagonal model's numbers (the two code paths are one model).
TEST(FullShipModelTest, VanishingTermsGiveTheDiagonalModel) {
  ShipParams tiny;
  tiny.m23 = 1e-300;
  ASSERT_FALSE(tiny.Diagonal());
  const ShipParams diagonal;
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 50; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng);
    const Vector6d f = ShipDynamics(tiny, x, tau), g = ShipDynamics(diagonal, x, tau);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(f[i], g[i], 1e-12 * (1 + std::abs(g[i])));
    ExpectRowsNear(ShipDynamicsJacobians(tiny, x).A, ShipDynamicsJacobians(diagonal, x).A, 1e-12,
                   "A");
    ExpectRowsNear(BilinearA(tiny, x), BilinearA(diagonal, x), 1e-12, "A(x)");
  }
  ExpectRowsNear(InputMatrixB(tiny), InputMatrixB(diagonal), 1e-12, "B");
}

TEST(FullShipModelTest, Rk4JacobiansMatchFiniteDifferences) {
  const ShipParams p = FullShip();
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 20; ++trial) {
    const Vector6d x = RandomState(rng);
    const Vector2d tau = RandomInput(rng), d = 0.2 * RandomInput(rng);
    const Vector2d current(-0.4, 0.5);
    DiscreteStep step;
    Rk4StepWithJacobians(p, x, tau, d, current, 0.5, 2, &step);
    const Vector6d ref = Rk4Step(p, x, tau, d, current, 0.5, 2);
    for (int i = 0; i < 6; ++i) EXPECT_NEAR(step.x_next[i], ref[i], 1e-12 * (1 + std::abs(ref[i])));
    const Matrix6d a = StateJacobianByDifferences(
        [&](const Vector6d& s) { return Rk4Step(p, s, tau, d, current, 0.5, 2); }, x);
    const Matrix62d b = InputJacobianByDifferences(
        [&](const Vector2d& t) { return Rk4Step(p, x, t, d, current, 0.5, 2); }, tau, 10.0);
    ExpectRowsNear(step.A, a, 1e-6, "A");
    ExpectRowsNear(step.B, b, 1e-6, "B");
    if (HasFailure()) return;
  }
}

TEST(FullShipModelTest, ValidationRefusesAnIndefiniteMassMatrixAndNegativeDrag) {
  ShipParams p = FullShip();
  p.m23 = std::sqrt(p.m22 * p.m33);
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);
  p = FullShip();
  p.dv_quad = -1;
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);
  p = FullShip();
  p.d23 = std::nan("");
  EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument);
  // Negative couplings are physical.
  p = FullShip();
  p.m23 = -p.m23;
  EXPECT_TRUE(p.Validate().ok());
}

TEST(FullShipModelTest, ShipParametersCarryTheTermsAndAreChecked) {
  v1::ShipParameters sp = FromShipParams(FullShip());
  EXPECT_EQ(sp.m23_kgm(), 3e5);
  EXPECT_EQ(sp.dr_quad_kgm2(), 1e8);
  absl::StatusOr<ShipParams> back = ToShipParams(sp);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->m23, 3e5);
  EXPECT_EQ(back->d23, 4e5);
  EXPECT_EQ(back->d32, -2e5);
  EXPECT_EQ(back->du_quad, 2700);
  EXPECT_EQ(back->dv_quad, 2e4);
  EXPECT_EQ(back->dr_quad, 1e8);
  sp.set_m23_kgm(4e6);  // > sqrt(m22 m33) = 3.36e6
  absl::Status s = ToShipParams(sp).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("ship.m23_kgm"), std::string::npos) << s;
  sp = FromShipParams(FullShip());
  sp.set_du_quad_kgpm(-1);
  s = ToShipParams(sp).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("ship.du_quad_kgpm"), std::string::npos) << s;
  // Through the configuration: the terms are kept as given, 0 by default.
  v1::ControllerConfig c;
  *c.mutable_ship() = FromShipParams(FullShip());
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->ship().dv_quad_kgpm(), 2e4);
  e = EffectiveControllerConfig(v1::ControllerConfig());
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->ship().m23_kgm(), 0.0);
  c.mutable_ship()->set_m23_kgm(4e6);
  EXPECT_EQ(EffectiveControllerConfig(c).status().code(), absl::StatusCode::kInvalidArgument);
  // Quadratic drag so strong that the time constant at speed leaves the
  // integrations' range: refused, naming the field.
  *c.mutable_ship() = FromShipParams(FullShip());
  c.mutable_ship()->set_dr_quad_kgm2(1e12);
  s = EffectiveControllerConfig(c).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("ship.dr_quad_kgm2"), std::string::npos) << s;
}

// The plant integrates the full model: the steady surge speed under a held
// thrust solves d11 U + du_quad U^2 = tau (straight ahead: v = r = 0).
TEST(FullShipModelTest, ThePlantIntegratesTheFullModel) {
  const ShipParams p = FullShip();
  absl::StatusOr<sim::Plant> plant = sim::Plant::Create(p, InputBounds(), Vector6d::Zero());
  ASSERT_TRUE(plant.ok()) << plant.status();
  const double tau = 1.5e5;
  sim::ZeroDisturbance none;
  for (int k = 0; k < 600; ++k) {
    ASSERT_TRUE(plant->Advance(Vector2d(tau, 0), 0.5, 10, none, 0.5 * k).ok());
  }
  const double want = (-p.d11 + std::sqrt(p.d11 * p.d11 + 4 * p.du_quad * tau)) / (2 * p.du_quad);
  EXPECT_NEAR(plant->state()[kU], want, 1e-6 * want);
  EXPECT_LT(want, tau / p.d11);  // slower than the linear model's steady speed
  // A yaw moment makes it sway through m23 from the first instant.
  absl::StatusOr<sim::Plant> turning = sim::Plant::Create(p, InputBounds(), Vector6d::Zero());
  ASSERT_TRUE(turning.ok());
  ASSERT_TRUE(turning->Advance(Vector2d(0, 1e5), 0.1, 10, none, 0.0).ok());
  EXPECT_LT(turning->state()[kV], 0.0);  // -m23 / det x tau_r
}

// Closed loop on the paper's path (cut to 450 s: the line and the first
// half of the circle) with a full-model plant: the LTV MPC whose model is the
// full one tracks, and better than with the paper's diagonal model of the
// same ship. Measured on the whole paper scenario (800 s, direct observer;
// paper.textproto with this plant, ship_sim --controller_config='ship {...}'):
// 0.039 m RMS with the full model, 0.224 m with the diagonal one (0.0094 m
// when plant and model are both diagonal).
double ClosedLoopRms(bool full_nominal) {
  absl::StatusOr<sim::v1::Scenario> s =
      sim::LoadScenarioFile(std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios/paper.textproto");
  EXPECT_TRUE(s.ok()) << s.status();
  s->set_duration_s(450);
  *s->mutable_plant() = FromShipParams(FullShip());
  if (full_nominal) *s->mutable_controller()->mutable_ship() = FromShipParams(FullShip());
  absl::StatusOr<sim::v1::Scenario> e = sim::EffectiveScenario(*s);
  EXPECT_TRUE(e.ok()) << e.status();
  if (!e.ok()) return -1;
  EXPECT_EQ(e->plant().m23_kgm(), 3e5);
  std::unique_ptr<sim::ControlLink> link = sim::MakeInProcessLink();
  absl::StatusOr<sim::RunResult> r = sim::RunClosedLoop(*e, *link, {});
  EXPECT_TRUE(r.ok()) << r.status();
  if (!r.ok()) return -1;
  EXPECT_EQ(r->window.fallbacks, 0);
  return r->window.position_error_m.rms();
}

TEST(FullShipModelTest, TheMpcWithTheFullModelTracksAFullModelPlant) {
  const double full = ClosedLoopRms(true);
  const double diagonal = ClosedLoopRms(false);
  EXPECT_GT(full, 0);
  EXPECT_LT(full, 0.2);
  EXPECT_LT(full, diagonal) << "full " << full << " m, diagonal " << diagonal << " m";
}

// A hull held at constant inputs settles into a steady turn; the angle
// between its course and its heading there is SteadyTurnDriftAngle at its
// settled surge speed and yaw rate: on the diagonal model, with the
// couplings and quadratic drag, turning either way, and 0 on a straight run.
TEST(FullShipModelTest, SteadyTurnDriftAngleIsTheSettledTurnsCourseMinusHeading) {
  ShipParams sway_quad = FullShip();
  sway_quad.d23 = 0;
  for (const ShipParams& p : {ShipParams(), FullShip(), sway_quad}) {
    for (const double yaw_nm : {2e5, -1.5e5, 0.0}) {
      Vector6d x = Vector6d::Zero();
      x[kU] = 4;
      const Vector2d tau(1e5, yaw_nm);
      const double dt = 0.05;
      for (int k = 0; k < 40000; ++k) {  // 2000 s, many times every time constant
        const Vector6d k1 = ShipDynamics(p, x, tau);
        const Vector6d k2 = ShipDynamics(p, x + 0.5 * dt * k1, tau);
        const Vector6d k3 = ShipDynamics(p, x + 0.5 * dt * k2, tau);
        const Vector6d k4 = ShipDynamics(p, x + dt * k3, tau);
        x += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
      }
      ASSERT_LT(ShipDynamics(p, x, tau).tail<3>().norm(), 1e-9) << "not settled";
      const double beta = SteadyTurnDriftAngle(p, x[kU], x[kR]);
      EXPECT_NEAR(beta, std::atan2(x[kV], x[kU]), 1e-9) << yaw_nm;
      if (yaw_nm == 0) {
        EXPECT_EQ(beta, 0.0);
      } else {
        EXPECT_GT(std::abs(beta), 1e-3) << yaw_nm;  // the check has something to check
      }
    }
  }
}

}  // namespace
}  // namespace shipctl::control
