// The MPC controller (Figure 3, steps 3-7) in closed loop with an internal
// RK4 plant: convergence, input bounds, the compensation relation, rejected
// inputs that change nothing, solver fallback, tuning validation, the
// prediction output, the GA solver, and no heap allocation after the first
// step.
#include "control/mpc_controller.h"
#include "control/ship_model.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <memory>
#include <numbers>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/delay_compensated_estimator.h"
#include "control/direct_observer.h"
#include "control/discretization.h"
#include "control/disturbance_estimator.h"
#include "control/path.h"
#include "tests/testing/allocation_counter.h"

namespace shipctl::control {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Options {
  LinearizationMode mode = LinearizationMode::kLtv;
  SolverKind solver = SolverKind::kQp;
  int horizon = 20;
  int control_horizon = 20;
  Vector2d rate_max = Vector2d::Zero();
  int qp_max_iterations = 200;
  bool with_reference = true;
  bool drift_angle_reference = false;
  std::shared_ptr<const Reference> reference;  // null: StraightLine()
};

MpcConfig MakeConfig(const Options& o) {
  MpcConfig c;
  c.prediction.mode = o.mode;
  c.prediction.horizon = o.horizon;
  c.prediction.control_horizon = o.control_horizon;
  c.tuning.rate_max = o.rate_max;
  c.solver = o.solver;
  c.qp.max_iterations = o.qp_max_iterations;
  c.drift_angle_reference = o.drift_angle_reference;
  return c;
}

// A straight line along +x (north) at 4 m/s from the origin at t = 0.
std::shared_ptr<const Reference> StraightLine() {
  auto p = SegmentPath::Create(Vector3d::Zero(), 0.0, {LineSegmentSpec{5000.0, 4.0}});
  EXPECT_TRUE(p.ok()) << p.status();
  return std::shared_ptr<const Reference>(std::move(*p));
}

// As a session builds it: the direct observer with T = 0; LTV mode with the
// delay-compensated estimator, paper mode with eq. 15 Euler-discretised.
std::unique_ptr<MpcController> MakeController(const Options& o) {
  const MpcConfig config = MakeConfig(o);
  auto observer =
      std::make_unique<DirectObserver>(DirectObserverConfig{0.0, config.prediction.sample_time_s});
  std::unique_ptr<DisturbanceEstimator> estimator;
  std::unique_ptr<DelayCompensatedEstimator> delayed;
  if (o.mode == LinearizationMode::kLtv) {
    DelayCompensatedEstimatorConfig dc;
    dc.observer_time_constant_s = 0.0;
    delayed = std::make_unique<DelayCompensatedEstimator>(dc);
  } else {
    DisturbanceEstimatorConfig dc;
    dc.discretization = DisturbanceEstimatorConfig::Discretization::kEuler;
    estimator = std::make_unique<DisturbanceEstimator>(dc);
  }
  auto ctl = MpcController::Create(config, std::move(observer), std::move(estimator),
                                   !o.with_reference ? nullptr
                                   : o.reference    ? o.reference
                                                    : StraightLine(),
                                   std::move(delayed));
  EXPECT_TRUE(ctl.ok()) << ctl.status();
  return ctl.ok() ? std::move(*ctl) : nullptr;
}

// The plant: RK4 of ShipDynamics with 10 substeps per sample, the applied
// input held (ZOH), an optional constant disturbance.
class Loop {
 public:
  explicit Loop(std::unique_ptr<MpcController> ctl, const Vector2d& d = Vector2d::Zero())
      : ctl_(std::move(ctl)), d_(d) {
    x_ << 0.0, 10.0, 0.0, 0.0, 0.0, 0.0;  // at rest, 10 m off the path
  }

  StepInput Input() const {
    StepInput in;
    in.t = k_ * ta_;
    in.pose << x_[kX], x_[kY], WrapToPi(x_[kPsi]);
    return in;
  }
  absl::Status Step(StepInput in) {
    absl::Status s = ctl_->Step(in, &result_);
    if (!s.ok()) return s;
    Advance();
    return s;
  }
  // Holds result().applied over one sample.
  void Advance() {
    x_ = Rk4Step(ShipParams{}, x_, result_.applied, d_, Vector2d::Zero(), ta_, 10);
    ++k_;
  }
  absl::Status Step() { return Step(Input()); }

  MpcController& ctl() { return *ctl_; }
  const StepResult& result() const { return result_; }
  StepResult& mutable_result() { return result_; }
  const Vector6d& x() const { return x_; }
  double t() const { return k_ * ta_; }

