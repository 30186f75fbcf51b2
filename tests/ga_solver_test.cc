// Tests of the genetic-algorithm QP solver: determinism, constraints honoured,
// cost close to (and never below) the exact optimum, infeasibility and invalid input.
#include "control/ga_solver.h"

#include <cmath>
#include <limits>
#include <random>

#include "gtest/gtest.h"
#include <Eigen/Dense>

#include "control/qp.h"
#include "control/qp_solver.h"

namespace shipctl::control {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The paper's set-up: control horizon 1, two inputs in units of 1e5 with |u1| <= 2, |u2| <= 3.
QpProblem PaperLikeProblem(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::Matrix2d M;
  M << normal(rng), normal(rng), normal(rng), normal(rng);
  QpProblem p;
  p.P = M * M.transpose() + 0.2 * Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d(3.0 * normal(rng), 3.0 * normal(rng));
  p.lb = Eigen::Vector2d(-2.0, -3.0);
  p.ub = Eigen::Vector2d(2.0, 3.0);
  p.A.resize(0, 2);
  p.lbA.resize(0);
  p.ubA.resize(0);
  return p;
}

QpProblem RowProblem(std::mt19937_64& rng, int n, int m) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd M(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) M(i, j) = normal(rng);
  QpProblem p;
  p.P = M * M.transpose() + Eigen::MatrixXd::Identity(n, n);
  p.q.resize(n);
  for (int i = 0; i < n; ++i) p.q(i) = 4.0 * normal(rng);
  p.lb = Eigen::VectorXd::Constant(n, -1.0);
  p.ub = Eigen::VectorXd::Constant(n, 1.0);
  p.A.resize(m, n);
  p.lbA.resize(m);
  p.ubA.resize(m);
  for (int j = 0; j < m; ++j) {
    for (int i = 0; i < n; ++i) p.A(j, i) = normal(rng);
    // 0 is feasible; the band is narrow so the rows matter.
    const double w = 0.2 * p.A.row(j).norm();
    p.lbA(j) = -w;
    p.ubA(j) = w;
  }
  return p;
}

double ExactOptimum(const QpProblem& p) {
  QpSolver exact;
  const absl::Status s = exact.Solve(p);
  EXPECT_TRUE(s.ok()) << s;
  EXPECT_EQ(exact.solution().status, QpStatus::kOptimal);
  return exact.solution().objective;
}

TEST(GaSolverTest, DeterministicGivenTheSeed) {
  std::mt19937_64 rng(1);
  const QpProblem p = RowProblem(rng, 4, 2);
  GaSolver a;
  GaSolver b;
  ASSERT_TRUE(a.Solve(p).ok());
  ASSERT_TRUE(b.Solve(p).ok());
  EXPECT_EQ(a.solution().x, b.solution().x);
  EXPECT_EQ(a.solution().objective, b.solution().objective);
  const Eigen::VectorXd first = a.solution().x;
  ASSERT_TRUE(a.Solve(p).ok());  // reseeded per call
  EXPECT_EQ(a.solution().x, first);
  GaSolverSettings other;
  other.seed = 2;
  GaSolver c(other);
  ASSERT_TRUE(c.Solve(p).ok());
  EXPECT_NE(c.solution().x, first);
}

TEST(GaSolverTest, CloseToButNeverBelowTheExactOptimumOnThePaperProblem) {
  std::mt19937_64 rng(17);
  GaSolver ga;
  double worst_gap = 0.0;
  for (int k = 0; k < 30; ++k) {
    const QpProblem p = PaperLikeProblem(rng);
    const double exact = ExactOptimum(p);
    ASSERT_TRUE(ga.Solve(p).ok());
    const QpSolution& s = ga.solution();
    ASSERT_EQ(s.status, QpStatus::kOptimal);
    EXPECT_EQ(s.iterations, ga.settings().generations);
    EXPECT_DOUBLE_EQ(s.objective, p.Objective(s.x));
    EXPECT_TRUE((s.x.array() >= p.lb.array()).all() && (s.x.array() <= p.ub.array()).all());
    // Never better than the exact optimum (sanity of both), within a few percent of it.
    EXPECT_GE(s.objective, exact - 1e-9 * (1.0 + std::abs(exact))) << k;
    const double gap = (s.objective - exact) / std::max(1.0, std::abs(exact));
    EXPECT_LE(gap, 0.03) << k;
    worst_gap = std::max(worst_gap, gap);
  }
  EXPECT_GT(worst_gap, 0.0);  // a GA does not hit the optimum exactly
}

