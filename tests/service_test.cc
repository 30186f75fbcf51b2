// The ShipControl gRPC service end to end on loopback (port 0): every RPC,
// every status code, the Control stream's failure modes, health, reflection,
// metrics, and the server's address rules.
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <filesystem>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/version.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <google/protobuf/descriptor.h>
#include <google/protobuf/dynamic_message.h>
#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>

#include "server/service/metrics.h"
#include "server/service/ship_server.h"
#include "server/service/status_mapping.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/http_get.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

constexpr double kTa = 0.5;

// Default controller (all zero -> defaults), one 1000 m line at 4 m/s.
v1::CreateSessionRequest ValidCreate(const std::string& label = "") {
  v1::CreateSessionRequest req = test_support::StraightLineCreate(label);
  req.mutable_path()->mutable_start();  // an explicit start at the origin
  return req;
}

// Step k of a ship roughly on the path (x = 4 t, a small cross-track offset).
v1::StepRequest StepAt(const std::string& id, uint64_t k) {
  return test_support::StepOnLine(
      id, k, {.sample_time_s = kTa, .x_offset_m = -0.5, .y_m = 0.3, .psi_rad = 0.01});
}

// Fields that legitimately differ between two equivalent sessions.
v1::StepReply Comparable(v1::StepReply reply) {
  reply.clear_session_id();
  reply.clear_compute_time_us();
  return reply;
}

class ServiceTest : public ::testing::Test {
 protected:
  void SetUp() override { Start(ShipServerOptions{}); }

  void Start(ShipServerOptions options) {
    channel_.reset();
    stub_.reset();
    server_.reset();
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    stub_ = v1::ShipControl::NewStub(channel_);
  }

  // A context with a deadline, so that a bug fails the test instead of hanging it.
  static std::unique_ptr<grpc::ClientContext> Ctx() {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    return ctx;
  }

  grpc::Status Create(const v1::CreateSessionRequest& req, v1::CreateSessionResponse* resp) {
    return stub_->CreateSession(Ctx().get(), req, resp);
  }
  std::string MustCreate(const std::string& label = "") {
    v1::CreateSessionResponse resp;
    grpc::Status s = Create(ValidCreate(label), &resp);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return resp.session_id();
  }
  grpc::Status Step(const v1::StepRequest& req, v1::StepReply* reply) {
    return stub_->Step(Ctx().get(), req, reply);
  }
  v1::StepReply MustStep(const v1::StepRequest& req) {
    v1::StepReply reply;
    grpc::Status s = Step(req, &reply);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return reply;
  }
  grpc::Status Get(const std::string& id, v1::SessionInfo* info) {
    v1::GetSessionRequest req;
    req.set_session_id(id);
    return stub_->GetSession(Ctx().get(), req, info);
  }
  v1::SessionInfo MustGet(const std::string& id) {
    v1::SessionInfo info;
    grpc::Status s = Get(id, &info);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return info;
  }
  grpc::Status Close(const std::string& id) {
    v1::CloseSessionRequest req;
    req.set_session_id(id);
    v1::CloseSessionResponse resp;
    return stub_->CloseSession(Ctx().get(), req, &resp);
  }
  std::vector<v1::SessionInfo> List() {
    v1::ListSessionsResponse resp;
    grpc::Status s = stub_->ListSessions(Ctx().get(), v1::ListSessionsRequest(), &resp);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return {resp.sessions().begin(), resp.sessions().end()};
  }

