// absl::Status <-> grpc::Status, and the names of the canonical codes: the
// one table of both. The two enums share google.rpc.Code's numbering (0..16).
#ifndef SHIPCTL_COMMON_STATUS_MAPPING_H_
#define SHIPCTL_COMMON_STATUS_MAPPING_H_

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include <grpcpp/support/status.h>

namespace shipctl {

// Number of canonical codes (OK = 0 .. UNAUTHENTICATED = 16).
inline constexpr int kCanonicalCodeCount = 17;

// Code for code with the message kept verbatim. An out-of-range code becomes
// UNKNOWN.
grpc::Status ToGrpcStatus(const absl::Status& status);
absl::Status FromGrpcStatus(const grpc::Status& status);

// "OK", "CANCELLED", ... "UNAUTHENTICATED" (absl's names, which are gRPC's);
// empty for a number outside 0..16.
absl::string_view CanonicalCodeName(int code);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_STATUS_MAPPING_H_
