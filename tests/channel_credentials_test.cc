#include "common/channel_credentials.h"

#include <fstream>

#include "gtest/gtest.h"

#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

TEST(MakeChannelCredentialsTest, PlaintextWithoutCa) {
  grpc::ChannelArguments args;
  auto creds = MakeChannelCredentials({}, &args);
  ASSERT_TRUE(creds.ok()) << creds.status();
  EXPECT_NE(*creds, nullptr);
}

TEST(MakeChannelCredentialsTest, InconsistentSetsAreInvalidArgument) {
  grpc::ChannelArguments args;
  EXPECT_EQ(MakeChannelCredentials({.ca_file = "ca", .cert_file = "c"}, &args).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeChannelCredentials({.ca_file = "ca", .key_file = "k"}, &args).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeChannelCredentials({.cert_file = "c", .key_file = "k"}, &args).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MakeChannelCredentials({.server_name = "localhost"}, &args).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MakeChannelCredentialsTest, UnreadableFileIsNotFound) {
  test_support::TempDir dir("channel_credentials_test");
  const std::string ca = dir.path() + "/ca.pem";
  std::ofstream(ca) << "not really PEM, read only\n";
  grpc::ChannelArguments args;
  auto creds = MakeChannelCredentials({.ca_file = dir.path() + "/missing.pem"}, &args);
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kNotFound);
  creds = MakeChannelCredentials(
      {.ca_file = ca, .cert_file = ca, .key_file = dir.path() + "/missing.key"}, &args);
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(creds.status().message().find("missing.key"), absl::string_view::npos);
}

TEST(MakeChannelCredentialsTest, TlsWithServerNameSetsTheOverride) {
  test_support::TempDir dir("channel_credentials_test");
  const std::string ca = dir.path() + "/ca.pem";
  std::ofstream(ca) << "roots\n";
  grpc::ChannelArguments args;
  auto creds = MakeChannelCredentials({.ca_file = ca, .server_name = "localhost"}, &args);
  ASSERT_TRUE(creds.ok()) << creds.status();
  grpc_channel_args c_args = args.c_channel_args();
  bool found = false;
  for (size_t i = 0; i < c_args.num_args; ++i) {
    if (std::string(c_args.args[i].key) == GRPC_SSL_TARGET_NAME_OVERRIDE_ARG) {
      found = true;
      EXPECT_EQ(std::string(c_args.args[i].value.string), "localhost");
    }
  }
  EXPECT_TRUE(found);
}

}  // namespace
}  // namespace shipctl
