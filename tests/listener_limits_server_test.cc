// The real ship_server binary against what a network can throw at its
// listener before any authentication: a flood of idle TCP connections at a
// low open-file limit, connections beyond --max_connections, connections
// that never finish their handshake, health Watch streams beyond
// --max_health_watchers; and SIGTERM with idle clients connected. Also the
// start-up hardening checks (tokens file mode, non-loopback metrics) and the
// shipped Kubernetes config against the binary's flags.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"
#include "tests/testing/server_process.h"

#ifndef SHIPCTL_SHIP_SERVER_BIN
#error "SHIPCTL_SHIP_SERVER_BIN must be defined (tests/cmake/server_binary.cmake)"
#endif

extern char** environ;

namespace shipctl {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::seconds;

// ship_server as a child process (tests/testing/server_process.h).
class ServerProcess : public test_support::ServerProcess {
 public:
  explicit ServerProcess(const std::string& name, std::vector<std::string> extra = {},
                         rlim_t nofile = 0)
      : test_support::ServerProcess(SHIPCTL_SHIP_SERVER_BIN, name, std::move(extra), nofile) {}
};
using test_support::ReadFile;
using test_support::TempPath;
using test_support::Spawn;
using test_support::WaitFor;

using test_support::StraightLineCreate;

std::unique_ptr<grpc::ClientContext> Ctx(milliseconds timeout) {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(std::chrono::system_clock::now() + timeout);
  return ctx;
}

// A fresh client (own channel, so no connection is reused) creates a session
// and steps it; true once that worked.
bool ServeOneClient(const std::string& address, milliseconds timeout) {
  grpc::ChannelArguments args;
  args.SetInt("grpc.use_local_subchannel_pool", 1);  // a new connection
  auto stub = v1::ShipControl::NewStub(
      grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
  v1::CreateSessionResponse created;
  if (!stub->CreateSession(Ctx(timeout).get(), StraightLineCreate(), &created).ok()) return false;
  v1::StepRequest step;
  step.set_session_id(created.session_id());
  step.set_seq(1);
  step.set_t_s(0.5);
  v1::StepReply reply;
  return stub->Step(Ctx(timeout).get(), step, &reply).ok();
}

int ConnectRaw(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// Whether the server closed (or reset) the connection within `limit`.
bool ClosedByPeer(int fd, milliseconds limit) {
  pollfd p{fd, POLLIN, 0};
  if (poll(&p, 1, static_cast<int>(limit.count())) <= 0) return false;
  char buf[256];
  for (;;) {
    const ssize_t n = recv(fd, buf, sizeof(buf), MSG_DONTWAIT);
    if (n == 0) return true;
    if (n < 0) return errno != EAGAIN && errno != EWOULDBLOCK;
    // Bytes (e.g. a TLS or HTTP/2 frame): keep reading until EOF.
    if (poll(&p, 1, static_cast<int>(limit.count())) <= 0) return false;
  }
}

TEST(ListenerLimitsTest, FloodOfIdleConnectionsAtALowFdLimitDoesNotKillTheListener) {
  // The flood needs ~1000 descriptors here; take what this process may.
  rlimit own{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &own), 0);
  if (own.rlim_cur < own.rlim_max) {
    own.rlim_cur = own.rlim_max;
    setrlimit(RLIMIT_NOFILE, &own);
  }
  const int flood = static_cast<int>(std::min<rlim_t>(1000, own.rlim_cur - 64));
  ASSERT_GE(flood, 400) << "open-file limit too low for the flood: " << own.rlim_cur;

  ServerProcess server("flood", {}, /*nofile=*/256);
  const int port = server.port();
  ASSERT_GT(port, 0) << server.Log();
  const std::string address = absl::StrCat("127.0.0.1:", port);
  ASSERT_TRUE(ServeOneClient(address, seconds(10))) << server.Log();

  std::vector<int> sockets;
  for (int i = 0; i < flood; ++i) {
    const int fd = socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    ASSERT_GE(fd, 0) << i;
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));  // EINPROGRESS
    sockets.push_back(fd);
  }
  // Let the server take (and refuse) them all, idle.
  std::this_thread::sleep_for(seconds(2));
  // Never silently dead: alive, or gone with a non-zero status.
  const int during = server.Wait(milliseconds(0));
  if (during != -1) {
    EXPECT_FALSE(WIFEXITED(during) && WEXITSTATUS(during) == 0) << server.Log();
    FAIL() << "ship_server exited during the flood (status " << during << ")\n" << server.Log();
  }
  for (int fd : sockets) close(fd);

