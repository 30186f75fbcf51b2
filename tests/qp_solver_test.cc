// Tests of the exact dense QP solver: KKT conditions on seeded random problems
// (2..160 variables, some badly scaled), infeasibility, agreement with exhaustive active-set
// enumeration, hot starts, the iteration cap, invalid input and allocation-free re-solves.
#include "control/qp_solver.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "gtest/gtest.h"
#include <Eigen/Dense>

#include "control/qp.h"
#include "tests/testing/allocation_counter.h"

namespace shipctl::control {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct RandomSpec {
  int n = 10;
  int m = 5;
  double log10_cond = 2.0;       // spread of P's eigenvalues
  double log10_var_scale = 0.0;  // variables' scales spread over 10^[-s/2, s/2]
  double inf_fraction = 0.2;     // fraction of bound sides left infinite
  double equality_fraction = 0.0;
};

// Strictly convex problem with a known feasible point inside the box and rows (so feasible).
QpProblem RandomProblem(const RandomSpec& spec, std::mt19937_64& rng,
                        Eigen::VectorXd* feasible_point = nullptr) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> unif(0.0, 1.0);
  const int n = spec.n;
  const int m = spec.m;
  Eigen::MatrixXd M(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) M(i, j) = normal(rng);
  const Eigen::MatrixXd Q = Eigen::HouseholderQR<Eigen::MatrixXd>(M).householderQ();
  Eigen::VectorXd eig(n);
  for (int i = 0; i < n; ++i) {
    eig(i) = std::pow(10.0, n == 1 ? 0.0 : spec.log10_cond * i / (n - 1));
  }
  Eigen::VectorXd scale(n);
  for (int i = 0; i < n; ++i) {
    scale(i) = std::pow(10.0, spec.log10_var_scale * (unif(rng) - 0.5));
  }
  // x = S x', P = S^-1 Q diag Q' S^-1: variable i lives on scale S_i.
  QpProblem p;
  const Eigen::MatrixXd P0 = Q * eig.asDiagonal() * Q.transpose();
  p.P = scale.cwiseInverse().asDiagonal() * P0 * scale.cwiseInverse().asDiagonal();
  p.P = 0.5 * (p.P + p.P.transpose()).eval();
  Eigen::VectorXd q0(n);
  for (int i = 0; i < n; ++i) q0(i) = 3.0 * normal(rng) * std::sqrt(eig(i));
  p.q = scale.cwiseInverse().asDiagonal() * (Q * q0);
  // A feasible point xf around the unconstrained minimiser's scale, box around it.
  Eigen::VectorXd xf(n);
  for (int i = 0; i < n; ++i) xf(i) = scale(i) * normal(rng);
  p.lb.resize(n);
  p.ub.resize(n);
  for (int i = 0; i < n; ++i) {
    p.lb(i) = unif(rng) < spec.inf_fraction ? -kInf : xf(i) - scale(i) * 1.5 * unif(rng);
    p.ub(i) = unif(rng) < spec.inf_fraction ? kInf : xf(i) + scale(i) * 1.5 * unif(rng);
  }
  p.A.resize(m, n);
  p.lbA.resize(m);
  p.ubA.resize(m);
  for (int j = 0; j < m; ++j) {
    for (int i = 0; i < n; ++i) p.A(j, i) = normal(rng) / scale(i);
    const double ax = p.A.row(j).dot(xf);
    const double w = p.A.row(j).cwiseProduct(scale.transpose()).norm();
    if (unif(rng) < spec.equality_fraction) {
      p.lbA(j) = p.ubA(j) = ax;
    } else {
      p.lbA(j) = unif(rng) < spec.inf_fraction ? -kInf : ax - w * unif(rng);
      p.ubA(j) = unif(rng) < spec.inf_fraction ? kInf : ax + w * unif(rng);
    }
  }
  if (feasible_point != nullptr) *feasible_point = xf;
  return p;
}

