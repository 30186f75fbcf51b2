// Froude scaling (sim/froude_scaling.h), and what it checks: the defaults
// sized by the vessel are free of scale. A run on a geometrically similar
// hull, with the path, speeds, disturbances and sample time scaled alike, is
// the same run: its position error is the original's times the length ratio,
// its heading error the same.
#include "sim/froude_scaling.h"

#include <cmath>
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "sim/scenario.h"
#include "tests/testing/closed_loop.h"

namespace shipctl::sim {
namespace {

v1::Scenario Scenario(const std::string& name) {
  return test_support::RepoScenarioOrFail(name + ".textproto");
}

struct Errors {
  double position_m = -1, heading_deg = -1;
};

Errors Run(const v1::Scenario& scenario) {
  absl::StatusOr<RunResult> r = test_support::RunInProcess(scenario);
  EXPECT_TRUE(r.ok()) << r.status();
  if (!r.ok()) return {};
  EXPECT_EQ(r->window.fallbacks, 0);
  EXPECT_EQ(r->window.bound_violations, 0);
  return {r->window.position_error_m.rms(), r->window.heading_error_deg.rms()};
}

// The scaled run against the original: the position error per length ratio
// and the heading error within `tolerance` (relative) of the original's.
void ExpectSimilar(const v1::Scenario& original, double lambda, double tolerance) {
  const Errors base = Run(original);
  absl::StatusOr<v1::Scenario> scaled = FroudeScaled(original, lambda);
  ASSERT_TRUE(scaled.ok()) << scaled.status();
  const Errors got = Run(*scaled);
  std::printf(
      "%s x %g: position RMS %.6g m (original %.6g m, ratio %.6f), heading RMS %.6g deg "
      "(original %.6g)\n",
      original.name().c_str(), lambda, got.position_m, base.position_m,
      got.position_m / (lambda * base.position_m), got.heading_deg, base.heading_deg);
  ASSERT_GT(base.position_m, 0);
  EXPECT_NEAR(got.position_m / lambda, base.position_m, tolerance * base.position_m)
      << original.name() << " scaled by " << lambda;
  EXPECT_NEAR(got.heading_deg, base.heading_deg, tolerance * base.heading_deg)
      << original.name() << " scaled by " << lambda;
}

TEST(FroudeScalingTest, ScalesEveryShipParameterByItsUnits) {
  v1::Scenario s;
  shipctl::v1::ShipParameters p;
  p.set_m11_kg(1);
  p.set_m22_kg(1);
  p.set_m33_kgm2(1);
  p.set_m23_kgm(1);
  p.set_d11_kgps(1);
  p.set_d22_kgps(1);
  p.set_d33_kgm2ps(1);
  p.set_d23_kgmps(1);
  p.set_d32_kgmps(1);
  p.set_du_quad_kgpm(1);
  p.set_dv_quad_kgpm(1);
  p.set_dr_quad_kgm2(1);
  absl::StatusOr<shipctl::v1::ShipParameters> q = FroudeScaled(p, 4);
  ASSERT_TRUE(q.ok()) << q.status();
  // lambda = 4: masses x 64, inertia x 1024, kg m x 256; kg/s x 32, kg m^2/s
  // x 512, kg m/s x 128; kg/m x 16, kg m^2 x 1024.
  EXPECT_DOUBLE_EQ(q->m11_kg(), 64);
  EXPECT_DOUBLE_EQ(q->m22_kg(), 64);
  EXPECT_DOUBLE_EQ(q->m33_kgm2(), 1024);
  EXPECT_DOUBLE_EQ(q->m23_kgm(), 256);
  EXPECT_DOUBLE_EQ(q->d11_kgps(), 32);
  EXPECT_DOUBLE_EQ(q->d22_kgps(), 32);
  EXPECT_DOUBLE_EQ(q->d33_kgm2ps(), 512);
  EXPECT_DOUBLE_EQ(q->d23_kgmps(), 128);
  EXPECT_DOUBLE_EQ(q->d32_kgmps(), 128);
  EXPECT_DOUBLE_EQ(q->du_quad_kgpm(), 16);
  EXPECT_DOUBLE_EQ(q->dv_quad_kgpm(), 16);
  EXPECT_DOUBLE_EQ(q->dr_quad_kgm2(), 1024);
}

TEST(FroudeScalingTest, ScalesTheRunsLengthsTimesAndForces) {
  const v1::Scenario s = Scenario("supply_circle");
  absl::StatusOr<v1::Scenario> q = FroudeScaled(s, 4);
  ASSERT_TRUE(q.ok()) << q.status();
  EXPECT_DOUBLE_EQ(q->initial_pose().y_m(), 4 * s.initial_pose().y_m());
  EXPECT_DOUBLE_EQ(q->duration_s(), 2 * s.duration_s());
  EXPECT_DOUBLE_EQ(q->metrics_start_s(), 2 * s.metrics_start_s());
  EXPECT_DOUBLE_EQ(q->path().segments(1).arc().radius_m(),
                   4 * s.path().segments(1).arc().radius_m());
  EXPECT_DOUBLE_EQ(q->path().segments(1).arc().speed_mps(),
                   2 * s.path().segments(1).arc().speed_mps());
  EXPECT_DOUBLE_EQ(q->path().segments(1).arc().turn_angle_rad(),
                   s.path().segments(1).arc().turn_angle_rad());
  EXPECT_DOUBLE_EQ(q->controller().sample_time_s(), 2 * s.controller().sample_time_s());
  EXPECT_DOUBLE_EQ(q->controller().bounds().max().surge_n(),
                   64 * s.controller().bounds().max().surge_n());
  EXPECT_DOUBLE_EQ(q->controller().bounds().max().yaw_nm(),
                   256 * s.controller().bounds().max().yaw_nm());
  EXPECT_DOUBLE_EQ(q->disturbances(0).wave_drift().time_constant_s(),
                   2 * s.disturbances(0).wave_drift().time_constant_s());
  EXPECT_DOUBLE_EQ(q->disturbances(0).wave_drift().sigma().yaw_nm(),
                   256 * s.disturbances(0).wave_drift().sigma().yaw_nm());
  EXPECT_DOUBLE_EQ(q->controller().los_pid().lookahead_m(),
                   4 * s.controller().los_pid().lookahead_m());
  // Horizons are in samples, angles and counts have no dimension.
  EXPECT_EQ(q->controller().mpc().horizon(), s.controller().mpc().horizon());
  EXPECT_EQ(q->seed(), s.seed());
  // Without metrics_start_s the default (100 s) is what scales.
  v1::Scenario unset = s;
  unset.clear_metrics_start_s();
  absl::StatusOr<v1::Scenario> u = FroudeScaled(unset, 4);
  ASSERT_TRUE(u.ok()) << u.status();
  EXPECT_DOUBLE_EQ(u->metrics_start_s(), 2 * kDefaultMetricsStartS);
}

// A scenario that leaves its ship to the table (zigzag.textproto: the
// paper's) is scaled as that ship, written out.
TEST(FroudeScalingTest, ScalesTheTablesVesselWhenTheScenarioLeavesItOut) {
  const v1::Scenario s = Scenario("zigzag");
  ASSERT_FALSE(s.controller().has_ship());
  absl::StatusOr<v1::Scenario> q = FroudeScaled(s, 4);
  ASSERT_TRUE(q.ok()) << q.status();
  EXPECT_DOUBLE_EQ(q->controller().ship().m11_kg(), 64 * 120e3);
  EXPECT_DOUBLE_EQ(q->controller().ship().m33_kgm2(), 1024 * 636e5);
  EXPECT_DOUBLE_EQ(q->controller().bounds().max().yaw_nm(), 256 * 3e5);
  EXPECT_DOUBLE_EQ(q->controller().sample_time_s(), 2 * 0.5);
  EXPECT_DOUBLE_EQ(q->manoeuvre().phases(1).yaw_nm(), 256 * s.manoeuvre().phases(1).yaw_nm());
}

TEST(FroudeScalingTest, RefusesWhatHasNoScaledForm) {
  const v1::Scenario s = Scenario("supply_circle");
  for (double bad : {0.0, -1.0, std::nan(""), double{INFINITY}}) {
    absl::StatusOr<v1::Scenario> q = FroudeScaled(s, bad);
    EXPECT_EQ(q.status().code(), absl::StatusCode::kInvalidArgument) << bad;
  }
  absl::StatusOr<v1::Scenario> paper = FroudeScaled(Scenario("paper"), 2);
  EXPECT_EQ(paper.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(paper.status().message().find("paper's disturbance"), std::string::npos)
      << paper.status();
  v1::Scenario e = s;
  e.mutable_controller()->mutable_ekf()->set_initial_disturbance_sigma(1e5);
  absl::StatusOr<v1::Scenario> ekf = FroudeScaled(e, 2);
  EXPECT_EQ(ekf.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(ekf.status().message().find("initial_disturbance_sigma"), std::string::npos)
      << ekf.status();
}

// The scaling itself: with every weight explicit (the defaults' values,
// written out), the scaled run is the original's.
TEST(FroudeScalingTest, ARunWithExplicitWeightsScalesExactly) {
  v1::Scenario s = Scenario("supply_circle");
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
  ASSERT_TRUE(e.ok()) << e.status();
  shipctl::v1::MpcConfig* m = s.mutable_controller()->mutable_mpc();
  *m->mutable_q() = e->controller().mpc().q();
  *m->mutable_r() = e->controller().mpc().r();
  m->set_course_fade_speed_mps(e->controller().mpc().course_fade_speed_mps());
  s.mutable_controller()->mutable_estimator()->set_slope_time_constant_s(
      e->controller().estimator().slope_time_constant_s());
  ExpectSimilar(s, 1.0 / 40, 1e-4);
}

// The defaults sized by the vessel: the supply vessel (76 m) as a 1.9 m
// model and as a 150 m ship, each on its scaled circle, with the defaults.
TEST(FroudeScalingTest, TheDefaultsTrackAScaledHullAsTheOriginal) {
  const v1::Scenario s = Scenario("supply_circle");
  ExpectSimilar(s, 1.0 / 40, 1e-4);
  ExpectSimilar(s, 2, 1e-4);
}

// The same with the EKF on noisy poses (GNSS 1 m, compass 0.5 deg, a 0.3 m/s
// current and wave drift). Its figures of the sensors and of the sea are not
// the hull's and have no similar default: the sensors' sigmas are the
// scenario's, and the current's noises (0.003 m/s per sqrt(s), 0.2 m/s
// initially, the defaults) are written out so that they scale; the rest is
// sized by the vessel. Within 1e-3, not 1e-4: measured 1.4e-4 of position
// RMS. A suspect, not checked: ekf.initial_disturbance_sigma is one figure
// for a force and a moment, sized by the larger of the two bounds' scales,
// which are not the same bound on a hull 40x smaller (it shapes only the
// start).
TEST(FroudeScalingTest, TheEkfsDefaultsTrackAScaledHullAsTheOriginal) {
  v1::Scenario s = Scenario("supply_noisy");
  shipctl::v1::EkfConfig* ekf = s.mutable_controller()->mutable_ekf();
  ekf->set_current_process_sigma(0.003);
  ekf->set_initial_current_sigma_mps(0.2);
  ExpectSimilar(s, 1.0 / 40, 1e-3);
}

}  // namespace
}  // namespace shipctl::sim
