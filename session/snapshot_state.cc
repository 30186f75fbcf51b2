#include "session/snapshot_state.h"

#include <cmath>
#include <string>
#include <utility>
#include <variant>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace shipctl {
namespace {

using control::ControllerState;
using control::ObserverState;
using RepeatedDouble = google::protobuf::RepeatedField<double>;

template <typename Derived>
void Put(const Eigen::MatrixBase<Derived>& m, RepeatedDouble* out) {
  out->Reserve(static_cast<int>(m.size()));
  for (Eigen::Index j = 0; j < m.cols(); ++j) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) out->Add(m(i, j));
  }
}

// Reads the fields of one message; the first problem wins and names the
// field by its path from the snapshot's `state`.
class Reader {
 public:
  explicit Reader(std::string path) : path_(std::move(path)) {}
  Reader Sub(absl::string_view name) const { return Reader(absl::StrCat(path_, ".", name)); }
  void Scalar(absl::string_view name, bool has, double v, double* out) {
    if (!status_.ok()) return;
    if (!has) return Missing(name);
    if (!std::isfinite(v)) {
      status_ = absl::InvalidArgumentError(absl::StrCat(path_, ".", name, " is not finite"));
      return;
    }
    *out = v;
  }
  template <typename Derived>
  void Vector(absl::string_view name, const RepeatedDouble& in, Eigen::MatrixBase<Derived>* m) {
    if (!status_.ok()) return;
    if (in.size() != m->size()) {
      status_ = absl::InvalidArgumentError(
          absl::StrCat(path_, ".", name, ": ", in.size(), " values, expected ", m->size()));
      return;
    }
    int k = 0;
    for (Eigen::Index j = 0; j < m->cols(); ++j) {
      for (Eigen::Index i = 0; i < m->rows(); ++i) {
        const double v = in.Get(k++);
        if (!std::isfinite(v)) {
          status_ = absl::InvalidArgumentError(
              absl::StrCat(path_, ".", name, "[", k - 1, "] is not finite"));
          return;
        }
        m->derived()(i, j) = v;
      }
    }
  }
  void Flag(absl::string_view name, bool has, bool v, bool* out) {
    if (!status_.ok()) return;
    if (!has) return Missing(name);
    *out = v;
  }
  void Fail(absl::string_view name, absl::string_view problem) {
    if (status_.ok()) {
      status_ = absl::InvalidArgumentError(absl::StrCat(path_, ".", name, " ", problem));
    }
  }
  void Missing(absl::string_view name) {
    if (status_.ok()) {
      status_ = absl::InvalidArgumentError(absl::StrCat(path_, ".", name, " is missing"));
    }
  }
  const absl::Status& status() const { return status_; }

 private:
  std::string path_;
  absl::Status status_;
};

// The pose gate, observers and estimators.

v1::PoseGateState ToProto(const control::PoseGateState& s) {
  v1::PoseGateState p;
  p.set_phase(static_cast<uint32_t>(s.phase));
  p.set_t_fix_s(s.t_fix);
  Put(s.p_fix, p.mutable_p_fix());
  Put(s.velocity, p.mutable_velocity());
  p.set_t_settle_s(s.t_settle);
  p.set_has_rejected(s.has_rejected);
  p.set_t_rejected_s(s.t_rejected);
  Put(s.rejected_pose, p.mutable_rejected_pose());
  return p;
}

absl::Status FromProto(const v1::PoseGateState& p, Reader r, control::PoseGateState* s) {
  if (!p.has_phase()) {
    r.Missing("phase");
    return r.status();
  }
  if (p.phase() > 2) {
    r.Fail("phase", absl::StrCat(p.phase(), " is not 0, 1 or 2"));
    return r.status();
  }
  s->phase = static_cast<int>(p.phase());
  r.Scalar("t_fix_s", p.has_t_fix_s(), p.t_fix_s(), &s->t_fix);
  r.Vector("p_fix", p.p_fix(), &s->p_fix);
  r.Vector("velocity", p.velocity(), &s->velocity);
  r.Scalar("t_settle_s", p.has_t_settle_s(), p.t_settle_s(), &s->t_settle);
  r.Flag("has_rejected", p.has_has_rejected(), p.has_rejected(), &s->has_rejected);
  r.Scalar("t_rejected_s", p.has_t_rejected_s(), p.t_rejected_s(), &s->t_rejected);
  r.Vector("rejected_pose", p.rejected_pose(), &s->rejected_pose);
  return r.status();
}

