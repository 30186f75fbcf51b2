// Exact dense solver for strictly convex QPs (qp.h): the dual active-set method of Goldfarb and
// Idnani (Math. Programming 27, 1983), hot-started from the previous optimal working set.
//
// How it works, briefly:
//  - Scaling: variables are scaled so that diag(P) = 1 (x = D x~, D = diag(P)^-1/2), general rows
//    are then normalised to unit 2-norm, so variables of very different magnitudes (forces of
//    1e5 N next to O(1) quantities) give a well-scaled problem. Results are unscaled on return.
//  - Simple bounds are unit rows that are never formed: their normal is e_i, so J' n is a row of
//    J and the slack is one subtraction. Two-sided bounds and rows lo <= a'x <= hi are two
//    one-sided constraints of which at most one is in the working set.
//  - The factorisation is the Goldfarb-Idnani one: P = U U' (Cholesky), J = U^-T Q,
//    [R; 0] = Q' U^-1 N for the active normals N, updated with Givens rotations when a
//    constraint is added or dropped. The Cholesky is taken in a variable order that puts the
//    hot-start working set's bounds first, so that they enter the factorisation without any
//    rotation. The final point and multipliers get a step of iterative refinement.
//  - Hot start (the previous optimal working set, possibly empty, pruned of constraints that no
//    longer exist):
//    first solved directly on the reduced system (Cholesky of the free variables' Hessian plus
//    a Schur complement for the active rows); if that point is not optimal, up to 3
//    primal-dual active-set steps (drop negative multipliers, add violated constraints) are
//    tried the same way. A KKT point is the optimum (strict convexity), so these only guess
//    the working set; if they fail the dual method starts from the last working set tried
//    (its dual feasible part), which keeps the result exact and the method convergent.
//  - P must be symmetric (qp.h); it is not symmetrised. Multipliers follow qp.h's convention.
//
// Allocation: after the first Solve with given dimensions (n, m), further Solves with the same
// dimensions do not allocate on the heap. A solver object is not thread-safe; use one per thread.
#ifndef SHIPCTL_CONTROL_QP_SOLVER_H_
#define SHIPCTL_CONTROL_QP_SOLVER_H_

#include <vector>

#include "absl/status/status.h"
#include <Eigen/Core>

#include "control/qp.h"

namespace shipctl::control {

// The automatic iteration cap for a problem of n variables and m general rows:
// max(200, 4 (n + m)). A cold solve adds at least every constraint of the optimal working set
// (up to n of them) and drops some on the way; measured on the MPC's largest problems (N = Nc =
// 200: n = 400, with rate rows m = 400, the default weights): from rest 100 m off a
// line-arc-line path cold solves take up to 239 iterations without rate rows and 613 with them,
// which a fixed cap of 200 cuts off (solver fallback); with tight rate bounds (50 N, 20 N m)
// 0.3 m off a line, 2,600-2,840, which 2 (n + m) = 1,600 cut off and this cap does not.
int QpIterationCap(int num_variables, int num_rows);

struct QpSolverSettings {
  // Cap on working-set changes: each constraint added or dropped (by the dual method or by a
  // hot start's active-set steps) counts as one iteration. <= 0 (the default): QpIterationCap of
  // each problem's dimensions.
  int max_iterations = 0;
  // Feasibility tolerance, relative to (1 + |bound|), in the scaled problem; also the relative
  // tolerance (relative to 1 + |g|_inf, scaled) on the sign of multipliers when a hot-start
  // working set is accepted directly.
  double tolerance = 1e-9;
};

class QpSolver {
 public:
  explicit QpSolver(QpSolverSettings settings = {});

  // Validates the problem (sizes, NaN, lb <= ub, lbA <= ubA): on failure returns
  // InvalidArgument and changes no state. A P that turns out not to be positive definite
  // (Cholesky breakdown) is also InvalidArgument with no state change; it is detected when the
  // full factorisation is needed (a hot start that succeeds only factorises the free block).
  // Otherwise solves and returns OK; the outcome is solution().status:
  //   kOptimal         KKT conditions hold to the tolerance; x, multipliers, objective filled.
  //   kIterationLimit  the iteration cap reached; x is the last iterate (not feasible in
  //                    general).
  //   kInfeasible      the constraints admit no point; x is the last iterate.
  absl::Status Solve(const QpProblem& problem);

  // Result of the last Solve that returned OK (status kNotRun before the first).
  const QpSolution& solution() const { return solution_; }

  const QpSolverSettings& settings() const { return settings_; }

  // Hot start (default on): when the dimensions equal those of the last optimal solve, start
  // from its working set; iterations then count only the changes to it. Turning it off does
  // not forget the working set. A cold solve depends on the problem alone: it first checks
  // the unconstrained minimiser (one Cholesky of P; optimal, with 0 iterations, when it
  // satisfies every constraint) and otherwise runs the dual method from it.
  void set_warm_start(bool on) { warm_start_ = on; }
  bool warm_start() const { return warm_start_; }
  // Forgets the stored working set: the next Solve starts cold.
  void ResetWorkingSet() {
    ws_size_ = 0;
    ws_n_ = -1;
    ws_m_ = -1;
  }
  // Size of the stored working set (active bounds and rows of the last optimal solve).
  int working_set_size() const { return ws_size_; }

