// System identification (control/system_identification.h) on logs that the
// simulator writes in process: open-loop zig-zags with surge steps (sim
// Manoeuvre) of the vessel profiles in sim/vessels, pose noise 0.05 m and
// 0.2 deg, logged as ship_sim --csv logs them and read back as ship_identify
// reads them. Recovery of the parameters, the closed-loop tracking of the
// LTV MPC whose nominal model is the identified one, and each bad log's error.
#include "control/system_identification.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "common/file.h"
#include "common/text_proto.h"
#include "config/config_convert.h"
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "shipctl/sim/v1/vessel.pb.h"
#include "sim/control_link.h"
#include "sim/identification_log.h"
#include "sim/runner.h"
#include "sim/scenario.h"
#include "tests/testing/temp_dir.h"

namespace shipctl::control {
namespace {

using ::testing::HasSubstr;

sim::v1::VesselProfile LoadVessel(const std::string& name) {
  sim::v1::VesselProfile v;
  const absl::Status s = ReadTextProtoFile(
      std::string(SHIPCTL_SOURCE_DIR) + "/sim/vessels/" + name + ".textproto", &v);
  EXPECT_TRUE(s.ok()) << s;
  return v;
}

ShipParams TrueShip(const sim::v1::VesselProfile& v) {
  absl::StatusOr<ShipParams> p = ToShipParams(v.ship());
  EXPECT_TRUE(p.ok()) << p.status();
  return p.ok() ? *p : ShipParams();
}

// The surge force that holds the speed u (> 0) in steady straight motion.
double SurgeFor(const ShipParams& p, double u) { return p.d11 * u + p.du_quad * u * u; }

// An identification run sized by the vessel: six phases, each 4 of the
// vessel's slowest time constants long (at least 300 samples), at surge
// forces for 0.5 .. 1.3 x its cruise speed, the first straight (the surge
// transient from rest), then 10/10 and 20/20 zig-zags at 30 .. 80 % of
// its yaw bound.
sim::v1::Scenario ZigZagScenario(const sim::v1::VesselProfile& v, uint64_t seed) {
  const ShipParams p = TrueShip(v);
  const double ta = v.sample_time_s();
  const double slowest = std::max(p.m11 / p.d11, p.m33 / p.d33);
  const double phase_s = std::max(4 * slowest, 300 * ta);
  const double speed[] = {0.8, 1.0, 1.3, 0.6, 1.15, 0.5};
  const double yaw[] = {0, 0.3, 0.6, 0.45, 0.8, 0.5};
  const double switch_deg[] = {0, 10, 20, 10, 20, 10};
  sim::v1::Scenario s;
  s.set_name("zigzag_" + v.name());
  s.set_seed(seed);
  s.set_duration_s(6 * phase_s);
  s.set_metrics_start_s(0);
  *s.mutable_plant() = v.ship();
  s.mutable_sensors()->set_gnss_sigma_m(0.05);
  s.mutable_sensors()->set_compass_sigma_deg(0.2);
  auto* c = s.mutable_controller();
  c->set_sample_time_s(ta);
  *c->mutable_bounds() = v.bounds();
  *c->mutable_ship() = v.ship();
  for (int i = 0; i < 6; ++i) {
    sim::v1::ZigZagPhase* ph = s.mutable_manoeuvre()->add_phases();
    ph->set_start_s(i * phase_s);
    ph->set_surge_n(
        std::min(SurgeFor(p, speed[i] * v.cruise_speed_mps()), 0.95 * v.bounds().max().surge_n()));
    ph->set_yaw_nm(yaw[i] * v.bounds().max().yaw_nm());
    ph->set_switch_heading_deg(switch_deg[i]);
  }
  return s;
}

// Runs an open-loop scenario in process and reads its CSV back as ship_identify does.
std::vector<IdentificationSample> RunLog(const sim::v1::Scenario& scenario) {
  absl::StatusOr<sim::v1::Scenario> e = sim::EffectiveScenario(scenario);
  EXPECT_TRUE(e.ok()) << e.status();
  if (!e.ok()) return {};
  sim::RunOptions o;
  // A directory of its own: ctest runs this binary's tests in parallel.
  const test_support::TempDir dir("system_identification");
  o.csv_path = dir.path() + "/" + scenario.name() + ".csv";
  std::unique_ptr<sim::ControlLink> link = sim::MakeInProcessLink();
  absl::StatusOr<sim::RunResult> r = sim::RunClosedLoop(*e, *link, o);
  EXPECT_TRUE(r.ok()) << r.status();
  absl::StatusOr<std::string> text = ReadFile(o.csv_path);
  EXPECT_TRUE(text.ok()) << text.status();
  if (!text.ok()) return {};
  absl::StatusOr<std::vector<IdentificationSample>> log = sim::ParseIdentificationCsv(*text);
  EXPECT_TRUE(log.ok()) << log.status();
  std::remove(o.csv_path.c_str());
  return log.ok() ? *log : std::vector<IdentificationSample>{};
}

void ExpectWithin(const ShipParams& got, const ShipParams& want, int first, int last,
                  double tolerance, const std::string& what) {
  for (int i = first; i < last; ++i) {
    const double w = IdentifiedParameter(want, i), g = IdentifiedParameter(got, i);
    EXPECT_NEAR(g, w, tolerance * std::abs(w))
        << what << ": " << IdentifiedParameterName(i) << " identified " << g << ", true " << w;
  }
}

// The LTV MPC (direct observer, exact poses) on a line of 15 lengths then a
// half circle of radius 5 lengths at the vessel's cruise speed, against the
// vessel's true plant under a wave-drift disturbance, with `nominal` as the
// controller's model and the weights the true ship's configuration derives.
// Position RMS after the first quarter of the run.
double ClosedLoopRms(const sim::v1::VesselProfile& v, const ShipParams& nominal) {
  const double l = v.length_m(), speed = v.cruise_speed_mps();
  sim::v1::Scenario s;
  s.set_name("tracking_" + v.name());
  s.set_seed(7);
  s.mutable_initial_pose()->set_y_m(0.1 * l);
  auto* path = s.mutable_path();
  path->mutable_start();
  path->add_segments()->mutable_line()->set_length_m(15 * l);
  path->mutable_segments(0)->mutable_line()->set_speed_mps(speed);
  auto* arc = path->add_segments()->mutable_arc();
  arc->set_radius_m(5 * l);
  arc->set_turn_angle_rad(std::numbers::pi);
  arc->set_speed_mps(speed);
  s.set_duration_s((15 * l + 5 * l * std::numbers::pi) / speed);
  s.set_metrics_start_s(0.25 * s.duration_s());
  *s.mutable_plant() = v.ship();
  auto* drift = s.add_disturbances()->mutable_wave_drift();
  drift->set_time_constant_s(20 * v.sample_time_s());
  drift->mutable_sigma()->set_surge_n(0.03 * v.bounds().max().surge_n());
  drift->mutable_sigma()->set_yaw_nm(0.1 * v.bounds().max().yaw_nm());
  shipctl::v1::ControllerConfig c;
  c.set_kind(shipctl::v1::CONTROLLER_KIND_MPC);
  c.set_sample_time_s(v.sample_time_s());
  *c.mutable_bounds() = v.bounds();
  *c.mutable_ship() = v.ship();
  c.mutable_mpc()->set_linearization(shipctl::v1::LINEARIZATION_MODE_LTV);
  c.mutable_mpc()->set_solver(shipctl::v1::SOLVER_KIND_QP);
  c.mutable_mpc()->set_horizon(20);
  c.mutable_mpc()->set_control_horizon(5);
  c.set_observer(shipctl::v1::OBSERVER_KIND_DIRECT);
  absl::StatusOr<shipctl::v1::ControllerConfig> effective = EffectiveControllerConfig(c);
  EXPECT_TRUE(effective.ok()) << effective.status();
  if (!effective.ok()) return -1;
  *s.mutable_controller() = *effective;
  *s.mutable_controller()->mutable_ship() = FromShipParams(nominal);
  absl::StatusOr<sim::v1::Scenario> e = sim::EffectiveScenario(s);
  EXPECT_TRUE(e.ok()) << e.status();
  if (!e.ok()) return -1;
  std::unique_ptr<sim::ControlLink> link = sim::MakeInProcessLink();
  absl::StatusOr<sim::RunResult> r = sim::RunClosedLoop(*e, *link, {});
  EXPECT_TRUE(r.ok()) << r.status();
  if (!r.ok()) return -1;
  EXPECT_EQ(r->window.fallbacks, 0);
  return r->window.position_error_m.rms();
}

struct Case {
  std::string vessel;
  IdentifiedModel model;
  // The full-model terms the log identifies to 10 % (the others are checked
  // against their standard errors).
  std::vector<int> identified_extra;
};

class RecoveryTest : public ::testing::TestWithParam<Case> {};

// Parameters within 10 % of the truth, every estimate within 4 standard
// errors of it plus 1 % (the standard errors mean what they say), the
// held-out pose error at the noise level, and the identified model's
// closed-loop tracking within 1.2x of the true model's.
TEST_P(RecoveryTest, RecoversTheVesselAndTracksWithIt) {
  const Case& c = GetParam();
  const sim::v1::VesselProfile v = LoadVessel(c.vessel);
  const ShipParams truth = TrueShip(v);
  const std::vector<IdentificationSample> log = RunLog(ZigZagScenario(v, 3));
  ASSERT_GT(log.size(), 500u);
  IdentificationOptions o;
  o.model = c.model;
  absl::StatusOr<IdentificationResult> r = IdentifyShip(log, o);
  ASSERT_TRUE(r.ok()) << r.status();
  const int count = c.model == IdentifiedModel::kFull ? kIdentifiedParameterCount : 6;
  for (int i = 0; i < count; ++i) {
    std::printf("%s %-8s true %12.6g identified %12.6g +- %10.3g\n", c.vessel.c_str(),
                IdentifiedParameterName(i), IdentifiedParameter(truth, i),
                IdentifiedParameter(r->params, i), IdentifiedParameter(r->standard_error, i));
  }
  std::printf("%s validation RMS %.4f m %.4f deg, noise %.4f m %.4f deg\n", c.vessel.c_str(),
              r->validation_position_rms_m, r->validation_heading_rms_rad * 180 / std::numbers::pi,
              r->position_noise_m, r->heading_noise_rad * 180 / std::numbers::pi);
  ExpectWithin(r->params, truth, 0, 6, 0.10, c.vessel);
  for (int i : c.identified_extra) ExpectWithin(r->params, truth, i, i + 1, 0.10, c.vessel);
  for (int i = 0; i < count; ++i) {
    const double w = IdentifiedParameter(truth, i), g = IdentifiedParameter(r->params, i);
    const double se = IdentifiedParameter(r->standard_error, i);
    EXPECT_GT(se, 0) << IdentifiedParameterName(i);
    EXPECT_LE(std::abs(g - w), 4 * se + 0.01 * std::abs(w))
        << c.vessel << ": " << IdentifiedParameterName(i) << " identified " << g << " +- " << se
        << ", true " << w;
  }
  EXPECT_LT(r->residual_whiteness, 0.05) << c.vessel;
  std::printf("%s residual autocorrelation %.4f\n", c.vessel.c_str(), r->residual_whiteness);
  EXPECT_NEAR(r->position_noise_m, 0.05, 0.01);
  EXPECT_NEAR(r->heading_noise_rad * 180 / std::numbers::pi, 0.2, 0.04);
  // Both axes' noise is sqrt(2) x 0.05 m: a model that predicts the held-out
  // part leaves little more than that.
  EXPECT_LT(r->validation_position_rms_m, 1.5 * std::sqrt(2.0) * 0.05) << c.vessel;
  EXPECT_LT(r->validation_heading_rms_rad * 180 / std::numbers::pi, 1.5 * 0.2) << c.vessel;

  const double with_truth = ClosedLoopRms(v, truth);
  const double with_identified = ClosedLoopRms(v, r->params);
  std::printf("%s closed-loop position RMS: true model %.4f m, identified %.4f m\n",
              c.vessel.c_str(), with_truth, with_identified);
  EXPECT_GT(with_truth, 0);
  EXPECT_LE(with_identified, 1.2 * with_truth)
      << c.vessel << ": identified " << with_identified << " m, true " << with_truth << " m";
}

INSTANTIATE_TEST_SUITE_P(Vessels, RecoveryTest,
                         ::testing::Values(Case{"paper", IdentifiedModel::kDiagonal, {}},
                                           Case{"paper", IdentifiedModel::kFull, {}},
                                           // The otter's m23 and the supply vessel's d32 come out
                                           // at 15-30 % standard error from these logs: checked
                                           // against it, not to 10 %.
                                           Case{"otter", IdentifiedModel::kFull, {10, 11}},
                                           Case{"supply", IdentifiedModel::kFull, {6, 7}}),
                         [](const ::testing::TestParamInfo<Case>& info) {
                           return info.param.vessel + (info.param.model == IdentifiedModel::kFull
                                                           ? "_full"
                                                           : "_diagonal");
                         });

// The paper's zig-zag log with about a fifth of its rows dropped at random
// (irregular sample times) and a tenth of the rest without a pose.
TEST(SystemIdentificationTest, IrregularSamplesAndMissingPoses) {
  const sim::v1::VesselProfile v = LoadVessel("paper");
  std::vector<IdentificationSample> log = RunLog(ZigZagScenario(v, 5));
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> uniform(0, 1);
  std::vector<IdentificationSample> kept;
  for (size_t i = 0; i < log.size(); ++i) {
    // A row may go only where the input does not change: the row before
    // then holds the same input over the gap.
    if (i > 0 && log[i].tau == log[i - 1].tau && uniform(rng) < 0.2) continue;
    IdentificationSample s = log[i];
    if (uniform(rng) < 0.1) s.pose_valid = false;
    kept.push_back(s);
  }
  ASSERT_LT(kept.size(), log.size() * 9 / 10);
  absl::StatusOr<IdentificationResult> r = IdentifyShip(kept);
  ASSERT_TRUE(r.ok()) << r.status();
  ExpectWithin(r->params, TrueShip(v), 0, 6, 0.10, "thinned paper log");
}

// A short good log to break.
std::vector<IdentificationSample> PaperLog() {
  static const std::vector<IdentificationSample> log =
      RunLog(ZigZagScenario(LoadVessel("paper"), 9));
  return log;
}

void ExpectError(absl::Span<const IdentificationSample> log, absl::StatusCode code,
                 const std::string& message, const IdentificationOptions& o = {}) {
  absl::StatusOr<IdentificationResult> r = IdentifyShip(log, o);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), code) << r.status();
  EXPECT_THAT(std::string(r.status().message()), HasSubstr(message));
}

