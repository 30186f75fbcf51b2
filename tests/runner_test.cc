// The closed-loop runner, in-process, on a shortened paper scenario: the
// JSON report, determinism, step counts, the CSV.
#include "sim/runner.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "google/protobuf/util/message_differencer.h"
#include <gtest/gtest.h>

#include "sim/control_link.h"
#include "sim/scenario.h"

namespace shipctl::sim {
namespace {

using google::protobuf::Struct;
using google::protobuf::Value;

// The paper scenario cut to 150 s, scored from 100 s.
v1::Scenario ShortPaper(double duration = 150.0) {
  absl::StatusOr<v1::Scenario> s =
      LoadScenarioFile(std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios/paper.textproto");
  EXPECT_TRUE(s.ok()) << s.status();
  s->set_duration_s(duration);
  s->set_metrics_start_s(100);
  absl::StatusOr<v1::Scenario> e = EffectiveScenario(*s);
  EXPECT_TRUE(e.ok()) << e.status();
  return *e;
}

RunResult RunScenario(const v1::Scenario& s, const RunOptions& options = {}) {
  std::unique_ptr<ControlLink> link = MakeInProcessLink();
  EXPECT_FALSE(link->remote());
  absl::StatusOr<RunResult> r = RunClosedLoop(s, *link, options);
  EXPECT_TRUE(r.ok()) << r.status();
  return r.ok() ? *std::move(r) : RunResult();
}

Struct ParseJson(const std::string& json) {
  Struct st;
  const auto status = google::protobuf::util::JsonStringToMessage(json, &st);
  EXPECT_TRUE(status.ok()) << status.ToString() << "\n" << json;
  return st;
}

const Value& Field(const Struct& st, const std::string& key) {
  static const Value kMissing;
  auto it = st.fields().find(key);
  if (it == st.fields().end()) {
    ADD_FAILURE() << "report has no key " << key;
    return kMissing;
  }
  return it->second;
}

void ExpectNumber(const Struct& st, const std::string& key) {
  const Value& v = Field(st, key);
  EXPECT_EQ(v.kind_case(), Value::kNumberValue) << key;
  EXPECT_TRUE(std::isfinite(v.number_value())) << key;
}

void ExpectObjectOfNumbers(const Struct& st, const std::string& key,
                           const std::vector<std::string>& members) {
  const Value& v = Field(st, key);
  ASSERT_EQ(v.kind_case(), Value::kStructValue) << key;
  for (const std::string& m : members) ExpectNumber(v.struct_value(), m);
}

void ExpectSameMetrics(const TrackingMetrics& a, const TrackingMetrics& b, const std::string& w) {
  auto same = [&](const RmsMax& x, const RmsMax& y, const char* what) {
    EXPECT_EQ(x.rms(), y.rms()) << w << " " << what;
    EXPECT_EQ(x.max(), y.max()) << w << " " << what;
    EXPECT_EQ(x.count(), y.count()) << w << " " << what;
  };
  same(a.position_error_m, b.position_error_m, "position");
  same(a.heading_error_deg, b.heading_error_deg, "heading");
  for (int c = 0; c < 2; ++c) {
    same(a.disturbance_error[c], b.disturbance_error[c], "d error");
    same(a.disturbance[c], b.disturbance[c], "d");
  }
  for (int c = 0; c < 3; ++c) same(a.velocity_error[c], b.velocity_error[c], "nu error");
  EXPECT_EQ(a.bound_violations, b.bound_violations) << w;
  EXPECT_EQ(a.fallbacks, b.fallbacks) << w;
  EXPECT_EQ(a.steps, b.steps) << w;
}

TEST(RunnerTest, ReportHasTheKeysOfIssue4Item7) {
  const RunResult r = RunScenario(ShortPaper());
  const Struct st = ParseJson(ReportJson(r));
  for (const std::string suffix : {"", "_all"}) {
    ExpectNumber(st, "position_rms_m" + suffix);
    ExpectNumber(st, "position_max_m" + suffix);
    ExpectNumber(st, "heading_rms_deg" + suffix);
    ExpectNumber(st, "bound_violations" + suffix);
    ExpectNumber(st, "steps" + suffix);
    ExpectObjectOfNumbers(st, "disturbance_rms_error" + suffix, {"surge_n", "yaw_nm"});
    ExpectObjectOfNumbers(st, "disturbance_rms" + suffix, {"surge_n", "yaw_nm"});
    ExpectObjectOfNumbers(st, "velocity_rms_error" + suffix, {"u_mps", "v_mps", "r_radps"});
    ExpectObjectOfNumbers(st, "step_time_us" + suffix, {"p50", "p99", "max"});
    // rtt_us is for remote runs only.
    EXPECT_EQ(st.fields().count("rtt_us" + suffix), 0u) << suffix;
  }
  const Value& c = Field(st, "controller");
  ASSERT_EQ(c.kind_case(), Value::kStructValue);
  EXPECT_EQ(Field(c.struct_value(), "kind").string_value(), "mpc");
  EXPECT_EQ(Field(c.struct_value(), "mode").string_value(), "ltv");
  EXPECT_EQ(Field(c.struct_value(), "observer").string_value(), "direct");
  EXPECT_EQ(Field(c.struct_value(), "solver").string_value(), "qp");

  // The numbers are those of the run.
  EXPECT_EQ(Field(st, "steps").number_value(), static_cast<double>(r.window.steps));
  EXPECT_EQ(Field(st, "steps_all").number_value(), static_cast<double>(r.all.steps));
  EXPECT_EQ(Field(st, "position_rms_m").number_value(), r.window.position_error_m.rms());
  EXPECT_EQ(Field(st, "position_max_m_all").number_value(), r.all.position_error_m.max());
  EXPECT_EQ(Field(st, "metrics_start_s").number_value(), 100.0);
  EXPECT_EQ(Field(st, "scenario").string_value(), "paper");
  // The effective configuration is embedded.
  const Value& cfg = Field(st, "effective_config");
  ASSERT_EQ(cfg.kind_case(), Value::kStructValue);
  EXPECT_EQ(Field(Field(cfg.struct_value(), "mpc").struct_value(), "horizon").number_value(), 20.0);

  EXPECT_FALSE(MetricsTable(r).empty());
}

TEST(RunnerTest, StepCountsAndWindow) {
  const RunResult r = RunScenario(ShortPaper());
  // t = 0, 0.5, ..., 150: duration / Ta + 1 samples; the window t >= 100 has 101.
  EXPECT_EQ(r.all.steps, 301);
  EXPECT_EQ(r.window.steps, 101);
  EXPECT_EQ(r.all.position_error_m.count(), 301);
  EXPECT_EQ(r.window.position_error_m.count(), 101);
  EXPECT_FALSE(r.remote);
  EXPECT_EQ(r.session_id, "in-process");
  EXPECT_EQ(r.effective_config.mpc().horizon(), 20u);
  // A duration that is not a multiple of Ta: the last sample is at or before it.
  v1::Scenario s = ShortPaper(10.2);
  s.set_metrics_start_s(0);
  EXPECT_EQ(RunScenario(s).all.steps, 21);
}

TEST(RunnerTest, PaperScenarioIsTrackedWithinBounds) {
  const RunResult r = RunScenario(ShortPaper());
  EXPECT_EQ(r.all.bound_violations, 0);
  EXPECT_EQ(r.all.fallbacks, 0);
  // From 10 m off the path at rest, on the straight line after 100 s.
  EXPECT_LT(r.window.position_error_m.max(), 1.0);
  EXPECT_LT(r.window.heading_error_deg.rms(), 2.0);
  EXPECT_GT(r.all.position_error_m.max(), 9.0);  // the initial 10 m offset is scored
  // The paper disturbance is present and estimated.
  EXPECT_GT(r.window.disturbance[1].rms(), 1e4);
  EXPECT_LT(r.window.disturbance_error[1].rms(), 0.5 * r.window.disturbance[1].rms());
}

TEST(RunnerTest, TwoRunsGiveIdenticalMetrics) {
  const v1::Scenario s = ShortPaper();
  const RunResult a = RunScenario(s), b = RunScenario(s);
  ExpectSameMetrics(a.window, b.window, "window");
  ExpectSameMetrics(a.all, b.all, "all");
  // And the report is identical except wall-clock times.
  Struct ja = ParseJson(ReportJson(a)), jb = ParseJson(ReportJson(b));
  for (Struct* j : {&ja, &jb}) {
    for (const char* k : {"step_time_us", "step_time_us_all", "wall_time_s"}) {
      j->mutable_fields()->erase(k);
    }
  }
  std::string diff;
  google::protobuf::util::MessageDifferencer md;
  md.ReportDifferencesToString(&diff);
  EXPECT_TRUE(md.Compare(ja, jb)) << diff;
  EXPECT_GT(ja.fields_size(), 20);
}

TEST(RunnerTest, WritesOneCsvRowPerStep) {
  RunOptions o;
  o.csv_path = ::testing::TempDir() + "/runner_test.csv";
  v1::Scenario s = ShortPaper(20.0);
  const RunResult r = RunScenario(s, o);
  std::ifstream in(o.csv_path);
  ASSERT_TRUE(in.good());
  std::string line;
  int lines = 0;
  std::getline(in, line);
  EXPECT_EQ(line.rfind("t,x,y,psi,", 0), 0u) << line;
  const size_t columns = std::count(line.begin(), line.end(), ',') + 1;
  while (std::getline(in, line)) {
    ++lines;
    EXPECT_EQ(static_cast<size_t>(std::count(line.begin(), line.end(), ',')) + 1, columns) << line;
  }
  EXPECT_EQ(lines, r.all.steps);
  std::remove(o.csv_path.c_str());

  o.csv_path = "/nonexistent-dir/x.csv";
  std::unique_ptr<ControlLink> link = MakeInProcessLink();
  EXPECT_FALSE(RunClosedLoop(s, *link, o).ok());
}

}  // namespace
}  // namespace shipctl::sim
