#include "control/los_pid_controller.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <utility>
#include <variant>
#include <vector>

#include "absl/strings/str_cat.h"
#include "control/angles.h"

namespace shipctl::control {
namespace {

// Floor of the water speed the current compensation asks for, m/s.
constexpr double kMinWaterSpeed = 0.5;

// One PI(D) channel with conditional integration: the integral takes the
// step's increment unless that pushes a saturated output further out. The
// integral itself is capped to [lo, hi]. Returns the clipped output.
double ChannelOutput(double base, double increment, double lo, double hi, double* integral) {
  const double candidate = std::clamp(*integral + increment, lo, hi);
  const double out_candidate = base + candidate;
  const bool winds_up = (out_candidate > hi && candidate > *integral) ||
                        (out_candidate < lo && candidate < *integral);
  if (!winds_up) *integral = candidate;
  return std::clamp(base + *integral, lo, hi);
}

}  // namespace

absl::Status LosPidConfig::Validate() const {
  if (absl::Status s = ship.Validate(); !s.ok()) return s;
  if (absl::Status s = bounds.Validate(); !s.ok()) return s;
  if (!ValidSampleTime(sample_time_s)) {
    return absl::InvalidArgumentError(absl::StrCat("los_pid: sample time must be in [",
                                                   kMinSampleTimeS, ", ", kMaxSampleTimeS,
                                                   "] s, got ", sample_time_s));
  }
  if (!std::isfinite(lookahead_m) || lookahead_m <= 0) {
    return absl::InvalidArgumentError("los_pid: lookahead must be finite and > 0");
  }
  for (double g : {heading_kp, heading_ki, heading_kd, surge_kp, surge_ki, along_track_gain,
                   max_speed_correction, feedforward_lead_s, cross_track_integral_gain}) {
    if (!std::isfinite(g) || g < 0) {
      return absl::InvalidArgumentError("los_pid: gains must be finite and >= 0");
    }
  }
  return gate.Validate();
}

LosPidController::LosPidController(const LosPidConfig& config,
                                   std::unique_ptr<StateObserver> observer,
                                   std::shared_ptr<const Reference> reference)
    : config_(config),
      observer_(std::move(observer)),
      reference_(std::move(reference)),
      gate_(config.gate) {
  // The snapshot's size is fixed by the configuration: reserve it once, so
  // that the rollback point of Step does not allocate.
  StateWriter w(&rollback_);
  SaveState(w);
  rollback_.reserve(rollback_.size() + 16);
}

absl::StatusOr<std::unique_ptr<LosPidController>> LosPidController::Create(
    const LosPidConfig& config, std::unique_ptr<StateObserver> observer,
    std::shared_ptr<const Reference> reference) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (observer == nullptr) return absl::InvalidArgumentError("los_pid: observer is null");
  return std::make_unique<LosPidController>(config, std::move(observer), std::move(reference));
}

absl::Status LosPidController::SetConfig(const LosPidConfig& config) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  config_ = config;
  heading_integral_ = std::clamp(heading_integral_, config_.bounds.min[1], config_.bounds.max[1]);
  surge_integral_ = std::clamp(surge_integral_, config_.bounds.min[0], config_.bounds.max[0]);
  return absl::OkStatus();
}

void LosPidController::Reset(double t0, const Vector3d& pose) {
  observer_->Reset(t0, pose);
  gate_.Reset(t0, pose);
  started_ = true;
  t_ = t0;
  applied_.setZero();
  heading_integral_ = 0.0;
  surge_integral_ = 0.0;
  cross_track_integral_ = 0.0;
  guidance_ = Guidance{};
}

absl::Status LosPidController::Validate(const StepInput& in, const StepResult* out) const {
  if (out == nullptr) return absl::InvalidArgumentError("los_pid: null result");
  if (!std::isfinite(in.t)) return absl::InvalidArgumentError("los_pid: time not finite");
  if (started_ && !(in.t > t_)) return absl::InvalidArgumentError("los_pid: time not increasing");
  if (in.pose_valid && !in.pose.allFinite()) {
    return absl::InvalidArgumentError("los_pid: pose not finite");
  }
  if (in.preview != nullptr) {
    if (in.preview->empty()) return absl::InvalidArgumentError("los_pid: empty preview");
    for (const Vector3d& p : *in.preview) {
      if (!p.allFinite()) return absl::InvalidArgumentError("los_pid: preview not finite");
    }
    if (in.preview->size() < 2 && reference_ == nullptr) {
      return absl::InvalidArgumentError(
          "los_pid: without a reference object the preview needs >= 2 poses");
    }
  } else if (reference_ == nullptr) {
    return absl::InvalidArgumentError("los_pid: no reference and no preview");
  }
  if (!started_ && !in.pose_valid) {
    return absl::FailedPreconditionError("los_pid: the first step needs a pose");
  }
  return absl::OkStatus();
}

