#include "control/mpc_controller.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <variant>
#include <vector>

#include "absl/strings/str_cat.h"
#include "control/angles.h"
#include "control/ship_model.h"

namespace shipctl::control {
namespace {

bool AllFinite(const Vector3d& v) { return v.allFinite(); }

}  // namespace

absl::Status MpcTuning::Validate() const {
  if (!q.allFinite() || (q.array() < 0).any() || q.maxCoeff() <= 0 || q.maxCoeff() > 1e8) {
    return absl::InvalidArgumentError(
        "output weights Q must be finite, >= 0, not all zero, <= 1e8");
  }
  if (!r.allFinite() || (r.array() <= 0).any()) {
    return absl::InvalidArgumentError("input weights R must be finite and > 0");
  }
  if (!std::isfinite(terminal_weight) || terminal_weight < 0 || terminal_weight > 1e6) {
    return absl::InvalidArgumentError("terminal weight must be in [0, 1e6]");
  }
  if (!std::isfinite(reference_gain) || reference_gain < 0 || reference_gain >= 1) {
    return absl::InvalidArgumentError("reference gain K' must be in [0, 1)");
  }
  if (!rate_max.allFinite() || (rate_max.array() < 0).any()) {
    return absl::InvalidArgumentError("rate bounds must be finite and >= 0 (0 = none)");
  }
  if (absl::Status st = bounds.Validate(); !st.ok()) return st;
  // The cap is on the weight per the square of the channel's own bound (R is
  // per kInputScale^2), so that a small boat's weights, large in those units,
  // pass as the paper ship's do.
  for (int i = 0; i < 2; ++i) {
    const double b = std::max(std::abs(bounds.min[i]), std::abs(bounds.max[i])) / kInputScale;
    if (!(r[i] * b * b <= kMaxInputWeightPerBound)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "input weight R (", i == 0 ? "surge" : "yaw", ") times (max |bound| / ", kInputScale,
          ")^2 must be <= ", kMaxInputWeightPerBound, ", got ", r[i] * b * b));
    }
  }
  return absl::OkStatus();
}

absl::Status MpcConfig::Validate() const {
  if (absl::Status s = prediction.Validate(); !s.ok()) return s;
  if (drift_angle_reference && prediction.mode != LinearizationMode::kLtv) {
    return absl::InvalidArgumentError("drift_angle_reference is for the LTV mode only");
  }
  if (absl::Status s = gate.Validate(); !s.ok()) return s;
  return tuning.Validate();
}

absl::StatusOr<std::unique_ptr<MpcController>> MpcController::Create(
    const MpcConfig& config, std::unique_ptr<StateObserver> observer,
    std::unique_ptr<DisturbanceEstimator> estimator, std::shared_ptr<const Reference> reference,
    std::unique_ptr<DelayCompensatedEstimator> delayed) {
  if (absl::Status s = config.Validate(); !s.ok()) return s;
  if (observer == nullptr) return absl::InvalidArgumentError("MPC needs an observer");
  return std::unique_ptr<MpcController>(new MpcController(
      config, std::move(observer), std::move(estimator), std::move(reference), std::move(delayed)));
}

namespace {

// The predictor's configuration: with the drift angle reference its third
// output is the course.
PredictionConfig PredictionWithCourse(const MpcConfig& config) {
  PredictionConfig p = config.prediction;
  p.course_output = config.drift_angle_reference;
  return p;
}

}  // namespace

