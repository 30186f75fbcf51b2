#include "control/qp_solver.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Jacobi>

namespace shipctl::control {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// A new constraint's normal counts as linearly dependent on the active ones when the part of
// J'n outside the active space is below this fraction of |J'n|.
constexpr double kDependence = 1e-10;
// Entries of the dual step r = R^-1 d below this fraction of |r|_inf are rounding noise.
constexpr double kDualStepNoise = 1e-12;
// Reduced Hessians / Schur complements whose Cholesky pivots spread more than this (ratio of
// smallest to largest diagonal of the factor) are treated as singular by the direct hot start.
constexpr double kPivotRatio = 1e-9;
// Primal-dual active-set steps tried on the reduced system before the dual method takes over.
constexpr int kDirectAttempts = 3;

using RefMat = Eigen::Ref<Eigen::MatrixXd>;

// Up to this order the factorisation and the triangular solves are plain loops: the MPC's usual
// QPs (2 Nc = 2..20 variables) are so small that the set-up of Eigen's kernels would dominate
// (measured: the hot-started N = 20, Nc = 5 solve spent a third of its time there).
constexpr Eigen::Index kSmallOrder = 24;

// In-place Cholesky A = L L' of the lower triangle (left-looking, one matrix-vector product per
// column; for n <= ~200 this beats Eigen's blocked LLT). False when a pivot is not positive.
bool CholeskyInPlace(RefMat a) {
  const Eigen::Index n = a.rows();
  if (n <= kSmallOrder) {
    // Right-looking: every inner loop runs down a column (contiguous).
    for (Eigen::Index k = 0; k < n; ++k) {
      double* ck = &a(0, k);
      if (!(ck[k] > 0.0)) return false;
      const double pivot = std::sqrt(ck[k]);
      ck[k] = pivot;
      const double inv = 1.0 / pivot;
      for (Eigen::Index i = k + 1; i < n; ++i) ck[i] *= inv;
      for (Eigen::Index j = k + 1; j < n; ++j) {
        double* cj = &a(0, j);
        const double f = ck[j];
        for (Eigen::Index i = j; i < n; ++i) cj[i] -= ck[i] * f;
      }
    }
    return true;
  }
  for (Eigen::Index k = 0; k < n; ++k) {
    const Eigen::Index rs = n - k - 1;
    double pivot = a(k, k) - a.row(k).head(k).squaredNorm();
    if (!(pivot > 0.0)) return false;
    pivot = std::sqrt(pivot);
    a(k, k) = pivot;
    if (rs > 0) {
      if (k > 0) {
        a.col(k).tail(rs).noalias() -= a.bottomLeftCorner(rs, k) * a.row(k).head(k).transpose();
      }
      a.col(k).tail(rs) /= pivot;
    }
  }
  return true;
}

// Solves L y = b (lower) and L' y = b in place, L from CholeskyInPlace.
template <typename Vec>
void SolveL(const RefMat& l, Vec&& b) {
  const Eigen::Index n = l.rows();
  if (n > kSmallOrder) {
    l.triangularView<Eigen::Lower>().solveInPlace(b);
    return;
  }
  // Column by column: b(j) is final once divided, then leaves column j of L.
  for (Eigen::Index j = 0; j < n; ++j) {
    const double* cj = &l(0, j);
    const double bj = b(j) / cj[j];
    b(j) = bj;
    for (Eigen::Index i = j + 1; i < n; ++i) b(i) -= cj[i] * bj;
  }
}
template <typename Vec>
void SolveLt(const RefMat& l, Vec&& b) {
  const Eigen::Index n = l.rows();
  if (n > kSmallOrder) {
    l.transpose().triangularView<Eigen::Upper>().solveInPlace(b);
    return;
  }
  for (Eigen::Index i = n - 1; i >= 0; --i) {
    const double* ci = &l(0, i);  // row i of L' = column i of L
    double s = b(i);
    for (Eigen::Index j = i + 1; j < n; ++j) s -= ci[j] * b(j);
    b(i) = s / ci[i];
  }
}

bool PivotsOk(const RefMat& l) {
  if (l.rows() == 0) return true;
  const double lo = l.diagonal().minCoeff();
  const double hi = l.diagonal().maxCoeff();
  return lo > kPivotRatio * hi;
}

// Rotation taking (a, b) to (h, 0); returns false (identity) when b == 0.
inline bool Givens(double a, double b, double* c, double* s, double* h) {
  if (b == 0.0) return false;
  *h = std::sqrt(a * a + b * b);
  *c = a / *h;
  *s = b / *h;
  return true;
}

// Columns (p, q) of m <- (c m_p + s m_q, -s m_p + c m_q) (Eigen's vectorised rotation).
inline void RotateColumns(Eigen::MatrixXd& m, int p, int q, double c, double s) {
  // applyOnTheRight applies the transpose of the rotation given: pass (c, -s).
  m.applyOnTheRight(p, q, Eigen::JacobiRotation<double>(c, -s));
}

}  // namespace