// KKT conditions of qp.h's convention, relative to 1e-8.
void ExpectKkt(const QpProblem& p, const QpSolution& s, double tol = 1e-8) {
  ASSERT_EQ(s.status, QpStatus::kOptimal);
  const Eigen::VectorXd& x = s.x;
  const int n = p.num_variables();
  const int m = p.num_constraints();
  ASSERT_EQ(x.size(), n);
  ASSERT_EQ(s.y_bounds.size(), n);
  ASSERT_EQ(s.y_rows.size(), m);
  // Stationarity, norm-wise and component-wise (stronger for bad scaling).
  Eigen::VectorXd res = p.P * x + p.q + s.y_bounds;
  if (m > 0) res += p.A.transpose() * s.y_rows;
  const double pnorm = p.P.cwiseAbs().rowwise().sum().maxCoeff();
  const double scale = 1.0 + p.q.lpNorm<Eigen::Infinity>() + pnorm * x.lpNorm<Eigen::Infinity>();
  EXPECT_LE(res.lpNorm<Eigen::Infinity>(), tol * scale);
  Eigen::VectorXd comp = p.q.cwiseAbs() + p.P.cwiseAbs() * x.cwiseAbs() + s.y_bounds.cwiseAbs();
  if (m > 0) comp += p.A.transpose().cwiseAbs() * s.y_rows.cwiseAbs();
  for (int i = 0; i < n; ++i) EXPECT_LE(std::abs(res(i)), tol * (1.0 + comp(i))) << "row " << i;
  // Primal feasibility, dual sign and complementarity for bounds.
  for (int i = 0; i < n; ++i) {
    const double tl = tol * (1.0 + std::abs(p.lb(i)));
    const double tu = tol * (1.0 + std::abs(p.ub(i)));
    EXPECT_GE(x(i), p.lb(i) - tl) << i;
    EXPECT_LE(x(i), p.ub(i) + tu) << i;
    const double y = s.y_bounds(i);
    if (y > 0.0) {
      EXPECT_LE(p.ub(i) - x(i), tu) << "bound " << i << " y=" << y;
    }
    if (y < 0.0) {
      EXPECT_LE(x(i) - p.lb(i), tl) << "bound " << i << " y=" << y;
    }
  }
  for (int j = 0; j < m; ++j) {
    const double ax = p.A.row(j).dot(x);
    const double mag = p.A.row(j).cwiseAbs().dot(x.cwiseAbs());
    const double tl = tol * (1.0 + std::abs(p.lbA(j)) + mag);
    const double tu = tol * (1.0 + std::abs(p.ubA(j)) + mag);
    EXPECT_GE(ax, p.lbA(j) - tl) << "row " << j;
    EXPECT_LE(ax, p.ubA(j) + tu) << "row " << j;
    const double y = s.y_rows(j);
    if (y > 0.0) {
      EXPECT_LE(p.ubA(j) - ax, tu) << "row " << j << " y=" << y;
    }
    if (y < 0.0) {
      EXPECT_LE(ax - p.lbA(j), tl) << "row " << j << " y=" << y;
    }
  }
  EXPECT_NEAR(s.objective, p.Objective(x), 1e-12 * (1.0 + std::abs(s.objective)));
}

int CountActive(const QpSolution& s) {
  return static_cast<int>((s.y_bounds.array() != 0.0).count() + (s.y_rows.array() != 0.0).count());
}

TEST(QpSolverTest, UnconstrainedMinimum) {
  QpProblem p;
  p.P = Eigen::Matrix2d{{4.0, 1.0}, {1.0, 3.0}};
  p.q = Eigen::Vector2d(1.0, -2.0);
  p.lb = Eigen::Vector2d::Constant(-kInf);
  p.ub = Eigen::Vector2d::Constant(kInf);
  QpSolver solver;
  ASSERT_TRUE(solver.Solve(p).ok());
  const Eigen::Vector2d expected = -p.P.ldlt().solve(p.q);
  EXPECT_EQ(solver.solution().status, QpStatus::kOptimal);
  EXPECT_LE((solver.solution().x - expected).norm(), 1e-14);
  EXPECT_EQ(solver.solution().iterations, 0);
  ExpectKkt(p, solver.solution());
}

TEST(QpSolverTest, KnownBoxAndRowSolution) {
  // min (x1-2)^2 + (x2-2)^2, x in [0,1.5]^2, x1 + x2 <= 2: optimum (1,1), row multiplier 2.
  QpProblem p;
  p.P = 2.0 * Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d(-4.0, -4.0);
  p.lb = Eigen::Vector2d::Zero();
  p.ub = Eigen::Vector2d::Constant(1.5);
  p.A = Eigen::RowVector2d(1.0, 1.0);
  p.lbA = Eigen::VectorXd::Constant(1, -kInf);
  p.ubA = Eigen::VectorXd::Constant(1, 2.0);
  QpSolver solver;
  ASSERT_TRUE(solver.Solve(p).ok());
  const QpSolution& s = solver.solution();
  ExpectKkt(p, s);
  EXPECT_NEAR(s.x(0), 1.0, 1e-12);
  EXPECT_NEAR(s.x(1), 1.0, 1e-12);
  EXPECT_NEAR(s.y_rows(0), 2.0, 1e-12);  // > 0: upper side active
  EXPECT_EQ(s.y_bounds(0), 0.0);
  // Flip to a lower side: x1 + x2 >= 3.5 with the box [0, 1.5] is infeasible; >= 2.9 is not.
  p.ubA(0) = kInf;
  p.lbA(0) = 2.9;
  p.P = 2.0 * Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d::Zero();
  ASSERT_TRUE(solver.Solve(p).ok());
  ExpectKkt(p, solver.solution());
  EXPECT_NEAR(solver.solution().x(0), 1.45, 1e-12);
  EXPECT_LT(solver.solution().y_rows(0), 0.0);
}

struct KktCase {
  RandomSpec spec;
  int count;
};

