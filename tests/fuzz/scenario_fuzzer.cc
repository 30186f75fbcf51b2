// libFuzzer target: arbitrary bytes as protobuf text -> sim::ParseScenario ->
// EffectiveScenario -> BuildWorld, then a few samples of the world open-loop
// and a few of the closed loop through an in-process Session (what ship_sim
// does with a scenario file). Aborts when an invariant breaks:
//  - EffectiveScenario is idempotent;
//  - the sensor measures any finite pose at increasing times, finitely;
//  - Plant::Advance leaves a finite state, or fails and leaves it unchanged;
//  - a short closed-loop run either completes with no bound violation or
//    fails with a status;
//  - plus whatever ASan, UBSan and LeakSanitizer report.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "absl/strings/str_cat.h"
#include "google/protobuf/stubs/logging.h"

#include "control/types.h"
#include "shipctl/sim/v1/scenario.pb.h"
#include "sim/control_link.h"
#include "sim/runner.h"
#include "sim/scenario.h"
#include "tests/fuzz/fuzz_util.h"

namespace shipctl::sim {
namespace {

constexpr int kSamples = 5;

// SHIPCTL_FUZZ_VERBOSE=1: how far an input got (to read a crash's input).
bool verbose = false;
void Trace(const char* stage, const absl::Status& st) {
  if (verbose) std::fprintf(stderr, "scenario_fuzzer: %s: %s\n", stage, st.ToString().c_str());
}

void Check(bool ok, const std::string& what) {
  if (!ok) fuzz::Fail("scenario_fuzzer", what);
}

// Open loop: the plant under a constant input, measured every sample.
void StepWorld(const v1::Scenario& s, World& w) {
  const double ta = s.controller().sample_time_s();
  const int substeps = static_cast<int>(s.rk4_substeps());
  const control::Vector2d tau = 0.5 * w.plant->saturation().max;
  for (int k = 0; k < kSamples; ++k) {
    const double t = k * ta;
    const control::Vector6d x = w.plant->state();
    absl::StatusOr<control::PoseMeasurement> z = w.sensor->Measure(t, x.head<3>());
    Check(z.ok(), absl::StrCat("the sensor rejected a finite pose at t = ", t, ": ",
                               z.status().ToString()));
    if (z->valid) {
      Check(z->pose.allFinite(), absl::StrCat("the sensor measured a non-finite pose at t = ", t));
    }
    absl::StatusOr<control::Vector2d> applied =
        w.plant->Advance(tau, ta, substeps, *w.disturbance, t);
    if (!applied.ok()) {
      Trace("advance", applied.status());
      Check(w.plant->state() == x, "a failed Plant::Advance changed the state");
      return;  // the world blew up (a huge force, say): nothing further to step
    }
    Check(w.plant->state().allFinite(), "Plant::Advance succeeded with a non-finite state");
    Check(w.plant->saturation().Contains(*applied),
          "Plant::Advance applied an input outside its saturation");
  }
}

void Run(const std::string& text) {
  absl::StatusOr<v1::Scenario> parsed = ParseScenario(text);
  Trace("parse", parsed.status());
  if (!parsed.ok()) return;
  absl::StatusOr<v1::Scenario> effective = EffectiveScenario(*parsed);
  Trace("effective", effective.status());
  if (!effective.ok()) return;
  absl::StatusOr<v1::Scenario> again = EffectiveScenario(*effective);
  Check(again.ok(),
        absl::StrCat("EffectiveScenario rejects its own output: ", again.status().ToString()));
  Check(again->SerializeAsString() == effective->SerializeAsString(),
        "EffectiveScenario is not idempotent");

  absl::StatusOr<World> world = BuildWorld(*effective);
  Trace("world", world.status());
  if (!world.ok()) return;  // e.g. a disturbance's own parameter checks
  StepWorld(*effective, *world);

  if (!fuzz::Cheap(effective->controller())) return;
  v1::Scenario short_run = *effective;
  short_run.set_duration_s(
      std::min(effective->duration_s(), (kSamples - 1) * effective->controller().sample_time_s()));
  std::unique_ptr<ControlLink> link = MakeInProcessLink();
  absl::StatusOr<RunResult> result = RunClosedLoop(short_run, *link, RunOptions{});
  Trace("closed loop", result.status());
  if (result.ok()) {
    Check(result->all.bound_violations == 0,
          absl::StrCat(result->all.bound_violations, " bound violations in a closed-loop run"));
  }
}

}  // namespace
}  // namespace shipctl::sim

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  const char* v = std::getenv("SHIPCTL_FUZZ_VERBOSE");
  shipctl::sim::verbose = v != nullptr && *v != '\0' && *v != '0';
  // Quiet protobuf's ERROR lines (invalid UTF-8, ...): every other input has one.
  if (!shipctl::sim::verbose) {
    google::protobuf::SetLogHandler(
        [](google::protobuf::LogLevel, const char*, int, const std::string&) {});
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  shipctl::sim::Run(std::string(reinterpret_cast<const char*>(data), size));
  return 0;
}
