// The real ship_server and ship_health_probe binaries: start on port 0 with
// --port_file, probe health, SIGTERM in the middle of a Control stream, and
// check the graceful shutdown (NOT_SERVING / refused, UNAVAILABLE on the
// stream, exit 0 within the drain deadline).
#include <fcntl.h>
#include <sys/stat.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/json.h"
#include "tests/testing/requests.h"
#include "tests/testing/server_process.h"

#ifndef SHIPCTL_SHIP_SERVER_BIN
#error "SHIPCTL_SHIP_SERVER_BIN must be defined (tests/cmake/server_binary.cmake)"
#endif
#ifndef SHIPCTL_HEALTH_PROBE_BIN
#error "SHIPCTL_HEALTH_PROBE_BIN must be defined (tests/cmake/server_binary.cmake)"
#endif

extern char** environ;

namespace shipctl {
namespace {

using Clock = std::chrono::steady_clock;

using test_support::RunToExit;
using test_support::WaitFor;
using test_support::StraightLineCreate;

v1::StepRequest StepAt(const std::string& id, uint64_t k) { return test_support::StepOnLine(id, k); }

std::unique_ptr<grpc::ClientContext> Ctx(int seconds = 20) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

// ship_server as a child process (tests/testing/server_process.h).
class ServerProcess : public test_support::ServerProcess {
 public:
  explicit ServerProcess(const std::string& name, std::vector<std::string> extra = {},
                         rlim_t nofile = 0)
      : test_support::ServerProcess(SHIPCTL_SHIP_SERVER_BIN, name, std::move(extra), nofile) {}
};
using test_support::ReadFile;
using test_support::TempPath;

grpc::health::v1::HealthCheckResponse::ServingStatus Health(
    const std::shared_ptr<grpc::Channel>& channel, grpc::Status* status) {
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::health::v1::HealthCheckResponse resp;
  *status = stub->Check(Ctx(5).get(), grpc::health::v1::HealthCheckRequest(), &resp);
  return resp.status();
}

TEST(ServerBinaryTest, SigtermMidStreamDrainsAndExitsZero) {
  ServerProcess server("sigterm", {"--drain_deadline_s=5"});
  ASSERT_GT(server.pid(), 0);
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  EXPECT_TRUE(absl::StrContains(server.Log(), R"("msg":"listening","address":")" + address))
      << server.Log();

  const std::string probe_log = TempPath("probe.log");
  EXPECT_EQ(RunToExit({SHIPCTL_HEALTH_PROBE_BIN, "--server=" + address}, probe_log), 0)
      << ReadFile(probe_log);
  EXPECT_EQ(
      RunToExit({SHIPCTL_HEALTH_PROBE_BIN, "--server=" + address, "--service=shipctl.v1.ShipControl"},
                probe_log),
      0)
      << ReadFile(probe_log);
  EXPECT_TRUE(absl::StrContains(ReadFile(probe_log), "SERVING"));

  auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  auto stub = v1::ShipControl::NewStub(channel);
  v1::CreateSessionResponse created;
  grpc::Status s = stub->CreateSession(Ctx().get(), StraightLineCreate(), &created);
  ASSERT_TRUE(s.ok()) << s.error_message();

  auto ctx = Ctx(60);
  auto stream = stub->Control(ctx.get());
  uint64_t k = 1;
  v1::StepReply reply;
  for (; k <= 3; ++k) {
    ASSERT_TRUE(stream->Write(StepAt(created.session_id(), k)));
    ASSERT_TRUE(stream->Read(&reply));
  }

  const auto sigterm_at = Clock::now();
  server.Signal(SIGTERM);
  // Keep stepping like a live client: each step either completes or the
  // stream ends, which must be with UNAVAILABLE.
  bool ended = false;
  for (; k <= 10000 && !ended; ++k) {
    ended = !stream->Write(StepAt(created.session_id(), k)) || !stream->Read(&reply);
    if (!ended) {
      EXPECT_EQ(reply.seq(), k);
    }
  }
  ASSERT_TRUE(ended);
  s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();

  // No longer serving: NOT_SERVING, or not answering at all.
  grpc::Status hs;
  const auto health = Health(channel, &hs);
  EXPECT_TRUE(!hs.ok() || health == grpc::health::v1::HealthCheckResponse::NOT_SERVING) << health;

  const int status = server.Wait(std::chrono::seconds(5 + 10));
  ASSERT_NE(status, -1) << "ship_server did not exit\n" << server.Log();
  EXPECT_TRUE(WIFEXITED(status)) << status;
  EXPECT_EQ(WEXITSTATUS(status), 0) << server.Log();
  // Nothing in flight was left hanging, so the drain should not have needed
  // its deadline; the bound above is generous, this one is informative.
  RecordProperty("shutdown_ms",
                 static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(
                                      Clock::now() - sigterm_at)
                                      .count()));
  EXPECT_TRUE(absl::StrContains(server.Log(), "stopped")) << server.Log();
  // The port file is removed on exit, and the probe now fails.
  EXPECT_TRUE(ReadFile(server.port_file()).empty());
  EXPECT_NE(RunToExit({SHIPCTL_HEALTH_PROBE_BIN, "--server=" + address, "--timeout_s=1"}, probe_log),
            0);
  std::remove(probe_log.c_str());
}

TEST(ServerBinaryTest, IdleStreamDoesNotHoldShutdownPastTheDeadline) {
  ServerProcess server("idle", {"--drain_deadline_s=1"});
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  auto stub =
      v1::ShipControl::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  v1::CreateSessionResponse created;
  ASSERT_TRUE(stub->CreateSession(Ctx().get(), StraightLineCreate(), &created).ok());
  auto ctx = Ctx(60);
  auto stream = stub->Control(ctx.get());
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(StepAt(created.session_id(), 1)));
  ASSERT_TRUE(stream->Read(&reply));

