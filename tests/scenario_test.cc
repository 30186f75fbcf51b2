// Scenario files (shipctl.sim.v1.Scenario as protobuf text): loading, a text
// round trip, the simulator's defaults, and clear errors.
#include "sim/scenario.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <numbers>
#include <string>

#include "google/protobuf/text_format.h"
#include "google/protobuf/util/message_differencer.h"
#include <gtest/gtest.h>

#include "tests/testing/requests.h"

namespace shipctl::sim {
namespace {

using google::protobuf::util::MessageDifferencer;

const std::string kScenarioDir = std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios";
const std::string kPaper = kScenarioDir + "/paper.textproto";

v1::Scenario LoadPaper() {
  absl::StatusOr<v1::Scenario> s = LoadScenarioFile(kPaper);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *s : v1::Scenario();
}

bool Equal(const v1::Scenario& a, const v1::Scenario& b, std::string* diff) {
  MessageDifferencer md;
  md.ReportDifferencesToString(diff);
  return md.Compare(a, b);
}

TEST(ScenarioTest, PaperScenarioLoads) {
  const v1::Scenario s = LoadPaper();
  EXPECT_EQ(s.name(), "paper");
  EXPECT_EQ(s.duration_s(), 800.0);
  EXPECT_EQ(s.initial_pose().y_m(), 10.0);
  ASSERT_EQ(s.path().segments_size(), 3);
  EXPECT_EQ(s.path().segments(0).line().length_m(), 1200.0);
  EXPECT_EQ(s.path().segments(1).arc().radius_m(), 200.0);
  EXPECT_NEAR(s.path().segments(1).arc().turn_angle_rad(), 2 * std::numbers::pi, 1e-15);
  // A full circle of radius 200 m in 325 s (docs/design.md, "Scenario").
  EXPECT_NEAR(s.path().segments(1).arc().speed_mps(), 2 * std::numbers::pi * 200 / 325, 1e-12);
  ASSERT_EQ(s.disturbances_size(), 1);
  EXPECT_TRUE(s.disturbances(0).has_paper());
  EXPECT_EQ(s.controller().mpc().linearization(), shipctl::v1::LINEARIZATION_MODE_LTV);

  absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
  ASSERT_TRUE(e.ok()) << e.status();
  absl::StatusOr<World> w = BuildWorld(*e);
  ASSERT_TRUE(w.ok()) << w.status();
  EXPECT_NE(w->plant, nullptr);
  EXPECT_NE(w->disturbance, nullptr);
  EXPECT_NE(w->sensor, nullptr);
}

TEST(ScenarioTest, EveryScenarioFileLoadsAndBuilds) {
  int n = 0;
  for (const auto& entry : std::filesystem::directory_iterator(kScenarioDir)) {
    if (entry.path().extension() != ".textproto") continue;
    ++n;
    absl::StatusOr<v1::Scenario> s = LoadScenarioFile(entry.path().string());
    ASSERT_TRUE(s.ok()) << entry.path() << ": " << s.status();
    absl::StatusOr<v1::Scenario> e = EffectiveScenario(*s);
    ASSERT_TRUE(e.ok()) << entry.path() << ": " << e.status();
    EXPECT_TRUE(BuildWorld(*e).ok()) << entry.path();
    EXPECT_FALSE(s->name().empty()) << entry.path();
  }
  EXPECT_GE(n, 1);
}

TEST(ScenarioTest, TextRoundTrip) {
  const v1::Scenario s = LoadPaper();
  std::string text;
  ASSERT_TRUE(google::protobuf::TextFormat::PrintToString(s, &text));
  absl::StatusOr<v1::Scenario> back = ParseScenario(text);
  ASSERT_TRUE(back.ok()) << back.status();
  std::string diff;
  EXPECT_TRUE(Equal(s, *back, &diff)) << diff;

  // The effective scenario round-trips too, and is a fixed point.
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
  ASSERT_TRUE(e.ok()) << e.status();
  ASSERT_TRUE(google::protobuf::TextFormat::PrintToString(*e, &text));
  back = ParseScenario(text);
  ASSERT_TRUE(back.ok()) << back.status();
  diff.clear();
  EXPECT_TRUE(Equal(*e, *back, &diff)) << diff;
  absl::StatusOr<v1::Scenario> ee = EffectiveScenario(*e);
  ASSERT_TRUE(ee.ok()) << ee.status();
  diff.clear();
  EXPECT_TRUE(Equal(*e, *ee, &diff)) << diff;
}

TEST(ScenarioTest, EffectiveScenarioFillsDefaults) {
  v1::Scenario s = LoadPaper();
  s.clear_metrics_start_s();
  s.set_rk4_substeps(0);
  s.clear_plant();
  s.clear_plant_saturation();
  s.clear_controller();
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
  ASSERT_TRUE(e.ok()) << e.status();
  ASSERT_TRUE(e->has_metrics_start_s());
  EXPECT_EQ(e->metrics_start_s(), 100.0);
  EXPECT_EQ(e->metrics_start_s(), kDefaultMetricsStartS);
  EXPECT_EQ(e->rk4_substeps(), 10u);
  EXPECT_EQ(e->rk4_substeps(), static_cast<uint32_t>(kDefaultRk4Substeps));
  // The controller's effective config, and the plant = the nominal model.
  EXPECT_EQ(e->controller().mpc().horizon(), 20u);
  EXPECT_EQ(e->controller().sample_time_s(), 0.5);
  EXPECT_EQ(e->plant().m11_kg(), 120e3);
  EXPECT_EQ(e->plant().d33_kgm2ps(), 802e4);
  EXPECT_EQ(e->plant_saturation().max().surge_n(), 2e5);
  EXPECT_EQ(e->plant_saturation().min().yaw_nm(), -3e5);

  // Explicit values, including metrics_start_s = 0 (present), are kept.
  s.set_metrics_start_s(0);
  s.set_rk4_substeps(4);
  s.mutable_plant()->set_m11_kg(150e3);
  {
    shipctl::v1::ShipParameters* ship = s.mutable_controller()->mutable_ship();
    *ship = shipctl::test_support::PapersShip();
    ship->set_d22_kgps(147e3);
  }
  e = EffectiveScenario(s);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->metrics_start_s(), 0.0);
  EXPECT_EQ(e->rk4_substeps(), 4u);
  EXPECT_EQ(e->plant().m11_kg(), 150e3);
  EXPECT_EQ(e->plant().d22_kgps(), 147e3);  // from the controller's nominal model
}

TEST(ScenarioTest, ParseErrorNamesLineAndColumn) {
  const std::string text =
      "name: \"x\"\n"
      "duration_s: 10\n"
      "  no_such_field: 3\n";
  absl::StatusOr<v1::Scenario> s = ParseScenario(text);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  // protobuf reports the position of the token where it noticed the error
  // (here the ':' after the unknown name, column 16), 1-based.
  EXPECT_NE(s.status().message().find("line 3:16"), std::string::npos) << s.status();
  EXPECT_NE(s.status().message().find("no_such_field"), std::string::npos) << s.status();
  EXPECT_EQ(s.status().message().find('\n'), std::string::npos) << "one line";

  s = ParseScenario("duration_s: \"abc\"\n");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("line 1:"), std::string::npos) << s.status();