v1::ObserverState ToProto(const ObserverState& state) {
  v1::ObserverState p;
  if (const auto* d = std::get_if<control::DirectObserverState>(&state)) {
    v1::DirectObserverState* o = p.mutable_direct();
    o->set_initialized(d->initialized);
    o->set_t_s(d->t);
    o->set_t_measured_s(d->t_measured);
    Put(d->last_measured, o->mutable_last_measured());
    Put(d->eta_dot, o->mutable_eta_dot());
    Put(d->estimate, o->mutable_estimate());
  } else if (const auto* e = std::get_if<control::EkfState>(&state)) {
    v1::EkfState* o = p.mutable_ekf();
    o->set_initialized(e->initialized);
    o->set_t_s(e->t);
    Put(e->x, o->mutable_x());
    Put(e->p, o->mutable_p());
    Put(e->innovation, o->mutable_innovation());
    if (e->measurement_variance.has_value()) {
      Put(*e->measurement_variance, o->mutable_measurement_variance());
    }
  }
  return p;
}

absl::Status FromProto(const v1::ObserverState& p, Reader r, ObserverState* state) {
  switch (p.kind_case()) {
    case v1::ObserverState::kDirect: {
      const v1::DirectObserverState& o = p.direct();
      Reader d = r.Sub("direct");
      control::DirectObserverState s;
      d.Flag("initialized", o.has_initialized(), o.initialized(), &s.initialized);
      d.Scalar("t_s", o.has_t_s(), o.t_s(), &s.t);
      d.Scalar("t_measured_s", o.has_t_measured_s(), o.t_measured_s(), &s.t_measured);
      d.Vector("last_measured", o.last_measured(), &s.last_measured);
      d.Vector("eta_dot", o.eta_dot(), &s.eta_dot);
      d.Vector("estimate", o.estimate(), &s.estimate);
      *state = s;
      return d.status();
    }
    case v1::ObserverState::kEkf: {
      const v1::EkfState& o = p.ekf();
      Reader e = r.Sub("ekf");
      control::EkfState s;
      e.Flag("initialized", o.has_initialized(), o.initialized(), &s.initialized);
      e.Scalar("t_s", o.has_t_s(), o.t_s(), &s.t);
      e.Vector("x", o.x(), &s.x);
      e.Vector("p", o.p(), &s.p);
      e.Vector("innovation", o.innovation(), &s.innovation);
      if (!o.measurement_variance().empty()) {
        control::Vector3d r;
        e.Vector("measurement_variance", o.measurement_variance(), &r);
        s.measurement_variance = r;
      }
      *state = s;
      return e.status();
    }
    case v1::ObserverState::KIND_NOT_SET:
      break;
  }
  r.Missing("direct or ekf");
  return r.status();
}

v1::DisturbanceEstimatorState ToProto(const control::DisturbanceEstimatorState& s) {
  v1::DisturbanceEstimatorState p;
  Put(s.estimate, p.mutable_estimate());
  Put(s.raw, p.mutable_raw());
  Put(s.prediction, p.mutable_prediction());
  return p;
}

absl::Status FromProto(const v1::DisturbanceEstimatorState& p, Reader r,
                       control::DisturbanceEstimatorState* s) {
  r.Vector("estimate", p.estimate(), &s->estimate);
  r.Vector("raw", p.raw(), &s->raw);
  r.Vector("prediction", p.prediction(), &s->prediction);
  return r.status();
}