TEST(SystemIdentificationTest, RefusesTooFewSamples) {
  const std::vector<IdentificationSample> log = PaperLog();
  ExpectError(absl::MakeSpan(log).subspan(0, 99), absl::StatusCode::kInvalidArgument,
              "the log is too short: 99 samples with a pose (at least 100)");
  std::vector<IdentificationSample> few_poses = log;
  for (size_t i = 0; i < few_poses.size(); ++i) few_poses[i].pose_valid = i % 20 == 0;
  ExpectError(few_poses, absl::StatusCode::kInvalidArgument, "samples with a pose (at least 100)");
}

TEST(SystemIdentificationTest, RefusesTooShortADuration) {
  std::vector<IdentificationSample> log = PaperLog();
  log.resize(110);  // 54.5 s at 2 Hz
  ExpectError(log, absl::StatusCode::kInvalidArgument,
              "the log is too short: 54.5 s (at least 60 s)");
}

TEST(SystemIdentificationTest, RefusesNonFiniteValues) {
  std::vector<IdentificationSample> log = PaperLog();
  log[300].pose[1] = std::nan("");
  ExpectError(log, absl::StatusCode::kInvalidArgument,
              "sample 300 (t = 150 s) has a value that is not finite");
  log = PaperLog();
  log[40].tau[1] = std::numeric_limits<double>::infinity();
  ExpectError(log, absl::StatusCode::kInvalidArgument,
              "sample 40 (t = 20 s) has a value that is not finite");
  // A sample without a pose may carry anything there.
  log = PaperLog();
  log[300].pose[1] = std::nan("");
  log[300].pose_valid = false;
  EXPECT_TRUE(IdentifyShip(log).ok());
}

