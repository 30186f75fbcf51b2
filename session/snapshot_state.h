// The controller's typed state (control/controller_state.h) to and from its
// snapshot message (shipctl/v1/snapshot.proto, SessionSnapshot format 3).
#ifndef SHIPCTL_SESSION_SNAPSHOT_STATE_H_
#define SHIPCTL_SESSION_SNAPSHOT_STATE_H_

#include "absl/status/statusor.h"
#include "control/controller_state.h"

#include "shipctl/v1/snapshot.pb.h"

namespace shipctl {

// Exact: doubles go through protobuf bit for bit.
v1::ControllerState ControllerStateToProto(const control::ControllerState& state);

// InvalidArgument naming the part and field ("state.mpc.observer.ekf.p: 99
// values, expected 100"; "... is not finite"; "... is missing") for a
// vector of the wrong length, a non-finite value, or a missing part. Only the
// form is checked here: whether the state fits the configuration and is
// consistent is for the controller's SetState.
absl::StatusOr<control::ControllerState> ControllerStateFromProto(const v1::ControllerState& proto);

}  // namespace shipctl

#endif  // SHIPCTL_SESSION_SNAPSHOT_STATE_H_
