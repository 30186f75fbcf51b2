// One bad GNSS fix must never disable a session. For every controller x
// observer, a closed loop (an RK4 plant on a straight path) is hit by a
// single glitch of 5 m, 20 m, 1 km and 1e155 m, 1 ms, 20 ms, 100 ms or 0.5 s
// after the previous sample; afterwards every ordinary step must succeed and,
// from 10 s after the glitch on, the tracking error must be back to that of
// an untouched twin run. Also: a persistent shift re-initialises the
// estimates (and says so), and a snapshot taken right after a glitch
// restores and continues like the original.
#include <fstream>
#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/discretization.h"
#include "config/config_convert.h"
#include "session/session.h"

namespace shipctl {
namespace {

using control::Vector2d;
using control::Vector3d;
using control::Vector6d;

constexpr double kTa = 0.5;
constexpr double kSpeed = 4.0;
constexpr double kGlitchAfterS = 60.0;  // the sample after which the glitch comes
constexpr double kRecoverS = 10.0;      // tracking must be back this long after it
constexpr double kEndS = 100.0;

struct Combo {
  std::string name;
  v1::ControllerKind kind;
  v1::LinearizationMode linearization;
  v1::ObserverKind observer;
};

std::vector<Combo> Combos() {
  return {
      {"ltv_direct", v1::CONTROLLER_KIND_MPC, v1::LINEARIZATION_MODE_LTV, v1::OBSERVER_KIND_DIRECT},
      {"ltv_ekf", v1::CONTROLLER_KIND_MPC, v1::LINEARIZATION_MODE_LTV, v1::OBSERVER_KIND_EKF},
      {"paper_direct", v1::CONTROLLER_KIND_MPC, v1::LINEARIZATION_MODE_PAPER,
       v1::OBSERVER_KIND_DIRECT},
      {"paper_ekf", v1::CONTROLLER_KIND_MPC, v1::LINEARIZATION_MODE_PAPER, v1::OBSERVER_KIND_EKF},
      {"los_pid_direct", v1::CONTROLLER_KIND_LOS_PID, v1::LINEARIZATION_MODE_UNSPECIFIED,
       v1::OBSERVER_KIND_DIRECT},
      {"los_pid_ekf", v1::CONTROLLER_KIND_LOS_PID, v1::LINEARIZATION_MODE_UNSPECIFIED,
       v1::OBSERVER_KIND_EKF},
  };
}

// Default configuration but for the controller kind and observer: what a
// user who picks them gets.
v1::CreateSessionRequest Request(const Combo& c) {
  v1::CreateSessionRequest r;
  v1::PathSpec* p = r.mutable_path();
  p->set_start_time_s(0);
  v1::LineSegment* l = p->add_segments()->mutable_line();
  l->set_length_m(2000);
  l->set_speed_mps(kSpeed);
  r.mutable_config()->set_kind(c.kind);
  r.mutable_config()->mutable_mpc()->set_linearization(c.linearization);
  r.mutable_config()->set_observer(c.observer);
  return r;
}

// The closed loop: an exact plant (the controller's nominal model) starting
// on the path at rest; poses are measured exactly.
class Loop {
 public:
  explicit Loop(std::unique_ptr<Session> s) : s_(std::move(s)) { x_.setZero(); }

  // One step at time t with the measured pose `pose`, then the plant runs
  // to `t_next` with the applied input. Returns the step's status.
  absl::Status StepAt(double t, const Vector3d& pose, double t_next) {
    v1::StepRequest r;
    r.set_seq(seq_);
    r.set_t_s(t);
    r.mutable_pose()->set_x_m(pose[0]);
    r.mutable_pose()->set_y_m(pose[1]);
    r.mutable_pose()->set_psi_rad(control::WrapToPi(pose[2]));
    absl::StatusOr<v1::StepReply> reply = s_->Step(r);
    if (!reply.ok()) return reply.status();
    ++seq_;
    last_ = *reply;
    if (reply->pose_rejected()) ++rejected_;
    if (reply->estimates_reset()) ++resets_;
    const Vector2d tau = ToVector(reply->applied());
    const double dt = t_next - t;
    const int substeps = std::max(1, static_cast<int>(std::ceil(dt / 0.05)));
    x_ = control::Rk4Step(control::ShipParams{}, x_, tau, Vector2d::Zero(), Vector2d::Zero(), dt,
                          substeps);
    return absl::OkStatus();
  }
  absl::Status Step(double t, double t_next) { return StepAt(t, x_.head<3>(), t_next); }

