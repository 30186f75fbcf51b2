#include "control/pose_gate.h"

#include <algorithm>
#include <cmath>
#include <vector>
#include <numbers>

#include "absl/strings/str_cat.h"

#include "control/angles.h"
#include "control/ship_model.h"

namespace shipctl::control {
namespace {

bool Positive(double v) { return std::isfinite(v) && v > 0; }
bool NonNegative(double v) { return std::isfinite(v) && v >= 0; }

}  // namespace

absl::Status PoseGateConfig::Validate() const {
  if (!Positive(position_gate_m) || !NonNegative(position_gate_growth_mps)) {
    return absl::InvalidArgumentError(
        "pose gate: position gate must be finite and > 0, its growth finite and >= 0");
  }
  if (!Positive(heading_gate_rad) || heading_gate_rad > std::numbers::pi ||
      !NonNegative(heading_gate_growth_radps)) {
    return absl::InvalidArgumentError(
        "pose gate: heading gate must be in (0, 180] deg, its growth finite and >= 0");
  }
  if (!Positive(reinitialize_after_s)) {
    return absl::InvalidArgumentError("pose gate: reinitialize_after_s must be finite and > 0");
  }
  if (!Positive(max_speed_mps) || !Positive(max_yaw_rate_radps)) {
    return absl::InvalidArgumentError(
        "pose gate: the plausible speed and yaw rate must be finite and > 0");
  }
  return absl::OkStatus();
}

PoseGate::PoseGate(const PoseGateConfig& config)
    : config_(config),
      velocity_tau_(
          config.position_gate_growth_mps > 0
              ? std::clamp(1.25 * config.position_gate_m / config.position_gate_growth_mps, 1.0,
                           30.0)
              : 30.0) {}

void PoseGate::Reset(double t, const Vector3d& pose) {
  phase_ = kNoFix;
  t_fix_ = t;
  Accept(t, pose);
  has_rejected_ = false;
  t_rejected_ = t;
  rejected_pose_.setZero();
}

bool PoseGate::InRange(const Vector3d& pose) {
  return pose.allFinite() && std::abs(pose[0]) <= kMaxAbsPositionM &&
         std::abs(pose[1]) <= kMaxAbsPositionM && std::abs(pose[2]) <= kMaxAbsHeadingRad;
}

absl::Status PoseGate::CheckStartPose(const Vector3d& pose, const char* what) {
  if (InRange(pose)) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(what, " is out of any plausible range (|x|, |y| <= ", kMaxAbsPositionM,
                   " m, |psi| <= ", kMaxAbsHeadingRad, " rad)"));
}

bool PoseGate::Plausible(const Vector6d& x) const {
  return x.allFinite() && InRange(x.head<3>()) &&
         std::hypot(x[kU], x[kV]) <= config_.max_speed_mps &&
         std::abs(x[kR]) <= config_.max_yaw_rate_radps;
}

Vector3d PoseGate::Unwrapped(const Vector3d& pose) const {
  Vector3d p = pose;
  if (phase_ != kNoFix) p[2] = UnwrapNear(pose[2], p_fix_[2]);
  return p;
}

Vector2d PoseGate::BodyVelocity(const Vector3d& from, const Vector3d& to, double dt) {
  // Mean velocity over the interval, in the body frame of the mid-interval
  // heading: constant through a steady turn, where the earth-frame velocity
  // rotates and a low-pass of it would lag.
  const double psi = 0.5 * (from[2] + to[2]);
  const double c = std::cos(psi), s = std::sin(psi);
  const double vx = (to[0] - from[0]) / dt, vy = (to[1] - from[1]) / dt;
  return Vector2d(c * vx + s * vy, -s * vx + c * vy);
}

Vector3d PoseGate::Predict(double t) const {
  const double dt = t - t_fix_;
  const double psi_mid = p_fix_[2] + 0.5 * velocity_[2] * dt;
  const double c = std::cos(psi_mid), s = std::sin(psi_mid);
  return Vector3d(p_fix_[0] + (c * velocity_[0] - s * velocity_[1]) * dt,
                  p_fix_[1] + (s * velocity_[0] + c * velocity_[1]) * dt,
                  p_fix_[2] + velocity_[2] * dt);
}

