#include "control/ga_solver.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "absl/strings/str_cat.h"

#include "control/step_budget.h"

namespace shipctl::control {
namespace {

// Evaluations between two looks at the step budget: a look reads the clock
// and may ask gRPC whether the call is cancelled, an evaluation of a small
// problem costs well under a microsecond.
constexpr int kBudgetPollEvaluations = 16;

}  // namespace

absl::Status GaSolverSettings::Validate() const {
  if (population < 2) return absl::InvalidArgumentError("GA: population must be >= 2");
  if (generations < 1) return absl::InvalidArgumentError("GA: generations must be >= 1");
  if (elite_count < 0 || elite_count >= population) {
    return absl::InvalidArgumentError(
        absl::StrCat("GA: elite_count must be in [0, population), got ", elite_count));
  }
  if (!(crossover_fraction >= 0.0 && crossover_fraction <= 1.0)) {
    return absl::InvalidArgumentError("GA: crossover_fraction must be in [0, 1]");
  }
  if (tournament_size < 1) return absl::InvalidArgumentError("GA: tournament_size must be >= 1");
  if (!(std::isfinite(blend_alpha) && blend_alpha >= 0.0) ||
      !(std::isfinite(mutation_scale) && mutation_scale >= 0.0) ||
      !(std::isfinite(initial_range) && initial_range > 0.0) ||
      !(std::isfinite(row_tolerance) && row_tolerance >= 0.0)) {
    return absl::InvalidArgumentError(
        "GA: blend_alpha, mutation_scale, row_tolerance must be finite and >= 0, "
        "initial_range > 0");
  }
  if (repair_passes < 0) return absl::InvalidArgumentError("GA: repair_passes must be >= 0");
  return absl::OkStatus();
}

GaSolver::GaSolver(GaSolverSettings settings) : settings_(settings) {}

void GaSolver::Resize(int n, int m, int pop) {
  if (n != n_ || m != m_) has_previous_ = false;
  if (n == n_ && m == m_ && pop == pop_) return;
  n_ = n;
  m_ = m;
  pop_ = pop;
  pop_cur_.resize(n, pop);
  pop_next_.resize(n, pop);
  cost_.resize(pop);
  viol_.resize(pop);
  cost_next_.resize(pop);
  viol_next_.resize(pop);
  feasible_.assign(pop, 0);
  feasible_next_.assign(pop, 0);
  order_.assign(pop, 0);
  rank_.assign(pop, 0);
  lo_.resize(n);
  hi_.resize(n);
  row_norm_sq_.resize(m);
  tmp_n_.resize(n);
  ax_.resize(m);
  solution_.x.resize(n);
  solution_.y_bounds.resize(n);
  solution_.y_rows.resize(m);
}

double GaSolver::Uniform() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }

