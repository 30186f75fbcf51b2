// Reference paths: the paper's line-circle-line, general segments, waypoints.
#include "control/path.h"

#include <cmath>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"

namespace shipctl::control {
namespace {

constexpr double kPi = std::numbers::pi;
const double kArcSpeed = 2 * kPi * 200 / 325;  // docs/design.md, "Scenario"

std::unique_ptr<SegmentPath> PaperPath() {
  auto path = SegmentPath::Create(
      Vector3d::Zero(), 0.0,
      {LineSegmentSpec{1200, 4}, ArcSegmentSpec{200, 2 * kPi, kArcSpeed}, LineSegmentSpec{700, 4}});
  EXPECT_TRUE(path.ok()) << path.status();
  return *std::move(path);
}

TEST(SegmentPathTest, PaperPathKeyPoints) {
  auto path = PaperPath();
  EXPECT_DOUBLE_EQ(path->start_time_s(), 0.0);
  EXPECT_NEAR(path->end_time_s(), 300 + 325 + 175, 1e-9);
  EXPECT_EQ(path->segment_count(), 3);

  const ReferenceSample s0 = path->Sample(0);
  EXPECT_NEAR((s0.pose - Vector3d(0, 0, 0)).norm(), 0, 1e-12);
  EXPECT_DOUBLE_EQ(s0.speed, 4);

  const ReferenceSample s150 = path->Sample(150);
  EXPECT_NEAR((s150.pose - Vector3d(600, 0, 0)).norm(), 0, 1e-9);

  // Half way round the circle: opposite the start point, heading pi.
  const ReferenceSample half = path->Sample(300 + 162.5);
  EXPECT_NEAR((half.pose - Vector3d(1200, 400, kPi)).norm(), 0, 1e-9);
  EXPECT_NEAR(half.speed, kArcSpeed, 1e-12);
  EXPECT_NEAR(half.curvature, 1.0 / 200, 1e-15);
  EXPECT_NEAR(half.yaw_rate, kArcSpeed / 200, 1e-15);

  // After the circle: back at (1200, 0), heading unwrapped to 2*pi.
  const ReferenceSample after = path->Sample(625);
  EXPECT_NEAR((after.pose - Vector3d(1200, 0, 2 * kPi)).norm(), 0, 1e-9);
  EXPECT_DOUBLE_EQ(after.speed, 4);
  EXPECT_DOUBLE_EQ(after.curvature, 0);

  // End of the last line, and extrapolation beyond it at 4 m/s.
  EXPECT_NEAR((path->Sample(800).pose - Vector3d(1900, 0, 2 * kPi)).norm(), 0, 1e-9);
  const ReferenceSample beyond = path->Sample(900);
  EXPECT_NEAR((beyond.pose - Vector3d(2300, 0, 2 * kPi)).norm(), 0, 1e-9);
  EXPECT_DOUBLE_EQ(beyond.speed, 4);
}

TEST(SegmentPathTest, HoldsStartPoseBeforeStartTime) {
  auto path = SegmentPath::Create(Vector3d(10, -5, 0.3), 20.0, {LineSegmentSpec{100, 2}});
  ASSERT_TRUE(path.ok()) << path.status();
  const ReferenceSample s = (*path)->Sample(5.0);
  EXPECT_NEAR((s.pose - Vector3d(10, -5, 0.3)).norm(), 0, 1e-15);
  EXPECT_EQ(s.speed, 0);
  EXPECT_EQ(s.yaw_rate, 0);
  const ReferenceSample later = (*path)->Sample(30.0);
  EXPECT_NEAR((later.pose - Vector3d(10 + 20 * std::cos(0.3), -5 + 20 * std::sin(0.3), 0.3)).norm(),
              0, 1e-12);
}

// Dense sampling: no jumps in pose or heading anywhere, in particular at the
// joins (t = 300, 625), and the position moves along the heading.
TEST(SegmentPathTest, PaperPathContinuousAndTangent) {
  auto path = PaperPath();
  const double dt = 0.01;
  ReferenceSample prev = path->Sample(-1.0);
  double max_heading_step = 0;
  for (double t = -1.0 + dt; t < 850; t += dt) {
    const ReferenceSample s = path->Sample(t);
    const double step = (s.pose.head<2>() - prev.pose.head<2>()).norm();
    ASSERT_LE(step, 4.0 * dt * (1 + 1e-9)) << "position jump at t=" << t;
    const double dpsi = s.pose[2] - prev.pose[2];
    max_heading_step = std::max(max_heading_step, std::abs(dpsi));
    ASSERT_LE(std::abs(dpsi), kArcSpeed / 200 * dt * (1 + 1e-9)) << "heading jump at t=" << t;
    if (t > dt && prev.speed > 0) {
      // Mid-point direction of the chord = the mean heading of its ends.
      const Vector2d chord = s.pose.head<2>() - prev.pose.head<2>();
      const double mid_psi = 0.5 * (s.pose[2] + prev.pose[2]);
      EXPECT_NEAR(chord.normalized().dot(Vector2d(std::cos(mid_psi), std::sin(mid_psi))), 1.0, 1e-8)
          << "t=" << t;
    }
    prev = s;
  }
  EXPECT_GT(max_heading_step, 0);

  // Limits from either side of the joins coincide.
  for (double tj : {300.0, 625.0}) {
    const ReferenceSample l = path->Sample(tj - 1e-9), r = path->Sample(tj + 1e-9);
    EXPECT_NEAR((l.pose - r.pose).norm(), 0, 1e-7) << "join at " << tj;
  }
}

TEST(SegmentPathTest, ArcCentreAndRadius) {
  auto path = PaperPath();
  for (double t = 300; t <= 625; t += 1.7) {
    const ReferenceSample s = path->Sample(t);
    EXPECT_NEAR((s.pose.head<2>() - Vector2d(1200, 200)).norm(), 200, 1e-9) << "t=" << t;
    // The centre is on the turn side: 200 m along the heading rotated by +90 deg.
    const Vector2d centre =
        s.pose.head<2>() + 200 * Vector2d(-std::sin(s.pose[2]), std::cos(s.pose[2]));
    EXPECT_NEAR((centre - Vector2d(1200, 200)).norm(), 0, 1e-9) << "t=" << t;
  }
}

TEST(SegmentPathTest, NegativeTurnGoesToPort) {
  auto path = SegmentPath::Create(Vector3d::Zero(), 0.0, {ArcSegmentSpec{50, -kPi / 2, 5}});
  ASSERT_TRUE(path.ok()) << path.status();
  const double duration = 50 * kPi / 2 / 5;
  const ReferenceSample end = (*path)->Sample(duration);
  EXPECT_NEAR((end.pose - Vector3d(50, -50, -kPi / 2)).norm(), 0, 1e-9);
  EXPECT_LT((*path)->Sample(1.0).yaw_rate, 0);
  EXPECT_LT((*path)->Sample(1.0).curvature, 0);
}

TEST(SegmentPathTest, RejectsInvalidSpecs) {
  const std::vector<std::vector<PathSegmentSpec>> bad = {
      {},
      {LineSegmentSpec{0, 4}},
      {LineSegmentSpec{-1, 4}},
      {LineSegmentSpec{10, 0}},
      {LineSegmentSpec{NAN, 4}},
      {ArcSegmentSpec{0, 1, 4}},
      {ArcSegmentSpec{10, 0, 4}},
      {ArcSegmentSpec{10, INFINITY, 4}},
      {LineSegmentSpec{10, 4}, ArcSegmentSpec{10, 1, -4}},
  };
  for (const auto& segs : bad) {
    auto path = SegmentPath::Create(Vector3d::Zero(), 0.0, segs);
    EXPECT_EQ(path.status().code(), absl::StatusCode::kInvalidArgument);
  }
  EXPECT_EQ(SegmentPath::Create(Vector3d(NAN, 0, 0), 0.0, {LineSegmentSpec{1, 1}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      SegmentPath::Create(Vector3d::Zero(), INFINITY, {LineSegmentSpec{1, 1}}).status().code(),
      absl::StatusCode::kInvalidArgument);
}

// A loop of waypoints around a circle, twice: the heading keeps increasing
// past 2*pi (unwrapped), the path passes through every waypoint and is C1.
std::vector<WaypointSpec> LoopWaypoints() {
  std::vector<WaypointSpec> w;
  for (int i = 0; i <= 16; ++i) {
    const double a = 2 * kPi * i / 8;  // 8 per revolution
    w.push_back({10.0 * i + (i % 3) * 1.5, 100 * std::sin(a), 100 * (1 - std::cos(a))});
  }
  return w;
}

TEST(WaypointPathTest, PassesThroughWaypoints) {
  const auto wps = LoopWaypoints();
  auto path = WaypointPath::Create(wps);
  ASSERT_TRUE(path.ok()) << path.status();
  for (const WaypointSpec& w : wps) {
    const ReferenceSample s = (*path)->Sample(w.t_s);
    EXPECT_NEAR(s.pose[0], w.x_m, 1e-9);
    EXPECT_NEAR(s.pose[1], w.y_m, 1e-9);
  }
}

TEST(WaypointPathTest, C1AndHeadingContinuous) {
  const auto wps = LoopWaypoints();
  auto path = *WaypointPath::Create(wps);
  // Velocity from both sides of each interior knot (central differences just
  // inside each side) agrees: C1.
  const double h = 1e-5;
  for (size_t i = 1; i + 1 < wps.size(); ++i) {
    const double t = wps[i].t_s;
    const Vector2d left =
        (path->Sample(t - h).pose.head<2>() - path->Sample(t - 2 * h).pose.head<2>()) / h;
    const Vector2d right =
        (path->Sample(t + 2 * h).pose.head<2>() - path->Sample(t + h).pose.head<2>()) / h;
    EXPECT_NEAR((left - right).norm(), 0, 1e-3 * left.norm()) << "knot " << i;
    // The sampled speed and heading are those of that velocity.
    const ReferenceSample s = path->Sample(t);
    EXPECT_NEAR(s.speed, left.norm(), 1e-3 * left.norm());
    EXPECT_NEAR(WrapToPi(s.pose[2] - std::atan2(left[1], left[0])), 0, 1e-3);
  }
  // Heading continuous over the two revolutions and ends near 4*pi.
  double prev = path->Sample(wps.front().t_s).pose[2];
  for (double t = wps.front().t_s; t <= wps.back().t_s + 10; t += 0.05) {
    const double psi = path->Sample(t).pose[2];
    ASSERT_LT(std::abs(psi - prev), 0.1) << "heading jump at t=" << t;
    prev = psi;
  }
  // The one-sided end tangent is the last chord's direction, 4*pi - pi/8.
  EXPECT_NEAR(path->Sample(wps.back().t_s).pose[2], 4 * kPi - kPi / 8, 1e-9);
}

TEST(WaypointPathTest, YawRateAndCurvatureMatchDerivatives) {
  const auto wps = LoopWaypoints();
  auto path = *WaypointPath::Create(wps);
  const double h = 1e-4;
  int checked = 0;
  for (double t = 0.3; t < 160; t += 0.7) {
    // The spline is C1 only: psi_dot jumps at the knots, so stay off them.
    bool near_knot = false;
    for (const WaypointSpec& w : wps) near_knot |= std::abs(t - w.t_s) < 2 * h;
    if (near_knot) continue;
    const ReferenceSample s = path->Sample(t);
    const double psi_dot = (path->Sample(t + h).pose[2] - path->Sample(t - h).pose[2]) / (2 * h);
    EXPECT_NEAR(s.yaw_rate, psi_dot, 1e-5) << "t=" << t;
    EXPECT_NEAR(s.curvature * s.speed, s.yaw_rate, 1e-12);
    ++checked;
  }
  EXPECT_GT(checked, 200);
}

TEST(WaypointPathTest, TwoWaypointsAreAStraightLineAndExtrapolate) {
  auto path = *WaypointPath::Create({{0, 0, 0}, {10, 30, 40}});
  const ReferenceSample mid = path->Sample(5);
  EXPECT_NEAR((mid.pose.head<2>() - Vector2d(15, 20)).norm(), 0, 1e-12);
  EXPECT_NEAR(mid.speed, 5, 1e-12);
  EXPECT_NEAR(mid.pose[2], std::atan2(40, 30), 1e-12);
  EXPECT_NEAR(mid.yaw_rate, 0, 1e-12);
  const ReferenceSample beyond = path->Sample(20);
  EXPECT_NEAR((beyond.pose.head<2>() - Vector2d(60, 80)).norm(), 0, 1e-9);
  EXPECT_NEAR(beyond.speed, 5, 1e-12);
  const ReferenceSample before = path->Sample(-3);
  EXPECT_NEAR(before.pose.head<2>().norm(), 0, 1e-12);
  EXPECT_EQ(before.speed, 0);
  EXPECT_NEAR(before.pose[2], std::atan2(40, 30), 1e-12);
}

TEST(WaypointPathTest, RejectsInvalidWaypoints) {
  EXPECT_EQ(WaypointPath::Create({}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WaypointPath::Create({{0, 1, 1}}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WaypointPath::Create({{0, 0, 0}, {0, 1, 1}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WaypointPath::Create({{1, 0, 0}, {0, 1, 1}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WaypointPath::Create({{0, 0, 0}, {1, NAN, 1}}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(PreviewTest, FillsSamplesWithoutReallocating) {
  auto path = PaperPath();
  std::vector<ReferenceSample> out;
  out.reserve(20);
  const ReferenceSample* data = out.data();
  Preview(*path, 290.0, 1.0, 20, &out);
  ASSERT_EQ(out.size(), 20u);
  EXPECT_EQ(out.data(), data);
  for (int i = 0; i < 20; ++i) {
    const ReferenceSample s = path->Sample(290.0 + i);
    EXPECT_EQ(out[i].t, 290.0 + i);
    EXPECT_EQ(out[i].pose, s.pose);
    EXPECT_EQ(out[i].speed, s.speed);
  }
  Preview(*path, 0.0, 1.0, 0, &out);
  EXPECT_TRUE(out.empty());
}

}  // namespace
}  // namespace shipctl::control
