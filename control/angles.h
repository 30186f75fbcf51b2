// Angle helpers. Headings are kept continuous (unwrapped) inside the
// controller; errors use the smallest signed angle.
#ifndef SHIPCTL_CONTROL_ANGLES_H_
#define SHIPCTL_CONTROL_ANGLES_H_

#include <cmath>
#include <numbers>

namespace shipctl::control {

// Wraps an angle to [-pi, pi).
inline double WrapToPi(double a) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double w = std::fmod(a + std::numbers::pi, kTwoPi);
  if (w < 0) w += kTwoPi;
  return w - std::numbers::pi;
}

// Returns the angle equal to `a` modulo 2*pi that is nearest to `reference`,
// i.e. unwraps `a` onto the branch of a continuous heading.
inline double UnwrapNear(double a, double reference) { return reference + WrapToPi(a - reference); }

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_ANGLES_H_
