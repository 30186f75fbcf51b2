// A controller session at the protobuf level, without any gRPC: the unit
// that ship_server hosts and that ship_sim --in_process drives directly, so
// that the remote and in-process paths run the very same code.
#ifndef SHIPCTL_SESSION_SESSION_H_
#define SHIPCTL_SESSION_SESSION_H_

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <memory>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#include "config/config_convert.h"
#include "control/reference.h"

#include "shipctl/v1/control_service.pb.h"
#include "shipctl/v1/snapshot.pb.h"

namespace shipctl {

// A 64-bit fingerprint of `request` without its session_id: MurmurHash64A
// (seed "SHIPCTL1", little-endian words) of its serialisation, never 0. Stable across builds and processes (snapshots keep
// it); not a security boundary (a collision only lets a client get its own
// session's cached reply for a different request).
uint64_t StepRequestFingerprint(const v1::StepRequest& request);

// GA work per step, population x (generations + 1) x Nc^2: an evaluation
// costs about Nc^2 (2 Nc variables; rate rows as many), so a bound on the
// evaluations alone admits steps of minutes at Nc = 200. Checked by
// Session::Create (InvalidArgument). The worst accepted configuration takes
// 0.12-0.16 s a step on the quiet 2-core test VM (docs/reliability.md).
inline constexpr uint64_t kMaxGaWork = 10'000'000;

// The solver of one step computes for at most the session's sample time Ta,
// clamped to [kMinStepComputeS, kMaxStepComputeS]: a reply later than Ta is
// late anyway, and the floor leaves slow (sanitizer) builds and a loaded host
// room to finish the work the GA cost cap admits. A GA that runs out returns
// its best individual so far (GaSolver::stopped_early). The caller's own
// budget (control::StepBudget::Current(): its deadline, a cancelled call)
// can only make this shorter.
inline constexpr double kMinStepComputeS = 1.0;
inline constexpr double kMaxStepComputeS = 5.0;
inline std::chrono::nanoseconds StepComputeBudget(double sample_time_s) {
  const double s = std::clamp(sample_time_s, kMinStepComputeS, kMaxStepComputeS);
  return std::chrono::nanoseconds(static_cast<int64_t>(s * 1e9));
}

class Session {
 public:
  // Validates the request and builds the controller. InvalidArgument on a
  // bad configuration, path or initial pose.
  static absl::StatusOr<std::unique_ptr<Session>> Create(const v1::CreateSessionRequest& request);

  virtual ~Session();

  // One control cycle. Not thread-safe: the caller serialises calls.
  //  - seq == last seq: returns the cached reply (a client retry), no state
  //    change, if the request is the same as the one it answered (every field
  //    but session_id; compared by StepRequestFingerprint), else
  //    FailedPrecondition: a seq names one request, as an idempotency key does;
  //  - seq < last seq: FailedPrecondition, no state change;
  //  - t_s not greater than the previous step's t_s (or below start_time_s):
  //    InvalidArgument ("time going backwards"), no state change;
  //  - t_s more than the config's max_step_gap_s after the previous step:
  //    InvalidArgument ("t_s jumps X s ahead of the last step (at most Y s)"),
  //    no state change. InvalidArgument like "time going backwards": the
  //    request's time is wrong for this session; retrying it cannot succeed;
  //  - NaN/Inf pose, wrong preview size: InvalidArgument, no state change.
  // request.session_id is not checked here (the service routes by it).
  absl::StatusOr<v1::StepReply> Step(const v1::StepRequest& request);

  // Applies an UpdateSessionRequest (weights, bounds, path) atomically after
  // validating it; takes effect at the next Step. Nothing changes on error.
  absl::Status Update(const v1::UpdateSessionRequest& request);

  // The complete state, for persistence and migration. Without
  // `path_elements` the path's segments and waypoints are left out (for
  // size estimates that should not copy a long path).
  v1::SessionSnapshot Snapshot(bool path_elements = true) const;
  // Snapshot() without create_request: the part that a Step changes (the
  // request, with its path, changes only on Update).
  v1::SessionSnapshot StateSnapshot() const;
  // Rebuilds a session from a snapshot: the next Step behaves exactly as it
  // would have on the original. InvalidArgument for a snapshot of another
  // format version, whose state is malformed (a part missing, a vector of
  // the wrong length: the message names the field), does not fit its
  // configuration or is not valid (non-finite values, inconsistent times:
  // see SetState of the control library), or whose last_t_s is not finite.
  static absl::StatusOr<std::unique_ptr<Session>> Restore(const v1::SessionSnapshot& snapshot);
  // Version 3 (written) has the controller's state typed per component
  // (SessionSnapshot.state). Versions 2 and 1 (the positional
  // controller_state; 1 without the pose gate's part, which restarts as a
  // gate that has seen no fix) are still read, so that a --state_dir written
  // by an older server restores.
  static constexpr uint32_t kSnapshotFormatVersion = 3;
  static constexpr uint32_t kSnapshotFormatVersionPositional = 2;
  static constexpr uint32_t kSnapshotFormatVersionWithoutPoseGate = 1;

  const v1::ControllerConfig& effective_config() const;
  // The request the session was made from, with the effective config and
  // the current path, except the path's segments and waypoints (Snapshot()
  // has them): the session keeps those only in its reference.
  const v1::CreateSessionRequest& create_request() const;
  // The reference the session tracks (null: previews only). Immutable, and
  // replaced (not changed) by Update: safe to read without the session's lock.
  std::shared_ptr<const control::Reference> reference() const;
  bool has_stepped() const;
  uint64_t last_seq() const;
  double last_t_s() const;
  uint64_t steps() const;

 private:
  struct Impl;
  explicit Session(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SESSION_SESSION_H_
