// sim/scenarios/gnss_outliers.textproto: occasional 20-50 m GNSS fixes and
// short bursts of them, closed loop in-process. The session must reject the
// outliers and track as well as on the same scenario without them (position
// RMS within 1.2x), with no estimate reset and no bound violation. Also the
// sensor model's outlier bursts themselves (counts, sizes, independence of
// the noise sequence).
#include <cmath>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "sim/runner.h"
#include "sim/scenario.h"
#include "sim/sensors.h"
#include "tests/testing/closed_loop.h"

namespace shipctl::sim {
namespace {

using test_support::RepoScenarioOrFail;
using test_support::RunInProcessOrFail;

TEST(GnssOutliersScenarioTest, TracksAsWellAsWithoutOutliers) {
  const v1::Scenario with = RepoScenarioOrFail("gnss_outliers.textproto");
  v1::Scenario without = with;
  without.mutable_sensors()->set_outlier_probability(0);
  const RunResult a = RunInProcessOrFail(with), b = RunInProcessOrFail(without);
  ASSERT_GT(a.all.steps, 1000);
  EXPECT_EQ(a.all.steps, b.all.steps);
  // The outliers were there and were rejected; none reset the estimates.
  EXPECT_GE(a.all.pose_rejections, 20);
  EXPECT_EQ(b.all.pose_rejections, 0);
  EXPECT_EQ(a.all.estimate_resets, 0);
  EXPECT_EQ(a.all.bound_violations, 0);
  const double ra = a.window.position_error_m.rms(), rb = b.window.position_error_m.rms();
  std::printf(
      "position RMS with outliers %.4f m, without %.4f m (ratio %.3f); %lld fixes "
      "rejected\n",
      ra, rb, ra / rb, static_cast<long long>(a.all.pose_rejections));
  EXPECT_LE(ra, 1.2 * rb);
  EXPECT_LE(a.window.position_error_m.max(), 1.2 * b.window.position_error_m.max() + 0.05);
}

TEST(GnssOutliersScenarioTest, SensorBurstsHaveTheConfiguredSizeAndLeaveTheNoiseAlone) {
  PoseSensorParams clean;
  clean.gnss_sigma_m = 1.0;
  PoseSensorParams dirty = clean;
  dirty.outlier_probability = 0.05;
  dirty.outlier_min_m = 20;
  dirty.outlier_max_m = 50;
  dirty.outlier_burst_max_samples = 4;
  absl::StatusOr<PoseSensor> a = PoseSensor::Create(clean, 7), b = PoseSensor::Create(dirty, 7);
  ASSERT_TRUE(a.ok() && b.ok());
  int outliers = 0, run = 0, longest = 0, runs = 0;
  for (int k = 1; k <= 4000; ++k) {
    const double t = 0.5 * k;
    const control::PoseMeasurement za = *a->Measure(t, control::Vector3d(t, 0, 0));
    const control::PoseMeasurement zb = *b->Measure(t, control::Vector3d(t, 0, 0));
    const double off = std::hypot(zb.pose[0] - za.pose[0], zb.pose[1] - za.pose[1]);
    if (off == 0) {
      run = 0;
      continue;
    }
    ++outliers;
    if (run == 0) ++runs;
    longest = std::max(longest, ++run);
    EXPECT_GE(off, 20 - 1e-9);
    EXPECT_LE(off, 50 + 1e-9);
  }
  // About 4000 x 0.05 bursts of 2.5 samples on average, less the overlap.
  EXPECT_GT(outliers, 200);
  EXPECT_LT(outliers, 600);
  // Bursts of 1..4 (2.5 on average); runs are longer only where bursts
  // follow each other.
  EXPECT_GE(longest, 4);
  EXPECT_GT(static_cast<double>(outliers) / runs, 2.0);
  EXPECT_LT(static_cast<double>(outliers) / runs, 3.5);

  PoseSensorParams bad = dirty;
  bad.outlier_min_m = 60;
  EXPECT_EQ(PoseSensor::Create(bad, 1).status().code(), absl::StatusCode::kInvalidArgument);
  bad = dirty;
  bad.outlier_probability = 1.5;
  EXPECT_EQ(PoseSensor::Create(bad, 1).status().code(), absl::StatusCode::kInvalidArgument);
  bad = dirty;
  bad.outlier_burst_max_samples = 0;
  EXPECT_EQ(PoseSensor::Create(bad, 1).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl::sim
