// The real ship_server and ship_health_probe binaries: start on port 0 with
// --port_file, probe health, SIGTERM in the middle of a Control stream, and
// check the graceful shutdown (NOT_SERVING / refused, UNAVAILABLE on the
// stream, exit 0 within the drain deadline).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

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

std::string TempPath(const std::string& name) {
  const char* dir = std::getenv("TMPDIR");
  return absl::StrCat(dir != nullptr ? dir : "/tmp", "/shipctl_", getpid(), "_", name);
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Starts `argv` with stdout and stderr appended to `log`.
pid_t Spawn(const std::vector<std::string>& argv, const std::string& log) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_addopen(&actions, 2, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0].c_str(), &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return rc == 0 ? pid : -1;
}

// Waits up to `limit` for `pid`; returns its wait status, or -1 on timeout.
int WaitFor(pid_t pid, std::chrono::milliseconds limit) {
  const auto end = Clock::now() + limit;
  while (Clock::now() < end) {
    int status = 0;
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) return status;
    if (r < 0) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return -1;
}

// Runs a program to completion; its exit code, or -1.
int RunToExit(const std::vector<std::string>& argv, const std::string& log) {
  const pid_t pid = Spawn(argv, log);
  if (pid < 0) return -1;
  const int status = WaitFor(pid, std::chrono::seconds(30));
  if (status == -1) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

using test_support::StraightLineCreate;

v1::StepRequest StepAt(const std::string& id, uint64_t k) { return test_support::StepOnLine(id, k); }

std::unique_ptr<grpc::ClientContext> Ctx(int seconds = 20) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(seconds));
  return ctx;
}

// A ship_server child process on a free loopback port.
class ServerProcess {
 public:
  explicit ServerProcess(const std::string& name, std::vector<std::string> extra = {})
      : port_file_(TempPath(name + ".port")), log_(TempPath(name + ".log")) {
    std::remove(port_file_.c_str());
    std::remove(log_.c_str());
    std::vector<std::string> argv = {SHIPCTL_SHIP_SERVER_BIN, "--listen=127.0.0.1:0",
                                     "--port_file=" + port_file_};
    argv.insert(argv.end(), extra.begin(), extra.end());
    pid_ = Spawn(argv, log_);
  }
  ~ServerProcess() {
    if (pid_ > 0 && !reaped_) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    std::remove(port_file_.c_str());
    std::remove(log_.c_str());
  }

  // Waits (bounded) for the port file; the bound HOST:PORT or "".
  std::string WaitForAddress() {
    for (int i = 0; i < 3000 && pid_ > 0; ++i) {
      std::string text = ReadFile(port_file_);
      if (absl::EndsWith(text, "\n")) return std::string(absl::StripTrailingAsciiWhitespace(text));
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return "";
  }
  void Signal(int sig) { kill(pid_, sig); }
  int Wait(std::chrono::milliseconds limit) {
    const int status = WaitFor(pid_, limit);
    if (status != -1) reaped_ = true;
    return status;
  }
  std::string Log() const { return ReadFile(log_); }
  const std::string& port_file() const { return port_file_; }
  pid_t pid() const { return pid_; }

 private:
  const std::string port_file_;
  const std::string log_;
  pid_t pid_ = -1;
  bool reaped_ = false;
};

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
  EXPECT_TRUE(absl::StrContains(server.Log(), "ship_server listening on " + address))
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
  EXPECT_TRUE(absl::StrContains(server.Log(), "WARNING: serving plaintext")) << server.Log();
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

}  // namespace
}  // namespace shipctl
