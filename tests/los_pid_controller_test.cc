// The LOS + PID baseline in closed loop with an RK4 simulation of the ship.
#include "control/los_pid_controller.h"

#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/direct_observer.h"
#include "control/discretization.h"
#include "control/ekf_observer.h"
#include "control/ship_model.h"
#include "control/state_codec.h"

namespace shipctl::control {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTa = 0.5;

// Straight line through `origin` with heading psi at constant speed.
class LinePath : public Reference {
 public:
  LinePath(double psi, double speed, Vector2d origin = Vector2d::Zero())
      : psi_(psi), speed_(speed), origin_(origin) {}
  ReferenceSample Sample(double t) const override {
    ReferenceSample s;
    s.t = t;
    const Vector2d p = origin_ + speed_ * t * Vector2d(std::cos(psi_), std::sin(psi_));
    s.pose << p, psi_;
    s.speed = speed_;
    return s;
  }

 private:
  double psi_, speed_;
  Vector2d origin_;
};

// The paper's path (docs/design.md, "Scenario"): 1200 m north at 4 m/s, a full
// starboard circle of radius 200 m in 325 s, then north again.
class PaperPath : public Reference {
 public:
  ReferenceSample Sample(double t) const override {
    ReferenceSample s;
    s.t = t;
    const double w = 2 * kPi / 325.0, radius = 200;
    s.speed = 4;
    if (t < 300) {
      s.pose << 4 * std::max(t, 0.0), 0, 0;
    } else if (t < 625) {
      const double psi = (t - 300) * w;
      s.pose << 1200 + radius * std::sin(psi), 200 - radius * std::cos(psi), psi;
      s.speed = radius * w;
      s.yaw_rate = w;
      s.curvature = 1 / radius;
    } else {
      s.pose << 1200 + 4 * (t - 625), 0, 2 * kPi;
    }
    return s;
  }
};

Vector2d PaperDisturbance(double t) {
  return kInputScale * Vector2d(0.05 * std::sin(0.1 * t) - 0.01,
                                0.2 * std::sin(0.2 * t) + 0.4 * std::cos(0.3 * t));
}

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

struct Scenario {
  std::shared_ptr<const Reference> path;
  Vector6d x0 = Vector6d::Zero();
  double duration = 300;
  double metrics_from = 100;
  bool paper_disturbance = false;
  Vector2d constant_disturbance = Vector2d::Zero();
  double disturbance_until = 1e9;
  Vector2d current = Vector2d::Zero();
  double position_noise = 0;  // m
  double heading_noise = 0;   // rad
};

struct Outcome {
  double pos_rms = 0, pos_max = 0;  // against the reference pose, t >= metrics_from
  double cross_rms = 0, cross_max = 0;
  double final_cross = 0;
  double max_cross_after_150 = 0;
  bool within_bounds = true;
  bool saturated = false;
  std::vector<double> t, tau_r, cross;
};

Outcome RunClosedLoop(LosPidController& c, const Scenario& s, const InputBounds& bounds = {}) {
  const ShipParams p;
  std::mt19937 rng(11);
  std::normal_distribution<double> n01;
  Vector6d x = s.x0;
  Outcome o;
  int n = 0;
  StepResult r;
  for (int k = 0; k * kTa <= s.duration; ++k) {
    const double t = k * kTa;
    StepInput in;
    in.t = t;
    in.pose << x[kX] + s.position_noise * n01(rng), x[kY] + s.position_noise * n01(rng),
        WrapToPi(x[kPsi] + s.heading_noise * n01(rng));
    const absl::Status st = c.Step(in, &r);
    EXPECT_TRUE(st.ok()) << st;
    if (!st.ok()) return o;
    if (!bounds.Contains(r.applied)) o.within_bounds = false;
    if (!bounds.Contains(r.applied, -1.0)) o.saturated = true;
    const ReferenceSample ref = s.path->Sample(t);
    const Vector2d e = x.head<2>() - ref.pose.head<2>();
    const double cross = -std::sin(ref.pose[2]) * e[0] + std::cos(ref.pose[2]) * e[1];
    o.t.push_back(t);
    o.tau_r.push_back(r.applied[1]);
    o.cross.push_back(cross);
    if (t >= s.metrics_from) {
      o.pos_rms += e.squaredNorm();
      o.pos_max = std::max(o.pos_max, e.norm());
      o.cross_rms += cross * cross;
      o.cross_max = std::max(o.cross_max, std::abs(cross));
      ++n;
    }
    if (t >= 150) o.max_cross_after_150 = std::max(o.max_cross_after_150, std::abs(cross));
    o.final_cross = cross;
    Vector2d d = s.paper_disturbance ? PaperDisturbance(t) : Vector2d::Zero();
    if (t < s.disturbance_until) d += s.constant_disturbance;
    x = Simulate(p, x, r.applied, d, s.current, kTa);
  }
  o.pos_rms = std::sqrt(o.pos_rms / n);
  o.cross_rms = std::sqrt(o.cross_rms / n);
  return o;
}

std::unique_ptr<LosPidController> Make(const LosPidConfig& c, std::shared_ptr<const Reference> path,
                                       std::unique_ptr<StateObserver> observer = nullptr) {
  if (observer == nullptr) observer = std::make_unique<DirectObserver>();
  auto ctl = LosPidController::Create(c, std::move(observer), std::move(path));
  EXPECT_TRUE(ctl.ok()) << ctl.status();
  return *std::move(ctl);
}

Scenario OffsetOnLine(double y0) {
  Scenario s;
  s.path = std::make_shared<LinePath>(0.0, 4.0);
  s.x0[kY] = y0;  // at rest, 10 m to starboard of a line heading north
  return s;
}

TEST(LosPidControllerTest, ConvergesFromTenMetresOffALine) {
  const Scenario s = OffsetOnLine(10.0);
  auto c = Make(LosPidConfig{}, s.path);
  const Outcome o = RunClosedLoop(*c, s);
  // Measured: 0.94 m at 20 s, 0.21 m at 100 s, at most 0.062 m after 150 s,
  // 0.003 m at 300 s.
  EXPECT_LT(o.max_cross_after_150, 1.0);
  EXPECT_LT(std::abs(o.final_cross), 0.05);
  EXPECT_TRUE(o.within_bounds);
}

TEST(LosPidControllerTest, TracksThePaperPathWithItsDisturbances) {
  Scenario s;
  s.path = std::make_shared<PaperPath>();
  s.x0[kY] = 10;
  s.duration = 800;
  s.paper_disturbance = true;
  auto c = Make(LosPidConfig{}, s.path);
  const Outcome o = RunClosedLoop(*c, s);
  // Measured (direct observer, exact poses, t >= 100 s): position error RMS
  // 0.128 m, max 0.39 m (cross-track 0.117 / 0.39 m).
  EXPECT_LT(o.pos_rms, 0.2);
  EXPECT_LT(o.pos_max, 0.6);
  EXPECT_TRUE(o.within_bounds);
}

TEST(LosPidControllerTest, SignConventions) {
  struct Case {
    double path_psi;
    Vector3d pose;
    double cross_sign;  // expected sign of the cross-track error
  };
  // NED: x north, y east; heading from north, clockwise.
  const Case cases[] = {
      {0.0, Vector3d(0, 10, 0), +1},             // east of a northbound path: starboard
      {0.0, Vector3d(0, -10, 0), -1},            // west of it: port
      {kPi / 2, Vector3d(10, 0, kPi / 2), -1},   // north of an eastbound path: port
      {kPi / 2, Vector3d(-10, 0, kPi / 2), +1},  // south of it: starboard
  };
  for (const Case& k : cases) {
    SCOPED_TRACE(k.pose.transpose());
    auto c = Make(LosPidConfig{}, std::make_shared<LinePath>(k.path_psi, 4.0));
    StepInput in;
    in.pose = k.pose;
    StepResult r;
    ASSERT_TRUE(c->Step(in, &r).ok());
    const LosPidController::Guidance& g = c->guidance();
    EXPECT_NEAR(g.cross_track_error, 10 * k.cross_sign, 1e-9);
    EXPECT_NEAR(g.along_track_error, 0, 1e-9);
    // Steer back towards the path: to port (psi decreasing, negative yaw
    // moment) when to starboard of it, and the other way round.
    EXPECT_LT(k.cross_sign * (g.desired_heading - k.path_psi), 0);
    EXPECT_NEAR(std::abs(g.desired_heading - k.path_psi), std::atan(10.0 / 40.0), 1e-9);
    EXPECT_LT(k.cross_sign * r.applied[1], 0);
  }
  // Ahead of the reference: slow down; behind: speed up.
  for (double along : {20.0, -20.0}) {
    auto c = Make(LosPidConfig{}, std::make_shared<LinePath>(0.0, 4.0));
    StepInput in;
    in.pose << along, 0, 0;
    StepResult r;
    ASSERT_TRUE(c->Step(in, &r).ok());
    EXPECT_NEAR(c->guidance().along_track_error, along, 1e-9);
    EXPECT_LT(along * (c->guidance().desired_speed - 4.0), 0);
  }
}

TEST(LosPidControllerTest, OutputsStayWithinBounds) {
  // Far off, pointing the wrong way, with tight bounds and a large disturbance.
  Scenario s;
  s.path = std::make_shared<PaperPath>();
  s.x0 << -50, 80, kPi, 0, 0, 0;
  s.duration = 400;
  s.paper_disturbance = true;
  LosPidConfig cfg;
  cfg.bounds.min = Vector2d(-0.5e5, -1e5);
  cfg.bounds.max = Vector2d(1.5e5, 0.8e5);
  auto c = Make(cfg, s.path);
  const Outcome o = RunClosedLoop(*c, s, cfg.bounds);
  EXPECT_TRUE(o.within_bounds);
  EXPECT_TRUE(o.saturated);  // the bounds were reached, so the clip mattered
}

TEST(LosPidControllerTest, IntegralCancelsADisturbanceAndDoesNotWindUp) {
  const ShipParams p;
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  auto c = Make(LosPidConfig{}, path);
  Vector6d x = Vector6d::Zero();
  x[kU] = 4.0;
  StepResult r;
  double integral_at_saturation = NAN;
  int saturated_steps = 0;
  for (int k = 0; k * kTa <= 700; ++k) {
    const double t = k * kTa;
    StepInput in;
    in.t = t;
    in.pose = x.head<3>();
    ASSERT_TRUE(c->Step(in, &r).ok());
    const double integral = c->guidance().heading_integral;
    if (t == 200) {
      // A yaw moment within reach (1e5 N m) is cancelled by the integral.
      EXPECT_NEAR(integral, -1e5, 2e3);
      EXPECT_LT(std::abs(c->guidance().cross_track_error), 0.05);
    }
    if (t > 200 && t < 260) {
      // One beyond reach (4e5 > 3e5 N m): the output saturates and the
      // integral stays where it was when the saturation began.
      if (r.applied[1] <= -3e5 + 1) {
        if (std::isnan(integral_at_saturation)) integral_at_saturation = integral;
        EXPECT_GE(integral, integral_at_saturation - 1e-6) << t;
        ++saturated_steps;
      }
    }
    const Vector2d d(0, t < 200 ? 1e5 : (t < 260 ? 4e5 : 0.0));
    x = Simulate(p, x, r.applied, d, Vector2d::Zero(), kTa);
  }
  EXPECT_GT(saturated_steps, 100);
  EXPECT_GE(c->guidance().heading_integral, -3e5);            // capped to the bound range anyway
  EXPECT_LT(std::abs(c->guidance().cross_track_error), 0.5);  // recovered (from ~160 m off)
}

TEST(LosPidControllerTest, StepResultFields) {
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  auto c = Make(LosPidConfig{}, path);
  StepResult r;
  r.predicted.resize(3);
  StepInput in;
  in.pose << 1, 2, 0.1;
  in.want_prediction = true;
  ASSERT_TRUE(c->Step(in, &r).ok());
  in.t = 0.5;
  in.pose << 2, 2, 0.1;
  ASSERT_TRUE(c->Step(in, &r).ok());
  EXPECT_EQ(r.applied, r.mpc_control);
  EXPECT_EQ(r.d_hat, Vector2d::Zero());
  EXPECT_EQ(r.current_hat, Vector2d::Zero());
  EXPECT_EQ(r.solver_status, QpStatus::kNotRun);
  EXPECT_EQ(r.solver_iterations, 0);
  EXPECT_FALSE(r.fallback);
  EXPECT_TRUE(r.predicted.empty());
  EXPECT_GE(r.compute_time_us, 0);
  EXPECT_EQ(r.eta_hat, c->observer().estimate().state.head<3>());
  EXPECT_EQ(r.nu_hat, c->observer().estimate().state.tail<3>());
  // Moved 1 m in 0.5 s: backward Euler with T = 0.1 s from rest gives 1 / 0.6.
  EXPECT_NEAR(r.nu_hat[0], 1.0 / 0.6, 0.02);
  EXPECT_EQ(r.reference, path->Sample(0.5).pose);
}

TEST(LosPidControllerTest, RejectsInvalidInputWithoutChangingState) {
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  auto a = Make(LosPidConfig{}, path);
  auto b = Make(LosPidConfig{}, path);  // twin that sees only the good steps
  StepResult ra, rb;
  StepInput in;
  in.pose << 0, 5, 0;

  StepInput first_missing = in;
  first_missing.pose_valid = false;
  EXPECT_EQ(a->Step(first_missing, &ra).code(), absl::StatusCode::kFailedPrecondition);

  ASSERT_TRUE(a->Step(in, &ra).ok());
  ASSERT_TRUE(b->Step(in, &rb).ok());

  StepInput bad = in;
  bad.t = 0.0;  // not increasing
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  bad.t = -1.0;
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  bad.t = 0.5;
  bad.pose[0] = std::nan("");
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  bad.pose[0] = 0;
  bad.t = INFINITY;
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  bad.t = 0.5;
  const std::vector<Vector3d> empty;
  bad.preview = &empty;
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  const std::vector<Vector3d> nan_preview = {Vector3d(2, 0, 0), Vector3d(4, 0, std::nan(""))};
  bad.preview = &nan_preview;
  EXPECT_EQ(a->Step(bad, &ra).code(), absl::StatusCode::kInvalidArgument);
  bad.preview = nullptr;
  EXPECT_EQ(a->Step(bad, nullptr).code(), absl::StatusCode::kInvalidArgument);

  // Same next step on both: identical results.
  in.t = 0.5;
  in.pose << 2, 5, 0;
  ASSERT_TRUE(a->Step(in, &ra).ok());
  ASSERT_TRUE(b->Step(in, &rb).ok());
  EXPECT_EQ(ra.applied, rb.applied);
  EXPECT_EQ(ra.nu_hat, rb.nu_hat);

  // No reference at all.
  auto c = Make(LosPidConfig{}, nullptr);
  EXPECT_EQ(c->Step(in, &ra).code(), absl::StatusCode::kInvalidArgument);
  const std::vector<Vector3d> one = {Vector3d(2, 0, 0)};
  in.preview = &one;  // one pose is not enough to know speed and turn rate
  EXPECT_EQ(c->Step(in, &ra).code(), absl::StatusCode::kInvalidArgument);

  // Reset fixes the start: a step at t0 itself is then not increasing.
  a->Reset(10.0, Vector3d(0, 0, 0));
  in.t = 10.0;
  in.preview = nullptr;
  EXPECT_EQ(a->Step(in, &ra).code(), absl::StatusCode::kInvalidArgument);
  in.t = 10.5;
  EXPECT_TRUE(a->Step(in, &ra).ok());
}

TEST(LosPidControllerTest, CreateValidates) {
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  EXPECT_FALSE(LosPidController::Create(LosPidConfig{}, nullptr, path).ok());
  LosPidConfig c;
  c.lookahead_m = 0;
  EXPECT_FALSE(LosPidController::Create(c, std::make_unique<DirectObserver>(), path).ok());
  c = LosPidConfig{};
  c.heading_kp = -1;
  EXPECT_FALSE(LosPidController::Create(c, std::make_unique<DirectObserver>(), path).ok());
  c = LosPidConfig{};
  c.bounds.min[0] = c.bounds.max[0];
  EXPECT_FALSE(LosPidController::Create(c, std::make_unique<DirectObserver>(), path).ok());
  auto ctl = Make(LosPidConfig{}, path);
  c = LosPidConfig{};
  c.surge_ki = std::nan("");
  EXPECT_FALSE(ctl->SetConfig(c).ok());
  EXPECT_EQ(ctl->config().surge_ki, LosPidConfig{}.surge_ki);
}

TEST(LosPidControllerTest, PreviewGivesTheSameControlAsTheReference) {
  // The reference at t is recovered from preview[0] (at t + Ta) by going
  // back along the arc; on the paper path this matches the Reference object.
  auto path = std::make_shared<PaperPath>();
  auto with_ref = Make(LosPidConfig{}, path);
  auto with_preview = Make(LosPidConfig{}, nullptr);
  const ShipParams p;
  Vector6d x = Vector6d::Zero();
  x[kY] = 10;
  std::vector<Vector3d> preview(20);
  double max_ref_diff = 0, max_tau_diff = 0;
  for (int k = 0; k * kTa <= 800; ++k) {
    const double t = k * kTa;
    for (int i = 0; i < 20; ++i) preview[i] = path->Sample(t + (i + 1) * kTa).pose;
    StepInput in;
    in.t = t;
    in.pose = x.head<3>();
    StepResult r1, r2;
    ASSERT_TRUE(with_ref->Step(in, &r1).ok());
    in.preview = &preview;
    ASSERT_TRUE(with_preview->Step(in, &r2).ok());
    // Away from the two curvature jumps, where the difference quotients of
    // the preview straddle the jump.
    const bool near_jump = std::abs(t - 300) < 6 || std::abs(t - 625) < 6;
    if (!near_jump) {
      max_ref_diff = std::max(max_ref_diff, (r1.reference - r2.reference).norm());
      max_tau_diff = std::max(
          max_tau_diff,
          ((r1.applied - r2.applied).array() / Vector2d(2e5, 3e5).array()).abs().maxCoeff());
    }
    x = Simulate(p, x, r1.applied, Vector2d::Zero(), Vector2d::Zero(), kTa);
  }
  EXPECT_LT(max_ref_diff, 1e-3);  // m (and rad)
  EXPECT_LT(max_tau_diff, 0.02);  // of the bound
}

TEST(LosPidControllerTest, CompensatesAnEstimatedCurrent) {
  // A 0.5 m/s current abeam (east) of a northbound line; the EKF estimates
  // it, the controller crabs into it.
  Scenario s = OffsetOnLine(0.0);
  s.x0[kU] = 4.0;
  s.duration = 400;
  s.metrics_from = 200;
  s.current = Vector2d(0, 0.5);
  auto with = Make(LosPidConfig{}, s.path, std::make_unique<EkfObserver>());
  const Outcome o_with = RunClosedLoop(*with, s);
  EXPECT_TRUE(with->observer().estimate().has_current);
  EXPECT_NEAR(with->observer().estimate().current[1], 0.5, 0.03);
  LosPidConfig no_comp;
  no_comp.compensate_current = false;
  auto without = Make(no_comp, s.path, std::make_unique<EkfObserver>());
  const Outcome o_without = RunClosedLoop(*without, s);
  // Measured: 0.005 m RMS with the compensation (current estimated as
  // (0.07, 0.49) m/s: the along-track part is not observable on a straight
  // line), a 5.0 m offset without.
  EXPECT_LT(o_with.cross_rms, 0.2);
  EXPECT_GT(o_without.cross_rms, 2.0);
}

TEST(LosPidControllerTest, IntegralLosRemovesTheCurrentOffset) {
  // The direct observer cannot tell a current; integral LOS removes the offset.
  Scenario s = OffsetOnLine(0.0);
  s.x0[kU] = 4.0;
  s.duration = 500;
  s.current = Vector2d(0, 0.5);
  auto classic = Make(LosPidConfig{}, s.path);
  const Outcome o_classic = RunClosedLoop(*classic, s);
  LosPidConfig ilos;
  ilos.cross_track_integral_gain = 1.0;
  auto integral = Make(ilos, s.path);
  const Outcome o_integral = RunClosedLoop(*integral, s);
  // Classic LOS settles where atan(e / lookahead) is the crab angle.
  EXPECT_NEAR(o_classic.final_cross, 40 * std::tan(std::asin(0.5 / 4.0)), 0.5);
  EXPECT_LT(std::abs(o_integral.final_cross), 0.2);
}

TEST(LosPidControllerTest, SnapshotRestoresExactly) {
  auto path = std::make_shared<PaperPath>();
  auto a = Make(LosPidConfig{}, path, std::make_unique<EkfObserver>());
  const ShipParams p;
  Vector6d x = Vector6d::Zero();
  x[kY] = 10;
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  std::unique_ptr<LosPidController> b;
  StepResult ra, rb;
  for (int k = 0; k < 400; ++k) {
    StepInput in;
    in.t = k * kTa;
    in.pose << x[kX] + n01(rng), x[kY] + n01(rng), x[kPsi];
    in.pose_valid = k % 13 != 5;
    ASSERT_TRUE(a->Step(in, &ra).ok());
    if (k == 200) {
      std::vector<double> snapshot;
      StateWriter w(&snapshot);
      a->SaveState(w);
      b = Make(LosPidConfig{}, path, std::make_unique<EkfObserver>());
      StateReader r(snapshot);
      ASSERT_TRUE(b->RestoreState(r).ok());
      ASSERT_TRUE(r.Finish().ok());
      // A truncated snapshot is refused.
      auto c = Make(LosPidConfig{}, path, std::make_unique<EkfObserver>());
      StateReader short_reader(absl::MakeConstSpan(snapshot).first(snapshot.size() - 1));
      EXPECT_FALSE(c->RestoreState(short_reader).ok());
    } else if (k > 200) {
      ASSERT_TRUE(b->Step(in, &rb).ok());
      ASSERT_EQ(ra.applied, rb.applied) << k;
      ASSERT_EQ(ra.nu_hat, rb.nu_hat) << k;
    }
    x = Simulate(p, x, ra.applied, PaperDisturbance(in.t), Vector2d::Zero(), kTa);
  }
}

std::vector<double> Save(const Controller& c) {
  std::vector<double> v;
  StateWriter w(&v);
  c.SaveState(w);
  return v;
}

TEST(LosPidControllerTest, NonFiniteEstimatesAndTimeJumpsAreRejectedUnchanged) {
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  for (bool ekf : {false, true}) {
    auto observer = [&]() -> std::unique_ptr<StateObserver> {
      if (ekf) return std::make_unique<EkfObserver>();
      return std::make_unique<DirectObserver>();
    };
    auto a = Make(LosPidConfig{}, path, observer());
    auto b = Make(LosPidConfig{}, path, observer());  // twin that sees only the good steps
    StepResult ra, rb;
    StepInput in;
    in.pose << 0, 5, 0;
    for (int k = 0; k < 10; ++k) {
      in.t = 0.5 * k;
      in.pose[0] = 2.0 * in.t;
      ASSERT_TRUE(a->Step(in, &ra).ok());
      ASSERT_TRUE(b->Step(in, &rb).ok());
    }
    StepInput bad = in;
    bad.t += 0.5;
    // Finite, but its difference quotient would overflow: the pose gate
    // never uses it (the step dead-reckons, like a missing sample).
    bad.pose[0] = 1.7e308;
    const absl::Status s = a->Step(bad, &ra);
    ASSERT_TRUE(s.ok()) << s;
    EXPECT_TRUE(ra.pose_rejected);
    EXPECT_TRUE(ra.applied.allFinite());
    ASSERT_TRUE(b->Step(bad, &rb).ok());  // the twin takes it too
    EXPECT_EQ(ra.applied, rb.applied);
    const std::vector<double> after = Save(*a);
    // Time jumps the EKF cannot integrate over (1e300 was UB). The direct
    // observer integrates nothing, so it has no such limit.
    for (double t : {1e300, bad.t + 1e6, bad.t + kMaxIntegrationSpanS + 1}) {
      if (!ekf) break;
      StepInput jump = in;
      jump.t = t;
      EXPECT_EQ(a->Step(jump, &ra).code(), absl::StatusCode::kInvalidArgument) << t;
      EXPECT_EQ(Save(*a), after) << t;
    }
    for (int k = 0; k < 3; ++k) {
      in.t = bad.t + 0.5 * (k + 1);
      in.pose[0] = 2.0 * in.t;
      ASSERT_TRUE(a->Step(in, &ra).ok());
      ASSERT_TRUE(b->Step(in, &rb).ok());
      EXPECT_EQ(ra.applied, rb.applied) << k;
    }
  }
}

TEST(LosPidControllerTest, RestoreRejectsBadStateUnchanged) {
  auto path = std::make_shared<LinePath>(0.0, 4.0);
  auto a = Make(LosPidConfig{}, path, std::make_unique<EkfObserver>());
  StepResult ra;
  StepInput in;
  in.pose << 0, 5, 0;
  for (int k = 0; k < 5; ++k) {
    in.t = 0.5 * k;
    ASSERT_TRUE(a->Step(in, &ra).ok());
  }
  const std::vector<double> good = Save(*a);
  // Layout: started, t, applied (2), heading, surge, cross-track integrals,
  // 4 guidance values, then the EKF (initialized, t, ...).
  auto rejected = [&](size_t i, double v, const char* what) {
    std::vector<double> bad = good;
    bad[i] = v;
    auto b = Make(LosPidConfig{}, path, std::make_unique<EkfObserver>());
    StepResult rb;
    ASSERT_TRUE(b->Step(in, &rb).ok());
    const std::vector<double> before = Save(*b);
    StateReader r(bad);
    EXPECT_EQ(b->RestoreState(r).code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_EQ(Save(*b), before) << what;
  };
  rejected(2, std::nan(""), "NaN applied");
  rejected(1, INFINITY, "infinite time");
  rejected(4, 1e300, "integral outside the bounds");
  rejected(0, 2.0, "flag not 0/1");
  rejected(12, good[1] + 1e300, "EKF time far from the last step's");
  rejected(12, std::nan(""), "NaN EKF time");
}

}  // namespace
}  // namespace shipctl::control