TEST(QpSolverTest, KktOnRandomProblems) {
  std::mt19937_64 rng(42);
  const std::vector<KktCase> cases = {
      {{2, 0, 1.0, 0.0, 0.2}, 30},        {{2, 3, 2.0, 0.0, 0.2}, 30},
      {{5, 4, 3.0, 0.0, 0.3, 0.2}, 30},   {{12, 8, 4.0, 0.0, 0.2}, 20},
      {{20, 40, 3.0, 0.0, 0.2, 0.1}, 10}, {{40, 0, 3.0, 0.0, 0.0}, 10},
      {{40, 30, 4.0, 0.0, 0.3}, 10},      {{80, 60, 4.0, 0.0, 0.2, 0.05}, 4},
      {{160, 0, 3.0, 0.0, 0.1}, 3},       {{160, 320, 4.0, 0.0, 0.2}, 2},
  };
  QpSolverSettings settings;
  settings.max_iterations = 2000;
  QpSolver solver(settings);
  solver.set_warm_start(false);
  int total = 0;
  for (const KktCase& c : cases) {
    for (int k = 0; k < c.count; ++k) {
      SCOPED_TRACE(testing::Message() << "n=" << c.spec.n << " m=" << c.spec.m << " k=" << k);
      const QpProblem p = RandomProblem(c.spec, rng);
      ASSERT_TRUE(solver.Solve(p).ok());
      ExpectKkt(p, solver.solution());
      total += CountActive(solver.solution());
    }
  }
  EXPECT_GT(total, 300);  // the problems do exercise constraints
}

TEST(QpSolverTest, KktOnBadlyScaledProblems) {
  // Variables on scales 1e5 apart and P with condition ~1e8 (before the variable scaling).
  std::mt19937_64 rng(7);
  const std::vector<KktCase> cases = {
      {{2, 2, 8.0, 5.0, 0.2}, 30},   {{6, 4, 8.0, 5.0, 0.2}, 30},
      {{20, 10, 8.0, 5.0, 0.2}, 20}, {{40, 20, 8.0, 5.0, 0.2, 0.1}, 10},
      {{80, 40, 8.0, 5.0, 0.2}, 4},  {{160, 160, 8.0, 5.0, 0.2}, 2},
  };
  QpSolverSettings settings;
  settings.max_iterations = 2000;
  QpSolver solver(settings);
  for (const KktCase& c : cases) {
    for (int k = 0; k < c.count; ++k) {
      SCOPED_TRACE(testing::Message() << "n=" << c.spec.n << " m=" << c.spec.m << " k=" << k);
      const QpProblem p = RandomProblem(c.spec, rng);
      ASSERT_TRUE(solver.Solve(p).ok());
      ExpectKkt(p, solver.solution());
    }
  }
}

// Exhaustive oracle: for every choice of (none | lower | upper) per bound and row, solve the
// equality-constrained QP; the minimum objective over primal feasible choices is the optimum.
struct Oracle {
  Eigen::VectorXd x;
  double objective = kInf;
  bool multipliers_ok = false;
};

Oracle Enumerate(const QpProblem& p) {
  const int n = p.num_variables();
  const int m = p.num_constraints();
  const int total = n + m;
  std::vector<Oracle> candidates;
  std::vector<int> side(total, -1);  // -1 lower, 0 inactive, +1 upper; counted in base 3
  auto normal = [&](int k) -> Eigen::VectorXd {
    if (k < n) return Eigen::VectorXd::Unit(n, k);
    return p.A.row(k - n).transpose();
  };
  auto bound = [&](int k, int s) {
    if (k < n) return s < 0 ? p.lb(k) : p.ub(k);
    return s < 0 ? p.lbA(k - n) : p.ubA(k - n);
  };
  while (true) {
    std::vector<int> act;
    bool ok = true;
    for (int k = 0; k < total; ++k) {
      if (side[k] != 0) {
        if (!std::isfinite(bound(k, side[k]))) ok = false;
        act.push_back(k);
      }
    }
    const int q = static_cast<int>(act.size());
    if (ok && q <= n) {
      Eigen::MatrixXd K = Eigen::MatrixXd::Zero(n + q, n + q);
      Eigen::VectorXd rhs(n + q);
      K.topLeftCorner(n, n) = p.P;
      rhs.head(n) = -p.q;
      for (int a = 0; a < q; ++a) {
        const Eigen::VectorXd nk = normal(act[a]);
        K.block(0, n + a, n, 1) = nk;
        K.block(n + a, 0, 1, n) = nk.transpose();
        rhs(n + a) = bound(act[a], side[act[a]]);
      }
      Eigen::FullPivLU<Eigen::MatrixXd> lu(K);
      if (lu.isInvertible()) {
        const Eigen::VectorXd sol = lu.solve(rhs);
        const Eigen::VectorXd x = sol.head(n);
        bool feasible = true;
        for (int i = 0; i < n && feasible; ++i) {
          feasible = x(i) >= p.lb(i) - 1e-10 * (1 + std::abs(p.lb(i))) &&
                     x(i) <= p.ub(i) + 1e-10 * (1 + std::abs(p.ub(i)));
        }
        for (int j = 0; j < m && feasible; ++j) {
          const double ax = p.A.row(j).dot(x);
          feasible = ax >= p.lbA(j) - 1e-10 * (1 + std::abs(p.lbA(j))) &&
                     ax <= p.ubA(j) + 1e-10 * (1 + std::abs(p.ubA(j)));
        }
        if (feasible) {
          // Multipliers y (the K system's unknowns) must have the side's sign (qp.h's y).
          bool signs_ok = true;
          for (int a = 0; a < q; ++a) {
            if (sol(n + a) * side[act[a]] < -1e-9 * (1.0 + p.q.norm())) signs_ok = false;
          }
          candidates.push_back({x, p.Objective(x), signs_ok});
        }
      }
    }
    int k = 0;
    while (k < total && side[k] == 1) side[k++] = -1;
    if (k == total) break;
    ++side[k];
  }
  // The optimum; with degenerate constraints several active sets give it, and at least one of
  // them must have multipliers of the right signs.
  Oracle best;
  for (const Oracle& c : candidates) {
    if (c.objective < best.objective) best = c;
  }
  best.multipliers_ok = false;
  for (const Oracle& c : candidates) {
    if (c.objective <= best.objective + 1e-10 * (1.0 + std::abs(best.objective)) &&
        (c.x - best.x).norm() <= 1e-8 * (1.0 + best.x.norm())) {
      best.multipliers_ok = best.multipliers_ok || c.multipliers_ok;
    }
  }
  return best;
}