 private:
  std::unique_ptr<MpcController> ctl_;
  Vector2d d_;
  Vector6d x_;
  StepResult result_;
  int k_ = 0;
  const double ta_ = 0.5;
};

// Everything a step returns, except the wall time.
void ExpectSameResult(const StepResult& a, const StepResult& b, const std::string& where) {
  EXPECT_EQ(a.applied, b.applied) << where;
  EXPECT_EQ(a.mpc_control, b.mpc_control) << where;
  EXPECT_EQ(a.d_hat, b.d_hat) << where;
  EXPECT_EQ(a.nu_hat, b.nu_hat) << where;
  EXPECT_EQ(a.eta_hat, b.eta_hat) << where;
  EXPECT_EQ(a.current_hat, b.current_hat) << where;
  EXPECT_EQ(a.reference, b.reference) << where;
  EXPECT_EQ(a.solver_status, b.solver_status) << where;
  EXPECT_EQ(a.solver_iterations, b.solver_iterations) << where;
  EXPECT_EQ(a.fallback, b.fallback) << where;
  ASSERT_EQ(a.predicted.size(), b.predicted.size()) << where;
  for (size_t i = 0; i < a.predicted.size(); ++i)
    EXPECT_EQ(a.predicted[i], b.predicted[i]) << where;
}

// ---------------------------------------------------------------------------

TEST(MpcControllerTest, CreateValidates) {
  const MpcConfig good = MakeConfig({});
  EXPECT_EQ(MpcController::Create(good, nullptr, nullptr, StraightLine()).status().code(),
            absl::StatusCode::kInvalidArgument);
  MpcConfig bad = good;
  bad.prediction.control_horizon = 21;
  EXPECT_EQ(MpcController::Create(bad, std::make_unique<DirectObserver>(), nullptr, StraightLine())
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  bad = good;
  bad.tuning.r[0] = 0;
  EXPECT_EQ(MpcController::Create(bad, std::make_unique<DirectObserver>(), nullptr, StraightLine())
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(
      MpcController::Create(good, std::make_unique<DirectObserver>(), nullptr, StraightLine())
          .ok());
}

TEST(MpcControllerTest, LtvClosedLoopConvergesFrom10mOffsetWithinBounds) {
  Loop loop(MakeController({}));
  const InputBounds bounds;
  double max_cross_track_late = 0;
  int fallbacks = 0;
  while (loop.t() <= 200.0) {
    const double t = loop.t();
    ASSERT_TRUE(loop.Step().ok()) << "t = " << t;
    const StepResult& r = loop.result();
    ASSERT_TRUE(r.applied.allFinite()) << t;
    EXPECT_TRUE(bounds.Contains(r.applied)) << "t = " << t << " applied " << r.applied.transpose();
    // Step 7 in ltv mode: the fresh d_hat_k is compensated, then clipped.
    EXPECT_EQ(r.applied, bounds.Clip(r.mpc_control - r.d_hat)) << t;
    fallbacks += r.fallback ? 1 : 0;
    if (t >= 150.0) max_cross_track_late = std::max(max_cross_track_late, std::abs(loop.x()[kY]));
  }
  EXPECT_EQ(fallbacks, 0);
  EXPECT_LT(max_cross_track_late, 0.1);
  // And it keeps up with the reference along the track (x_ref = 4 t).
  EXPECT_NEAR(loop.x()[kX], 4.0 * loop.t(), 1.0);
  EXPECT_NEAR(loop.x()[kU], 4.0, 0.05);
}

TEST(MpcControllerTest, LtvClosedLoopRejectsAConstantDisturbance) {
  const Vector2d d(2e4, -3e4);
  Loop loop(MakeController({}), d);
  const InputBounds bounds;
  double max_cross_track_late = 0;
  while (loop.t() <= 200.0) {
    ASSERT_TRUE(loop.Step().ok());
    EXPECT_TRUE(bounds.Contains(loop.result().applied));
    if (loop.t() > 150.0) {
      max_cross_track_late = std::max(max_cross_track_late, std::abs(loop.x()[kY]));
      EXPECT_NEAR(loop.result().d_hat[0], d[0], 0.02 * std::abs(d[0]));
      EXPECT_NEAR(loop.result().d_hat[1], d[1], 0.02 * std::abs(d[1]));
    }
  }
  EXPECT_LT(max_cross_track_late, 0.1);
}

TEST(MpcControllerTest, PaperModeCompensatesWithThePreviousEstimate) {
  // The paper applies u_k - d_hat_{k-1} (step 7 with the previous cycle's estimate).
  Options o;
  o.mode = LinearizationMode::kPaper;
  Loop loop(MakeController(o), Vector2d(1e4, 2e4));
  const InputBounds bounds;
  Vector2d d_prev = Vector2d::Zero();
  for (int k = 0; k < 200; ++k) {
    ASSERT_TRUE(loop.Step().ok()) << k;
    const StepResult& r = loop.result();
    EXPECT_TRUE(bounds.Contains(r.applied)) << k;
    EXPECT_EQ(r.applied, bounds.Clip(r.mpc_control - d_prev)) << k;
    EXPECT_EQ(r.solver_status, QpStatus::kOptimal) << k;
    d_prev = r.d_hat;
  }
  EXPECT_TRUE(loop.x().allFinite());
}

TEST(MpcControllerTest, RejectedInputsChangeNothing) {
  Loop a(MakeController({})), b(MakeController({}));
  for (int k = 0; k < 30; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  ExpectSameResult(a.result(), b.result(), "twins before");
  const StepInput good = a.Input();
  const StepResult before = a.result();

  std::vector<std::pair<std::string, StepInput>> bad;
  StepInput in = good;
  in.pose[0] = kNaN;
  bad.push_back({"NaN x", in});
  in = good;
  in.pose[2] = std::numeric_limits<double>::infinity();
  bad.push_back({"Inf psi", in});
  in = good;
  in.t = a.t() - 0.5;  // equal to the previous step's time
  bad.push_back({"time not increasing", in});
  in = good;
  in.t = a.t() - 3.0;
  bad.push_back({"time going backwards", in});
  in = good;
  in.t = kNaN;
  bad.push_back({"NaN time", in});
  const std::vector<Vector3d> short_preview(19, Vector3d::Zero());
  const std::vector<Vector3d> long_preview(21, Vector3d::Zero());
  std::vector<Vector3d> nan_preview(20, Vector3d::Zero());
  nan_preview[7][1] = kNaN;
  in = good;
  in.preview = &short_preview;
  bad.push_back({"preview of 19", in});
  in.preview = &long_preview;
  bad.push_back({"preview of 21", in});
  in.preview = &nan_preview;
  bad.push_back({"preview with NaN", in});

  for (const auto& [what, input] : bad) {
    const absl::Status s = a.ctl().Step(input, &a.mutable_result());
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << what << ": " << s;
    EXPECT_FALSE(s.message().empty()) << what;
  }
  // The output is not touched by a rejected step either.
  ExpectSameResult(a.result(), before, "result after rejected steps");

  // The next valid step equals the untouched twin's, and so do later ones.
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
    ExpectSameResult(a.result(), b.result(), "after rejected steps, step " + std::to_string(k));
    ASSERT_EQ(a.x(), b.x());
  }
}

TEST(MpcControllerTest, AFiniteButAbsurdPoseIsDeadReckonedLikeAMissingSample) {
  // A finite pose whose difference quotient overflows (a garbage GNSS fix):
  // the pose gate never uses it, so the step is answered as if the sample
  // were missing (a twin that is told so gives the same result), flagged,
  // and the session goes on as the twin does.
  Loop a(MakeController({})), b(MakeController({}));
  for (int k = 0; k < 20; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  StepInput in = a.Input();
  in.pose[0] = 1.7e308;
  ASSERT_TRUE(a.Step(in).ok());
  EXPECT_TRUE(a.result().pose_rejected);
  EXPECT_FALSE(a.result().estimates_reset);
  StepInput missing = b.Input();
  missing.pose_valid = false;
  ASSERT_TRUE(b.Step(missing).ok());
  EXPECT_FALSE(b.result().pose_rejected);
  ExpectSameResult(a.result(), b.result(), "the absurd pose against a missing one");
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
    ExpectSameResult(a.result(), b.result(), "after the absurd pose, step " + std::to_string(k));
    EXPECT_FALSE(a.result().pose_rejected);
  }
}

TEST(MpcControllerTest, FirstSampleNeedsAPoseLaterMissingSamplesAreFine) {
  Loop loop(MakeController({}));
  StepInput in = loop.Input();
  in.pose_valid = false;
  StepResult r;
  EXPECT_EQ(loop.ctl().Step(in, &r).code(), absl::StatusCode::kFailedPrecondition);
  for (int k = 0; k < 20; ++k) ASSERT_TRUE(loop.Step().ok());
  in = loop.Input();
  in.pose_valid = false;
  in.pose << kNaN, kNaN, kNaN;  // ignored when missing
  ASSERT_TRUE(loop.Step(in).ok());
  EXPECT_TRUE(loop.result().applied.allFinite());
  EXPECT_TRUE(InputBounds{}.Contains(loop.result().applied));
  for (int k = 0; k < 5; ++k) ASSERT_TRUE(loop.Step().ok());
}

TEST(MpcControllerTest, InfeasibleRateBoundsFallBackToThePreviousInputWithinBounds) {
  Options o;
  o.rate_max = Vector2d(2e4, 3e4);
  Loop loop(MakeController(o));
  for (int k = 0; k < 40; ++k) {
    ASSERT_TRUE(loop.Step().ok());
    ASSERT_FALSE(loop.result().fallback) << k;
  }
  const Vector2d u_prev = loop.result().mpc_control;
  // Bounds that exclude u_{k-1} by 50 kN in surge, and a 100 N rate bound:
  // no first increment can reach them.
  MpcTuning t = loop.ctl().config().tuning;
  t.rate_max = Vector2d(100.0, 100.0);
  t.bounds.min = Vector2d(u_prev[0] + 5e4, -3e5);
  t.bounds.max = Vector2d(u_prev[0] + 1.5e5, 3e5);
  ASSERT_TRUE(loop.ctl().SetTuning(t).ok());
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(loop.Step().ok());
    const StepResult& r = loop.result();
    EXPECT_TRUE(r.fallback) << k;
    EXPECT_NE(r.solver_status, QpStatus::kOptimal) << k;
    EXPECT_EQ(r.mpc_control, u_prev) << "the previous u is kept";
    EXPECT_TRUE(t.bounds.Contains(r.applied)) << r.applied.transpose();
    EXPECT_EQ(r.applied, t.bounds.Clip(r.mpc_control - r.d_hat));
  }
  // Back to feasible bounds: the solver takes over again.
  ASSERT_TRUE(loop.ctl().SetTuning(MpcTuning{}).ok());
  ASSERT_TRUE(loop.Step().ok());
  EXPECT_FALSE(loop.result().fallback);
  EXPECT_EQ(loop.result().solver_status, QpStatus::kOptimal);
}

TEST(MpcControllerTest, IterationLimitFallsBackWithinBounds) {
  Options o;
  o.qp_max_iterations = 1;
  Loop loop(MakeController(o));
  const InputBounds bounds;
  int fallbacks = 0;
  Vector2d u_prev = Vector2d::Zero();
  for (int k = 0; k < 60; ++k) {
    ASSERT_TRUE(loop.Step().ok()) << k;
    const StepResult& r = loop.result();
    EXPECT_TRUE(bounds.Contains(r.applied)) << k;
    if (r.fallback) {
      ++fallbacks;
      EXPECT_EQ(r.solver_status, QpStatus::kIterationLimit) << k;
      EXPECT_EQ(r.mpc_control, u_prev) << k;
    }
    u_prev = r.mpc_control;
  }
  // Starting at rest 10 m off the path saturates both inputs over the
  // horizon: one working-set change cannot reach the optimum.
  EXPECT_GT(fallbacks, 0);
}

TEST(MpcControllerTest, DefaultIterationCapSufficesForColdSolvesOfTheLargestProblems) {
  // N = Nc = 200 (the largest the server accepts), rate bounds, from rest
  // 100 m off the path: inputs saturate over most of the horizon and the
  // first (cold) solve takes ~610 working-set changes (qp_solver.h).
  Options o;
  o.horizon = 200;
  o.control_horizon = 200;
  o.rate_max = Vector2d(2e4, 3e4);
  MpcConfig config = MakeConfig(o);
  config.qp = QpSolverSettings{};  // the default cap
  auto make = [&](const MpcConfig& c) {
    auto ctl = MpcController::Create(
        c, std::make_unique<DirectObserver>(DirectObserverConfig{0.0, 0.5}), nullptr,
        StraightLine(),
        std::make_unique<DelayCompensatedEstimator>(DelayCompensatedEstimatorConfig{}));
    EXPECT_TRUE(ctl.ok()) << ctl.status();
    return std::move(*ctl);
  };
  StepInput in;
  in.pose << 0.0, 100.0, 0.0;
  StepResult r;
  ASSERT_TRUE(make(config)->Step(in, &r).ok());
  EXPECT_EQ(r.solver_status, QpStatus::kOptimal);
  EXPECT_FALSE(r.fallback);
  EXPECT_GT(r.solver_iterations, 200);
  // The former fixed default of 200 cuts that solve off.
  config.qp.max_iterations = 200;
  ASSERT_TRUE(make(config)->Step(in, &r).ok());
  EXPECT_EQ(r.solver_status, QpStatus::kIterationLimit);
  EXPECT_TRUE(r.fallback);

  // Very tight rate bounds (50 N, 20 N m per step) near the path: the cold
  // solve needs more working-set changes than the former cap 2 (n + m).
  o.rate_max = Vector2d(50, 20);
  config = MakeConfig(o);
  config.qp = QpSolverSettings{};
  in.pose << 0.0, 0.3, 0.0;
  ASSERT_TRUE(make(config)->Step(in, &r).ok());
  std::printf("tight rate bounds: %d iterations\n", r.solver_iterations);
  EXPECT_EQ(r.solver_status, QpStatus::kOptimal);
  EXPECT_FALSE(r.fallback);
  EXPECT_GT(r.solver_iterations, 1600);
}

TEST(MpcControllerTest, SetTuningValidatesAndChangesNothingOnError) {
  Loop a(MakeController({})), b(MakeController({}));
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  const MpcTuning good = a.ctl().config().tuning;
  std::vector<std::pair<std::string, MpcTuning>> bad;
  MpcTuning t = good;
  t.q[0] = -1;
  bad.push_back({"negative q", t});
  t = good;
  t.q.setZero();
  bad.push_back({"zero Q", t});
  t = good;
  t.r[1] = 0;
  bad.push_back({"zero r", t});
  t = good;
  t.r[0] = kNaN;
  bad.push_back({"NaN r", t});
  t = good;
  t.terminal_weight = -1;
  bad.push_back({"negative terminal weight", t});
  t = good;
  t.reference_gain = 1.0;
  bad.push_back({"K' = 1", t});
  t = good;
  t.reference_gain = -0.1;
  bad.push_back({"K' < 0", t});
  t = good;
  t.rate_max[0] = -5;
  bad.push_back({"negative rate", t});
  t = good;
  t.bounds.min[0] = t.bounds.max[0];
  bad.push_back({"min == max", t});
  t = good;
  t.bounds.max[1] = std::numeric_limits<double>::infinity();
  bad.push_back({"infinite bound", t});
  for (const auto& [what, tuning] : bad) {
    EXPECT_EQ(a.ctl().SetTuning(tuning).code(), absl::StatusCode::kInvalidArgument) << what;
    EXPECT_EQ(a.ctl().config().tuning.q, good.q) << what;
    EXPECT_EQ(a.ctl().config().tuning.r, good.r) << what;
    EXPECT_EQ(a.ctl().config().tuning.reference_gain, good.reference_gain) << what;
    EXPECT_EQ(a.ctl().config().tuning.rate_max, good.rate_max) << what;
    EXPECT_EQ(a.ctl().config().tuning.bounds.min, good.bounds.min) << what;
    EXPECT_EQ(a.ctl().config().tuning.bounds.max, good.bounds.max) << what;
  }
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
    ExpectSameResult(a.result(), b.result(), "after rejected tunings");
  }
  // A valid tuning takes effect.
  t = good;
  t.q = Vector3d(2, 2, 50);
  t.bounds.max = Vector2d(1.5e5, 2e5);
  ASSERT_TRUE(a.ctl().SetTuning(t).ok());
  EXPECT_EQ(a.ctl().config().tuning.q, t.q);
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(a.Step().ok());
    EXPECT_TRUE(t.bounds.Contains(a.result().applied));
  }
}

