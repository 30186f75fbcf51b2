// A long step (the GA at its largest) stalls only its own session: the
// listings, the snapshot writer and the drain of a shutdown do not wait for
// it, and a step whose client has gone stops early. In process, on
// 127.0.0.1 port 0, through the raw gRPC stub (exact deadlines, no retries).
//
// The long session asks for the most GA work the server accepts: 6,000
// evaluations at N = Nc = 200 (seconds a step) if admitted, else a
// configuration at the cost cap with N = Nc = 50 (at N = 200 the prediction
// and QP set-up before the GA alone take seconds under ThreadSanitizer).
#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/temp_dir.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using ::shipctl::test_support::TempDir;

v1::CreateSessionRequest GaSession(int horizon, int population, int generations) {
  v1::CreateSessionRequest req;
  v1::ControllerConfig* c = req.mutable_config();
  c->set_sample_time_s(2);  // the step's own compute budget: 2 s
  v1::MpcConfig* m = c->mutable_mpc();
  m->set_solver(v1::SOLVER_KIND_GA);
  m->set_horizon(horizon);
  m->set_control_horizon(horizon);
  m->mutable_ga()->set_population(population);
  m->mutable_ga()->set_generations(generations);
  m->mutable_rate_max()->set_surge_n(50);
  m->mutable_rate_max()->set_yaw_nm(20);
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(5000);
  line->set_speed_mps(4);
  req.mutable_initial_pose();
  return req;
}

v1::CreateSessionRequest SmallSession() {
  v1::CreateSessionRequest req;
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(1000);
  line->set_speed_mps(4);
  req.mutable_initial_pose();
  return req;
}

v1::StepRequest StepAt(const std::string& id, uint64_t k) {
  return test_support::StepOnLine(id, k, {.sample_time_s = 2, .y_m = 0.3});
}

// The parameter is ShipServerOptions::threads: the steps run on gRPC's
// callback threads (0) or on the server's workers.
class LongStepTest : public ::testing::TestWithParam<int> {
 protected:
  void Start(ShipServerOptions options = {}) {
    options.listen = "127.0.0.1:0";
    options.threads = GetParam();
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    stub_ = v1::ShipControl::NewStub(
        grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  }

  static void SetDeadline(grpc::ClientContext* ctx, absl::Duration d) {
    ctx->set_deadline(std::chrono::system_clock::now() + absl::ToChronoNanoseconds(d));
  }

  std::string Create(const v1::CreateSessionRequest& req, grpc::Status* status = nullptr) {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, absl::Seconds(20));
    v1::CreateSessionResponse resp;
    grpc::Status s = stub_->CreateSession(&ctx, req, &resp);
    if (status != nullptr) *status = s;
    return s.ok() ? resp.session_id() : "";
  }

  // The most expensive GA session the server accepts (see the file comment).
  std::string CreateLongSession() {
    grpc::Status s;
    std::string id = Create(GaSession(200, 200, 30), &s);
    if (s.error_code() == grpc::StatusCode::INVALID_ARGUMENT)
      id = Create(GaSession(50, 60, 65), &s);
    EXPECT_TRUE(s.ok()) << s.error_message();
    return id;
  }

  grpc::Status Step(const v1::StepRequest& req, v1::StepReply* reply,
                    absl::Duration deadline = absl::Seconds(60)) {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, deadline);
    return stub_->Step(&ctx, req, reply);
  }

  // Runs one step of `id` on a thread and waits until it has been running for
  // a while (so it holds its session).
  std::thread StartLongStep(const std::string& id, uint64_t seq) {
    std::thread t([this, id, seq] {
      v1::StepReply reply;
      Step(StepAt(id, seq), &reply).IgnoreError();  // may be cut by a shutdown
    });
    absl::SleepFor(absl::Milliseconds(300));
    return t;
  }

  std::unique_ptr<ShipServer> server_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

