// Dense convex quadratic programs and the contract shared by their solvers.
//
//   minimise    0.5 x' P x + q' x
//   subject to  lb  <= x   <= ub        (simple bounds, handled specially)
//               lbA <= A x <= ubA       (general two-sided rows)
//
// P is symmetric positive definite. Infinite entries in lb/ub/lbA/ubA mean
// "no bound". Dimensions: n variables, m general rows (m may be 0).
#ifndef SHIPCTL_CONTROL_QP_H_
#define SHIPCTL_CONTROL_QP_H_

#include "absl/status/status.h"
#include <Eigen/Core>

namespace shipctl::control {

struct QpProblem {
  Eigen::MatrixXd P;    // n x n, symmetric positive definite
  Eigen::VectorXd q;    // n
  Eigen::VectorXd lb;   // n
  Eigen::VectorXd ub;   // n
  Eigen::MatrixXd A;    // m x n
  Eigen::VectorXd lbA;  // m
  Eigen::VectorXd ubA;  // m

  int num_variables() const { return static_cast<int>(q.size()); }
  int num_constraints() const { return static_cast<int>(A.rows()); }
  // OK when sizes agree, entries are finite (bounds may be +-inf) and
  // lb <= ub, lbA <= ubA. Does not check definiteness.
  absl::Status Validate() const;
  double Objective(const Eigen::VectorXd& x) const { return 0.5 * x.dot(P * x) + q.dot(x); }
};

enum class QpStatus {
  kOptimal,         // KKT conditions hold to the solver's tolerance
  kIterationLimit,  // stopped at max_iterations; x is the last iterate
  kInfeasible,      // the constraints admit no point
  kNotRun,
};

struct QpSolution {
  Eigen::VectorXd x;  // n
  // Multipliers, sign convention: y > 0 on an active upper bound, y < 0 on an
  // active lower bound, 0 when inactive. Stationarity: P x + q + y_bounds +
  // A' y_rows = 0.
  Eigen::VectorXd y_bounds;  // n
  Eigen::VectorXd y_rows;    // m
  QpStatus status = QpStatus::kNotRun;
  int iterations = 0;
  double objective = 0.0;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_QP_H_
