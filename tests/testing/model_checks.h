// Test support for the ship model's tests: random states and inputs in the
// range the controller sees, and a row-scaled comparison of Jacobians.
#ifndef SHIPCTL_TESTS_TESTING_MODEL_CHECKS_H_
#define SHIPCTL_TESTS_TESTING_MODEL_CHECKS_H_

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>

#include "control/types.h"
#include <gtest/gtest.h>

namespace shipctl::test_support {

// A random state in the range the controller sees (and beyond: reversing,
// sway and yaw rates larger than in the paper's turns, unwrapped headings).
inline control::Vector6d RandomState(std::mt19937_64& rng) {
  constexpr double kPi = std::numbers::pi;
  std::uniform_real_distribution<double> pos(-2000.0, 2000.0), psi(-3 * kPi, 3 * kPi), u(-2.0, 8.0),
      v(-1.5, 1.5), r(-0.2, 0.2);
  control::Vector6d x;
  x << pos(rng), pos(rng), psi(rng), u(rng), v(rng), r(rng);
  return x;
}

// A random input within the paper's bounds.
inline control::Vector2d RandomInput(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> tu(-2e5, 2e5), tr(-3e5, 3e5);
  return control::Vector2d(tu(rng), tr(rng));
}

// Central differences of a map of the state at x: column j from
// x[j] +- 1e-5 max(1, |x[j]|).
template <typename F>
control::Matrix6d StateJacobianByDifferences(const F& f, const control::Vector6d& x) {
  control::Matrix6d a;
  for (int j = 0; j < 6; ++j) {
    const double h = 1e-5 * std::max(1.0, std::abs(x[j]));
    control::Vector6d xp = x, xm = x;
    xp[j] += h;
    xm[j] -= h;
    a.col(j) = (f(xp) - f(xm)) / (2 * h);
  }
  return a;
}

// Central differences of a map of a 2-vector (an input, a disturbance) at
// u, with the step h in each component.
template <typename F>
control::Matrix62d InputJacobianByDifferences(const F& f, const control::Vector2d& u, double h) {
  control::Matrix62d b;
  for (int j = 0; j < 2; ++j) {
    control::Vector2d e = control::Vector2d::Zero();
    e[j] = h;
    b.col(j) = (f(u + e) - f(u - e)) / (2 * h);
  }
  return b;
}

// Entry-wise comparison scaled by the largest entry of the row, so that the
// tiny kinetics entries (1/m33 ~ 1.6e-8) are checked relative to their own
// equation and not to the unit kinematics entries.
template <typename M>
void ExpectRowsNear(const M& analytic, const M& numeric, double rel, const char* what) {
  for (int i = 0; i < analytic.rows(); ++i) {
    const double scale = std::max(analytic.row(i).cwiseAbs().maxCoeff(), 1e-300);
    for (int j = 0; j < analytic.cols(); ++j) {
      EXPECT_LE(std::abs(analytic(i, j) - numeric(i, j)), rel * scale)
          << what << "(" << i << ", " << j << "): analytic " << analytic(i, j) << ", numeric "
          << numeric(i, j);
    }
  }
}

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_MODEL_CHECKS_H_