TEST(MpcControllerTest, WantPredictionFillsNPredictedPoses) {
  Loop loop(MakeController({}));
  for (int k = 0; k < 300; ++k) ASSERT_TRUE(loop.Step().ok());
  StepInput in = loop.Input();
  in.want_prediction = true;
  ASSERT_TRUE(loop.Step(in).ok());
  const std::vector<Vector3d> predicted = loop.result().predicted;
  ASSERT_EQ(predicted.size(), 20u);
  for (const Vector3d& y : predicted) EXPECT_TRUE(y.allFinite());
  // Converged on the straight line: y_{k+1} is where the plant went, and the
  // prediction runs along the path at ~4 m/s * Ta per stage.
  EXPECT_NEAR(predicted[0][0], loop.x()[kX], 0.02);
  EXPECT_NEAR(predicted[0][1], loop.x()[kY], 0.02);
  EXPECT_NEAR(predicted[19][0] - predicted[0][0], 19 * 2.0, 0.5);
  EXPECT_NEAR(predicted[19][1], 0.0, 0.1);
  // Not asked: empty.
  ASSERT_TRUE(loop.Step().ok());
  EXPECT_TRUE(loop.result().predicted.empty());
}

// The next step's input of `loop` with a preview of `path`'s next 20 poses
// (in `preview`, which must outlive the step).
StepInput WithPreviewOf(const Loop& loop, const Reference& path, std::vector<Vector3d>* preview) {
  StepInput in = loop.Input();
  preview->resize(20);
  for (int i = 0; i < 20; ++i) (*preview)[i] = path.Sample(in.t + (i + 1) * 0.5).pose;
  in.preview = preview;
  return in;
}

