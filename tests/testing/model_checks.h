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