int QpIterationCap(int num_variables, int num_rows) {
  return std::max(200, 4 * (num_variables + num_rows));
}

QpSolver::QpSolver(QpSolverSettings settings) : settings_(settings) {}

void QpSolver::Resize(int n, int m) {
  if (n == n_ && m == m_) return;
  n_ = n;
  m_ = m;
  G_.resize(n, n);
  g_.resize(n);
  dvar_.resize(n);
  lb_.resize(n);
  ub_.resize(n);
  At_.resize(n, m);
  rnorm_.resize(m);
  lbA_.resize(m);
  ubA_.resize(m);
  row_skip_.assign(m, 0);
  L_.resize(n, n);
  J_.resize(n, n);
  R_.resize(n, n);
  x_.resize(n);
  x0_.resize(n);
  u_.resize(n + 1);
  d_.resize(n);
  z_.resize(n);
  r_.resize(n + 1);
  Ax_.resize(m);
  tmp_n_.resize(n);
  tmp_n2_.resize(n);
  tmp_q_.resize(n + 1);
  active_.assign(n + 1, Constraint{0, 0});
  active_pos_.assign(n + m, -1);
  nact_ = 0;
  ws_pruned_.assign(n + 1, Constraint{0, 0});
  ws_pruned_size_ = 0;
  Gff_.resize(n, n);
  V_.resize(n, n);
  S_.resize(n, n);
  lam_.resize(n);
  w_.resize(n);
  dl_.resize(n);
  free_idx_.assign(n, 0);
  perm_.assign(n, 0);
  fixed_.assign(n, 0);
  seen_.assign(n + m, 0);
  ws_rows_.assign(n + 1, Constraint{0, 0});
  ws_next_.assign(n + 1, Constraint{0, 0});
}

bool QpSolver::ScaleProblem(const QpProblem& problem) {
  const int n = n_;
  const int m = m_;
  for (int i = 0; i < n; ++i) {
    const double pii = problem.P(i, i);
    if (!(pii > 0.0)) return false;
    dvar_(i) = 1.0 / std::sqrt(pii);
  }
  // G = D P D, so diag(G) = 1 (P is symmetric by contract; not symmetrised here).
  for (int j = 0; j < n; ++j) {
    G_.col(j).array() = problem.P.col(j).array() * dvar_.array() * dvar_(j);
  }
  G_.diagonal().setOnes();
  g_.array() = problem.q.array() * dvar_.array();
  lb_.array() = problem.lb.array() / dvar_.array();  // +-inf stays +-inf
  ub_.array() = problem.ub.array() / dvar_.array();
  zero_row_infeasible_ = false;
  for (int j = 0; j < m; ++j) {
    const double lo = problem.lbA(j);
    const double hi = problem.ubA(j);
    row_skip_[j] = 0;
    rnorm_(j) = 1.0;
    At_.col(j).array() = problem.A.row(j).transpose().array() * dvar_.array();
    const double nrm = At_.col(j).norm();
    if (lo == -kInf && hi == kInf) {
      row_skip_[j] = 1;
    } else if (!(nrm > 0.0)) {
      // 0 in [lo, hi] or the problem is infeasible.
      row_skip_[j] = 1;
      const double tol = settings_.tolerance;
      if (lo > tol * (1.0 + std::abs(lo)) || hi < -tol * (1.0 + std::abs(hi))) {
        zero_row_infeasible_ = true;
      }
    }
    if (nrm > 0.0) {
      At_.col(j) /= nrm;
      rnorm_(j) = nrm;
    }
    lbA_(j) = lo / rnorm_(j);
    ubA_(j) = hi / rnorm_(j);
  }
  return true;
}