TEST(MpcControllerTest, PreviewEqualToThePathGivesTheSameStep) {
  Loop a(MakeController({})), b(MakeController({}));
  Options no_ref;
  no_ref.with_reference = false;
  Loop c(MakeController(no_ref));
  const std::shared_ptr<const Reference> path = StraightLine();
  // Without a path and without a preview a step has no reference.
  StepResult r;
  EXPECT_EQ(c.ctl().Step(c.Input(), &r).code(), absl::StatusCode::kInvalidArgument);
  std::vector<Vector3d> preview;
  for (int k = 0; k < 60; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step(WithPreviewOf(b, *path, &preview)).ok());
    for (int i = 0; i < 2; ++i) {
      EXPECT_NEAR(a.result().applied[i], b.result().applied[i], 1e-6 * 3e5) << k;
    }
    // Preview only (no path at all) also steers along the line (same t).
    StepInput ic = c.Input();
    ic.preview = &preview;
    ASSERT_TRUE(c.Step(ic).ok()) << k;
    EXPECT_TRUE(InputBounds{}.Contains(c.result().applied));
  }
  EXPECT_LT(std::abs(c.x()[kY]), 10.0);
  EXPECT_GT(c.x()[kX], 20.0);
}

// On a circle the drift-angle reference changes the step (the objective
// weighs the course, heading + drift angle, against the tangent), and a
// preview of the same path gives the same step: the course needs the poses
// alone.
TEST(MpcControllerTest, DriftAngleReferenceFromAPathOrItsPreviewGivesTheSameStep) {
  auto arc = SegmentPath::Create(Vector3d::Zero(), 0.0,
                                 {ArcSegmentSpec{200.0, 2 * std::numbers::pi, 4.0}});
  ASSERT_TRUE(arc.ok()) << arc.status();
  const std::shared_ptr<const Reference> path(std::move(*arc));
  Options on;
  on.reference = path;
  on.drift_angle_reference = true;
  Options off = on;
  off.drift_angle_reference = false;
  Loop a(MakeController(on)), b(MakeController(on)), c(MakeController(off));
  std::vector<Vector3d> preview;
  double largest_change = 0;
  for (int k = 0; k < 60; ++k) {
    // c answers the same poses as a, without the drift angle.
    const StepInput in_a = a.Input();
    ASSERT_TRUE(a.Step(in_a).ok());
    ASSERT_TRUE(c.ctl().Step(in_a, &c.mutable_result()).ok());
    ASSERT_TRUE(b.Step(WithPreviewOf(b, *path, &preview)).ok());
    for (int i = 0; i < 2; ++i) {
      EXPECT_NEAR(a.result().applied[i], b.result().applied[i], 1e-3 * 3e5) << k;
    }
    largest_change = std::max(largest_change,
                              std::abs(c.result().applied[1] - a.result().applied[1]));
  }
  EXPECT_GT(largest_change, 1e3) << "the drift angle changed no yaw moment";
  // The paper modes keep the paper's reference: refused there.
  MpcConfig paper = MakeConfig(on);
  paper.prediction.mode = LinearizationMode::kPaper;
  EXPECT_EQ(paper.Validate().message(), "drift_angle_reference is for the LTV mode only");
}