MpcController::MpcController(const MpcConfig& config, std::unique_ptr<StateObserver> observer,
                             std::unique_ptr<DisturbanceEstimator> estimator,
                             std::shared_ptr<const Reference> reference,
                             std::unique_ptr<DelayCompensatedEstimator> delayed)
    : config_(config),
      observer_(std::move(observer)),
      estimator_(std::move(estimator)),
      delayed_(std::move(delayed)),
      reference_(std::move(reference)),
      predictor_(PredictionWithCourse(config)),
      qp_solver_(config.qp),
      ga_solver_(config.ga),
      gate_(config.gate) {
  // Each QP is solved from scratch, not hot-started from the previous step's working set: the
  // solution is then a function of the problem alone, so a session restored from a snapshot
  // (which holds no working set) continues bit for bit like the uninterrupted one. With a hot
  // start, a nearly singular QP (the step fuzzer found one after an UpdateSession) reached
  // different later moves of u_plan from the two starting points.
  qp_solver_.set_warm_start(false);
  const int n = config_.prediction.horizon, nc = config_.prediction.control_horizon;
  u_plan_.assign(n, Vector2d::Zero());
  u_nominal_.assign(n, Vector2d::Zero());
  ref_.setZero(3 * n);
  ref_pose_.assign(n, Vector3d::Zero());
  qdiag_.setZero(3 * n);
  hs_.setZero(3 * n, 2 * nc);
  hq_.setZero(2 * nc, 3 * n);
  resid_.setZero(3 * n);
  y_pred_.setZero(3 * n);
  qp_.P.setZero(2 * nc, 2 * nc);
  qp_.q.setZero(2 * nc);
  qp_.lb.setZero(2 * nc);
  qp_.ub.setZero(2 * nc);
  qp_.A.resize(0, 2 * nc);
  qp_.lbA.resize(0);
  qp_.ubA.resize(0);
  // SetTuning cannot fail here: the config was validated.
  (void)SetTuning(config_.tuning);
  // The snapshot's size is fixed by the configuration: measure it once.
  SaveComponents();
  rollback_.reserve(rollback_.size() + 16);
}

void MpcController::SaveComponents() {
  rollback_.clear();
  StateWriter w(&rollback_);
  observer_->SaveState(w);
  if (estimator_) estimator_->SaveState(w);
  if (delayed_) delayed_->SaveState(w);
  gate_.SaveState(w);
}

void MpcController::RestoreComponents() {
  // Restoring what the same objects wrote cannot fail (an observer without
  // snapshot support reports Unimplemented and keeps its state).
  StateReader r(rollback_);
  (void)observer_->RestoreState(r);
  if (estimator_) (void)estimator_->RestoreState(r);
  if (delayed_) (void)delayed_->RestoreState(r);
  (void)gate_.RestoreState(r);
}

absl::Status MpcController::SetTuning(const MpcTuning& tuning) {
  if (absl::Status s = tuning.Validate(); !s.ok()) return s;
  config_.tuning = tuning;
  const int n = config_.prediction.horizon, nc = config_.prediction.control_horizon;
  for (int i = 0; i < n; ++i) {
    const double w = (i == n - 1) ? tuning.terminal_weight : 1.0;
    qdiag_.segment<3>(3 * i) = w * tuning.q;
  }
  const bool rate = (tuning.rate_max.array() > 0).any();
  const int m = rate ? 2 * nc : 0;
  if (qp_.A.rows() != m) {
    qp_.A.setZero(m, 2 * nc);
    qp_.lbA.setZero(m);
    qp_.ubA.setZero(m);
    if (rate) {
      // Rows D w: du_0 = w_0 (- u_{k-1}, moved into the bounds), du_i = w_i - w_{i-1}.
      for (int i = 0; i < 2 * nc; ++i) {
        qp_.A(i, i) = 1.0;
        if (i >= 2) qp_.A(i, i - 2) = -1.0;
      }
    }
  }
  return absl::OkStatus();
}