void PoseGate::Accept(double t, const Vector3d& pose) {
  const Vector3d p = Unwrapped(pose);
  const double dt = t - t_fix_;
  if (phase_ == kNoFix) {
    phase_ = kSettling;
    t_settle_ = t;
    velocity_.setZero();
  } else if (dt > 0) {
    Vector3d raw;
    raw << BodyVelocity(p_fix_, p, dt), (p[2] - p_fix_[2]) / dt;
    // A raw velocity beyond the envelope of plausible motion is no ship's: it
    // is held to the envelope. Two fixes (almost) at the same time give one
    // far beyond it, or one that overflows (1 m over 1e-310 s), which
    // changes nothing, so that the tracker's state stays finite (and its
    // snapshot restorable).
    const double speed = std::hypot(raw[0], raw[1]);
    if (raw.allFinite() && std::isfinite(speed)) {
      if (speed > config_.max_speed_mps) raw.head<2>() *= config_.max_speed_mps / speed;
      raw[2] = std::clamp(raw[2], -config_.max_yaw_rate_radps, config_.max_yaw_rate_radps);
      // Settling: the running mean since the first fix (weighted by time);
      // tracking: a first-order low-pass.
      const double alpha =
          phase_ == kSettling ? dt / (t - t_settle_) : 1.0 - std::exp(-dt / velocity_tau_);
      velocity_ += alpha * (raw - velocity_);
    }
    if (phase_ == kSettling && t - t_settle_ >= velocity_tau_) phase_ = kTracking;
  }
  t_fix_ = t;
  p_fix_ = p;
  has_rejected_ = false;
}

PoseGate::Verdict PoseGate::Judge(double t, const Vector3d& pose,
                                  const StateObserver& observer) const {
  if (!InRange(pose)) return Verdict::kReject;  // never a ship's fix; never believed
  if (phase_ == kNoFix) return Verdict::kAccept;
  const Vector3d p = Unwrapped(pose);
  const double since = t - t_fix_;
  // Layer 1: motion no ship makes, whatever the tracker's velocity.
  const double jump = std::hypot(p[0] - p_fix_[0], p[1] - p_fix_[1]);
  const double turn = std::abs(p[2] - p_fix_[2]);
  const bool plausible = jump <= config_.position_gate_m + config_.max_speed_mps * since &&
                         turn <= config_.heading_gate_rad + config_.max_yaw_rate_radps * since;
  if (plausible && phase_ == kSettling) return Verdict::kAccept;
  if (plausible) {
    // Layer 2: against the tracker's prediction.
    Vector3d predicted = Predict(t);
    if (const std::optional<double> t_obs = observer.time();
        config_.predict_from_estimate && t_obs.has_value()) {
      // The estimate dead-reckoned to the fix's time (heading at mid-interval).
      const Vector6d& x = observer.estimate().state;
      const double dt = t - *t_obs;
      const Vector3d nu = x.tail<3>();
      predicted = x.head<3>() + RotationJ(x[kPsi] + 0.5 * nu[2] * dt) * nu * dt;
      predicted[2] = UnwrapNear(predicted[2], p[2]);
    }
    const double position_error = std::hypot(p[0] - predicted[0], p[1] - predicted[1]);
    const double heading_error = std::abs(WrapToPi(p[2] - predicted[2]));
    if (position_error <= config_.position_gate_m + config_.position_gate_growth_mps * since &&
        heading_error <= config_.heading_gate_rad + config_.heading_gate_growth_radps * since) {
      return Verdict::kAccept;
    }
  }
  // Layer 3: a persistent shift. The current fix must agree with the
  // previous rejected one, allowing for the motion in between.
  if (has_rejected_ && since >= config_.reinitialize_after_s) {
    const double gap = t - t_rejected_;
    const double shift = std::hypot(pose[0] - rejected_pose_[0], pose[1] - rejected_pose_[1]);
    const double dpsi = std::abs(WrapToPi(pose[2] - rejected_pose_[2]));
    if (shift <= config_.position_gate_m + config_.max_speed_mps * gap &&
        dpsi <= config_.heading_gate_rad + config_.max_yaw_rate_radps * gap) {
      return Verdict::kReinitialize;
    }
  }
  return Verdict::kReject;
}

