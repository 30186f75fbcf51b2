// The grpc.health.v1.Health/Check client (generated stub of
// shipctl_health_proto), shared by ShipControlClient and ship_health_probe.
#ifndef SHIPCTL_COMMON_HEALTH_CHECK_H_
#define SHIPCTL_COMMON_HEALTH_CHECK_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>

namespace shipctl {

// One Check of `service` ("" = the whole server) on `channel`, under
// `context` (its deadline, metadata, wait-for-ready). Returns the serving
// status's name: "SERVING", "NOT_SERVING", "SERVICE_UNKNOWN" or "UNKNOWN";
// an RPC error (NOT_FOUND for a service the server does not know,
// UNIMPLEMENTED without a health service) as its absl::Status.
absl::StatusOr<std::string> CheckHealth(const std::shared_ptr<grpc::Channel>& channel,
                                        const std::string& service, grpc::ClientContext* context);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_HEALTH_CHECK_H_