absl::Status MpcController::ValidateInput(const StepInput& in) const {
  if (!std::isfinite(in.t)) return absl::InvalidArgumentError("step time is not finite");
  if (initialized_ && !(in.t > t_prev_)) {
    return absl::InvalidArgumentError(
        absl::StrCat("time going backwards: t = ", in.t, " s after ", t_prev_, " s"));
  }
  if (in.pose_valid && !AllFinite(in.pose)) {
    return absl::InvalidArgumentError("measured pose is not finite");
  }
  if (in.preview != nullptr) {
    const int n = config_.prediction.horizon;
    if (static_cast<int>(in.preview->size()) != n) {
      return absl::InvalidArgumentError(
          absl::StrCat("reference preview must hold N = ", n, " poses, got ", in.preview->size()));
    }
    for (const Vector3d& p : *in.preview) {
      if (!AllFinite(p)) return absl::InvalidArgumentError("reference preview is not finite");
    }
  } else if (reference_ == nullptr) {
    return absl::InvalidArgumentError(
        "no reference: the session has no path and the step no preview");
  }
  if (!initialized_ && !in.pose_valid) {
    return absl::FailedPreconditionError("the first sample of a session must carry a pose");
  }
  if (!initialized_) return PoseGate::CheckStartPose(in.pose, "the first sample's pose");
  return absl::OkStatus();
}

void MpcController::BuildQp(const Vector2d& d_comp) {
  const int nc = config_.prediction.control_horizon;
  const MpcTuning& t = config_.tuning;
  const double s = kInputScale;
  hs_.noalias() = predictor_.H() * s;
  resid_.noalias() = predictor_.b() - ref_;
  hq_.noalias() = hs_.transpose() * qdiag_.asDiagonal();
  qp_.P.noalias() = 2.0 * hq_ * hs_;
  qp_.q.noalias() = 2.0 * hq_ * resid_;
  // + sum du' R du: block tridiagonal D'RD, and the u_{k-1} term of du_0.
  const Vector2d up = u_prev_ / s;
  for (int i = 0; i < nc; ++i) {
    const double diag = (i < nc - 1) ? 2.0 : 1.0;
    for (int c = 0; c < 2; ++c) {
      qp_.P(2 * i + c, 2 * i + c) += 2.0 * diag * t.r[c];
      if (i + 1 < nc) {
        qp_.P(2 * i + c, 2 * (i + 1) + c) -= 2.0 * t.r[c];
        qp_.P(2 * (i + 1) + c, 2 * i + c) -= 2.0 * t.r[c];
      }
    }
  }
  qp_.q.head<2>() -= 2.0 * t.r.cwiseProduct(up);
  // Applied input u - d_comp within the bounds over the whole horizon.
  const Vector2d lb = (t.bounds.min + d_comp) / s, ub = (t.bounds.max + d_comp) / s;
  for (int i = 0; i < nc; ++i) {
    qp_.lb.segment<2>(2 * i) = lb;
    qp_.ub.segment<2>(2 * i) = ub;
  }
  if (qp_.A.rows() > 0) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    for (int i = 0; i < nc; ++i) {
      for (int c = 0; c < 2; ++c) {
        const double dmax = t.rate_max[c] > 0 ? t.rate_max[c] / s : kInf;
        const double base = (i == 0) ? up[c] : 0.0;
        qp_.lbA[2 * i + c] = base - dmax;
        qp_.ubA[2 * i + c] = base + dmax;
      }
    }
  }
}

