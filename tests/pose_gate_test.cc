// The pose gate in front of an observer: range, innovation gate and its
// growth, the settle samples after a restart, the persistent-shift and
// envelope re-initialisations, snapshots and validation.
#include "control/pose_gate.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "control/direct_observer.h"
#include "control/ekf_observer.h"
#include "control/ship_model.h"

namespace shipctl::control {
namespace {

constexpr double kTa = 0.5;

// A ship going north at 4 m/s, observed by a direct observer behind a gate.
class GatedDirect {
 public:
  GatedDirect() : gate_(PoseGateConfig{}) {
    observer_.Reset(0, Truth(0));
    gate_.Reset(0, Truth(0));
    // Past the settling time, on the truth.
    EXPECT_EQ(gate_.velocity_time_constant_s(), 5.0);
    for (int k = 1; k <= 12; ++k) EXPECT_FALSE(Observe(k * kTa, Truth(k * kTa)).pose_rejected);
  }
  static Vector3d Truth(double t) { return Vector3d(4.0 * t, 0, 0); }

  GateOutcome Observe(double t, const Vector3d& pose, bool valid = true) {
    PoseMeasurement z{t, valid, pose};
    GateOutcome out;
    const absl::Status s = gate_.Observe(z, Vector2d::Zero(), observer_, &out);
    EXPECT_TRUE(s.ok()) << s;
    t_ = t;
    return out;
  }
  const ObserverEstimate& estimate() const { return observer_.estimate(); }
  PoseGate& gate() { return gate_; }
  double t() const { return t_; }

