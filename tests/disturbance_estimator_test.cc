// The uncertainty estimator of eq. 15 on a simulated plant with exact
// velocities and a known disturbance.
#include "control/disturbance_estimator.h"

#include <cmath>
#include <functional>
#include <vector>

#include <gtest/gtest.h>

#include "control/discretization.h"
#include "control/ship_model.h"
#include "control/state_codec.h"

namespace shipctl::control {
namespace {

using DisturbanceFn = std::function<Vector2d(double)>;
using Discretization = DisturbanceEstimatorConfig::Discretization;

// The plant, with d(t) varying continuously inside each interval.
Vector6d Simulate(const ShipParams& p, Vector6d x, const Vector2d& tau, const DisturbanceFn& d,
                  double t0, double dt) {
  constexpr int kSubsteps = 50;
  const double h = dt / kSubsteps;
  for (int i = 0; i < kSubsteps; ++i) {
    const double t = t0 + i * h;
    const Vector6d k1 = ShipDynamics(p, x, tau, d(t));
    const Vector6d k2 = ShipDynamics(p, x + 0.5 * h * k1, tau, d(t + 0.5 * h));
    const Vector6d k3 = ShipDynamics(p, x + 0.5 * h * k2, tau, d(t + 0.5 * h));
    const Vector6d k4 = ShipDynamics(p, x + h * k3, tau, d(t + h));
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return x;
}

// Mean of d over [t0, t0 + dt] (Simpson).
Vector2d MeanOver(const DisturbanceFn& d, double t0, double dt) {
  constexpr int kN = 50;
  Vector2d s = d(t0) + d(t0 + dt);
  for (int i = 1; i < kN; ++i) s += (i % 2 ? 4.0 : 2.0) * d(t0 + i * dt / kN);
  return s / (3.0 * kN);
}

// A manoeuvring input: surge and yaw moment varying from interval to interval.
Vector2d Input(double t) {
  return Vector2d(86e3 + 3e4 * std::sin(0.05 * t), 1.5e5 * std::sin(0.03 * t));
}

// The paper's disturbances (section 4, units 1e5).
Vector2d PaperDisturbance(double t) {
  return kInputScale * Vector2d(0.05 * std::sin(0.1 * t) - 0.01,
                                0.2 * std::sin(0.2 * t) + 0.4 * std::cos(0.3 * t));
}

struct Errors {
  Vector2d max_vs_mean = Vector2d::Zero();  // |d_hat - mean of d over the interval|
  Vector2d rms = Vector2d::Zero();          // of d_hat - d(t_k - dt/2)
  Vector2d rms_signal = Vector2d::Zero();   // of d(t_k - dt/2)
};

Errors RunEstimator(Discretization disc, const DisturbanceFn& d, double ta = 0.5, int steps = 800) {
  const ShipParams p;
  DisturbanceEstimatorConfig c;
  c.discretization = disc;
  DisturbanceEstimator est(c);
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  Errors e;
  int n = 0;
  for (int k = 0; k < steps; ++k) {
    const double t = k * ta;
    const Vector2d tau = Input(t);
    const Vector6d next = Simulate(p, x, tau, d, t, ta);
    absl::StatusOr<Vector2d> d_hat = est.Update(x.tail<3>(), next.tail<3>(), tau, ta);
    EXPECT_TRUE(d_hat.ok()) << d_hat.status();
    if (!d_hat.ok()) return e;
    EXPECT_EQ(*d_hat, est.estimate());
    if (k >= 20) {
      e.max_vs_mean = e.max_vs_mean.cwiseMax((*d_hat - MeanOver(d, t, ta)).cwiseAbs());
      const Vector2d dm = d(t + 0.5 * ta);
      e.rms += (*d_hat - dm).cwiseAbs2();
      e.rms_signal += dm.cwiseAbs2();
      ++n;
    }
    x = next;
  }
  e.rms = (e.rms / n).cwiseSqrt();
  e.rms_signal = (e.rms_signal / n).cwiseSqrt();
  return e;
}

TEST(DisturbanceEstimatorTest, ConstantDisturbanceIsRecoveredExactly) {
  const Vector2d d0(-3e3, 4e4);
  const Errors e = RunEstimator(Discretization::kExact, [&](double) { return d0; });
  // Measured: 2e-5 N and 2e-4 N m.
  EXPECT_LT(e.max_vs_mean[0], 0.01);  // N, of 3e3
  EXPECT_LT(e.max_vs_mean[1], 0.01);  // N m, of 4e4
}

TEST(DisturbanceEstimatorTest, SinusoidalDisturbanceMatches) {
  const Errors e = RunEstimator(Discretization::kExact, PaperDisturbance);
  // The estimate is (nearly) the interval mean of d, weighted by the
  // response: measured max deviation 1.9 N and 42 N m.
  EXPECT_LT(e.max_vs_mean[0], 5.0);
  EXPECT_LT(e.max_vs_mean[1], 100.0);
  // Against d at mid-interval: measured RMS 1.4 N and 35 N m, i.e. 0.04 %
  // and 0.11 % of the signals' RMS (3.7e3 N, 3.1e4 N m).
  EXPECT_LT(e.rms[0], 2e-3 * e.rms_signal[0]);
  EXPECT_LT(e.rms[1], 2e-3 * e.rms_signal[1]);
}

TEST(DisturbanceEstimatorTest, EulerIsBiasedExactIsNot) {
  const Errors euler = RunEstimator(Discretization::kEuler, PaperDisturbance);
  const Errors exact = RunEstimator(Discretization::kExact, PaperDisturbance);
  // Euler's O(dt) error against the velocity time constants: measured RMS
  // 276 N (7.5 % of the signal) and 1.1e3 N m (3.6 %), against 1.4 N and
  // 35 N m exact.
  EXPECT_GT(euler.rms[0], 10 * exact.rms[0]);
  EXPECT_GT(euler.rms[1], 10 * exact.rms[1]);
  EXPECT_LT(euler.rms[0], 0.15 * euler.rms_signal[0]);
  EXPECT_LT(euler.rms[1], 0.15 * euler.rms_signal[1]);
}

TEST(DisturbanceEstimatorTest, LowPassIsExactFirstOrder) {
  DisturbanceEstimatorConfig c;
  c.lowpass_time_constant_s = 4.0;
  DisturbanceEstimator est(c);
  const ShipParams p;
  // A constant input-channel force under steady motion: raw estimate d0 each step.
  const Vector2d d0(5e3, -2e4);
  Vector6d x = Vector6d::Zero();
  x[kU] = 2.0;
  double t = 0;
  for (double dt : {0.5, 0.25, 1.0, 0.5, 2.0}) {
    const Vector2d tau(5e4, 1e4);
    const Vector6d next = Simulate(
        p, x, tau, [&](double) { return d0; }, t, dt);
    const Vector2d before = est.estimate();
    absl::StatusOr<Vector2d> d_hat = est.Update(x.tail<3>(), next.tail<3>(), tau, dt);
    ASSERT_TRUE(d_hat.ok());
    EXPECT_NEAR((est.raw_estimate() - d0).norm(), 0, 1.0);
    const double alpha = 1.0 - std::exp(-dt / 4.0);
    const Vector2d expected = before + alpha * (est.raw_estimate() - before);
    EXPECT_NEAR((*d_hat - expected).norm(), 0, 1e-9);
    x = next;
    t += dt;
  }
  // After 4.25 s = 1.06 T from zero: 1 - exp(-1.0625) of the way.
  EXPECT_NEAR(est.estimate()[0], d0[0] * (1 - std::exp(-4.25 / 4.0)), 1.0);
  est.Reset();
  EXPECT_EQ(est.estimate(), Vector2d::Zero());
}

TEST(DisturbanceEstimatorTest, SwayResidualIsIgnored) {
  // A sway-only mismatch carries no information on d (no sway input).
  DisturbanceEstimatorConfig c;
  c.discretization = Discretization::kEuler;
  DisturbanceEstimator est(c);
  const Vector3d nu_prev(2, 0.1, 0.01);
  ASSERT_TRUE(est.Update(nu_prev, nu_prev, Vector2d::Zero(), 0.5).ok());
  const Vector3d predicted = est.prediction();
  Vector3d nu = predicted;
  nu[1] += 0.05;
  absl::StatusOr<Vector2d> d = est.Update(nu_prev, nu, Vector2d::Zero(), 0.5);
  ASSERT_TRUE(d.ok());
  EXPECT_NEAR(d->norm(), 0, 1e-6);
  // And the surge residual maps to m11 e_u / dt (eq. 15 with B_hat = dt M^-1 F).
  nu = predicted;
  nu[0] += 0.01;
  d = est.Update(nu_prev, nu, Vector2d::Zero(), 0.5);
  ASSERT_TRUE(d.ok());
  EXPECT_NEAR((*d)[0], ShipParams{}.m11 * 0.01 / 0.5, 1e-6);
  EXPECT_NEAR((*d)[1], 0, 1e-6);
}

TEST(DisturbanceEstimatorTest, RejectsBadInputWithoutChangingState) {
  DisturbanceEstimator est;
  const Vector3d nu(2, 0, 0);
  ASSERT_TRUE(est.Update(nu, Vector3d(2.1, 0, 0), Vector2d::Zero(), 0.5).ok());
  const Vector2d before = est.estimate();
  EXPECT_EQ(est.Update(nu, nu, Vector2d::Zero(), 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(est.Update(nu, nu, Vector2d::Zero(), -0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(est.Update(nu, nu, Vector2d::Zero(), std::nan("")).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(est.Update(Vector3d(std::nan(""), 0, 0), nu, Vector2d::Zero(), 0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(est.Update(nu, nu, Vector2d(INFINITY, 0), 0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(est.estimate(), before);
}

TEST(DisturbanceEstimatorTest, ConfigValidation) {
  DisturbanceEstimatorConfig c;
  EXPECT_TRUE(c.Validate().ok());
  c.lowpass_time_constant_s = -1;
  EXPECT_FALSE(c.Validate().ok());
  c.lowpass_time_constant_s = 0;
  c.ship.m11 = 0;
  EXPECT_FALSE(c.Validate().ok());
}

TEST(DisturbanceEstimatorTest, SnapshotRestoresExactly) {
  DisturbanceEstimatorConfig c;
  c.lowpass_time_constant_s = 3.0;
  DisturbanceEstimator a(c), b(c);
  ASSERT_TRUE(
      a.Update(Vector3d(2, 0, 0), Vector3d(2.1, 0.01, 0.001), Vector2d(5e4, 1e4), 0.5).ok());
  std::vector<double> snapshot;
  StateWriter w(&snapshot);
  a.SaveState(w);
  StateReader r(snapshot);
  ASSERT_TRUE(b.RestoreState(r).ok());
  ASSERT_TRUE(r.Finish().ok());
  EXPECT_EQ(a.estimate(), b.estimate());
  const absl::StatusOr<Vector2d> da =
      a.Update(Vector3d(2.1, 0.01, 0.001), Vector3d(2.15, 0.0, 0.002), Vector2d(6e4, 0), 0.5);
  const absl::StatusOr<Vector2d> db =
      b.Update(Vector3d(2.1, 0.01, 0.001), Vector3d(2.15, 0.0, 0.002), Vector2d(6e4, 0), 0.5);
  ASSERT_TRUE(da.ok() && db.ok());
  EXPECT_EQ(*da, *db);
}

TEST(DisturbanceEstimatorTest, OverlongTimeSpanIsRejectedWithoutWork) {
  for (auto disc : {DisturbanceEstimatorConfig::Discretization::kExact,
                    DisturbanceEstimatorConfig::Discretization::kEuler}) {
    DisturbanceEstimatorConfig c;
    c.discretization = disc;
    DisturbanceEstimator est(c);
    const Vector3d nu(2, 0, 0);
    ASSERT_TRUE(est.Update(nu, Vector3d(2.1, 0, 0), Vector2d::Zero(), 0.5).ok());
    const Vector2d before = est.estimate();
    // 1e300 s overflowed the int substep count (UB); 1e6 s was 8e6 RK4 steps.
    for (double dt : {1e300, 1e6, kMaxIntegrationSpanS * (1 + 1e-12)}) {
      EXPECT_EQ(est.Update(nu, nu, Vector2d::Zero(), dt).status().code(),
                absl::StatusCode::kInvalidArgument)
          << dt;
    }
    EXPECT_EQ(est.estimate(), before);
    const absl::StatusOr<Vector2d> at_limit =
        est.Update(nu, nu, Vector2d(5e4, 0), kMaxIntegrationSpanS);
    ASSERT_TRUE(at_limit.ok()) << at_limit.status();
    EXPECT_TRUE(at_limit->allFinite());
  }
}

TEST(DisturbanceEstimatorTest, RestoreRejectsNonFiniteStateUnchanged) {
  DisturbanceEstimator a;
  ASSERT_TRUE(
      a.Update(Vector3d(2, 0, 0), Vector3d(2.1, 0.01, 0.001), Vector2d(5e4, 1e4), 0.5).ok());
  std::vector<double> snapshot;
  StateWriter w(&snapshot);
  a.SaveState(w);  // estimate (2), raw (2), prediction (3)
  for (size_t i = 0; i < snapshot.size(); ++i) {
    std::vector<double> bad = snapshot;
    bad[i] = i % 2 ? std::nan("") : -INFINITY;
    DisturbanceEstimator b;
    ASSERT_TRUE(b.Update(Vector3d(1, 0, 0), Vector3d(1.2, 0, 0), Vector2d::Zero(), 0.5).ok());
    const Vector2d before = b.estimate();
    StateReader r(bad);
    EXPECT_EQ(b.RestoreState(r).code(), absl::StatusCode::kInvalidArgument) << i;
    EXPECT_EQ(b.estimate(), before) << i;
  }
}

}  // namespace
}  // namespace shipctl::control