double QpSolver::Bound(int k, int sigma) const {
  if (k < n_) return sigma > 0 ? lb_(k) : ub_(k);
  return sigma > 0 ? lbA_(k - n_) : ubA_(k - n_);
}

double QpSolver::FeasTol(int k, int sigma) const {
  return settings_.tolerance * (1.0 + std::abs(Bound(k, sigma)));
}

double QpSolver::Slack(int k, int sigma) const {
  const double ax = k < n_ ? x_(k) : At_.col(k - n_).dot(x_);
  return sigma > 0 ? ax - Bound(k, sigma) : Bound(k, sigma) - ax;
}

void QpSolver::ComputeD(int k, int sigma) {
  if (k < n_) {
    d_ = J_.row(k).transpose();
  } else {
    d_.noalias() = J_.transpose() * At_.col(k - n_);
  }
  if (sigma < 0) d_ = -d_;
}

void QpSolver::AddActive(int k, int sigma, double u) {
  const int n = n_;
  const int q = nact_;
  // Rotate d's tail onto position q (columns q.. of J span the inactive space).
  for (int j = n - 1; j > q; --j) {
    double c, s, h;
    if (!Givens(d_(j - 1), d_(j), &c, &s, &h)) continue;
    d_(j - 1) = h;
    d_(j) = 0.0;
    RotateColumns(J_, j - 1, j, c, s);
  }
  R_.col(q).head(q + 1) = d_.head(q + 1);
  active_[q] = Constraint{k, sigma};
  active_pos_[k] = q;
  u_(q) = u;
  nact_ = q + 1;
}

void QpSolver::DropActive(int l) {
  const int q = nact_;
  active_pos_[active_[l].k] = -1;
  for (int i = l; i < q - 1; ++i) {
    active_[i] = active_[i + 1];
    active_pos_[active_[i].k] = i;
    u_(i) = u_(i + 1);
    R_.col(i).head(i + 2) = R_.col(i + 1).head(i + 2);
  }
  // R is upper Hessenberg from column l on: restore triangularity.
  for (int i = l; i < q - 1; ++i) {
    double c, s, h;
    if (!Givens(R_(i, i), R_(i + 1, i), &c, &s, &h)) continue;
    R_(i, i) = h;
    R_(i + 1, i) = 0.0;
    for (int jj = i + 1; jj < q - 1; ++jj) {
      const double a = R_(i, jj);
      const double b = R_(i + 1, jj);
      R_(i, jj) = c * a + s * b;
      R_(i + 1, jj) = -s * a + c * b;
    }
    RotateColumns(J_, i, i + 1, c, s);
  }
  nact_ = q - 1;
}

void QpSolver::SetUnconstrainedMinimum() {
  for (int k = 0; k < nact_; ++k) active_pos_[active_[k].k] = -1;
  nact_ = 0;
  // x = -G^-1 g = -J J' g.
  tmp_n_.noalias() = J_.transpose() * g_;
  x_.noalias() = J_ * tmp_n_;
  x_ = -x_;
}

