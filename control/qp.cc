#include "control/qp.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace shipctl::control {
namespace {

// InvalidArgument naming the first NaN or infinite entry of `v`, if any.
template <typename Derived>
absl::Status CheckFinite(const Eigen::DenseBase<Derived>& v, absl::string_view name) {
  // Vectorised test first (0 * v sums to 0 iff every entry is finite); search only on failure.
  if ((v.derived().array() * 0.0).sum() == 0.0) return absl::OkStatus();
  for (Eigen::Index j = 0; j < v.cols(); ++j) {
    for (Eigen::Index i = 0; i < v.rows(); ++i) {
      if (!std::isfinite(v(i, j))) {
        return absl::InvalidArgumentError(
            v.cols() == 1 ? absl::StrCat("QP: ", name, "[", i, "] is not finite")
                          : absl::StrCat("QP: ", name, "(", i, ",", j, ") is not finite"));
      }
    }
  }
  return absl::OkStatus();
}

// Checks a pair of bound vectors: no NaN, lower != +inf, upper != -inf, lower <= upper.
absl::Status CheckBoundPair(const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                            absl::string_view lo_name, absl::string_view hi_name) {
  // Fast path: no NaN, lo <= hi, lo < +inf, hi > -inf (all false for NaN).
  if ((lo.array() <= hi.array()).all() && (lo.array() < INFINITY).all() &&
      (hi.array() > -INFINITY).all()) {
    return absl::OkStatus();
  }
  for (Eigen::Index i = 0; i < lo.size(); ++i) {
    if (std::isnan(lo(i)) || std::isnan(hi(i))) {
      return absl::InvalidArgumentError(
          absl::StrCat("QP: ", lo_name, "[", i, "] or ", hi_name, "[", i, "] is NaN"));
    }
    if (lo(i) == INFINITY || hi(i) == -INFINITY) {
      return absl::InvalidArgumentError(absl::StrCat("QP: bound ", i, " of ", lo_name, "/", hi_name,
                                                     " is infinite on the wrong side"));
    }
    if (lo(i) > hi(i)) {
      return absl::InvalidArgumentError(absl::StrCat("QP: ", lo_name, "[", i, "] = ", lo(i), " > ",
                                                     hi_name, "[", i, "] = ", hi(i)));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status QpProblem::Validate() const {
  const Eigen::Index n = q.size();
  const Eigen::Index m = A.rows();
  if (P.rows() != n || P.cols() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("QP: P is ", P.rows(), "x", P.cols(), ", expected ", n, "x", n));
  }
  if (lb.size() != n || ub.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("QP: lb/ub have sizes ", lb.size(), "/", ub.size(), ", expected ", n));
  }
  // An empty A may be 0x0 as well as 0xn.
  if (A.cols() != n && !(m == 0 && A.cols() == 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("QP: A has ", A.cols(), " columns, expected ", n));
  }
  if (lbA.size() != m || ubA.size() != m) {
    return absl::InvalidArgumentError(
        absl::StrCat("QP: lbA/ubA have sizes ", lbA.size(), "/", ubA.size(), ", expected ", m));
  }
  if (absl::Status s = CheckFinite(P, "P"); !s.ok()) return s;
  if (absl::Status s = CheckFinite(q, "q"); !s.ok()) return s;
  if (absl::Status s = CheckFinite(A, "A"); !s.ok()) return s;
  if (absl::Status s = CheckBoundPair(lb, ub, "lb", "ub"); !s.ok()) return s;
  return CheckBoundPair(lbA, ubA, "lbA", "ubA");
}

}  // namespace shipctl::control
