// Closed-loop recordings for the benchmarks (ship_bench): the paper scenario
// run once with a given controller variant, keeping what each controller step
// saw (the measured pose) and what it did (the applied input), so that a
// benchmark can replay the very same closed loop with the plant outside the
// timed region. A replay of the same variant from the start is bit-identical
// to the recording (the controller is deterministic).
#ifndef SHIPCTL_BENCH_CLOSED_LOOP_H_
#define SHIPCTL_BENCH_CLOSED_LOOP_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

#include "control/controller.h"
#include "control/mpc_controller.h"
#include "control/reference.h"
#include "control/types.h"
#include "shipctl/v1/controller.pb.h"
#include "shipctl/sim/v1/scenario.pb.h"

namespace shipctl::bench {

// The repository's sim/scenarios/paper.textproto, or $SHIPCTL_SCENARIO if set.
std::string DefaultScenarioPath();

// Loads a scenario file and returns its effective form.
absl::StatusOr<sim::v1::Scenario> LoadEffectiveScenario(const std::string& path);

// The scenario's effective controller config with the linearisation mode,
// horizon N, control horizon Nc and solver replaced (validated again).
absl::StatusOr<v1::ControllerConfig> ControllerVariant(const sim::v1::Scenario& effective,
                                                       v1::LinearizationMode mode, int horizon,
                                                       int control_horizon,
                                                       v1::SolverKind solver = v1::SOLVER_KIND_QP);

// One control cycle of a recorded closed loop.
struct RecordedStep {
  control::StepInput input;   // t_k, measured pose (no preview)
  control::Vector2d applied;  // the controller's output at t_k
  control::Vector6d truth;    // true plant state at t_k
};

struct Recording {
  v1::ControllerConfig config;  // effective
  std::vector<RecordedStep> steps;
};

// Called after every controller step of a recording with the step index and
// the controller (an MpcController for MPC configs, else null).
using StepHook = std::function<void(int k, const control::MpcController* mpc)>;

// Builds the controller of `config` (shipctl::BuildController) against the
// scenario's path.
absl::StatusOr<std::unique_ptr<control::Controller>> BuildScenarioController(
    const sim::v1::Scenario& effective, const v1::ControllerConfig& config);

// Runs `effective` (world from sim::BuildWorld) in closed loop with the
// controller of `config` for duration_s (<= 0: the scenario's duration).
absl::StatusOr<Recording> RecordClosedLoop(const sim::v1::Scenario& effective,
                                           const v1::ControllerConfig& config, double duration_s,
                                           const StepHook& hook = nullptr);

}  // namespace shipctl::bench

#endif  // SHIPCTL_BENCH_CLOSED_LOOP_H_