void QpSolver::RefineOnActiveSet() {
  const int n = n_;
  const int q = nact_;
  // r1 = G x + g - N u, r2 = N'x - b.
  tmp_n_.noalias() = G_ * x_;
  tmp_n_ += g_;
  for (int j = 0; j < q; ++j) {
    const Constraint c = active_[j];
    const double su = c.sigma * u_(j);
    if (c.k < n) {
      tmp_n_(c.k) -= su;
    } else {
      tmp_n_.noalias() -= su * At_.col(c.k - n);
    }
    tmp_q_(j) = Slack(c.k, c.sigma);
  }
  // With J'N = [R; 0]: du = R^-1 (J1' r1 - R^-T r2), dx = -J2 J2' r1 - J1 R^-T r2.
  d_.noalias() = J_.transpose() * tmp_n_;
  auto v = tmp_q_.head(q);
  auto rq = R_.topLeftCorner(q, q);
  rq.transpose().triangularView<Eigen::Lower>().solveInPlace(v);
  r_.head(q) = d_.head(q) - v;
  rq.triangularView<Eigen::Upper>().solveInPlace(r_.head(q));
  z_.noalias() = J_.rightCols(n - q) * d_.tail(n - q);
  z_.noalias() += J_.leftCols(q) * v;
  x_ -= z_;
  u_.head(q) += r_.head(q);
}

int QpSolver::OrderVariables(bool hot) {
  const int n = n_;
  std::fill(fixed_.begin(), fixed_.end(), 0);
  int nb = 0;
  if (hot) {
    for (int i = 0; i < ws_pruned_size_; ++i) {
      const Constraint c = ws_pruned_[i];
      if (c.k < n) {
        fixed_[c.k] = c.sigma;
        perm_[nb++] = c.k;
      }
    }
  }
  int pos = nb;
  for (int i = 0; i < n; ++i) {
    if (fixed_[i] == 0) perm_[pos++] = i;
  }
  return nb;
}

void QpSolver::SolveFromUnconstrainedMinimum() {
  // RefineOnActiveSet from (x0, 0) with the stationarity residual taken as exactly 0:
  // u = -R^-1 R^-T r2, x = x0 - J1 R^-T r2, r2 = N'x0 - b.
  const int q = nact_;
  x_ = x0_;
  for (int j = 0; j < q; ++j) tmp_q_(j) = Slack(active_[j].k, active_[j].sigma);
  auto v = tmp_q_.head(q);
  auto rq = R_.topLeftCorner(q, q);
  rq.transpose().triangularView<Eigen::Lower>().solveInPlace(v);
  u_.head(q) = -v;
  rq.triangularView<Eigen::Upper>().solveInPlace(u_.head(q));
  x_.noalias() -= J_.leftCols(q) * v;
}

bool QpSolver::FactorizeFull() {
  const int n = n_;
  // L = chol(G(rho, rho)) with rho the reverse of perm_; then U = Pi L Pi (Pi the reversal).
  for (int b = 0; b < n; ++b) {
    const int gb = perm_[n - 1 - b];
    for (int a = b; a < n; ++a) L_(a, b) = G_(perm_[n - 1 - a], gb);
  }
  if (!CholeskyInPlace(L_)) return false;
  // W = L^-T (upper triangular), column j solving L(0:j, 0:j)' w = e_j; then
  // J(perm_[a], c) = U^-T(a, c) = W(n-1-a, n-1-c).
  J_.setZero();
  for (int j = 0; j < n; ++j) {
    auto w = tmp_n_.head(j + 1);
    w.setZero();
    w(j) = 1.0;
    L_.topLeftCorner(j + 1, j + 1).transpose().triangularView<Eigen::Upper>().solveInPlace(w);
    for (int k = 0; k <= j; ++k) J_(perm_[n - 1 - k], n - 1 - j) = w(k);
  }
  return true;
}

void QpSolver::PruneWorkingSet() {
  ws_pruned_size_ = 0;
  for (int i = 0; i < ws_size_; ++i) {
    const Constraint c = ws_[i];
    if (c.k < 0 || c.k >= n_ + m_ || seen_[c.k]) continue;
    if (c.k >= n_ && row_skip_[c.k - n_]) continue;
    if (!std::isfinite(Bound(c.k, c.sigma))) continue;
    seen_[c.k] = 1;
    ws_pruned_[ws_pruned_size_++] = c;
  }
  for (int i = 0; i < ws_pruned_size_; ++i) seen_[ws_pruned_[i].k] = 0;
}