LosPidController::RefState LosPidController::ReferenceAt(const StepInput& in) const {
  const double ta = config_.sample_time_s;
  const double lead = config_.feedforward_lead_s;
  RefState ref{};
  if (in.preview == nullptr || in.preview->size() < 2) {
    // From the Reference object (also the speed and yaw rate of a 1-entry preview).
    const ReferenceSample s = reference_->Sample(in.t);
    ref.pose = s.pose;
    ref.speed = s.speed;
    ref.yaw_rate = s.yaw_rate;
    ref.ff_yaw_rate = reference_->Sample(in.t + lead).yaw_rate;
    ref.ff_yaw_accel = (reference_->Sample(in.t + lead + 0.5 * ta).yaw_rate -
                        reference_->Sample(in.t + lead - 0.5 * ta).yaw_rate) /
                       ta;
    if (in.preview == nullptr) return ref;
  } else {
    // preview[i] is at t + (i + 1) Ta: the difference i -> i+1 is the mean
    // rate at t + (i + 1.5) Ta, the second difference i..i+2 centres at
    // t + (i + 2) Ta.
    const std::vector<Vector3d>& pv = *in.preview;
    const int n = static_cast<int>(pv.size());
    auto rate = [&pv, ta](int i) { return WrapToPi(pv[i + 1][2] - pv[i][2]) / ta; };
    ref.speed = (pv[1].head<2>() - pv[0].head<2>()).norm() / ta;
    ref.yaw_rate = rate(0);
    const int i_rate = std::clamp(static_cast<int>(std::lround(lead / ta - 1.5)), 0, n - 2);
    ref.ff_yaw_rate = rate(i_rate);
    if (n >= 3) {
      const int i_acc = std::clamp(static_cast<int>(std::lround(lead / ta - 2.0)), 0, n - 3);
      ref.ff_yaw_accel = (rate(i_acc + 1) - rate(i_acc)) / ta;
    }
  }
  // The pose at t: back from preview[0] along the arc by one sample (chord
  // at the mid heading).
  const Vector3d& p0 = in.preview->front();
  const double psi_mid = p0[2] - 0.5 * ref.yaw_rate * ta;
  ref.pose << p0[0] - ta * ref.speed * std::cos(psi_mid),
      p0[1] - ta * ref.speed * std::sin(psi_mid), p0[2] - ref.yaw_rate * ta;
  return ref;
}

