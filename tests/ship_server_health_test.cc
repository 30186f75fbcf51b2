// ShipServer's two grpc.health.v1 answers (ship_server.h): readiness ("" and
// shipctl.v1.ShipControl) and liveness (ShipServer::kLivenessService), on an
// in-process server on 127.0.0.1:0. A drain turns readiness NOT_SERVING and
// leaves liveness SERVING; with a session store, readiness follows the store
// (a real redis-server stopped and restarted) while liveness stays SERVING.
#include <chrono>
#include <memory>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/health_check.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/redis_server.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using grpc::health::v1::HealthCheckRequest;
using grpc::health::v1::HealthCheckResponse;

constexpr char kShipControl[] = "shipctl.v1.ShipControl";

std::unique_ptr<ShipServer> MustStart(const std::string& session_store = "") {
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.session_store = session_store;
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  EXPECT_TRUE(server.ok()) << server.status();
  return server.ok() ? *std::move(server) : nullptr;
}

// One Check of `service`: "SERVING", "NOT_SERVING", ... or "ERROR <status>".
std::string Check(const std::shared_ptr<grpc::Channel>& channel, const std::string& service) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  absl::StatusOr<std::string> serving = CheckHealth(channel, service, &context);
  return serving.ok() ? *serving : "ERROR " + serving.status().ToString();
}

// Checks `service` until it answers `want`, for up to 30 s (the store
// monitor pings once a second); returns the last answer.
std::string AwaitStatus(const std::shared_ptr<grpc::Channel>& channel, const std::string& service,
                        const std::string& want) {
  const absl::Time give_up = absl::Now() + absl::Seconds(30);
  std::string got = Check(channel, service);
  while (got != want && absl::Now() < give_up) {
    absl::SleepFor(absl::Milliseconds(50));
    got = Check(channel, service);
  }
  return got;
}

TEST(ShipServerHealthTest, TheThreeServicesAreServingAfterStartAndOthersUnknown) {
  std::unique_ptr<ShipServer> server = MustStart();
  ASSERT_TRUE(server);
  auto channel = grpc::CreateChannel(server->address(), grpc::InsecureChannelCredentials());
  EXPECT_EQ(Check(channel, ""), "SERVING");
  EXPECT_EQ(Check(channel, kShipControl), "SERVING");
  EXPECT_EQ(Check(channel, ShipServer::kLivenessService), "SERVING");
  EXPECT_EQ(Check(channel, "shipctl.readiness").substr(0, 15), "ERROR NOT_FOUND");
}

TEST(ShipServerHealthTest, ADrainTurnsReadinessNotServingAndLeavesLivenessServing) {
  std::unique_ptr<ShipServer> server = MustStart();
  ASSERT_TRUE(server);
  auto channel = grpc::CreateChannel(server->address(), grpc::InsecureChannelCredentials());
  auto ship = v1::ShipControl::NewStub(channel);
  auto health = grpc::health::v1::Health::NewStub(channel);

  grpc::ClientContext create_context;
  v1::CreateSessionResponse created;
  ASSERT_TRUE(
      ship->CreateSession(&create_context, test_support::StraightLineCreate(), &created).ok());
  // An open Control stream is a call in flight: it holds the drain open
  // until its next message (which the draining server refuses).
  grpc::ClientContext stream_context;
  auto stream = ship->Control(&stream_context);
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(test_support::StepOnLine(created.session_id(), 1)));
  ASSERT_TRUE(stream->Read(&reply));

  // Watch streams opened before the drain see every change of status.
  HealthCheckRequest readiness_request;
  HealthCheckRequest liveness_request;
  liveness_request.set_service(ShipServer::kLivenessService);
  grpc::ClientContext readiness_context, liveness_context;
  auto readiness = health->Watch(&readiness_context, readiness_request);
  auto liveness = health->Watch(&liveness_context, liveness_request);
  HealthCheckResponse status;
  ASSERT_TRUE(readiness->Read(&status));
  EXPECT_EQ(status.status(), HealthCheckResponse::SERVING);
  ASSERT_TRUE(liveness->Read(&status));
  EXPECT_EQ(status.status(), HealthCheckResponse::SERVING);

  std::thread drain([&server] { server->Shutdown(absl::Seconds(20)); });
  ASSERT_TRUE(readiness->Read(&status));
  EXPECT_EQ(status.status(), HealthCheckResponse::NOT_SERVING);
  // Still draining (the stream is open). Its next step ends it, and with it
  // the drain; liveness must not have changed in between.
  stream->Write(test_support::StepOnLine(created.session_id(), 2));
  EXPECT_FALSE(stream->Read(&reply));
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::UNAVAILABLE);
  drain.join();
  // The drain's end closes the watch; until then every update was SERVING.
  int liveness_updates = 0;
  while (liveness->Read(&status)) {
    ++liveness_updates;
    EXPECT_EQ(status.status(), HealthCheckResponse::SERVING) << "update " << liveness_updates;
  }
  liveness->Finish().IgnoreError();
  while (readiness->Read(&status)) {
    EXPECT_EQ(status.status(), HealthCheckResponse::NOT_SERVING);
  }
  readiness->Finish().IgnoreError();
}

class ShipServerStoreHealthTest : public test_support::RedisTest {};

TEST_F(ShipServerStoreHealthTest, ReadinessFollowsTheStoreAndLivenessStaysServing) {
  std::unique_ptr<ShipServer> server = MustStart(redis().url());
  ASSERT_TRUE(server);
  auto channel = grpc::CreateChannel(server->address(), grpc::InsecureChannelCredentials());
  EXPECT_EQ(Check(channel, ""), "SERVING");
  EXPECT_EQ(Check(channel, ShipServer::kLivenessService), "SERVING");

  ASSERT_TRUE(redis().Stop().ok());
  EXPECT_EQ(AwaitStatus(channel, "", "NOT_SERVING"), "NOT_SERVING");
  EXPECT_EQ(Check(channel, kShipControl), "NOT_SERVING");
  EXPECT_EQ(Check(channel, ShipServer::kLivenessService), "SERVING");

  ASSERT_TRUE(redis().Restart().ok());
  EXPECT_EQ(AwaitStatus(channel, "", "SERVING"), "SERVING");
  EXPECT_EQ(Check(channel, kShipControl), "SERVING");
  EXPECT_EQ(Check(channel, ShipServer::kLivenessService), "SERVING");
}

TEST_F(ShipServerStoreHealthTest, AStoreDownAtStartIsNotReadyUntilItAnswers) {
  ASSERT_TRUE(redis().Stop().ok());
  std::unique_ptr<ShipServer> server = MustStart(redis().url());
  ASSERT_TRUE(server);
  auto channel = grpc::CreateChannel(server->address(), grpc::InsecureChannelCredentials());
  EXPECT_EQ(Check(channel, ""), "NOT_SERVING");
  EXPECT_EQ(Check(channel, ShipServer::kLivenessService), "SERVING");
  ASSERT_TRUE(redis().Restart().ok());
  EXPECT_EQ(AwaitStatus(channel, "", "SERVING"), "SERVING");
}

}  // namespace
}  // namespace shipctl
