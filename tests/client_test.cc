#include <unistd.h>
// Tests of the C++ client library (client/ship_control_client.h) and of the
// ship_client CLI, against a fake ShipControl service that this test controls:
// it injects UNAVAILABLE and other errors, hangs, and breaks streams.
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "google/protobuf/text_format.h"
#include "google/protobuf/util/message_differencer.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "gtest/gtest.h"

#include "client/ship_control_client.h"
#include "shipctl/sim/v1/scenario.pb.h"
#include "shipctl/v1/control_service.grpc.pb.h"

// The real server, when the service library is there (it is written
// concurrently with this client).
#if __has_include("server/service/ship_server.h")
#include "server/service/ship_server.h"
#define SHIPCTL_HAVE_SHIP_SERVER 1
#endif

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

// Replies are a function of the request, so that a test can tell which
// request a reply answers.
v1::StepReply ReplyFor(const v1::StepRequest& request) {
  v1::StepReply reply;
  reply.set_session_id(request.session_id());
  reply.set_seq(request.seq());
  reply.mutable_applied()->set_surge_n(1000.0 * static_cast<double>(request.seq()));
  reply.mutable_applied()->set_yaw_nm(request.pose().x_m());
  reply.set_solver_status(v1::SOLVER_STATUS_OPTIMAL);
  return reply;
}

// Waits until the client cancels the call (deadline or TryCancel).
void WaitForCancel(grpc::ServerContext* context) {
  while (!context->IsCancelled()) absl::SleepFor(absl::Milliseconds(1));
}

class FakeShipControl final : public v1::ShipControl::Service {
 public:
  // --- behaviour, set before use ---
  // Unary Step: the first `step_failures` calls fail with `step_failure`.
  int step_failures = 0;
  grpc::Status step_failure{grpc::StatusCode::UNAVAILABLE, "injected outage"};
  bool step_hangs = false;
  // CreateSession: fails with this status when not OK.
  grpc::Status create_failure = grpc::Status::OK;
  // Control: the first stream fails with `break_status` when it receives its
  // (break_after + 1)-th request, without replying to it.
  int break_after = -1;
  grpc::Status break_status{grpc::StatusCode::UNAVAILABLE, "stream broken"};
  // Control: a request with this seq is never answered.
  uint64_t hang_seq = 0;

  // --- what the service saw ---
  struct Seen {
    int stream;  // -1 for unary
    uint64_t seq;
  };
  std::vector<Seen> steps() {
    std::lock_guard<std::mutex> lock(mu_);
    return steps_;
  }
  int step_calls() const { return step_calls_.load(); }
  int create_calls() const { return create_calls_.load(); }
  int streams() const { return streams_.load(); }
  std::vector<std::string> authorizations() {
    std::lock_guard<std::mutex> lock(mu_);
    return authorizations_;
  }
  v1::CreateSessionRequest last_create() {
    std::lock_guard<std::mutex> lock(mu_);
    return last_create_;
  }
  v1::StepRequest last_step() {
    std::lock_guard<std::mutex> lock(mu_);
    return last_step_;
  }

  grpc::Status CreateSession(grpc::ServerContext* context, const v1::CreateSessionRequest* request,
                             v1::CreateSessionResponse* response) override {
    ++create_calls_;
    Record(context, -1, 0);
    {
      std::lock_guard<std::mutex> lock(mu_);
      last_create_ = *request;
    }
    if (!create_failure.ok()) return create_failure;
    response->set_session_id("fake-session");
    *response->mutable_effective_config() = request->config();
    response->mutable_effective_config()->set_sample_time_s(0.5);
    return grpc::Status::OK;
  }

  grpc::Status Step(grpc::ServerContext* context, const v1::StepRequest* request,
                    v1::StepReply* reply) override {
    const int call = ++step_calls_;
    Record(context, -1, request->seq());
    {
      std::lock_guard<std::mutex> lock(mu_);
      last_step_ = *request;
    }
    if (call <= step_failures) return step_failure;
    if (step_hangs) {
      WaitForCancel(context);
      return grpc::Status::CANCELLED;
    }
    if (request->session_id() != "fake-session") {
      return grpc::Status(grpc::StatusCode::NOT_FOUND,
                          absl::StrCat("no session '", request->session_id(), "'"));
    }
    *reply = ReplyFor(*request);
    return grpc::Status::OK;
  }