TEST(QpSolverTest, MatchesExhaustiveEnumerationOnSmallProblems) {
  std::mt19937_64 rng(2024);
  QpSolver solver;
  int compared = 0;
  for (int k = 0; k < 60; ++k) {
    RandomSpec spec;
    spec.n = 2 + k % 5;  // 2..6
    spec.m = k % 5;      // 0..4
    spec.log10_cond = 3.0;
    spec.log10_var_scale = (k % 3 == 0) ? 4.0 : 0.0;
    spec.inf_fraction = 0.2;
    spec.equality_fraction = (k % 7 == 0) ? 0.3 : 0.0;
    const QpProblem p = RandomProblem(spec, rng);
    SCOPED_TRACE(testing::Message() << "k=" << k << " n=" << spec.n << " m=" << spec.m);
    const Oracle oracle = Enumerate(p);
    ASSERT_TRUE(std::isfinite(oracle.objective));  // feasible by construction
    EXPECT_TRUE(oracle.multipliers_ok);
    ASSERT_TRUE(solver.Solve(p).ok());
    const QpSolution& s = solver.solution();
    ASSERT_EQ(s.status, QpStatus::kOptimal);
    ExpectKkt(p, s);
    EXPECT_NEAR(s.objective, oracle.objective, 1e-8 * (1.0 + std::abs(oracle.objective)));
    for (int i = 0; i < spec.n; ++i) {
      EXPECT_NEAR(s.x(i), oracle.x(i), 1e-8 * (1.0 + oracle.x.lpNorm<Eigen::Infinity>()));
    }
    ++compared;
  }
  EXPECT_EQ(compared, 60);
}

QpProblem TwoVarInfeasible() {
  QpProblem p;
  p.P = Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d(1.0, -1.0);
  p.lb = Eigen::Vector2d::Zero();
  p.ub = Eigen::Vector2d::Ones();
  p.A = Eigen::RowVector2d(1.0, 1.0);
  p.lbA = Eigen::VectorXd::Constant(1, 3.0);
  p.ubA = Eigen::VectorXd::Constant(1, kInf);
  return p;
}

TEST(QpSolverTest, DetectsInfeasibility) {
  QpSolver solver;
  // x1 + x2 >= 3 with x in [0, 1]^2.
  ASSERT_TRUE(solver.Solve(TwoVarInfeasible()).ok());
  EXPECT_EQ(solver.solution().status, QpStatus::kInfeasible);

  // Two rows that contradict each other: x1 - x2 >= 1 and x1 - x2 <= -1 (no bounds).
  QpProblem p;
  p.P = Eigen::Matrix2d::Identity();
  p.q = Eigen::Vector2d::Zero();
  p.lb = Eigen::Vector2d::Constant(-kInf);
  p.ub = Eigen::Vector2d::Constant(kInf);
  p.A = Eigen::Matrix2d{{1.0, -1.0}, {-1.0, 1.0}};
  p.lbA = Eigen::Vector2d(1.0, 1.0);
  p.ubA = Eigen::Vector2d(kInf, kInf);
  ASSERT_TRUE(solver.Solve(p).ok());
  EXPECT_EQ(solver.solution().status, QpStatus::kInfeasible);

  // A zero row with 0 outside [lbA, ubA].
  p.A.setZero();
  p.lbA = Eigen::Vector2d(-1.0, 0.5);
  ASSERT_TRUE(solver.Solve(p).ok());
  EXPECT_EQ(solver.solution().status, QpStatus::kInfeasible);
  p.lbA = Eigen::Vector2d(-1.0, -0.5);  // now satisfied: rows are ignored
  ASSERT_TRUE(solver.Solve(p).ok());
  ExpectKkt(p, solver.solution());

  // Random feasible problem made infeasible by a row beyond the box's reach, warm and cold.
  std::mt19937_64 rng(5);
  for (int k = 0; k < 10; ++k) {
    RandomSpec spec{10, 5, 3.0, 2.0, 0.0};
    QpProblem r = RandomProblem(spec, rng);
    ASSERT_TRUE(solver.Solve(r).ok());
    ASSERT_EQ(solver.solution().status, QpStatus::kOptimal);
    // sum_i x_i / scale >= (max over the box) + margin.
    const Eigen::VectorXd a = Eigen::VectorXd::Ones(10);
    const double reach = a.dot(r.ub);
    r.A.row(0) = a.transpose();
    r.lbA(0) = reach + 1.0;
    r.ubA(0) = kInf;
    ASSERT_TRUE(solver.Solve(r).ok());
    EXPECT_EQ(solver.solution().status, QpStatus::kInfeasible) << k;
  }
}

