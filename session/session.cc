#include "session/session.h"

#include <cmath>
#include <cstdint>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

#include "control/delay_compensated_estimator.h"
#include "control/los_pid_controller.h"
#include "control/mpc_controller.h"
#include "control/pose_gate.h"
#include "control/prediction.h"
#include "control/step_budget.h"
#include "config/config_convert.h"
#include "session/snapshot_state.h"

namespace shipctl {
namespace {

v1::SolverStatus ToProto(control::QpStatus s) {
  switch (s) {
    case control::QpStatus::kOptimal:
      return v1::SOLVER_STATUS_OPTIMAL;
    case control::QpStatus::kIterationLimit:
      return v1::SOLVER_STATUS_ITERATION_LIMIT;
    case control::QpStatus::kInfeasible:
      return v1::SOLVER_STATUS_INFEASIBLE;
    case control::QpStatus::kNotRun:
      return v1::SOLVER_STATUS_NOT_RUN;
  }
  return v1::SOLVER_STATUS_UNSPECIFIED;
}

// The varint at the front of `bytes` (removed), or nullopt if malformed.
std::optional<uint64_t> ReadVarint(absl::string_view* bytes) {
  uint64_t value = 0;
  for (int shift = 0; shift < 64 && !bytes->empty(); shift += 7) {
    const auto b = static_cast<uint8_t>(bytes->front());
    bytes->remove_prefix(1);
    value |= uint64_t{b & 0x7fu} << shift;
    if ((b & 0x80) == 0) return value;
  }
  return std::nullopt;
}

bool Finite(const v1::Pose& p) {
  return std::isfinite(p.x_m()) && std::isfinite(p.y_m()) && std::isfinite(p.psi_rad());
}

// `path` without its segments and waypoints, copied field by field so that
// a long path is not copied (and freed) on the way. PathSpec's other fields
// (tests/session_memory_test.cc checks that there are no more).
v1::PathSpec PathHead(const v1::PathSpec& path) {
  v1::PathSpec head;
  if (path.has_start()) *head.mutable_start() = path.start();
  head.set_start_time_s(path.start_time_s());
  return head;
}

// `request` with PathHead for its path; CreateSessionRequest's other
// fields (checked by the same test).
v1::CreateSessionRequest WithoutPathElements(const v1::CreateSessionRequest& request) {
  v1::CreateSessionRequest out;
  if (request.has_config()) *out.mutable_config() = request.config();
  if (request.has_path()) *out.mutable_path() = PathHead(request.path());
  if (request.has_initial_pose()) *out.mutable_initial_pose() = request.initial_pose();
  out.set_start_time_s(request.start_time_s());
  out.set_label(request.label());
  return out;
}

}  // namespace

uint64_t StepRequestFingerprint(const v1::StepRequest& request) {
  // Reused per thread: no allocation per step once it has grown.
  thread_local std::string bytes;
  bytes.clear();
  request.AppendToString(&bytes);
  absl::string_view rest = bytes;
  // Generated code writes fields in field-number order, so session_id
  // (field 1, tag 0x0a) comes first when set.
  if (!rest.empty() && rest.front() == '\x0a') {
    absl::string_view after_tag = rest.substr(1);
    if (std::optional<uint64_t> len = ReadVarint(&after_tag); len && *len <= after_tag.size()) {
      rest = after_tag.substr(static_cast<size_t>(*len));
    }
  }
  // MurmurHash64A (Austin Appleby), seeded, over little-endian words: a few
  // cycles per 8 bytes, the same on every host.
  constexpr uint64_t kMul = 0xc6a4a7935bd1e995ull;
  constexpr int kShift = 47;
  constexpr uint64_t kSeed = 0x5348495043544c31ull;  // "SHIPCTL1"
  const auto byte = [&](size_t i) { return uint64_t{static_cast<uint8_t>(rest[i])}; };
  uint64_t h = kSeed ^ (uint64_t{rest.size()} * kMul);
  const size_t words = rest.size() / 8;
  for (size_t w = 0; w < words; ++w) {
    uint64_t k = 0;
    for (int b = 7; b >= 0; --b) k = (k << 8) | byte(8 * w + static_cast<size_t>(b));
    k *= kMul;
    k ^= k >> kShift;
    k *= kMul;
    h ^= k;
    h *= kMul;
  }
  const size_t tail = rest.size() % 8;
  if (tail > 0) {
    for (size_t b = tail; b-- > 0;) h ^= byte(8 * words + b) << (8 * b);
    h *= kMul;
  }
  h ^= h >> kShift;
  h *= kMul;
  h ^= h >> kShift;
  return h == 0 ? 1 : h;
}

struct Session::Impl {
  // With the effective config, but without the path's segments or
  // waypoints: those are kept once, in `reference`, and put back into
  // snapshots (FillPathElements). A long path would otherwise cost its
  // protobuf form on top.
  v1::CreateSessionRequest request;
  std::shared_ptr<const control::Reference> reference;
  std::unique_ptr<control::Controller> controller;
  const control::StateObserver* observer = nullptr;  // the controller's, for diagnostics
  bool has_stepped = false;
  uint64_t last_seq = 0;
  double last_t_s = 0.0;
  uint64_t steps = 0;
  v1::StepReply last_reply;
  uint64_t last_fingerprint = 0;  // of the request last_reply answers; 0: unknown
  // Reused per step so that a step allocates only for its reply message.
  std::vector<control::Vector3d> preview;
  control::StepResult result;
};

Session::Session(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Session::~Session() = default;

absl::StatusOr<std::unique_ptr<Session>> Session::Create(const v1::CreateSessionRequest& request) {
  absl::StatusOr<v1::ControllerConfig> config = EffectiveControllerConfig(request.config());
  if (!config.ok()) return config.status();
  if (const v1::MpcConfig& m = config->mpc();
      config->kind() != v1::CONTROLLER_KIND_LOS_PID && m.solver() == v1::SOLVER_KIND_GA) {
    const uint64_t nc = m.control_horizon();
    const uint64_t work =
        uint64_t{m.ga().population()} * (uint64_t{m.ga().generations()} + 1) * nc * nc;
    if (work > kMaxGaWork) {
      return absl::InvalidArgumentError(absl::StrCat(
          "mpc.ga: population x (generations + 1) x control_horizon^2 must be <= ", kMaxGaWork,
          " (a CPU bound per step), got ", m.ga().population(), " x (", m.ga().generations(),
          " + 1) x ", nc, "^2 = ", work, "; lower the population, generations or Nc"));
    }
  }
  if (!Finite(request.initial_pose()))
    return absl::InvalidArgumentError("initial_pose is not finite");
  if (absl::Status st =
          control::PoseGate::CheckStartPose(ToVector(request.initial_pose()), "initial_pose");
      !st.ok()) {
    return st;
  }
  if (!std::isfinite(request.start_time_s())) {
    return absl::InvalidArgumentError("start_time_s is not finite");
  }
  auto reference = ToReference(request.path());
  if (!reference.ok()) return reference.status();
  const control::StateObserver* observer = nullptr;
  auto controller = BuildController(*config, *reference, &observer);
  if (!controller.ok()) return controller.status();

  auto impl = std::make_unique<Impl>();
  impl->observer = observer;
  impl->request = WithoutPathElements(request);
  *impl->request.mutable_config() = *config;
  impl->reference = *std::move(reference);
  impl->controller = *std::move(controller);
  impl->preview.reserve(config->mpc().horizon());
  impl->result.predicted.reserve(config->mpc().horizon());
  return std::unique_ptr<Session>(new Session(std::move(impl)));
}

absl::StatusOr<v1::StepReply> Session::Step(const v1::StepRequest& req) {
  Impl& s = *impl_;
  const uint64_t fingerprint = StepRequestFingerprint(req);
  if (s.has_stepped) {
    if (req.seq() == s.last_seq) {
      // A client retry, if it is the same request.
      if (s.last_fingerprint != 0 && fingerprint != s.last_fingerprint) {
        return absl::FailedPreconditionError(
            absl::StrCat("seq ", req.seq(),
                         " was already used for a different request (a retry must repeat it "
                         "exactly; a new request needs a new seq)"));
      }
      return s.last_reply;
    }
    if (req.seq() < s.last_seq) {
      return absl::FailedPreconditionError(
          absl::StrCat("seq ", req.seq(), " is older than the last step's seq ", s.last_seq));
    }
  }
  if (!std::isfinite(req.t_s())) return absl::InvalidArgumentError("t_s is not finite");
  if (req.t_s() < s.request.start_time_s()) {
    return absl::InvalidArgumentError(absl::StrCat("time going backwards: t_s = ", req.t_s(),
                                                   " s is before the session start ",
                                                   s.request.start_time_s(), " s"));
  }
  if (s.has_stepped && !(req.t_s() > s.last_t_s)) {
    return absl::InvalidArgumentError(absl::StrCat("time going backwards: t_s = ", req.t_s(),
                                                   " s, previous step at ", s.last_t_s, " s"));
  }
  // A gap the session's estimates cannot bridge; in double, so an absurd
  // t_s (1e300) is an ordinary rejection.
  const double max_gap = s.request.config().max_step_gap_s();
  if (s.has_stepped && req.t_s() - s.last_t_s > max_gap) {
    return absl::InvalidArgumentError(absl::StrCat("t_s jumps ", req.t_s() - s.last_t_s,
                                                   " s ahead of the last step (at most ", max_gap,
                                                   " s)"));
  }
  if (!req.pose_missing() && !Finite(req.pose())) {
    return absl::InvalidArgumentError("pose is not finite");
  }
  control::StepInput in;
  in.t = req.t_s();
  in.pose_valid = !req.pose_missing();
  in.pose = ToVector(req.pose());
  in.want_prediction = req.want_prediction();
  if (req.reference_preview_size() > 0) {
    const int n = static_cast<int>(s.request.config().mpc().horizon());
    if (req.reference_preview_size() != n) {
      return absl::InvalidArgumentError(absl::StrCat("reference_preview must hold N = ", n,
                                                     " poses, got ", req.reference_preview_size()));
    }
    s.preview.clear();
    for (const v1::Pose& p : req.reference_preview()) {
      if (!Finite(p)) return absl::InvalidArgumentError("reference_preview is not finite");
      s.preview.push_back(ToVector(p));
    }
    in.preview = &s.preview;
  }
  {
    // The solver's work is bounded (StepComputeBudget), sooner if the caller's budget ends first.
    const control::StepBudget budget(
        control::StepBudget::Current(),
        control::StepBudget::Clock::now() + StepComputeBudget(s.request.config().sample_time_s()));
    const control::ScopedStepBudget scoped(&budget);
    if (absl::Status st = s.controller->Step(in, &s.result); !st.ok()) return st;
  }

  const control::StepResult& r = s.result;
  v1::StepReply reply;
  reply.set_session_id(req.session_id());
  reply.set_seq(req.seq());
  *reply.mutable_applied() = ToInput(r.applied);
  *reply.mutable_mpc_control() = ToInput(r.mpc_control);
  *reply.mutable_d_hat() = ToInput(r.d_hat);
  reply.mutable_nu_hat()->set_u_mps(r.nu_hat[0]);
  reply.mutable_nu_hat()->set_v_mps(r.nu_hat[1]);
  reply.mutable_nu_hat()->set_r_radps(r.nu_hat[2]);
  reply.mutable_current_hat()->set_north(r.current_hat[0]);
  reply.mutable_current_hat()->set_east(r.current_hat[1]);
  for (const control::Vector3d& y : r.predicted) *reply.add_predicted() = ToPose(y);
  reply.set_solver_status(ToProto(r.solver_status));
  reply.set_solver_iterations(static_cast<uint32_t>(r.solver_iterations));
  reply.set_compute_time_us(r.compute_time_us);
  reply.set_fallback(r.fallback);
  *reply.mutable_reference() = ToPose(r.reference);
  reply.set_pose_rejected(r.pose_rejected);
  reply.set_estimates_reset(r.estimates_reset);
  if (s.observer != nullptr && s.observer->estimate().has_measurement_sigma) {
    const control::ObserverEstimate& e = s.observer->estimate();
    v1::ObserverNoise* n = reply.mutable_observer_noise();
    n->set_position_sigma_x_m(e.measurement_sigma[0]);
    n->set_position_sigma_y_m(e.measurement_sigma[1]);
    n->set_heading_sigma_deg(e.measurement_sigma[2] * (180.0 / std::numbers::pi));
    *n->mutable_d_hat_sigma() = ToInput(e.disturbance_sigma);
  }

  s.has_stepped = true;
  s.last_seq = req.seq();
  s.last_fingerprint = fingerprint;
  s.last_t_s = req.t_s();
  ++s.steps;
  s.last_reply = reply;
  return reply;
}

absl::Status Session::Update(const v1::UpdateSessionRequest& req) {
  Impl& s = *impl_;
  if (!req.update_weights() && !req.update_bounds() && !req.update_path()) {
    return absl::InvalidArgumentError("update: set update_weights, update_bounds or update_path");
  }
  // Build the whole new configuration first; apply only if all of it is valid.
  v1::ControllerConfig next = s.request.config();
  if (req.update_weights()) {
    const v1::MpcConfig& m = req.mpc();
    if (m.horizon() != 0 || m.control_horizon() != 0 || m.linearization() != 0 || m.solver() != 0 ||
        m.has_qp() || m.has_ga() || m.has_drift_angle_reference() ||
        m.course_fade_speed_mps() != 0) {
      return absl::InvalidArgumentError(
          "update: only q, r, terminal_weight, reference_gain and rate_max may change; "
          "horizon, solver, linearisation, drift_angle_reference and course_fade_speed_mps need "
          "a new session");
    }
    v1::MpcConfig& nm = *next.mutable_mpc();
    if (m.has_q()) *nm.mutable_q() = m.q();
    if (m.has_r()) *nm.mutable_r() = m.r();
    if (m.terminal_weight() != 0) nm.set_terminal_weight(m.terminal_weight());
    if (m.has_reference_gain()) nm.set_reference_gain(m.reference_gain());
    if (m.has_rate_max()) *nm.mutable_rate_max() = m.rate_max();
  }
  if (req.update_bounds()) *next.mutable_bounds() = req.bounds();
  absl::StatusOr<v1::ControllerConfig> effective = EffectiveControllerConfig(next);
  if (!effective.ok()) return effective.status();

  std::shared_ptr<const control::Reference> reference = s.reference;
  if (req.update_path()) {
    auto ref = ToReference(req.path());
    if (!ref.ok()) return ref.status();
    if (*ref == nullptr) return absl::InvalidArgumentError("update: the new path is empty");
    reference = *std::move(ref);
  }

  if (auto* mpc = dynamic_cast<control::MpcController*>(s.controller.get())) {
    if (absl::Status st = mpc->SetTuning(ToMpcTuning(*effective)); !st.ok()) return st;
    mpc->SetReference(reference);
  } else if (auto* los = dynamic_cast<control::LosPidController*>(s.controller.get())) {
    if (req.update_weights()) {
      return absl::InvalidArgumentError("update: the LOS+PID controller has no MPC weights");
    }
    control::LosPidConfig next_config = los->config();
    next_config.bounds = ToMpcTuning(*effective).bounds;
    if (absl::Status st = los->SetConfig(next_config); !st.ok()) return st;
    los->SetReference(reference);
  }
  *s.request.mutable_config() = *effective;
  if (req.update_path()) {
    *s.request.mutable_path() = PathHead(req.path());
  }
  s.reference = std::move(reference);
  return absl::OkStatus();
}

namespace {

// Formats 1 and 2, migration only: the flat doubles in the order of the
// control library's SaveState (state_codec.h). Format 1 predates the pose
// gate: its state goes last, as a gate that has seen no fix yet.
absl::Status RestorePositionalState(const v1::SessionSnapshot& snap,
                                    control::Controller& controller) {
  std::vector<double> state(snap.controller_state().begin(), snap.controller_state().end());
  if (snap.format_version() == Session::kSnapshotFormatVersionWithoutPoseGate) {
    control::StateWriter w(&state);
    control::PoseGate::WriteUnknownStateAt(snap.last_t_s(), w);
  }
  control::StateReader r(state);
  if (absl::Status st = controller.RestoreState(r); !st.ok()) return st;
  return r.Finish();
}

}  // namespace

v1::SessionSnapshot Session::Snapshot(bool path_elements) const {
  v1::SessionSnapshot snap = StateSnapshot();
  *snap.mutable_create_request() = impl_->request;
  if (path_elements) {
    FillPathElements(impl_->reference.get(), snap.mutable_create_request()->mutable_path());
  }
  return snap;
}

v1::SessionSnapshot Session::StateSnapshot() const {
  const Impl& s = *impl_;
  v1::SessionSnapshot snap;
  snap.set_format_version(kSnapshotFormatVersion);
  snap.set_has_stepped(s.has_stepped);
  snap.set_last_seq(s.last_seq);
  snap.set_last_t_s(s.last_t_s);
  snap.set_steps(s.steps);
  *snap.mutable_last_reply() = s.last_reply;
  snap.set_last_request_fingerprint(s.last_fingerprint);
  *snap.mutable_state() = ControllerStateToProto(s.controller->GetState());
  return snap;
}

absl::StatusOr<std::unique_ptr<Session>> Session::Restore(const v1::SessionSnapshot& snap) {
  const uint32_t version = snap.format_version();
  if (version != kSnapshotFormatVersion && version != kSnapshotFormatVersionPositional &&
      version != kSnapshotFormatVersionWithoutPoseGate) {
    return absl::InvalidArgumentError(absl::StrCat(
        "snapshot format version ", version, " is not ", kSnapshotFormatVersionWithoutPoseGate,
        ", ", kSnapshotFormatVersionPositional, " or ", kSnapshotFormatVersion));
  }
  if (version == kSnapshotFormatVersion && !snap.controller_state().empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "snapshot format ", version, " has a positional controller_state (formats 1 and 2 only)"));
  }
  if (!std::isfinite(snap.last_t_s())) {
    return absl::InvalidArgumentError("snapshot last_t_s is not finite");
  }
  // A snapshot's configuration is the effective one, so every field is set,
  // except those added after it was written. Such a session keeps what it ran
  // with rather than changing it mid-run on an upgrade:
  // mpc.drift_angle_reference the heading reference (the path tangent; a
  // snapshot written with the field true, before its release, restores into
  // the course objective), mpc.course_fade_speed_mps and
  // estimator.slope_time_constant_s the fixed values before they were sized
  // by the hull (0.6 m/s, 2 s; on the paper's ship the same as the defaults).
  v1::CreateSessionRequest request = snap.create_request();
  v1::ControllerConfig& config = *request.mutable_config();
  if (!config.mpc().has_drift_angle_reference()) {
    config.mutable_mpc()->set_drift_angle_reference(false);
  }
  if (config.mpc().course_fade_speed_mps() == 0) {
    config.mutable_mpc()->set_course_fade_speed_mps(control::kDefaultCourseFadeSpeedMps);
  }
  if (config.estimator().slope_time_constant_s() == 0) {
    config.mutable_estimator()->set_slope_time_constant_s(
        control::DelayCompensatedEstimatorConfig{}.slope_time_constant_s);
  }
  absl::StatusOr<std::unique_ptr<Session>> session = Create(request);
  if (!session.ok()) return session.status();
  Impl& s = *(*session)->impl_;
  if (version == kSnapshotFormatVersion) {
    absl::StatusOr<control::ControllerState> state = ControllerStateFromProto(snap.state());
    if (!state.ok()) return state.status();
    if (absl::Status st = s.controller->SetState(*state); !st.ok()) return st;
  } else if (absl::Status st = RestorePositionalState(snap, *s.controller); !st.ok()) {
    return st;
  }
  s.has_stepped = snap.has_stepped();
  s.last_seq = snap.last_seq();
  s.last_t_s = snap.last_t_s();
  s.steps = snap.steps();
  s.last_reply = snap.last_reply();
  s.last_fingerprint = snap.last_request_fingerprint();
  return session;
}

const v1::ControllerConfig& Session::effective_config() const { return impl_->request.config(); }
const v1::CreateSessionRequest& Session::create_request() const { return impl_->request; }
std::shared_ptr<const control::Reference> Session::reference() const { return impl_->reference; }
bool Session::has_stepped() const { return impl_->has_stepped; }
uint64_t Session::last_seq() const { return impl_->last_seq; }
double Session::last_t_s() const { return impl_->last_t_s; }
uint64_t Session::steps() const { return impl_->steps; }

}  // namespace shipctl