double GaSolver::Normal() {
  // Box-Muller; 1 - U is in (0, 1] so the log is finite.
  const double u1 = 1.0 - Uniform();
  const double u2 = Uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

void GaSolver::Clip(const QpProblem& problem, Eigen::Ref<Eigen::VectorXd> x) const {
  x = x.cwiseMax(problem.lb).cwiseMin(problem.ub);
}

void GaSolver::Evaluate(const QpProblem& problem, Eigen::MatrixXd& pop, int i,
                        Eigen::VectorXd& cost, Eigen::VectorXd& viol, std::vector<char>& feasible) {
  auto x = pop.col(i);
  Clip(problem, x);
  const int m = m_;
  const double tol = settings_.row_tolerance;
  // Repair: cyclic projection onto violated rows, then back into the box.
  for (int pass = 0; pass < settings_.repair_passes && m > 0; ++pass) {
    bool any = false;
    for (int j = 0; j < m; ++j) {
      if (!(row_norm_sq_(j) > 0.0)) continue;
      const double ax = problem.A.row(j).dot(x);
      double target = ax;
      if (ax < problem.lbA(j) - tol * (1.0 + std::abs(problem.lbA(j)))) target = problem.lbA(j);
      if (ax > problem.ubA(j) + tol * (1.0 + std::abs(problem.ubA(j)))) target = problem.ubA(j);
      if (target == ax) continue;
      any = true;
      x.noalias() += ((target - ax) / row_norm_sq_(j)) * problem.A.row(j).transpose();
    }
    if (!any) break;
    Clip(problem, x);
  }
  double v = 0.0;
  bool ok = true;
  if (m > 0) {
    ax_.noalias() = problem.A * x;
    for (int j = 0; j < m; ++j) {
      const double lo = problem.lbA(j);
      const double hi = problem.ubA(j);
      const double below = lo - ax_(j);
      const double above = ax_(j) - hi;
      const double scale = row_norm_sq_(j) > 0.0 ? std::sqrt(row_norm_sq_(j)) : 1.0;
      if (below > 0.0) v += below / scale;
      if (above > 0.0) v += above / scale;
      if (below > tol * (1.0 + std::abs(lo)) || above > tol * (1.0 + std::abs(hi))) ok = false;
    }
  }
  tmp_n_.noalias() = problem.P * x;
  cost(i) = 0.5 * x.dot(tmp_n_) + problem.q.dot(x);
  viol(i) = v;
  feasible[i] = ok ? 1 : 0;
}

void GaSolver::Rank(const Eigen::VectorXd& cost, const Eigen::VectorXd& viol,
                    const std::vector<char>& feasible) {
  for (int i = 0; i < pop_; ++i) order_[i] = i;
  // Deb's rules; ties by index keep the order deterministic.
  std::sort(order_.begin(), order_.end(), [&](int a, int b) {
    if (feasible[a] != feasible[b]) return feasible[a] > feasible[b];
    const double ka = feasible[a] ? cost(a) : viol(a);
    const double kb = feasible[b] ? cost(b) : viol(b);
    if (ka != kb) return ka < kb;
    return a < b;
  });
  for (int r = 0; r < pop_; ++r) rank_[order_[r]] = r;
}

int GaSolver::Tournament() {
  int best = static_cast<int>(Uniform() * pop_);
  for (int t = 1; t < settings_.tournament_size; ++t) {
    const int c = static_cast<int>(Uniform() * pop_);
    if (rank_[c] < rank_[best]) best = c;
  }
  return best;
}

absl::Status GaSolver::Solve(const QpProblem& problem) {
  if (absl::Status s = settings_.Validate(); !s.ok()) return s;
  if (absl::Status s = problem.Validate(); !s.ok()) return s;
  const int n = problem.num_variables();
  const int m = problem.num_constraints();
  const int pop = settings_.population;
  Resize(n, m, pop);
  rng_.seed(settings_.seed);

  const double half = settings_.initial_range;
  for (int i = 0; i < n; ++i) {
    const bool has_lo = std::isfinite(problem.lb(i));
    const bool has_hi = std::isfinite(problem.ub(i));
    lo_(i) = has_lo ? problem.lb(i) : (has_hi ? problem.ub(i) - 2.0 * half : -half);
    hi_(i) = has_hi ? problem.ub(i) : (has_lo ? problem.lb(i) + 2.0 * half : half);
  }
  for (int j = 0; j < m; ++j) row_norm_sq_(j) = problem.A.row(j).squaredNorm();

  // Initial population: uniform in the sampling box.
  for (int k = 0; k < pop; ++k) {
    for (int i = 0; i < n; ++i) pop_cur_(i, k) = lo_(i) + (hi_(i) - lo_(i)) * Uniform();
  }
  if (settings_.include_previous_solution && has_previous_) pop_cur_.col(0) = previous_x_;
  const StepBudget* const budget = StepBudget::Current();
  // Looked at before every kBudgetPollEvaluations-th evaluation but the first.
  int until_poll = kBudgetPollEvaluations;
  const auto out_of_budget = [budget, &until_poll] {
    if (budget == nullptr || --until_poll > 0) return false;
    until_poll = kBudgetPollEvaluations;
    return budget->Exhausted();
  };
  stopped_early_ = false;
  for (int k = 0; k < pop; ++k) {
    // At least one individual, so there is always an answer.
    if (k > 0 && out_of_budget()) {
      stopped_early_ = true;
      // The unevaluated rest ranks last (infeasible, infinitely violating).
      for (int r = k; r < pop; ++r) {
        cost_(r) = viol_(r) = std::numeric_limits<double>::infinity();
        feasible_[r] = 0;
      }
      break;
    }
    Evaluate(problem, pop_cur_, k, cost_, viol_, feasible_);
  }
  Rank(cost_, viol_, feasible_);

  const int elite = settings_.elite_count;
  const int n_cross = static_cast<int>(std::lround(settings_.crossover_fraction * (pop - elite)));
  const double alpha = settings_.blend_alpha;
  int generations = 0;
  for (int gen = 0; gen < settings_.generations && !stopped_early_; ++gen) {
    const double shrink = 1.0 - static_cast<double>(gen) / settings_.generations;
    int k = 0;
    for (; k < elite; ++k) {
      const int src = order_[k];
      pop_next_.col(k) = pop_cur_.col(src);
      cost_next_(k) = cost_(src);
      viol_next_(k) = viol_(src);
      feasible_next_[k] = feasible_[src];
    }
    for (; k < pop; ++k) {
      if (out_of_budget()) {
        // The generation is dropped unfinished; the current one stands.
        stopped_early_ = true;
        break;
      }
      if (k < elite + n_cross) {
        const int a = Tournament();
        const int b = Tournament();
        for (int i = 0; i < n; ++i) {
          const double xa = pop_cur_(i, a);
          const double xb = pop_cur_(i, b);
          const double beta = -alpha + (1.0 + 2.0 * alpha) * Uniform();
          pop_next_(i, k) = xa + beta * (xb - xa);
        }
      } else {
        const int a = Tournament();
        for (int i = 0; i < n; ++i) {
          const double sigma = settings_.mutation_scale * (hi_(i) - lo_(i)) * shrink;
          pop_next_(i, k) = pop_cur_(i, a) + sigma * Normal();
        }
      }
      Evaluate(problem, pop_next_, k, cost_next_, viol_next_, feasible_next_);
    }
    if (stopped_early_) break;
    pop_cur_.swap(pop_next_);
    cost_.swap(cost_next_);
    viol_.swap(viol_next_);
    feasible_.swap(feasible_next_);
    Rank(cost_, viol_, feasible_);
    ++generations;
  }

  const int best = order_[0];
  solution_.x = pop_cur_.col(best);
  solution_.y_bounds.setZero();
  solution_.y_rows.setZero();
  solution_.objective = cost_(best);
  solution_.iterations = generations;
  solution_.status = feasible_[best] ? QpStatus::kOptimal : QpStatus::kInfeasible;
  if (feasible_[best]) {
    previous_x_ = solution_.x;
    has_previous_ = true;
  }
  return absl::OkStatus();
}

}  // namespace shipctl::control
