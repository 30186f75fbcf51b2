// Closed-loop runs in process for the tests (sim/runner.h): a scenario, its
// controller optionally overridden by protobuf text, made effective and flown
// to its end through the in-process link. Header-only over shipctl_sim: a test
// that includes it also includes "sim/runner.h" (which links the library).
#ifndef SHIPCTL_TESTS_TESTING_CLOSED_LOOP_H_
#define SHIPCTL_TESTS_TESTING_CLOSED_LOOP_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "common/text_proto.h"
#include "gtest/gtest.h"

#include "sim/control_link.h"
#include "sim/runner.h"
#include "sim/scenario.h"

namespace shipctl::test_support {

// `scenario` with `controller_text` (shipctl.v1.ControllerConfig fields as
// protobuf text, e.g. "mpc { q { x: 1 y: 1 psi: 100 } }") merged over its
// controller; InvalidArgument for text that does not parse.
inline absl::StatusOr<sim::v1::Scenario> WithControllerText(sim::v1::Scenario scenario,
                                                            const std::string& controller_text) {
  v1::ControllerConfig overrides;
  if (absl::Status parsed = ParseTextProto(controller_text, &overrides); !parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("controller text: ", parsed.message()));
  }
  scenario.mutable_controller()->MergeFrom(overrides);
  return scenario;
}

// sim::EffectiveScenario, then sim::RunClosedLoop through the in-process link.
inline absl::StatusOr<sim::RunResult> RunInProcess(const sim::v1::Scenario& scenario) {
  absl::StatusOr<sim::v1::Scenario> effective = sim::EffectiveScenario(scenario);
  if (!effective.ok()) return effective.status();
  std::unique_ptr<sim::ControlLink> link = sim::MakeInProcessLink();
  return sim::RunClosedLoop(*effective, *link, sim::RunOptions{});
}

// For a test body: sim/scenarios/<file> of the source tree (SHIPCTL_SOURCE_DIR,
// which every test defines), and the run of a scenario; a failure is a test
// failure and gives an empty result.
inline sim::v1::Scenario RepoScenarioOrFail(const std::string& file) {
  absl::StatusOr<sim::v1::Scenario> s =
      sim::LoadScenarioFile(std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios/" + file);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? *std::move(s) : sim::v1::Scenario();
}
inline sim::RunResult RunInProcessOrFail(const sim::v1::Scenario& scenario) {
  absl::StatusOr<sim::RunResult> r = RunInProcess(scenario);
  EXPECT_TRUE(r.ok()) << r.status();
  return r.ok() ? *std::move(r) : sim::RunResult();
}

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_CLOSED_LOOP_H_