TEST(QpSolverTest, EqualityRowsAndFixedVariables) {
  std::mt19937_64 rng(11);
  QpSolver solver;
  for (int k = 0; k < 20; ++k) {
    Eigen::VectorXd xf;
    QpProblem p = RandomProblem({8, 4, 3.0, 1.0, 0.0, 0.5}, rng, &xf);
    p.lb(2) = p.ub(2) = xf(2);  // a fixed variable; the rows stay feasible at xf
    ASSERT_TRUE(solver.Solve(p).ok());
    ExpectKkt(p, solver.solution());
    EXPECT_NEAR(solver.solution().x(2), p.lb(2), 1e-14 * std::abs(p.lb(2)));
  }
}

// Appends rows that are degenerate at the optimum: duplicates of rows and of bounds, a scaled
// copy and the sum of two rows with the summed bounds.
QpProblem WithDegenerateRows(const QpProblem& p) {
  const int n = p.num_variables();
  const int m = p.num_constraints();
  QpProblem r = p;
  const int extra = 5;
  r.A.conservativeResize(m + extra, n);
  r.lbA.conservativeResize(m + extra);
  r.ubA.conservativeResize(m + extra);
  r.A.row(m) = p.A.row(0);
  r.lbA(m) = p.lbA(0);
  r.ubA(m) = p.ubA(0);
  r.A.row(m + 1) = 1e3 * p.A.row(1);
  r.lbA(m + 1) = 1e3 * p.lbA(1);
  r.ubA(m + 1) = 1e3 * p.ubA(1);
  r.A.row(m + 2) = p.A.row(0) + p.A.row(1);
  r.lbA(m + 2) = p.lbA(0) + p.lbA(1);  // -inf stays -inf
  r.ubA(m + 2) = p.ubA(0) + p.ubA(1);
  for (int e = 0; e < 2; ++e) {
    r.A.row(m + 3 + e) = Eigen::RowVectorXd::Unit(n, e);
    r.lbA(m + 3 + e) = p.lb(e);
    r.ubA(m + 3 + e) = p.ub(e);
  }
  return r;
}

TEST(QpSolverTest, DegenerateConstraints) {
  std::mt19937_64 rng(13);
  QpSolver warm;
  QpSolver cold;
  cold.set_warm_start(false);
  for (int k = 0; k < 40; ++k) {
    SCOPED_TRACE(testing::Message() << "k=" << k);
    QpProblem p = RandomProblem({4 + k % 10, 3, 2.0, (k % 2) * 3.0, 0.1, 0.0}, rng);
    p.q *= 1.0 + k % 4;  // more active constraints
    const QpProblem d = WithDegenerateRows(p);
    ASSERT_TRUE(cold.Solve(p).ok());
    ExpectKkt(p, cold.solution());
    const Eigen::VectorXd x_plain = cold.solution().x;
    ASSERT_TRUE(cold.Solve(d).ok());
    ExpectKkt(d, cold.solution());
    QpProblem d2 = d;
    d2.q *= 0.9;
    ASSERT_TRUE(warm.Solve(d2).ok());  // stores a degenerate working set
    ExpectKkt(d2, warm.solution());
    ASSERT_TRUE(warm.Solve(d).ok());  // hot start from it
    ExpectKkt(d, warm.solution());
    // The extra rows are redundant: same minimiser.
    const double xs = 1.0 + x_plain.lpNorm<Eigen::Infinity>();
    EXPECT_LE((cold.solution().x - x_plain).lpNorm<Eigen::Infinity>(), 1e-8 * xs);
    EXPECT_LE((warm.solution().x - x_plain).lpNorm<Eigen::Infinity>(), 1e-8 * xs);
  }
}