TEST(SystemIdentificationTest, RefusesTimeThatDoesNotIncrease) {
  std::vector<IdentificationSample> log = PaperLog();
  std::swap(log[200].t, log[201].t);
  ExpectError(log, absl::StatusCode::kInvalidArgument,
              "time is not strictly increasing at sample 201 (t = 100 s after 100.5 s)");
  log = PaperLog();
  log[201].t = log[200].t;
  ExpectError(log, absl::StatusCode::kInvalidArgument,
              "time is not strictly increasing at sample 201");
}

// A straight run at constant input from steady speed: nothing is excited.
TEST(SystemIdentificationTest, RefusesAStraightRunAtConstantInput) {
  const sim::v1::VesselProfile v = LoadVessel("paper");
  sim::v1::Scenario s = ZigZagScenario(v, 2);
  s.mutable_manoeuvre()->clear_phases();
  auto* ph = s.mutable_manoeuvre()->add_phases();
  ph->set_surge_n(1e5);
  s.mutable_initial_velocity()->set_u_mps(1e5 / 215e2);
  s.set_duration_s(400);
  ExpectError(RunLog(s), absl::StatusCode::kFailedPrecondition,
              "the log does not excite the model: the yaw moment is zero throughout");
}

// Surge steps without a turn: surge is excited, yaw and sway are not, and
// the error says which.
TEST(SystemIdentificationTest, RefusesALogWithoutTurnsNamingYaw) {
  const sim::v1::VesselProfile v = LoadVessel("paper");
  sim::v1::Scenario s = ZigZagScenario(v, 2);
  for (auto& ph : *s.mutable_manoeuvre()->mutable_phases()) ph.set_yaw_nm(0);
  absl::StatusOr<IdentificationResult> r = IdentifyShip(RunLog(s));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition) << r.status();
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("the log does not excite the model"));
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("m33"));
  EXPECT_THAT(std::string(r.status().message()), ::testing::Not(HasSubstr("m11")));
}