  std::unique_ptr<ShipServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

// ---------------------------------------------------------------- Create

TEST_F(ServiceTest, CreateReturnsIdAndEffectiveConfig) {
  v1::CreateSessionResponse resp;
  grpc::Status s = Create(ValidCreate("ship-1"), &resp);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(resp.session_id().size(), 32u);
  EXPECT_EQ(resp.session_id().find_first_not_of("0123456789abcdef"), std::string::npos);
  // Defaults filled in: the config sent was all zero.
  const v1::ControllerConfig& c = resp.effective_config();
  EXPECT_EQ(c.kind(), v1::CONTROLLER_KIND_MPC);
  EXPECT_DOUBLE_EQ(c.sample_time_s(), 0.5);
  EXPECT_EQ(c.mpc().horizon(), 20u);
  EXPECT_EQ(c.mpc().control_horizon(), 20u);
  EXPECT_EQ(c.mpc().solver(), v1::SOLVER_KIND_QP);
  EXPECT_EQ(c.observer(), v1::OBSERVER_KIND_DIRECT);
  EXPECT_DOUBLE_EQ(c.ship().m11_kg(), 120e3);
  EXPECT_LT(c.bounds().min().surge_n(), c.bounds().max().surge_n());

  const v1::SessionInfo info = MustGet(resp.session_id());
  EXPECT_EQ(info.session_id(), resp.session_id());
  EXPECT_EQ(info.label(), "ship-1");
  EXPECT_EQ(info.steps(), 0u);
  EXPECT_TRUE(MessageDifferencer::Equals(info.effective_config(), c));
  EXPECT_GT(info.created_unix_s(), 1.6e9);

  v1::CreateSessionResponse second;
  ASSERT_TRUE(Create(ValidCreate(), &second).ok());
  EXPECT_NE(second.session_id(), resp.session_id());
}

struct BadConfigCase {
  const char* name;
  void (*mutate)(v1::CreateSessionRequest*);
};

class InvalidCreateTest : public ServiceTest,
                          public ::testing::WithParamInterface<BadConfigCase> {};

TEST_P(InvalidCreateTest, IsInvalidArgumentAndCreatesNothing) {
  v1::CreateSessionRequest req = ValidCreate();
  GetParam().mutate(&req);
  v1::CreateSessionResponse resp;
  grpc::Status s = Create(req, &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_FALSE(s.error_message().empty());
  EXPECT_EQ(s.error_message().find('\n'), std::string::npos) << "one line: " << s.error_message();
  EXPECT_TRUE(resp.session_id().empty());
  EXPECT_TRUE(List().empty());
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

INSTANTIATE_TEST_SUITE_P(
    BadConfigs, InvalidCreateTest,
    ::testing::Values(
        BadConfigCase{"NaNWeight",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->mutable_q()->set_x(kNaN);
                      }},
        BadConfigCase{
            "InfSampleTime",
            [](v1::CreateSessionRequest* r) { r->mutable_config()->set_sample_time_s(kInf); }},
        BadConfigCase{"NegativeWeight",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->mutable_r()->set_yaw(-1);
                      }},
        BadConfigCase{"Horizon1000",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->set_horizon(1000);
                      }},
        BadConfigCase{"HorizonAboveLimit",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->set_horizon(kMaxHorizon + 1);
                      }},
        BadConfigCase{"ControlHorizonAboveHorizon",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->set_horizon(10);
                        r->mutable_config()->mutable_mpc()->set_control_horizon(11);
                      }},
        BadConfigCase{"BoundsMinEqualsMax",
                      [](v1::CreateSessionRequest* r) {
                        v1::InputBounds* b = r->mutable_config()->mutable_bounds();
                        b->mutable_min()->set_surge_n(1e5);
                        b->mutable_max()->set_surge_n(1e5);
                        b->mutable_min()->set_yaw_nm(-1e5);
                        b->mutable_max()->set_yaw_nm(1e5);
                      }},
        BadConfigCase{"BoundsMinAboveMax",
                      [](v1::CreateSessionRequest* r) {
                        v1::InputBounds* b = r->mutable_config()->mutable_bounds();
                        b->mutable_min()->set_surge_n(-1e5);
                        b->mutable_max()->set_surge_n(1e5);
                        b->mutable_min()->set_yaw_nm(2e5);
                        b->mutable_max()->set_yaw_nm(1e5);
                      }},
        BadConfigCase{"UnknownControllerKind",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->set_kind(static_cast<v1::ControllerKind>(99));
                      }},
        BadConfigCase{"UnknownSolver",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->set_solver(
                            static_cast<v1::SolverKind>(99));
                      }},
        BadConfigCase{"UnknownObserver",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->set_observer(static_cast<v1::ObserverKind>(99));
                      }},
        BadConfigCase{"UnknownLinearization",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_config()->mutable_mpc()->set_linearization(
                            static_cast<v1::LinearizationMode>(99));
                      }},
        BadConfigCase{
            "NaNInitialPose",
            [](v1::CreateSessionRequest* r) { r->mutable_initial_pose()->set_psi_rad(kNaN); }},
        BadConfigCase{"NegativeSegmentLength",
                      [](v1::CreateSessionRequest* r) {
                        r->mutable_path()->mutable_segments(0)->mutable_line()->set_length_m(-1);
                      }}),
    [](const ::testing::TestParamInfo<BadConfigCase>& info) { return info.param.name; });

TEST_F(ServiceTest, HorizonZeroTakesTheDefault) {
  // Per controller.proto, 0 means "default" (N = 20), not an error.
  v1::CreateSessionRequest req = ValidCreate();
  req.mutable_config()->mutable_mpc()->set_horizon(0);
  v1::CreateSessionResponse resp;
  ASSERT_TRUE(Create(req, &resp).ok());
  EXPECT_EQ(resp.effective_config().mpc().horizon(), 20u);
}

TEST_F(ServiceTest, SessionLimitIsResourceExhausted) {
  ShipServerOptions options;
  options.max_sessions = 2;
  Start(options);
  const std::string a = MustCreate();
  MustCreate();
  v1::CreateSessionResponse resp;
  grpc::Status s = Create(ValidCreate(), &resp);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  // Closing one frees a slot.
  ASSERT_TRUE(Close(a).ok());
  EXPECT_TRUE(Create(ValidCreate(), &resp).ok());
}

// Threads of this process (server and client alike), from /proc.
int ProcessThreads() {
  int n = 0;
  for ([[maybe_unused]] const auto& entry :
       std::filesystem::directory_iterator("/proc/self/task")) {
    ++n;
  }
  return n;
}

TEST_F(ServiceTest, OpenStreamsHoldNoThreads) {
  // With the sync API each open stream held a server thread blocked in
  // Read; the callback API serves any number from a fixed set.
  constexpr int kStreams = 64;
  std::vector<std::string> ids;
  for (int i = 0; i < kStreams; ++i) ids.push_back(MustCreate());
  using Stream = grpc::ClientReaderWriter<v1::StepRequest, v1::StepReply>;
  std::vector<std::unique_ptr<grpc::ClientContext>> ctx;
  std::vector<std::unique_ptr<Stream>> stream;
  v1::StepReply reply;
  // One stream first, so that gRPC's lazily started threads exist already.
  ctx.push_back(Ctx());
  stream.push_back(stub_->Control(ctx.back().get()));
  ASSERT_TRUE(stream.back()->Write(StepAt(ids[0], 1)));
  ASSERT_TRUE(stream.back()->Read(&reply));
  const int before = ProcessThreads();
  for (int i = 1; i < kStreams; ++i) {
    ctx.push_back(Ctx());
    stream.push_back(stub_->Control(ctx.back().get()));
    ASSERT_TRUE(stream.back()->Write(StepAt(ids[i], 1)));
    ASSERT_TRUE(stream.back()->Read(&reply));
  }
  // Every stream is open and idle between messages now.
  const int after = ProcessThreads();
  EXPECT_LT(after - before, 16) << before << " threads with one stream open, " << after << " with "
                                << kStreams;
  for (int i = 0; i < kStreams; ++i) {
    ASSERT_TRUE(stream[i]->Write(StepAt(ids[i], 2)));
    ASSERT_TRUE(stream[i]->Read(&reply));
    EXPECT_EQ(reply.seq(), 2u);
  }
  for (int i = 0; i < kStreams; ++i) {
    stream[i]->WritesDone();
    EXPECT_TRUE(stream[i]->Finish().ok());
  }
}