 private:
  DirectObserver observer_;
  PoseGate gate_;
  double t_ = 0;
};

TEST(PoseGateTest, RejectsAFiveMetreGlitchAtAnyIntervalAndKeepsTheVelocity) {
  for (double dt : {0.001, 0.02, 0.1, 0.5, 0.9}) {
    GatedDirect g;
    const double t = g.t() + dt;
    const GateOutcome out = g.Observe(t, GatedDirect::Truth(t) + Vector3d(3, 4, 0));
    EXPECT_TRUE(out.pose_rejected) << dt;
    EXPECT_FALSE(out.estimates_reset) << dt;
    // Dead-reckoned: still 4 m/s north.
    EXPECT_NEAR(g.estimate().state[kU], 4.0, 1e-6) << dt;
    EXPECT_NEAR(g.estimate().state[kX], 4.0 * t, 1e-6) << dt;
    // The next good fix is accepted.
    const double t2 = g.t() + kTa;
    EXPECT_FALSE(g.Observe(t2, GatedDirect::Truth(t2)).pose_rejected) << dt;
    EXPECT_NEAR(g.estimate().state[kU], 4.0, 1e-6) << dt;
  }
}

TEST(PoseGateTest, AcceptsOrdinaryNoiseAndRejectsHeadingGlitches) {
  GatedDirect g;
  double t = g.t() + kTa;
  // 3.5 m off: accepted, and so are the truthful fixes after it (the
  // tracker's velocity moved by less than the gate grows).
  EXPECT_FALSE(g.Observe(t, GatedDirect::Truth(t) + Vector3d(2.5, -2.5, 0.2)).pose_rejected);
  for (int k = 0; k < 4; ++k) {
    t += kTa;
    EXPECT_FALSE(g.Observe(t, GatedDirect::Truth(t)).pose_rejected) << k;
  }
  EXPECT_FALSE(
      g.Observe(t + kTa, GatedDirect::Truth(t + kTa) + Vector3d(-2.5, 2.5, -0.2)).pose_rejected);
  t += kTa;
  t += kTa;
  EXPECT_FALSE(g.Observe(t, GatedDirect::Truth(t)).pose_rejected);
  t += kTa;
  EXPECT_FALSE(g.Observe(t, GatedDirect::Truth(t)).pose_rejected);
  t += kTa;
  // A compass 90 degrees off.
  EXPECT_TRUE(g.Observe(t, GatedDirect::Truth(t) + Vector3d(0, 0, 1.57)).pose_rejected);
  // A heading wrapped through +-pi is no glitch.
  t += kTa;
  EXPECT_FALSE(
      g.Observe(t, GatedDirect::Truth(t) + Vector3d(0, 0, 2 * std::numbers::pi)).pose_rejected);
}

// A fast boat (10 m/s) in a steady 0.3 rad/s turn, then accelerating at
// 1 m/s^2, exact fixes at 2 Hz: the gate's body-frame tracker follows it
// and no fix is rejected.
TEST(PoseGateTest, FollowsAFastTurningAndAcceleratingBoat) {
  DirectObserver obs;
  PoseGate gate;
  const double v = 10, r = 0.3;
  auto turn = [&](double t) {
    return Vector3d(v / r * std::sin(r * t), v / r * (1 - std::cos(r * t)), r * t);
  };
  obs.Reset(0, turn(0));
  gate.Reset(0, turn(0));
  GateOutcome out;
  double t = 0;
  for (int k = 1; k <= 200; ++k, t += kTa) {
    ASSERT_TRUE(gate.Observe({t + kTa, true, turn(t + kTa)}, Vector2d::Zero(), obs, &out).ok());
    EXPECT_FALSE(out.pose_rejected) << t;
    EXPECT_FALSE(out.estimates_reset) << t;
  }
  // Straight on, accelerating from 10 m/s at 1 m/s^2 for 10 s.
  const Vector3d p0 = turn(t);
  const double psi = p0[2];
  const double t0 = t;
  for (int k = 1; k <= 20; ++k, t += kTa) {
    const double s = t + kTa - t0;
    const double d = v * s + 0.5 * s * s;
    const Vector3d p(p0[0] + d * std::cos(psi), p0[1] + d * std::sin(psi), psi);
    ASSERT_TRUE(gate.Observe({t + kTa, true, p}, Vector2d::Zero(), obs, &out).ok());
    EXPECT_FALSE(out.pose_rejected) << t;
  }
}

// 1 m (per axis) and 0.5 deg of white noise at 2 Hz, straight at 4 m/s:
// under 1 % of the fixes rejected, and never a reset.
TEST(PoseGateTest, RarelyRejectsNoisyFixesAndNeverResets) {
  DirectObserver obs;
  PoseGate gate;
  uint64_t state = 42;
  auto normal = [&]() {  // Box-Muller over a small LCG: deterministic
    auto uniform = [&]() {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      return (static_cast<double>(state >> 11) + 0.5) / 9007199254740992.0;
    };
    return std::sqrt(-2 * std::log(uniform())) * std::cos(2 * std::numbers::pi * uniform());
  };
  obs.Reset(0, Vector3d::Zero());
  gate.Reset(0, Vector3d::Zero());
  GateOutcome out;
  int rejected = 0;
  const int n = 4000;
  for (int k = 1; k <= n; ++k) {
    const double t = k * kTa;
    const Vector3d z(4 * t + normal(), normal(), 0.5 * std::numbers::pi / 180 * normal());
    ASSERT_TRUE(gate.Observe({t, true, z}, Vector2d::Zero(), obs, &out).ok());
    rejected += out.pose_rejected ? 1 : 0;
    ASSERT_FALSE(out.estimates_reset) << t;
  }
  std::printf("rejected %d of %d noisy fixes\n", rejected, n);
  EXPECT_LT(rejected, n / 100);
}

// In front of the EKF the gate predicts from the filter's estimate: with
// 1 m of white noise at 4 Hz and a 4 m gate, far fewer genuine fixes are
// rejected than with the raw-fix tracker, and a 5 m glitch still is.
TEST(PoseGateTest, PredictingFromTheEkfRejectsFewerGenuineFixes) {
  auto rejected_of = [](bool predict_from_estimate, int* glitch_rejected) {
    EkfObserver ekf{EkfObserverConfig{}};
    PoseGateConfig config;
    config.predict_from_estimate = predict_from_estimate;
    PoseGate gate(config);
    uint64_t state = 7;
    auto normal = [&]() {
      auto uniform = [&]() {
        state = state * 6364136223846793005ULL + 1442695040888963407ULL;
        return (static_cast<double>(state >> 11) + 0.5) / 9007199254740992.0;
      };
      return std::sqrt(-2 * std::log(uniform())) * std::cos(2 * std::numbers::pi * uniform());
    };
    ekf.Reset(0, Vector3d::Zero());
    gate.Reset(0, Vector3d::Zero());
    GateOutcome out;
    int rejected = 0;
    for (int k = 1; k <= 8000; ++k) {
      const double t = 0.25 * k;
      const Vector3d z(normal(), normal(), 0.5 * std::numbers::pi / 180 * normal());
      EXPECT_TRUE(gate.Observe({t, true, z}, Vector2d::Zero(), ekf, &out).ok());
      if (k > 100) rejected += out.pose_rejected ? 1 : 0;
    }
    EXPECT_TRUE(
        gate.Observe({8000 * 0.25 + 0.02, true, Vector3d(3, 4, 0)}, Vector2d::Zero(), ekf, &out)
            .ok());
    *glitch_rejected = out.pose_rejected ? 1 : 0;
    return rejected;
  };
  int glitch_a = 0, glitch_b = 0;
  const int raw = rejected_of(false, &glitch_a);
  const int filtered = rejected_of(true, &glitch_b);
  std::printf("genuine fixes rejected: %d (last-fix tracker), %d (EKF prediction) of 7900\n", raw,
              filtered);
  EXPECT_LT(filtered, 8);  // 1e-3
  EXPECT_LT(filtered, raw);
  EXPECT_EQ(glitch_b, 1);
}

TEST(PoseGateTest, OutOfRangePosesAreNeverUsed) {
  GatedDirect g;
  for (double x : {1.1e8, 1e155, -1e300}) {
    const double t = g.t() + kTa;
    const GateOutcome out = g.Observe(t, Vector3d(x, 0, 0));
    EXPECT_TRUE(out.pose_rejected) << x;
    EXPECT_TRUE(g.estimate().state.allFinite());
    EXPECT_NEAR(g.estimate().state[kX], 4.0 * t, 1e-6);
  }
  EXPECT_FALSE(PoseGate::InRange(Vector3d(0, 0, 2e6)));
  EXPECT_TRUE(PoseGate::InRange(Vector3d(-1e8, 1e8, -1e6)));
}

TEST(PoseGateTest, TheGateWidensWhileFixesAreMissing) {
  GatedDirect g;
  // 10 s without fixes: dead reckoning. A fix 12 m off the dead-reckoned
  // pose is then inside 4 m + 1 m/s x 10 s.
  double t = g.t();
  for (int k = 0; k < 20; ++k) {
    t += kTa;
    EXPECT_FALSE(g.Observe(t, Vector3d::Zero(), /*valid=*/false).pose_rejected);
  }
  t += kTa;
  EXPECT_FALSE(g.Observe(t, GatedDirect::Truth(t) + Vector3d(12, 0, 0)).pose_rejected);
}

TEST(PoseGateTest, APersistentShiftReinitialisesAfterTheConfiguredTime) {
  GatedDirect g;
  const double t_last = g.t();
  const Vector3d shift(0, 500, 0);
  double t = t_last;
  int resets = 0;
  double reset_at = -1;
  for (int k = 0; k < 20; ++k) {
    t += kTa;
    const GateOutcome out = g.Observe(t, GatedDirect::Truth(t) + shift);
    if (out.estimates_reset) {
      ++resets;
      if (reset_at < 0) reset_at = t;
    } else if (reset_at < 0) {
      EXPECT_TRUE(out.pose_rejected) << t;
    } else {
      EXPECT_FALSE(out.pose_rejected) << t;
    }
  }
  EXPECT_EQ(resets, 1);
  EXPECT_DOUBLE_EQ(reset_at, t_last + 5.0);
  // Re-initialised at the shifted fix, then followed it.
  EXPECT_NEAR(g.estimate().state[kY], 500, 1e-9);
  EXPECT_NEAR(g.estimate().state[kU], 4.0, 1e-6);
}

TEST(PoseGateTest, OutliersThatDisagreeNeverReinitialise) {
  GatedDirect g;
  double t = g.t();
  for (int k = 0; k < 30; ++k) {
    t += kTa;
    const double a = 2.0 * k;
    const GateOutcome out =
        g.Observe(t, GatedDirect::Truth(t) + 40.0 * Vector3d(std::cos(a), std::sin(a), 0));
    EXPECT_TRUE(out.pose_rejected) << k;
    EXPECT_FALSE(out.estimates_reset) << k;
  }
}

TEST(PoseGateTest, AnImplausibleEstimateReinitialisesAtTheFix) {
  // Right after the first fix the gate only checks plausibility: a 4 m jump
  // in 20 ms (within 4 m + 25 m/s x 20 ms) goes through to the observer,
  // whose 200 m/s is outside the envelope; the observer restarts at the fix.
  DirectObserver obs;
  PoseGate gate;
  obs.Reset(0, Vector3d::Zero());
  gate.Reset(0, Vector3d::Zero());
  GateOutcome out;
  ASSERT_TRUE(gate.Observe({0.02, true, Vector3d(4, 0, 0)}, Vector2d::Zero(), obs, &out).ok());
  EXPECT_FALSE(out.pose_rejected);
  EXPECT_TRUE(out.estimates_reset);
  EXPECT_EQ(obs.estimate().state.tail<3>(), Vector3d::Zero());
  EXPECT_EQ(obs.estimate().state.head<3>(), Vector3d(4, 0, 0));
  // 50 m in 20 ms is not plausible even then.
  ASSERT_TRUE(gate.Observe({0.04, true, Vector3d(54, 0, 0)}, Vector2d::Zero(), obs, &out).ok());
  EXPECT_TRUE(out.pose_rejected);
}

TEST(PoseGateTest, WorksInFrontOfTheEkf) {
  EkfObserver ekf{EkfObserverConfig{}};
  PoseGate gate;
  ekf.Reset(0, Vector3d::Zero());
  gate.Reset(0, Vector3d::Zero());
  double t = 0;
  GateOutcome out;
  for (int k = 1; k <= 14; ++k) {
    t = k * kTa;
    ASSERT_TRUE(gate.Observe({t, true, Vector3d::Zero()}, Vector2d::Zero(), ekf, &out).ok());
    EXPECT_FALSE(out.pose_rejected);
  }
  ASSERT_TRUE(
      gate.Observe({t + 0.02, true, Vector3d(1e3, 0, 0)}, Vector2d::Zero(), ekf, &out).ok());
  EXPECT_TRUE(out.pose_rejected);
  EXPECT_LT(std::abs(ekf.estimate().state[kX]), 0.1);
}

// Two fixes (almost) at the same time: 1 m apart after 1e-310 s (the
// velocity overflows), after 1e-300 s (it is finite but far beyond any ship)
// and after 1e-12 s. The tracker's velocity stays finite and within the
// plausible envelope, and its state still restores (a step fuzzer's
// finding: the session went on, and its snapshot no longer restored). At
// the first fixes, where the settling mean gives the new fix its full
// weight; later the low-pass's weight dt / 5 s keeps a one-ulp step harmless.
TEST(PoseGateTest, FixesAlmostAtTheSameTimeLeaveTheVelocityFiniteAndPlausible) {
  for (const double dt : {3.42236e-310, 1e-300, 1e-12}) {
    DirectObserver observer;
    PoseGate gate{PoseGateConfig{}};
    observer.Reset(0, Vector3d::Zero());
    gate.Reset(0, Vector3d::Zero());
    GateOutcome out;
    const absl::Status observed =
        gate.Observe({dt, true, Vector3d(1, 0.5, 0.01)}, Vector2d::Zero(), observer, &out);
    ASSERT_TRUE(observed.ok()) << dt << ": " << observed;
    EXPECT_FALSE(out.pose_rejected) << dt;
    const PoseGateState state = gate.GetState();
    ASSERT_TRUE(state.velocity.allFinite()) << dt;
    EXPECT_LE(std::hypot(state.velocity[0], state.velocity[1]),
              PoseGateConfig{}.max_speed_mps * (1 + 1e-12))
        << dt;
    EXPECT_LE(std::abs(state.velocity[2]), PoseGateConfig{}.max_yaw_rate_radps * (1 + 1e-12))
        << dt;
    std::vector<double> buf;
    StateWriter w(&buf);
    gate.SaveState(w);
    PoseGate copy;
    StateReader r(buf);
    EXPECT_TRUE(copy.RestoreState(r).ok()) << dt;
  }
}

TEST(PoseGateTest, SnapshotRoundTripAndValidation) {
  GatedDirect g;
  (void)g.Observe(g.t() + kTa, Vector3d(1e3, 0, 0));  // a rejected fix: state worth saving
  std::vector<double> buf;
  StateWriter w(&buf);
  g.gate().SaveState(w);
  PoseGate copy;
  StateReader r(buf);
  ASSERT_TRUE(copy.RestoreState(r).ok());
  EXPECT_TRUE(r.Finish().ok());
  std::vector<double> again;
  StateWriter w2(&again);
  copy.SaveState(w2);
  EXPECT_EQ(buf, again);

  std::vector<double> bad = buf;
  bad[0] = std::numeric_limits<double>::quiet_NaN();
  StateReader rb(bad);
  EXPECT_EQ(copy.RestoreState(rb).code(), absl::StatusCode::kInvalidArgument);
  bad = buf;
  bad[0] = 7;  // phase out of range
  StateReader rc(bad);
  EXPECT_EQ(copy.RestoreState(rc).code(), absl::StatusCode::kInvalidArgument);

  EXPECT_TRUE(PoseGateConfig{}.Validate().ok());
  for (auto mutate : std::vector<void (*)(PoseGateConfig&)>{
           [](PoseGateConfig& c) { c.position_gate_m = 0; },
           [](PoseGateConfig& c) { c.position_gate_growth_mps = -1; },
           [](PoseGateConfig& c) { c.heading_gate_rad = 4; },
           [](PoseGateConfig& c) { c.reinitialize_after_s = std::nan(""); },
           [](PoseGateConfig& c) { c.max_speed_mps = std::numeric_limits<double>::infinity(); },
           [](PoseGateConfig& c) { c.max_yaw_rate_radps = 0; }}) {
    PoseGateConfig m;
    mutate(m);
    EXPECT_EQ(m.Validate().code(), absl::StatusCode::kInvalidArgument);
  }
}

}  // namespace
}  // namespace shipctl::control
