// The direct observer of eq. 9-10 against an RK4 simulation of the ship with
// exact poses.
#include "control/direct_observer.h"

#include <cmath>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/ship_model.h"
#include "control/state_codec.h"

namespace shipctl::control {
namespace {

constexpr double kPi = std::numbers::pi;

Vector6d Rk4Step(const ShipParams& p, const Vector6d& x, const Vector2d& tau, double h) {
  const Vector6d k1 = ShipDynamics(p, x, tau);
  const Vector6d k2 = ShipDynamics(p, x + 0.5 * h * k1, tau);
  const Vector6d k3 = ShipDynamics(p, x + 0.5 * h * k2, tau);
  const Vector6d k4 = ShipDynamics(p, x + h * k3, tau);
  return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

Vector6d Simulate(const ShipParams& p, Vector6d x, const Vector2d& tau, double dt) {
  constexpr int kSubsteps = 20;
  for (int i = 0; i < kSubsteps; ++i) x = Rk4Step(p, x, tau, dt / kSubsteps);
  return x;
}

PoseMeasurement Measure(double t, const Vector6d& x) {
  PoseMeasurement z;
  z.t = t;
  z.pose << x[kX], x[kY], WrapToPi(x[kPsi]);
  return z;
}

// A ship at 4 m/s, straight, then a yaw-moment step at t = 20 s into a steady turn.
Vector2d TurnInput(double t) { return Vector2d(86e3, t >= 20 ? 1.4e5 : 0.0); }

TEST(DirectObserverTest, RecoversVelocityOnATurn) {
  const ShipParams p;
  DirectObserver obs;
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  obs.Reset(0.0, x.head<3>());
  const double ta = 0.5;
  Vector3d max_err = Vector3d::Zero();
  double max_pose_err = 0;
  for (int k = 1; k <= 800; ++k) {
    const double t = k * ta;
    const Vector2d tau = TurnInput(t - ta);
    x = Simulate(p, x, tau, ta);
    ASSERT_TRUE(obs.Update(Measure(t, x), tau).ok());
    const ObserverEstimate& e = obs.estimate();
    EXPECT_FALSE(e.has_disturbance);
    EXPECT_FALSE(e.has_current);
    max_pose_err = std::max(max_pose_err, (e.state.head<3>() - x.head<3>()).cwiseAbs().maxCoeff());
    if (t > 5) max_err = max_err.cwiseMax((e.state.tail<3>() - x.tail<3>()).cwiseAbs());
  }
  // The ship really turned (r ~ 0.017 rad/s, v ~ -0.05 m/s) ...
  EXPECT_GT(x[kR], 0.01);
  EXPECT_LT(x[kV], -0.03);
  EXPECT_GT(x[kPsi], 2 * kPi);  // ... more than a full circle, heading continuous
  // The pose is the measurement, heading unwrapped.
  EXPECT_LT(max_pose_err, 1e-9);
  // Measured: 9e-5 m/s, 1.4e-3 m/s, 6.8e-4 rad/s (the r error is the lag
  // h/2 + T at the step). Rotating with psi_k would give 2.7e-2 m/s in v and
  // with the mid-interval heading 7.6e-3 m/s.
  EXPECT_LT(max_err[0], 5e-4);
  EXPECT_LT(max_err[1], 2.5e-3);
  EXPECT_LT(max_err[2], 1e-3);
}

TEST(DirectObserverTest, SteadyTurnIsTrackedTightly) {
  const ShipParams p;
  DirectObserver obs;
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  obs.Reset(0.0, x.head<3>());
  const double ta = 0.5;
  Vector3d max_err = Vector3d::Zero();
  for (int k = 1; k <= 400; ++k) {
    const double t = k * ta;
    const Vector2d tau = TurnInput(t - ta);
    x = Simulate(p, x, tau, ta);
    ASSERT_TRUE(obs.Update(Measure(t, x), tau).ok());
    if (t > 120)
      max_err = max_err.cwiseMax((obs.estimate().state.tail<3>() - x.tail<3>()).cwiseAbs());
  }
  EXPECT_LT(max_err[0], 1e-4);
  EXPECT_LT(max_err[1], 1e-3);
  EXPECT_LT(max_err[2], 1e-5);
}

TEST(DirectObserverTest, HeadingWrapThroughPi) {
  const ShipParams p;
  DirectObserver obs;
  Vector6d x = Vector6d::Zero();
  x << 0, 0, 3.0, 4.0, -0.05, 0.017;  // turning to starboard, about to pass +pi
  obs.Reset(0.0, Vector3d(0, 0, 3.0));
  const double ta = 0.5;
  const Vector2d tau(86e3, 1.4e5);
  double max_r_err = 0;
  for (int k = 1; k <= 200; ++k) {
    const double t = k * ta;
    x = Simulate(p, x, tau, ta);
    const PoseMeasurement z = Measure(t, x);
    ASSERT_TRUE(obs.Update(z, tau).ok());
    const ObserverEstimate& e = obs.estimate();
    // Continuous heading, equal to the simulation's (which is not wrapped).
    EXPECT_NEAR(e.state[kPsi], x[kPsi], 1e-9) << "t = " << t;
    if (t > 5) max_r_err = std::max(max_r_err, std::abs(e.state[kR] - x[kR]));
  }
  EXPECT_GT(x[kPsi], kPi + 0.5);  // went through +pi
  EXPECT_LT(max_r_err, 1e-3);     // no 2 pi / Ta spike
}

TEST(DirectObserverTest, DropoutDeadReckonsAndRecovers) {
  const ShipParams p;
  DirectObserver obs;
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  obs.Reset(0.0, x.head<3>());
  const double ta = 0.5;
  const Vector2d tau(86e3, 1.0e5);
  for (int k = 1; k <= 300; ++k) {
    const double t = k * ta;
    x = Simulate(p, x, tau, ta);
    PoseMeasurement z = Measure(t, x);
    const bool dropped = t > 100 && t <= 104;  // 8 samples missing
    z.valid = !dropped;
    if (dropped) z.pose.setConstant(std::nan(""));  // ignored when not valid
    const Vector3d nu_before = obs.estimate().state.tail<3>();
    ASSERT_TRUE(obs.Update(z, tau).ok());
    const ObserverEstimate& e = obs.estimate();
    if (dropped) {
      EXPECT_EQ(e.state.tail<3>(), nu_before);  // nu kept
      // Dead reckoning over up to 4 s of a steady turn.
      EXPECT_LT((e.state.head<2>() - x.head<2>()).norm(), 0.05) << "t = " << t;
      EXPECT_NEAR(e.state[kPsi], x[kPsi], 1e-3);
    }
    if (t == 104.5) {  // differentiated over the whole 4.5 s gap
      EXPECT_LT((e.state.tail<3>() - x.tail<3>()).cwiseAbs().maxCoeff(), 1e-2);
    }
    if (t > 105.5) {
      EXPECT_LT((e.state.tail<3>() - x.tail<3>()).cwiseAbs().maxCoeff(), 2e-3) << "t = " << t;
      EXPECT_LT((e.state.head<3>() - x.head<3>()).cwiseAbs().maxCoeff(), 1e-9);
    }
  }
}

TEST(DirectObserverTest, UsesTheActualIntervalBetweenSamples) {
  // Constant velocity along +x with irregular sampling: the derivative of a
  // ramp must come out exact whatever the interval (a fixed Ta would not).
  DirectObserver obs;
  obs.Reset(0.0, Vector3d::Zero());
  double t = 0;
  for (int k = 0; k < 60; ++k) {
    t += (k % 2 == 0) ? 0.3 : 0.8;
    PoseMeasurement z;
    z.t = t;
    z.pose << 3.0 * t, 0, 0;
    ASSERT_TRUE(obs.Update(z, Vector2d::Zero()).ok());
  }
  EXPECT_NEAR(obs.estimate().state[kU], 3.0, 1e-6);
  EXPECT_NEAR(obs.estimate().state[kV], 0.0, 1e-12);
}

TEST(DirectObserverTest, BackwardEulerDoesNotRing) {
  // A ramp that starts at t = 0 (slope step): the output rises monotonically
  // to the slope without overshoot (Tustin with T < Ta/2 would alternate).
  DirectObserverConfig c;
  c.filter_time_constant_s = 0.1;
  DirectObserver obs(c);
  obs.Reset(0.0, Vector3d::Zero());
  double prev = 0;
  for (int k = 1; k <= 20; ++k) {
    PoseMeasurement z;
    z.t = 0.5 * k;
    z.pose << 2.0 * z.t, 0, 0;
    ASSERT_TRUE(obs.Update(z, Vector2d::Zero()).ok());
    const double u = obs.estimate().state[kU];
    EXPECT_GE(u, prev - 1e-12);
    EXPECT_LE(u, 2.0 + 1e-12);
    prev = u;
  }
  EXPECT_NEAR(prev, 2.0, 1e-9);
}

TEST(DirectObserverTest, RejectsBadInputWithoutChangingState) {
  DirectObserver obs;
  PoseMeasurement z;
  z.t = 1.0;
  z.valid = false;
  EXPECT_EQ(obs.Update(z, Vector2d::Zero()).code(), absl::StatusCode::kFailedPrecondition);

  obs.Reset(0.0, Vector3d(1, 2, 0.1));
  z.valid = true;
  z.t = 0.5;
  z.pose << 3, 2, 0.1;
  ASSERT_TRUE(obs.Update(z, Vector2d::Zero()).ok());
  const ObserverEstimate before = obs.estimate();

  PoseMeasurement same_time = z;
  same_time.pose << 5, 2, 0.1;
  EXPECT_EQ(obs.Update(same_time, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  PoseMeasurement earlier = same_time;
  earlier.t = 0.2;
  EXPECT_EQ(obs.Update(earlier, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  PoseMeasurement nan_pose = z;
  nan_pose.t = 1.0;
  nan_pose.pose[1] = std::nan("");
  EXPECT_EQ(obs.Update(nan_pose, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  PoseMeasurement inf_time = z;
  inf_time.t = INFINITY;
  EXPECT_EQ(obs.Update(inf_time, Vector2d::Zero()).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(obs.Update(nan_pose, Vector2d(std::nan(""), 0)).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(obs.estimate().state, before.state);

  // The next good sample continues from where the observer was.
  PoseMeasurement next = z;
  next.t = 1.0;
  next.pose << 5, 2, 0.1;
  ASSERT_TRUE(obs.Update(next, Vector2d::Zero()).ok());
  EXPECT_GT(obs.estimate().state[kU], 3.0);
}

TEST(DirectObserverTest, FirstValidSampleInitialisesWithoutReset) {
  DirectObserver obs;
  PoseMeasurement z;
  z.t = 7.0;
  z.pose << 10, -3, 0.2;
  ASSERT_TRUE(obs.Update(z, Vector2d::Zero()).ok());
  EXPECT_EQ(obs.estimate().state.head<3>(), z.pose);
  EXPECT_EQ(obs.estimate().state.tail<3>(), Vector3d::Zero());
}

TEST(DirectObserverTest, CreateValidatesConfig) {
  DirectObserverConfig c;
  EXPECT_TRUE(DirectObserver::Create(c).ok());
  c.filter_time_constant_s = -0.1;
  EXPECT_EQ(DirectObserver::Create(c).status().code(), absl::StatusCode::kInvalidArgument);
  c.filter_time_constant_s = 0.1;
  c.sample_time_s = 0;
  EXPECT_EQ(DirectObserver::Create(c).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(DirectObserverTest, SnapshotRestoresExactly) {
  const ShipParams p;
  DirectObserver a;
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  a.Reset(0.0, x.head<3>());
  DirectObserver b;
  for (int k = 1; k <= 200; ++k) {
    const double t = 0.5 * k;
    const Vector2d tau = TurnInput(t - 0.5);
    x = Simulate(p, x, tau, 0.5);
    PoseMeasurement z = Measure(t, x);
    z.valid = k % 11 != 0;
    ASSERT_TRUE(a.Update(z, tau).ok());
    if (k == 100) {
      std::vector<double> snapshot;
      StateWriter w(&snapshot);
      a.SaveState(w);
      StateReader r(snapshot);
      ASSERT_TRUE(b.RestoreState(r).ok());
      ASSERT_TRUE(r.Finish().ok());
    } else if (k > 100) {
      ASSERT_TRUE(b.Update(z, tau).ok());
      ASSERT_EQ(a.estimate().state, b.estimate().state) << k;
    }
  }
}

}  // namespace
}  // namespace shipctl::control