  grpc::Status Control(grpc::ServerContext* context,
                       grpc::ServerReaderWriter<v1::StepReply, v1::StepRequest>* stream) override {
    const int index = streams_++;
    int received = 0;
    v1::StepRequest request;
    while (stream->Read(&request)) {
      Record(context, index, request.seq());
      ++received;
      if (index == 0 && received == break_after + 1) return break_status;
      if (std::isnan(request.pose().x_m())) {
        return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "pose.x_m is NaN");
      }
      if (request.seq() == hang_seq) {
        WaitForCancel(context);
        return grpc::Status::CANCELLED;
      }
      if (!stream->Write(ReplyFor(request))) break;
    }
    return grpc::Status::OK;
  }

  grpc::Status GetSession(grpc::ServerContext* context, const v1::GetSessionRequest* request,
                          v1::SessionInfo* info) override {
    Record(context, -1, 0);
    if (request->session_id() != "fake-session") {
      return grpc::Status(grpc::StatusCode::NOT_FOUND,
                          absl::StrCat("no session '", request->session_id(), "'"));
    }
    info->set_session_id(request->session_id());
    info->set_steps(7);
    return grpc::Status::OK;
  }

  grpc::Status ListSessions(grpc::ServerContext* context, const v1::ListSessionsRequest*,
                            v1::ListSessionsResponse* response) override {
    Record(context, -1, 0);
    response->add_sessions()->set_session_id("fake-session");
    return grpc::Status::OK;
  }

  grpc::Status UpdateSession(grpc::ServerContext* context, const v1::UpdateSessionRequest* request,
                             v1::SessionInfo* info) override {
    Record(context, -1, 0);
    if (request->update_bounds() &&
        request->bounds().min().surge_n() >= request->bounds().max().surge_n()) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "bounds: min >= max");
    }
    info->set_session_id(request->session_id());
    return grpc::Status::OK;
  }

  grpc::Status CloseSession(grpc::ServerContext* context, const v1::CloseSessionRequest* request,
                            v1::CloseSessionResponse*) override {
    Record(context, -1, 0);
    if (request->session_id() != "fake-session") {
      return grpc::Status(grpc::StatusCode::NOT_FOUND, "no such session");
    }
    return grpc::Status::OK;
  }

 private:
  void Record(grpc::ServerContext* context, int stream, uint64_t seq) {
    std::lock_guard<std::mutex> lock(mu_);
    if (seq != 0) steps_.push_back({stream, seq});
    auto it = context->client_metadata().find("authorization");
    authorizations_.push_back(it == context->client_metadata().end()
                                  ? std::string()
                                  : std::string(it->second.data(), it->second.size()));
  }

  std::atomic<int> step_calls_{0};
  std::atomic<int> create_calls_{0};
  std::atomic<int> streams_{0};
  // std::mutex, not absl::Mutex: Debian's libabsl is not TSan-instrumented.
  std::mutex mu_;  // guards the members below
  std::vector<Seen> steps_;
  std::vector<std::string> authorizations_;
  v1::CreateSessionRequest last_create_;
  v1::StepRequest last_step_;
};

// A gRPC server on 127.0.0.1 hosting `service` and the default health service.
class FakeServer {
 public:
  explicit FakeServer(FakeShipControl* service, int port = 0) {
    grpc::EnableDefaultHealthCheckService(true);
    grpc::ServerBuilder builder;
    builder.AddListeningPort(absl::StrCat("127.0.0.1:", port), grpc::InsecureServerCredentials(),
                             &port_);
    builder.RegisterService(service);
    server_ = builder.BuildAndStart();
  }
  ~FakeServer() { Shutdown(); }

  bool ok() const { return server_ != nullptr && port_ > 0; }
  int port() const { return port_; }
  std::string target() const { return absl::StrCat("127.0.0.1:", port_); }
  grpc::Server* server() { return server_.get(); }

  // Cancels calls still running after a short grace period.
  void Shutdown() {
    if (server_ == nullptr) return;
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(50));
    server_->Wait();
    server_.reset();
  }

 private:
  int port_ = 0;
  std::unique_ptr<grpc::Server> server_;
};

// Short timeouts and back-offs so that failing paths are quick.
ClientOptions FastOptions(const std::string& target) {
  ClientOptions options;
  options.target = target;
  options.call_timeout = absl::Seconds(5);
  options.max_retries = 5;
  options.initial_backoff = absl::Milliseconds(5);
  options.max_backoff = absl::Milliseconds(50);
  options.reconnect_window = absl::Seconds(10);
  return options;
}

std::unique_ptr<ShipControlClient> MustConnect(const ClientOptions& options) {
  absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(options);
  EXPECT_TRUE(client.ok()) << client.status();
  return client.ok() ? *std::move(client) : nullptr;
}