// Zig-zags at a crawl (0.05 m/s): yaw is excited, sway (driven by m11 u r)
// is not, and its standard errors say so.
TEST(SystemIdentificationTest, RefusesALogWithoutSpeedNamingSway) {
  const sim::v1::VesselProfile v = LoadVessel("paper");
  sim::v1::Scenario s = ZigZagScenario(v, 2);
  for (auto& ph : *s.mutable_manoeuvre()->mutable_phases()) ph.set_surge_n(1e3);
  absl::StatusOr<IdentificationResult> r = IdentifyShip(RunLog(s));
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition) << r.status();
  EXPECT_THAT(std::string(r.status().message()),
              HasSubstr("the log does not excite the model: the standard error exceeds 25 % of "
                        "the value for "));
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("m22 = "));
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("(sway needs turns at speed)"));
}

// The zig-zag under the paper's disturbance (up to 6e4 N m of yaw moment
// that the log does not have): a fit whose residuals are far from white.
TEST(SystemIdentificationTest, RefusesALogWithAnUnloggedDisturbance) {
  sim::v1::Scenario s = ZigZagScenario(LoadVessel("paper"), 2);
  s.add_disturbances()->mutable_paper()->set_scale(1);
  ExpectError(RunLog(s), absl::StatusCode::kFailedPrecondition,
              "the model does not explain the log: its pose residuals are correlated");
}