TEST_F(ServiceTest, ThreadCapBoundsUnaryCallsAndStreamSteps) {
  // While `hold` is set, a step waits in the step hook until released, so
  // that unary steps occupy the worker threads. Shared with the hook, so
  // that it outlives the server's threads.
  struct Gate {
    std::mutex mu;
    std::condition_variable cv;
    bool hold = false;
    int arrived = 0;
  };
  auto gate = std::make_shared<Gate>();
  ShipServerOptions options;
  options.threads = 2;
  options.before_step = [gate] {
    std::unique_lock<std::mutex> lock(gate->mu);
    if (!gate->hold) return;
    ++gate->arrived;
    gate->cv.notify_all();
    gate->cv.wait(lock, [&] { return !gate->hold; });
  };
  Start(options);
  const std::string id[3] = {MustCreate(), MustCreate(), MustCreate()};

  // Streams hold a worker only while a step runs: more streams than threads
  // step side by side (with the sync API the third would have been refused).
  using Stream = grpc::ClientReaderWriter<v1::StepRequest, v1::StepReply>;
  std::unique_ptr<grpc::ClientContext> ctx[3];
  std::unique_ptr<Stream> stream[3];
  v1::StepReply reply;
  for (int i = 0; i < 3; ++i) {
    ctx[i] = Ctx();
    stream[i] = stub_->Control(ctx[i].get());
    ASSERT_TRUE(stream[i]->Write(StepAt(id[i], 1)));
    ASSERT_TRUE(stream[i]->Read(&reply)) << "stream " << i;
    EXPECT_EQ(reply.seq(), 1u);
  }
  // Unary calls still find a thread while the streams are open. (A thread
  // that has just answered rejoins the pool a moment after its reply, hence
  // the bounded retry.)
  const auto get_with_retry = [&](v1::SessionInfo* info) {
    grpc::Status s;
    for (int i = 0; i < 500; ++i) {
      s = Get(id[0], info);
      if (s.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return s;
  };
  v1::SessionInfo info;
  grpc::Status s = get_with_retry(&info);
  EXPECT_TRUE(s.ok()) << s.error_message();

  // Two unary steps held in the hook take both threads: a third unary call
  // is refused at once rather than queued behind them.
  {
    std::lock_guard<std::mutex> lock(gate->mu);
    gate->hold = true;
  }
  std::vector<std::thread> held;
  std::atomic<int> held_ok{0};
  for (int i = 1; i < 3; ++i) {
    held.emplace_back([&, i] {
      // A thread that has just answered the Get above may not be back in the
      // pool yet: retry a refusal (bounded), as a client would.
      for (int attempt = 0; attempt < 500; ++attempt) {
        v1::StepReply r;
        grpc::Status st = Step(StepAt(id[i], 2), &r);
        if (st.ok()) ++held_ok;
        if (st.error_code() != grpc::StatusCode::RESOURCE_EXHAUSTED) return;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    });
  }
  bool both_held = false;
  {
    std::unique_lock<std::mutex> lock(gate->mu);
    both_held =
        gate->cv.wait_for(lock, std::chrono::seconds(20), [&] { return gate->arrived == 2; });
  }
  EXPECT_TRUE(both_held);
  if (both_held) {
    s = Get(id[0], &info);
    EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
  }
  // A stream's step is work on the same threads: it waits for one (it is not
  // refused) and reaches the step hook only once a unary step has let go.
  ASSERT_TRUE(stream[0]->Write(StepAt(id[0], 2)));
  // Released and joined on every path, so that a failure above cannot leave
  // a server thread in the hook or a joinable thread behind.
  int arrived_while_held = 0;
  {
    std::lock_guard<std::mutex> lock(gate->mu);
    gate->hold = false;
    arrived_while_held = gate->arrived;
  }
  EXPECT_EQ(arrived_while_held, 2);
  gate->cv.notify_all();
  for (std::thread& t : held) t.join();
  EXPECT_EQ(held_ok.load(), 2);
  // Threads free again: the stream's step is answered, calls go through.
  ASSERT_TRUE(stream[0]->Read(&reply));
  EXPECT_EQ(reply.seq(), 2u);
  s = get_with_retry(&info);
  EXPECT_TRUE(s.ok()) << s.error_message();
  for (int i = 0; i < 3; ++i) {
    stream[i]->WritesDone();
    EXPECT_TRUE(stream[i]->Finish().ok()) << "stream " << i;
  }
}

// ---------------------------------------------------------------- NOT_FOUND / shape

TEST_F(ServiceTest, UnknownSessionIsNotFoundOnEveryRpc) {
  const std::string unknown = "0123456789abcdef0123456789abcdef";
  v1::StepReply reply;
  EXPECT_EQ(Step(StepAt(unknown, 1), &reply).error_code(), grpc::StatusCode::NOT_FOUND);
  v1::SessionInfo info;
  EXPECT_EQ(Get(unknown, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Close(unknown).error_code(), grpc::StatusCode::NOT_FOUND);
  v1::UpdateSessionRequest update;
  update.set_session_id(unknown);
  update.set_update_bounds(true);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), update, &info).error_code(),
            grpc::StatusCode::NOT_FOUND);

  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  ASSERT_TRUE(stream->Write(StepAt(unknown, 1)));
  EXPECT_FALSE(stream->Read(&reply));
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServiceTest, MissingSessionIdIsInvalidArgument) {
  v1::StepReply reply;
  grpc::Status s = Step(StepAt("", 1), &reply);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_TRUE(absl::StrContains(s.error_message(), "session_id")) << s.error_message();
  v1::SessionInfo info;
  EXPECT_EQ(Get("", &info).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(Close("").error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  v1::UpdateSessionRequest update;
  update.set_update_bounds(true);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), update, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
}

// ---------------------------------------------------------------- Step

TEST_F(ServiceTest, StepReturnsBoundedControl) {
  const std::string id = MustCreate();
  v1::StepRequest req = StepAt(id, 1);
  req.set_want_prediction(true);
  const v1::StepReply reply = MustStep(req);
  EXPECT_EQ(reply.session_id(), id);
  EXPECT_EQ(reply.seq(), 1u);
  EXPECT_LE(std::abs(reply.applied().surge_n()), 2e5);
  EXPECT_LE(std::abs(reply.applied().yaw_nm()), 3e5);
  EXPECT_EQ(reply.predicted_size(), 20);
  const v1::SessionInfo info = MustGet(id);
  EXPECT_EQ(info.last_seq(), 1u);
  EXPECT_EQ(info.steps(), 1u);
  EXPECT_DOUBLE_EQ(info.last_t_s(), kTa);
}

TEST_F(ServiceTest, RepeatedSeqReturnsTheCachedReply) {
  const std::string id = MustCreate();
  MustStep(StepAt(id, 1));
  const v1::StepReply first = MustStep(StepAt(id, 2));
  // A retry with the same seq and request is answered from the cache:
  // byte-identical reply, no new step. The same seq with a different pose is
  // FAILED_PRECONDITION (a seq names one request).
  v1::StepRequest retry = StepAt(id, 2);
  const v1::StepReply again = MustStep(retry);
  EXPECT_TRUE(MessageDifferencer::Equals(first, again))
      << first.DebugString() << " vs " << again.DebugString();
  retry.mutable_pose()->set_x_m(123.0);
  v1::StepReply reply;
  EXPECT_EQ(Step(retry, &reply).error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(MustGet(id).steps(), 2u);
}

TEST_F(ServiceTest, OlderSeqIsFailedPrecondition) {
  const std::string id = MustCreate();
  MustStep(StepAt(id, 1));
  MustStep(StepAt(id, 2));
  v1::StepReply reply;
  grpc::Status s = Step(StepAt(id, 1), &reply);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << s.error_message();
  EXPECT_EQ(MustGet(id).last_seq(), 2u);
}

TEST_F(ServiceTest, TimeGoingBackwardsIsInvalidArgument) {
  const std::string id = MustCreate();
  MustStep(StepAt(id, 2));
  v1::StepRequest back = StepAt(id, 3);
  back.set_t_s(0.5);  // before the previous step at 1.0 s
  v1::StepReply reply;
  grpc::Status s = Step(back, &reply);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_TRUE(absl::StrContains(s.error_message(), "backwards")) << s.error_message();
  back.set_t_s(1.0);  // equal is not "strictly increasing" either
  EXPECT_EQ(Step(back, &reply).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(ServiceTest, RejectedRequestsLeaveTheSessionUnchanged) {
  // Two sessions from the same request see the same valid steps; one of them
  // also gets every kind of bad step in between. Afterwards both must be in
  // the same state: same info, and the same reply to the next valid step.
  const std::string clean = MustCreate();
  const std::string poked = MustCreate();
  for (uint64_t k = 1; k <= 3; ++k) {
    MustStep(StepAt(clean, k));
    MustStep(StepAt(poked, k));
  }
  const v1::SessionInfo before = MustGet(poked);

  std::vector<std::pair<v1::StepRequest, grpc::StatusCode>> bad;
  bad.push_back({StepAt(poked, 2), grpc::StatusCode::FAILED_PRECONDITION});
  v1::StepRequest r = StepAt(poked, 4);
  r.set_t_s(1.0);
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});  // time backwards
  r = StepAt(poked, 4);
  r.set_t_s(kNaN);
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});
  r = StepAt(poked, 4);
  r.mutable_pose()->set_y_m(kNaN);
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});
  r = StepAt(poked, 4);
  r.mutable_pose()->set_psi_rad(kInf);
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});
  r = StepAt(poked, 4);
  for (int i = 0; i < 3; ++i) r.add_reference_preview()->set_x_m(i);  // N = 20 expected
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});
  r = StepAt(poked, 4);
  for (int i = 0; i < 20; ++i) r.add_reference_preview()->set_x_m(i == 7 ? kNaN : i);
  bad.push_back({r, grpc::StatusCode::INVALID_ARGUMENT});
  for (const auto& [request, code] : bad) {
    v1::StepReply reply;
    grpc::Status s = Step(request, &reply);
    EXPECT_EQ(s.error_code(), code) << s.error_message() << "\n" << request.DebugString();
  }
  // Rejected updates must not leak into the session either.
  v1::UpdateSessionRequest update;
  update.set_session_id(poked);
  update.set_update_weights(true);
  update.mutable_mpc()->mutable_q()->set_x(kNaN);
  v1::SessionInfo info;
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), update, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  const v1::SessionInfo after = MustGet(poked);
  EXPECT_EQ(after.last_seq(), before.last_seq());
  EXPECT_EQ(after.steps(), before.steps());
  EXPECT_EQ(after.last_t_s(), before.last_t_s());
  EXPECT_TRUE(MessageDifferencer::Equals(after.effective_config(), before.effective_config()));

  const v1::StepReply expected = MustStep(StepAt(clean, 4));
  const v1::StepReply got = MustStep(StepAt(poked, 4));
  EXPECT_TRUE(MessageDifferencer::Equals(Comparable(expected), Comparable(got)))
      << expected.DebugString() << " vs " << got.DebugString();
}

