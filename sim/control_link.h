// How the simulator reaches a controller: in-process (a Session linked
// directly) or remote (a Control stream to ship_server). Both carry the same
// protobuf requests and replies, so both paths run the same numbers.
#ifndef SHIPCTL_SIM_CONTROL_LINK_H_
#define SHIPCTL_SIM_CONTROL_LINK_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"

#include "shipctl/v1/control_service.pb.h"

namespace shipctl::sim {

class ControlLink {
 public:
  virtual ~ControlLink() = default;
  virtual absl::StatusOr<v1::CreateSessionResponse> CreateSession(
      const v1::CreateSessionRequest& request) = 0;
  // Steps the session created last; fills request.session_id itself.
  virtual absl::StatusOr<v1::StepReply> Step(v1::StepRequest& request) = 0;
  virtual absl::Status CloseSession() = 0;
  virtual bool remote() const = 0;
};

std::unique_ptr<ControlLink> MakeInProcessLink();

struct RemoteLinkOptions {
  std::string server;  // HOST:PORT
  absl::Duration reconnect_window = absl::Seconds(30);
  std::string token;
  std::string tls_ca_file;
  // mTLS client certificate and key; expected server certificate name.
  std::string tls_cert_file;
  std::string tls_key_file;
  std::string tls_server_name;
};
absl::StatusOr<std::unique_ptr<ControlLink>> MakeRemoteLink(const RemoteLinkOptions& options);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_CONTROL_LINK_H_
