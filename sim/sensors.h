// Pose sensors of the simulated ship, sampled at the control rate: GNSS
// position and compass heading with white noise, optional first-order
// Gauss-Markov biases, GNSS outlier bursts, and dropouts (a missing sample is reported
// as missing). Fields as in scenario.proto SensorConfig.
#ifndef SHIPCTL_SIM_SENSORS_H_
#define SHIPCTL_SIM_SENSORS_H_

#include <cstdint>

#include "absl/status/statusor.h"

#include "control/observer.h"
#include "control/types.h"
#include "sim/disturbances.h"

namespace shipctl::sim {

using control::Vector3d;

struct PoseSensorParams {
  double gnss_sigma_m = 0.0;               // white noise per axis
  double compass_sigma_deg = 0.0;          // white noise
  double gnss_bias_sigma_m = 0.0;          // Gauss-Markov bias, stationary std per axis
  double gnss_bias_time_constant_s = 0.0;  // 0 with sigma > 0: a constant random bias
  double compass_bias_sigma_deg = 0.0;
  double compass_bias_time_constant_s = 0.0;  // 0 with sigma > 0: a constant random bias
  double dropout_probability = 0.0;           // in [0, 1]
  // GNSS outlier bursts (scenario.proto SensorConfig): start probability per
  // sample in [0, 1], offset magnitude range (m, 0 <= min <= max <= 1e7) and
  // the longest burst in samples (>= 1).
  double outlier_probability = 0.0;
  double outlier_min_m = 0.0;
  double outlier_max_m = 0.0;
  int outlier_burst_max_samples = 1;

  // OK when every field is finite and >= 0, every sigma <= 1e6 (a larger one can turn a finite
  // pose into an infinite measurement) and the dropout probability <= 1.
  absl::Status Validate() const;
};

class PoseSensor {
 public:
  // InvalidArgument when the parameters do not validate.
  static absl::StatusOr<PoseSensor> Create(const PoseSensorParams& params, uint64_t seed);

  // One measurement of true_pose ([x, y, psi], psi continuous) at time t:
  // pose + white noise + bias (+ an outlier offset during a burst), heading
  // wrapped to [-pi, pi) as a compass
  // reports it. A dropped sample has valid = false and a zero pose. The
  // biases advance by the time since the previous call. Every call draws the
  // same random numbers whether or not the sample drops out, so the noise
  // sequence does not depend on the dropout probability's outcomes.
  // InvalidArgument (nothing changes) when t or the pose is not finite or t
  // does not exceed the previous call's time.
  absl::StatusOr<control::PoseMeasurement> Measure(double t, const Vector3d& true_pose);

  // Current bias [x (m), y (m), psi (rad)].
  Vector3d bias() const { return Vector3d(bias_x_.value(), bias_y_.value(), bias_psi_.value()); }
  const PoseSensorParams& params() const { return params_; }

 private:
  PoseSensor(const PoseSensorParams& params, uint64_t seed);

  PoseSensorParams params_;
  Rng noise_rng_;
  Rng dropout_rng_;
  Rng outlier_rng_;
  int outlier_left_ = 0;  // samples left in the current burst
  Vector3d outlier_offset_ = Vector3d::Zero();
  GaussMarkov bias_x_, bias_y_, bias_psi_;
  bool has_previous_ = false;
  double previous_t_ = 0.0;
};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_SENSORS_H_