// ---------------------------------------------------------------- Control stream

TEST_F(ServiceTest, ControlStreamCarriesManySteps) {
  const std::string id = MustCreate();
  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  for (uint64_t k = 1; k <= 10; ++k) {
    ASSERT_TRUE(stream->Write(StepAt(id, k)));
    v1::StepReply reply;
    ASSERT_TRUE(stream->Read(&reply));
    EXPECT_EQ(reply.seq(), k);
    EXPECT_EQ(reply.session_id(), id);
  }
  ASSERT_TRUE(stream->WritesDone());
  grpc::Status s = stream->Finish();
  EXPECT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(MustGet(id).steps(), 10u);
}

TEST_F(ServiceTest, StreamAndUnaryGiveTheSameReplies) {
  const std::string unary = MustCreate();
  const std::string streamed = MustCreate();
  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  for (uint64_t k = 1; k <= 5; ++k) {
    ASSERT_TRUE(stream->Write(StepAt(streamed, k)));
    v1::StepReply from_stream;
    ASSERT_TRUE(stream->Read(&from_stream));
    const v1::StepReply from_unary = MustStep(StepAt(unary, k));
    EXPECT_TRUE(MessageDifferencer::Equals(Comparable(from_stream), Comparable(from_unary)));
  }
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

struct StreamRejectCase {
  const char* name;
  grpc::StatusCode code;
  v1::StepRequest (*bad)(const std::string& id);  // sent after steps 1..3
};

class StreamRejectTest : public ServiceTest,
                         public ::testing::WithParamInterface<StreamRejectCase> {};

TEST_P(StreamRejectTest, EndsTheStreamWithTheCodeAndKeepsTheSession) {
  const std::string id = MustCreate();
  {
    auto ctx = Ctx();
    auto stream = stub_->Control(ctx.get());
    v1::StepReply reply;
    for (uint64_t k = 1; k <= 3; ++k) {
      ASSERT_TRUE(stream->Write(StepAt(id, k)));
      ASSERT_TRUE(stream->Read(&reply));
    }
    stream->Write(GetParam().bad(id));
    EXPECT_FALSE(stream->Read(&reply));
    grpc::Status s = stream->Finish();
    EXPECT_EQ(s.error_code(), GetParam().code) << s.error_message();
    EXPECT_FALSE(s.error_message().empty());
  }
  EXPECT_EQ(MustGet(id).steps(), 3u);
  // The session carries on from a new stream.
  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  ASSERT_TRUE(stream->Write(StepAt(id, 4)));
  v1::StepReply reply;
  ASSERT_TRUE(stream->Read(&reply));
  EXPECT_EQ(reply.seq(), 4u);
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

INSTANTIATE_TEST_SUITE_P(
    Rejections, StreamRejectTest,
    ::testing::Values(StreamRejectCase{"OlderSeq", grpc::StatusCode::FAILED_PRECONDITION,
                                       [](const std::string& id) { return StepAt(id, 1); }},
                      StreamRejectCase{"TimeBackwards", grpc::StatusCode::INVALID_ARGUMENT,
                                       [](const std::string& id) {
                                         v1::StepRequest r = StepAt(id, 4);
                                         r.set_t_s(0.1);
                                         return r;
                                       }},
                      StreamRejectCase{"NaNPose", grpc::StatusCode::INVALID_ARGUMENT,
                                       [](const std::string& id) {
                                         v1::StepRequest r = StepAt(id, 4);
                                         r.mutable_pose()->set_x_m(kNaN);
                                         return r;
                                       }},
                      StreamRejectCase{"MissingSessionId", grpc::StatusCode::INVALID_ARGUMENT,
                                       [](const std::string&) { return StepAt("", 4); }},
                      StreamRejectCase{
                          "UnknownSession", grpc::StatusCode::NOT_FOUND,
                          [](const std::string&) { return StepAt("feedfeedfeedfeed", 4); }}),
    [](const ::testing::TestParamInfo<StreamRejectCase>& info) { return info.param.name; });

TEST_F(ServiceTest, ClientDroppingMidStreamLeavesTheSessionUsable) {
  const std::string id = MustCreate();
  v1::StepReply last;
  {
    grpc::ClientContext ctx;
    auto stream = stub_->Control(&ctx);
    for (uint64_t k = 1; k <= 3; ++k) {
      ASSERT_TRUE(stream->Write(StepAt(id, k)));
      ASSERT_TRUE(stream->Read(&last));
    }
    // Step 4 is in flight when the client vanishes.
    stream->Write(StepAt(id, 4));
    ctx.TryCancel();
    v1::StepReply ignored;
    while (stream->Read(&ignored)) {
    }
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED);
  }
  // A new stream continues: either step 4 was applied (its retry is then
  // answered from the cache) or it was not (and runs now).
  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  ASSERT_TRUE(stream->Write(StepAt(id, 4)));
  v1::StepReply reply;
  ASSERT_TRUE(stream->Read(&reply));
  EXPECT_EQ(reply.seq(), 4u);
  ASSERT_TRUE(stream->Write(StepAt(id, 5)));
  ASSERT_TRUE(stream->Read(&reply));
  EXPECT_EQ(reply.seq(), 5u);
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
  EXPECT_EQ(MustGet(id).last_seq(), 5u);
  EXPECT_EQ(MustGet(id).steps(), 5u);
}

TEST_F(ServiceTest, ShutdownEndsOpenStreamsWithUnavailable) {
  const std::string id = MustCreate();
  auto ctx = Ctx();
  auto stream = stub_->Control(ctx.get());
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(StepAt(id, 1)));
  ASSERT_TRUE(stream->Read(&reply));

  std::thread shutdown([this] { server_->Shutdown(absl::Seconds(20)); });
  // Health goes NOT_SERVING only after streams have been told, so once it
  // does, the next message must be refused.
  auto health = grpc::health::v1::Health::NewStub(channel_);
  for (;;) {
    grpc::health::v1::HealthCheckResponse resp;
    grpc::Status s = health->Check(Ctx().get(), grpc::health::v1::HealthCheckRequest(), &resp);
    if (!s.ok() || resp.status() != grpc::health::v1::HealthCheckResponse::SERVING) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  stream->Write(StepAt(id, 2));
  EXPECT_FALSE(stream->Read(&reply));
  grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  shutdown.join();
  // The refused step was not applied.
  absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->last_seq(), 1u);
}