// The Otter's log explained by the diagonal model, which lacks its m23 and
// quadratic damping: refused, the full model is the one that fits.
TEST(SystemIdentificationTest, RefusesAModelStructureThatDoesNotFit) {
  ExpectError(RunLog(ZigZagScenario(LoadVessel("otter"), 3)), absl::StatusCode::kFailedPrecondition,
              "the model does not explain the log: its pose residuals are correlated");
}

// The yaw moment logged with the wrong sign: a negative yaw inertia and
// damping, which no ship has.
TEST(SystemIdentificationTest, RefusesANonPhysicalModel) {
  std::vector<IdentificationSample> log = PaperLog();
  for (IdentificationSample& s : log) s.tau[1] = -s.tau[1];
  ExpectError(log, absl::StatusCode::kFailedPrecondition,
              "the identified model is not physical: m33 = -");
}

TEST(SystemIdentificationTest, RefusesBadOptions) {
  const std::vector<IdentificationSample> log = PaperLog();
  IdentificationOptions o;
  o.validation_fraction = 0.9;
  ExpectError(log, absl::StatusCode::kInvalidArgument, "validation_fraction must be in [0.1, 0.5]",
              o);
  o = {};
  o.segment_s = 0;
  ExpectError(log, absl::StatusCode::kInvalidArgument, "segment_s", o);
  o = {};
  o.max_iterations = 0;
  ExpectError(log, absl::StatusCode::kInvalidArgument, "max_iterations must be >= 1", o);
  o = {};
  o.max_residual_whiteness = 0;
  ExpectError(log, absl::StatusCode::kInvalidArgument, "max_residual_whiteness must be > 0", o);
}

}  // namespace
}  // namespace shipctl::control
