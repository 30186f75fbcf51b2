// Genetic-algorithm solver of the QP of qp.h: the paper's method (section 3.5, MATLAB `ga`),
// kept as a baseline to compare cost and time with the exact QpSolver.
//
// Per generation, as MATLAB's ga does by default: the elite survive unchanged; of the other
// places a fraction is filled by blend (BLX-alpha) crossover of two parents chosen by
// tournament, the rest by gaussian mutation of one parent with a spread that shrinks linearly
// over the generations. Constraints:
//  - simple bounds are honoured exactly: initial individuals are sampled inside them and every
//    child is clipped to them;
//  - general rows are repaired (a few passes of cyclic projection onto the violated rows, each
//    pass followed by clipping to the bounds); individuals that stay infeasible compete by
//    Deb's rules (any feasible point beats any infeasible one, infeasible ones by total
//    violation), so the result is feasible whenever a feasible individual was ever found.
// It is a fair GA: the population is never seeded with the unconstrained minimiser; optionally
// (off by default) the previous solution joins the first population as one individual.
//
// Deterministic: the generator (std::mt19937_64 with its own uniform and normal transforms) is
// reseeded with `seed` at each Solve, so the same problem and settings give the same x.
// A GA cannot prove optimality: kOptimal means "finished with a feasible point"; multipliers are
// not computed (left 0); iterations = generations completed.
//
// Bounded by the step budget (step_budget.h): when one is installed on the calling thread, Solve
// looks at it every few evaluations and, once it is exhausted (deadline passed, caller gone),
// stops and returns the best individual of the last complete generation (stopped_early(); fewer
// iterations than generations). Only a run to completion is reproducible from the seed.
#ifndef SHIPCTL_CONTROL_GA_SOLVER_H_
#define SHIPCTL_CONTROL_GA_SOLVER_H_

#include <cstdint>
#include <random>
#include <vector>

#include "absl/status/status.h"
#include <Eigen/Core>

#include "control/qp.h"

namespace shipctl::control {

struct GaSolverSettings {
  int population = 60;
  int generations = 60;
  uint64_t seed = 1;
  int elite_count = 3;              // MATLAB: ceil(0.05 * population)
  double crossover_fraction = 0.8;  // MATLAB's default
  int tournament_size = 2;
  double blend_alpha = 0.5;  // BLX-alpha: genes drawn from the parents' range +- alpha
  // Gaussian mutation standard deviation at generation g (0-based): mutation_scale *
  // range_i * (1 - g / generations), range_i the sampling width of variable i.
  double mutation_scale = 0.5;
  // Half-width of the sampling interval of a variable without a finite bound on a side.
  double initial_range = 10.0;
  int repair_passes = 3;
  // A row counts as satisfied when violated by at most row_tolerance * (1 + |bound|).
  double row_tolerance = 1e-9;
  // Put the previous solution (same dimensions, feasible) into the first population.
  bool include_previous_solution = false;

  // OK when population >= 2, generations >= 1, 0 <= elite_count < population,
  // crossover_fraction in [0, 1], tournament_size >= 1, the scales finite and >= 0
  // (initial_range > 0), repair_passes >= 0.
  absl::Status Validate() const;
};

class GaSolver {
 public:
  explicit GaSolver(GaSolverSettings settings = {});

  // Invalid problem or settings -> InvalidArgument, no state change. Otherwise returns OK and
  // solution().status is kOptimal (finished with a feasible point, not proven optimal) or
  // kInfeasible (no individual satisfied the rows; x is the least violating one).
  absl::Status Solve(const QpProblem& problem);

  const QpSolution& solution() const { return solution_; }
  // Whether the last Solve stopped on its step budget before all generations.
  bool stopped_early() const { return stopped_early_; }
  const GaSolverSettings& settings() const { return settings_; }

 private:
  void Resize(int n, int m, int pop);
  // Objective and total (row-normalised) violation of column i of `pop`; repairs it first.
  void Evaluate(const QpProblem& problem, Eigen::MatrixXd& pop, int i, Eigen::VectorXd& cost,
                Eigen::VectorXd& viol, std::vector<char>& feasible);
  void Clip(const QpProblem& problem, Eigen::Ref<Eigen::VectorXd> x) const;
  void Rank(const Eigen::VectorXd& cost, const Eigen::VectorXd& viol,
            const std::vector<char>& feasible);
  int Tournament();
  double Uniform();  // [0, 1)
  double Normal();

  GaSolverSettings settings_;
  QpSolution solution_;
  std::mt19937_64 rng_;

  int n_ = -1;
  int m_ = -1;
  int pop_ = -1;
  Eigen::MatrixXd pop_cur_, pop_next_;  // n x population, one individual per column
  Eigen::VectorXd cost_, viol_, cost_next_, viol_next_;
  std::vector<char> feasible_, feasible_next_;
  std::vector<int> order_;  // indices sorted best first
  std::vector<int> rank_;   // rank_[i] = position of i in order_
  Eigen::VectorXd lo_, hi_, row_norm_sq_, tmp_n_, ax_;
  Eigen::VectorXd previous_x_;
  bool has_previous_ = false;
  bool stopped_early_ = false;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_GA_SOLVER_H_