bool QpSolver::DirectSolve(int* num_rows, int* num_free) {
  const int n = n_;
  // Split the working set into fixed variables and active rows.
  std::fill(fixed_.begin(), fixed_.end(), 0);
  int nr = 0;
  for (int i = 0; i < ws_pruned_size_; ++i) {
    const Constraint c = ws_pruned_[i];
    if (c.k < n) {
      fixed_[c.k] = c.sigma;
    } else {
      ws_rows_[nr++] = c;
    }
  }
  int nf = 0;
  for (int i = 0; i < n; ++i) {
    if (fixed_[i] == 0) {
      free_idx_[nf++] = i;
      x_(i) = 0.0;
    } else {
      x_(i) = fixed_[i] > 0 ? lb_(i) : ub_(i);
    }
  }
  *num_rows = nr;
  *num_free = nf;
  if (nr > nf) return false;
  // Cholesky of the free block G_FF.
  for (int b = 0; b < nf; ++b) {
    const int gb = free_idx_[b];
    for (int a = b; a < nf; ++a) Gff_(a, b) = G_(free_idx_[a], gb);
  }
  RefMat lff(Gff_.topLeftCorner(nf, nf));
  if (!CholeskyInPlace(lff) || !PivotsOk(lff)) return false;
  // V = L_FF^-1 A_WF', S = V'V = A_WF G_FF^-1 A_WF'.
  for (int i = 0; i < nr; ++i) {
    const int j = ws_rows_[i].k - n;
    for (int a = 0; a < nf; ++a) V_(a, i) = At_(free_idx_[a], j);
    SolveL(lff, V_.col(i).head(nf));
  }
  for (int b = 0; b < nr; ++b) {
    for (int a = b; a < nr; ++a) S_(a, b) = V_.col(a).head(nf).dot(V_.col(b).head(nf));
  }
  RefMat sref(S_.topLeftCorner(nr, nr));
  if (!CholeskyInPlace(sref) || !PivotsOk(sref)) return false;

  // Solve the equality-constrained QP from (x_F, lambda) = 0, then one refinement step:
  //   G_FF dx - A' dl = -r1, A dx = -r2, r1 = (G x + g - A_W' lambda)_F, r2 = A_W x - b_W.
  // Without rows the Cholesky solve alone is backward stable; refine only with rows.
  lam_.head(nr).setZero();
  for (int pass = 0; pass < (nr > 0 ? 2 : 1); ++pass) {
    if (pass == 0 && nf == n) {
      tmp_n_ = g_;  // x = 0
    } else {
      tmp_n_.noalias() = G_ * x_;
      tmp_n_ += g_;
    }
    for (int i = 0; i < nr; ++i) tmp_n_.noalias() -= lam_(i) * At_.col(ws_rows_[i].k - n);
    for (int a = 0; a < nf; ++a) w_(a) = tmp_n_(free_idx_[a]);
    for (int i = 0; i < nr; ++i) {
      const Constraint c = ws_rows_[i];
      dl_(i) = At_.col(c.k - n).dot(x_) - Bound(c.k, c.sigma);
    }
    auto w = w_.head(nf);
    SolveL(lff, w);
    auto dl = dl_.head(nr);
    tmp_q_.head(nr).noalias() = V_.topLeftCorner(nf, nr).transpose() * w;
    dl = tmp_q_.head(nr) - dl;
    SolveL(sref, dl);
    SolveLt(sref, dl);
    tmp_n2_.head(nf).noalias() = V_.topLeftCorner(nf, nr) * dl;
    tmp_n2_.head(nf) -= w;
    SolveLt(lff, tmp_n2_.head(nf));
    for (int a = 0; a < nf; ++a) x_(free_idx_[a]) += tmp_n2_(a);
    lam_.head(nr) += dl;
  }
  // Stationarity residual: its entries at fixed variables are the bound multipliers (none
  // without fixed variables and rows: then nothing reads it).
  if (nf == n && nr == 0) return true;
  tmp_n_.noalias() = G_ * x_;
  tmp_n_ += g_;
  for (int i = 0; i < nr; ++i) tmp_n_.noalias() -= lam_(i) * At_.col(ws_rows_[i].k - n);
  return true;
}

