// The paper's direct observer (eq. 9-10): the body velocity
// is the rotated, filtered derivative of the measured pose,
//
//   nu = J(psi)^T eta_dot,     eta_dot = D_T(s) eta,     D_T(s) = s / (1 + T s).
//
// Discretisation: backward Euler of D_T over the actual interval h between
// two valid samples,
//
//   y_k = ((eta_k - eta_{k-1}) + T y_{k-1}) / (h + T),
//
// stable and non-oscillating for every h and T >= 0 (its pole T/(h+T) lies in
// [0, 1)). Tustin was not chosen: its pole (2T - h)/(2T + h) is negative when
// T < h/2 (the default T = 0.1 s, h = 0.5 s gives -0.43), so the output rings
// at the Nyquist rate after every change of slope.
//
// y_k is the mean slope over the interval, further lagged by the filter: at
// low frequency it is eta_dot at t_k - (h/2 + T). It is therefore rotated with
// the heading at that time, psi_k - (h/2 + T) r_k, not with psi_k. On a turn
// at 4 m/s and 0.019 rad/s with h = 0.5 s, T = 0.1 s this keeps the sway
// error at 1.4e-3 m/s, against 7.6e-3 m/s with the mid-interval heading
// (psi_k + psi_{k-1})/2 and 2.7e-2 m/s with psi_k (measured against an RK4
// simulation with exact poses; tests/direct_observer_test.cc). For T = 0 it
// is the mid-interval heading.
//
// The heading is unwrapped (UnwrapNear the current estimate) before
// differentiating, so a measurement wrapping through +-pi is seen as a small
// step. A missing sample dead-reckons the pose with the last velocity,
// eta += J(psi + r dt/2) nu dt, and keeps nu; the next valid sample is
// differentiated against the last *measured* pose over the whole gap.
//
// The observer ignores the applied input and estimates no disturbance. nu is
// the velocity over ground (the observer cannot tell an ocean current apart).
#ifndef SHIPCTL_CONTROL_DIRECT_OBSERVER_H_
#define SHIPCTL_CONTROL_DIRECT_OBSERVER_H_

#include <memory>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "control/limits.h"
#include "control/observer.h"
#include "control/types.h"

namespace shipctl::control {

struct DirectObserverConfig {
  // T of D_T(s), s; >= 0 (0: a plain backward difference).
  double filter_time_constant_s = 0.1;
  // Nominal sample time, s, in [kMinSampleTimeS, kMaxSampleTimeS].
  // Informational: the discretisation always uses the actual interval
  // between samples.
  double sample_time_s = kDefaultSampleTimeS;

  // OK when T is finite and >= 0 and the sample time in its range.
  absl::Status Validate() const;
};

class DirectObserver : public StateObserver {
 public:
  // `config` must be valid (see Create for a checked construction). Until
  // Reset is called, the first valid measurement initialises the observer at
  // rest at that pose.
  explicit DirectObserver(const DirectObserverConfig& config = {});

  static absl::StatusOr<std::unique_ptr<DirectObserver>> Create(const DirectObserverConfig& config);

  void Reset(double t0, const Vector3d& pose) override;

  // InvalidArgument (nothing changes) when z.t is not finite or not greater
  // than the previous update's time, or when a valid pose or the input is not
  // finite. FailedPrecondition when never initialised and z is missing.
  absl::Status Update(const PoseMeasurement& z, const Vector2d& applied_input) override;

  const ObserverEstimate& estimate() const override { return estimate_; }
  std::optional<double> time() const override {
    return initialized_ ? std::optional<double>(t_) : std::nullopt;
  }
  const DirectObserverConfig& config() const { return config_; }

  // Snapshot support (observer.h). RestoreState rejects non-finite values and
  // a last valid sample later than the last update.
  void SaveState(StateWriter& w) const override;
  ObserverState GetState() const override;
  absl::Status SetState(const ObserverState& state) override;
  absl::Status RestoreState(StateReader& r) override;

 private:
  DirectObserverConfig config_;
  bool initialized_ = false;
  double t_ = 0.0;                             // time of the last update (valid or not)
  double t_measured_ = 0.0;                    // time of the last valid sample
  Vector3d last_measured_ = Vector3d::Zero();  // its pose, heading unwrapped
  Vector3d eta_dot_ = Vector3d::Zero();        // filter output y_k (earth frame)
  ObserverEstimate estimate_;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_DIRECT_OBSERVER_H_