  const auto flood_ended = Clock::now();
  bool served = false;
  while (!served && Clock::now() - flood_ended < seconds(5)) {
    served = ServeOneClient(address, milliseconds(500));
  }
  const auto recovery_ms =
      std::chrono::duration_cast<milliseconds>(Clock::now() - flood_ended).count();
  RecordProperty("recovery_ms", static_cast<int>(recovery_ms));
  EXPECT_TRUE(served) << "no client served within 5 s of the flood's end\n" << server.Log();
  EXPECT_FALSE(server.Exited()) << server.Log();
  EXPECT_TRUE(absl::StrContains(server.Log(), "refused at --max_connections")) << server.Log();
  EXPECT_FALSE(absl::StrContains(server.Log(), "Failed accept4")) << server.Log();

  server.Signal(SIGTERM);
  const int status = server.Wait(seconds(15));
  ASSERT_NE(status, -1) << server.Log();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status << "\n" << server.Log();
}

TEST(ListenerLimitsTest, ConnectionsBeyondTheCapAreResetAndTheCapFreesUp) {
  ServerProcess server("cap", {"--max_connections=4"});
  const int port = server.port();
  ASSERT_GT(port, 0) << server.Log();
  std::vector<int> held;
  for (int i = 0; i < 4; ++i) {
    const int fd = ConnectRaw(port);
    ASSERT_GE(fd, 0);
    held.push_back(fd);
  }
  // Handed over in order: give the listener a moment to take the four.
  std::this_thread::sleep_for(milliseconds(300));
  const int extra = ConnectRaw(port);
  ASSERT_GE(extra, 0);  // the kernel completes it; the server then resets it
  EXPECT_TRUE(ClosedByPeer(extra, seconds(3)));
  close(extra);
  // The four are not closed by the cap (only by the handshake timeout, 10 s).
  for (int fd : held) EXPECT_FALSE(ClosedByPeer(fd, milliseconds(0)));
  for (int fd : held) close(fd);
  const auto freed = Clock::now();
  bool served = false;
  while (!served && Clock::now() - freed < seconds(5)) {
    served = ServeOneClient(absl::StrCat("127.0.0.1:", port), milliseconds(500));
  }
  EXPECT_TRUE(served) << server.Log();
  EXPECT_TRUE(absl::StrContains(server.Log(), R"("msg":"connection cap","max_connections":4,)"))
      << server.Log();
}

TEST(ListenerLimitsTest, AConnectionThatNeverSendsItsPrefaceIsClosed) {
  ServerProcess server("handshake", {"--handshake_timeout_s=0.5"});
  const int port = server.port();
  ASSERT_GT(port, 0) << server.Log();
  const int fd = ConnectRaw(port);
  ASSERT_GE(fd, 0);
  const auto start = Clock::now();
  EXPECT_TRUE(ClosedByPeer(fd, seconds(10)));
  RecordProperty("closed_after_ms",
                 static_cast<int>(
                     std::chrono::duration_cast<milliseconds>(Clock::now() - start).count()));
  close(fd);
}

grpc::health::v1::HealthCheckRequest AllServices() { return {}; }

TEST(ListenerLimitsTest, HealthWatchStreamsAreCapped) {
  ServerProcess server("watch", {"--max_health_watchers=3", "--drain_deadline_s=20"});
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  auto stub = grpc::health::v1::Health::NewStub(channel);

  struct Watch {
    std::unique_ptr<grpc::ClientContext> ctx;
    std::unique_ptr<grpc::ClientReader<grpc::health::v1::HealthCheckResponse>> reader;
  };
  std::vector<Watch> watches;
  for (int i = 0; i < 3; ++i) {
    Watch w{Ctx(seconds(60)), nullptr};
    w.reader = stub->Watch(w.ctx.get(), AllServices());
    grpc::health::v1::HealthCheckResponse first;
    ASSERT_TRUE(w.reader->Read(&first)) << i;
    EXPECT_EQ(first.status(), grpc::health::v1::HealthCheckResponse::SERVING);
    watches.push_back(std::move(w));
  }
  {
    auto ctx = Ctx(seconds(10));
    auto reader = stub->Watch(ctx.get(), AllServices());
    grpc::health::v1::HealthCheckResponse response;
    EXPECT_FALSE(reader->Read(&response)) << "a fourth Watch was served";
    const grpc::Status s = reader->Finish();
    EXPECT_EQ(s.error_code(), grpc::StatusCode::CANCELLED) << s.error_message();
  }
  // Check is not a Watch: still answered.
  grpc::health::v1::HealthCheckResponse checked;
  EXPECT_TRUE(stub->Check(Ctx(seconds(5)).get(), AllServices(), &checked).ok());

  // One ends: a new Watch fits again.
  watches.back().ctx->TryCancel();
  watches.back().reader->Finish().IgnoreError();
  watches.pop_back();
  bool watched = false;
  for (int attempt = 0; attempt < 50 && !watched; ++attempt) {
    auto ctx = Ctx(seconds(5));
    auto reader = stub->Watch(ctx.get(), AllServices());
    grpc::health::v1::HealthCheckResponse response;
    watched = reader->Read(&response);
    if (watched) {
      ctx->TryCancel();
    } else {
      std::this_thread::sleep_for(milliseconds(20));
    }
    reader->Finish().IgnoreError();
  }
  EXPECT_TRUE(watched);

  // Open Watch streams do not hold the drain: SIGTERM exits long before the
  // 20 s deadline, and the watchers learn NOT_SERVING or see the stream end.
  const auto sigterm_at = Clock::now();
  server.Signal(SIGTERM);
  const int status = server.Wait(seconds(10));
  ASSERT_NE(status, -1) << "ship_server still draining 10 s after SIGTERM\n" << server.Log();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << server.Log();
  RecordProperty("exit_ms", static_cast<int>(std::chrono::duration_cast<milliseconds>(
                                                 Clock::now() - sigterm_at)
                                                 .count()));
  for (Watch& w : watches) {
    grpc::health::v1::HealthCheckResponse response;
    while (w.reader->Read(&response)) {
      EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::NOT_SERVING);
    }
    w.reader->Finish().IgnoreError();
  }
}

