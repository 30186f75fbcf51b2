#include "common/status_mapping.h"

#include "gtest/gtest.h"

namespace shipctl {
namespace {

TEST(StatusMappingTest, EveryCanonicalCodeMapsBothWaysWithItsMessage) {
  for (int c = 1; c < kCanonicalCodeCount; ++c) {
    const absl::Status a(static_cast<absl::StatusCode>(c), "why");
    const grpc::Status g = ToGrpcStatus(a);
    EXPECT_EQ(static_cast<int>(g.error_code()), c);
    EXPECT_EQ(g.error_message(), "why");
    EXPECT_EQ(FromGrpcStatus(g), a);
  }
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
  EXPECT_TRUE(FromGrpcStatus(grpc::Status::OK).ok());
}

TEST(StatusMappingTest, OutOfRangeCodesBecomeUnknown) {
  EXPECT_EQ(ToGrpcStatus(absl::Status(static_cast<absl::StatusCode>(42), "x")).error_code(),
            grpc::StatusCode::UNKNOWN);
  // grpc::StatusCode has no fixed underlying type: its values are 0..31 (the
  // bits of UNAUTHENTICATED = 16), so 20 is a valid value no code names; 99
  // would be undefined behaviour (UBSan says so).
  const absl::Status back = FromGrpcStatus(grpc::Status(static_cast<grpc::StatusCode>(20), "y"));
  EXPECT_EQ(back.code(), absl::StatusCode::kUnknown);
  EXPECT_EQ(back.message(), "y");
}

TEST(StatusMappingTest, CodeNamesAreGrpcs) {
  EXPECT_EQ(CanonicalCodeName(0), "OK");
  EXPECT_EQ(CanonicalCodeName(static_cast<int>(grpc::StatusCode::CANCELLED)), "CANCELLED");
  EXPECT_EQ(CanonicalCodeName(static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT)),
            "INVALID_ARGUMENT");
  EXPECT_EQ(CanonicalCodeName(static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED)),
            "RESOURCE_EXHAUSTED");
  EXPECT_EQ(CanonicalCodeName(16), "UNAUTHENTICATED");
  EXPECT_TRUE(CanonicalCodeName(17).empty());
  EXPECT_TRUE(CanonicalCodeName(-1).empty());
}

}  // namespace
}  // namespace shipctl
