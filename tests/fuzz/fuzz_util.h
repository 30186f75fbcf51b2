// Shared by the libFuzzer targets of tests/fuzz: invariant checks that abort
// (libFuzzer then saves the input as a crash) and the cost limit that keeps
// the search fast.
#ifndef SHIPCTL_TESTS_FUZZ_FUZZ_UTIL_H_
#define SHIPCTL_TESTS_FUZZ_FUZZ_UTIL_H_

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "session/session.h"
#include "shipctl/v1/controller.pb.h"

namespace shipctl::fuzz {

[[noreturn]] inline void Fail(const char* target, const std::string& what) {
  std::fprintf(stderr, "%s: invariant violated: %s\n", target, what.c_str());
  std::fflush(stderr);
  std::abort();
}

// Valid configurations above these limits are skipped, not run: the server
// accepts them, but one step then costs up to seconds under ASan, which
// would starve the search (what a configuration costs is not what these
// targets check).
inline constexpr uint32_t kMaxFuzzHorizon = 40;
inline constexpr uint64_t kMaxGaEvaluations = 4000;  // population * generations
inline constexpr uint32_t kMaxQpIterations = 1000;

// True when a session of this configuration steps quickly (or is rejected).
inline bool Cheap(const v1::ControllerConfig& config) {
  absl::StatusOr<v1::ControllerConfig> c = EffectiveControllerConfig(config);
  if (!c.ok()) return true;  // Session::Create rejects it at once
  if (c->kind() == v1::CONTROLLER_KIND_LOS_PID) return true;
  const v1::MpcConfig& m = c->mpc();
  if (m.horizon() > kMaxFuzzHorizon) return false;
  if (m.solver() == v1::SOLVER_KIND_GA) {
    return uint64_t{m.ga().population()} * m.ga().generations() <= kMaxGaEvaluations;
  }
  return m.qp().max_iterations() <= kMaxQpIterations;
}

}  // namespace shipctl::fuzz

#endif  // SHIPCTL_TESTS_FUZZ_FUZZ_UTIL_H_