TEST(ListenerLimitsTest, SigtermWithOnlyIdleClientsExitsWithoutWaitingForTheDeadline) {
  ServerProcess server("idle_drain", {"--drain_deadline_s=20"});
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  // Two clients, connected and idle: one made a call, one only connected.
  auto used = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  auto stub = v1::ShipControl::NewStub(used);
  v1::CreateSessionResponse created;
  ASSERT_TRUE(stub->CreateSession(Ctx(seconds(10)).get(), StraightLineCreate(), &created).ok());
  grpc::ChannelArguments args;
  args.SetInt("grpc.use_local_subchannel_pool", 1);
  auto connected = grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
  ASSERT_TRUE(connected->WaitForConnected(std::chrono::system_clock::now() + seconds(10)));

  const auto sigterm_at = Clock::now();
  server.Signal(SIGTERM);
  const int status = server.Wait(seconds(30));
  const auto exit_ms =
      std::chrono::duration_cast<milliseconds>(Clock::now() - sigterm_at).count();
  ASSERT_NE(status, -1) << server.Log();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << server.Log();
  RecordProperty("exit_ms", static_cast<int>(exit_ms));
  // Nothing was in flight: no reason to sit out the 20 s deadline.
  EXPECT_LT(exit_ms, 5000) << server.Log();
}

TEST(ListenerLimitsTest, SigtermWaitsForACallInFlight) {
  // The other side of the early exit: a call still running is drained, not
  // cut. A unary Step cannot be held from outside, so a Control stream that
  // keeps stepping stands in: it ends with UNAVAILABLE at its next message,
  // and until then the server keeps running.
  ServerProcess server("busy_drain", {"--drain_deadline_s=20"});
  const std::string address = server.WaitForAddress();
  ASSERT_FALSE(address.empty()) << server.Log();
  auto stub =
      v1::ShipControl::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  v1::CreateSessionResponse created;
  ASSERT_TRUE(stub->CreateSession(Ctx(seconds(10)).get(), StraightLineCreate(), &created).ok());
  auto ctx = Ctx(seconds(60));
  auto stream = stub->Control(ctx.get());
  v1::StepRequest step;
  step.set_session_id(created.session_id());
  step.set_seq(1);
  step.set_t_s(0.5);
  v1::StepReply reply;
  ASSERT_TRUE(stream->Write(step) && stream->Read(&reply));

  server.Signal(SIGTERM);
  // The stream is open and idle: a call in flight, so the server waits.
  std::this_thread::sleep_for(seconds(1));
  EXPECT_FALSE(server.Exited()) << "exited with a stream open\n" << server.Log();
  step.set_seq(2);
  step.set_t_s(1.0);
  const bool answered = stream->Write(step) && stream->Read(&reply);
  EXPECT_FALSE(answered);
  const grpc::Status s = stream->Finish();
  EXPECT_EQ(s.error_code(), grpc::StatusCode::UNAVAILABLE) << s.error_message();
  // Now nothing is in flight: out well before the deadline.
  const int status = server.Wait(seconds(5));
  ASSERT_NE(status, -1) << server.Log();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << server.Log();
}

void WriteTokens(const std::string& path, mode_t mode) {
  std::remove(path.c_str());
  std::ofstream(path) << "alice-token-0123456789abcdef alice\n";
  chmod(path.c_str(), mode);
}