TEST_P(LongStepTest, ListingsAndSnapshotsDoNotWaitForALongStep) {
  TempDir dir("long_step_test");
  ShipServerOptions options;
  options.state_dir = dir.path();
  options.snapshot_interval = absl::Milliseconds(50);
  Start(options);
  const std::string other = Create(SmallSession());
  ASSERT_FALSE(other.empty());
  v1::StepReply reply;
  ASSERT_TRUE(Step(StepAt(other, 0), &reply).ok());
  const std::string slow = CreateLongSession();
  ASSERT_FALSE(slow.empty());

  std::thread step = StartLongStep(slow, 0);
  {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, absl::Seconds(2));
    v1::ListSessionsResponse list;
    const grpc::Status s = stub_->ListSessions(&ctx, {}, &list);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    EXPECT_EQ(list.sessions_size(), 2);
  }
  {
    grpc::ClientContext ctx;
    SetDeadline(&ctx, absl::Seconds(2));
    v1::GetSessionRequest get;
    get.set_session_id(slow);
    v1::SessionInfo info;
    const grpc::Status s = stub_->GetSession(&ctx, get, &info);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
  }
  // The other session's next step reaches its file while the long one runs.
  // (With two workers it is the second: the GetSession just answered must not
  // still hold its worker.)
  {
    const grpc::Status s = Step(StepAt(other, 1), &reply);
    ASSERT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
  }
  const std::string file = dir.path() + "/" + other + ".snapshot";
  const absl::Time until = absl::Now() + absl::Seconds(2);
  bool written = false;
  while (!written && absl::Now() < until) {
    std::ifstream in(file, std::ios::binary);
    std::stringstream bytes;
    bytes << in.rdbuf();
    v1::SessionSnapshot snap;
    written = snap.ParseFromString(bytes.str()) && snap.steps() == 2;
    if (!written) absl::SleepFor(absl::Milliseconds(10));
  }
  EXPECT_TRUE(written) << "no snapshot round finished while a step was running";
  step.join();
}

TEST_P(LongStepTest, TheDrainDeadlineHoldsWithALongStepRunning) {
  TempDir dir("long_step_test");
  ShipServerOptions options;
  options.state_dir = dir.path();
  Start(options);
  const std::string slow = CreateLongSession();
  ASSERT_FALSE(slow.empty());
  std::thread step = StartLongStep(slow, 0);
  const absl::Time start = absl::Now();
  server_->Shutdown(absl::Seconds(1));
  const absl::Duration took = absl::Now() - start;
  step.join();
  std::printf("Shutdown(1 s) with a long step running took %s\n",
              absl::FormatDuration(took).c_str());
  // The bound: the drain deadline, to within 1 s.
  EXPECT_LE(took, absl::Seconds(2)) << absl::FormatDuration(took);
}

TEST_P(LongStepTest, AStepWhoseClientHasGoneStopsEarly) {
  Start();
  // At the cost cap: 0.1-0.5 s a step in an optimised build on the 2-core
  // VM, more under sanitizers; the client waits 20 ms.
  const std::string slow = Create(GaSession(50, 60, 65));
  ASSERT_FALSE(slow.empty());
  bool cut = false;
  // A request handled only after its deadline is not processed at all (and
  // the retry below would then run the whole step): try a few times.
  for (uint64_t seq = 0; seq < 5 && !cut; ++seq) {
    v1::StepReply reply;
    const grpc::Status late = Step(StepAt(slow, seq), &reply, absl::Milliseconds(20));
    // The server's budget ends at the client's deadline, so its (cut) reply
    // may still arrive in time; then it must be the GA's best so far.
    if (late.ok()) {
      EXPECT_LT(reply.solver_iterations(), 65u) << reply.compute_time_us() << " us";
    } else {
      EXPECT_EQ(late.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << late.error_message();
    }
    // The retry of the same seq returns what the server did with it.
    const grpc::Status retry = Step(StepAt(slow, seq), &reply);
    ASSERT_TRUE(retry.ok()) << retry.error_message();
    cut = reply.solver_iterations() < 65;
  }
  EXPECT_TRUE(cut) << "the GA ran all its generations for a client that had gone";
}

INSTANTIATE_TEST_SUITE_P(Threads, LongStepTest, ::testing::Values(0, 2),
                         [](const ::testing::TestParamInfo<int>& info) {
                           return info.param == 0 ? std::string("CallbackThreads")
                                                  : "Workers" + std::to_string(info.param);
                         });

}  // namespace
}  // namespace shipctl