absl::Status LosPidController::Step(const StepInput& in, StepResult* out) {
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = Validate(in, out); !s.ok()) return s;

  // Rollback point: a step rejected below changes nothing.
  rollback_.clear();
  StateWriter w(&rollback_);
  SaveState(w);
  auto reject = [this](absl::Status s) {
    StateReader r(rollback_);
    (void)RestoreState(r);  // what this object wrote: cannot fail
    return s;
  };

  double dt = 0.0;  // time since the previous step; no integration at the start
  GateOutcome gate;
  if (!started_) {
    if (absl::Status s = PoseGate::CheckStartPose(in.pose, "los_pid: the first sample's pose");
        !s.ok()) {
      return s;
    }
    Reset(in.t, in.pose);
  } else {
    PoseMeasurement z;
    z.t = in.t;
    z.valid = in.pose_valid;
    z.pose = in.pose;
    if (absl::Status s = gate_.Observe(z, applied_, *observer_, &gate); !s.ok()) {
      return reject(s);
    }
    dt = in.t - t_;
  }
  const ObserverEstimate& est = observer_->estimate();
  if (!est.state.allFinite() || (est.has_current && !est.current.allFinite())) {
    return reject(absl::InvalidArgumentError(
        "los_pid: measured pose rejected: the observer's estimate would not be finite"));
  }
  const Vector6d& x = est.state;
  const RefState ref = ReferenceAt(in);
  const ShipParams& sp = config_.ship;

  // Path-frame errors at the reference point.
  const double cr = std::cos(ref.pose[2]), sr = std::sin(ref.pose[2]);
  const double dx = x[kX] - ref.pose[0], dy = x[kY] - ref.pose[1];
  const double along = cr * dx + sr * dy;
  const double cross = -sr * dx + cr * dy;

  // Steady turn of the nominal model at the reference speed and yaw rate:
  // its sway and drift angle now, and its sway at the feed-forward time.
  const double v_ss = -sp.m11 * ref.speed * ref.yaw_rate / sp.d22;
  const double beta_ss = std::atan2(v_ss, std::max(ref.speed, 1e-6));
  const double v_ff = -sp.m11 * ref.speed * ref.ff_yaw_rate / sp.d22;

  // LOS guidance (integral LOS when cross_track_integral_gain > 0: the
  // integral obeys y' = L e / ((e + sigma y)^2 + L^2), which cannot wind up).
  const double la = config_.lookahead_m;
  const double sigma = config_.cross_track_integral_gain;
  if (sigma > 0) {
    const double e_eff = cross + sigma * cross_track_integral_;
    cross_track_integral_ += dt * la * cross / (e_eff * e_eff + la * la);
  }
  const double chi_d = ref.pose[2] - std::atan((cross + sigma * cross_track_integral_) / la);
  // Course chi_d over ground at the desired ground speed u_g: with an
  // estimated current, crab into its cross component and make up for its
  // along component (the estimated nu is then relative to the water).
  const double correction = std::clamp(config_.along_track_gain * along,
                                       -config_.max_speed_correction, config_.max_speed_correction);
  const double u_g = ref.speed - correction;
  double crab = 0.0, u_d = u_g;
  if (config_.compensate_current && est.has_current) {
    const double cc = std::cos(chi_d), sc = std::sin(chi_d);
    const double vc_along = cc * est.current[0] + sc * est.current[1];
    const double vc_cross = -sc * est.current[0] + cc * est.current[1];
    const double w_along = std::max(u_g - vc_along, kMinWaterSpeed);
    crab = std::atan2(-vc_cross, w_along);
    u_d = std::hypot(w_along, vc_cross);
  }
  const double psi_d = chi_d - beta_ss + crab;
  const double e_psi = WrapToPi(psi_d - x[kPsi]);
  const double ff_r =
      sp.d33 * ref.ff_yaw_rate + sp.m33 * ref.ff_yaw_accel - (sp.m11 - sp.m22) * ref.speed * v_ff;
  const double base_r =
      ff_r + config_.heading_kp * e_psi + config_.heading_kd * (ref.ff_yaw_rate - x[kR]);
  const double tau_r = ChannelOutput(base_r, config_.heading_ki * e_psi * dt, config_.bounds.min[1],
                                     config_.bounds.max[1], &heading_integral_);

  // Surge-speed loop.
  const double e_u = u_d - x[kU];
  const double ff_u = sp.d11 * u_d - sp.m22 * v_ff * ref.ff_yaw_rate;
  const double tau_u =
      ChannelOutput(ff_u + config_.surge_kp * e_u, config_.surge_ki * e_u * dt,
                    config_.bounds.min[0], config_.bounds.max[0], &surge_integral_);

  // Last line of defence: an OK step never returns a non-finite control.
  if (!std::isfinite(tau_u) || !std::isfinite(tau_r) || !std::isfinite(cross_track_integral_) ||
      !std::isfinite(heading_integral_) || !std::isfinite(surge_integral_) ||
      !std::isfinite(along) || !std::isfinite(cross) || !std::isfinite(psi_d) ||
      !std::isfinite(u_d)) {
    return reject(absl::InvalidArgumentError("los_pid: the control would not be finite"));
  }
  applied_ << tau_u, tau_r;
  t_ = in.t;
  guidance_ =
      Guidance{along, cross, psi_d, u_d, heading_integral_, surge_integral_, cross_track_integral_};

  out->applied = applied_;
  out->mpc_control = applied_;
  out->d_hat.setZero();
  out->nu_hat = x.tail<3>();
  out->eta_hat = x.head<3>();
  out->current_hat = est.has_current ? est.current : Vector2d::Zero();
  out->reference = ref.pose;
  out->predicted.clear();
  out->solver_status = QpStatus::kNotRun;
  out->solver_iterations = 0;
  out->fallback = false;
  out->pose_rejected = gate.pose_rejected;
  out->estimates_reset = gate.estimates_reset;
  out->compute_time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
  return absl::OkStatus();
}

namespace {
// The positional layout of the controller's own state (state_codec.h), in
// the order RestoreState reads; the observer's and the gate's follow.
void PutOwn(StateWriter& w, const LosPidState& s) {
  w.Put(s.started);
  w.Put(s.t);
  w.Put(s.applied);
  w.Put(s.heading_integral);
  w.Put(s.surge_integral);
  w.Put(s.cross_track_integral);
  w.Put(s.along_track_error);
  w.Put(s.cross_track_error);
  w.Put(s.desired_heading);
  w.Put(s.desired_speed);
}
}  // namespace

ControllerState LosPidController::GetState() const {
  LosPidState s;
  s.started = started_;
  s.t = t_;
  s.applied = applied_;
  s.heading_integral = heading_integral_;
  s.surge_integral = surge_integral_;
  s.cross_track_integral = cross_track_integral_;
  s.along_track_error = guidance_.along_track_error;
  s.cross_track_error = guidance_.cross_track_error;
  s.desired_heading = guidance_.desired_heading;
  s.desired_speed = guidance_.desired_speed;
  s.observer = observer_->GetState();
  s.gate = gate_.GetState();
  return s;
}

