// Scenario files: shipctl.sim.v1.Scenario as protobuf text (sim/scenarios/).
// Loading fills the simulator's defaults and validates, so a scenario that
// loads is one the runner can run.
#ifndef SHIPCTL_SIM_SCENARIO_H_
#define SHIPCTL_SIM_SCENARIO_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"

#include "shipctl/sim/v1/scenario.pb.h"
#include "sim/disturbances.h"
#include "sim/plant.h"
#include "sim/sensors.h"

namespace shipctl::sim {

inline constexpr double kDefaultMetricsStartS = 100.0;
inline constexpr int kDefaultRk4Substeps = 10;

// Parses protobuf text; InvalidArgument with the parser's line:column message.
absl::StatusOr<v1::Scenario> ParseScenario(const std::string& text);
// Reads and parses a file; NotFound when it cannot be read.
absl::StatusOr<v1::Scenario> LoadScenarioFile(const std::string& path);

// Fills defaults (metrics_start_s, rk4_substeps, the controller's effective
// config) and validates the rest (duration, path, initial state).
absl::StatusOr<v1::Scenario> EffectiveScenario(const v1::Scenario& scenario);

// The world of an effective scenario, seeded from its seed.
struct World {
  std::unique_ptr<Plant> plant;
  std::unique_ptr<CompositeDisturbance> disturbance;
  std::unique_ptr<PoseSensor> sensor;
};
absl::StatusOr<World> BuildWorld(const v1::Scenario& effective);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_SCENARIO_H_