  // Distance from the reference position at time t (the path is the x axis).
  double Error(double t) const { return std::hypot(x_[0] - kSpeed * t, x_[1]); }

  Session& session() { return *s_; }
  void Replace(std::unique_ptr<Session> s) { s_ = std::move(s); }
  const Vector6d& x() const { return x_; }
  const v1::StepReply& last() const { return last_; }
  int rejected() const { return rejected_; }
  int resets() const { return resets_; }

 private:
  std::unique_ptr<Session> s_;
  Vector6d x_;
  uint64_t seq_ = 1;
  v1::StepReply last_;
  int rejected_ = 0;
  int resets_ = 0;
};

std::unique_ptr<Session> Make(const v1::CreateSessionRequest& r) {
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(r);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? std::move(*s) : nullptr;
}

// Errors at the regular samples from kGlitchAfterS + kRecoverS to kEndS.
struct Trace {
  std::vector<double> errors;
  double max_before = 0;  // over [30 s, kGlitchAfterS]
};

// Runs the loop to kEndS on the regular grid; when `glitch` > 0, one extra
// sample `offset` after the sample at kGlitchAfterS carries a pose `glitch`
// metres off (north-east) instead of the truth (for offset == Ta it replaces
// the regular sample).
absl::StatusOr<Trace> RunLoop(const Combo& c, double glitch, double offset,
                              int* rejected = nullptr) {
  Loop loop(Make(Request(c)));
  Trace trace;
  const int n = static_cast<int>(std::lround(kEndS / kTa));
  for (int k = 0; k <= n; ++k) {
    const double t = k * kTa;
    if (glitch > 0 && std::abs(t - (kGlitchAfterS + kTa)) < 1e-9 && offset == kTa) {
      Vector3d bad = loop.x().head<3>();
      bad[0] += glitch / std::sqrt(2.0);
      bad[1] += glitch / std::sqrt(2.0);
      if (absl::Status s = loop.StepAt(t, bad, t + kTa); !s.ok()) return s;
      continue;
    }
    const bool glitch_follows = glitch > 0 && std::abs(t - kGlitchAfterS) < 1e-9 && offset < kTa;
    if (absl::Status s = loop.Step(t, glitch_follows ? t + offset : t + kTa); !s.ok()) {
      return absl::Status(s.code(),
                          "at t = " + std::to_string(t) + ": " + std::string(s.message()));
    }
    if (glitch_follows) {
      Vector3d bad = loop.x().head<3>();
      bad[0] += glitch / std::sqrt(2.0);
      bad[1] += glitch / std::sqrt(2.0);
      if (absl::Status s = loop.StepAt(t + offset, bad, t + kTa); !s.ok()) return s;
    }
    if (t >= 30 && t <= kGlitchAfterS)
      trace.max_before = std::max(trace.max_before, loop.Error(t + kTa));
    if (t + kTa >= kGlitchAfterS + kRecoverS) trace.errors.push_back(loop.Error(t + kTa));
  }
  if (rejected != nullptr) *rejected = loop.rejected();
  return trace;
}

class OutlierRecoveryTest : public ::testing::TestWithParam<Combo> {};

TEST_P(OutlierRecoveryTest, OneGlitchNeverDisablesTheSessionAndTrackingReturns) {
  const Combo& c = GetParam();
  absl::StatusOr<Trace> twin = RunLoop(c, 0, 0);
  ASSERT_TRUE(twin.ok()) << c.name << ": the untouched run failed: " << twin.status();
  for (double glitch : {5.0, 20.0, 1e3, 1e155}) {
    for (double offset : {0.001, 0.02, 0.1, 0.5}) {
      const std::string what =
          c.name + ", " + std::to_string(glitch) + " m glitch " + std::to_string(offset) + " s";
      int rejected = 0;
      absl::StatusOr<Trace> hit = RunLoop(c, glitch, offset, &rejected);
      ASSERT_TRUE(hit.ok()) << what << ": " << hit.status();
      ASSERT_EQ(hit->errors.size(), twin->errors.size());
      // Back to the twin's tracking: from 10 s after the glitch on, the
      // error's RMS and maximum as the twin's, to 0.25 m or 25 % (the paper's
      // frozen model runs in a limit cycle, whose phase a glitch may shift).
      double rms_hit = 0, rms_twin = 0, max_hit = 0, max_twin = 0;
      for (size_t i = 0; i < hit->errors.size(); ++i) {
        rms_hit += hit->errors[i] * hit->errors[i];
        rms_twin += twin->errors[i] * twin->errors[i];
        max_hit = std::max(max_hit, hit->errors[i]);
        max_twin = std::max(max_twin, twin->errors[i]);
      }
      rms_hit = std::sqrt(rms_hit / hit->errors.size());
      rms_twin = std::sqrt(rms_twin / twin->errors.size());
      EXPECT_LE(rms_hit, std::max(rms_twin + 0.25, 1.25 * rms_twin)) << what;
      EXPECT_LE(max_hit, std::max(max_twin + 0.25, 1.25 * max_twin)) << what;
      // Every glitch of 5 m or more is seen for what it is.
      EXPECT_GE(rejected, 1) << what;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllControllersAndObservers, OutlierRecoveryTest,
                         ::testing::ValuesIn(Combos()),
                         [](const ::testing::TestParamInfo<Combo>& i) { return i.param.name; });

// A receiver whose fixes jump 1 km for good (a new datum): the fixes are
// rejected at first, then, once they have agreed with each other for the
// gate's reinitialize_after_s, the session restarts its estimates there and
// says so; every step succeeds throughout.
TEST(OutlierRecoveryTest, APersistentShiftReinitialisesTheEstimatesAndSaysSo) {
  for (const Combo& c : Combos()) {
    Loop loop(Make(Request(c)));
    const Vector3d shift(1000, 0, 0);
    int rejected_in_shift = 0, first_reset_k = -1;
    for (int k = 0; k <= 200; ++k) {
      const double t = k * kTa;
      Vector3d pose = loop.x().head<3>();
      if (t >= 60) pose += shift;
      ASSERT_TRUE(loop.StepAt(t, pose, t + kTa).ok()) << c.name << " at t = " << t;
      if (t >= 60 && loop.last().pose_rejected()) ++rejected_in_shift;
      if (t >= 60 && loop.last().estimates_reset() && first_reset_k < 0) first_reset_k = k;
    }
    EXPECT_GE(rejected_in_shift, 5) << c.name;
    ASSERT_GE(first_reset_k, 0) << c.name << ": never re-initialised";
    // Once no fix has been accepted for 5 s (the last at 59.5 s), not before.
    EXPECT_GE(first_reset_k * kTa, 64.5) << c.name;
    EXPECT_LE(first_reset_k * kTa, 65.5) << c.name;
    // The estimate follows the shifted fixes now.
    EXPECT_NEAR(loop.last().nu_hat().u_mps(), loop.x()[3], 1.0) << c.name;
  }
}

// Random outliers in bursts never re-initialise the estimates (they do not
// agree with each other) and are all rejected.
TEST(OutlierRecoveryTest, RandomOutliersAreRejectedWithoutAReset) {
  const Combo c = Combos()[0];
  Loop loop(Make(Request(c)));
  int outliers = 0;
  for (int k = 0; k <= 240; ++k) {
    const double t = k * kTa;
    Vector3d pose = loop.x().head<3>();
    // 12 consecutive outliers of 20-50 m in a rotating direction from t = 60 s.
    const bool outlier = k >= 120 && k < 132;
    if (outlier) {
      const double a = 2.1 * k, m = 20.0 + 2.5 * (k - 120);
      pose[0] += m * std::cos(a);
      pose[1] += m * std::sin(a);
      ++outliers;
    }
    ASSERT_TRUE(loop.StepAt(t, pose, t + kTa).ok()) << t;
    EXPECT_EQ(loop.last().pose_rejected(), outlier) << t;
    EXPECT_FALSE(loop.last().estimates_reset()) << t;
  }
  EXPECT_EQ(loop.rejected(), outliers);
  EXPECT_LT(loop.Error(240 * kTa + kTa), 0.5);
}

// A snapshot right after a rejected glitch restores and continues exactly.
TEST(OutlierRecoveryTest, ASnapshotAfterAGlitchContinuesExactly) {
  for (const Combo& c : Combos()) {
    Loop a(Make(Request(c)));
    Loop b(Make(Request(c)));
    for (int k = 0; k <= 120; ++k) {
      const double t = k * kTa;
      ASSERT_TRUE(a.Step(t, t + kTa).ok());
      ASSERT_TRUE(b.Step(t, t + kTa).ok());
    }
    Vector3d bad = a.x().head<3>() + Vector3d(30, 0, 0);
    ASSERT_TRUE(a.StepAt(60.02, bad, 60.5).ok());
    ASSERT_TRUE(b.StepAt(60.02, bad, 60.5).ok());
    EXPECT_TRUE(a.last().pose_rejected()) << c.name;
    absl::StatusOr<std::unique_ptr<Session>> restored = Session::Restore(b.session().Snapshot());
    ASSERT_TRUE(restored.ok()) << restored.status();
    b.Replace(*std::move(restored));
    for (int k = 121; k <= 160; ++k) {
      const double t = k * kTa;
      ASSERT_TRUE(a.Step(t, t + kTa).ok());
      ASSERT_TRUE(b.Step(t, t + kTa).ok());
      EXPECT_EQ(a.last().applied().surge_n(), b.last().applied().surge_n()) << c.name << " " << t;
      EXPECT_EQ(a.last().applied().yaw_nm(), b.last().applied().yaw_nm()) << c.name << " " << t;
    }
  }
}

// A snapshot of the format before the pose gate (its state absent) still
// restores, and continues like one of the format after it. Both are made
// from the checked-in format-2 snapshot (tests/data), whose next reply
// snapshot_state_test checks against the original session's.
TEST(OutlierRecoveryTest, ASnapshotWithoutGateStateStillRestores) {
  const std::string base = std::string(SHIPCTL_SOURCE_DIR) + "/tests/data/snapshot_v2_ltv_direct";
  v1::SessionSnapshot v2;
  v1::StepRequest r;
  {
    std::ifstream f(base + ".pb", std::ios::binary);
    ASSERT_TRUE(v2.ParseFromIstream(&f));
    std::ifstream g(base + ".next_request.pb", std::ios::binary);
    ASSERT_TRUE(r.ParseFromIstream(&g));
  }
  ASSERT_EQ(v2.format_version(), Session::kSnapshotFormatVersionPositional);
  v1::SessionSnapshot old = v2;
  std::vector<double> gate;
  control::StateWriter w(&gate);
  control::PoseGate::WriteUnknownStateAt(0, w);
  for (size_t i = 0; i < gate.size(); ++i) old.mutable_controller_state()->RemoveLast();
  old.set_format_version(Session::kSnapshotFormatVersionWithoutPoseGate);
  absl::StatusOr<std::unique_ptr<Session>> restored = Session::Restore(old);
  ASSERT_TRUE(restored.ok()) << restored.status();
  absl::StatusOr<std::unique_ptr<Session>> a = Session::Restore(v2);
  ASSERT_TRUE(a.ok()) << a.status();
  // The same next reply as the format-2 session (the gate takes the fix, as
  // that one's does).
  absl::StatusOr<v1::StepReply> ra = (*a)->Step(r);
  absl::StatusOr<v1::StepReply> rb = (*restored)->Step(r);
  ASSERT_TRUE(ra.ok() && rb.ok());
  EXPECT_EQ(ra->applied().surge_n(), rb->applied().surge_n());
  EXPECT_EQ(ra->applied().yaw_nm(), rb->applied().yaw_nm());
  // Truncated further, it is a layout error as before.
  old.mutable_controller_state()->RemoveLast();
  EXPECT_EQ(Session::Restore(old).status().code(), absl::StatusCode::kInvalidArgument);
}

// The first pose of a session and the initial pose must be plausible.
TEST(OutlierRecoveryTest, AnAbsurdFirstPoseIsRefusedAndChangesNothing) {
  for (const Combo& c : Combos()) {
    Loop loop(Make(Request(c)));
    EXPECT_EQ(loop.StepAt(0, Vector3d(1e155, 0, 0), kTa).code(), absl::StatusCode::kInvalidArgument)
        << c.name;
    EXPECT_FALSE(loop.session().has_stepped());
    EXPECT_TRUE(loop.Step(0.0, kTa).ok()) << c.name;
  }
  v1::CreateSessionRequest r = Request(Combos()[0]);
  r.mutable_initial_pose()->set_x_m(2e8);
  EXPECT_EQ(Session::Create(r).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl
