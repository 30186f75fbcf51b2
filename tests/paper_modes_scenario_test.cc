// The paper's structure on sim/scenarios/paper.textproto, closed loop
// in-process: the literal frozen model (LINEARIZATION_MODE_PAPER) diverges,
// while the same structure with A_bar from the full model's Jacobian at x_k
// (LINEARIZATION_MODE_PAPER_JACOBIAN) tracks, with the exact QP and with the
// GA at Nc = 1 (the paper's two decision variables).
#include <cstdio>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "sim/runner.h"
#include "sim/scenario.h"
#include "tests/testing/closed_loop.h"

namespace shipctl::sim {
namespace {

v1::Scenario PaperScenario(shipctl::v1::LinearizationMode mode, shipctl::v1::SolverKind solver,
                           int nc) {
  v1::Scenario s = test_support::RepoScenarioOrFail("paper.textproto");
  shipctl::v1::MpcConfig* mpc = s.mutable_controller()->mutable_mpc();
  mpc->set_linearization(mode);
  mpc->set_solver(solver);
  if (nc > 0) mpc->set_control_horizon(nc);
  return s;
}

void Print(const char* what, const RunResult& r) {
  std::printf("%-34s pos RMS %.4f m, max %.4f m, heading RMS %.3f deg, fallbacks %lld\n", what,
              r.window.position_error_m.rms(), r.window.position_error_m.max(),
              r.window.heading_error_deg.rms(), static_cast<long long>(r.all.fallbacks));
}

// The bounds are those of a controller that tracks this scenario (the LTV
// mode reaches 0.02 m RMS and 0.10 m max; docs/tracking.md), loose enough for
// the frozen Euler prediction's cruder model.
void ExpectTracks(const RunResult& r) {
  EXPECT_EQ(r.all.bound_violations, 0);
  EXPECT_EQ(r.all.fallbacks, 0);
  EXPECT_LT(r.window.position_error_m.rms(), 0.5);
  EXPECT_LT(r.window.position_error_m.max(), 2.0);
  EXPECT_LT(r.window.heading_error_deg.rms(), 3.0);
}

TEST(PaperModesScenarioTest, TheLiteralFrozenModelDiverges) {
  const RunResult r = test_support::RunInProcessOrFail(
      PaperScenario(shipctl::v1::LINEARIZATION_MODE_PAPER, shipctl::v1::SOLVER_KIND_QP, 0));
  Print("paper, QP", r);
  EXPECT_GT(r.window.position_error_m.rms(), 100.0);
}

TEST(PaperModesScenarioTest, TheJacobianOfTheFullModelTracksWithTheExactQp) {
  const RunResult r = test_support::RunInProcessOrFail(PaperScenario(
      shipctl::v1::LINEARIZATION_MODE_PAPER_JACOBIAN, shipctl::v1::SOLVER_KIND_QP, 0));
  Print("paper_jacobian, QP, Nc 5", r);
  ExpectTracks(r);
}

TEST(PaperModesScenarioTest, TheJacobianOfTheFullModelTracksWithTheGaAtNc1) {
  const RunResult r = test_support::RunInProcessOrFail(PaperScenario(
      shipctl::v1::LINEARIZATION_MODE_PAPER_JACOBIAN, shipctl::v1::SOLVER_KIND_GA, 1));
  Print("paper_jacobian, GA, Nc 1", r);
  ExpectTracks(r);
}

}  // namespace
}  // namespace shipctl::sim
