// The simulator's plant: steady states of the model, RK4 order, saturation,
// disturbance and current inputs, argument checks.
#include "sim/plant.h"

#include <cmath>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "sim/disturbances.h"

namespace shipctl::sim {
namespace {

using control::kPsi;
using control::kR;
using control::kU;
using control::kV;
using control::kX;
using control::kY;

Plant MakePlant(const Vector6d& x0 = Vector6d::Zero(), const ShipParams& p = ShipParams()) {
  auto plant = Plant::Create(p, InputBounds(), x0);
  EXPECT_TRUE(plant.ok()) << plant.status();
  return *std::move(plant);
}

// Holds tau for `seconds` in samples of dt.
void Hold(Plant& plant, const Vector2d& tau, double seconds, DisturbanceSource& dist,
          double dt = 1.0, int substeps = 10, double t0 = 0.0) {
  const int n = static_cast<int>(std::lround(seconds / dt));
  for (int k = 0; k < n; ++k) {
    auto applied = plant.Advance(tau, dt, substeps, dist, t0 + k * dt);
    ASSERT_TRUE(applied.ok()) << applied.status();
  }
}

TEST(PlantTest, SteadySurgeSpeedIsThrustOverDamping) {
  const ShipParams p;
  Plant plant = MakePlant();
  ZeroDisturbance none;
  Hold(plant, Vector2d(86e3, 0), 200, none);
  EXPECT_NEAR(plant.state()[kU], 86e3 / p.d11, 1e-9);  // 4 m/s
  EXPECT_EQ(plant.state()[kV], 0);
  EXPECT_EQ(plant.state()[kR], 0);
  EXPECT_EQ(plant.state()[kPsi], 0);
  EXPECT_EQ(plant.saturation_events(), 0);
}

TEST(PlantTest, InputDisturbanceAddsToThrustAndCurrentToGroundVelocity) {
  const ShipParams p;
  Plant plant = MakePlant();
  CompositeDisturbance dist;
  dist.Add(std::make_unique<ConstantForce>(Vector2d(-1000, 0)));
  auto current =
      OceanCurrent::Create({.speed_mps = 0.5, .direction_rad = std::numbers::pi / 2}, 1.0, 1);
  ASSERT_TRUE(current.ok()) << current.status();
  dist.Add(*std::move(current));
  Hold(plant, Vector2d(86e3, 0), 200, dist);
  // Relative velocity: (tau + d) / d11; the current drifts the ship east only.
  EXPECT_NEAR(plant.state()[kU], 85e3 / p.d11, 1e-9);
  EXPECT_NEAR(plant.state()[kY], 0.5 * 200, 1e-9);
  EXPECT_EQ(plant.state()[kV], 0);
}

// Steady state of the model under constant tau (docs/design.md, "Model"):
//   0 = m22 v r - d11 u + tau_u,  0 = -m11 u r - d22 v,  0 = (m11 - m22) u v - d33 r + tau_r.
// The second gives v = -m11 u r / d22; then u(r) = tau_u / (d11 + m11 m22 r^2 / d22) and
// r solves r (d33 + (m11 - m22) m11 u(r)^2 / d22) = tau_r (bisection).
struct SteadyTurn {
  double u, v, r, radius;
};
SteadyTurn SolveSteadyTurn(const ShipParams& p, double tau_u, double tau_r) {
  auto u_of = [&](double r) { return tau_u / (p.d11 + p.m11 * p.m22 * r * r / p.d22); };
  auto g = [&](double r) {
    const double u = u_of(r);
    return r * (p.d33 + (p.m11 - p.m22) * p.m11 * u * u / p.d22) - tau_r;
  };
  double lo = 0, hi = 1;
  EXPECT_LT(g(lo), 0);
  EXPECT_GT(g(hi), 0);
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (g(mid) < 0 ? lo : hi) = mid;
  }
  SteadyTurn s;
  s.r = 0.5 * (lo + hi);
  s.u = u_of(s.r);
  s.v = -p.m11 * s.u * s.r / p.d22;
  s.radius = std::hypot(s.u, s.v) / s.r;
  return s;
}

// Radius of the circle through three points.
double Circumradius(const Vector2d& a, const Vector2d& b, const Vector2d& c) {
  const double ab = (b - a).norm(), bc = (c - b).norm(), ca = (a - c).norm();
  const double cross = (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0];
  return ab * bc * ca / (2 * std::abs(cross));
}

TEST(PlantTest, SteadyTurningRadiusMatchesClosedForm) {
  const ShipParams p;
  const Vector2d tau(83.2e3, 143e3);  // about the paper's circle (docs/design.md, "Model")
  const SteadyTurn expected = SolveSteadyTurn(p, tau[0], tau[1]);
  EXPECT_NEAR(expected.radius, 200, 10);  // sanity: the paper's circle
  EXPECT_LT(expected.v, 0);

  Plant plant = MakePlant(Vector6d((Vector6d() << 0, 0, 0, 3.9, 0, 0).finished()));
  ZeroDisturbance none;
  Hold(plant, tau, 600, none);
  EXPECT_NEAR(plant.state()[kU], expected.u, 1e-7);
  EXPECT_NEAR(plant.state()[kV], expected.v, 1e-8);
  EXPECT_NEAR(plant.state()[kR], expected.r, 1e-10);

  // The trajectory over the next 3 samples lies on a circle of that radius.
  std::vector<Vector2d> pts;
  for (int k = 0; k < 3; ++k) {
    pts.push_back(plant.state().head<2>());
    Hold(plant, tau, 20, none, 1.0, 10, 600 + 20 * k);
  }
  EXPECT_NEAR(Circumradius(pts[0], pts[1], pts[2]), expected.radius, 1e-6 * expected.radius);
}

// Error of integrating 20 s (10 ZOH samples of 2 s, time-varying input,
// disturbance and current) with `substeps` per sample.
Vector6d Integrate(int substeps) {
  Vector6d x0;
  x0 << 10, -5, 0.3, 3.0, 0.2, 0.02;
  Plant plant = MakePlant(x0);
  CompositeDisturbance dist;
  dist.Add(std::make_unique<PaperDisturbance>(5.0));
  dist.Add(*OceanCurrent::Create({.speed_mps = 0.4, .direction_rad = 1.0}, 2.0, 7));
  for (int k = 0; k < 10; ++k) {
    const Vector2d tau(1e5 + 5e4 * std::sin(k), 2e5 * std::cos(0.7 * k));
    EXPECT_TRUE(plant.Advance(tau, 2.0, substeps, dist, 2.0 * k).ok());
  }
  return plant.state();
}

TEST(PlantTest, Rk4ConvergesAtFourthOrder) {
  const Vector6d reference = Integrate(1024);
  const std::vector<int> substeps = {4, 8, 16, 32};  // h = 0.5 .. 0.0625 s
  std::vector<double> errors;
  for (int n : substeps) errors.push_back((Integrate(n) - reference).norm());
  // Halving h divides the error by ~2^4 (approaching 16 from above as h shrinks).
  for (size_t i = 0; i + 1 < errors.size(); ++i) {
    const double ratio = errors[i] / errors[i + 1];
    EXPECT_GT(ratio, 14.0) << "h=" << 2.0 / substeps[i] << ": " << errors[i] << " / "
                           << errors[i + 1];
    EXPECT_LT(ratio, 18.5) << "h=" << 2.0 / substeps[i] << ": " << errors[i] << " / "
                           << errors[i + 1];
  }
  EXPECT_NEAR(errors[errors.size() - 2] / errors.back(), 16.0, 1.0);
  EXPECT_GT(errors.back(), 1e-11);  // still well above round-off
}

TEST(PlantTest, SaturatesAndCountsEvents) {
  const ShipParams p;
  Plant plant = MakePlant();
  ZeroDisturbance none;
  auto applied = plant.Advance(Vector2d(5e5, -1e6), 1.0, 10, none, 0.0);
  ASSERT_TRUE(applied.ok()) << applied.status();
  EXPECT_EQ(*applied, Vector2d(2e5, -3e5));
  EXPECT_TRUE(plant.last_saturated());
  applied = plant.Advance(Vector2d(1e5, -1e6), 1.0, 10, none, 1.0);
  ASSERT_TRUE(applied.ok());
  EXPECT_EQ(*applied, Vector2d(1e5, -3e5));
  applied = plant.Advance(Vector2d(1e5, 0), 1.0, 10, none, 2.0);
  ASSERT_TRUE(applied.ok());
  EXPECT_FALSE(plant.last_saturated());
  EXPECT_EQ(plant.saturation_events(), 2);
  EXPECT_EQ(plant.surge_saturation_events(), 1);
  EXPECT_EQ(plant.yaw_saturation_events(), 2);

  // Held at the bound for long: the speed is the bound's, not the request's.
  Plant fast = MakePlant();
  Hold(fast, Vector2d(1e7, 0), 200, none);
  EXPECT_NEAR(fast.state()[kU], 2e5 / p.d11, 1e-8);
  EXPECT_EQ(fast.saturation_events(), 200);
}

TEST(PlantTest, MismatchedParametersChangeTheWorld) {
  ShipParams heavy_drag;
  heavy_drag.d11 *= 2;
  Plant plant = MakePlant(Vector6d::Zero(), heavy_drag);
  ZeroDisturbance none;
  Hold(plant, Vector2d(86e3, 0), 200, none);
  EXPECT_NEAR(plant.state()[kU], 2.0, 1e-9);
}

TEST(PlantTest, RejectsBadArgumentsWithoutChangingState) {
  Vector6d x0;
  x0 << 1, 2, 0.5, 3, 0.1, 0.01;
  Plant plant = MakePlant(x0);
  ZeroDisturbance none;
  EXPECT_EQ(plant.Advance(Vector2d(NAN, 0), 1.0, 10, none, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(plant.Advance(Vector2d(0, 0), 0.0, 10, none, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(plant.Advance(Vector2d(0, 0), -1.0, 10, none, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(plant.Advance(Vector2d(0, 0), 1.0, 0, none, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(plant.Advance(Vector2d(0, 0), 1.0, 10, none, INFINITY).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(plant.state(), x0);
  EXPECT_EQ(plant.saturation_events(), 0);

  ShipParams bad;
  bad.m11 = 0;
  EXPECT_EQ(Plant::Create(bad, InputBounds(), x0).status().code(),
            absl::StatusCode::kInvalidArgument);
  InputBounds inverted;
  inverted.min = Vector2d(1, 1);
  inverted.max = Vector2d(0, 0);
  EXPECT_EQ(Plant::Create(ShipParams(), inverted, x0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Plant::Create(ShipParams(), InputBounds(), Vector6d::Constant(NAN)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl::sim