absl::Status LosPidController::SetState(const ControllerState& state) {
  const LosPidState* s = std::get_if<LosPidState>(&state);
  if (s == nullptr) {
    return absl::InvalidArgumentError("los_pid: the snapshot holds another controller's state");
  }
  // The parts first (each validates its own), then the whole through
  // RestoreState, which checks them against each other; on any failure the
  // observer goes back to what it was.
  std::vector<double> observer_before;
  StateWriter wb(&observer_before);
  observer_->SaveState(wb);
  PoseGate gate = gate_;
  if (absl::Status st = gate.SetState(s->gate); !st.ok()) return st;
  if (absl::Status st = observer_->SetState(s->observer); !st.ok()) return st;
  std::vector<double> v;
  StateWriter w(&v);
  PutOwn(w, *s);
  observer_->SaveState(w);
  gate.SaveState(w);
  StateReader r(v);
  absl::Status st = RestoreState(r);
  if (st.ok()) st = r.Finish();
  if (!st.ok()) {
    StateReader back(observer_before);
    (void)observer_->RestoreState(back);
    return st;
  }
  return absl::OkStatus();
}

void LosPidController::SaveState(StateWriter& w) const {
  w.Put(started_);
  w.Put(t_);
  w.Put(applied_);
  w.Put(heading_integral_);
  w.Put(surge_integral_);
  w.Put(cross_track_integral_);
  w.Put(guidance_.along_track_error);
  w.Put(guidance_.cross_track_error);
  w.Put(guidance_.desired_heading);
  w.Put(guidance_.desired_speed);
  observer_->SaveState(w);
  gate_.SaveState(w);  // last: a snapshot from before the gate gets its state appended
}

absl::Status LosPidController::RestoreState(StateReader& r) {
  // Read and check everything before changing anything.
  bool started = false;
  double t = 0.0, heading_integral = 0.0, surge_integral = 0.0, cross_track_integral = 0.0;
  Vector2d applied;
  Guidance g;
  r.Get(&started);
  r.Get(&t);
  r.Get(&applied);
  r.Get(&heading_integral);
  r.Get(&surge_integral);
  r.Get(&cross_track_integral);
  r.Get(&g.along_track_error);
  r.Get(&g.cross_track_error);
  r.Get(&g.desired_heading);
  r.Get(&g.desired_speed);
  if (!r.ok()) return r.Finish();
  if (!std::isfinite(t) || !applied.allFinite() || !std::isfinite(heading_integral) ||
      !std::isfinite(surge_integral) || !std::isfinite(cross_track_integral) ||
      !std::isfinite(g.along_track_error) || !std::isfinite(g.cross_track_error) ||
      !std::isfinite(g.desired_heading) || !std::isfinite(g.desired_speed)) {
    return absl::InvalidArgumentError("los_pid: restored state is not finite");
  }
  // Step and SetConfig keep each integral within its channel's bounds.
  if (heading_integral < config_.bounds.min[1] || heading_integral > config_.bounds.max[1] ||
      surge_integral < config_.bounds.min[0] || surge_integral > config_.bounds.max[0]) {
    return absl::InvalidArgumentError("los_pid: restored integrals are outside the bounds");
  }
  // The observer last; it leaves itself unchanged on error.
  std::vector<double> observer_before;
  StateWriter w(&observer_before);
  observer_->SaveState(w);
  if (absl::Status s = observer_->RestoreState(r); !s.ok()) return s;
  PoseGate gate = gate_;
  if (absl::Status s = gate.RestoreState(r); !s.ok()) {
    StateReader back(observer_before);
    (void)observer_->RestoreState(back);
    return s;
  }
  if (started) {
    // Each step updates (or resets) the observer at its own time.
    const std::optional<double> t_obs = observer_->time();
    if (t_obs.has_value() && *t_obs != t) {
      StateReader back(observer_before);
      (void)observer_->RestoreState(back);
      return absl::InvalidArgumentError(absl::StrCat("los_pid: restored observer time ", *t_obs,
                                                     " s differs from the last step's ", t, " s"));
    }
  }
  started_ = started;
  t_ = t;
  applied_ = applied;
  heading_integral_ = heading_integral;
  surge_integral_ = surge_integral;
  cross_track_integral_ = cross_track_integral;
  gate_ = gate;
  guidance_ = g;
  guidance_.heading_integral = heading_integral_;
  guidance_.surge_integral = surge_integral_;
  guidance_.cross_track_integral = cross_track_integral_;
  return absl::OkStatus();
}

}  // namespace shipctl::control