v1::DelayCompensatedEstimatorState ToProto(const control::DelayCompensatedEstimatorState& s) {
  v1::DelayCompensatedEstimatorState p;
  p.set_has_prev(s.has_prev);
  Put(s.nu_lagged_prev, p.mutable_nu_lagged_prev());
  Put(s.applied_prev, p.mutable_applied_prev());
  p.set_applied_prev_known(s.applied_prev_known);
  Put(s.d_hat, p.mutable_d_hat());
  Put(s.d_fit, p.mutable_d_fit());
  Put(s.slope, p.mutable_slope());
  p.set_has_fit(s.has_fit);
  Put(s.nu_now, p.mutable_nu_now());
  p.set_gap_s(s.gap);
  return p;
}

absl::Status FromProto(const v1::DelayCompensatedEstimatorState& p, Reader r,
                       control::DelayCompensatedEstimatorState* s) {
  r.Flag("has_prev", p.has_has_prev(), p.has_prev(), &s->has_prev);
  r.Vector("nu_lagged_prev", p.nu_lagged_prev(), &s->nu_lagged_prev);
  r.Vector("applied_prev", p.applied_prev(), &s->applied_prev);
  r.Flag("applied_prev_known", p.has_applied_prev_known(), p.applied_prev_known(),
         &s->applied_prev_known);
  r.Vector("d_hat", p.d_hat(), &s->d_hat);
  r.Vector("d_fit", p.d_fit(), &s->d_fit);
  r.Vector("slope", p.slope(), &s->slope);
  r.Flag("has_fit", p.has_has_fit(), p.has_fit(), &s->has_fit);
  r.Vector("nu_now", p.nu_now(), &s->nu_now);
  r.Scalar("gap_s", p.has_gap_s(), p.gap_s(), &s->gap);
  return r.status();
}

// The controllers.

absl::StatusOr<ControllerState> MpcFromProto(const v1::MpcState& p, Reader r) {
  control::MpcState s;
  r.Flag("initialized", p.has_initialized(), p.initialized(), &s.initialized);
  r.Scalar("t_prev_s", p.has_t_prev_s(), p.t_prev_s(), &s.t_prev);
  r.Vector("u_prev", p.u_prev(), &s.u_prev);
  r.Vector("applied_prev", p.applied_prev(), &s.applied_prev);
  r.Vector("d_hat_prev", p.d_hat_prev(), &s.d_hat_prev);
  r.Vector("nu_prev", p.nu_prev(), &s.nu_prev);
  r.Vector("error_prev", p.error_prev(), &s.error_prev);
  if (!r.status().ok()) return r.status();
  // The plan's length is the configuration's horizon: SetState checks it.
  if (p.plan_size() % 2 != 0) {
    r.Fail("plan:", absl::StrCat(p.plan_size(), " values, expected 2 per input"));
    return r.status();
  }
  s.plan.resize(p.plan_size() / 2);
  for (size_t k = 0; k < s.plan.size(); ++k) {
    for (int i = 0; i < 2; ++i) {
      const double v = p.plan(static_cast<int>(2 * k) + i);
      if (!std::isfinite(v)) {
        r.Fail(absl::StrCat("plan[", 2 * k + i, "]"), "is not finite");
        return r.status();
      }
      s.plan[k][i] = v;
    }
  }
  if (!p.has_observer()) {
    r.Missing("observer");
    return r.status();
  }
  if (absl::Status st = FromProto(p.observer(), r.Sub("observer"), &s.observer); !st.ok()) {
    return st;
  }
  if (p.has_estimator()) {
    s.estimator.emplace();
    if (absl::Status st = FromProto(p.estimator(), r.Sub("estimator"), &*s.estimator); !st.ok()) {
      return st;
    }
  }
  if (p.has_delay_compensated()) {
    s.delay_compensated.emplace();
    if (absl::Status st =
            FromProto(p.delay_compensated(), r.Sub("delay_compensated"), &*s.delay_compensated);
        !st.ok()) {
      return st;
    }
  }
  if (!p.has_gate()) {
    r.Missing("gate");
    return r.status();
  }
  if (absl::Status st = FromProto(p.gate(), r.Sub("gate"), &s.gate); !st.ok()) return st;
  return s;
}