v1::StepRequest MakeStep(uint64_t seq, double x = 1.0) {
  v1::StepRequest request;
  request.set_session_id("fake-session");
  request.set_seq(seq);
  request.set_t_s(0.5 * static_cast<double>(seq));
  request.mutable_pose()->set_x_m(x);
  return request;
}

// ---------------------------------------------------------------------------
// Status mapping and options

TEST(GrpcToAbslStatusTest, MapsEveryCodeToTheSameCodeAndKeepsTheMessage) {
  for (int code = 1; code <= 16; ++code) {
    absl::Status s = GrpcToAbslStatus(grpc::Status(static_cast<grpc::StatusCode>(code), "why"));
    EXPECT_EQ(static_cast<int>(s.code()), code);
    EXPECT_EQ(s.message(), "why");
  }
  EXPECT_TRUE(GrpcToAbslStatus(grpc::Status::OK).ok());
  EXPECT_EQ(GrpcToAbslStatus(grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "")).code(),
            absl::StatusCode::kUnauthenticated);
}

TEST(ConnectTest, RejectsBadOptions) {
  ClientOptions options = FastOptions("");
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = FastOptions("127.0.0.1:1");
  options.call_timeout = absl::ZeroDuration();
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = FastOptions("127.0.0.1:1");
  options.max_retries = -1;
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = FastOptions("127.0.0.1:1");
  options.max_backoff = absl::Milliseconds(1);  // < initial_backoff
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = FastOptions("127.0.0.1:1");
  options.token = "bad\ntoken";
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = FastOptions("127.0.0.1:1");
  options.tls_ca_file = "/nonexistent/ca.pem";
  EXPECT_EQ(ShipControlClient::Connect(options).status().code(), absl::StatusCode::kNotFound);
}

// ---------------------------------------------------------------------------
// Unary calls

TEST(UnaryTest, EveryRpcReachesTheServer) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  ASSERT_TRUE(client->WaitForConnected(absl::Seconds(5)).ok());

  v1::CreateSessionRequest create;
  create.set_label("l");
  create.mutable_initial_pose()->set_y_m(10);
  auto created = client->CreateSession(create);
  ASSERT_TRUE(created.ok()) << created.status();
  EXPECT_EQ(created->session_id(), "fake-session");
  EXPECT_TRUE(MessageDifferencer::Equals(service.last_create(), create));

  auto reply = client->Step(MakeStep(3, 2.5));
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*reply, ReplyFor(MakeStep(3, 2.5))));

  auto info = client->GetSession("fake-session");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->steps(), 7u);

  auto list = client->ListSessions();
  ASSERT_TRUE(list.ok()) << list.status();
  ASSERT_EQ(list->sessions_size(), 1);

  v1::UpdateSessionRequest update;
  update.set_session_id("fake-session");
  EXPECT_TRUE(client->UpdateSession(update).ok());
  EXPECT_TRUE(client->CloseSession("fake-session").ok());
}

TEST(UnaryTest, StepRetriesUnavailableThenSucceeds) {
  FakeShipControl service;
  service.step_failures = 3;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));

  auto reply = client->Step(MakeStep(1));
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->seq(), 1u);
  EXPECT_EQ(service.step_calls(), 4);
  // Every attempt re-sent the same request.
  for (const auto& seen : service.steps()) EXPECT_EQ(seen.seq, 1u);
}

TEST(UnaryTest, StepCancelledByTheServerIsRetried) {
  FakeShipControl service;
  service.step_failures = 1;
  service.step_failure = grpc::Status(grpc::StatusCode::CANCELLED, "server shutting down");
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));

  auto reply = client->Step(MakeStep(1));
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(service.step_calls(), 2);
}

TEST(UnaryTest, StepGivesUpAfterMaxRetries) {
  FakeShipControl service;
  service.step_failures = 100;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  ClientOptions options = FastOptions(server.target());
  options.max_retries = 2;
  auto client = MustConnect(options);

  auto reply = client->Step(MakeStep(1));
  EXPECT_EQ(reply.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(reply.status().message().find("injected outage"), std::string::npos) << reply.status();
  EXPECT_EQ(service.step_calls(), 3);
}

TEST(UnaryTest, GetListAndHealthAreRetriedToo) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  // Nothing listens once the server is down: UNAVAILABLE on every attempt.
  const std::string target = server.target();
  server.Shutdown();
  ClientOptions options = FastOptions(target);
  options.max_retries = 1;
  auto dead = MustConnect(options);
  for (absl::Status s : {dead->GetSession("fake-session").status(), dead->ListSessions().status(),
                         dead->HealthCheck().status()}) {
    EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable) << s;
    EXPECT_NE(s.message().find("gave up after 2 attempts"), std::string::npos) << s;
  }
}