  s = ParseScenario("path {\n  segments { line { length_m: 1 }\n");  // unbalanced
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("line "), std::string::npos) << s.status();
}

TEST(ScenarioTest, LoadErrors) {
  absl::StatusOr<v1::Scenario> s = LoadScenarioFile(kScenarioDir + "/no_such_scenario.textproto");
  EXPECT_EQ(s.status().code(), absl::StatusCode::kNotFound) << s.status();

  const std::string path = std::string(::testing::TempDir()) + "/scenario_test_bad.textproto";
  {
    FILE* f = std::fopen(path.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fputs("name: \"bad\"\nduration_s: 1 2\n", f);
    std::fclose(f);
  }
  s = LoadScenarioFile(path);
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.status().message().find(path), std::string::npos) << "names the file: " << s.status();
  EXPECT_NE(s.status().message().find("line 2:"), std::string::npos) << s.status();
  std::remove(path.c_str());
}

TEST(ScenarioTest, BadValuesAreRejected) {
  const v1::Scenario good = LoadPaper();
  auto rejected = [&](auto edit, const char* what) {
    v1::Scenario s = good;
    edit(s);
    absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
    EXPECT_EQ(e.status().code(), absl::StatusCode::kInvalidArgument) << what << ": " << e.status();
  };
  rejected([](v1::Scenario& s) { s.set_duration_s(0); }, "zero duration");
  rejected([](v1::Scenario& s) { s.set_duration_s(-10); }, "negative duration");
  rejected([](v1::Scenario& s) { s.set_duration_s(std::nan("")); }, "NaN duration");
  rejected([](v1::Scenario& s) { s.set_duration_s(std::numeric_limits<double>::infinity()); },
           "infinite duration");
  rejected([](v1::Scenario& s) { s.set_duration_s(2e6); }, "too long");
  rejected([](v1::Scenario& s) { s.set_metrics_start_s(-1); }, "negative metrics start");
  rejected([](v1::Scenario& s) { s.set_rk4_substeps(5000); }, "too many substeps");
  rejected([](v1::Scenario& s) { s.mutable_initial_pose()->set_x_m(std::nan("")); }, "NaN pose");
  rejected([](v1::Scenario& s) { s.clear_path(); }, "no path");
  rejected([](v1::Scenario& s) { s.mutable_plant()->set_m11_kg(-1); }, "negative mass");
  rejected([](v1::Scenario& s) { s.mutable_controller()->mutable_mpc()->set_horizon(300); },
           "horizon");
  rejected(
      [](v1::Scenario& s) {
        s.mutable_plant_saturation()->mutable_min()->set_surge_n(1);
        s.mutable_plant_saturation()->mutable_max()->set_surge_n(0);
      },
      "plant saturation");
  // proto3 strings must be UTF-8 (the text parser takes any bytes).
  rejected([](v1::Scenario& s) { s.set_name("bad \xff name"); }, "non-UTF-8 name");
  rejected([](v1::Scenario& s) { s.set_description("\xc3("); }, "non-UTF-8 description");
  // A sigma near DBL_MAX would make the measurement of a finite pose infinite.
  rejected([](v1::Scenario& s) { s.mutable_sensors()->set_gnss_sigma_m(2e6); }, "GNSS sigma");
  rejected([](v1::Scenario& s) { s.mutable_sensors()->set_compass_sigma_deg(1e300); },
           "compass sigma");
  rejected([](v1::Scenario& s) { s.mutable_sensors()->set_gnss_bias_sigma_m(1.1e6); },
           "GNSS bias sigma");
  rejected([](v1::Scenario& s) { s.mutable_sensors()->set_compass_bias_sigma_deg(1e7); },
           "compass bias sigma");
}

TEST(ScenarioTest, Utf8NameAndLargestSigmaAreAccepted) {
  v1::Scenario s = LoadPaper();
  s.set_name("Fähre \xe2\x86\x92 Kiel");  // valid multi-byte UTF-8
  s.mutable_sensors()->set_gnss_sigma_m(1e6);
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(s);
  EXPECT_TRUE(e.ok()) << e.status();
}

}  // namespace
}  // namespace shipctl::sim
