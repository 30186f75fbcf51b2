#include "common/text_proto.h"

#include <fstream>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

#include "shipctl/v1/control_service.pb.h"
#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

TEST(ParseTextProtoTest, ParsesAndRoundTrips) {
  v1::Pose pose;
  ASSERT_TRUE(ParseTextProto("x_m: 1.5 y_m: -2 psi_rad: 0.25", &pose).ok());
  EXPECT_EQ(pose.x_m(), 1.5);
  EXPECT_EQ(pose.y_m(), -2);
  v1::Pose again;
  ASSERT_TRUE(ParseTextProto(ToTextProto(pose), &again).ok());
  EXPECT_EQ(again.SerializeAsString(), pose.SerializeAsString());
}

TEST(ParseTextProtoTest, FirstErrorAsOneBasedLineAndColumn) {
  v1::Pose pose;
  absl::Status s = ParseTextProto("x_m: 1\n  bogus: 2\n also_bogus: 3", &pose);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StartsWith(s.message(), "2:8: ")) << s.message();
  EXPECT_NE(s.message().find("bogus"), absl::string_view::npos) << s.message();
  EXPECT_EQ(s.message().find("also_bogus"), absl::string_view::npos) << s.message();
}

TEST(ReadTextProtoFileTest, NamesTheFileAndTheType) {
  test_support::TempDir dir("text_proto_test");
  const std::string good = dir.path() + "/good.textproto";
  const std::string bad = dir.path() + "/bad.textproto";
  std::ofstream(good) << "x_m: 3\n";
  std::ofstream(bad) << "x_m: three\n";
  v1::Pose pose;
  ASSERT_TRUE(ReadTextProtoFile(good, &pose).ok());
  EXPECT_EQ(pose.x_m(), 3);

  absl::Status s = ReadTextProtoFile(bad, &pose);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StartsWith(
      s.message(), absl::StrCat("'", bad, "' is not a shipctl.v1.Pose textproto: 1:6: ")))
      << s.message();

  s = ReadTextProtoFile(dir.path() + "/missing", &pose);
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(s.message(), absl::StrCat("cannot read '", dir.path(), "/missing'"));
}

}  // namespace
}  // namespace shipctl