// A slowly changing sequence, as in MPC: q and the box drift a little each step.
std::vector<QpProblem> DriftingSequence(int n, int m, int steps, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  QpProblem base = RandomProblem({n, m, 3.0, 2.0, 0.0}, rng);
  std::vector<QpProblem> seq;
  Eigen::VectorXd dq = Eigen::VectorXd::Zero(n);
  for (int t = 0; t < steps; ++t) {
    QpProblem p = base;
    for (int i = 0; i < n; ++i) dq(i) += 0.02 * normal(rng) * std::abs(base.q(i));
    p.q = base.q + dq;
    p.P += 1e-3 * t * Eigen::MatrixXd(p.P.diagonal().asDiagonal());
    seq.push_back(p);
  }
  return seq;
}

TEST(QpSolverTest, WarmStartMatchesColdWithFewerIterations) {
  for (const auto& [n, m] : std::vector<std::pair<int, int>>{{40, 0}, {30, 20}, {80, 40}}) {
    SCOPED_TRACE(testing::Message() << "n=" << n << " m=" << m);
    const std::vector<QpProblem> seq = DriftingSequence(n, m, 40, 99 + n);
    QpSolverSettings settings;
    settings.max_iterations = 1000;
    QpSolver warm(settings);
    QpSolver cold(settings);
    cold.set_warm_start(false);
    long warm_iters = 0;
    long cold_iters = 0;
    int zero_iteration_solves = 0;
    for (const QpProblem& p : seq) {
      ASSERT_TRUE(warm.Solve(p).ok());
      ASSERT_TRUE(cold.Solve(p).ok());
      ExpectKkt(p, warm.solution());
      ExpectKkt(p, cold.solution());
      const double xs = 1.0 + cold.solution().x.lpNorm<Eigen::Infinity>();
      EXPECT_LE((warm.solution().x - cold.solution().x).lpNorm<Eigen::Infinity>(), 1e-8 * xs);
      EXPECT_NEAR(warm.solution().objective, cold.solution().objective,
                  1e-10 * (1.0 + std::abs(cold.solution().objective)));
      warm_iters += warm.solution().iterations;
      cold_iters += cold.solution().iterations;
      zero_iteration_solves += warm.solution().iterations == 0;
    }
    EXPECT_LT(warm_iters * 2, cold_iters) << warm_iters << " vs " << cold_iters;
    EXPECT_GT(zero_iteration_solves, 5);
  }
}

// After an optimum with no active constraint the next solve is hot-started from the empty
// working set: exact when the new minimiser is inside the bounds (0 iterations), and when it is
// not (the violated bounds join the working set) the result is still the optimum.
TEST(QpSolverTest, WarmStartFromAnEmptyWorkingSet) {
  std::mt19937_64 rng(7);
  for (int n : {2, 10, 40}) {
    SCOPED_TRACE(testing::Message() << "n=" << n);
    QpProblem p = RandomProblem({n, 0, 2.0, 0.0, 0.0}, rng);
    // Bounds far away: the unconstrained minimiser is the optimum.
    const Eigen::VectorXd free_min = -p.P.ldlt().solve(p.q);
    p.lb = free_min.array() - 10.0 * (1.0 + free_min.array().abs());
    p.ub = free_min.array() + 10.0 * (1.0 + free_min.array().abs());
    QpSolver warm;
    QpSolver cold;
    cold.set_warm_start(false);
    ASSERT_TRUE(warm.Solve(p).ok());
    ASSERT_EQ(warm.working_set_size(), 0);

    QpProblem inside = p;
    inside.q *= 1.01;
    ASSERT_TRUE(warm.Solve(inside).ok());
    ASSERT_TRUE(cold.Solve(inside).ok());
    ExpectKkt(inside, warm.solution());
    EXPECT_EQ(warm.solution().iterations, 0);
    EXPECT_LE((warm.solution().x - cold.solution().x).lpNorm<Eigen::Infinity>(),
              1e-10 * (1.0 + cold.solution().x.lpNorm<Eigen::Infinity>()));

    // Now the box cuts the minimiser off on every variable.
    QpProblem outside = inside;
    const Eigen::VectorXd m2 = -inside.P.ldlt().solve(inside.q);
    outside.lb = m2.array() + 0.1 * (1.0 + m2.array().abs());
    outside.ub = outside.lb.array() + 1.0;
    ASSERT_TRUE(warm.Solve(outside).ok());
    ASSERT_TRUE(cold.Solve(outside).ok());
    ExpectKkt(outside, warm.solution());
    EXPECT_GT(warm.solution().iterations, 0);
    EXPECT_NEAR(warm.solution().objective, cold.solution().objective,
                1e-10 * (1.0 + std::abs(cold.solution().objective)));
  }
}

