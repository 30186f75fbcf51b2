#include "common/status_mapping.h"

#include <array>
#include <string>

namespace shipctl {
namespace {

static_assert(static_cast<int>(absl::StatusCode::kInvalidArgument) ==
              static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
static_assert(static_cast<int>(absl::StatusCode::kUnauthenticated) ==
              static_cast<int>(grpc::StatusCode::UNAUTHENTICATED));
static_assert(static_cast<int>(grpc::StatusCode::UNAUTHENTICATED) + 1 == kCanonicalCodeCount);

bool IsCanonical(int code) { return code >= 0 && code < kCanonicalCodeCount; }

}  // namespace

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  const int code = static_cast<int>(status.code());
  return grpc::Status(
      IsCanonical(code) ? static_cast<grpc::StatusCode>(code) : grpc::StatusCode::UNKNOWN,
      std::string(status.message()));
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  const int code = static_cast<int>(status.error_code());
  return absl::Status(
      IsCanonical(code) ? static_cast<absl::StatusCode>(code) : absl::StatusCode::kUnknown,
      status.error_message());
}

absl::string_view CanonicalCodeName(int code) {
  static const auto* names = [] {
    auto* n = new std::array<std::string, kCanonicalCodeCount>;
    for (int c = 0; c < kCanonicalCodeCount; ++c) {
      (*n)[c] = absl::StatusCodeToString(static_cast<absl::StatusCode>(c));
    }
    return n;
  }();
  return IsCanonical(code) ? absl::string_view((*names)[code]) : absl::string_view();
}

}  // namespace shipctl
