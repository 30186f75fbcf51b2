// Extended Kalman filter on the ship model (docs/design.md, "Observers"), fed measured
// pose only, with the disturbances as extra random-walk states:
//
//   z = [x, y, psi, u, v, r, d_u, d_r, Vc_n, Vc_e]
//
// d = [d_u, d_r] is the input-channel disturbance of eq. 11 (body-fixed, acts
// on the kinetics); Vc is an earth-fixed ocean current (acts on the
// kinematics: eta_dot = J(psi) nu + [Vc; 0]), so nu is relative to the water.
// Observability: a beam current shows as a sideways drift that no input can
// cause (there is no sway input), and d_r as an unexplained yaw
// acceleration. But on a straight course, shifting u by c, d_u by d11 c and
// the along-track current by -c leaves the ground track unchanged: that
// direction is seen only when the heading changes. Between turns the filter
// splits it according to its priors and process noises (with the defaults,
// mostly into u and d_u).
//
// Prediction over dt: the mean with RK4 of ShipDynamics (sub-steps <= 0.25 s)
// and the transition matrix Phi from the variational equation Phi' = A(z(t))
// Phi integrated with the same RK4 stages (A = the analytic augmented
// Jacobian along the sub-step trajectory: more accurate than I + dt A +
// dt^2 A^2 / 2 at the start point). Process noise: continuous white noise of
// spectral density Qc = diag(sigma^2) on u, v, r, d, Vc (the sigmas are "per
// sqrt(s)"), discretised with the trapezoidal rule Q_d = (Phi Qc Phi^T + Qc)
// dt / 2, which also lets the disturbance noise reach the velocities within
// one step. Update: pose measurement, heading innovation wrapped with
// WrapToPi (heading state unwrapped), Joseph form, then symmetrised. A
// missing sample predicts only. Internally d is kept in kInputScale units so
// that the covariance is well scaled. No heap allocation in Update.
//
// Defaults, tuned in the MPC closed loop on the paper scenario with GNSS 1 m
// and compass 0.5 deg (sim/scenarios/paper_noisy.textproto, t >= 100 s,
// seeds 1-3): filtered position error 0.32-0.35 m RMS with samples at 4 Hz
// (0.43-0.46 m at 2 Hz), heading 0.19-0.20 deg (0.25-0.27), u 0.08 m/s,
// v 0.0033 m/s, r 0.0015 rad/s. The along-track part (0.30 m at 4 Hz, 0.39 m
// at 2 Hz) is set by the surge disturbance: neither this random walk nor an
// integrated one (offline study) estimates the paper's d_u better than ~80 %
// of its RMS from 1 m fixes. The disturbance channels get separate noises:
// d_u 1.5e3 N/sqrt(s) (more makes u noisy, less lags the surge signal), d_r
// 2e3 N m/sqrt(s). Constant or slow disturbances are estimated (zig-zag
// test, constant d: d_r to 10 %, d_u to 60 %); the paper's fast sinusoids
// are not, with this compass: d_r error 3.4e4 N m RMS against a 3.2e4 N m
// signal (0.2-0.3 rad/s at 4e4 N m moves the heading by ~0.4 deg; a larger
// d_r noise only adds noise). The current's noise, 0.003 m/s per sqrt(s), is
// a compromise: a current random walk lets the filter explain position noise
// as drift (cross-track estimate without a current 0.14-0.18 m at 4 Hz
// against 0.08-0.11 m with estimate_current = false), and the simulator's slowly varying
// 0.5 m/s current (Gauss-Markov, 300 s, 0.05 m/s, i.e. ~0.004 m/s per
// sqrt(s) short-term) is followed as well as with 0.005 (closed-loop
// position 0.46-0.52 m at 4 Hz, sim/scenarios/current_mismatch.textproto).
//
// Innovation gating: a valid sample whose squared Mahalanobis distance
// nu' S^-1 nu (nu the innovation, S = P_pose + R) exceeds innovation_gate is
// treated as missing (prediction only) and counted (gated_samples()). The
// default, 50, is the chi-square (3 dof) quantile of 1 - 8e-11: a consistent
// filter gates no real fix in centuries of 4 Hz samples, while an absurd
// pose (a corrupt 1.7e308 m fix, a GNSS jump of tens of sigmas) cannot
// drag the state away. There is no lockout: while samples are gated the
// covariance grows, so a real jump (a re-surveyed origin) is taken once S
// has grown enough to put it inside the gate.
//
// estimate_current = false keeps the 10 states, with zero process noise and
// zero initial covariance on the current: it stays exactly zero.
//
// Measurement noise. kFixed uses position_sigma_m and heading_sigma_deg as
// given. kAdaptive estimates R online (covariance matching, Mehra 1972;
// Sage-Husa with a forgetting factor): per channel (x, y, psi), after each
// fix that passes the gate,
//   R_i <- R_i + w (min(nu_i^2, kAdaptiveClip^2 S_ii) - (H P- H^T)_ii - R_i),
//   w = 1 - exp(-dt / noise_time_constant_s),
// clamped to [floor^2, ceiling^2] (the min/max sigmas below). nu is the
// innovation, P- the predicted covariance, S = H P- H^T + R the innovation
// covariance that gated and weighted this fix: E[nu nu^T] = H P- H^T + R for
// a consistent filter, so the average of the difference is R (where the
// process noise exceeds the truth's, a little low: 2-9 % in sigma on the
// zig-zag test). The configured sigmas are the starting values. A sample that is missing,
// rejected by the pose gate (the controller hands it over as missing) or by
// this filter's chi-square gate changes nothing; the clip at kAdaptiveClip
// sigmas of S bounds what one accepted outlier can add (w 9 S_ii at most)
// while biasing a Gaussian estimate by 0.5 % only. The floor keeps a
// perfect sensor from making the filter singular (clean poses then give R at
// or near the floor: the filter follows the fix). w is per second, not per
// sample, so the forgetting time is the same at any sample rate. The
// estimate survives Reset (it is the sensor's, not the state's), is part of
// the snapshot, and is published (ObserverEstimate::measurement_sigma).
//
// Precision gains (kAdaptive). The process noises above are tuned for the
// configured sensor; they set where the filter puts an unexplained
// acceleration: into white velocity noise (above the split frequency
// sigma_d / (m sigma_v)) or into the disturbance's random walk (below it). A
// sensor more precise than configured resolves faster disturbance changes,
// so with g = clamp(sigma_configured / sigma_estimated, 1, kMaxPrecisionGain)
// (heading for the yaw channel, the larger position sigma for surge) the
// disturbance's spectral density is multiplied and the matching velocity's
// (r; u and v) divided by g^2: the split moves up by g^2, the estimate's
// bandwidth grows as the sensor gets better. A noisier sensor than
// configured keeps g = 1 (its R is larger, which alone slows the filter).
// On the paper scenario with clean poses this is what makes d_hat worth
// reporting (yaw error ~100 % of the signal without it, ~20 % with it); with
// 1 m / 0.5 deg poses g stays near 1 and the filter is the fixed one's.
//
// ObserverEstimate::disturbance_sigma is the filter's own standard deviation
// of d (sqrt of P's diagonal), reported per step (StepReply.observer_noise):
// what the filter believes under its random-walk model, not a measured error.
#ifndef SHIPCTL_CONTROL_EKF_OBSERVER_H_
#define SHIPCTL_CONTROL_EKF_OBSERVER_H_

