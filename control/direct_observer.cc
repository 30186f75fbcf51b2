#include "control/direct_observer.h"

#include <cmath>
#include <variant>
#include <vector>

#include "absl/strings/str_cat.h"
#include "control/angles.h"
#include "control/ship_model.h"

namespace shipctl::control {

absl::Status DirectObserverConfig::Validate() const {
  if (!std::isfinite(filter_time_constant_s) || filter_time_constant_s < 0) {
    return absl::InvalidArgumentError("direct observer: filter time constant must be finite, >= 0");
  }
  if (!ValidSampleTime(sample_time_s)) {
    return absl::InvalidArgumentError(absl::StrCat("direct observer: sample time must be in [",
                                                   kMinSampleTimeS, ", ", kMaxSampleTimeS,
                                                   "] s, got ", sample_time_s));
  }
  return absl::OkStatus();
}

DirectObserver::DirectObserver(const DirectObserverConfig& config) : config_(config) {}

absl::StatusOr<std::unique_ptr<DirectObserver>> DirectObserver::Create(
    const DirectObserverConfig& config) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  return std::make_unique<DirectObserver>(config);
}

void DirectObserver::Reset(double t0, const Vector3d& pose) {
  initialized_ = true;
  t_ = t0;
  t_measured_ = t0;
  last_measured_ = pose;
  eta_dot_.setZero();
  estimate_ = ObserverEstimate{};
  estimate_.state.head<3>() = pose;
}

absl::Status DirectObserver::Update(const PoseMeasurement& z, const Vector2d& applied_input) {
  if (!std::isfinite(z.t)) return absl::InvalidArgumentError("direct observer: time not finite");
  if (z.valid && !z.pose.allFinite()) {
    return absl::InvalidArgumentError("direct observer: pose not finite");
  }
  if (!applied_input.allFinite()) {
    return absl::InvalidArgumentError("direct observer: applied input not finite");
  }
  if (!initialized_) {
    if (!z.valid) {
      return absl::FailedPreconditionError("direct observer: no pose yet to start from");
    }
    Reset(z.t, z.pose);
    return absl::OkStatus();
  }
  if (!(z.t > t_)) {
    return absl::InvalidArgumentError("direct observer: time not increasing");
  }

  Vector6d& x = estimate_.state;
  if (!z.valid) {
    // Dead reckoning with the heading at mid-interval.
    const double dt = z.t - t_;
    const Vector3d nu = x.tail<3>();
    x.head<3>() += RotationJ(x[kPsi] + 0.5 * nu[2] * dt) * nu * dt;
    t_ = z.t;
    return absl::OkStatus();
  }

  Vector3d eta = z.pose;
  eta[2] = UnwrapNear(eta[2], x[kPsi]);
  const double h = z.t - t_measured_;
  const double tf = config_.filter_time_constant_s;
  eta_dot_ = ((eta - last_measured_) + tf * eta_dot_) / (h + tf);  // backward Euler of D_T
  // y_k is eta_dot delayed by h/2 + T: rotate with the heading of that time.
  const double psi_rot = eta[2] - (0.5 * h + tf) * eta_dot_[2];
  x.head<3>() = eta;
  x.tail<3>() = RotationJ(psi_rot).transpose() * eta_dot_;
  last_measured_ = eta;
  t_measured_ = z.t;
  t_ = z.t;
  return absl::OkStatus();
}

namespace {
// The positional layout (state_codec.h), in the order RestoreState reads.
void Put(StateWriter& w, const DirectObserverState& s) {
  w.Put(s.initialized);
  w.Put(s.t);
  w.Put(s.t_measured);
  w.Put(s.last_measured);
  w.Put(s.eta_dot);
  w.Put(s.estimate);
}
}  // namespace

ObserverState DirectObserver::GetState() const {
  DirectObserverState s;
  s.initialized = initialized_;
  s.t = t_;
  s.t_measured = t_measured_;
  s.last_measured = last_measured_;
  s.eta_dot = eta_dot_;
  s.estimate = estimate_.state;
  return s;
}

absl::Status DirectObserver::SetState(const ObserverState& state) {
  const DirectObserverState* s = std::get_if<DirectObserverState>(&state);
  if (s == nullptr) {
    return absl::InvalidArgumentError(
        "direct observer: the snapshot holds another observer's state");
  }
  std::vector<double> v;
  StateWriter w(&v);
  Put(w, *s);
  StateReader r(v);
  return RestoreState(r);
}

void DirectObserver::SaveState(StateWriter& w) const {
  Put(w, std::get<DirectObserverState>(GetState()));
}

absl::Status DirectObserver::RestoreState(StateReader& r) {
  DirectObserver next(config_);  // read into a copy: nothing changes on error
  r.Get(&next.initialized_);
  r.Get(&next.t_);
  r.Get(&next.t_measured_);
  r.Get(&next.last_measured_);
  r.Get(&next.eta_dot_);
  r.Get(&next.estimate_.state);
  if (!r.ok()) return r.Finish();
  if (!std::isfinite(next.t_) || !std::isfinite(next.t_measured_) ||
      !next.last_measured_.allFinite() || !next.eta_dot_.allFinite() ||
      !next.estimate_.state.allFinite()) {
    return absl::InvalidArgumentError("direct observer: restored state is not finite");
  }
  if (next.initialized_ && next.t_measured_ > next.t_) {
    return absl::InvalidArgumentError(
        "direct observer: restored last sample time is after the last update");
  }
  *this = next;
  return absl::OkStatus();
}

}  // namespace shipctl::control
