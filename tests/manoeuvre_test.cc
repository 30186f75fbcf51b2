// The open-loop zig-zag manoeuvre (sim/manoeuvre.h): the yaw moment flips
// when the measured heading passes the base heading +- the switch angle, the
// surge force steps between phases, bad phases are refused, and an open-loop
// scenario runs without a controller session and logs what ship_identify reads.
#include "sim/manoeuvre.h"

#include <unistd.h>

#include <cmath>
#include <numbers>
#include <string>

#include "absl/strings/str_split.h"
#include "common/file.h"
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim/control_link.h"
#include "sim/identification_log.h"
#include "sim/runner.h"
#include "sim/scenario.h"

namespace shipctl::sim {
namespace {

using ::testing::HasSubstr;

constexpr double kDeg = std::numbers::pi / 180;

v1::Manoeuvre TwoPhases() {
  v1::Manoeuvre m;
  v1::ZigZagPhase* straight = m.add_phases();
  straight->set_surge_n(1e5);
  v1::ZigZagPhase* zigzag = m.add_phases();
  zigzag->set_start_s(10);
  zigzag->set_surge_n(1.5e5);
  zigzag->set_yaw_nm(2e5);
  zigzag->set_switch_heading_deg(10);
  return m;
}

TEST(ManoeuvreTest, SwitchesOnTheMeasuredHeading) {
  absl::StatusOr<ZigZagManoeuvre> m = ZigZagManoeuvre::Create(TwoPhases());
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->Input(0, 0.3), control::Vector2d(1e5, 0));
  // The zig-zag's base heading is the one measured at its start (0.3 rad).
  EXPECT_EQ(m->Input(10, 0.3), control::Vector2d(1.5e5, 2e5));
  EXPECT_EQ(m->Input(11, 0.3 + 9.9 * kDeg), control::Vector2d(1.5e5, 2e5));
  EXPECT_EQ(m->Input(12, 0.3 + 10.01 * kDeg), control::Vector2d(1.5e5, -2e5));
  // A missing sample keeps the input.
  EXPECT_EQ(m->Input(13, std::nullopt), control::Vector2d(1.5e5, -2e5));
  EXPECT_EQ(m->Input(14, 0.3 - 9.9 * kDeg), control::Vector2d(1.5e5, -2e5));
  EXPECT_EQ(m->Input(15, 0.3 - 10.01 * kDeg), control::Vector2d(1.5e5, 2e5));
}

TEST(ManoeuvreTest, UnwrapsTheCompassHeading) {
  v1::Manoeuvre z = TwoPhases();
  z.mutable_phases(1)->set_start_s(0);
  z.mutable_phases()->DeleteSubrange(0, 1);
  absl::StatusOr<ZigZagManoeuvre> m = ZigZagManoeuvre::Create(z);
  ASSERT_TRUE(m.ok()) << m.status();
  // Base pi - 5 deg; + 6 deg is measured as -pi + 1 deg, which has turned 6 deg, not -354.
  EXPECT_EQ(m->Input(0, std::numbers::pi - 5 * kDeg)[1], 2e5);
  EXPECT_EQ(m->Input(1, -std::numbers::pi + 1 * kDeg)[1], 2e5);
  EXPECT_EQ(m->Input(2, -std::numbers::pi + 5.01 * kDeg)[1], -2e5);
}

TEST(ManoeuvreTest, RefusesBadPhases) {
  auto error = [](const v1::Manoeuvre& m) {
    absl::StatusOr<ZigZagManoeuvre> z = ZigZagManoeuvre::Create(m);
    EXPECT_FALSE(z.ok());
    EXPECT_EQ(z.status().code(), absl::StatusCode::kInvalidArgument);
    return std::string(z.status().message());
  };
  EXPECT_EQ(error(v1::Manoeuvre()), "manoeuvre: no phase");
  v1::Manoeuvre m = TwoPhases();
  m.mutable_phases(0)->set_start_s(1);
  EXPECT_EQ(error(m), "manoeuvre: phase 0: the first phase must start at 0");
  m = TwoPhases();
  m.mutable_phases(1)->set_start_s(0);
  EXPECT_EQ(error(m), "manoeuvre: phase 1: start_s must increase");
  m = TwoPhases();
  m.mutable_phases(1)->set_switch_heading_deg(0);
  EXPECT_EQ(error(m), "manoeuvre: phase 1: switch_heading_deg must be in (0, 180) for a zig-zag");
  m = TwoPhases();
  m.mutable_phases(1)->set_yaw_nm(-1e5);
  EXPECT_EQ(error(m), "manoeuvre: phase 1: yaw_nm is the zig-zag's magnitude and must be >= 0");
  m = TwoPhases();
  m.mutable_phases(1)->set_yaw_nm(std::nan(""));
  EXPECT_EQ(error(m), "manoeuvre: phase 1: a value is not finite");
}

// sim/scenarios/zigzag.textproto, cut to 200 s: no session, one CSV row per
// step whose identification columns hold the measured pose and the input.
TEST(ManoeuvreTest, TheZigZagScenarioRunsOpenLoopAndLogsForIdentification) {
  absl::StatusOr<v1::Scenario> s =
      LoadScenarioFile(std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios/zigzag.textproto");
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_FALSE(s->has_path());
  s->set_duration_s(200);
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(*s);
  ASSERT_TRUE(e.ok()) << e.status();
  RunOptions o;
  o.csv_path = ::testing::TempDir() + "/manoeuvre_test." + std::to_string(::getpid()) + ".csv";
  std::unique_ptr<ControlLink> link = MakeInProcessLink();
  absl::StatusOr<RunResult> r = RunClosedLoop(*e, *link, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->session_id.empty());
  EXPECT_EQ(r->all.steps, 401);
  absl::StatusOr<std::string> text = ReadFile(o.csv_path);
  ASSERT_TRUE(text.ok());
  absl::StatusOr<std::vector<control::IdentificationSample>> log = ParseIdentificationCsv(*text);
  ASSERT_TRUE(log.ok()) << log.status();
  ASSERT_EQ(log->size(), 401u);
  EXPECT_EQ((*log)[0].tau, control::Vector2d(1e5, 0));
  EXPECT_EQ((*log)[120].t, 60.0);
  EXPECT_EQ((*log)[120].tau, control::Vector2d(1e5, 1e5));  // the 10/10 zig-zag's first leg
  int flips = 0;
  for (size_t i = 121; i < log->size(); ++i) flips += (*log)[i].tau[1] != (*log)[i - 1].tau[1];
  EXPECT_GE(flips, 2);
  // The logged pose is the measured one: noise of the scenario's 0.05 m.
  const std::vector<std::string> lines = absl::StrSplit(*text, '\n');
  const std::vector<std::string> row = absl::StrSplit(lines[201], ',');  // the true state first
  const double dx = (*log)[200].pose[0] - std::stod(row[1]);
  EXPECT_NE(dx, 0.0);
  EXPECT_LT(std::abs(dx), 0.5);
  std::remove(o.csv_path.c_str());
}

}  // namespace
}  // namespace shipctl::sim