bool QpSolver::TryWorkingSet(int max_attempts) {
  const int n = n_;
  const double dual_tol = settings_.tolerance * (1.0 + g_.lpNorm<Eigen::Infinity>());
  for (int attempt = 0; attempt < max_attempts; ++attempt) {
    int nr = 0;
    int nf = 0;
    if (!DirectSolve(&nr, &nf)) return false;
    // Next working set: members with multipliers >= 0 (u = sigma lambda in the
    // sigma a'x >= sigma b form) and every violated constraint (primal-dual active set step).
    int next = 0;
    int changes = 0;
    for (int i = 0; i < n; ++i) {
      if (fixed_[i] == 0) continue;
      if (fixed_[i] * tmp_n_(i) >= -dual_tol) {
        ws_next_[next++] = Constraint{i, fixed_[i]};
      } else {
        ++changes;
      }
    }
    for (int i = 0; i < nr; ++i) {
      if (ws_rows_[i].sigma * lam_(i) >= -dual_tol) {
        ws_next_[next++] = ws_rows_[i];
      } else {
        ++changes;
      }
    }
    for (int a = 0; a < nf; ++a) {
      const int i = free_idx_[a];
      const int side =
          x_(i) < lb_(i) - FeasTol(i, 1) ? 1 : (x_(i) > ub_(i) + FeasTol(i, -1) ? -1 : 0);
      if (side == 0) continue;
      ++changes;
      if (next < n) ws_next_[next++] = Constraint{i, side};
    }
    if (m_ > 0) Ax_.noalias() = At_.transpose() * x_;
    for (int i = 0; i < nr; ++i) seen_[ws_rows_[i].k - n] = 1;
    for (int j = 0; j < m_; ++j) {
      if (row_skip_[j] || seen_[j]) continue;
      const int side = Ax_(j) < lbA_(j) - FeasTol(n + j, 1)
                           ? 1
                           : (Ax_(j) > ubA_(j) + FeasTol(n + j, -1) ? -1 : 0);
      if (side == 0) continue;
      ++changes;
      if (next < n) ws_next_[next++] = Constraint{n + j, side};
    }
    for (int i = 0; i < nr; ++i) seen_[ws_rows_[i].k - n] = 0;

    if (changes == 0) {
      // Optimal: record the active set in the dual method's form.
      for (int k = 0; k < nact_; ++k) active_pos_[active_[k].k] = -1;
      nact_ = 0;
      for (int i = 0; i < n; ++i) {
        if (fixed_[i] == 0) continue;
        active_[nact_] = Constraint{i, fixed_[i]};
        active_pos_[i] = nact_;
        u_(nact_++) = std::max(0.0, fixed_[i] * tmp_n_(i));
      }
      for (int i = 0; i < nr; ++i) {
        active_[nact_] = ws_rows_[i];
        active_pos_[ws_rows_[i].k] = nact_;
        u_(nact_++) = std::max(0.0, ws_rows_[i].sigma * lam_(i));
      }
      return true;
    }
    if (iterations_ + changes > max_iterations_) return false;
    iterations_ += changes;
    for (int i = 0; i < next; ++i) ws_pruned_[i] = ws_next_[i];
    ws_pruned_size_ = next;
  }
  return false;
}

void QpSolver::WarmStartActiveSet(int nb) {
  const int n = n_;
  SetUnconstrainedMinimum();
  x0_ = x_;
  // The leading bounds: column a of R is sigma J(perm_[a], 0:a)'.
  for (int a = 0; a < nb; ++a) {
    const int i = perm_[a];
    const int sigma = fixed_[i];
    R_.col(a).head(a + 1) = sigma * J_.row(i).head(a + 1).transpose();
    active_[a] = Constraint{i, sigma};
    active_pos_[i] = a;
    u_(a) = 0.0;
  }
  nact_ = nb;
  for (int i = 0; i < ws_pruned_size_ && nact_ < n; ++i) {
    const Constraint c = ws_pruned_[i];
    if (c.k < n) continue;
    ComputeD(c.k, c.sigma);
    const double d2 = d_.tail(n - nact_).squaredNorm();
    if (!(d2 > kDependence * kDependence * d_.squaredNorm())) continue;  // dependent: skip
    AddActive(c.k, c.sigma, 0.0);
  }
  // Minimum on the working set's equalities, then drop constraints with negative multipliers
  // (most negative first) until the point is dual feasible.
  while (true) {
    SolveFromUnconstrainedMinimum();
    int worst = -1;
    double most = 0.0;
    for (int j = 0; j < nact_; ++j) {
      if (u_(j) < most) {
        most = u_(j);
        worst = j;
      }
    }
    if (worst < 0) break;
    DropActive(worst);
  }
  RefineOnActiveSet();
}

