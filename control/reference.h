// A reference trajectory: pose, velocity and curvature as functions of time.
// Paths (path.h) implement it; the MPC and the LOS+PID baseline read it.
#ifndef SHIPCTL_CONTROL_REFERENCE_H_
#define SHIPCTL_CONTROL_REFERENCE_H_

#include "control/types.h"

namespace shipctl::control {

struct ReferenceSample {
  double t = 0.0;
  Vector3d pose = Vector3d::Zero();  // [x, y, psi]; psi is the continuous path tangent
  double speed = 0.0;                // along-path speed, m/s
  double yaw_rate = 0.0;             // psi_dot, rad/s
  double curvature = 0.0;            // 1/m, signed like the yaw rate
};

class Reference {
 public:
  virtual ~Reference() = default;
  // Defined for every t (held before the start, extrapolated after the end).
  virtual ReferenceSample Sample(double t) const = 0;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_REFERENCE_H_