TEST(QpSolverTest, WarmStartSurvivesChangedStructure) {
  // The stored working set refers to bounds that become infinite and to a row whose sides swap.
  std::mt19937_64 rng(3);
  QpSolver solver;
  QpProblem p = RandomProblem({10, 4, 2.0, 0.0, 0.0}, rng);
  p.q *= 20.0;  // push the optimum onto many constraints
  ASSERT_TRUE(solver.Solve(p).ok());
  ExpectKkt(p, solver.solution());
  ASSERT_GT(solver.working_set_size(), 2);
  QpProblem r = p;
  r.lb.setConstant(-kInf);
  r.ub.setConstant(kInf);
  ASSERT_TRUE(solver.Solve(r).ok());
  ExpectKkt(r, solver.solution());
  r.q = -r.q;
  ASSERT_TRUE(solver.Solve(r).ok());
  ExpectKkt(r, solver.solution());
  ASSERT_TRUE(solver.Solve(p).ok());
  ExpectKkt(p, solver.solution());
  // Other dimensions: the working set is not used (and must not crash).
  QpProblem small = RandomProblem({3, 1, 1.0, 0.0, 0.0}, rng);
  ASSERT_TRUE(solver.Solve(small).ok());
  ExpectKkt(small, solver.solution());
  solver.ResetWorkingSet();
  EXPECT_EQ(solver.working_set_size(), 0);
  ASSERT_TRUE(solver.Solve(p).ok());
  ExpectKkt(p, solver.solution());
}

TEST(QpSolverTest, IterationLimit) {
  // The box optimum has every bound active: needs n additions.
  QpProblem p;
  const int n = 6;
  p.P = Eigen::MatrixXd::Identity(n, n) + Eigen::MatrixXd::Constant(n, n, 0.1);
  p.q = Eigen::VectorXd::Constant(n, -10.0);
  p.lb = Eigen::VectorXd::Zero(n);
  p.ub = Eigen::VectorXd::Ones(n);
  QpSolverSettings settings;
  settings.max_iterations = 1;
  QpSolver limited(settings);
  ASSERT_TRUE(limited.Solve(p).ok());
  EXPECT_EQ(limited.solution().status, QpStatus::kIterationLimit);
  EXPECT_EQ(limited.solution().iterations, 1);
  EXPECT_EQ(limited.working_set_size(), 0);  // not stored: not optimal
  QpSolver full;
  ASSERT_TRUE(full.Solve(p).ok());
  ExpectKkt(p, full.solution());
  EXPECT_EQ(full.solution().iterations, n);
  // Hot started from the full solver's optimum, the same cap suffices (0 iterations).
  ASSERT_TRUE(full.Solve(p).ok());
  EXPECT_EQ(full.solution().iterations, 0);
}

TEST(QpSolverTest, DefaultIterationCapScalesWithTheProblemSize) {
  EXPECT_EQ(QpIterationCap(40, 0), 200);
  EXPECT_EQ(QpIterationCap(400, 0), 1600);
  EXPECT_EQ(QpIterationCap(400, 400), 3200);
  EXPECT_LE(QpSolverSettings{}.max_iterations, 0) << "the default is automatic";
  // As large as the MPC's largest problem (N = Nc = 200: 400 inputs), with
  // every bound active at the optimum: a cold solve needs 400 additions.
  QpProblem p;
  const int n = 400;
  p.P = Eigen::MatrixXd::Identity(n, n) + Eigen::MatrixXd::Constant(n, n, 0.01);
  p.q = Eigen::VectorXd::Constant(n, -10.0);
  p.lb = Eigen::VectorXd::Constant(n, -1.0);
  p.ub = Eigen::VectorXd::Ones(n);
  QpSolverSettings fixed;
  fixed.max_iterations = 200;  // the former default
  QpSolver capped(fixed);
  ASSERT_TRUE(capped.Solve(p).ok());
  EXPECT_EQ(capped.solution().status, QpStatus::kIterationLimit);
  QpSolver automatic;
  ASSERT_TRUE(automatic.Solve(p).ok());
  ExpectKkt(p, automatic.solution());
  EXPECT_EQ(automatic.solution().iterations, n);
}

