// The EKF with its default, adaptive measurement noise (no noise figure
// given), closed loop in-process on the paper scenario: with clean poses it
// tracks within 2x of the direct observer and its disturbance estimate is
// worth reporting (RMS error within 25 % of the disturbance's RMS per
// channel); with 1 m / 0.5 deg poses it tracks within 1.1x of the EKF given
// the true sigmas (three seeds).
#include <cstdio>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "sim/runner.h"
#include "sim/scenario.h"
#include "tests/testing/closed_loop.h"

namespace shipctl::sim {
namespace {

using test_support::RepoScenarioOrFail;
using test_support::RunInProcessOrFail;

// The scenario with the EKF and no measurement-noise figure.
v1::Scenario AdaptiveEkf(v1::Scenario s) {
  s.mutable_controller()->set_observer(shipctl::v1::OBSERVER_KIND_EKF);
  s.mutable_controller()->mutable_ekf()->clear_position_sigma_m();
  s.mutable_controller()->mutable_ekf()->clear_heading_sigma_deg();
  return s;
}

TEST(EkfAdaptiveNoiseTest, NoSigmaGivenIsAdaptive) {
  absl::StatusOr<v1::Scenario> e =
      EffectiveScenario(AdaptiveEkf(RepoScenarioOrFail("paper.textproto")));
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->controller().ekf().measurement_noise(),
            shipctl::v1::MEASUREMENT_NOISE_MODE_ADAPTIVE);
  e = EffectiveScenario(RepoScenarioOrFail("paper_noisy.textproto"));
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->controller().ekf().measurement_noise(), shipctl::v1::MEASUREMENT_NOISE_MODE_FIXED);
}

TEST(EkfAdaptiveNoiseTest, CleanPosesTrackNearTheDirectObserverWithAUsefulDisturbance) {
  const v1::Scenario direct = RepoScenarioOrFail("paper.textproto");
  const RunResult d = RunInProcessOrFail(direct), a = RunInProcessOrFail(AdaptiveEkf(direct));
  ASSERT_GT(a.window.steps, 1000);
  EXPECT_EQ(a.window.bound_violations, 0);
  EXPECT_EQ(a.all.estimate_resets, 0);
  EXPECT_EQ(a.all.pose_rejections, 0);
  const double ra = a.window.position_error_m.rms(), rd = d.window.position_error_m.rms();
  const double surge = a.window.disturbance_error[0].rms() / a.window.disturbance[0].rms();
  const double yaw = a.window.disturbance_error[1].rms() / a.window.disturbance[1].rms();
  std::printf(
      "clean: position RMS adaptive EKF %.4f m, direct %.4f m (ratio %.2f); d_hat error "
      "surge %.1f %%, yaw %.1f %%\n",
      ra, rd, ra / rd, 100 * surge, 100 * yaw);
  EXPECT_LE(ra, 2.0 * rd);
  EXPECT_LE(surge, 0.25);
  EXPECT_LE(yaw, 0.25);
}

TEST(EkfAdaptiveNoiseTest, NoisyPosesTrackAsWithTheTrueSigma) {
  const v1::Scenario fixed = RepoScenarioOrFail("paper_noisy.textproto");
  ASSERT_EQ(fixed.controller().ekf().position_sigma_m(), 1.0);  // the sensor's sigmas
  ASSERT_EQ(fixed.controller().ekf().heading_sigma_deg(), 0.5);
  for (const int seed : {1, 2, 3}) {
    v1::Scenario f = fixed;
    f.set_seed(seed);
    const RunResult rf = RunInProcessOrFail(f), ra = RunInProcessOrFail(AdaptiveEkf(f));
    ASSERT_GT(ra.window.steps, 1000);
    EXPECT_EQ(ra.window.bound_violations, 0);
    EXPECT_EQ(ra.all.estimate_resets, 0);
    const double a = ra.window.position_error_m.rms(), b = rf.window.position_error_m.rms();
    std::printf("noisy seed %d: position RMS adaptive %.4f m, true sigma %.4f m (ratio %.3f)\n",
                seed, a, b, a / b);
    EXPECT_LE(a, 1.1 * b) << "seed " << seed;
  }
}

}  // namespace
}  // namespace shipctl::sim