TEST(UnaryTest, CreateSessionIsNotRetried) {
  FakeShipControl service;
  service.create_failure = grpc::Status(grpc::StatusCode::UNAVAILABLE, "draining");
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));

  auto created = client->CreateSession(v1::CreateSessionRequest());
  EXPECT_EQ(created.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(created.status().message(), "draining");
  EXPECT_EQ(service.create_calls(), 1);
}

TEST(UnaryTest, NonRetryableErrorsAreReturnedAsTheyAre) {
  for (grpc::StatusCode code :
       {grpc::StatusCode::INVALID_ARGUMENT, grpc::StatusCode::NOT_FOUND,
        grpc::StatusCode::FAILED_PRECONDITION, grpc::StatusCode::RESOURCE_EXHAUSTED,
        grpc::StatusCode::PERMISSION_DENIED, grpc::StatusCode::UNAUTHENTICATED,
        grpc::StatusCode::INTERNAL}) {
    FakeShipControl service;
    service.step_failures = 1;
    service.step_failure = grpc::Status(code, "seq 4 is older than 9");
    FakeServer server(&service);
    ASSERT_TRUE(server.ok());
    auto client = MustConnect(FastOptions(server.target()));

    auto reply = client->Step(MakeStep(4));
    EXPECT_EQ(static_cast<int>(reply.status().code()), static_cast<int>(code));
    EXPECT_EQ(reply.status().message(), "seq 4 is older than 9");
    EXPECT_EQ(service.step_calls(), 1);
  }
}

TEST(UnaryTest, DeadlineExceededIsMappedAndNotRetried) {
  FakeShipControl service;
  service.step_hangs = true;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  ClientOptions options = FastOptions(server.target());
  options.call_timeout = absl::Milliseconds(200);
  auto client = MustConnect(options);

  auto reply = client->Step(MakeStep(1));
  EXPECT_EQ(reply.status().code(), absl::StatusCode::kDeadlineExceeded) << reply.status();
  EXPECT_EQ(service.step_calls(), 1);
}

TEST(UnaryTest, TokenIsSentAsBearerMetadata) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  ClientOptions options = FastOptions(server.target());
  options.token = "s3cret";
  auto client = MustConnect(options);
  ASSERT_TRUE(client->Step(MakeStep(1)).ok());
  auto stream = client->OpenStream();
  ASSERT_TRUE(stream->Step(MakeStep(2)).ok());
  ASSERT_TRUE(stream->Close().ok());

  std::vector<std::string> seen = service.authorizations();
  ASSERT_EQ(seen.size(), 2u);
  for (const std::string& a : seen) EXPECT_EQ(a, "Bearer s3cret");

  // Without a token, no authorization header.
  auto anonymous = MustConnect(FastOptions(server.target()));
  ASSERT_TRUE(anonymous->Step(MakeStep(3)).ok());
  EXPECT_EQ(service.authorizations().back(), "");
}

TEST(HealthTest, ReportsServingStatusPerService) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  server.server()->GetHealthCheckService()->SetServingStatus("shipctl.v1.ShipControl", false);
  auto client = MustConnect(FastOptions(server.target()));

  auto overall = client->HealthCheck();
  ASSERT_TRUE(overall.ok()) << overall.status();
  EXPECT_EQ(*overall, "SERVING");
  auto ship = client->HealthCheck("shipctl.v1.ShipControl");
  ASSERT_TRUE(ship.ok()) << ship.status();
  EXPECT_EQ(*ship, "NOT_SERVING");
  server.server()->GetHealthCheckService()->SetServingStatus("shipctl.v1.ShipControl", true);
  EXPECT_EQ(client->HealthCheck("shipctl.v1.ShipControl").value_or(""), "SERVING");
  EXPECT_EQ(client->HealthCheck("no.such.Service").status().code(), absl::StatusCode::kNotFound);
}

// ---------------------------------------------------------------------------
// Control stream

TEST(ControlStreamTest, RepliesInOrderOnOneStream) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  auto stream = client->OpenStream();
  for (uint64_t seq = 1; seq <= 20; ++seq) {
    auto reply = stream->Step(MakeStep(seq, 0.1 * seq));
    ASSERT_TRUE(reply.ok()) << reply.status();
    EXPECT_TRUE(MessageDifferencer::Equals(*reply, ReplyFor(MakeStep(seq, 0.1 * seq))));
  }
  EXPECT_TRUE(stream->Close().ok());
  EXPECT_EQ(stream->streams_opened(), 1);
  EXPECT_EQ(service.streams(), 1);
}