TEST(QpSolverTest, InvalidProblemsAreRejectedWithoutStateChange) {
  // Cold: a hot start that succeeds factorises only the free block of P, so an indefinite P
  // is reliably detected only by a full factorisation (documented in qp_solver.h).
  QpSolver solver;
  solver.set_warm_start(false);
  const QpProblem good = TwoVarInfeasible();
  QpProblem feasible = good;
  feasible.lbA(0) = 1.0;
  ASSERT_TRUE(solver.Solve(feasible).ok());
  const QpSolution before = solver.solution();
  const int ws_before = solver.working_set_size();
  ASSERT_GT(ws_before, 0);

  std::vector<QpProblem> bad;
  QpProblem b = feasible;
  b.P(0, 1) = std::nan("");
  bad.push_back(b);
  b = feasible;
  b.q(1) = kInf;
  bad.push_back(b);
  b = feasible;
  b.A(0, 0) = std::nan("");
  bad.push_back(b);
  b = feasible;
  b.lb(0) = std::nan("");
  bad.push_back(b);
  b = feasible;
  b.ubA(0) = std::nan("");
  bad.push_back(b);
  b = feasible;
  b.lb(1) = 2.0;  // lb > ub
  bad.push_back(b);
  b = feasible;
  b.lbA(0) = 5.0;
  b.ubA(0) = 4.0;  // lbA > ubA
  bad.push_back(b);
  b = feasible;
  b.lb(0) = kInf;  // infinite on the wrong side
  b.ub(0) = kInf;
  bad.push_back(b);
  b = feasible;
  b.P = Eigen::Matrix3d::Identity();
  bad.push_back(b);
  b = feasible;
  b.lb = Eigen::Vector3d::Zero();
  bad.push_back(b);
  b = feasible;
  b.A = Eigen::RowVector3d(1.0, 1.0, 1.0);
  bad.push_back(b);
  b = feasible;
  b.lbA = Eigen::Vector2d::Zero();
  bad.push_back(b);
  b = feasible;
  b.P(0, 0) = -1.0;  // not definite
  bad.push_back(b);
  b = feasible;
  b.P = Eigen::Matrix2d{{1.0, 2.0}, {2.0, 1.0}};  // indefinite with a positive diagonal
  bad.push_back(b);
  for (size_t i = 0; i < bad.size(); ++i) {
    const absl::Status s = solver.Solve(bad[i]);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << i << ": " << s;
    EXPECT_EQ(solver.solution().x, before.x) << i;
    EXPECT_EQ(solver.solution().status, before.status) << i;
    EXPECT_EQ(solver.solution().objective, before.objective) << i;
    EXPECT_EQ(solver.working_set_size(), ws_before) << i;
  }
  // Other dimensions and an indefinite P (positive diagonal): rejected after validation, by
  // the factorisation; the last solution and working set are kept all the same.
  QpProblem three;
  three.P = Eigen::Matrix3d{{1.0, 2.0, 0.0}, {2.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
  three.q = Eigen::Vector3d(1.0, 2.0, 3.0);
  three.lb = Eigen::Vector3d::Constant(-kInf);
  three.ub = Eigen::Vector3d::Constant(kInf);
  three.A.resize(0, 3);
  three.lbA.resize(0);
  three.ubA.resize(0);
  EXPECT_TRUE(three.Validate().ok());
  EXPECT_EQ(solver.Solve(three).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(solver.solution().x, before.x);
  EXPECT_EQ(solver.working_set_size(), ws_before);
  EXPECT_TRUE(feasible.Validate().ok());
  // An empty A may be 0x0.
  QpProblem no_rows = feasible;
  no_rows.A.resize(0, 0);
  no_rows.lbA.resize(0);
  no_rows.ubA.resize(0);
  EXPECT_TRUE(no_rows.Validate().ok());
  ASSERT_TRUE(solver.Solve(no_rows).ok());
  ExpectKkt(no_rows, solver.solution());
}

TEST(QpSolverTest, AllocationCounterWorks) {
  if (!test_support::AllocationCountingAvailable()) GTEST_SKIP() << "no allocation counting here";
  long count = 0;
  {
    test_support::AllocationCounter counter;
    Eigen::VectorXd v(100);
    v.setZero();
    count = counter.count();
  }
  EXPECT_GT(count, 0);
}

TEST(QpSolverTest, NoHeapAllocationAfterFirstSolve) {
  if (!test_support::AllocationCountingAvailable()) GTEST_SKIP() << "no allocation counting here";
  struct Dims {
    int n, m;
  };
  for (const Dims& d : {Dims{40, 0}, Dims{30, 20}, Dims{160, 100}}) {
    SCOPED_TRACE(testing::Message() << "n=" << d.n << " m=" << d.m);
    std::mt19937_64 rng(100 + d.n);
    const QpProblem first = RandomProblem({d.n, d.m, 3.0, 2.0, 0.1}, rng);
    // A small perturbation (hot start accepted) and a large one (the dual method runs).
    QpProblem near = first;
    near.q *= 1.0001;
    QpProblem far = RandomProblem({d.n, d.m, 3.0, 2.0, 0.1}, rng);
    QpSolverSettings settings;
    settings.max_iterations = 1000;
    for (bool warm : {false, true}) {
      QpSolver solver(settings);
      solver.set_warm_start(warm);
      ASSERT_TRUE(solver.Solve(first).ok());
      ASSERT_EQ(solver.solution().status, QpStatus::kOptimal);
      long allocations = 0;
      for (const QpProblem* p : std::vector<const QpProblem*>{&near, &far, &first}) {
        absl::Status s;
        {
          test_support::AllocationCounter counter;
          s = solver.Solve(*p);
          allocations += counter.count();
        }
        ASSERT_TRUE(s.ok()) << s;
        ExpectKkt(*p, solver.solution());
      }
      EXPECT_EQ(allocations, 0) << (warm ? "warm" : "cold");
      // The infeasible outcome allocates nothing either.
      if (d.m > 0) {
        QpProblem infeasible = first;
        infeasible.A.row(0).setZero();
        infeasible.lbA(0) = 1.0;
        infeasible.ubA(0) = kInf;
        test_support::AllocationCounter counter;
        ASSERT_TRUE(solver.Solve(infeasible).ok());
        EXPECT_EQ(counter.count(), 0);
        EXPECT_EQ(solver.solution().status, QpStatus::kInfeasible);
      }
    }
  }
}

}  // namespace
}  // namespace shipctl::control