// With the drift-angle reference, the tracking error that reference shaping
// (section 3.5) feeds back is taken against the output the objective weighs,
// the course: in a steady turn its heading part goes to ~0, not to the
// drift angle (which K' > 0 would then add to the reference every step).
TEST(MpcControllerTest, TheShapingErrorIsAgainstTheCourse) {
  auto arc = SegmentPath::Create(Vector3d(0, 10, 0), 0.0,
                                 {ArcSegmentSpec{150.0, 2 * std::numbers::pi, 4.0}});
  ASSERT_TRUE(arc.ok()) << arc.status();
  Options o;
  o.reference = std::shared_ptr<const Reference>(std::move(*arc));
  o.drift_angle_reference = true;
  Loop loop(MakeController(o));
  for (int k = 0; k < 200; ++k) ASSERT_TRUE(loop.Step().ok()) << k;
  const double beta = SteadyTurnDriftAngle(ShipParams{}, 4.0, 4.0 / 150.0);
  ASSERT_GT(std::abs(beta), 0.01);  // ~0.9 deg: what the old error kept
  const ControllerState state = loop.ctl().GetState();
  const MpcState* mpc = std::get_if<MpcState>(&state);
  ASSERT_NE(mpc, nullptr);
  EXPECT_LT(std::abs(mpc->error_prev[2]), 0.3 * std::abs(beta))
      << "heading error " << mpc->error_prev[2] << " rad, drift angle " << beta << " rad";
}