absl::Status PoseGate::Observe(const PoseMeasurement& z, const Vector2d& applied_prev,
                               StateObserver& observer, GateOutcome* outcome) {
  *outcome = GateOutcome{};
  PoseMeasurement used = z;
  Verdict verdict = Verdict::kAccept;
  if (z.valid) {
    verdict = Judge(z.t, z.pose, observer);
    if (verdict == Verdict::kReject) {
      used.valid = false;
      outcome->pose_rejected = true;
    }
  }
  if (verdict == Verdict::kReinitialize) {
    observer.Reset(z.t, z.pose);
    outcome->estimates_reset = true;
  } else if (absl::Status s = observer.Update(used, applied_prev); !s.ok()) {
    return s;
  } else if (used.valid && observer.estimate().measurement_gated) {
    // The observer's own (statistical) gate refused it: rejected all the same.
    used.valid = false;
    outcome->pose_rejected = true;
  }
  // The envelope: an estimate no ship can have is an accepted outlier (or a
  // numerical accident); start again from the best pose there is.
  if (!Plausible(observer.estimate().state)) {
    Vector3d at = observer.estimate().state.head<3>();
    if (used.valid || verdict == Verdict::kReinitialize) {
      at = z.pose;
    } else if (!InRange(at)) {
      return absl::InvalidArgumentError(
          "measured pose rejected: the estimate left the plausible range and there is no fix to "
          "restart from");
    }
    observer.Reset(z.t, at);
    outcome->estimates_reset = true;
  }

  if (used.valid || verdict == Verdict::kReinitialize) {
    // The tracker keeps its velocity through a re-initialisation: the fixes
    // moved, the ship did not change its speed.
    if (verdict == Verdict::kReinitialize) {
      t_fix_ = z.t;
      p_fix_ = Unwrapped(z.pose);
      has_rejected_ = false;
    } else {
      Accept(z.t, z.pose);
    }
  } else if (outcome->pose_rejected && InRange(z.pose)) {
    has_rejected_ = true;
    t_rejected_ = z.t;
    rejected_pose_ = z.pose;
  }
  return absl::OkStatus();
}

namespace {
// The positional layout (state_codec.h), in the order RestoreState reads.
void Put(StateWriter& w, const PoseGateState& s) {
  w.Put(static_cast<double>(s.phase));
  w.Put(s.t_fix);
  w.Put(s.p_fix);
  w.Put(s.velocity);
  w.Put(s.t_settle);
  w.Put(s.has_rejected);
  w.Put(s.t_rejected);
  w.Put(s.rejected_pose);
}
}  // namespace

PoseGateState PoseGate::GetState() const {
  PoseGateState s;
  s.phase = phase_;
  s.t_fix = t_fix_;
  s.p_fix = p_fix_;
  s.velocity = velocity_;
  s.t_settle = t_settle_;
  s.has_rejected = has_rejected_;
  s.t_rejected = t_rejected_;
  s.rejected_pose = rejected_pose_;
  return s;
}

absl::Status PoseGate::SetState(const PoseGateState& s) {
  std::vector<double> v;
  StateWriter w(&v);
  Put(w, s);
  StateReader r(v);
  return RestoreState(r);
}

void PoseGate::SaveState(StateWriter& w) const { Put(w, GetState()); }

void PoseGate::WriteUnknownStateAt(double t, StateWriter& w) {
  PoseGate gate;
  gate.t_fix_ = t;
  gate.t_settle_ = t;
  gate.t_rejected_ = t;
  gate.SaveState(w);
}

absl::Status PoseGate::RestoreState(StateReader& r) {
  PoseGate next(config_);  // read into a copy: nothing changes on error
  double phase = 0;
  r.Get(&phase);
  r.Get(&next.t_fix_);
  r.Get(&next.p_fix_);
  r.Get(&next.velocity_);
  r.Get(&next.t_settle_);
  r.Get(&next.has_rejected_);
  r.Get(&next.t_rejected_);
  r.Get(&next.rejected_pose_);
  if (!r.ok()) return r.Finish();
  if (phase != static_cast<double>(kNoFix) && phase != static_cast<double>(kSettling) &&
      phase != static_cast<double>(kTracking)) {
    return absl::InvalidArgumentError("pose gate: restored phase is out of range");
  }
  next.phase_ = static_cast<int>(phase);
  if (!std::isfinite(next.t_fix_) || !std::isfinite(next.t_settle_) ||
      !std::isfinite(next.t_rejected_) || !next.p_fix_.allFinite() || !next.velocity_.allFinite() ||
      !next.rejected_pose_.allFinite()) {
    return absl::InvalidArgumentError("pose gate: restored state is not finite");
  }
  *this = next;
  return absl::OkStatus();
}

}  // namespace shipctl::control
