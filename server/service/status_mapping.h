// The one place where absl::Status becomes grpc::Status: ToGrpcStatus and
// FromGrpcStatus, defined in common/status_mapping.h (shared with the client
// library); this header keeps the service's include path.
#ifndef SHIPCTL_SERVER_SERVICE_STATUS_MAPPING_H_
#define SHIPCTL_SERVER_SERVICE_STATUS_MAPPING_H_

#include "common/status_mapping.h"

#endif  // SHIPCTL_SERVER_SERVICE_STATUS_MAPPING_H_