TEST(MpcControllerTest, GaSolverWithControlHorizonOneRunsDeterministically) {
  Options o;
  o.solver = SolverKind::kGa;
  o.control_horizon = 1;
  Loop a(MakeController(o)), b(MakeController(o));
  const InputBounds bounds;
  for (int k = 0; k < 120; ++k) {
    ASSERT_TRUE(a.Step().ok()) << k;
    ASSERT_TRUE(b.Step().ok()) << k;
    const StepResult& r = a.result();
    EXPECT_TRUE(bounds.Contains(r.applied)) << k;
    EXPECT_FALSE(r.fallback) << k;
    EXPECT_EQ(r.solver_status, QpStatus::kOptimal) << k;
    EXPECT_EQ(r.solver_iterations, GaSolverSettings{}.generations);
    ExpectSameResult(a.result(), b.result(), "GA twins");
  }
  // It does steer: the ship moves along the path and towards it.
  EXPECT_GT(a.x()[kX], 100.0);
  EXPECT_LT(std::abs(a.x()[kY]), 10.0);
}

// ---------------------------------------------------------------------------
// No heap allocation after the first step.

struct AllocCase {
  const char* name;
  Options options;
  bool want_prediction;
};

long CountStepAllocations(const AllocCase& c) {
  Loop loop(MakeController(c.options), Vector2d(1e4, 2e4));
  StepInput in = loop.Input();
  in.want_prediction = c.want_prediction;
  EXPECT_TRUE(loop.Step(in).ok());  // the first step may allocate
  long total = 0;
  for (int k = 0; k < 50; ++k) {
    in = loop.Input();
    in.want_prediction = c.want_prediction;
    absl::Status s;
    {
      test_support::AllocationCounter counter;
      s = loop.ctl().Step(in, &loop.mutable_result());
      total += counter.count();
    }
    EXPECT_TRUE(s.ok()) << s;
    loop.Advance();  // the plant, outside the counted region
  }
  return total;
}