absl::Status MpcController::Step(const StepInput& in, StepResult* out) {
  const auto start = std::chrono::steady_clock::now();
  if (absl::Status s = ValidateInput(in); !s.ok()) return s;
  const int n = config_.prediction.horizon, nc = config_.prediction.control_horizon;
  const double ta = config_.prediction.sample_time_s;
  // Both paper modes keep the paper's step order: eq. 15's estimate of the
  // last cycle compensates, and no nominal plan is linearised along.
  const bool paper = config_.prediction.mode != LinearizationMode::kLtv;

  // Step 3: observe. From here until the estimates are known to be usable a
  // failure restores the components' state (a rejected step changes nothing).
  PoseMeasurement z{in.t, in.pose_valid, in.pose};
  const bool first = !initialized_;
  SaveComponents();
  auto reject = [this](absl::Status s) {
    RestoreComponents();
    return s;
  };
  GateOutcome gate{};
  if (first) {
    observer_->Reset(in.t, in.pose);
    gate_.Reset(in.t, in.pose);
  } else if (absl::Status s = gate_.Observe(z, applied_prev_, *observer_, &gate); !s.ok()) {
    return reject(s);
  }
  // The estimators start again with the observer (a reset observer's
  // velocity has no history to difference against).
  const bool restart = first || gate.estimates_reset;
  if (restart && estimator_) estimator_->Reset();
  if (restart && delayed_) delayed_->Reset();
  const ObserverEstimate& est = observer_->estimate();
  Vector6d x_hat = est.state;
  const Vector3d nu_observed = x_hat.tail<3>();
  if (!x_hat.allFinite() || !est.disturbance.allFinite() || !est.current.allFinite()) {
    return reject(absl::InvalidArgumentError(
        "measured pose rejected: the observer's estimate would not be finite"));
  }

  // Step 4: the disturbance estimate d_hat_k.
  // An estimator failure that the input cannot explain (a span the model
  // integrates was checked by the session; a non-finite fit after an
  // extreme sample) restarts the estimator instead of refusing this and
  // every later step.
  Vector2d d_hat = Vector2d::Zero();
  const bool used_pose = in.pose_valid && !gate.pose_rejected;
  bool estimator_restarted = false;
  const bool span_ok = first || in.t - t_prev_ <= kMaxIntegrationSpanS;
  if (!span_ok && !est.has_disturbance && (delayed_ != nullptr || estimator_ != nullptr)) {
    return reject(absl::InvalidArgumentError(absl::StrCat(
        "estimator: dt ", in.t - t_prev_, " s is above ", kMaxIntegrationSpanS, " s")));
  }
  if (est.has_disturbance) {
    d_hat = est.disturbance;
  } else if (delayed_ != nullptr && !restart) {
    absl::StatusOr<Vector2d> d =
        delayed_->Update(nu_observed, used_pose, applied_prev_, in.t - t_prev_);
    if (d.ok() && delayed_->velocity().allFinite()) {
      d_hat = *d;
      x_hat.tail<3>() = delayed_->velocity();
    } else {
      delayed_->Reset();
      estimator_restarted = true;
    }
  } else if (estimator_ != nullptr && !restart) {
    absl::StatusOr<Vector2d> d =
        estimator_->Update(nu_prev_, nu_observed, applied_prev_, in.t - t_prev_);
    if (d.ok()) {
      d_hat = *d;
    } else {
      estimator_->Reset();
      estimator_restarted = true;
    }
  }
  if (!d_hat.allFinite() || !x_hat.allFinite()) {
    return reject(absl::InvalidArgumentError(
        "measured pose rejected: the disturbance or velocity estimate would not be finite"));
  }
  for (int c = 0; c < 2; ++c) {
    const double limit = kDisturbanceEnvelope * std::max(std::abs(config_.tuning.bounds.min[c]),
                                                         std::abs(config_.tuning.bounds.max[c]));
    d_hat[c] = std::clamp(d_hat[c], -limit, limit);
  }
  const Vector3d nu_hat = x_hat.tail<3>();
  const Vector2d current = est.has_current ? est.current : Vector2d::Zero();

  // Reference over the horizon, heading aligned with the continuous estimate.
  ReferenceSample now;
  if (reference_ != nullptr) {
    now = reference_->Sample(in.t);
  } else {
    now.pose = (*in.preview)[0];  // best available: the next reference pose
  }
  // With the course in the objective, the tangent is unwrapped near the
  // estimated course, so that the course error never takes the long way.
  const double beta_hat =
      config_.drift_angle_reference
          ? CourseMinusHeading(nu_hat, x_hat[kPsi], current,
                               config_.prediction.course_fade_speed_mps)
          : 0.0;
  const double psi_shift = UnwrapNear(now.pose[2], x_hat[kPsi] + beta_hat) - now.pose[2];
  const Vector3d y_hat = x_hat.head<3>();
  Vector3d ref_now = now.pose;
  ref_now[2] += psi_shift;
  const Vector3d shaping = config_.tuning.reference_gain * error_prev_;
  for (int i = 0; i < n; ++i) {
    ReferenceSample rs;
    if (in.preview != nullptr) {
      rs.pose = (*in.preview)[i];
      rs.pose[2] = UnwrapNear(rs.pose[2], i == 0 ? ref_now[2] : ref_pose_[i - 1][2]);
    } else {
      rs = reference_->Sample(in.t + (i + 1) * ta);
      rs.pose[2] += psi_shift;
    }
    ref_pose_[i] = rs.pose;
  }
  for (int i = 0; i < n; ++i) {
    // With the drift angle reference the third output is the course (the
    // predictor's course_output), and the path's tangent is its reference.
    ref_.segment<3>(3 * i) = ref_pose_[i] - shaping;  // section 3.5: r = eta_ref - K' e_k
  }

  // Compensation (step 7) and what the prediction assumes the plant sees.
  Vector2d d_comp = Vector2d::Zero(), d_model = Vector2d::Zero();
  if (config_.compensate) {
    d_comp = paper ? d_hat_prev_ : d_hat;
  } else {
    d_model = d_hat;
  }

  // Nominal inputs for the LTV linearisation: the previous plan shifted one step.
  if (!paper) {
    if (first) {
      for (int i = 0; i < n; ++i) {
        Vector2d ff = Vector2d::Zero();
        if (reference_ != nullptr) {
          const ReferenceSample rs = reference_->Sample(in.t + i * ta);
          ff << config_.prediction.ship.d11 * rs.speed, config_.prediction.ship.d33 * rs.yaw_rate;
        }
        u_nominal_[i] = config_.tuning.bounds.Clip(ff);
      }
    } else {
      for (int i = 0; i < n; ++i) u_nominal_[i] = u_plan_[std::min(i + 1, n - 1)];
    }
  }
  predictor_.Build(x_hat, u_nominal_, d_model, current);

  // Step 5: the QP of eq. 18.
  BuildQp(d_comp);
  const QpSolution* sol = nullptr;
  absl::Status solved;
  if (config_.solver == SolverKind::kGa) {
    solved = ga_solver_.Solve(qp_);
    sol = &ga_solver_.solution();
  } else {
    solved = qp_solver_.Solve(qp_);
    sol = &qp_solver_.solution();
  }
  // A non-finite solution is a failed solve (fallback), not a reason to
  // refuse the step.
  const bool ok = solved.ok() && sol->status == QpStatus::kOptimal && sol->x.allFinite();

  // Step 6: u_k.
  Vector2d u = u_prev_;
  if (ok) u = sol->x.head<2>() * kInputScale;
  // Step 7: the applied input, within the actuator bounds.
  const Vector2d applied = config_.tuning.bounds.Clip(u - d_comp);
  // Last line of defence (Clip passes NaN through): an OK step never returns
  // a non-finite control. Nothing is committed yet.
  // The tracking error is state too (reference shaping): a snapshot must
  // always restore.
  // Against the output the controller tracks: with the drift angle reference
  // the course over ground (heading + the estimated drift and crab angle), so
  // that the shaping of section 3.5 does not add a standing error of beta in a
  // turn; the reply's reference stays the path's pose.
  Vector3d tracked_now = ref_now;
  tracked_now[2] -= beta_hat;
  const Vector3d error = tracked_now - y_hat;
  if (!u.allFinite() || !applied.allFinite() || !error.allFinite()) {
    return reject(absl::InvalidArgumentError("step rejected: the control would not be finite"));
  }
  if (ok) {
    for (int i = 0; i < n; ++i)
      u_plan_[i] = sol->x.segment<2>(2 * std::min(i, nc - 1)) * kInputScale;
  } else {
    for (int i = 0; i < n; ++i) u_plan_[i] = u_nominal_[i];
  }

  out->applied = applied;
  out->mpc_control = u;
  out->d_hat = d_hat;
  out->nu_hat = nu_hat;
  out->eta_hat = y_hat;
  out->current_hat = current;
  out->reference = ref_now;
  out->solver_status = solved.ok() ? sol->status : QpStatus::kNotRun;
  out->solver_iterations = sol->iterations;
  out->fallback = !ok;
  out->pose_rejected = gate.pose_rejected;
  out->estimates_reset = gate.estimates_reset || estimator_restarted;
  if (in.want_prediction) {
    y_pred_ = predictor_.b();
    if (ok) y_pred_.noalias() += hs_ * sol->x;
    if (config_.drift_angle_reference) {
      // The reply predicts poses: the heading, not the course the objective weighs.
      for (int i = 0; i < n; ++i) {
        y_pred_[3 * i + 2] = predictor_.heading_offsets()[i];
        if (ok) y_pred_[3 * i + 2] += kInputScale * predictor_.heading_rows().row(i).dot(sol->x);
      }
    }
    out->predicted.resize(n);
    for (int i = 0; i < n; ++i) out->predicted[i] = y_pred_.segment<3>(3 * i);
  } else {
    out->predicted.clear();
  }

  // Commit the state of this cycle.
  initialized_ = true;
  t_prev_ = in.t;
  u_prev_ = u;
  applied_prev_ = applied;
  d_hat_prev_ = d_hat;
  nu_prev_ = nu_observed;
  error_prev_ = error;
  out->compute_time_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count();
  return absl::OkStatus();
}

