// Many sessions stepped in parallel through the gRPC service, over streams
// and unary calls, while other threads create and close sessions. Checks
// that every reply belongs to the session and seq it answers, that seqs are
// monotonic per session and that nothing is lost. Run under TSan in CI.
#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"
#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/grpcpp.h>

#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

constexpr int kSessions = 64;
constexpr int kThreads = 8;  // each drives kSessions / kThreads sessions
constexpr int kSteps = 12;   // per session

using test_support::StraightLineCreate;

// Each session gets its own cross-track offset, so replies differ between
// sessions and a mix-up shows.
v1::StepRequest StepAt(const std::string& id, uint64_t k, double offset) {
  return test_support::StepOnLine(id, k, {.y_m = offset});
}

std::unique_ptr<grpc::ClientContext> Ctx() {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(120));
  // Each client thread opens its own channel. What is tested is concurrency
  // once connected, so a connection attempt that fails is retried rather than
  // failing the call (CI saw one fail with "No such file or directory").
  ctx->set_wait_for_ready(true);
  return ctx;
}

class ConcurrencyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    options.max_sessions = 10 * kSessions;
    options.metrics_listen = "";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
  }

  // One channel per client thread, like separate client processes.
  std::unique_ptr<v1::ShipControl::Stub> NewStub() {
    grpc::ChannelArguments args;
    args.SetInt("shipctl.test.channel", next_channel_.fetch_add(1));  // no channel sharing
    return v1::ShipControl::NewStub(
        grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), args));
  }

  std::unique_ptr<ShipServer> server_;
  std::atomic<int> next_channel_{0};
};