absl::StatusOr<ControllerState> LosPidFromProto(const v1::LosPidState& p, Reader r) {
  control::LosPidState s;
  r.Flag("started", p.has_started(), p.started(), &s.started);
  r.Scalar("t_s", p.has_t_s(), p.t_s(), &s.t);
  r.Vector("applied", p.applied(), &s.applied);
  r.Scalar("heading_integral", p.has_heading_integral(), p.heading_integral(), &s.heading_integral);
  r.Scalar("surge_integral", p.has_surge_integral(), p.surge_integral(), &s.surge_integral);
  r.Scalar("cross_track_integral", p.has_cross_track_integral(), p.cross_track_integral(),
           &s.cross_track_integral);
  r.Scalar("along_track_error_m", p.has_along_track_error_m(), p.along_track_error_m(),
           &s.along_track_error);
  r.Scalar("cross_track_error_m", p.has_cross_track_error_m(), p.cross_track_error_m(),
           &s.cross_track_error);
  r.Scalar("desired_heading_rad", p.has_desired_heading_rad(), p.desired_heading_rad(),
           &s.desired_heading);
  r.Scalar("desired_speed_mps", p.has_desired_speed_mps(), p.desired_speed_mps(), &s.desired_speed);
  if (!r.status().ok()) return r.status();
  if (!p.has_observer()) {
    r.Missing("observer");
    return r.status();
  }
  if (absl::Status st = FromProto(p.observer(), r.Sub("observer"), &s.observer); !st.ok()) {
    return st;
  }
  if (!p.has_gate()) {
    r.Missing("gate");
    return r.status();
  }
  if (absl::Status st = FromProto(p.gate(), r.Sub("gate"), &s.gate); !st.ok()) return st;
  return s;
}

}  // namespace

v1::ControllerState ControllerStateToProto(const ControllerState& state) {
  v1::ControllerState p;
  if (const auto* m = std::get_if<control::MpcState>(&state)) {
    v1::MpcState* o = p.mutable_mpc();
    o->set_initialized(m->initialized);
    o->set_t_prev_s(m->t_prev);
    Put(m->u_prev, o->mutable_u_prev());
    Put(m->applied_prev, o->mutable_applied_prev());
    Put(m->d_hat_prev, o->mutable_d_hat_prev());
    Put(m->nu_prev, o->mutable_nu_prev());
    Put(m->error_prev, o->mutable_error_prev());
    o->mutable_plan()->Reserve(static_cast<int>(2 * m->plan.size()));
    for (const control::Vector2d& u : m->plan) Put(u, o->mutable_plan());
    *o->mutable_observer() = ToProto(m->observer);
    if (m->estimator) *o->mutable_estimator() = ToProto(*m->estimator);
    if (m->delay_compensated) *o->mutable_delay_compensated() = ToProto(*m->delay_compensated);
    *o->mutable_gate() = ToProto(m->gate);
  } else if (const auto* l = std::get_if<control::LosPidState>(&state)) {
    v1::LosPidState* o = p.mutable_los_pid();
    o->set_started(l->started);
    o->set_t_s(l->t);
    Put(l->applied, o->mutable_applied());
    o->set_heading_integral(l->heading_integral);
    o->set_surge_integral(l->surge_integral);
    o->set_cross_track_integral(l->cross_track_integral);
    o->set_along_track_error_m(l->along_track_error);
    o->set_cross_track_error_m(l->cross_track_error);
    o->set_desired_heading_rad(l->desired_heading);
    o->set_desired_speed_mps(l->desired_speed);
    *o->mutable_observer() = ToProto(l->observer);
    *o->mutable_gate() = ToProto(l->gate);
  }
  return p;
}

absl::StatusOr<ControllerState> ControllerStateFromProto(const v1::ControllerState& proto) {
  switch (proto.kind_case()) {
    case v1::ControllerState::kMpc:
      return MpcFromProto(proto.mpc(), Reader("state.mpc"));
    case v1::ControllerState::kLosPid:
      return LosPidFromProto(proto.los_pid(), Reader("state.los_pid"));
    case v1::ControllerState::KIND_NOT_SET:
      break;
  }
  return absl::InvalidArgumentError("state.mpc or state.los_pid is missing");
}

}  // namespace shipctl