// ---------------------------------------------------------------- Update / Close / List

TEST_F(ServiceTest, UpdateIsValidatedAndTakesEffect) {
  const std::string id = MustCreate();
  MustStep(StepAt(id, 1));
  const v1::SessionInfo before = MustGet(id);
  v1::SessionInfo info;

  v1::UpdateSessionRequest nothing;
  nothing.set_session_id(id);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), nothing, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  v1::UpdateSessionRequest bad_bounds;
  bad_bounds.set_session_id(id);
  bad_bounds.set_update_bounds(true);
  bad_bounds.mutable_bounds()->mutable_min()->set_surge_n(1e5);
  bad_bounds.mutable_bounds()->mutable_max()->set_surge_n(-1e5);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), bad_bounds, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  v1::UpdateSessionRequest horizon;
  horizon.set_session_id(id);
  horizon.set_update_weights(true);
  horizon.mutable_mpc()->set_horizon(10);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), horizon, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  v1::UpdateSessionRequest empty_path;
  empty_path.set_session_id(id);
  empty_path.set_update_path(true);
  EXPECT_EQ(stub_->UpdateSession(Ctx().get(), empty_path, &info).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);

  EXPECT_TRUE(
      MessageDifferencer::Equals(MustGet(id).effective_config(), before.effective_config()));

  v1::UpdateSessionRequest good;
  good.set_session_id(id);
  good.set_update_weights(true);
  good.mutable_mpc()->mutable_q()->set_x(5);
  good.mutable_mpc()->mutable_q()->set_y(5);
  good.mutable_mpc()->mutable_q()->set_psi(50);
  good.set_update_bounds(true);
  good.mutable_bounds()->mutable_min()->set_surge_n(-1e5);
  good.mutable_bounds()->mutable_max()->set_surge_n(1e5);
  good.mutable_bounds()->mutable_min()->set_yaw_nm(-1e5);
  good.mutable_bounds()->mutable_max()->set_yaw_nm(1e5);
  grpc::Status s = stub_->UpdateSession(Ctx().get(), good, &info);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(info.session_id(), id);
  EXPECT_DOUBLE_EQ(info.effective_config().mpc().q().x(), 5);
  EXPECT_DOUBLE_EQ(info.effective_config().bounds().max().surge_n(), 1e5);
  EXPECT_DOUBLE_EQ(MustGet(id).effective_config().mpc().q().psi(), 50);

  // The new bounds hold from the next step on.
  const v1::StepReply reply = MustStep(StepAt(id, 2));
  EXPECT_LE(std::abs(reply.applied().surge_n()), 1e5);
  EXPECT_LE(std::abs(reply.applied().yaw_nm()), 1e5);
}