TEST(ControlStreamTest, BrokenStreamIsReopenedAndTheSameSeqResent) {
  FakeShipControl service;
  service.break_after = 5;  // the 6th request (seq 6) breaks stream 0
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  auto stream = client->OpenStream();
  for (uint64_t seq = 1; seq <= 10; ++seq) {
    auto reply = stream->Step(MakeStep(seq));
    ASSERT_TRUE(reply.ok()) << "seq " << seq << ": " << reply.status();
    EXPECT_EQ(reply->seq(), seq);
  }
  EXPECT_EQ(stream->streams_opened(), 2);
  EXPECT_EQ(service.streams(), 2);

  // Stream 0 saw 1..6, stream 1 saw 6 (the re-send) .. 10.
  std::vector<FakeShipControl::Seen> seen = service.steps();
  ASSERT_EQ(seen.size(), 11u);
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(seen[i].stream, 0);
    EXPECT_EQ(seen[i].seq, static_cast<uint64_t>(i + 1));
  }
  for (int i = 6; i < 11; ++i) {
    EXPECT_EQ(seen[i].stream, 1);
    EXPECT_EQ(seen[i].seq, static_cast<uint64_t>(i));
  }
}

// The first stream ends with `status` before replying to its third step:
// every step is still answered, on a second stream.
void ExpectReopenedAfterTheStreamEndsWith(const grpc::Status& status) {
  FakeShipControl service;
  service.break_after = 2;
  service.break_status = status;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  auto stream = client->OpenStream();
  for (uint64_t seq = 1; seq <= 4; ++seq) {
    auto reply = stream->Step(MakeStep(seq));
    ASSERT_TRUE(reply.ok()) << reply.status();
    EXPECT_EQ(reply->seq(), seq);
  }
  EXPECT_EQ(stream->streams_opened(), 2);
}

TEST(ControlStreamTest, StreamEndedByServerWithoutReplyIsReopened) {
  ExpectReopenedAfterTheStreamEndsWith(grpc::Status::OK);  // the server just hangs up
}

// A draining ship_server cancels the calls that reach it after its drain
// began (a stream re-opened on the old connection during a restart): the
// client must treat that as a broken stream, not as the end of the run.
TEST(ControlStreamTest, StreamCancelledByTheServerIsReopened) {
  ExpectReopenedAfterTheStreamEndsWith(
      grpc::Status(grpc::StatusCode::CANCELLED, "server shutting down"));
}

// A proxy (HAProxy) ends the client's stream without a gRPC status when the
// replica behind it dies mid-stream; the client sees UNKNOWN. ship_server
// never answers UNKNOWN, so the stream is re-opened and the seq re-sent.
TEST(ControlStreamTest, StreamEndedWithUnknownIsReopened) {
  ExpectReopenedAfterTheStreamEndsWith(
      grpc::Status(grpc::StatusCode::UNKNOWN, "No status received"));
}

TEST(ControlStreamTest, NonRetryableErrorIsReturnedAndTheNextStepUsesANewStream) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  auto stream = client->OpenStream();
  ASSERT_TRUE(stream->Step(MakeStep(1)).ok());

  auto bad = stream->Step(MakeStep(2, std::nan("")));
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.status().message(), "pose.x_m is NaN");
  EXPECT_EQ(service.streams(), 1);  // not re-sent

  auto next = stream->Step(MakeStep(2));
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(next->seq(), 2u);
  EXPECT_EQ(stream->streams_opened(), 2);
}

TEST(ControlStreamTest, FailedPreconditionOnTheStreamIsNotRetried) {
  FakeShipControl service;
  service.break_after = 0;
  service.break_status = grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "seq 1 < 5");
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  auto client = MustConnect(FastOptions(server.target()));
  auto stream = client->OpenStream();
  auto reply = stream->Step(MakeStep(1));
  EXPECT_EQ(reply.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(reply.status().message(), "seq 1 < 5");
  EXPECT_EQ(service.streams(), 1);
}

TEST(ControlStreamTest, NoReplyWithinTimeoutIsDeadlineExceeded) {
  FakeShipControl service;
  service.hang_seq = 2;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  ClientOptions options = FastOptions(server.target());
  options.call_timeout = absl::Milliseconds(200);
  auto client = MustConnect(options);
  auto stream = client->OpenStream();
  ASSERT_TRUE(stream->Step(MakeStep(1)).ok());

  auto hung = stream->Step(MakeStep(2));
  EXPECT_EQ(hung.status().code(), absl::StatusCode::kDeadlineExceeded) << hung.status();

  auto next = stream->Step(MakeStep(3));
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(stream->streams_opened(), 2);
}

