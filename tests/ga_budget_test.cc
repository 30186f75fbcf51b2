// The GA's work per step is bounded: by its cost at CreateSession
// (population x (generations + 1) x Nc^2 <= kMaxGaWork), by the step budget
// (a deadline, a cancelled caller: control::StepBudget), after which it
// returns its best individual so far; and it stays deterministic when it
// runs to completion.
#include <chrono>
#include <cmath>
#include <random>

#include "absl/strings/match.h"
#include "gtest/gtest.h"
#include <Eigen/Dense>

#include "control/ga_solver.h"
#include "control/qp.h"
#include "control/step_budget.h"
#include "session/session.h"

namespace shipctl {
namespace {

using control::GaSolver;
using control::GaSolverSettings;
using control::QpProblem;
using control::QpStatus;
using control::ScopedStepBudget;
using control::StepBudget;

// A box-constrained problem with a few general rows, n variables.
QpProblem Problem(int n, int m) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd M(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) M(i, j) = normal(rng);
  QpProblem p;
  p.P = M * M.transpose() + Eigen::MatrixXd::Identity(n, n);
  p.q.resize(n);
  for (int i = 0; i < n; ++i) p.q(i) = normal(rng);
  p.lb = Eigen::VectorXd::Constant(n, -1.0);
  p.ub = Eigen::VectorXd::Constant(n, 1.0);
  p.A = Eigen::MatrixXd::Zero(m, n);
  p.lbA = Eigen::VectorXd::Constant(m, -1.0);
  p.ubA = Eigen::VectorXd::Constant(m, 1.0);
  for (int j = 0; j < m; ++j) p.A(j, j % n) = 1.0;
  return p;
}

GaSolverSettings Settings() {
  GaSolverSettings s;
  s.population = 40;
  s.generations = 50;
  s.seed = 3;
  return s;
}

TEST(GaBudgetTest, AnUnexhaustedBudgetChangesNothing) {
  const QpProblem p = Problem(6, 3);
  GaSolver plain(Settings());
  ASSERT_TRUE(plain.Solve(p).ok());
  GaSolver budgeted(Settings());
  const StepBudget budget(StepBudget::Clock::now() + std::chrono::hours(1), [] { return false; });
  {
    const ScopedStepBudget scoped(&budget);
    ASSERT_TRUE(budgeted.Solve(p).ok());
  }
  EXPECT_FALSE(budgeted.stopped_early());
  EXPECT_EQ(budgeted.solution().iterations, 50);
  // Bit for bit: the budget draws nothing from the generator.
  EXPECT_EQ(budgeted.solution().x, plain.solution().x);
  EXPECT_EQ(budgeted.solution().objective, plain.solution().objective);
}

TEST(GaBudgetTest, APassedDeadlineStopsWithTheBestSoFar) {
  const QpProblem p = Problem(6, 3);
  GaSolver ga(Settings());
  const StepBudget budget(StepBudget::Clock::now() - std::chrono::seconds(1));
  {
    const ScopedStepBudget scoped(&budget);
    ASSERT_TRUE(ga.Solve(p).ok());
  }
  EXPECT_TRUE(ga.stopped_early());
  EXPECT_LT(ga.solution().iterations, 50);
  // Still an answer: inside the bounds, finite, from evaluated individuals.
  ASSERT_EQ(ga.solution().x.size(), 6);
  EXPECT_TRUE(ga.solution().x.allFinite());
  EXPECT_TRUE((ga.solution().x.array() >= -1.0).all() && (ga.solution().x.array() <= 1.0).all());
  EXPECT_TRUE(std::isfinite(ga.solution().objective));
  EXPECT_EQ(ga.solution().status, QpStatus::kOptimal);  // every individual here is feasible
  // Installed only for its scope: the next Solve runs to completion.
  ASSERT_TRUE(ga.Solve(p).ok());
  EXPECT_FALSE(ga.stopped_early());
  EXPECT_EQ(ga.solution().iterations, 50);
}

TEST(GaBudgetTest, ACancelledCallerStopsItWithinAGeneration) {
  const QpProblem p = Problem(6, 3);
  GaSolver ga(Settings());
  int polls = 0;
  bool cancelled = false;
  const StepBudget budget(StepBudget::Clock::time_point::max(), [&] {
    ++polls;
    return cancelled;
  });
  GaSolver reference(Settings());
  ASSERT_TRUE(reference.Solve(p).ok());
  {
    const ScopedStepBudget scoped(&budget);
    ASSERT_TRUE(ga.Solve(p).ok());
    EXPECT_FALSE(ga.stopped_early());
    EXPECT_GT(polls, 50);  // polled throughout (every 16 evaluations)
    cancelled = true;
    polls = 0;
    ASSERT_TRUE(ga.Solve(p).ok());
  }
  EXPECT_TRUE(ga.stopped_early());
  EXPECT_EQ(polls, 1);                     // stops at the first look
  EXPECT_EQ(ga.solution().iterations, 0);  // inside the initial population
  EXPECT_TRUE(ga.solution().x.allFinite());
}

TEST(GaBudgetTest, NestedBudgetsTakeTheEarlierDeadlineAndTheParentsCancel) {
  bool cancelled = false;
  const auto far = StepBudget::Clock::now() + std::chrono::hours(1);
  const StepBudget outer(far, [&] { return cancelled; });
  const StepBudget inner(&outer, StepBudget::Clock::time_point::max());
  EXPECT_EQ(inner.deadline(), far);
  EXPECT_FALSE(inner.Exhausted());
  cancelled = true;
  EXPECT_TRUE(inner.Exhausted());
  const StepBudget soon(&outer, StepBudget::Clock::now() - std::chrono::seconds(1));
  EXPECT_LT(soon.deadline(), far);
  EXPECT_EQ(StepBudget::Current(), nullptr);
  {
    const ScopedStepBudget a(&outer);
    {
      const ScopedStepBudget b(&inner);
      EXPECT_EQ(StepBudget::Current(), &inner);
    }
    EXPECT_EQ(StepBudget::Current(), &outer);
  }
  EXPECT_EQ(StepBudget::Current(), nullptr);
}

TEST(GaBudgetTest, StepComputeBudgetFollowsTheSampleTimeWithinItsClamp) {
  using std::chrono::milliseconds;
  EXPECT_EQ(StepComputeBudget(0.05), milliseconds(1000));
  EXPECT_EQ(StepComputeBudget(2.5), milliseconds(2500));
  EXPECT_EQ(StepComputeBudget(60), milliseconds(5000));
}

v1::CreateSessionRequest GaSession(int n, int nc, int population, int generations) {
  v1::CreateSessionRequest req;
  v1::MpcConfig* m = req.mutable_config()->mutable_mpc();
  m->set_solver(v1::SOLVER_KIND_GA);
  m->set_horizon(n);
  m->set_control_horizon(nc);
  m->mutable_ga()->set_population(population);
  m->mutable_ga()->set_generations(generations);
  m->mutable_rate_max()->set_surge_n(50);
  m->mutable_rate_max()->set_yaw_nm(20);
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(5000);
  line->set_speed_mps(4);
  req.mutable_initial_pose();
  return req;
}

v1::StepRequest StepAt(uint64_t k) {
  v1::StepRequest req;
  req.set_seq(k);
  req.set_t_s(0.5 * static_cast<double>(k));
  req.mutable_pose()->set_x_m(2.0 * static_cast<double>(k));
  req.mutable_pose()->set_y_m(0.3);
  return req;
}

TEST(GaBudgetTest, CreateBoundsTheWorkByCostNotEvaluationsAlone) {
  // 200,000 evaluations (the evaluation cap) at N = Nc = 200 would take
  // minutes a step: refused.
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(GaSession(200, 200, 400, 500));
  ASSERT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << s.status();
  EXPECT_TRUE(absl::StrContains(s.status().message(), "control_horizon^2")) << s.status();
  // 6,000 evaluations at Nc = 200 (seconds a step): refused too.
  EXPECT_EQ(Session::Create(GaSession(200, 200, 200, 30)).status().code(),
            absl::StatusCode::kInvalidArgument);
  // The largest admitted at Nc = 200: 10 x 25 x 200^2 = kMaxGaWork.
  static_assert(uint64_t{10} * 25 * 200 * 200 == kMaxGaWork);
  EXPECT_TRUE(Session::Create(GaSession(200, 200, 10, 24)).ok());
  EXPECT_EQ(Session::Create(GaSession(200, 200, 10, 25)).status().code(),
            absl::StatusCode::kInvalidArgument);
  // The defaults (60 x 60, Nc = N = 20) and the evaluation cap at a short
  // control horizon stay accepted.
  EXPECT_TRUE(Session::Create(GaSession(20, 20, 60, 60)).ok());
  EXPECT_TRUE(Session::Create(GaSession(200, 1, 400, 500)).ok());
  // The QP path is not concerned.
  v1::CreateSessionRequest qp = GaSession(200, 200, 400, 500);
  qp.mutable_config()->mutable_mpc()->set_solver(v1::SOLVER_KIND_QP);
  EXPECT_TRUE(Session::Create(qp).ok());
}

TEST(GaBudgetTest, ASessionStepStopsOnTheCallersBudget) {
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(GaSession(20, 20, 60, 60));
  ASSERT_TRUE(s.ok()) << s.status();
  absl::StatusOr<std::unique_ptr<Session>> twin = Session::Create(GaSession(20, 20, 60, 60));
  ASSERT_TRUE(twin.ok()) << twin.status();
  const StepBudget gone(StepBudget::Clock::time_point::max(), [] { return true; });
  absl::StatusOr<v1::StepReply> cut;
  {
    const ScopedStepBudget scoped(&gone);
    cut = (*s)->Step(StepAt(1));
  }
  ASSERT_TRUE(cut.ok()) << cut.status();
  EXPECT_LT(cut->solver_iterations(), 60u);
  EXPECT_TRUE(std::isfinite(cut->applied().surge_n()) && std::isfinite(cut->applied().yaw_nm()));
  // Without one it runs to completion, the same on every run.
  absl::StatusOr<v1::StepReply> full = (*twin)->Step(StepAt(1));
  ASSERT_TRUE(full.ok()) << full.status();
  EXPECT_EQ(full->solver_iterations(), 60u);
  absl::StatusOr<std::unique_ptr<Session>> again = Session::Create(GaSession(20, 20, 60, 60));
  ASSERT_TRUE(again.ok());
  absl::StatusOr<v1::StepReply> repeat = (*again)->Step(StepAt(1));
  ASSERT_TRUE(repeat.ok());
  EXPECT_EQ(repeat->applied().surge_n(), full->applied().surge_n());
  EXPECT_EQ(repeat->applied().yaw_nm(), full->applied().yaw_nm());
}

}  // namespace
}  // namespace shipctl