TEST_F(ConcurrencyTest, ParallelSessionsOverStreamsAndUnaryWithCreatesAndCloses) {
  // Sessions created up front, in parallel.
  std::vector<std::string> ids(kSessions);
  {
    std::vector<std::thread> creators;
    for (int t = 0; t < kThreads; ++t) {
      creators.emplace_back([&, t] {
        auto stub = NewStub();
        for (int i = t; i < kSessions; i += kThreads) {
          v1::CreateSessionResponse resp;
          grpc::Status s = stub->CreateSession(Ctx().get(), StraightLineCreate(std::to_string(i)), &resp);
          ASSERT_TRUE(s.ok()) << s.error_message();
          ids[i] = resp.session_id();
        }
      });
    }
    for (std::thread& t : creators) t.join();
  }
  for (const std::string& id : ids) ASSERT_EQ(id.size(), 32u);

  // Replies per session, as seen by the client that drove it.
  std::vector<std::vector<v1::StepReply>> replies(kSessions);
  std::atomic<int> failures{0};

  // Stepping threads: even threads use one Control stream per session (all
  // of their sessions' streams open at once, steps interleaved), odd threads
  // use unary Step. Every other step is retried once to exercise the cache.
  std::vector<std::thread> steppers;
  for (int t = 0; t < kThreads; ++t) {
    steppers.emplace_back([&, t] {
      auto stub = NewStub();
      std::vector<int> mine;
      for (int i = t; i < kSessions; i += kThreads) mine.push_back(i);
      if (t % 2 == 0) {
        std::vector<std::unique_ptr<grpc::ClientContext>> ctxs;
        std::vector<std::unique_ptr<grpc::ClientReaderWriter<v1::StepRequest, v1::StepReply>>>
            streams;
        for (size_t j = 0; j < mine.size(); ++j) {
          ctxs.push_back(Ctx());
          streams.push_back(stub->Control(ctxs.back().get()));
        }
        for (uint64_t k = 1; k <= kSteps; ++k) {
          for (size_t j = 0; j < mine.size(); ++j) {
            const int i = mine[j];
            v1::StepReply reply;
            if (!streams[j]->Write(StepAt(ids[i], k, 0.1 * i)) || !streams[j]->Read(&reply)) {
              failures.fetch_add(1);
              return;
            }
            replies[i].push_back(reply);
          }
        }
        for (auto& stream : streams) {
          stream->WritesDone();
          grpc::Status s = stream->Finish();
          if (!s.ok()) failures.fetch_add(1);
        }
      } else {
        for (uint64_t k = 1; k <= kSteps; ++k) {
          for (int i : mine) {
            const int tries = k % 2 == 0 ? 2 : 1;
            for (int attempt = 0; attempt < tries; ++attempt) {
              v1::StepReply reply;
              grpc::Status s = stub->Step(Ctx().get(), StepAt(ids[i], k, 0.1 * i), &reply);
              if (!s.ok()) {
                failures.fetch_add(1);
                return;
              }
              if (attempt == 0) {
                replies[i].push_back(reply);
              } else if (!google::protobuf::util::MessageDifferencer::Equals(reply,
                                                                             replies[i].back())) {
                failures.fetch_add(1);  // a retry must return the cached reply
              }
            }
          }
        }
      }
    });
  }

  // Meanwhile: churn of short-lived sessions, created, stepped and closed.
  std::atomic<int> churned{0};
  std::vector<std::thread> churners;
  for (int t = 0; t < 2; ++t) {
    churners.emplace_back([&, t] {
      auto stub = NewStub();
      for (int n = 0; n < 16; ++n) {
        v1::CreateSessionResponse created;
        if (!stub->CreateSession(Ctx().get(), StraightLineCreate("churn"), &created).ok()) {
          failures.fetch_add(1);
          continue;
        }
        v1::StepReply reply;
        if (!stub->Step(Ctx().get(), StepAt(created.session_id(), 1, 1.0), &reply).ok() ||
            reply.session_id() != created.session_id()) {
          failures.fetch_add(1);
        }
        v1::ListSessionsResponse list;
        if (!stub->ListSessions(Ctx().get(), v1::ListSessionsRequest(), &list).ok()) {
          failures.fetch_add(1);
        }
        v1::CloseSessionRequest close;
        close.set_session_id(created.session_id());
        v1::CloseSessionResponse closed;
        if (!stub->CloseSession(Ctx().get(), close, &closed).ok()) failures.fetch_add(1);
        // Gone for everyone, at once.
        v1::GetSessionRequest get;
        get.set_session_id(created.session_id());
        v1::SessionInfo info;
        if (stub->GetSession(Ctx().get(), get, &info).error_code() != grpc::StatusCode::NOT_FOUND) {
          failures.fetch_add(1);
        }
        churned.fetch_add(1);
      }
    });
  }

  for (std::thread& t : steppers) t.join();
  for (std::thread& t : churners) t.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(churned.load(), 32);

  // Every session saw exactly its own replies, in seq order.
  auto stub = NewStub();
  for (int i = 0; i < kSessions; ++i) {
    ASSERT_EQ(replies[i].size(), static_cast<size_t>(kSteps)) << "session " << i;
    for (int k = 0; k < kSteps; ++k) {
      EXPECT_EQ(replies[i][k].session_id(), ids[i]);
      EXPECT_EQ(replies[i][k].seq(), static_cast<uint64_t>(k + 1));
    }
    v1::GetSessionRequest get;
    get.set_session_id(ids[i]);
    v1::SessionInfo info;
    ASSERT_TRUE(stub->GetSession(Ctx().get(), get, &info).ok());
    EXPECT_EQ(info.steps(), static_cast<uint64_t>(kSteps));
    EXPECT_EQ(info.last_seq(), static_cast<uint64_t>(kSteps));
    EXPECT_EQ(info.label(), std::to_string(i));
  }
  // Only the 64 long-lived sessions remain.
  v1::ListSessionsResponse list;
  ASSERT_TRUE(stub->ListSessions(Ctx().get(), v1::ListSessionsRequest(), &list).ok());
  EXPECT_EQ(list.sessions_size(), kSessions);
  EXPECT_EQ(server_->sessions().size(), static_cast<size_t>(kSessions));
}

TEST_F(ConcurrencyTest, SameInputsGiveSameRepliesRegardlessOfInterleaving) {
  // Two sessions with identical inputs, stepped from different threads at the
  // same time, must produce identical replies: no shared mutable state.
  auto stub = NewStub();
  std::string ids[2];
  for (std::string& id : ids) {
    v1::CreateSessionResponse resp;
    ASSERT_TRUE(stub->CreateSession(Ctx().get(), StraightLineCreate("twin"), &resp).ok());
    id = resp.session_id();
  }
  std::vector<v1::StepReply> out[2];
  std::vector<std::thread> threads;
  for (int s = 0; s < 2; ++s) {
    threads.emplace_back([&, s] {
      auto my_stub = NewStub();
      auto ctx = Ctx();
      auto stream = my_stub->Control(ctx.get());
      for (uint64_t k = 1; k <= 20; ++k) {
        v1::StepReply reply;
        if (!stream->Write(StepAt(ids[s], k, 0.7)) || !stream->Read(&reply)) return;
        reply.clear_session_id();
        reply.clear_compute_time_us();
        out[s].push_back(reply);
      }
      stream->WritesDone();
      EXPECT_TRUE(stream->Finish().ok());
    });
  }
  for (std::thread& t : threads) t.join();
  ASSERT_EQ(out[0].size(), 20u);
  ASSERT_EQ(out[1].size(), 20u);
  for (int k = 0; k < 20; ++k) {
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(out[0][k], out[1][k]))
        << "step " << k + 1;
  }
}

}  // namespace
}  // namespace shipctl