TEST(ControlStreamTest, SurvivesAServerRestartOnTheSamePort) {
  FakeShipControl first;
  auto server = std::make_unique<FakeServer>(&first);
  ASSERT_TRUE(server->ok());
  const int port = server->port();
  auto client = MustConnect(FastOptions(server->target()));
  auto stream = client->OpenStream();
  for (uint64_t seq = 1; seq <= 3; ++seq) ASSERT_TRUE(stream->Step(MakeStep(seq)).ok());

  // The server goes away mid-stream and comes back a little later.
  server->Shutdown();
  FakeShipControl second;
  std::unique_ptr<FakeServer> restarted;
  std::thread restart([&] {
    absl::SleepFor(absl::Milliseconds(200));
    restarted = std::make_unique<FakeServer>(&second, port);
  });
  auto reply = stream->Step(MakeStep(4));
  restart.join();
  ASSERT_TRUE(restarted->ok());
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->seq(), 4u);
  EXPECT_GE(stream->streams_opened(), 2);
  ASSERT_FALSE(second.steps().empty());
  EXPECT_EQ(second.steps().front().seq, 4u);
  EXPECT_TRUE(stream->Close().ok());
}

TEST(ControlStreamTest, GivesUpWithUnavailableAfterTheReconnectWindow) {
  std::string target;
  {
    FakeShipControl service;
    FakeServer server(&service);
    ASSERT_TRUE(server.ok());
    target = server.target();
  }
  ClientOptions options = FastOptions(target);
  options.reconnect_window = absl::Milliseconds(300);
  auto client = MustConnect(options);
  auto stream = client->OpenStream();
  auto reply = stream->Step(MakeStep(1));
  EXPECT_EQ(reply.status().code(), absl::StatusCode::kUnavailable) << reply.status();
  EXPECT_NE(reply.status().message().find("not re-established"), std::string::npos)
      << reply.status();
  EXPECT_GE(stream->streams_opened(), 2);
}

// ---------------------------------------------------------------------------
// Against the real ShipServer (in-process, port 0)

#ifdef SHIPCTL_HAVE_SHIP_SERVER

v1::CreateSessionRequest PaperSessionRequest() {
  v1::CreateSessionRequest request;
  request.mutable_config()->set_sample_time_s(0.5);
  v1::PathSpec* path = request.mutable_path();
  path->mutable_start();
  auto* line = path->add_segments()->mutable_line();
  line->set_length_m(1200);
  line->set_speed_mps(4);
  request.mutable_initial_pose()->set_y_m(10);
  request.set_label("client_test");
  return request;
}

v1::StepRequest RealStep(const std::string& id, uint64_t seq) {
  v1::StepRequest request;
  request.set_session_id(id);
  request.set_seq(seq);
  request.set_t_s(0.5 * static_cast<double>(seq - 1));
  request.mutable_pose()->set_x_m(2.0 * static_cast<double>(seq - 1));
  request.mutable_pose()->set_y_m(10);
  return request;
}

class RealServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    client_ = MustConnect(FastOptions(absl::StrCat("127.0.0.1:", server_->port())));
    ASSERT_NE(client_, nullptr);
  }
  void TearDown() override {
    client_.reset();
    if (server_ != nullptr) server_->Shutdown(absl::Milliseconds(100));
  }

  std::unique_ptr<ShipServer> server_;
  std::unique_ptr<ShipControlClient> client_;
};

TEST_F(RealServerTest, SessionLifecycleOverUnaryAndStream) {
  auto health = client_->HealthCheck();
  ASSERT_TRUE(health.ok()) << health.status();
  EXPECT_EQ(*health, "SERVING");

  auto created = client_->CreateSession(PaperSessionRequest());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  EXPECT_GE(id.size(), 32u);  // >= 128 random bits, hex
  EXPECT_EQ(created->effective_config().sample_time_s(), 0.5);
  EXPECT_GT(created->effective_config().mpc().horizon(), 0u);

  auto first = client_->Step(RealStep(id, 1));
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->seq(), 1u);

  auto stream = client_->OpenStream();
  v1::StepReply last;
  for (uint64_t seq = 2; seq <= 5; ++seq) {
    auto reply = stream->Step(RealStep(id, seq));
    ASSERT_TRUE(reply.ok()) << reply.status();
    EXPECT_EQ(reply->seq(), seq);
    EXPECT_LE(std::abs(reply->applied().surge_n()), 2e5);
    EXPECT_LE(std::abs(reply->applied().yaw_nm()), 3e5);
    last = *reply;
  }
  // What a reconnecting ControlStream relies on: the re-sent last seq, on a
  // new stream, returns the cached reply.
  stream.reset();  // drops the stream mid-session
  auto again = client_->OpenStream();
  auto replayed = again->Step(RealStep(id, 5));
  ASSERT_TRUE(replayed.ok()) << replayed.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*replayed, last))
      << replayed->DebugString() << " vs " << last.DebugString();
  auto next = again->Step(RealStep(id, 6));
  ASSERT_TRUE(next.ok()) << next.status();
  EXPECT_EQ(next->seq(), 6u);
  EXPECT_TRUE(again->Close().ok());

  auto info = client_->GetSession(id);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->last_seq(), 6u);
  EXPECT_EQ(info->label(), "client_test");
  auto list = client_->ListSessions();
  ASSERT_TRUE(list.ok()) << list.status();
  EXPECT_EQ(list->sessions_size(), 1);

  ASSERT_TRUE(client_->CloseSession(id).ok());
  EXPECT_EQ(client_->GetSession(id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->CloseSession(id).code(), absl::StatusCode::kNotFound);
}