class MpcAllocationTest : public ::testing::TestWithParam<AllocCase> {};

TEST_P(MpcAllocationTest, NoHeapAllocationAfterTheFirstStep) {
  if (!test_support::AllocationCountingAvailable()) {
    GTEST_SKIP() << "allocation counting needs glibc, no sanitizer";
  }
  // The counter sees allocations at all.
  {
    test_support::AllocationCounter counter;
    { auto p = std::make_unique<std::vector<double>>(100); }
    ASSERT_GT(counter.count(), 0);
  }

  const AllocCase& c = GetParam();
  EXPECT_EQ(CountStepAllocations(c), 0) << c.name << ": allocations in 50 steps";
}

TEST(MpcAllocationCounterTest, SeesAnAllocationInsideStep) {
  if (!test_support::AllocationCountingAvailable()) {
    GTEST_SKIP() << "allocation counting needs glibc, no sanitizer";
  }
  // The caller's result vector has to grow when a prediction is first asked
  // for after the first step: the counter must see that allocation.
  Loop loop(MakeController({}));
  ASSERT_TRUE(loop.Step().ok());
  StepInput in = loop.Input();
  in.want_prediction = true;
  test_support::AllocationCounter counter;
  const absl::Status s = loop.ctl().Step(in, &loop.mutable_result());
  const long allocations = counter.count();
  ASSERT_TRUE(s.ok()) << s;
  EXPECT_GT(allocations, 0);
}

AllocCase Case(const char* name, LinearizationMode mode, SolverKind solver, Vector2d rate, int nc,
               bool want_prediction) {
  AllocCase c{name, Options{}, want_prediction};
  c.options.mode = mode;
  c.options.solver = solver;
  c.options.rate_max = rate;
  c.options.control_horizon = nc;
  return c;
}

INSTANTIATE_TEST_SUITE_P(
    Modes, MpcAllocationTest,
    ::testing::Values(
        Case("ltv_qp", LinearizationMode::kLtv, SolverKind::kQp, Vector2d::Zero(), 20, false),
        Case("ltv_qp_prediction", LinearizationMode::kLtv, SolverKind::kQp, Vector2d::Zero(), 20,
             true),
        Case("ltv_qp_rate", LinearizationMode::kLtv, SolverKind::kQp, Vector2d(2e4, 3e4), 20,
             false),
        Case("ltv_qp_nc5", LinearizationMode::kLtv, SolverKind::kQp, Vector2d::Zero(), 5, false),
        Case("paper_qp", LinearizationMode::kPaper, SolverKind::kQp, Vector2d::Zero(), 20, false),
        Case("paper_qp_rate", LinearizationMode::kPaper, SolverKind::kQp, Vector2d(2e4, 3e4), 20,
             false),
        Case("ltv_ga_nc1", LinearizationMode::kLtv, SolverKind::kGa, Vector2d::Zero(), 1, false)),
    [](const ::testing::TestParamInfo<AllocCase>& info) { return std::string(info.param.name); });

std::vector<double> Save(const Controller& c) {
  std::vector<double> v;
  StateWriter w(&v);
  c.SaveState(w);
  return v;
}