TEST_F(ServiceTest, CloseThenNotFound) {
  const std::string id = MustCreate();
  const std::string other = MustCreate();
  MustStep(StepAt(id, 1));
  ASSERT_TRUE(Close(id).ok());
  v1::SessionInfo info;
  EXPECT_EQ(Get(id, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  v1::StepReply reply;
  EXPECT_EQ(Step(StepAt(id, 2), &reply).error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(Close(id).error_code(), grpc::StatusCode::NOT_FOUND);
  const std::vector<v1::SessionInfo> sessions = List();
  ASSERT_EQ(sessions.size(), 1u);
  EXPECT_EQ(sessions[0].session_id(), other);
}

TEST_F(ServiceTest, ListSessionsShowsEverySession) {
  EXPECT_TRUE(List().empty());
  const std::string a = MustCreate("alpha");
  const std::string b = MustCreate("bravo");
  MustStep(StepAt(b, 7));
  const std::vector<v1::SessionInfo> sessions = List();
  ASSERT_EQ(sessions.size(), 2u);
  for (const v1::SessionInfo& info : sessions) {
    if (info.session_id() == a) {
      EXPECT_EQ(info.label(), "alpha");
      EXPECT_EQ(info.steps(), 0u);
    } else {
      EXPECT_EQ(info.session_id(), b);
      EXPECT_EQ(info.label(), "bravo");
      EXPECT_EQ(info.last_seq(), 7u);
      EXPECT_EQ(info.steps(), 1u);
    }
  }
}

// ---------------------------------------------------------------- health, reflection, metrics

TEST_F(ServiceTest, HealthIsServing) {
  auto health = grpc::health::v1::Health::NewStub(channel_);
  grpc::health::v1::HealthCheckRequest req;
  grpc::health::v1::HealthCheckResponse resp;
  ASSERT_TRUE(health->Check(Ctx().get(), req, &resp).ok());
  EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  req.set_service("shipctl.v1.ShipControl");
  ASSERT_TRUE(health->Check(Ctx().get(), req, &resp).ok());
  EXPECT_EQ(resp.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  req.set_service("no.such.Service");
  EXPECT_EQ(health->Check(Ctx().get(), req, &resp).error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ServiceTest, ReflectionListsTheService) {
  // libgrpc++_reflection registers its messages in the generated pool; use
  // them dynamically (Debian ships no reflection.pb.h).
  namespace pb = google::protobuf;
  const pb::Descriptor* req_desc = pb::DescriptorPool::generated_pool()->FindMessageTypeByName(
      "grpc.reflection.v1alpha.ServerReflectionRequest");
  const pb::Descriptor* resp_desc = pb::DescriptorPool::generated_pool()->FindMessageTypeByName(
      "grpc.reflection.v1alpha.ServerReflectionResponse");
  ASSERT_NE(req_desc, nullptr);
  ASSERT_NE(resp_desc, nullptr);
  std::unique_ptr<pb::Message> req(
      pb::MessageFactory::generated_factory()->GetPrototype(req_desc)->New());
  req->GetReflection()->SetString(req.get(), req_desc->FindFieldByName("list_services"), "");
  std::string bytes;
  ASSERT_TRUE(req->SerializeToString(&bytes));

  grpc::GenericStub generic(channel_);
  grpc::CompletionQueue cq;
  auto ctx = Ctx();
  auto call = generic.PrepareCall(
      ctx.get(), "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
  void* tag;
  bool ok;
  auto next = [&](intptr_t want) {
    EXPECT_TRUE(cq.Next(&tag, &ok));
    EXPECT_EQ(reinterpret_cast<intptr_t>(tag), want);
    return ok;
  };
  call->StartCall(reinterpret_cast<void*>(1));
  ASSERT_TRUE(next(1));
  grpc::Slice slice(bytes);
  grpc::ByteBuffer out(&slice, 1);
  call->Write(out, reinterpret_cast<void*>(2));
  ASSERT_TRUE(next(2));
  grpc::ByteBuffer in;
  call->Read(&in, reinterpret_cast<void*>(3));
  ASSERT_TRUE(next(3));
  call->WritesDone(reinterpret_cast<void*>(4));
  next(4);
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  next(5);
  EXPECT_TRUE(status.ok()) << status.error_message();

  std::vector<grpc::Slice> slices;
  ASSERT_TRUE(in.Dump(&slices).ok());
  std::string reply_bytes;
  for (const grpc::Slice& s : slices) reply_bytes.append(s.begin(), s.end());
  std::unique_ptr<pb::Message> resp(
      pb::MessageFactory::generated_factory()->GetPrototype(resp_desc)->New());
  ASSERT_TRUE(resp->ParseFromString(reply_bytes));
  const pb::FieldDescriptor* list_field = resp_desc->FindFieldByName("list_services_response");
  ASSERT_TRUE(resp->GetReflection()->HasField(*resp, list_field));
  const pb::Message& list = resp->GetReflection()->GetMessage(*resp, list_field);
  const pb::FieldDescriptor* service_field = list.GetDescriptor()->FindFieldByName("service");
  std::vector<std::string> names;
  for (int i = 0; i < list.GetReflection()->FieldSize(list, service_field); ++i) {
    const pb::Message& svc = list.GetReflection()->GetRepeatedMessage(list, service_field, i);
    names.push_back(
        svc.GetReflection()->GetString(svc, svc.GetDescriptor()->FindFieldByName("name")));
  }
  EXPECT_NE(std::find(names.begin(), names.end(), "shipctl.v1.ShipControl"), names.end());
  EXPECT_NE(std::find(names.begin(), names.end(), "grpc.health.v1.Health"), names.end());
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
}

// Fetches http://address/metrics: the whole response.
std::string HttpGetMetrics(const std::string& address) {
  return test_support::HttpGet(address, "/metrics").raw;
}

// The value of the first sample line containing every one of `parts`, or -1.
double SampleValue(const std::string& text, const std::vector<std::string>& parts) {
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(start, end - start);
    start = end + 1;
    if (line.empty() || line[0] == '#') continue;
    bool all = true;
    for (const std::string& p : parts) all = all && absl::StrContains(line, p);
    double v = 0;
    if (all && absl::SimpleAtod(line.substr(line.rfind(' ') + 1), &v)) return v;
  }
  return -1;
}

TEST_F(ServiceTest, MetricsCountRpcsSessionsAndSteps) {
  ShipServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  Start(options);
  ASSERT_FALSE(server_->metrics_address().empty());
  const std::string a = MustCreate();
  MustCreate();
  MustStep(StepAt(a, 1));
  MustStep(StepAt(a, 2));
  v1::StepReply reply;
  Step(StepAt(a, 1), &reply);  // FAILED_PRECONDITION
  ASSERT_TRUE(Close(a).ok());
  {
    auto ctx = Ctx();
    auto stream = stub_->Control(ctx.get());
    stream->Write(StepAt("nope", 1));
    stream->Read(&reply);
    stream->Finish();
  }

  const std::string text = HttpGetMetrics(server_->metrics_address());
  ASSERT_TRUE(absl::StrContains(text, "200 OK")) << text;
  EXPECT_EQ(SampleValue(text, {"shipctl_rpcs_total{", "method=\"CreateSession\"", "code=\"OK\""}),
            2);
  EXPECT_EQ(SampleValue(text, {"shipctl_rpcs_total{", "method=\"Step\"", "code=\"OK\""}), 2);
  EXPECT_EQ(
      SampleValue(text, {"shipctl_rpcs_total{", "method=\"Step\"", "code=\"FAILED_PRECONDITION\""}),
      1);
  EXPECT_EQ(SampleValue(text, {"shipctl_rpcs_total{", "method=\"Control\"", "code=\"NOT_FOUND\""}),
            1);
  EXPECT_EQ(
      SampleValue(text, {"shipctl_steps_total{", "transport=\"stream\"", "code=\"NOT_FOUND\""}), 1);
  EXPECT_EQ(SampleValue(text, {"shipctl_rpc_duration_seconds_count{", "method=\"Step\""}), 3);
  EXPECT_EQ(SampleValue(text, {"shipctl_active_sessions "}), 1);
  EXPECT_EQ(SampleValue(text, {"shipctl_open_streams "}), 0);
  EXPECT_GE(SampleValue(text, {"shipctl_solver_failures_total "}), 0);
}

// Right after start, before any observation: our series only (prometheus-cpp's
// Exposer added exposer_* series, one a Summary whose quantiles were NaN until
// its first observation), no NaN, the build info and the process metrics.
TEST_F(ServiceTest, MetricsAtStartAreOursOnlyWithoutNaN) {
  ShipServerOptions options;
  options.metrics_listen = "127.0.0.1:0";
  Start(options);
  const std::string response = HttpGetMetrics(server_->metrics_address());
  ASSERT_TRUE(absl::StrContains(response, "200 OK")) << response;
  const size_t body_start = response.find("\r\n\r\n");
  ASSERT_NE(body_start, std::string::npos);
  const std::string body = response.substr(body_start + 4);
  EXPECT_FALSE(absl::StrContains(body, "exposer_")) << body;
  int samples = 0;
  for (absl::string_view line : absl::StrSplit(body, '\n', absl::SkipEmpty())) {
    if (line[0] == '#') continue;
    ++samples;
    EXPECT_TRUE(absl::StartsWith(line, "shipctl_") || absl::StartsWith(line, "process_")) << line;
    double value = 0;
    ASSERT_TRUE(absl::SimpleAtod(line.substr(line.rfind(' ') + 1), &value)) << line;
    EXPECT_FALSE(std::isnan(value)) << line;
  }
  EXPECT_GT(samples, 0) << body;
  EXPECT_TRUE(absl::StrContains(body, absl::StrCat("shipctl_build_info{git=\"", GitDescribe(),
                                                   "\",version=\"", ProjectVersion(), "\"} 1\n")))
      << body;
  for (const char* name :
       {"process_cpu_seconds_total ", "process_resident_memory_bytes ", "process_open_fds ",
        "process_max_fds ", "process_start_time_seconds ", "process_threads "}) {
    EXPECT_GE(SampleValue(body, {name}), 0) << name;
  }
  EXPECT_GT(SampleValue(body, {"process_resident_memory_bytes "}), 1 << 20);
  // The in-process view (Metrics::TextFormat) carries the build info too.
  EXPECT_TRUE(absl::StrContains(server_->metrics().TextFormat(), "shipctl_build_info{"));
}

TEST(SolverFailureTest, FallbackOrFailedSolveCounts) {
  v1::StepReply reply;
  reply.set_solver_status(v1::SOLVER_STATUS_OPTIMAL);
  EXPECT_FALSE(IsSolverFailure(reply));
  reply.set_solver_status(v1::SOLVER_STATUS_NOT_RUN);
  EXPECT_FALSE(IsSolverFailure(reply));
  reply.set_solver_status(v1::SOLVER_STATUS_INFEASIBLE);
  EXPECT_TRUE(IsSolverFailure(reply));
  reply.set_solver_status(v1::SOLVER_STATUS_ITERATION_LIMIT);
  EXPECT_TRUE(IsSolverFailure(reply));
  reply.set_solver_status(v1::SOLVER_STATUS_OPTIMAL);
  reply.set_fallback(true);
  EXPECT_TRUE(IsSolverFailure(reply));
}

// ---------------------------------------------------------------- addresses, status mapping

TEST(ShipServerAddressTest, PlaintextOnlyOnLoopbackUnlessAllowed) {
  ShipServerOptions options;
  options.listen = "0.0.0.0:0";
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  EXPECT_EQ(server.status().code(), absl::StatusCode::kFailedPrecondition) << server.status();
  options.allow_insecure_remote = true;
  server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_GT((*server)->port(), 0);
  EXPECT_TRUE(absl::StartsWith((*server)->address(), "0.0.0.0:"));
  EXPECT_TRUE((*server)->plaintext_remote());
  options.listen = "127.0.0.1:0";
  options.allow_insecure_remote = false;
  server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  EXPECT_FALSE((*server)->plaintext_remote());
}

TEST(ShipServerAddressTest, BadOptionsAreRejected) {
  ShipServerOptions options;
  options.listen = "127.0.0.1";
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.listen = "127.0.0.1:70000";
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.listen = "127.0.0.1:0";
  options.max_sessions = 0;
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ShipServerAddressTest, PortInUseIsUnavailable) {
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  absl::StatusOr<std::unique_ptr<ShipServer>> first = ShipServer::Start(options);
  ASSERT_TRUE(first.ok()) << first.status();
  options.listen = (*first)->address();
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kUnavailable);
}

TEST(ShipServerAddressTest, LoopbackHosts) {
  EXPECT_TRUE(IsLoopbackHost("localhost"));
  EXPECT_TRUE(IsLoopbackHost("127.0.0.1"));
  EXPECT_TRUE(IsLoopbackHost("127.10.0.3"));
  EXPECT_TRUE(IsLoopbackHost("::1"));
  EXPECT_TRUE(IsLoopbackHost("::ffff:127.0.0.1"));
  EXPECT_FALSE(IsLoopbackHost("0.0.0.0"));
  EXPECT_FALSE(IsLoopbackHost("::"));
  EXPECT_FALSE(IsLoopbackHost("10.0.0.1"));
  EXPECT_FALSE(IsLoopbackHost("example.com"));
  EXPECT_FALSE(IsLoopbackHost(""));
}

TEST(ShipServerAddressTest, SplitHostPort) {
  std::string host;
  int port = -1;
  ASSERT_TRUE(SplitHostPort("127.0.0.1:50051", &host, &port).ok());
  EXPECT_EQ(host, "127.0.0.1");
  EXPECT_EQ(port, 50051);
  ASSERT_TRUE(SplitHostPort("[::1]:0", &host, &port).ok());
  EXPECT_EQ(host, "::1");
  EXPECT_EQ(port, 0);
  EXPECT_FALSE(SplitHostPort("::1:80", &host, &port).ok());
  EXPECT_FALSE(SplitHostPort(":80", &host, &port).ok());
  EXPECT_FALSE(SplitHostPort("host:", &host, &port).ok());
  EXPECT_FALSE(SplitHostPort("host:-1", &host, &port).ok());
  EXPECT_FALSE(SplitHostPort("[::1]80", &host, &port).ok());
}

TEST(StatusMappingTest, CodeForCodeWithMessage) {
  for (int code = 0; code <= 16; ++code) {
    const absl::Status s(static_cast<absl::StatusCode>(code), code == 0 ? "" : "what went wrong");
    const grpc::Status g = ToGrpcStatus(s);
    EXPECT_EQ(static_cast<int>(g.error_code()), code);
    EXPECT_EQ(g.error_message(), code == 0 ? "" : "what went wrong");
    EXPECT_EQ(FromGrpcStatus(g), s);
  }
  EXPECT_EQ(ToGrpcStatus(absl::Status(static_cast<absl::StatusCode>(42), "x")).error_code(),
            grpc::StatusCode::UNKNOWN);
}

}  // namespace
}  // namespace shipctl