TEST_F(RealServerTest, ServerErrorsKeepTheirCodes) {
  auto created = client_->CreateSession(PaperSessionRequest());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  ASSERT_TRUE(client_->Step(RealStep(id, 1)).ok());
  ASSERT_TRUE(client_->Step(RealStep(id, 2)).ok());

  // An older seq: FAILED_PRECONDITION, unary and on a stream (not re-sent).
  EXPECT_EQ(client_->Step(RealStep(id, 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  auto stream = client_->OpenStream();
  EXPECT_EQ(stream->Step(RealStep(id, 1)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(stream->streams_opened(), 1);

  // A NaN pose: INVALID_ARGUMENT; the session is unchanged and usable from
  // a new stream.
  v1::StepRequest nan = RealStep(id, 3);
  nan.mutable_pose()->set_x_m(std::nan(""));
  EXPECT_EQ(stream->Step(nan).status().code(), absl::StatusCode::kInvalidArgument);
  auto info = client_->GetSession(id);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->last_seq(), 2u);
  auto ok = stream->Step(RealStep(id, 3));
  ASSERT_TRUE(ok.ok()) << ok.status();

  EXPECT_EQ(client_->Step(RealStep("no-such-session", 1)).status().code(),
            absl::StatusCode::kNotFound);
  v1::CreateSessionRequest bad = PaperSessionRequest();
  bad.mutable_config()->set_sample_time_s(-1);
  EXPECT_EQ(client_->CreateSession(bad).status().code(), absl::StatusCode::kInvalidArgument);
}

#endif  // SHIPCTL_HAVE_SHIP_SERVER

// ---------------------------------------------------------------------------
// ship_client CLI (exit codes and output)

struct CliResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

CliResult RunCli(const std::string& args) {
  // Unique per process: ctest -j runs the CLI tests in parallel.
  const std::string dir = ::testing::TempDir();
  const std::string tag = std::to_string(::getpid());
  const std::string out = dir + "/ship_client_out." + tag + ".txt";
  const std::string err = dir + "/ship_client_err." + tag + ".txt";
  const std::string cmd =
      absl::StrCat(SHIPCTL_BINARY_DIR, "/client/ship_client ", args, " >", out, " 2>", err);
  CliResult result;
  const int status = std::system(cmd.c_str());
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  result.out = ReadAll(out);
  result.err = ReadAll(err);
  return result;
}

int CountLines(const std::string& s) {
  return static_cast<int>(std::count(s.begin(), s.end(), '\n'));
}

TEST(ShipClientCliTest, BadUsageIsOneLineAndExitCode2) {
  for (const std::string args :
       {"--bogus=1 list", "list extra", "", "frobnicate", "get", "step --session=s --seq=1",
        "--seq=abc step --session=s --t=1 --missing", "step --session=s --seq=1 --t=1 --x=1",
        "create --scenario=/nonexistent/s.textproto", "--timeout_s=0 list"}) {
    CliResult r = RunCli(args);
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.err;
    EXPECT_EQ(CountLines(r.err), 1) << args << "\n" << r.err;
    EXPECT_TRUE(r.out.empty()) << args;
  }
}

TEST(ShipClientCliTest, StepPrintsTheReplyAsTextProto) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  CliResult r = RunCli(absl::StrCat("--server=", server.target(),
                                    " step --session=fake-session --seq=3 --t=1.5 --x=2 "
                                    "--y=-4 --psi=0.25"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::StepReply reply;
  ASSERT_TRUE(google::protobuf::TextFormat::ParseFromString(r.out, &reply)) << r.out;
  v1::StepRequest expected = MakeStep(3, 2.0);
  expected.mutable_pose()->set_y_m(-4);
  expected.mutable_pose()->set_psi_rad(0.25);
  EXPECT_TRUE(MessageDifferencer::Equals(service.last_step(), expected))
      << service.last_step().DebugString();
  EXPECT_TRUE(MessageDifferencer::Equals(reply, ReplyFor(expected)));

  r = RunCli(absl::StrCat("--server=", server.target(),
                          " step --session=fake-session --seq=4 --t=2 --missing"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(service.last_step().pose_missing());
}

TEST(ShipClientCliTest, RpcErrorIsPrintedWithItsCodeAndExitCode1) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  CliResult r = RunCli(absl::StrCat("--server=", server.target(), " get --session=nope"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err, "ERROR NOT_FOUND: no session 'nope'\n");
  r = RunCli(absl::StrCat("--server=", server.target(), " close --session=nope"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("ERROR NOT_FOUND: ", 0), 0u) << r.err;
}

TEST(ShipClientCliTest, CreateSendsTheScenarioControllerPathAndInitialPose) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  const std::string path =
      ::testing::TempDir() + "/cli_scenario." + std::to_string(::getpid()) + ".textproto";
  {
    std::ofstream out(path);
    out << R"pb(
      name: "cli-test"
      duration_s: 60
      initial_pose { x_m: 0 y_m: 10 psi_rad: 0 }
      path {
        start { x_m: 0 y_m: 0 psi_rad: 0 }
        segments { line { length_m: 1200 speed_mps: 4 } }
        segments { arc { radius_m: 200 turn_angle_rad: 6.283185307179586 speed_mps: 3.8666 } }
      }
      disturbances { paper { scale: 1 } }
      controller {
        sample_time_s: 0.5
        mpc { horizon: 25 }
      }
    )pb";
  }
  sim::v1::Scenario scenario;
  ASSERT_TRUE(google::protobuf::TextFormat::ParseFromString(ReadAll(path), &scenario));

  CliResult r = RunCli(absl::StrCat("--server=", server.target(), " create --scenario=", path));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::CreateSessionResponse response;
  ASSERT_TRUE(google::protobuf::TextFormat::ParseFromString(r.out, &response)) << r.out;
  EXPECT_EQ(response.session_id(), "fake-session");
  EXPECT_EQ(response.effective_config().mpc().horizon(), 25u);

  v1::CreateSessionRequest sent = service.last_create();
  EXPECT_TRUE(MessageDifferencer::Equals(sent.config(), scenario.controller()));
  EXPECT_TRUE(MessageDifferencer::Equals(sent.path(), scenario.path()));
  EXPECT_TRUE(MessageDifferencer::Equals(sent.initial_pose(), scenario.initial_pose()));
  EXPECT_EQ(sent.label(), "cli-test");

  // A file that is not a Scenario: exit 2 naming the file.
  const std::string bad =
      ::testing::TempDir() + "/cli_bad." + std::to_string(::getpid()) + ".textproto";
  std::ofstream(bad) << "no_such_field: 1\n";
  r = RunCli(absl::StrCat("--server=", server.target(), " create --scenario=", bad));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find(bad), std::string::npos) << r.err;
}

TEST(ShipClientCliTest, HealthListGetClose) {
  FakeShipControl service;
  FakeServer server(&service);
  ASSERT_TRUE(server.ok());
  const std::string s = absl::StrCat("--server=", server.target(), " ");
  CliResult r = RunCli(s + "health");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "SERVING\n");
  server.server()->GetHealthCheckService()->SetServingStatus(false);
  r = RunCli(s + "health");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.out, "NOT_SERVING\n");

  r = RunCli(s + "list");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::ListSessionsResponse list;
  ASSERT_TRUE(google::protobuf::TextFormat::ParseFromString(r.out, &list)) << r.out;
  EXPECT_EQ(list.sessions_size(), 1);

  r = RunCli(s + "get --session=fake-session");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v1::SessionInfo info;
  ASSERT_TRUE(google::protobuf::TextFormat::ParseFromString(r.out, &info)) << r.out;
  EXPECT_EQ(info.steps(), 7u);

  r = RunCli(s + "close --session=fake-session");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "closed fake-session\n");

  r = RunCli(s + "--token=abc list");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(service.authorizations().back(), "Bearer abc");
}

TEST(ShipClientCliTest, UnreachableServerIsUnavailableExitCode1) {
  std::string target;
  {
    FakeShipControl service;
    FakeServer server(&service);
    target = server.target();
  }
  CliResult r = RunCli(absl::StrCat("--server=", target, " --timeout_s=1 list"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("ERROR UNAVAILABLE: ", 0), 0u) << r.err;
}

}  // namespace
}  // namespace shipctl