  // The client goes quiet with its stream open; the server must still exit.
  server.Signal(SIGTERM);
  const int status = server.Wait(std::chrono::seconds(1 + 10));
  ASSERT_NE(status, -1) << "ship_server did not exit\n" << server.Log();
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << server.Log();
  // At the deadline gRPC cancels what is left: UNAVAILABLE for the client.
  EXPECT_FALSE(stream->Read(&reply));
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
}

TEST(ServerBinaryTest, RefusesPlaintextOnNonLoopback) {
  const std::string log = TempPath("remote.log");
  std::remove(log.c_str());
  EXPECT_NE(RunToExit({SHIPCTL_SHIP_SERVER_BIN, "--listen=0.0.0.0:0"}, log), 0);
  EXPECT_TRUE(absl::StrContains(ReadFile(log), "non-loopback")) << ReadFile(log);
  std::remove(log.c_str());

  // Allowed explicitly: it serves, with a warning.
  ServerProcess server("remote", {"--listen=0.0.0.0:0", "--allow_insecure_remote"});
  ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
  EXPECT_TRUE(absl::StrContains(server.Log(), R"("level":"warn")")) << server.Log();
  EXPECT_TRUE(absl::StrContains(server.Log(), "serving plaintext")) << server.Log();
  server.Signal(SIGTERM);
  const int status = server.Wait(std::chrono::seconds(15));
  ASSERT_NE(status, -1);
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

TEST(ServerBinaryTest, ProbeFailsWithoutServer) {
  // A port nobody listens on: bind one with a server, stop it, then probe.
  std::string address;
  {
    ServerProcess server("gone");
    address = server.WaitForAddress();
    ASSERT_FALSE(address.empty());
    server.Signal(SIGINT);  // SIGINT works like SIGTERM
    const int status = server.Wait(std::chrono::seconds(15));
    ASSERT_NE(status, -1);
    EXPECT_EQ(WEXITSTATUS(status), 0);
  }
  const std::string log = TempPath("probe_gone.log");
  EXPECT_EQ(RunToExit({SHIPCTL_HEALTH_PROBE_BIN, "--server=" + address, "--timeout_s=0.5"}, log), 1)
      << ReadFile(log);
  std::remove(log.c_str());
}

// The records of a log, each parsed as JSON; a line that is not valid JSON
// fails the test.
// (tests/testing/json.h, not google.protobuf.Struct: this test also runs
// under TSan, where Struct's map crashes against Debian's libprotobuf.)
using test_support::Json;
std::vector<Json> JsonRecords(const std::string& log) {
  std::vector<Json> records;
  for (absl::string_view line : absl::StrSplit(log, '\n', absl::SkipEmpty())) {
    std::optional<Json> record = Json::Parse(std::string(line));
    EXPECT_TRUE(record.has_value() && record->kind == Json::Kind::kObject)
        << "not a JSON object line: " << line;
    if (record.has_value()) records.push_back(*std::move(record));
  }
  return records;
}

std::string Str(const Json& record, const std::string& key) { return record[key].string; }

// The access records ("msg":"rpc") of `method` with final `code`.
std::vector<Json> AccessRecords(const std::vector<Json>& records, const std::string& method,
                                const std::string& code) {
  std::vector<Json> out;
  for (const auto& r : records) {
    if (Str(r, "msg") == "rpc" && Str(r, "method") == method && Str(r, "code") == code) {
      out.push_back(r);
    }
  }
  return out;
}

std::unique_ptr<grpc::ClientContext> WithToken(const std::string& token) {
  auto ctx = Ctx();
  ctx->AddMetadata("authorization", "Bearer " + token);
  return ctx;
}

// Not on a terminal, the server logs JSON lines; with --access_log=- every
// call adds a record naming its method, session, principal, code and
// latency; no token ever appears, whether accepted or refused.
TEST(ServerBinaryTest, LogsAreJsonLinesWithAnAccessRecordPerCallAndNoToken) {
  const std::string good = "good-token-0123456789abcdef";
  const std::string bad = "wrong-token-0123456789abcdef";
  const std::string tokens = TempPath("access.tokens");
  {
    std::ofstream out(tokens);
    out << good << " alice\n";
  }
  ASSERT_EQ(chmod(tokens.c_str(), 0600), 0);
  ServerProcess server("access", {"--tokens_file=" + tokens, "--access_log=-"});
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  auto stub =
      v1::ShipControl::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));