TEST(ListenerLimitsTest, TokensFileReadableByOthersIsRefusedByItsGroupWarned) {
  const std::string tokens = TempPath("tokens.txt");
  WriteTokens(tokens, 0644);
  {
    ServerProcess server("tokens_world", {"--tokens_file=" + tokens});
    const int status = server.Wait(seconds(15));
    ASSERT_NE(status, -1) << server.Log();
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
    EXPECT_TRUE(absl::StrContains(server.Log(), "mode 0644")) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(), "chmod 600")) << server.Log();
  }
  WriteTokens(tokens, 0640);
  {
    ServerProcess server("tokens_group", {"--tokens_file=" + tokens});
    ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(), R"("level":"warn")")) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(), "tokens file")) << server.Log();
  }
  WriteTokens(tokens, 0600);
  {
    ServerProcess server("tokens_own", {"--tokens_file=" + tokens});
    ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
    EXPECT_FALSE(absl::StrContains(server.Log(), R"("level":"warn")")) << server.Log();
  }
  std::remove(tokens.c_str());
}

TEST(ListenerLimitsTest, MetricsOnANonLoopbackAddressAreWarnedAbout) {
  {
    ServerProcess server("metrics_any", {"--metrics_listen=0.0.0.0:0"});
    ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(), R"("level":"warn")")) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(), "/metrics is plain HTTP")) << server.Log();
    EXPECT_TRUE(absl::StrContains(server.Log(),
                                  "The live view (/live, /api) shares it: without "
                                  "--tokens_file every session's track"))
        << server.Log();
  }
  {
    ServerProcess server("metrics_lo", {"--metrics_listen=127.0.0.1:0"});
    ASSERT_FALSE(server.WaitForAddress().empty()) << server.Log();
    EXPECT_FALSE(absl::StrContains(server.Log(), R"("level":"warn")")) << server.Log();
  }
}

// deploy/k8s passes flags to ship_server: every one must exist, and the
// ConfigMap's comments must say what the binary's --help says.
TEST(ListenerLimitsTest, KubernetesConfigAgreesWithTheBinary) {
  const std::string help_log = TempPath("help.log");
  std::remove(help_log.c_str());
  const pid_t pid = Spawn({SHIPCTL_SHIP_SERVER_BIN, "--help"}, help_log, 0);
  ASSERT_GT(pid, 0);
  ASSERT_NE(WaitFor(pid, seconds(15)), -1);
  const std::string help = ReadFile(help_log);
  std::remove(help_log.c_str());
  ASSERT_TRUE(absl::StrContains(help, "--threads")) << help;

  const std::string deployment = ReadFile(SHIPCTL_SOURCE_DIR "/deploy/k8s/base/server.yaml");
  const std::string configmap = ReadFile(SHIPCTL_SOURCE_DIR "/deploy/k8s/base/configmap.yaml");
  ASSERT_FALSE(deployment.empty());
  ASSERT_FALSE(configmap.empty());
  const std::regex flag(R"(- --([a-z_]+))");
  std::set<std::string> flags;
  for (auto it = std::sregex_iterator(deployment.begin(), deployment.end(), flag);
       it != std::sregex_iterator(); ++it) {
    flags.insert((*it)[1]);
  }
  EXPECT_GE(flags.size(), 5u);
  for (const std::string& name : flags) {
    EXPECT_TRUE(absl::StrContains(help, "--" + name + " ")) << "unknown flag --" << name;
  }
  // --threads 0 is "no cap" in the binary, except with --session_store
  // (which these manifests use), where it is 16 workers; the ConfigMap must
  // not promise something else.
  EXPECT_TRUE(absl::StrContains(help, "0: no cap")) << help;
  EXPECT_TRUE(absl::StrContains(help, "--session_store, where 0 means 16")) << help;
  ASSERT_TRUE(flags.contains("session_store"));
  std::smatch threads;
  ASSERT_TRUE(std::regex_search(configmap, threads, std::regex(R"(THREADS: "0".*)")));
  EXPECT_TRUE(absl::StrContains(threads.str(), "16 with --session_store")) << threads.str();
  EXPECT_FALSE(absl::StrContains(threads.str(), "per core")) << threads.str();
  // Plain-HTTP metrics on every interface only with a comment that says so.
  std::smatch metrics;
  ASSERT_TRUE(std::regex_search(deployment, metrics, std::regex(R"(--metrics_listen=(\S+).*)")));
  if (absl::StartsWith(metrics[1].str(), "0.0.0.0") || absl::StartsWith(metrics[1].str(), "[::]")) {
    EXPECT_TRUE(absl::StrContains(metrics.str(), "plain HTTP")) << metrics.str();
  }
}

}  // namespace
}  // namespace shipctl