 private:
  // A one-sided constraint: index k < n is the bound on x_k, k >= n is general row k - n.
  // sigma = +1 for the lower side (normal +a, sigma a'x >= sigma lo), -1 for the upper side.
  struct Constraint {
    int k;
    int sigma;
  };

  void Resize(int n, int m);
  // Fills the scaled problem; false when diag(P) has an entry <= 0.
  bool ScaleProblem(const QpProblem& problem);
  // Keeps the stored working set's constraints that exist (finite side, row not skipped),
  // without duplicates, in the order stored.
  void PruneWorkingSet();
  // Hot start: solves on the working set's equalities directly (reduced Cholesky) and, while
  // that point is not optimal, takes up to a few primal-dual active-set steps (drop members
  // with negative multipliers, add violated constraints). True when optimal; otherwise the
  // dual method starts from the last working set tried. `max_attempts` bounds the direct
  // solves (1: only the working set as given).
  bool TryWorkingSet(int max_attempts);
  // Equality-constrained minimum on ws_pruned_: x_, lam_ (rows), tmp_n_ (stationarity
  // residual; at fixed variables the bound multipliers). False when singular.
  bool DirectSolve(int* num_rows, int* num_free);
  // Orders the variables (perm_): the pruned working set's bounds first, then the free ones.
  // Returns the number of leading bounds (0 when not hot starting).
  int OrderVariables(bool hot);
  // G(perm, perm) = U U' (U upper triangular, a Cholesky of the reversed order) and J = U^-T
  // stored with rows in the original variable order. J is lower triangular in perm order, so
  // the first nb bounds of perm are already factorised: J'[e_perm0 .. e_perm(nb-1)] = [R; 0].
  // False when the factorisation breaks down (P not positive definite).
  bool FactorizeFull();
  // Dual method from the current active set; sets status_ and iterations_.
  void RunDual();
  // Makes the first nb bounds of perm_ active (no rotations needed, see FactorizeFull), adds
  // the pruned working set's rows, solves on these equalities and drops constraints until the
  // multipliers are non-negative (the dual feasible start RunDual needs).
  void WarmStartActiveSet(int nb);

  // sigma a_k'x - sigma bound (>= 0 when satisfied), from x_ (rows: fresh dot product).
  double Slack(int k, int sigma) const;
  double Bound(int k, int sigma) const;  // the bound of the side (scaled)
  double FeasTol(int k, int sigma) const;
  void ComputeD(int k, int sigma);  // d_ = J' n
  void AddActive(int k, int sigma, double u);
  void DropActive(int l);
  // One step of iterative refinement of (x_, u_) on the active set (also the equality solve).
  void RefineOnActiveSet();
  void SetUnconstrainedMinimum();  // x_ = -G^-1 g, no active constraints
  // Minimum on the active set's equalities from x0_ (the unconstrained minimum), no refinement.
  void SolveFromUnconstrainedMinimum();
  void WriteSolution(const QpProblem& problem);
  void StoreWorkingSet();

  QpSolverSettings settings_;
  int max_iterations_ = 0;  // the cap of the current Solve
  bool warm_start_ = true;
  QpSolution solution_;

  int n_ = -1;
  int m_ = -1;

  // Scaled problem: min 0.5 x'Gx + g'x, lb_ <= x <= ub_, lbA_ <= At_' x <= ubA_.
  Eigen::MatrixXd G_;
  Eigen::VectorXd g_;
  Eigen::VectorXd dvar_;  // x_original = dvar_ .* x_scaled
  Eigen::VectorXd lb_, ub_;
  Eigen::MatrixXd At_;     // n x m, column j = normalised scaled row j
  Eigen::VectorXd rnorm_;  // row j original = rnorm_(j) * scaled row j (in scaled variables)
  Eigen::VectorXd lbA_, ubA_;
  std::vector<char> row_skip_;  // zero or absent rows
  bool zero_row_infeasible_ = false;

  // Goldfarb-Idnani state.
  Eigen::MatrixXd L_, J_, R_;
  Eigen::VectorXd x_, u_, d_, z_, r_, Ax_, tmp_n_, tmp_n2_, tmp_q_, x0_;
  std::vector<Constraint> active_;
  std::vector<int> active_pos_;  // per k: position in active_, or -1
  int nact_ = 0;
  int iterations_ = 0;
  QpStatus status_ = QpStatus::kNotRun;

  // Stored working set (last optimal solve).
  std::vector<Constraint> ws_;
  int ws_size_ = 0;
  int ws_n_ = -1;  // dimensions of the problem the working set belongs to
  int ws_m_ = -1;
  std::vector<Constraint> ws_pruned_;
  int ws_pruned_size_ = 0;

  // Hot-start direct solve workspaces.
  Eigen::MatrixXd Gff_, V_, S_;
  Eigen::VectorXd lam_, w_, dl_;
  std::vector<int> free_idx_;
  std::vector<int> perm_;
  std::vector<int> fixed_;           // per variable: 0 free, else the side of its active bound
  std::vector<char> seen_;           // per constraint index k, scratch for PruneWorkingSet
  std::vector<Constraint> ws_rows_;  // active rows of the working set tried directly
  std::vector<Constraint> ws_next_;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_QP_SOLVER_H_