  v1::CreateSessionResponse created;
  ASSERT_TRUE(stub->CreateSession(WithToken(good).get(), StraightLineCreate(), &created).ok());
  const std::string id = created.session_id();
  v1::StepReply reply;
  ASSERT_TRUE(stub->Step(WithToken(good).get(), StepAt(id, 1), &reply).ok());
  EXPECT_EQ(stub->Step(WithToken(bad).get(), StepAt(id, 2), &reply).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
  v1::GetSessionRequest get;
  get.set_session_id("no-such-session");
  v1::SessionInfo info;
  EXPECT_EQ(stub->GetSession(WithToken(good).get(), get, &info).error_code(),
            grpc::StatusCode::NOT_FOUND);
  {
    auto ctx = WithToken(good);
    auto stream = stub->Control(ctx.get());
    for (uint64_t k = 2; k <= 4; ++k) {
      ASSERT_TRUE(stream->Write(StepAt(id, k)));
      ASSERT_TRUE(stream->Read(&reply));
    }
    stream->WritesDone();
    EXPECT_TRUE(stream->Finish().ok());
  }
  server.Signal(SIGTERM);
  ASSERT_NE(server.Wait(std::chrono::seconds(15)), -1) << server.Log();

  const std::string log = server.Log();
  EXPECT_FALSE(absl::StrContains(log, good)) << log;
  EXPECT_FALSE(absl::StrContains(log, bad)) << log;
  const std::vector<Json> records = JsonRecords(log);
  ASSERT_FALSE(records.empty()) << log;
  for (const auto& r : records) {
    EXPECT_EQ(Str(r, "logger"), "ship_server");
    EXPECT_FALSE(Str(r, "ts").empty());
    EXPECT_TRUE(Str(r, "level") == "info" || Str(r, "level") == "warn") << Str(r, "level");
    EXPECT_FALSE(Str(r, "msg").empty());
  }

  const auto create = AccessRecords(records, "CreateSession", "OK");
  ASSERT_EQ(create.size(), 1u) << log;
  EXPECT_EQ(Str(create[0], "session"), id);
  EXPECT_EQ(Str(create[0], "principal"), "alice");
  EXPECT_TRUE(absl::StartsWith(Str(create[0], "peer"), "ipv4:127.0.0.1:")) << Str(create[0], "peer");
  ASSERT_EQ(create[0]["latency_ms"].kind, Json::Kind::kNumber);
  EXPECT_GE(create[0]["latency_ms"].number, 0.0);

  const auto step = AccessRecords(records, "Step", "OK");
  ASSERT_EQ(step.size(), 1u) << log;
  EXPECT_EQ(Str(step[0], "session"), id);
  const auto refused = AccessRecords(records, "Step", "UNAUTHENTICATED");
  ASSERT_EQ(refused.size(), 1u) << log;
  EXPECT_EQ(Str(refused[0], "principal"), "");
  EXPECT_EQ(Str(refused[0], "error"), "invalid bearer token");
  const auto missing = AccessRecords(records, "GetSession", "NOT_FOUND");
  ASSERT_EQ(missing.size(), 1u) << log;
  EXPECT_EQ(Str(missing[0], "session"), "no-such-session");
  const auto stream = AccessRecords(records, "Control", "OK");
  ASSERT_EQ(stream.size(), 1u) << log;
  EXPECT_EQ(Str(stream[0], "session"), id);
  EXPECT_EQ(stream[0]["steps"].number, 3);
  std::remove(tokens.c_str());
}

// --log_level drops what is below it; --log_format=text is for people; a bad
// value is a usage error (exit 2) that names the choices.
TEST(ServerBinaryTest, LogLevelAndFormatFlags) {
  {
    ServerProcess server("warn_only", {"--log_level=warn"});
    ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
    server.Signal(SIGTERM);
    ASSERT_NE(server.Wait(std::chrono::seconds(15)), -1);
    EXPECT_FALSE(absl::StrContains(server.Log(), "listening")) << server.Log();
  }
  {
    ServerProcess server("text", {"--log_format=text"});
    const std::string address = server.WaitForAddress();
    ASSERT_FALSE(address.empty()) << server.Log();
    server.Signal(SIGTERM);
    ASSERT_NE(server.Wait(std::chrono::seconds(15)), -1);
    const std::regex listening("\\d{4}-\\d\\d-\\d\\dT[0-9:.]+Z INFO  ship_server: listening address=" +
                               address + " transport=plaintext .*");
    bool found = false;
    for (absl::string_view line : absl::StrSplit(server.Log(), '\n', absl::SkipEmpty())) {
      EXPECT_FALSE(absl::StartsWith(line, "{")) << line;
      found = found || std::regex_match(std::string(line), listening);
    }
    EXPECT_TRUE(found) << server.Log();
  }
  const std::string log = TempPath("bad_level.log");
  std::remove(log.c_str());
  EXPECT_EQ(RunToExit({SHIPCTL_SHIP_SERVER_BIN, "--log_level=loud"}, log), 2);
  EXPECT_TRUE(absl::StrContains(ReadFile(log), "unknown log level 'loud' (debug, info, warn, error)"))
      << ReadFile(log);
  std::remove(log.c_str());
}

}  // namespace
}  // namespace shipctl
