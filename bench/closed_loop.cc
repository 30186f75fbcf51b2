#include "bench/closed_loop.h"

#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"

#include "config/config_convert.h"
#include "session/session.h"
#include "sim/scenario.h"

namespace shipctl::bench {

std::string DefaultScenarioPath() {
  if (const char* env = std::getenv("SHIPCTL_SCENARIO"); env != nullptr && *env != '\0') {
    return env;
  }
#ifdef SHIPCTL_SOURCE_DIR
  return std::string(SHIPCTL_SOURCE_DIR) + "/sim/scenarios/paper.textproto";
#else
  return "sim/scenarios/paper.textproto";
#endif
}

absl::StatusOr<sim::v1::Scenario> LoadEffectiveScenario(const std::string& path) {
  absl::StatusOr<sim::v1::Scenario> raw = sim::LoadScenarioFile(path);
  if (!raw.ok()) return raw.status();
  return sim::EffectiveScenario(*raw);
}

absl::StatusOr<v1::ControllerConfig> ControllerVariant(const sim::v1::Scenario& effective,
                                                       v1::LinearizationMode mode, int horizon,
                                                       int control_horizon, v1::SolverKind solver) {
  v1::ControllerConfig c = effective.controller();
  c.mutable_mpc()->set_linearization(mode);
  c.mutable_mpc()->set_horizon(static_cast<uint32_t>(horizon));
  c.mutable_mpc()->set_control_horizon(static_cast<uint32_t>(control_horizon));
  c.mutable_mpc()->set_solver(solver);
  return EffectiveControllerConfig(c);
}

absl::StatusOr<std::unique_ptr<control::Controller>> BuildScenarioController(
    const sim::v1::Scenario& effective, const v1::ControllerConfig& config) {
  absl::StatusOr<std::shared_ptr<const control::Reference>> ref = ToReference(effective.path());
  if (!ref.ok()) return ref.status();
  return BuildController(config, *std::move(ref));
}

absl::StatusOr<Recording> RecordClosedLoop(const sim::v1::Scenario& effective,
                                           const v1::ControllerConfig& config, double duration_s,
                                           const StepHook& hook) {
  absl::StatusOr<sim::World> world = sim::BuildWorld(effective);
  if (!world.ok()) return world.status();
  absl::StatusOr<std::unique_ptr<control::Controller>> ctl =
      BuildScenarioController(effective, config);
  if (!ctl.ok()) return ctl.status();
  const auto* mpc = dynamic_cast<const control::MpcController*>(ctl->get());

  Recording rec;
  rec.config = config;
  const double ta = config.sample_time_s();
  const double duration = duration_s > 0 ? duration_s : effective.duration_s();
  const int steps = static_cast<int>(std::floor(duration / ta + 1e-9)) + 1;
  const int substeps = static_cast<int>(effective.rk4_substeps());
  rec.steps.reserve(steps);
  control::StepResult out;
  for (int k = 0; k < steps; ++k) {
    const double t = k * ta;
    RecordedStep step;
    step.truth = world->plant->state();
    absl::StatusOr<control::PoseMeasurement> z = world->sensor->Measure(t, step.truth.head<3>());
    if (!z.ok()) return z.status();
    step.input.t = t;
    step.input.pose_valid = z->valid;
    step.input.pose = z->valid ? z->pose : control::Vector3d::Zero();
    if (absl::Status s = (*ctl)->Step(step.input, &out); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("step ", k, ": ", s.message()));
    }
    step.applied = out.applied;
    if (hook) hook(k, mpc);
    rec.steps.push_back(step);
    absl::StatusOr<control::Vector2d> held =
        world->plant->Advance(out.applied, ta, substeps, *world->disturbance, t);
    if (!held.ok()) return held.status();
  }
  return rec;
}

}  // namespace shipctl::bench