namespace {
// The positional layout of the MPC's own state (state_codec.h), in the
// order RestoreState reads; the components' follow.
void PutOwn(StateWriter& w, const MpcState& s) {
  w.Put(s.initialized);
  w.Put(s.t_prev);
  w.Put(s.u_prev);
  w.Put(s.applied_prev);
  w.Put(s.d_hat_prev);
  w.Put(s.nu_prev);
  w.Put(s.error_prev);
  for (const Vector2d& u : s.plan) w.Put(u);
}
}  // namespace

ControllerState MpcController::GetState() const {
  MpcState s;
  s.initialized = initialized_;
  s.t_prev = t_prev_;
  s.u_prev = u_prev_;
  s.applied_prev = applied_prev_;
  s.d_hat_prev = d_hat_prev_;
  s.nu_prev = nu_prev_;
  s.error_prev = error_prev_;
  s.plan = u_plan_;
  s.observer = observer_->GetState();
  if (estimator_) s.estimator = estimator_->GetState();
  if (delayed_) s.delay_compensated = delayed_->GetState();
  s.gate = gate_.GetState();
  return s;
}

absl::Status MpcController::SetState(const ControllerState& state) {
  const MpcState* s = std::get_if<MpcState>(&state);
  if (s == nullptr) {
    return absl::InvalidArgumentError("MPC: the snapshot holds another controller's state");
  }
  if (s->plan.size() != u_plan_.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("MPC: plan has ", s->plan.size(), " inputs, the horizon is ", u_plan_.size()));
  }
  if (s->estimator.has_value() != (estimator_ != nullptr)) {
    return absl::InvalidArgumentError(
        estimator_ ? "MPC: the snapshot has no disturbance estimator state"
                   : "MPC: the snapshot has a disturbance estimator state, the configuration none");
  }
  if (s->delay_compensated.has_value() != (delayed_ != nullptr)) {
    return absl::InvalidArgumentError(
        delayed_ ? "MPC: the snapshot has no delay-compensated estimator state"
                 : "MPC: the snapshot has a delay-compensated estimator state, the "
                   "configuration none");
  }
  // The components first (each validates its own part), then the whole
  // through RestoreState, which checks the parts against each other; on any
  // failure the components go back to what they were.
  SaveComponents();
  const std::vector<double> before = rollback_;
  auto undo = [&](absl::Status st) {
    rollback_ = before;
    RestoreComponents();
    return st;
  };
  absl::Status st = observer_->SetState(s->observer);
  if (st.ok() && estimator_) st = estimator_->SetState(*s->estimator);
  if (st.ok() && delayed_) st = delayed_->SetState(*s->delay_compensated);
  if (st.ok()) st = gate_.SetState(s->gate);
  if (!st.ok()) return undo(st);
  std::vector<double> v;
  StateWriter w(&v);
  PutOwn(w, *s);
  SaveComponents();
  v.insert(v.end(), rollback_.begin(), rollback_.end());
  StateReader r(v);
  st = RestoreState(r);
  if (st.ok()) st = r.Finish();
  if (!st.ok()) return undo(st);
  return absl::OkStatus();
}

