// ship_server with --session_store, end to end through gRPC: two in-process
// servers on port 0 share one real redis-server. The codes a client sees
// when a session moves, when a replica's copy is stale, and when Redis is
// gone; the store metrics; the option checks at start.
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

#include "client/ship_control_client.h"
#include "server/service/ship_server.h"
#include "tests/testing/redis_server.h"
#include "tests/testing/replies.h"
#include "tests/testing/requests.h"
#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

using test_support::RedisServer;
using test_support::SameReplyButIdAndTiming;
using test_support::StepOnLine;
using test_support::StraightLineCreate;

v1::StepRequest StepK(const std::string& id, uint64_t k) {
  test_support::LineStep at;
  at.y_m = 2.0;
  return StepOnLine(id, k, at);
}

class SharedStoreServiceTest : public test_support::RedisTest {
 protected:
  std::unique_ptr<ShipServer> Start(const std::string& replica, bool with_store = true) {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    if (with_store) options.session_store = redis().url();
    options.replica_id = replica;
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    EXPECT_TRUE(server.ok()) << server.status();
    return server.ok() ? *std::move(server) : nullptr;
  }

  static std::unique_ptr<ShipControlClient> Client(const ShipServer& server, int retries) {
    ClientOptions options;
    options.target = server.address();
    options.call_timeout = absl::Seconds(20);
    options.max_retries = retries;
    absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(options);
    EXPECT_TRUE(client.ok()) << client.status();
    return client.ok() ? *std::move(client) : nullptr;
  }
};

TEST_F(SharedStoreServiceTest, AStaleReplicaAnswersUnavailableAndTheRetryContinuesExactly) {
  std::unique_ptr<ShipServer> a = Start("a");
  std::unique_ptr<ShipServer> b = Start("b");
  std::unique_ptr<ShipServer> memory = Start("m", /*with_store=*/false);
  ASSERT_TRUE(a && b && memory);
  std::unique_ptr<ShipControlClient> on_a = Client(*a, /*retries=*/0);
  std::unique_ptr<ShipControlClient> on_b = Client(*b, 0);
  std::unique_ptr<ShipControlClient> on_memory = Client(*memory, 0);

  const std::string id = on_a->CreateSession(StraightLineCreate())->session_id();
  const std::string ref = on_memory->CreateSession(StraightLineCreate())->session_id();
  std::vector<v1::StepReply> reference;
  for (int k = 1; k <= 4; ++k) reference.push_back(*on_memory->Step(StepK(ref, k)));

  // Created on a, stepped on b (a takeover), as a proxy hashing the id does.
  absl::StatusOr<v1::StepReply> first = on_b->Step(StepK(id, 1));
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*first, reference[0]));
  ASSERT_TRUE(on_b->Step(StepK(id, 2)).ok());
  // a still has its copy from the create: its step is refused at the write.
  absl::StatusOr<v1::StepReply> stale = on_a->Step(StepK(id, 3));
  EXPECT_EQ(stale.status().code(), absl::StatusCode::kUnavailable) << stale.status();
  EXPECT_TRUE(absl::StrContains(stale.status().message(), "moved to another replica"))
      << stale.status();
  EXPECT_TRUE(absl::StrContains(a->metrics().TextFormat(), "shipctl_store_fenced_writes_total 1"));
  // The retry (here to the same replica) reloads it from the store.
  absl::StatusOr<v1::StepReply> third = on_a->Step(StepK(id, 3));
  ASSERT_TRUE(third.ok()) << third.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*third, reference[2]));
  // And back on b, whose copy is now the stale one, through the retrying
  // client as ship_sim uses it.
  std::unique_ptr<ShipControlClient> retrying = Client(*b, 5);
  absl::StatusOr<v1::StepReply> fourth = retrying->Step(StepK(id, 4));
  ASSERT_TRUE(fourth.ok()) << fourth.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*fourth, reference[3]));
  const std::string b_metrics = b->metrics().TextFormat();
  EXPECT_TRUE(absl::StrContains(b_metrics, "shipctl_store_takeovers_total 2")) << b_metrics;
  EXPECT_TRUE(absl::StrContains(b_metrics, "shipctl_store_up 1"));

  // Cluster-wide views from either replica.
  absl::StatusOr<v1::ListSessionsResponse> listed = on_a->ListSessions();
  ASSERT_TRUE(listed.ok());
  ASSERT_EQ(listed->sessions_size(), 1);
  EXPECT_EQ(listed->sessions(0).last_seq(), 4u);
  ASSERT_TRUE(on_a->CloseSession(id).ok());
  EXPECT_EQ(on_b->Step(StepK(id, 5)).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(SharedStoreServiceTest, WithRedisGoneCallsAreUnavailableAndServingResumesWithIt) {
  std::unique_ptr<ShipServer> a = Start("a");
  ASSERT_TRUE(a);
  std::unique_ptr<ShipControlClient> client = Client(*a, 0);
  const std::string id = client->CreateSession(StraightLineCreate())->session_id();
  ASSERT_TRUE(client->Step(StepK(id, 1)).ok());
  ASSERT_TRUE(redis().Stop().ok());
  EXPECT_EQ(client->Step(StepK(id, 2)).status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(client->CreateSession(StraightLineCreate()).status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_EQ(client->GetSession(id).status().code(), absl::StatusCode::kUnavailable);
  // The process itself is fine (liveness); readiness follows the store
  // (ship_server_health_test).
  absl::StatusOr<std::string> health = client->HealthCheck(ShipServer::kLivenessService);
  ASSERT_TRUE(health.ok());
  EXPECT_EQ(*health, "SERVING");
  const std::string down = a->metrics().TextFormat();
  EXPECT_TRUE(absl::StrContains(down, "shipctl_store_up 0")) << down;
  EXPECT_TRUE(
      absl::StrContains(down, "shipctl_store_dropped_copies_total{reason=\"store_error\"} 1"))
      << down;
  ASSERT_TRUE(redis().Restart().ok());
  absl::StatusOr<v1::StepReply> second = Client(*a, 5)->Step(StepK(id, 2));
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->seq(), 2u);
}

TEST_F(SharedStoreServiceTest, StartChecksTheStoreOptions) {
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.session_store = "redis://127.0.0.1:6379:7";
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
  test_support::TempDir dir("shipctl_store_state");
  options.session_store = redis().url();
  options.state_dir = dir.path();
  absl::StatusOr<std::unique_ptr<ShipServer>> both = ShipServer::Start(options);
  EXPECT_EQ(both.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(both.status().message(), "exclude each other"));
  // A Redis that is not there yet does not stop a server from starting.
  options.state_dir.clear();
  options.session_store = absl::StrCat("redis://127.0.0.1:", test_support::FreeLoopbackPort());
  absl::StatusOr<std::unique_ptr<ShipServer>> early = ShipServer::Start(options);
  ASSERT_TRUE(early.ok()) << early.status();
}

}  // namespace
}  // namespace shipctl
