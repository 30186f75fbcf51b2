// How the simulator reaches a controller: in-process (a Session linked
// directly) or remote (a Control stream to ship_server). Both carry the same
// protobuf requests and replies, so both paths run the same numbers.
#ifndef SHIPCTL_SIM_CONTROL_LINK_H_
#define SHIPCTL_SIM_CONTROL_LINK_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"

#include "client/ship_control_client.h"
#include "shipctl/v1/control_service.pb.h"

namespace shipctl::sim {

class ControlLink {
 public:
  virtual ~ControlLink() = default;
  virtual absl::StatusOr<shipctl::v1::CreateSessionResponse> CreateSession(
      const shipctl::v1::CreateSessionRequest& request) = 0;
  // Steps the session created last; fills request.session_id itself.
  virtual absl::StatusOr<shipctl::v1::StepReply> Step(shipctl::v1::StepRequest& request) = 0;
  virtual absl::Status CloseSession() = 0;
  virtual bool remote() const = 0;
};

std::unique_ptr<ControlLink> MakeInProcessLink();

// A link to a ship_server: options.target (HOST:PORT), reconnect_window, token and TLS as
// ShipControlClient takes them. The session is stepped over one Control stream that survives
// reconnects (ControlStream).
absl::StatusOr<std::unique_ptr<ControlLink>> MakeRemoteLink(const ClientOptions& options);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_CONTROL_LINK_H_