TEST(MpcControllerTest, TimeJumpsBeyondTheSpanLimitAreRejectedAndChangeNothing) {
  // Both estimators: delay-compensated (LTV) and eq. 15 (paper mode).
  for (LinearizationMode mode : {LinearizationMode::kLtv, LinearizationMode::kPaper}) {
    Options o;
    o.mode = mode;
    Loop a(MakeController(o)), b(MakeController(o));
    for (int k = 0; k < 10; ++k) {
      ASSERT_TRUE(a.Step().ok());
      ASSERT_TRUE(b.Step().ok());
    }
    const std::vector<double> before = Save(a.ctl());
    // 1e300: the substep count overflowed int (UB); +1e6 s: millions of RK4
    // steps in one call. Both rejected before any integration.
    for (double t : {1e300, a.t() + 1e6, a.t() + kMaxIntegrationSpanS + 1.0}) {
      for (bool valid : {true, false}) {
        StepInput in = a.Input();
        in.t = t;
        in.pose_valid = valid;
        const absl::Status s = a.ctl().Step(in, &a.mutable_result());
        EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << t << ": " << s;
      }
    }
    EXPECT_EQ(Save(a.ctl()), before);
    for (int k = 0; k < 3; ++k) {
      ASSERT_TRUE(a.Step().ok());
      ASSERT_TRUE(b.Step().ok());
      ExpectSameResult(a.result(), b.result(), "after a rejected time jump");
    }
  }
}

TEST(MpcControllerTest, RestoreRejectsBadStateAndChangesNothing) {
  Loop a(MakeController({}));
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(a.Step().ok());
  const std::vector<double> good = Save(a.ctl());
  // Layout: initialized, t_prev, u_prev (2), applied_prev (2), d_hat_prev
  // (2), nu_prev (3), error_prev (3), plan (2N); then the direct observer
  // (initialized, t, ...), then the delay-compensated estimator (gap last),
  // then the pose gate.
  constexpr size_t kTPrev = 1, kUPrev = 2, kPlan = 14, kObserverT = 14 + 40 + 1;
  auto rejected = [&](size_t i, double v, const char* what) {
    std::vector<double> bad = good;
    bad[i] = v;
    Loop b(MakeController({})), twin(MakeController({}));
    for (int k = 0; k < 4; ++k) {
      ASSERT_TRUE(b.Step().ok());
      ASSERT_TRUE(twin.Step().ok());
    }
    const std::vector<double> before = Save(b.ctl());
    StateReader r(bad);
    const absl::Status s = b.ctl().RestoreState(r);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << what << ": " << s;
    EXPECT_EQ(Save(b.ctl()), before) << what;
    ASSERT_TRUE(b.Step().ok());
    ASSERT_TRUE(twin.Step().ok());
    ExpectSameResult(b.result(), twin.result(), what);
  };
  rejected(kUPrev, kNaN, "NaN u_prev (the step-restored-nan-state reproducer)");
  rejected(kUPrev + 1, INFINITY, "infinite u_prev");
  rejected(kTPrev, kNaN, "NaN time");
  rejected(kPlan + 5, kNaN, "NaN plan");
  rejected(0, 0.25, "flag not 0/1");
  rejected(kObserverT, good[kTPrev] + 1.0, "observer time != last step's");
  // The pose gate's state comes last.
  std::vector<double> gate_state;
  StateWriter gw(&gate_state);
  PoseGate::WriteUnknownStateAt(0, gw);
  const size_t gap = good.size() - 1 - gate_state.size();
  rejected(gap, 1e300, "estimator gap (the step-restored-gap-ub reproducer)");
  rejected(gap, kNaN, "NaN estimator gap");
  rejected(good.size() - gate_state.size(), 3, "pose gate phase out of range");
  rejected(good.size() - 1, kNaN, "NaN pose gate state");

  Loop c(MakeController({}));
  StateReader r(good);
  ASSERT_TRUE(c.ctl().RestoreState(r).ok());
  EXPECT_EQ(Save(c.ctl()), good);
}

TEST(MpcControllerTest, AnAbsurdButFiniteRestoredInputNeverGivesANonFiniteControl) {
  // u_prev is checked finite only (it may exceed the bounds by the
  // compensation); whatever the QP makes of 1e308, an OK step's applied
  // input is finite and within the bounds, or the step is rejected.
  Loop a(MakeController({}));
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(a.Step().ok());
  std::vector<double> state = Save(a.ctl());
  for (double v : {1.7e308, -1.7e308}) {
    state[2] = v;
    state[3] = -v;
    Loop b(MakeController({}));
    StateReader r(state);
    ASSERT_TRUE(b.ctl().RestoreState(r).ok());
    for (int k = 0; k < 10; ++k) {
      StepInput in = a.Input();
      in.t += k * 0.5;
      const absl::Status s = b.ctl().Step(in, &b.mutable_result());
      if (!s.ok()) {
        EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
        continue;
      }
      EXPECT_TRUE(b.result().applied.allFinite()) << b.result().applied.transpose();
      EXPECT_TRUE(InputBounds{}.Contains(b.result().applied)) << b.result().applied.transpose();
    }
  }
}

}  // namespace
}  // namespace shipctl::control