void QpSolver::RunDual() {
  const int n = n_;
  const int m = m_;
  const double tol = settings_.tolerance;
  while (true) {
    // Step 1: the most violated constraint.
    if (m > 0) Ax_.noalias() = At_.transpose() * x_;
    int p = -1;
    int ps = 0;
    double worst = 0.0;
    for (int i = 0; i < n; ++i) {
      if (active_pos_[i] >= 0) continue;
      const double sl = x_(i) - lb_(i);
      if (sl < worst && sl < -tol * (1.0 + std::abs(lb_(i)))) {
        worst = sl;
        p = i;
        ps = 1;
      }
      const double su = ub_(i) - x_(i);
      if (su < worst && su < -tol * (1.0 + std::abs(ub_(i)))) {
        worst = su;
        p = i;
        ps = -1;
      }
    }
    for (int j = 0; j < m; ++j) {
      if (row_skip_[j] || active_pos_[n + j] >= 0) continue;
      const double sl = Ax_(j) - lbA_(j);
      if (sl < worst && sl < -tol * (1.0 + std::abs(lbA_(j)))) {
        worst = sl;
        p = n + j;
        ps = 1;
      }
      const double su = ubA_(j) - Ax_(j);
      if (su < worst && su < -tol * (1.0 + std::abs(ubA_(j)))) {
        worst = su;
        p = n + j;
        ps = -1;
      }
    }
    if (p < 0) {
      status_ = QpStatus::kOptimal;
      return;
    }
    double sp = worst;
    double up = 0.0;
    // Step 2: move towards satisfying p, dropping active constraints whose multipliers vanish.
    while (true) {
      if (iterations_ >= max_iterations_) {
        status_ = QpStatus::kIterationLimit;
        return;
      }
      const int q = nact_;
      ComputeD(p, ps);
      const double d2 = d_.tail(n - q).squaredNorm();
      const bool full = d2 > kDependence * kDependence * d_.squaredNorm();
      if (full) z_.noalias() = J_.rightCols(n - q) * d_.tail(n - q);
      double t1 = kInf;
      int l = -1;
      if (q > 0) {
        r_.head(q) = d_.head(q);
        R_.topLeftCorner(q, q).triangularView<Eigen::Upper>().solveInPlace(r_.head(q));
        const double noise = kDualStepNoise * r_.head(q).lpNorm<Eigen::Infinity>();
        for (int j = 0; j < q; ++j) {
          if (r_(j) > noise) {
            const double ratio = u_(j) / r_(j);
            if (ratio < t1) {
              t1 = ratio;
              l = j;
            }
          }
        }
      }
      if (!full) {
        if (l < 0) {
          status_ = QpStatus::kInfeasible;
          return;
        }
        // Dual step only.
        u_.head(q) -= t1 * r_.head(q);
        up += t1;
        u_(l) = 0.0;
        DropActive(l);
        ++iterations_;
        continue;
      }
      const double t2 = -sp / d2;
      const double t = std::min(t1, t2);
      x_.noalias() += t * z_;
      if (q > 0) u_.head(q) -= t * r_.head(q);
      up += t;
      ++iterations_;
      if (t2 <= t1) {
        AddActive(p, ps, up);
        break;
      }
      u_(l) = 0.0;
      DropActive(l);
      sp = Slack(p, ps);
      if (sp >= 0.0) break;  // satisfied by rounding: back to step 1
    }
  }
}

