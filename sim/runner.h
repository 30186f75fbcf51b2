// The closed-loop runner: the world (plant, disturbances, sensors) driven by
// a controller through a ControlLink, one control cycle per sample:
//
//   measure pose at t_k -> Step(seq k, t_k) -> hold `applied` over
//   [t_k, t_k + Ta) (ZOH) while RK4 integrates the plant -> log and score.
//
// Position error is the distance between the true position and the
// reference at each sample time; heading error the smallest signed angle.
#ifndef SHIPCTL_SIM_RUNNER_H_
#define SHIPCTL_SIM_RUNNER_H_

#include <string>

#include "absl/status/statusor.h"

#include "shipctl/sim/v1/scenario.pb.h"
#include "sim/control_link.h"
#include "sim/metrics.h"

namespace shipctl::sim {

struct RunOptions {
  std::string csv_path;        // empty: no CSV
  double realtime_factor = 0;  // > 0 paces the run at that multiple of real time
  bool progress = false;       // a progress line on stderr
};

struct RunResult {
  v1::Scenario scenario;                  // effective
  shipctl::v1::ControllerConfig effective_config;  // as returned by CreateSession
  std::string session_id;
  bool remote = false;
  TrackingMetrics window;  // t >= metrics_start_s
  TrackingMetrics all;     // the whole run
  double wall_time_s = 0;
};

// Runs an *effective* scenario (EffectiveScenario) to its end.
absl::StatusOr<RunResult> RunClosedLoop(const v1::Scenario& scenario, ControlLink& link,
                                        const RunOptions& options);

// The run report as JSON (keys documented in docs/simulator.md).
std::string ReportJson(const RunResult& result);
// A human-readable metrics table.
std::string MetricsTable(const RunResult& result);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_RUNNER_H_