TEST(GaSolverTest, HonoursBoundsExactly) {
  std::mt19937_64 rng(4);
  for (int k = 0; k < 5; ++k) {
    QpProblem p = RowProblem(rng, 6, 0);
    p.q *= 10.0;      // unconstrained optimum far outside the box
    p.lb(0) = -kInf;  // a side without a bound
    GaSolver ga;
    ASSERT_TRUE(ga.Solve(p).ok());
    const Eigen::VectorXd& x = ga.solution().x;
    ASSERT_EQ(ga.solution().status, QpStatus::kOptimal);
    for (int i = 0; i < 6; ++i) {
      EXPECT_GE(x(i), p.lb(i)) << i;
      EXPECT_LE(x(i), p.ub(i)) << i;
    }
    EXPECT_GE(ga.solution().objective, ExactOptimum(p) - 1e-9 * (1 + std::abs(ExactOptimum(p))));
  }
}

TEST(GaSolverTest, HonoursGeneralRows) {
  std::mt19937_64 rng(8);
  for (int k = 0; k < 5; ++k) {
    const QpProblem p = RowProblem(rng, 5, 3);
    GaSolver ga;
    ASSERT_TRUE(ga.Solve(p).ok());
    const QpSolution& s = ga.solution();
    ASSERT_EQ(s.status, QpStatus::kOptimal);
    const Eigen::VectorXd ax = p.A * s.x;
    for (int j = 0; j < 3; ++j) {
      EXPECT_GE(ax(j), p.lbA(j) - 1e-9 * (1 + std::abs(p.lbA(j)))) << j;
      EXPECT_LE(ax(j), p.ubA(j) + 1e-9 * (1 + std::abs(p.ubA(j)))) << j;
    }
    EXPECT_TRUE((s.x.array() >= p.lb.array()).all() && (s.x.array() <= p.ub.array()).all());
    const double exact = ExactOptimum(p);
    EXPECT_GE(s.objective, exact - 1e-9 * (1.0 + std::abs(exact)));
    EXPECT_LE(s.objective - exact, 0.25 * std::max(1.0, std::abs(exact)));  // rough, n = 5
  }
}

TEST(GaSolverTest, PreviousSolutionAsAnIndividual) {
  std::mt19937_64 rng(21);
  const QpProblem p = RowProblem(rng, 8, 2);
  GaSolverSettings settings;
  settings.generations = 3;  // too short to converge alone
  settings.include_previous_solution = true;
  GaSolver ga(settings);
  ASSERT_TRUE(ga.Solve(p).ok());
  double cost = ga.solution().objective;
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(ga.Solve(p).ok());
    EXPECT_LE(ga.solution().objective, cost);  // the elite keeps the carried individual
    cost = ga.solution().objective;
  }
  GaSolverSettings plain = settings;
  plain.include_previous_solution = false;
  GaSolver fresh(plain);
  ASSERT_TRUE(fresh.Solve(p).ok());
  EXPECT_LT(cost, fresh.solution().objective);
}

TEST(GaSolverTest, ReportsInfeasible) {
  QpProblem p;
  p.P = Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d(1.0, -1.0);
  p.lb = Eigen::Vector2d::Zero();
  p.ub = Eigen::Vector2d::Ones();
  p.A = Eigen::RowVector2d(1.0, 1.0);  // x1 + x2 >= 3 in [0, 1]^2
  p.lbA = Eigen::VectorXd::Constant(1, 3.0);
  p.ubA = Eigen::VectorXd::Constant(1, kInf);
  GaSolver ga;
  ASSERT_TRUE(ga.Solve(p).ok());
  EXPECT_EQ(ga.solution().status, QpStatus::kInfeasible);
  // The least violating point is the corner (1, 1).
  EXPECT_NEAR(ga.solution().x(0), 1.0, 1e-12);
  EXPECT_NEAR(ga.solution().x(1), 1.0, 1e-12);
  p.lbA(0) = 1.5;
  ASSERT_TRUE(ga.Solve(p).ok());
  EXPECT_EQ(ga.solution().status, QpStatus::kOptimal);
  EXPECT_GE(ga.solution().x.sum(), 1.5 - 1e-9);
}

TEST(GaSolverTest, RejectsInvalidInput) {
  std::mt19937_64 rng(2);
  QpProblem p = PaperLikeProblem(rng);
  GaSolver ga;
  ASSERT_TRUE(ga.Solve(p).ok());
  const Eigen::VectorXd before = ga.solution().x;
  QpProblem bad = p;
  bad.q(0) = std::nan("");
  EXPECT_EQ(ga.Solve(bad).code(), absl::StatusCode::kInvalidArgument);
  bad = p;
  bad.lb(1) = 5.0;
  EXPECT_EQ(ga.Solve(bad).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ga.solution().x, before);
  GaSolverSettings settings;
  settings.population = 1;
  EXPECT_EQ(GaSolver(settings).Solve(p).code(), absl::StatusCode::kInvalidArgument);
  settings = {};
  settings.elite_count = settings.population;
  EXPECT_EQ(GaSolver(settings).Solve(p).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl::control