void QpSolver::WriteSolution(const QpProblem& problem) {
  const int n = n_;
  // Resized here, not in Resize, so that a rejected problem leaves the last solution intact.
  solution_.x.resize(n);
  solution_.y_bounds.resize(n);
  solution_.y_rows.resize(m_);
  solution_.x.array() = x_.array() * dvar_.array();
  solution_.y_bounds.setZero();
  solution_.y_rows.setZero();
  // Scaled stationarity G x + g = sum u sigma n_k unscales to P x + q = sum (u sigma / d) e_k +
  // sum (u sigma / |row|) a_j; the contract's y has the opposite sign.
  for (int j = 0; j < nact_; ++j) {
    const Constraint c = active_[j];
    const double y = -c.sigma * u_(j);
    if (c.k < n) {
      solution_.y_bounds(c.k) = y / dvar_(c.k);
    } else {
      solution_.y_rows(c.k - n) = y / rnorm_(c.k - n);
    }
  }
  solution_.status = status_;
  solution_.iterations = iterations_;
  tmp_n2_.noalias() = problem.P * solution_.x;
  solution_.objective = 0.5 * solution_.x.dot(tmp_n2_) + problem.q.dot(solution_.x);
}

void QpSolver::StoreWorkingSet() {
  if (static_cast<int>(ws_.size()) < n_ + 1) ws_.resize(n_ + 1);
  for (int j = 0; j < nact_; ++j) ws_[j] = active_[j];
  ws_size_ = nact_;
  ws_n_ = n_;
  ws_m_ = m_;
}

absl::Status QpSolver::Solve(const QpProblem& problem) {
  if (absl::Status s = problem.Validate(); !s.ok()) return s;
  const int n = problem.num_variables();
  const int m = problem.num_constraints();
  Resize(n, m);
  max_iterations_ = settings_.max_iterations > 0 ? settings_.max_iterations : QpIterationCap(n, m);
  if (!ScaleProblem(problem)) {
    return absl::InvalidArgumentError("QP: P has a non-positive diagonal entry (not definite)");
  }
  iterations_ = 0;
  for (int k = 0; k < nact_; ++k) active_pos_[active_[k].k] = -1;
  nact_ = 0;
  if (zero_row_infeasible_ || n == 0) {
    x_.setZero();
    status_ = zero_row_infeasible_ ? QpStatus::kInfeasible : QpStatus::kOptimal;
    WriteSolution(problem);
    return absl::OkStatus();
  }
  // A previous optimum of the same dimensions is a hot start even when its working set was
  // empty: then the direct solve is one Cholesky of P and a feasibility check, the common case
  // of an MPC tracking inside its bounds, where the full factorisation (J = U^-T) and the dual
  // method would only confirm the unconstrained minimiser.
  // A cold solve tries the empty working set once, the same check, and nothing more: its
  // outcome must not depend on earlier problems (a restored MPC session solves cold and has to
  // continue exactly like the uninterrupted one), so it never takes the primal-dual steps.
  const bool warm = warm_start_ && ws_n_ == n && ws_m_ == m;
  if (warm) {
    PruneWorkingSet();
  } else {
    ws_pruned_size_ = 0;
  }
  bool done = TryWorkingSet(warm ? kDirectAttempts : 1);
  if (done) {
    status_ = QpStatus::kOptimal;
  } else if (!warm) {
    iterations_ = 0;  // the dual method starts over from the unconstrained minimiser
  }
  if (!done) {
    const bool hot = warm && ws_pruned_size_ > 0;
    const int nb = OrderVariables(hot);
    if (!FactorizeFull()) {
      return absl::InvalidArgumentError("QP: P is not positive definite (Cholesky failed)");
    }
    if (hot) {
      WarmStartActiveSet(nb);
    } else {
      SetUnconstrainedMinimum();
    }
    RunDual();
    if (status_ == QpStatus::kOptimal) {
      RefineOnActiveSet();
      for (int j = 0; j < nact_; ++j) u_(j) = std::max(0.0, u_(j));
    }
  }
  WriteSolution(problem);
  if (status_ == QpStatus::kOptimal) StoreWorkingSet();
  return absl::OkStatus();
}

}  // namespace shipctl::control
