// The compact storage of WaypointPath and SegmentPath: what Create was given
// comes back exactly (snapshots are rebuilt from it), the heading stays
// continuous where an interval turns by more than pi/4 (where Sample re-walks
// the interval's subsamples), and HeapBytes is what a waypoint costs.
#include <cmath>
#include <numbers>
#include <variant>
#include <vector>

#include "gtest/gtest.h"

#include "control/path.h"
#include "config/config_convert.h"

namespace shipctl::control {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(PathStorageTest, WaypointsComeBackExactly) {
  std::vector<WaypointSpec> in;
  for (int i = 0; i < 100; ++i) in.push_back({0.1 + 1.37 * i, std::sin(i) * 1e3, i / 3.0});
  auto path = WaypointPath::Create(in);
  ASSERT_TRUE(path.ok()) << path.status();
  ASSERT_EQ((*path)->size(), 100);
  for (int i = 0; i < 100; ++i) {
    const WaypointSpec w = (*path)->waypoint(i);
    EXPECT_EQ(w.t_s, in[i].t_s);
    EXPECT_EQ(w.x_m, in[i].x_m);
    EXPECT_EQ(w.y_m, in[i].y_m);
  }
  // 8 + 16 + 8 bytes and a bit a waypoint (the heading table was 264).
  EXPECT_LE(WaypointPath::HeapBytes(100000), 33u * 100000 + sizeof(WaypointPath) + 64);
}

TEST(PathStorageTest, SegmentsComeBackExactlyThroughThePathSpec) {
  v1::PathSpec spec;
  spec.mutable_start()->set_psi_rad(0.3);
  spec.set_start_time_s(2);
  v1::LineSegment* line = spec.add_segments()->mutable_line();
  line->set_length_m(123.456);
  line->set_speed_mps(3.3);
  v1::ArcSegment* arc = spec.add_segments()->mutable_arc();
  arc->set_radius_m(200);
  arc->set_turn_angle_rad(-2 * kPi);
  arc->set_speed_mps(4);
  auto ref = shipctl::ToReference(spec);
  ASSERT_TRUE(ref.ok()) << ref.status();
  v1::PathSpec back = spec;
  back.clear_segments();
  shipctl::FillPathElements(ref->get(), &back);
  EXPECT_EQ(back.SerializeAsString(), spec.SerializeAsString());

  v1::PathSpec wps;
  for (int i = 0; i < 5; ++i) {
    v1::Waypoint* w = wps.add_waypoints();
    w->set_t_s(i);
    w->set_x_m(i * 0.1);
    w->set_y_m(i == 2 ? 0 : 7.5);
  }
  auto wref = shipctl::ToReference(wps);
  ASSERT_TRUE(wref.ok());
  v1::PathSpec wback;
  shipctl::FillPathElements(wref->get(), &wback);
  EXPECT_EQ(wback.SerializeAsString(), wps.SerializeAsString());
}

// Few waypoints on a circle: each interval turns by about pi/2, more than
// the pi/4 of the shortcut, so Sample unwraps along the subsamples.
TEST(PathStorageTest, HeadingIsContinuousWhereIntervalsTurnSharply) {
  std::vector<WaypointSpec> in;
  const int n = 9;  // two turns, 4 intervals a turn
  for (int i = 0; i < n; ++i) {
    const double a = i * kPi / 2;
    in.push_back({10.0 * i, 100 * std::sin(a), 100 * (1 - std::cos(a))});
  }
  auto path = WaypointPath::Create(in);
  ASSERT_TRUE(path.ok());
  double prev = (*path)->Sample(0).pose[2];
  const double start = prev;
  for (double t = 0.01; t <= 80; t += 0.01) {
    const double psi = (*path)->Sample(t).pose[2];
    ASSERT_LT(std::abs(psi - prev), 0.1) << "t = " << t;
    prev = psi;
  }
  // Two turns, less the quarter turn the one-sided end tangents (the
  // chords) take off at each end: unwrapped throughout, not wrapped to pi.
  EXPECT_NEAR(prev - start, 4 * kPi - kPi / 2, 0.05);
}

}  // namespace
}  // namespace shipctl::control
