// The extended Kalman filter on an RK4 simulation of the ship with seeded
// pose noise, a constant input-channel disturbance and an ocean current.
#include "control/ekf_observer.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <variant>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/discretization.h"
#include "control/ship_model.h"
#include "control/state_codec.h"
#include "tests/testing/allocation_counter.h"

namespace shipctl::control {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;

Vector6d Simulate(const ShipParams& p, Vector6d x, const Vector2d& tau, const Vector2d& d,
                  const Vector2d& current, double dt) {
  constexpr int kSubsteps = 10;
  const double h = dt / kSubsteps;
  for (int i = 0; i < kSubsteps; ++i) {
    const Vector6d k1 = ShipDynamics(p, x, tau, d, current);
    const Vector6d k2 = ShipDynamics(p, x + 0.5 * h * k1, tau, d, current);
    const Vector6d k3 = ShipDynamics(p, x + 0.5 * h * k2, tau, d, current);
    const Vector6d k4 = ShipDynamics(p, x + h * k3, tau, d, current);
    x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return x;
}

// Zig-zag: the heading swings by about +-40 deg around north, so that d_u and
// the along-track current are told apart.
Vector2d ZigZag(double t) {
  return Vector2d(7e4, (std::fmod(t, 120.0) < 60.0 ? 1.2e5 : -1.2e5) - (t < 60 ? 0.6e5 : 0.0));
}

struct Truth {
  Vector2d d{3e3, -2e4};       // N, N m
  Vector2d current{0.0, 0.3};  // m/s, east: abeam of a ship heading north
};

struct Rms {
  Vector3d nu = Vector3d::Zero();
  Vector2d d = Vector2d::Zero();
  Vector2d current = Vector2d::Zero();
  double position = 0;
  double nis = 0;  // mean normalised innovation squared
  bool covariance_ok = true;
};

PoseMeasurement Measure(double t, const Vector6d& x, std::mt19937& rng, double pos_sigma,
                        double heading_sigma) {
  std::normal_distribution<double> n01;
  PoseMeasurement z;
  z.t = t;
  z.pose << x[kX] + pos_sigma * n01(rng), x[kY] + pos_sigma * n01(rng),
      WrapToPi(x[kPsi] + heading_sigma * n01(rng));
  return z;
}

bool CovarianceOk(const EkfObserver::Covariance& p) {
  if (!p.allFinite()) return false;
  if ((p - p.transpose()).cwiseAbs().maxCoeff() > 0) return false;  // exactly symmetric
  Eigen::SelfAdjointEigenSolver<EkfObserver::Covariance> es(p);
  return es.eigenvalues().minCoeff() > 0;
}

Rms RunZigZag(EkfObserver& ekf, const Truth& truth, unsigned seed, double duration = 600,
              double from = 300) {
  const ShipParams p;
  std::mt19937 rng(seed);
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  ekf.Reset(0.0, x.head<3>());
  Rms rms;
  int n = 0, m = 0;
  const double ta = 0.5;
  for (int k = 1; k * ta <= duration; ++k) {
    const double t = k * ta;
    const Vector2d tau = ZigZag(t - ta);
    x = Simulate(p, x, tau, truth.d, truth.current, ta);
    const PoseMeasurement z =
        Measure(t, x, rng, ekf.config().position_sigma_m, ekf.config().heading_sigma_deg * kDeg);
    // NIS with the predicted covariance: S = H P- H^T + R.
    EXPECT_TRUE(ekf.Update(z, tau).ok());
    if (!CovarianceOk(ekf.covariance())) rms.covariance_ok = false;
    const ObserverEstimate& e = ekf.estimate();
    if (t >= from) {
      rms.nu += (e.state.tail<3>() - x.tail<3>()).cwiseAbs2();
      rms.d += (e.disturbance - truth.d).cwiseAbs2();
      rms.current += (e.current - truth.current).cwiseAbs2();
      rms.position += (e.state.head<2>() - x.head<2>()).squaredNorm();
      ++n;
    }
    if (t >= 50) {
      // Innovation against the posterior covariance plus R: a lower bound of
      // S, so this NIS is slightly above the true one.
      Eigen::Matrix3d s = ekf.covariance().topLeftCorner<3, 3>();
      const double ps = ekf.config().position_sigma_m;
      s.diagonal() +=
          Vector3d(ps * ps, ps * ps, std::pow(ekf.config().heading_sigma_deg * kDeg, 2));
      rms.nis += ekf.innovation().dot(s.ldlt().solve(ekf.innovation()));
      ++m;
    }
  }
  rms.nu = (rms.nu / n).cwiseSqrt();
  rms.d = (rms.d / n).cwiseSqrt();
  rms.current = (rms.current / n).cwiseSqrt();
  rms.position = std::sqrt(rms.position / n);
  rms.nis /= m;
  return rms;
}

TEST(EkfObserverTest, ConvergesOnVelocityDisturbanceAndBeamCurrentWithNoise) {
  // Default tuning, GNSS 1 m and compass 0.5 deg (seeded), errors over
  // 300-600 s. Measured (4 seeds): u 0.059-0.064 m/s, v 1.7-1.9e-3 m/s,
  // r 6.9-7.7e-4 rad/s, d_u 1.6-1.8e3 N (of 3e3), d_r 1.9-2.1e3 N m (of
  // 2e4), current 0.008-0.02 m/s (of 0.3 abeam), position 0.39 m, NIS 2.85-2.99.
  // The velocity and d_u errors are the price of the process noise that lets
  // the filter follow the paper's time-varying disturbances.
  for (unsigned seed : {1u, 2u, 3u, 4u}) {
    EkfObserver ekf;
    const Truth truth;
    const Rms r = RunZigZag(ekf, truth, seed);
    SCOPED_TRACE(seed);
    EXPECT_TRUE(r.covariance_ok);
    EXPECT_LT(r.nu[0], 0.09);
    EXPECT_LT(r.nu[1], 3e-3);
    EXPECT_LT(r.nu[2], 1.2e-3);
    EXPECT_LT(r.d[0], 2.5e3);
    EXPECT_LT(r.d[1], 3e3);
    EXPECT_LT(r.current.maxCoeff(), 0.03);
    EXPECT_LT(r.position, 0.5);  // filtered, against 1.4 m raw
    EXPECT_GT(r.nis, 2.5);       // consistent: E[NIS] = 3
    EXPECT_LT(r.nis, 3.5);
    EXPECT_TRUE(ekf.estimate().has_disturbance);
    EXPECT_TRUE(ekf.estimate().has_current);
  }
}

TEST(EkfObserverTest, ConvergesExactlyWhenTheModelMatches) {
  // Constant d and current, precise sensors and a filter told so: the
  // estimates converge to the truth (a check of model, Jacobian and update).
  EkfObserverConfig c;
  c.position_sigma_m = 0.01;
  c.heading_sigma_deg = 0.01;
  c.velocity_process_sigma = 1e-5;
  c.yaw_rate_process_sigma = 1e-6;
  c.disturbance_process_sigma = 1;
  c.surge_disturbance_process_sigma = 1;
  c.current_process_sigma = 1e-5;
  EkfObserver ekf(c);
  const Rms r = RunZigZag(ekf, Truth{}, 7);
  // Measured: 9e-5 m/s, 1.5e-6 m/s, 5e-7 rad/s, 2 N, 2 N m, 6e-5 m/s.
  EXPECT_TRUE(r.covariance_ok);
  EXPECT_LT(r.nu[0], 1e-3);
  EXPECT_LT(r.nu[1], 1e-4);
  EXPECT_LT(r.nu[2], 1e-5);
  EXPECT_LT(r.d.maxCoeff(), 20.0);
  EXPECT_LT(r.current.maxCoeff(), 1e-3);
}

TEST(EkfObserverTest, HeadingInnovationIsWrapped) {
  EkfObserver ekf;
  ekf.Reset(0.0, Vector3d(0, 0, kPi - 0.01));
  // The ship sits still just past +pi; the compass reports -pi + 0.01.
  for (int k = 1; k <= 20; ++k) {
    PoseMeasurement z;
    z.t = 0.5 * k;
    z.pose << 0, 0, -kPi + 0.01;
    ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
    EXPECT_LT(std::abs(ekf.innovation()[2]), 0.03) << k;
    // The heading state stays continuous: near pi + 0.01, not near -pi.
    EXPECT_NEAR(ekf.estimate().state[kPsi], kPi + 0.01, 0.02);
    EXPECT_LT(std::abs(ekf.estimate().state[kR]), 0.05);  // a 2 pi innovation: rad/s
  }
}

TEST(EkfObserverTest, MissingSamplesPredictOnly) {
  const ShipParams p;
  EkfObserver ekf;
  std::mt19937 rng(3);
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  ekf.Reset(0.0, x.head<3>());
  const Truth truth;
  const double ta = 0.5;
  double trace_before_gap = 0;
  for (int k = 1; k <= 600; ++k) {
    const double t = k * ta;
    const Vector2d tau = ZigZag(t - ta);
    x = Simulate(p, x, tau, truth.d, truth.current, ta);
    PoseMeasurement z = Measure(t, x, rng, 1.0, 0.5 * kDeg);
    const bool missing = t > 200 && t <= 210;
    z.valid = !missing;
    if (missing) z.pose.setConstant(std::nan(""));
    if (t == 200) {
      const double trace = ekf.covariance().topLeftCorner<3, 3>().trace();
      trace_before_gap = trace;
    }
    ASSERT_TRUE(ekf.Update(z, tau).ok());
    ASSERT_TRUE(CovarianceOk(ekf.covariance())) << t;
    if (missing) {
      EXPECT_EQ(ekf.innovation(), Vector3d::Zero());
      // Prediction through 10 s of a turn: the pose stays within a few metres.
      EXPECT_LT((ekf.estimate().state.head<2>() - x.head<2>()).norm(), 3.0) << t;
    }
    if (t == 210) {
      // Uncertainty grew while blind ...
      const double trace = ekf.covariance().topLeftCorner<3, 3>().trace();
      EXPECT_GT(trace, 2 * trace_before_gap);
    }
    if (t > 230) {
      // ... and the filter is back on track.
      EXPECT_LT((ekf.estimate().state.head<2>() - x.head<2>()).norm(), 1.5) << t;
      EXPECT_LT(std::abs(ekf.estimate().state[kU] - x[kU]), 0.3) << t;
    }
  }
}

TEST(EkfObserverTest, CurrentCanBeDisabled) {
  EkfObserverConfig c;
  c.estimate_current = false;
  EkfObserver ekf(c);
  Truth truth;
  truth.current.setZero();
  const Rms r = RunZigZag(ekf, truth, 5);
  EXPECT_FALSE(ekf.estimate().has_current);
  EXPECT_EQ(ekf.estimate().current, Vector2d::Zero());  // exactly
  EXPECT_EQ(ekf.state().tail<2>(), Vector2d::Zero());
  EXPECT_LT(r.nu[0], 0.09);
  EXPECT_LT(r.d[1], 3e3);
  // Zero prior and zero process noise: the current block stays singular, the
  // rest positive definite.
  const Eigen::Matrix2d current_cov = ekf.covariance().bottomRightCorner<2, 2>();
  EXPECT_EQ(current_cov, Eigen::Matrix2d::Zero());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 8, 8>> es(
      ekf.covariance().topLeftCorner<8, 8>());
  EXPECT_GT(es.eigenvalues().minCoeff(), 0);
}

TEST(EkfObserverTest, RejectsBadInputWithoutChangingState) {
  EkfObserver ekf;
  PoseMeasurement z;
  z.t = 1.0;
  z.valid = false;
  EXPECT_EQ(ekf.Update(z, Vector2d::Zero()).code(), absl::StatusCode::kFailedPrecondition);
  z.valid = true;
  z.pose << 5, 6, 0.3;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());  // first sample initialises
  EXPECT_EQ(ekf.estimate().state.head<3>(), z.pose);
  z.t = 1.5;
  ASSERT_TRUE(ekf.Update(z, Vector2d(1e4, 0)).ok());
  const EkfObserver::StateVector state = ekf.state();
  const EkfObserver::Covariance cov = ekf.covariance();

  PoseMeasurement bad = z;  // same time
  EXPECT_EQ(ekf.Update(bad, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  bad.t = 1.0;  // earlier
  EXPECT_EQ(ekf.Update(bad, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  bad.t = 2.0;
  bad.pose[2] = INFINITY;
  EXPECT_EQ(ekf.Update(bad, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  bad.pose[2] = 0.3;
  EXPECT_EQ(ekf.Update(bad, Vector2d(0, std::nan(""))).code(), absl::StatusCode::kInvalidArgument);
  bad.t = std::nan("");
  EXPECT_EQ(ekf.Update(bad, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ekf.state(), state);
  EXPECT_EQ(ekf.covariance(), cov);
}

TEST(EkfObserverTest, CreateValidatesConfig) {
  EkfObserverConfig c;
  EXPECT_TRUE(EkfObserver::Create(c).ok());
  c.position_sigma_m = 0;
  EXPECT_EQ(EkfObserver::Create(c).status().code(), absl::StatusCode::kInvalidArgument);
  c = EkfObserverConfig{};
  c.disturbance_process_sigma = std::nan("");
  EXPECT_FALSE(EkfObserver::Create(c).ok());
  c = EkfObserverConfig{};
  c.current_process_sigma = 0;  // allowed
  EXPECT_TRUE(EkfObserver::Create(c).ok());
  c.current_process_sigma = -1;
  EXPECT_FALSE(EkfObserver::Create(c).ok());
}

TEST(EkfObserverTest, UpdateDoesNotAllocate) {
  if (!test_support::AllocationCountingAvailable()) {
    GTEST_SKIP() << "allocation counting unavailable here";
  }
  EkfObserver ekf;
  ekf.Reset(0.0, Vector3d::Zero());
  PoseMeasurement z;
  test_support::AllocationCounter counter;
  for (int k = 1; k <= 50; ++k) {
    z.t = 0.5 * k;
    z.valid = k % 7 != 0;
    z.pose << 2.0 * z.t, 0.1 * z.t, 0.01 * z.t;
    const absl::Status s = ekf.Update(z, Vector2d(5e4, 1e4));
    if (!s.ok()) break;
  }
  // A long gap too (many sub-steps).
  z.t += 30.0;
  const absl::Status s = ekf.Update(z, Vector2d(5e4, 1e4));
  const long allocations = counter.count();
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(allocations, 0);
}

TEST(EkfObserverTest, SnapshotRestoresExactly) {
  const ShipParams p;
  std::mt19937 rng(9);
  EkfObserver a;
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  a.Reset(0.0, x.head<3>());
  EkfObserver b;
  const Truth truth;
  for (int k = 1; k <= 300; ++k) {
    const double t = 0.5 * k;
    const Vector2d tau = ZigZag(t - 0.5);
    x = Simulate(p, x, tau, truth.d, truth.current, 0.5);
    PoseMeasurement z = Measure(t, x, rng, 1.0, 0.5 * kDeg);
    z.valid = k % 9 != 0;
    ASSERT_TRUE(a.Update(z, tau).ok());
    if (k == 150) {
      std::vector<double> snapshot;
      StateWriter w(&snapshot);
      a.SaveState(w);
      StateReader r(snapshot);
      ASSERT_TRUE(b.RestoreState(r).ok());
      ASSERT_TRUE(r.Finish().ok());
      EXPECT_EQ(b.estimate().disturbance, a.estimate().disturbance);
    } else if (k > 150) {
      ASSERT_TRUE(b.Update(z, tau).ok());
      ASSERT_EQ(a.state(), b.state()) << k;
      ASSERT_EQ(a.covariance(), b.covariance()) << k;
    }
  }
}

// Started at rest at the origin and fed 20 samples of it at 2 Hz.
EkfObserver SettledAtOrigin(const EkfObserverConfig& config = {}) {
  EkfObserver ekf(config);
  ekf.Reset(0.0, Vector3d::Zero());
  PoseMeasurement z;
  for (int k = 1; k <= 20; ++k) {
    z.t = 0.5 * k;
    EXPECT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  }
  return ekf;
}

TEST(EkfObserverTest, TimeJumpsBeyondTheSpanLimitAreRejectedUnchanged) {
  EkfObserver ekf = SettledAtOrigin();
  const EkfObserver::StateVector state = ekf.state();
  const EkfObserver::Covariance cov = ekf.covariance();
  PoseMeasurement z;
  // 1e300 s: a substep count that overflows int; 1e6 s: millions of RK4
  // steps. Both are errors, with the work bounded before any is done.
  for (double gap : {1e300, 1e6, kMaxIntegrationSpanS * (1 + 1e-12)}) {
    z.t = 10.0 + gap;
    z.valid = true;
    EXPECT_EQ(ekf.Update(z, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument) << gap;
    z.valid = false;
    EXPECT_EQ(ekf.Update(z, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument) << gap;
    EXPECT_EQ(ekf.state(), state);
    EXPECT_EQ(ekf.covariance(), cov);
  }
  ASSERT_TRUE(ekf.time().has_value());
  EXPECT_EQ(*ekf.time(), 10.0);
  // The limit itself is accepted (2400 substeps).
  z.t = 10.0 + kMaxIntegrationSpanS;
  EXPECT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_TRUE(ekf.state().allFinite());
}

TEST(EkfObserverTest, AbsurdPoseIsGatedAndCounted) {
  EkfObserver ekf = SettledAtOrigin();
  EXPECT_EQ(ekf.gated_samples(), 0);  // no consistent sample is gated
  PoseMeasurement z;
  z.t = 10.5;
  z.pose << 1.7e308, 0, 0;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(ekf.gated_samples(), 1);
  EXPECT_EQ(ekf.innovation(), Vector3d::Zero());
  EXPECT_LT(ekf.state().head<3>().cwiseAbs().maxCoeff(), 1.0);  // treated as missing
  // A jump of 20 sigmas in position, then in heading: gated as well.
  z.t = 11.0;
  z.pose << 20, 0, 0;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  z.t = 11.5;
  z.pose << 0, 0, 10 * kDeg * 2;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(ekf.gated_samples(), 3);
  // A plausible fix is taken again.
  z.t = 12.0;
  z.pose << 0.5, -0.5, 0.2 * kDeg;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(ekf.gated_samples(), 3);
  EXPECT_NE(ekf.innovation(), Vector3d::Zero());

  // With the gate off the same absurd pose is taken (what the gate prevents).
  EkfObserverConfig off;
  off.innovation_gate = std::numeric_limits<double>::infinity();
  EkfObserver open = SettledAtOrigin(off);
  z.t = 10.5;
  z.pose << 1.7e308, 0, 0;
  ASSERT_TRUE(open.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(open.gated_samples(), 0);
  EXPECT_GT(std::abs(open.state()[kX]), 1e300);

  EkfObserverConfig c;
  for (double gate : {0.0, -1.0, std::nan("")}) {
    c.innovation_gate = gate;
    EXPECT_EQ(EkfObserver::Create(c).status().code(), absl::StatusCode::kInvalidArgument) << gate;
  }
}

TEST(EkfObserverTest, RestoreRejectsCorruptStateUnchanged) {
  const EkfObserver good = SettledAtOrigin();
  std::vector<double> snapshot;
  StateWriter w(&snapshot);
  good.SaveState(w);
  // Layout: initialized, t, z (10), P (10x10, column-major), innovation (3).
  constexpr int kT = 1, kZ = 2, kP = 12;
  auto corrupt = [&](auto edit, const char* what) {
    std::vector<double> bad = snapshot;
    edit(bad);
    EkfObserver ekf = SettledAtOrigin();
    ekf.Reset(3.0, Vector3d(1, 2, 0.1));
    const EkfObserver::StateVector state = ekf.state();
    const EkfObserver::Covariance cov = ekf.covariance();
    StateReader r(bad);
    EXPECT_EQ(ekf.RestoreState(r).code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_EQ(ekf.state(), state) << what;
    EXPECT_EQ(ekf.covariance(), cov) << what;
    EXPECT_EQ(*ekf.time(), 3.0) << what;
  };
  corrupt([](std::vector<double>& s) { s[0] = 0.5; }, "flag not 0/1");
  corrupt([](std::vector<double>& s) { s[kT] = std::nan(""); }, "NaN time");
  corrupt([](std::vector<double>& s) { s[kT] = INFINITY; }, "infinite time");
  corrupt([](std::vector<double>& s) { s[kZ + kU] = std::nan(""); }, "NaN state");
  corrupt([](std::vector<double>& s) { s[kP + 1] += 1.0; }, "asymmetric P");
  corrupt(
      [](std::vector<double>& s) {
        s[kP + 3 * 10 + 3] = -1.0;  // P(u, u)
      },
      "negative variance");
  corrupt([](std::vector<double>& s) { s[kP + 55] = INFINITY; }, "infinite P");
  corrupt([](std::vector<double>& s) { s.back() = std::nan(""); }, "NaN innovation");
  corrupt([](std::vector<double>& s) { s.pop_back(); }, "short");

  EkfObserver ekf;
  StateReader r(snapshot);
  ASSERT_TRUE(ekf.RestoreState(r).ok());
  EXPECT_EQ(ekf.state(), good.state());
  EXPECT_EQ(ekf.covariance(), good.covariance());
}

// Adaptive measurement noise (kAdaptive): a zig-zag with sensors of
// `pos_sigma` m and `heading_sigma` rad, every `outlier_every`-th fix (0:
// none) 100 m off; returns the published sigmas after `duration` s, and
// checks on every step that they stay within the configured bounds.
struct AdaptiveRun {
  Vector3d sigma = Vector3d::Zero();       // [m, m, rad], at the end
  Vector3d mean_sigma = Vector3d::Zero();  // averaged over the second half
  bool bounded = true;
};
AdaptiveRun RunAdaptive(const EkfObserverConfig& c, double pos_sigma, double heading_sigma,
                        unsigned seed, int outlier_every = 0, double duration = 600) {
  const ShipParams p;
  EkfObserver ekf(c);
  std::mt19937 rng(seed);
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  ekf.Reset(0.0, x.head<3>());
  AdaptiveRun out;
  const Vector3d lo(c.min_position_sigma_m, c.min_position_sigma_m, c.min_heading_sigma_deg * kDeg);
  const Vector3d hi(c.max_position_sigma_m, c.max_position_sigma_m, c.max_heading_sigma_deg * kDeg);
  int averaged = 0;
  for (int k = 1; k * 0.5 <= duration; ++k) {
    const double t = 0.5 * k;
    const Vector2d tau = ZigZag(t - 0.5);
    x = Simulate(p, x, tau, Truth{}.d, Truth{}.current, 0.5);
    PoseMeasurement z = Measure(t, x, rng, pos_sigma, heading_sigma);
    if (outlier_every > 0 && k % outlier_every == 0) z.pose[0] += 100.0;
    EXPECT_TRUE(ekf.Update(z, tau).ok());
    const Vector3d s = ekf.estimate().measurement_sigma;
    EXPECT_TRUE(ekf.estimate().has_measurement_sigma);
    if (t > duration / 2) {
      out.mean_sigma += s;
      ++averaged;
    }
    if (!((s.array() >= lo.array() * (1 - 1e-12)).all() &&
          (s.array() <= hi.array() * (1 + 1e-12)).all())) {
      out.bounded = false;
    }
  }
  out.sigma = ekf.estimate().measurement_sigma;
  out.mean_sigma /= std::max(averaged, 1);
  std::printf("truth %.3f m %.3f deg: mean sigma %.3f %.3f m %.3f deg, last %.3f %.3f m %.3f deg\n",
              pos_sigma, heading_sigma / kDeg, out.mean_sigma[0], out.mean_sigma[1],
              out.mean_sigma[2] / kDeg, out.sigma[0], out.sigma[1], out.sigma[2] / kDeg);
  return out;
}

EkfObserverConfig Adaptive() {
  EkfObserverConfig c;
  c.measurement_noise = MeasurementNoise::kAdaptive;
  return c;
}

TEST(EkfObserverTest, AdaptiveNoiseConvergesToTheSensorsSigma) {
  // Started from the configured 1 m / 0.5 deg, sensors of 0.3 m / 0.2 deg
  // and of 2 m / 1 deg. Averaged over 300-600 s the estimate is within 10 %
  // of the truth (measured: 2-9 % low on position, the process noise's share
  // of the innovations being larger than the truth's; within 4 % on
  // heading); any one value within 30 % (a 15 s forgetting time at 2 Hz
  // averages ~60 samples: ~10 % spread in sigma).
  for (unsigned seed : {1u, 2u, 3u}) {
    for (const Vector2d& truth : {Vector2d(0.3, 0.2), Vector2d(2.0, 1.0)}) {
      SCOPED_TRACE(::testing::Message() << "seed " << seed << " truth " << truth.transpose());
      const AdaptiveRun r = RunAdaptive(Adaptive(), truth[0], truth[1] * kDeg, seed);
      EXPECT_TRUE(r.bounded);
      const Vector3d want(truth[0], truth[0], truth[1] * kDeg);
      for (int i = 0; i < 3; ++i) {
        EXPECT_NEAR(r.mean_sigma[i], want[i], 0.1 * want[i]) << i;
        EXPECT_NEAR(r.sigma[i], want[i], 0.3 * want[i]) << i;
      }
    }
  }
}

TEST(EkfObserverTest, AdaptiveNoiseStaysWithinItsBounds) {
  // A perfect sensor: the estimate sits at the floor (1 mm, 0.01 deg) and the
  // filter stays well defined.
  EkfObserverConfig c = Adaptive();
  const AdaptiveRun clean = RunAdaptive(c, 0.0, 0.0, 4);
  EXPECT_TRUE(clean.bounded);
  EXPECT_NEAR(clean.sigma[0], c.min_position_sigma_m, 1e-12);
  EXPECT_NEAR(clean.sigma[1], c.min_position_sigma_m, 1e-12);
  EXPECT_NEAR(clean.sigma[2], c.min_heading_sigma_deg * kDeg, 1e-12);
  // A sensor far noisier than the ceilings: held at them.
  c.max_position_sigma_m = 1.5;
  c.max_heading_sigma_deg = 0.8;
  const AdaptiveRun noisy = RunAdaptive(c, 4.0, 3.0 * kDeg, 5);
  EXPECT_TRUE(noisy.bounded);
  // At the ceiling or just below it (a fix near the prediction pulls it down).
  EXPECT_GT(noisy.mean_sigma[0], 0.95 * 1.5);
  EXPECT_GT(noisy.mean_sigma[2], 0.95 * 0.8 * kDeg);
}

TEST(EkfObserverTest, AdaptiveNoiseIgnoresGatedAndMissingFixes) {
  // Every 50th fix 100 m off: gated, it must not inflate the estimate.
  const AdaptiveRun with = RunAdaptive(Adaptive(), 0.5, 0.3 * kDeg, 6, 50);
  const AdaptiveRun without = RunAdaptive(Adaptive(), 0.5, 0.3 * kDeg, 6, 0);
  // (Measured: the same to 0.3 %; a 100 m fix taken would add 100 m^2 / 60.)
  EXPECT_NEAR(with.mean_sigma[0], without.mean_sigma[0], 0.02 * without.mean_sigma[0]);
  EXPECT_NEAR(with.mean_sigma[0], 0.5, 0.05);
  EXPECT_NEAR(with.mean_sigma[2], without.mean_sigma[2], 0.02 * without.mean_sigma[2]);
  // A missing sample (what the pose gate hands over for a rejected fix) and a
  // gated one leave the estimate exactly as it was.
  EkfObserver ekf = SettledAtOrigin(Adaptive());
  const Vector3d before = ekf.measurement_variance();
  PoseMeasurement z;
  z.t = 10.5;
  z.valid = false;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(ekf.measurement_variance(), before);
  z.t = 11.0;
  z.valid = true;
  z.pose << 1e4, 0, 0;
  ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  EXPECT_TRUE(ekf.estimate().measurement_gated);
  EXPECT_EQ(ekf.measurement_variance(), before);
}

// After a dropout (the state's uncertainty has grown) or a long pause between
// steps, the first fixes do not throw the estimate away: it falls by at most
// the forgetting weight per fix, and the sensor's ordinary fixes that follow
// are taken, not gated.
TEST(EkfObserverTest, AdaptiveNoiseSurvivesDropoutsAndPauses) {
  std::mt19937 rng(12);
  std::normal_distribution<double> noise(0.0, 1.0);
  EkfObserver ekf(Adaptive());
  ekf.Reset(0.0, Vector3d::Zero());
  double t = 0;
  PoseMeasurement z;
  auto fix = [&](double dt) {
    t += dt;
    z.t = t;
    z.valid = true;
    z.pose << noise(rng), noise(rng), 0.2 * kDeg * noise(rng);  // 1 m, 0.2 deg, at rest
    EXPECT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
    return !ekf.estimate().measurement_gated;
  };
  for (int k = 0; k < 1200; ++k) fix(0.5);
  const double settled = ekf.measurement_variance()[0];
  ASSERT_NEAR(std::sqrt(settled), 1.0, 0.3);
  // 60 s without a fix, then fixes again.
  for (int k = 0; k < 120; ++k) {
    t += 0.5;
    z.t = t;
    z.valid = false;
    ASSERT_TRUE(ekf.Update(z, Vector2d::Zero()).ok());
  }
  const double w = -std::expm1(-0.5 / Adaptive().noise_time_constant_s);
  fix(0.5);
  EXPECT_GE(ekf.measurement_variance()[0], (1 - w) * settled * (1 - 1e-12));
  int taken = 0;
  for (int k = 0; k < 40; ++k) taken += fix(0.5);
  EXPECT_GE(taken, 38);
  EXPECT_GT(std::sqrt(ekf.measurement_variance()[0]), 0.5);
  // A 100 s pause between two steps: that fix leaves the estimate as it was.
  const Vector3d before = ekf.measurement_variance();
  fix(100.0);
  EXPECT_EQ(ekf.measurement_variance(), before);
  taken = 0;
  for (int k = 0; k < 40; ++k) taken += fix(0.5);
  EXPECT_GE(taken, 38);
}

TEST(EkfObserverTest, FixedNoiseKeepsTheConfiguredSigmas) {
  EkfObserverConfig c;
  c.position_sigma_m = 0.7;
  c.heading_sigma_deg = 0.4;
  const AdaptiveRun r = RunAdaptive(c, 0.1, 0.1 * kDeg, 7, 0, 100);
  EXPECT_EQ(r.sigma[0], 0.7);
  EXPECT_EQ(r.sigma[1], 0.7);
  EXPECT_DOUBLE_EQ(r.sigma[2], 0.4 * kDeg);
}

TEST(EkfObserverTest, AdaptiveSnapshotRestoresExactly) {
  const ShipParams p;
  std::mt19937 rng(9);
  EkfObserver a(Adaptive()), b(Adaptive()), fixed;
  Vector6d x = Vector6d::Zero();
  x[kU] = 3.0;
  a.Reset(0.0, x.head<3>());
  for (int k = 1; k <= 300; ++k) {
    const double t = 0.5 * k;
    const Vector2d tau = ZigZag(t - 0.5);
    x = Simulate(p, x, tau, Truth{}.d, Truth{}.current, 0.5);
    const PoseMeasurement z = Measure(t, x, rng, 0.2, 0.1 * kDeg);
    ASSERT_TRUE(a.Update(z, tau).ok());
    if (k == 150) {
      // Typed and flat alike; the estimate is not the starting value any more.
      EXPECT_LT(a.measurement_variance()[0], 0.5);
      ASSERT_TRUE(b.SetState(a.GetState()).ok());
      EXPECT_EQ(b.measurement_variance(), a.measurement_variance());
      std::vector<double> snapshot;
      StateWriter w(&snapshot);
      a.SaveState(w);
      StateReader r(snapshot);
      EkfObserver c(Adaptive());
      ASSERT_TRUE(c.RestoreState(r).ok());
      ASSERT_TRUE(r.Finish().ok());
      EXPECT_EQ(c.measurement_variance(), a.measurement_variance());
      // A filter of the other mode refuses it, naming why.
      const absl::Status s = fixed.SetState(a.GetState());
      EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
      EXPECT_NE(s.message().find("measurement-noise estimate"), std::string::npos) << s;
      EXPECT_EQ(b.SetState(fixed.GetState()).code(), absl::StatusCode::kInvalidArgument);
      // An estimate outside the bounds is refused.
      EkfState bad = std::get<EkfState>(a.GetState());
      (*bad.measurement_variance)[0] = 1e6;
      EXPECT_EQ(c.SetState(bad).code(), absl::StatusCode::kInvalidArgument);
      EXPECT_EQ(c.measurement_variance(), a.measurement_variance());
    } else if (k > 150) {
      ASSERT_TRUE(b.Update(z, tau).ok());
      ASSERT_EQ(a.state(), b.state()) << k;
      ASSERT_EQ(a.covariance(), b.covariance()) << k;
      ASSERT_EQ(a.measurement_variance(), b.measurement_variance()) << k;
    }
  }
}

}  // namespace
}  // namespace shipctl::control
