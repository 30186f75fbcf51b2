#include "common/health_check.h"

#include "common/status_mapping.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace shipctl {

absl::StatusOr<std::string> CheckHealth(const std::shared_ptr<grpc::Channel>& channel,
                                        const std::string& service, grpc::ClientContext* context) {
  using grpc::health::v1::HealthCheckResponse;
  grpc::health::v1::Health::Stub stub(channel);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  HealthCheckResponse response;
  const grpc::Status status = stub.Check(context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  // A status number this build does not know reads as UNKNOWN.
  if (!HealthCheckResponse::ServingStatus_IsValid(response.status())) return std::string("UNKNOWN");
  return HealthCheckResponse::ServingStatus_Name(response.status());
}

}  // namespace shipctl