#include <cstdint>
#include <memory>
#include <optional>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include <Eigen/Core>

#include "control/observer.h"
#include "control/types.h"

namespace shipctl::control {

enum class MeasurementNoise { kFixed, kAdaptive };

struct EkfObserverConfig {
  ShipParams ship;
  // Measurement noise (standard deviations): the R of kFixed, the starting
  // value of kAdaptive's estimate (see above).
  double position_sigma_m = 1.0;
  double heading_sigma_deg = 0.5;
  // kFixed by default: this struct's sigmas are set, and the configuration
  // table too takes FIXED when the sigmas are given (ADAPTIVE when not).
  MeasurementNoise measurement_noise = MeasurementNoise::kFixed;
  // kAdaptive only: forgetting time of the estimate, s (> 0), and its
  // bounds (0 < min < max; the starting values above are clamped into them).
  double noise_time_constant_s = 15.0;
  double min_position_sigma_m = 1e-3;
  double max_position_sigma_m = 23.021728866442675;  // the paper ship's sqrt(m33 / m11)
  double min_heading_sigma_deg = 0.01;
  double max_heading_sigma_deg = 10.0;
  // Process noise, as standard deviations of continuous white noise per
  // sqrt(s) (square roots of spectral densities); > 0 except the current's
  // (>= 0). Velocity noise covers model mismatch in the kinetics; the
  // disturbance and current noises set how fast their estimates follow.
  double velocity_process_sigma = 0.01;            // m/s per sqrt(s), on u and v
  double yaw_rate_process_sigma = 0.001;           // rad/s per sqrt(s)
  double disturbance_process_sigma = 0.02e5;       // N m per sqrt(s), yaw-moment channel d_r
  double surge_disturbance_process_sigma = 1.5e3;  // N per sqrt(s), surge-force channel d_u
  double current_process_sigma = 0.003;            // m/s per sqrt(s), each component
  bool estimate_current = true;
  // Initial uncertainty after Reset (the pose's are the measurement sigmas).
  // The speed one is wide so that a filter reset on a moving ship converges;
  // the current one is narrower than a typical current, which makes the
  // filter explain an unobservable along-track ground-speed offset (see
  // above) by u and d_u rather than by the current until the ship turns.
  double initial_velocity_sigma = 2.0;       // m/s, u and v
  double initial_yaw_rate_sigma = 0.02;      // rad/s
  double initial_disturbance_sigma = 0.3e5;  // N, N m
  double initial_current_sigma = 0.2;        // m/s, each component
  // Gate on the squared Mahalanobis distance of the innovation (chi-square,
  // 3 dof), > 0; +infinity disables gating.
  double innovation_gate = 50.0;

