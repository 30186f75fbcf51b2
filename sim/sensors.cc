#include "sim/sensors.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "control/angles.h"

namespace shipctl::sim {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;

// Largest accepted noise or bias sigma (m, deg): far beyond any real sensor,
// and small enough that a measurement of a finite pose stays finite.
constexpr double kMaxSigma = 1e6;
constexpr double kMaxOutlierM = 1e7;
constexpr int kMaxBurstSamples = 10000;

// A bias time constant of 0 means a constant (never changing) random bias.
double BiasTau(double tau) { return tau > 0 ? tau : std::numeric_limits<double>::infinity(); }

}  // namespace

absl::Status PoseSensorParams::Validate() const {
  for (double v : {gnss_sigma_m, compass_sigma_deg, gnss_bias_sigma_m, gnss_bias_time_constant_s,
                   compass_bias_sigma_deg, compass_bias_time_constant_s, dropout_probability}) {
    if (!std::isfinite(v) || v < 0) {
      return absl::InvalidArgumentError("sensor parameters must be finite and >= 0");
    }
  }
  // A sigma near DBL_MAX would make the measurement of a finite pose infinite.
  for (double v : {gnss_sigma_m, compass_sigma_deg, gnss_bias_sigma_m, compass_bias_sigma_deg}) {
    if (v > kMaxSigma) return absl::InvalidArgumentError("sensor sigmas must be <= 1e6");
  }
  if (dropout_probability > 1) {
    return absl::InvalidArgumentError("sensor dropout probability must be in [0, 1]");
  }
  for (double v : {outlier_probability, outlier_min_m, outlier_max_m}) {
    if (!std::isfinite(v) || v < 0) {
      return absl::InvalidArgumentError("sensor outlier parameters must be finite and >= 0");
    }
  }
  if (outlier_probability > 1) {
    return absl::InvalidArgumentError("sensor outlier probability must be in [0, 1]");
  }
  if (outlier_min_m > outlier_max_m || outlier_max_m > kMaxOutlierM) {
    return absl::InvalidArgumentError("sensor outliers need 0 <= min <= max <= 1e7 m");
  }
  if (outlier_burst_max_samples < 1 || outlier_burst_max_samples > kMaxBurstSamples) {
    return absl::InvalidArgumentError("sensor outlier bursts must last 1..10000 samples");
  }
  return absl::OkStatus();
}

PoseSensor::PoseSensor(const PoseSensorParams& p, uint64_t seed)
    : params_(p),
      noise_rng_(DeriveSeed(seed, 0)),
      dropout_rng_(DeriveSeed(seed, 1)),
      outlier_rng_(DeriveSeed(seed, 5)),
      bias_x_(BiasTau(p.gnss_bias_time_constant_s), p.gnss_bias_sigma_m, DeriveSeed(seed, 2)),
      bias_y_(BiasTau(p.gnss_bias_time_constant_s), p.gnss_bias_sigma_m, DeriveSeed(seed, 3)),
      bias_psi_(BiasTau(p.compass_bias_time_constant_s), p.compass_bias_sigma_deg * kDegToRad,
                DeriveSeed(seed, 4)) {}

absl::StatusOr<PoseSensor> PoseSensor::Create(const PoseSensorParams& params, uint64_t seed) {
  if (absl::Status s = params.Validate(); !s.ok()) return s;
  return PoseSensor(params, seed);
}

absl::StatusOr<control::PoseMeasurement> PoseSensor::Measure(double t, const Vector3d& true_pose) {
  if (!std::isfinite(t) || !true_pose.allFinite()) {
    return absl::InvalidArgumentError("sensor time and true pose must be finite");
  }
  if (has_previous_ && !(t > previous_t_)) {
    return absl::InvalidArgumentError("sensor sample times must be strictly increasing");
  }
  if (has_previous_) {
    const double dt = t - previous_t_;
    bias_x_.Step(dt);
    bias_y_.Step(dt);
    bias_psi_.Step(dt);
  }
  has_previous_ = true;
  previous_t_ = t;

  const Vector3d noise(params_.gnss_sigma_m * noise_rng_.Normal(),
                       params_.gnss_sigma_m * noise_rng_.Normal(),
                       params_.compass_sigma_deg * kDegToRad * noise_rng_.Normal());
  const bool dropped = dropout_rng_.Uniform() < params_.dropout_probability;
  if (outlier_left_ == 0 && params_.outlier_probability > 0 &&
      outlier_rng_.Uniform() < params_.outlier_probability) {
    const double magnitude =
        params_.outlier_min_m +
        (params_.outlier_max_m - params_.outlier_min_m) * outlier_rng_.Uniform();
    const double direction = 2.0 * std::numbers::pi * outlier_rng_.Uniform();
    outlier_offset_ << magnitude * std::cos(direction), magnitude * std::sin(direction), 0.0;
    outlier_left_ =
        1 + std::min(params_.outlier_burst_max_samples - 1,
                     static_cast<int>(params_.outlier_burst_max_samples * outlier_rng_.Uniform()));
  }
  Vector3d outlier = Vector3d::Zero();
  if (outlier_left_ > 0) {
    outlier = outlier_offset_;
    --outlier_left_;
  }

  control::PoseMeasurement z;
  z.t = t;
  z.valid = !dropped;
  if (z.valid) {
    z.pose = true_pose + noise + bias() + outlier;
    z.pose[2] = control::WrapToPi(z.pose[2]);
  }
  return z;
}

}  // namespace shipctl::sim