void MpcController::SaveState(StateWriter& w) const {
  w.Put(initialized_);
  w.Put(t_prev_);
  w.Put(u_prev_);
  w.Put(applied_prev_);
  w.Put(d_hat_prev_);
  w.Put(nu_prev_);
  w.Put(error_prev_);
  for (const Vector2d& u : u_plan_) w.Put(u);
  observer_->SaveState(w);
  if (estimator_) estimator_->SaveState(w);
  if (delayed_) delayed_->SaveState(w);
  gate_.SaveState(w);  // last: a snapshot from before the gate gets its state appended
}

absl::Status MpcController::RestoreState(StateReader& r) {
  // Read and check everything before changing anything.
  bool initialized = false;
  double t_prev = 0.0;
  Vector2d u_prev, applied_prev, d_hat_prev;
  Vector3d nu_prev, error_prev;
  r.Get(&initialized);
  r.Get(&t_prev);
  r.Get(&u_prev);
  r.Get(&applied_prev);
  r.Get(&d_hat_prev);
  r.Get(&nu_prev);
  r.Get(&error_prev);
  std::vector<Vector2d> plan(u_plan_.size());
  for (Vector2d& u : plan) r.Get(&u);
  if (!r.ok()) return r.Finish();
  bool finite = std::isfinite(t_prev) && u_prev.allFinite() && applied_prev.allFinite() &&
                d_hat_prev.allFinite() && nu_prev.allFinite() && error_prev.allFinite();
  for (const Vector2d& u : plan) finite = finite && u.allFinite();
  if (!finite) return absl::InvalidArgumentError("MPC: restored state is not finite");
  // u_prev (the MPC output) may lie outside the bounds by the compensation
  // (applied = u - d_hat), and a session update may have moved the bounds
  // since the applied input was clipped: neither is checked against them.
  // A finite but absurd value cannot escape: the applied input is clipped
  // and a non-finite control is rejected (Step).

  // The components: on any failure put back those already restored.
  SaveComponents();
  absl::Status s = observer_->RestoreState(r);
  if (s.ok() && estimator_) s = estimator_->RestoreState(r);
  if (s.ok() && delayed_) s = delayed_->RestoreState(r);
  if (s.ok()) s = gate_.RestoreState(r);
  if (s.ok() && initialized) {
    // Each step updates (or resets) the observer at its own time.
    const std::optional<double> t_obs = observer_->time();
    if (t_obs.has_value() && *t_obs != t_prev) {
      s = absl::InvalidArgumentError(absl::StrCat("MPC: restored observer time ", *t_obs,
                                                  " s differs from the last step's ", t_prev,
                                                  " s"));
    }
  }
  if (s.ok() && !r.ok()) s = r.Finish();
  if (!s.ok()) {
    RestoreComponents();
    return s;
  }
  initialized_ = initialized;
  t_prev_ = t_prev;
  u_prev_ = u_prev;
  applied_prev_ = applied_prev;
  d_hat_prev_ = d_hat_prev;
  nu_prev_ = nu_prev;
  error_prev_ = error_prev;
  u_plan_ = std::move(plan);
  // The QP's working set is not restored: the QP is strictly convex, so the
  // solution is the same; only the iteration count of the next step differs.
  return absl::OkStatus();
}

}  // namespace shipctl::control