  // OK when every figure is finite and positive (the current's may be 0;
  // the gate may be +infinity) and the ship parameters are valid.
  absl::Status Validate() const;
};

class EkfObserver : public StateObserver {
 public:
  static constexpr int kStates = 10;
  // Innovations are clipped at this many sigmas of S before they enter the
  // adaptive measurement-noise estimate.
  static constexpr double kAdaptiveClip = 3.0;
  // Largest factor by which kAdaptive widens a disturbance's random walk
  // (and narrows the matching velocity noise) for a sensor more precise
  // than configured.
  static constexpr double kMaxPrecisionGain = 50.0;
  static_assert(kStates == EkfState::kStates);
  using StateVector = Eigen::Matrix<double, kStates, 1>;
  using Covariance = Eigen::Matrix<double, kStates, kStates>;
  // Indices of the augmented states (the first six are StateIndex).
  enum AugmentedIndex : int { kDu = 6, kDr = 7, kVcN = 8, kVcE = 9 };

  // `config` must be valid (see Create for a checked construction). Until
  // Reset is called, the first valid measurement resets the filter there.
  explicit EkfObserver(const EkfObserverConfig& config = {});

  static absl::StatusOr<std::unique_ptr<EkfObserver>> Create(const EkfObserverConfig& config);

  // At rest at `pose`, d = 0, Vc = 0, initial covariance from the config.
  void Reset(double t0, const Vector3d& pose) override;

  // InvalidArgument (nothing changes) when z.t is not finite, not greater
  // than the previous update's time or more than kMaxIntegrationSpanS after
  // it (discretization.h: the prediction's RK4 work is bounded), or a valid
  // pose, the input or the updated estimate is not finite.
  // FailedPrecondition when never initialised and z is missing. A gated
  // sample (see above) is OK.
  absl::Status Update(const PoseMeasurement& z, const Vector2d& applied_input) override;

  const ObserverEstimate& estimate() const override { return estimate_; }
  std::optional<double> time() const override {
    return initialized_ ? std::optional<double>(t_) : std::nullopt;
  }

  // The internal state and covariance (d in kInputScale units).
  const StateVector& state() const { return z_; }
  const Covariance& covariance() const { return p_; }
  // The last innovation [x, y, psi] (heading wrapped); zero after a missing
  // or gated sample.
  const Vector3d& innovation() const { return innovation_; }
  // The measurement variances in use [x m^2, y m^2, psi rad^2]: the
  // configured ones (kFixed) or the current estimate (kAdaptive).
  const Vector3d& measurement_variance() const { return r_diag_; }
  // Valid samples rejected by the innovation gate since construction (a
  // diagnostic: not reset by Reset, not part of a snapshot).
  int64_t gated_samples() const { return gated_samples_; }
  const EkfObserverConfig& config() const { return config_; }

  // Snapshot support (observer.h). RestoreState rejects non-finite values and
  // a covariance that is not symmetric with a non-negative diagonal.
  void SaveState(StateWriter& w) const override;
  ObserverState GetState() const override;
  absl::Status SetState(const ObserverState& state) override;
  absl::Status RestoreState(StateReader& r) override;

 private:
  // `substeps` from SubstepCount (bounded).
  void Predict(double dt, int substeps, const Vector2d& tau);
  // False (and nothing changes) when the innovation is outside the gate.
  // `dt` is the time since the previous update (the adaptive noise's weight).
  bool Correct(const Vector3d& pose, double dt);
  // Qc in use: qc_, with kAdaptive's precision gains (see above).
  StateVector ProcessNoise() const;
  bool adaptive() const { return config_.measurement_noise == MeasurementNoise::kAdaptive; }
  void Publish();

  EkfObserverConfig config_;
  bool initialized_ = false;
  double t_ = 0.0;
  StateVector z_ = StateVector::Zero();
  Covariance p_ = Covariance::Zero();
  StateVector qc_ = StateVector::Zero();  // diagonal of the spectral density
  Vector3d r_diag_ = Vector3d::Zero();    // measurement variances (kAdaptive: the estimate)
  Vector3d r_start_ = Vector3d::Zero();   // the configured variances (kAdaptive: clamped)
  Vector3d r_min_ = Vector3d::Zero();     // kAdaptive's clamp of r_diag_
  Vector3d r_max_ = Vector3d::Zero();
  Vector3d innovation_ = Vector3d::Zero();
  ObserverEstimate estimate_;
  int64_t gated_samples_ = 0;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_EKF_OBSERVER_H_
