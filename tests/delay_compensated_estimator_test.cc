// The delay-compensated uncertainty estimator (eq. 15 at the right times)
// fed with the direct observer's lagged velocity, against a fine RK4
// simulation of the plant with zero-order-hold inputs that change every
// sample and constant or sinusoidal disturbances.
#include "control/delay_compensated_estimator.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <vector>

#include "control/angles.h"
#include "control/direct_observer.h"
#include "control/discretization.h"
#include "control/ship_model.h"
#include <gtest/gtest.h>

namespace shipctl::control {
namespace {

constexpr double kTa = 0.5;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using DisturbanceFn = std::function<Vector2d(double)>;

// The paper's section 4 disturbance (x 1e5 N, N m).
Vector2d PaperDisturbance(double t) {
  return 1e5 * Vector2d(0.05 * std::sin(0.1 * t) - 0.01,
                        0.2 * std::sin(0.2 * t) + 0.4 * std::cos(0.3 * t));
}

// Inputs that change every sample (by up to ~1e4 N and ~4e4 N m, about what
// the MPC does in closed loop) around a 4 m/s run with turns both ways.
Vector2d InputAt(int k) {
  return Vector2d(8.6e4 + 1e4 * std::sin(0.9 * k),
                  3e4 * std::sin(0.45 * k) + 1.25e4 * std::cos(1.3 * k) + 2e4 * std::sin(0.05 * k));
}

// RK4 with 50 steps per sample; the disturbance is evaluated at the stage times.
Vector6d Advance(const ShipParams& p, Vector6d x, const Vector2d& tau, const DisturbanceFn& d,
                 double t0, double dt) {
  constexpr int kSteps = 50;
  const double h = dt / kSteps;
  for (int s = 0; s < kSteps; ++s) {
    const double t = t0 + s * h;
    const Vector6d k1 = ShipDynamics(p, x, tau, d(t));
    const Vector6d k2 = ShipDynamics(p, x + 0.5 * h * k1, tau, d(t + 0.5 * h));
    const Vector6d k3 = ShipDynamics(p, x + 0.5 * h * k2, tau, d(t + 0.5 * h));
    const Vector6d k4 = ShipDynamics(p, x + h * k3, tau, d(t + h));
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return x;
}

struct Sample {
  double t;
  Vector2d d_true;
  Vector2d d_hat;
  Vector3d nu_true;
  Vector3d nu_observed;  // the direct observer's (lagged) velocity
  Vector3d nu_now;       // the estimator's velocity at t_k
};

// Closed sequence of samples, as MpcController runs it: at t_0 the observer
// and the estimator restart; at t_k (k >= 1) the observer takes the exact
// pose, then the estimator the observer's velocity and the input applied
// over [t_{k-1}, t_k). `missing` samples carry no pose.
// The hull, its sample time, start state and inputs: the paper's ship by default.
struct Hull {
  ShipParams ship;
  double ta = kTa;
  Vector6d x0 = (Vector6d() << 0, 0, 0.3, 4.0, 0.0, 0.0).finished();
  std::function<Vector2d(int)> input = InputAt;
};

std::vector<Sample> Simulate(const DisturbanceFn& d, double duration,
                             DelayCompensatedEstimatorConfig config = {},
                             const std::vector<int>& missing = {}, const Hull& hull = {}) {
  const ShipParams& p = hull.ship;
  const double kTa = hull.ta;
  config.ship = p;
  DirectObserver observer(DirectObserverConfig{0.0, kTa});
  DelayCompensatedEstimator est(config);
  Vector6d x = hull.x0;
  std::vector<Sample> out;
  const int steps = static_cast<int>(duration / kTa);
  Vector2d applied_prev = Vector2d::Zero();
  for (int k = 0; k <= steps; ++k) {
    const double t = k * kTa;
    if (k > 0) x = Advance(p, x, applied_prev, d, t - kTa, kTa);
    PoseMeasurement z;
    z.t = t;
    z.pose << x[kX], x[kY], WrapToPi(x[kPsi]);
    z.valid = std::find(missing.begin(), missing.end(), k) == missing.end();
    if (k == 0) {
      observer.Reset(t, z.pose);
      est.Reset();
    } else {
      EXPECT_TRUE(observer.Update(z, applied_prev).ok());
      const Vector3d nu_obs = observer.estimate().state.tail<3>();
      absl::StatusOr<Vector2d> dh = est.Update(nu_obs, z.valid, applied_prev, kTa);
      EXPECT_TRUE(dh.ok()) << dh.status();
      EXPECT_EQ(*dh, est.estimate());
      out.push_back({t, d(t), est.estimate(), x.tail<3>(), nu_obs, est.velocity()});
    }
    applied_prev = hull.input(k);
  }
  return out;
}

// BUG (control/delay_compensated_estimator.cc, Update): fails in the
// yaw channel (worst 7-11 % instead of < 1 %). The least-squares fit uses
// all three rows of the model sensitivity d nu / d d, unweighted. Its sway
// row is not zero for d_r (r -> v coupling over the interval; about 2/3 of
// the r row, in m/s against rad/s), so the sway error of the observer's
// velocity (rotation of the mean slope, ~1e-4 m/s in turns) goes straight
// into d_r. With the observer's sway replaced by the exact value the same run
// gives 0.3 %; see SwayObservationErrorDoesNotMoveTheYawEstimate. Eq. 15
// discards the sway residual (B_hat has a zero sway row): fitting on the
// u and r rows only would do the same here.
TEST(DelayCompensatedEstimatorTest, ConvergesToAConstantDisturbanceWithin1Percent) {
  for (const Vector2d& d : {Vector2d(1.5e4, 4e4), Vector2d(-2e4, -2.5e4), Vector2d(5e3, 6e4)}) {
    const std::vector<Sample> run = Simulate([&](double) { return d; }, 80.0);
    double worst[2] = {0, 0};
    for (const Sample& s : run) {
      if (s.t < 20.0) continue;
      for (int c = 0; c < 2; ++c)
        worst[c] = std::max(worst[c], std::abs(s.d_hat[c] - d[c]) / std::abs(d[c]));
    }
    EXPECT_LT(worst[0], 0.01) << "surge, d = " << d.transpose();
    EXPECT_LT(worst[1], 0.01) << "yaw, d = " << d.transpose();
  }
}

// On a 2 m, 85 kg boat with quadratic sway and yaw damping (the Otter USV of
// sim/vessels/otter.textproto) at Ta = 0.1 s, with inputs of a fraction of its
// 160 N / 31 N m bounds, as on the paper's ship: the fit's sensitivity is
// taken over steps sized by the hull (a step sized for the paper's ship is
// hundreds of times this boat's yaw bound, and its yaw estimate stayed 0).
TEST(DelayCompensatedEstimatorTest, ConvergesOnASmallBoatWithQuadraticDamping) {
  Hull otter;
  otter.ship = {.m11 = 85.28,
                .m22 = 162.5,
                .m33 = 42.65,
                .d11 = 77.55,
                .d22 = 162.5,
                .d33 = 42.65,
                .m23 = 12.25,
                .dv_quad = 211.1,
                .dr_quad = 487.3};
  otter.ta = 0.1;
  otter.x0 << 0, 0, 0.3, 1.5, 0.0, 0.0;
  otter.input = [](int k) {
    return Vector2d(80 + 20 * std::sin(0.9 * k), 8 * std::sin(0.45 * k) + 4 * std::cos(1.3 * k));
  };
  for (const Vector2d& d : {Vector2d(6, 3), Vector2d(-8, -2)}) {
    const std::vector<Sample> run = Simulate([&](double) { return d; }, 40.0, {}, {}, otter);
    double worst[2] = {0, 0};
    for (const Sample& s : run) {
      if (s.t < 10.0) continue;
      for (int c = 0; c < 2; ++c)
        worst[c] = std::max(worst[c], std::abs(s.d_hat[c] - d[c]) / std::abs(d[c]));
    }
    // Worst sample after 10 s (0.5-5 % here; 100 % in yaw with the old step).
    EXPECT_LT(worst[0], 0.1) << "surge, d = " << d.transpose();
    EXPECT_LT(worst[1], 0.1) << "yaw, d = " << d.transpose();
  }
}

TEST(DelayCompensatedEstimatorTest, VelocityAtTkIsFarBetterThanTheLaggedObserverVelocity) {
  for (const DisturbanceFn& d : {DisturbanceFn([](double) { return Vector2d(1.5e4, 4e4); }),
                                 DisturbanceFn(PaperDisturbance)}) {
    const std::vector<Sample> run = Simulate(d, 120.0);
    double se_obs[3] = {0, 0, 0}, se_now[3] = {0, 0, 0};
    int n = 0;
    for (const Sample& s : run) {
      if (s.t < 20.0) continue;
      for (int c = 0; c < 3; ++c) {
        se_obs[c] += std::pow(s.nu_observed[c] - s.nu_true[c], 2);
        se_now[c] += std::pow(s.nu_now[c] - s.nu_true[c], 2);
      }
      ++n;
    }
    for (int c = 0; c < 3; ++c) {
      const double rms_obs = std::sqrt(se_obs[c] / n), rms_now = std::sqrt(se_now[c] / n);
      EXPECT_GT(rms_obs, 0.0) << c;
      // Surge and yaw rate: an order of magnitude. Sway keeps the observer's
      // own rotation error (the model cannot undo it), still several times better.
      const double factor = c == 1 ? 0.3 : 0.1;
      EXPECT_LT(rms_now, factor * rms_obs)
          << "component " << c << ": estimator " << rms_now << ", observer " << rms_obs;
    }
  }
}

double RmsError(const std::vector<Sample>& run, int c, double t_from) {
  double se = 0;
  int n = 0;
  for (const Sample& s : run) {
    if (s.t < t_from) continue;
    se += std::pow(s.d_hat[c] - s.d_true[c], 2);
    ++n;
  }
  return std::sqrt(se / n);
}

double Rms(const std::vector<Sample>& run, int c, double t_from) {
  double se = 0;
  int n = 0;
  for (const Sample& s : run) {
    if (s.t < t_from) continue;
    se += s.d_true[c] * s.d_true[c];
    ++n;
  }
  return std::sqrt(se / n);
}

TEST(DelayCompensatedEstimatorTest, TracksThePaperDisturbanceAtTk) {
  const std::vector<Sample> run = Simulate(PaperDisturbance, 200.0);
  DelayCompensatedEstimatorConfig no_extrapolation;
  no_extrapolation.extrapolate = false;
  const std::vector<Sample> lagged = Simulate(PaperDisturbance, 200.0, no_extrapolation);
  for (int c = 0; c < 2; ++c) {
    const double rms = Rms(run, c, 30.0);
    const double err = RmsError(run, c, 30.0), err_lagged = RmsError(lagged, c, 30.0);
    // Measured: surge 1.3 %, yaw 10 % of the RMS (yaw includes the sway
    // leak of ConvergesToAConstantDisturbanceWithin1Percent; 8 % without it).
    EXPECT_LT(err, (c == 0 ? 0.03 : 0.15) * rms)
        << "channel " << c << " rms error " << err << " of " << rms;
    // The fit is the mean over the last interval, centred Ta/2 + Ta/2 before
    // t_k; extrapolating it to t_k is what the compensation needs.
    EXPECT_LT(err, err_lagged) << "channel " << c;
  }
}

TEST(DelayCompensatedEstimatorTest, MissingSampleHoldsTheEstimateAndPropagatesTheVelocity) {
  const Vector2d d(1.5e4, 4e4);
  const int gap = 100;  // t = 50 s
  const std::vector<Sample> run = Simulate([&](double) { return d; }, 60.0, {}, {gap});
  // Samples are k = 1, 2, ...: run[k - 1] is sample k.
  const Sample& before = run[gap - 2];
  const Sample& missing = run[gap - 1];
  const Sample& first_after = run[gap];
  const Sample& second_after = run[gap + 1];
  EXPECT_EQ(missing.d_hat, before.d_hat);
  // Held until two consecutive valid samples follow the one that spans the gap.
  EXPECT_EQ(first_after.d_hat, before.d_hat);
  EXPECT_EQ(second_after.d_hat, before.d_hat);
  EXPECT_NE(run[gap + 2].d_hat, before.d_hat);
  // Over the gap the velocity is dead-reckoned by the model (it knows d_hat).
  EXPECT_LT((missing.nu_now - missing.nu_true).norm(), 1e-3) << missing.nu_now.transpose();
}

// After one missing sample, the first valid observer velocity is the mean
// slope over the whole gap (2 Ta, direct_observer.h), centred Ta before t_k.
// Taken as the start of the next fit (as if centred Ta/2 before t_k) it made
// that fit jump by ~28 % of d_u and the velocity at t_k by ~9e-3 m/s; it is
// used for the velocity only and starts no fit.
TEST(DelayCompensatedEstimatorTest, AMissingSampleDoesNotUpsetTheEstimate) {
  const Vector2d d(1.5e4, 4e4);
  const int gap = 100;  // t = 50 s
  const std::vector<Sample> with_gap = Simulate([&](double) { return d; }, 70.0, {}, {gap});
  const std::vector<Sample> no_gap = Simulate([&](double) { return d; }, 70.0, {}, {});
  ASSERT_EQ(with_gap.size(), no_gap.size());
  double worst_d[2] = {0, 0}, worst_d_t[2] = {0, 0}, worst_nu = 0, worst_nu_t = 0;
  for (size_t i = gap; i < with_gap.size(); ++i) {
    const Sample& a = with_gap[i];
    const Sample& b = no_gap[i];
    for (int c = 0; c < 2; ++c) {
      const double dev = std::abs(a.d_hat[c] - b.d_hat[c]) / std::abs(d[c]);
      if (dev > worst_d[c]) worst_d[c] = dev, worst_d_t[c] = a.t;
    }
    const double e = (a.nu_now - a.nu_true).norm();
    if (e > worst_nu) worst_nu = e, worst_nu_t = a.t;
  }
  // Against the gap-free run (the gap is at t = 50 s).
  EXPECT_LT(worst_d[0], 0.02) << "surge, at t = " << worst_d_t[0];
  EXPECT_LT(worst_d[1], 0.02) << "yaw, at t = " << worst_d_t[1];
  // The gap-free run stays below 4e-4 m/s.
  EXPECT_LT(worst_nu, 1e-3) << "velocity error at t = " << worst_nu_t;
}

// Feeds the estimator the true velocity at t_k - Ta/2 (where it takes the
// observer's T = 0 velocity to be), plus an optional sway bias; returns the
// worst relative error of d_hat per channel after 20 s.
Vector2d WorstErrorWithVelocitiesAtTheLaggedTime(const Vector2d& d, double sway_bias) {
  const ShipParams p;
  DelayCompensatedEstimator est({});
  const DisturbanceFn dfn = [&](double) { return d; };
  Vector6d x;
  x << 0, 0, 0.3, 4.0, 0.0, 0.0;
  Vector2d worst = Vector2d::Zero();
  Vector2d applied_prev = Vector2d::Zero();
  for (int k = 0; k <= 160; ++k) {
    const double t = k * kTa;
    if (k > 0) {
      Vector3d nu_mid = Advance(p, x, applied_prev, dfn, t - kTa, kTa / 2).tail<3>();
      nu_mid[1] += sway_bias;
      x = Advance(p, x, applied_prev, dfn, t - kTa, kTa);
      const absl::StatusOr<Vector2d> r = est.Update(nu_mid, true, applied_prev, kTa);
      EXPECT_TRUE(r.ok());
      if (t >= 20) worst = worst.cwiseMax(((*r - d).cwiseQuotient(d)).cwiseAbs());
    }
    applied_prev = InputAt(k);
  }
  return worst;
}

TEST(DelayCompensatedEstimatorTest, ExactWhenVelocitiesAreExactAtTheLaggedTime) {
  const Vector2d worst = WorstErrorWithVelocitiesAtTheLaggedTime(Vector2d(1.5e4, 4e4), 0.0);
  EXPECT_LT(worst[0], 1e-4);
  EXPECT_LT(worst[1], 1e-4);
}

// BUG: see ConvergesToAConstantDisturbanceWithin1Percent. A constant sway
// error of 1e-4 m/s (no information on d: there is no sway input) moves
// d_hat_r by ~2.4e3 N m, 6 % of d_r here.
TEST(DelayCompensatedEstimatorTest, SwayObservationErrorDoesNotMoveTheYawEstimate) {
  const Vector2d d(1.5e4, 4e4);
  const Vector2d worst = WorstErrorWithVelocitiesAtTheLaggedTime(d, 1e-4);
  EXPECT_LT(worst[0] * d[0], 50.0) << "surge shift, N";
  EXPECT_LT(worst[1] * d[1], 200.0) << "yaw shift, N m";
}

TEST(DelayCompensatedEstimatorTest, InvalidInputIsRejectedAndChangesNothing) {
  DelayCompensatedEstimator a({}), b({});
  const Vector3d nu(4.0, -0.05, 0.01);
  const Vector2d tau(9e4, 1e5);
  for (int k = 0; k < 5; ++k) {
    const Vector3d nk = nu + Vector3d(0.01 * k, 0, 0.001 * k);
    ASSERT_TRUE(a.Update(nk, true, tau, kTa).ok());
    ASSERT_TRUE(b.Update(nk, true, tau, kTa).ok());
  }
  const Vector2d d_before = a.estimate();
  const Vector3d v_before = a.velocity();
  for (double dt : {0.0, -0.5, kNaN, std::numeric_limits<double>::infinity()}) {
    const absl::StatusOr<Vector2d> r = a.Update(nu, true, tau, dt);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << "dt " << dt;
  }
  EXPECT_EQ(a.Update(Vector3d(kNaN, 0, 0), true, tau, kTa).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(a.Update(nu, true, Vector2d(0, kNaN), kTa).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(a.estimate(), d_before);
  EXPECT_EQ(a.velocity(), v_before);
  const Vector3d next = nu + Vector3d(0.05, 0, 0.005);
  const absl::StatusOr<Vector2d> ra = a.Update(next, true, tau, kTa);
  const absl::StatusOr<Vector2d> rb = b.Update(next, true, tau, kTa);
  ASSERT_TRUE(ra.ok());
  ASSERT_TRUE(rb.ok());
  EXPECT_EQ(*ra, *rb);
  EXPECT_EQ(a.velocity(), b.velocity());
}

TEST(DelayCompensatedEstimatorTest, ConfigValidationAndReset) {
  DelayCompensatedEstimatorConfig c;
  EXPECT_TRUE(c.Validate().ok());
  EXPECT_TRUE(c.extrapolate);
  c.observer_time_constant_s = -0.1;
  EXPECT_EQ(c.Validate().code(), absl::StatusCode::kInvalidArgument);
  c = {};
  c.lowpass_time_constant_s = kNaN;
  EXPECT_EQ(c.Validate().code(), absl::StatusCode::kInvalidArgument);
  c = {};
  c.ship.m11 = 0;
  EXPECT_EQ(c.Validate().code(), absl::StatusCode::kInvalidArgument);

  DelayCompensatedEstimator e({});
  for (int k = 0; k < 4; ++k)
    ASSERT_TRUE(e.Update(Vector3d(4.0 + 0.1 * k, 0, 0), true, Vector2d(2e5, 0), kTa).ok());
  EXPECT_NE(e.estimate(), Vector2d::Zero());
  e.Reset();
  EXPECT_EQ(e.estimate(), Vector2d::Zero());
  EXPECT_EQ(e.velocity(), Vector3d::Zero());
}

TEST(DelayCompensatedEstimatorTest, OverlongTimeSpanIsRejectedAndLongDropoutsStayBounded) {
  DelayCompensatedEstimator a({});
  const Vector3d nu(4.0, -0.05, 0.01);
  const Vector2d tau(9e4, 1e5);
  for (int k = 0; k < 5; ++k) ASSERT_TRUE(a.Update(nu, true, tau, kTa).ok());
  const Vector2d d_before = a.estimate();
  const Vector3d v_before = a.velocity();
  // 1e300 s overflowed the int substep count (UB); 1e8 s was 8e8 RK4 steps.
  for (double dt : {1e300, 1e8, kMaxIntegrationSpanS * (1 + 1e-12)}) {
    for (bool valid : {true, false}) {
      EXPECT_EQ(a.Update(nu, valid, tau, dt).status().code(), absl::StatusCode::kInvalidArgument)
          << dt;
    }
  }
  EXPECT_EQ(a.estimate(), d_before);
  EXPECT_EQ(a.velocity(), v_before);
  // A dropout of three times the limit, each step within it: the gap is
  // capped, so the sample after it is taken (with bounded work), finite.
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(a.Update(nu, false, tau, kMaxIntegrationSpanS).ok());
  const absl::StatusOr<Vector2d> after = a.Update(nu, true, tau, kTa);
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_TRUE(a.velocity().allFinite());
  // ... and its state restores (the gap is within [0, limit]).
  std::vector<double> snapshot;
  StateWriter w(&snapshot);
  a.SaveState(w);
  DelayCompensatedEstimator b({});
  StateReader r(snapshot);
  EXPECT_TRUE(b.RestoreState(r).ok());
}

TEST(DelayCompensatedEstimatorTest, RestoreRejectsBadStateUnchanged) {
  DelayCompensatedEstimator a({});
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(
        a.Update(Vector3d(4.0 + 0.01 * k, 0, 0.001 * k), k != 3, Vector2d(9e4, 1e5), kTa).ok());
  }
  std::vector<double> snapshot;
  StateWriter w(&snapshot);
  a.SaveState(w);
  // Layout: has_prev, nu_lagged (3), applied_prev (2), applied_known, d_hat
  // (2), d_fit (2), slope (2), has_fit, nu_now (3), gap.
  const size_t gap = snapshot.size() - 1;
  auto corrupt = [&](size_t i, double v) {
    std::vector<double> bad = snapshot;
    bad[i] = v;
    DelayCompensatedEstimator b({});
    ASSERT_TRUE(b.Update(Vector3d(3, 0, 0), true, Vector2d::Zero(), kTa).ok());
    const Vector2d d = b.estimate();
    const Vector3d v_now = b.velocity();
    StateReader r(bad);
    EXPECT_EQ(b.RestoreState(r).code(), absl::StatusCode::kInvalidArgument) << i << " " << v;
    EXPECT_EQ(b.estimate(), d);
    EXPECT_EQ(b.velocity(), v_now);
  };
  corrupt(gap, 1e300);  // the restored-gap reproducer: unbounded work next step
  corrupt(gap, kNaN);
  corrupt(gap, -1.0);
  corrupt(gap, kMaxIntegrationSpanS * 1.5);
  corrupt(0, 0.5);  // a flag
  for (size_t i : {size_t{1}, size_t{4}, size_t{7}, size_t{9}, size_t{11}, size_t{14}}) {
    corrupt(i, kNaN);
    corrupt(i, std::numeric_limits<double>::infinity());
  }
}

}  // namespace
}  // namespace shipctl::control
