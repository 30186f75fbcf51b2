// server/service/connection_acceptor: the connection cap that fits the
// open-file limit, and what happens when the listening socket itself breaks
// (health NOT_SERVING and on_listener_failure, never a silently dead
// listener). The flood and the cap against the real binary are in
// listener_limits_server_test.cc.
#include "server/service/connection_acceptor.h"

#include <netinet/in.h>
#include <sys/resource.h>
#include <sys/socket.h>

#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>

#include "grpc/health/v1/health.grpc.pb.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "server/service/ship_server.h"

namespace shipctl {
namespace {

TEST(ConnectionAcceptorTest, TheCapFitsTheOpenFileLimit) {
  rlimit saved{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &saved), 0);
  if (saved.rlim_max != RLIM_INFINITY && saved.rlim_max < 1024) GTEST_SKIP() << "hard limit too low";
  rlimit low = saved;
  low.rlim_cur = 256;
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &low), 0);
  EXPECT_EQ(EffectiveMaxConnections(2048), 256 - 64);
  EXPECT_EQ(EffectiveMaxConnections(0), 256 - 64);
  EXPECT_EQ(EffectiveMaxConnections(100), 100);
  low.rlim_cur = 1024;
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &low), 0);
  EXPECT_EQ(EffectiveMaxConnections(2048), 1024 - 128);
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &saved), 0);
  // Raising goes to the hard limit.
  EXPECT_EQ(RaiseOpenFileLimit(),
            saved.rlim_max == RLIM_INFINITY ? UINT64_MAX : static_cast<uint64_t>(saved.rlim_max));
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &saved), 0);
}

// The descriptor of the socket listening on `port` in this process, or -1.
int FindListeningSocket(int port) {
  for (int fd = 0; fd < 4096; ++fd) {
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    if (getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) continue;
    if (addr.ss_family != AF_INET ||
        ntohs(reinterpret_cast<sockaddr_in*>(&addr)->sin_port) != port) {
      continue;
    }
    int listening = 0;
    socklen_t optlen = sizeof(listening);
    if (getsockopt(fd, SOL_SOCKET, SO_ACCEPTCONN, &listening, &optlen) == 0 && listening) {
      return fd;
    }
  }
  return -1;
}

TEST(ConnectionAcceptorTest, ABrokenListenerTurnsNotServingAndIsReported) {
  std::mutex mu;
  std::condition_variable cv;
  std::string why;
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.on_listener_failure = [&](const std::string& reason) {
    std::lock_guard<std::mutex> lock(mu);
    why = reason.empty() ? "?" : reason;
    cv.notify_all();
  };
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();

  auto health = grpc::health::v1::Health::NewStub(
      grpc::CreateChannel((*server)->address(), grpc::InsecureChannelCredentials()));
  const auto check = [&health] {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    grpc::health::v1::HealthCheckResponse response;
    EXPECT_TRUE(health->Check(&ctx, grpc::health::v1::HealthCheckRequest(), &response).ok());
    return response.status();
  };
  ASSERT_EQ(check(), grpc::health::v1::HealthCheckResponse::SERVING);

  // Break the listening socket under the accept loop (a listening TCP
  // socket that is shut down fails every accept with EINVAL).
  const int fd = FindListeningSocket((*server)->port());
  ASSERT_GE(fd, 0);
  ASSERT_EQ(shutdown(fd, SHUT_RDWR), 0);
  {
    std::unique_lock<std::mutex> lock(mu);
    ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(10), [&] { return !why.empty(); }));
  }
  EXPECT_NE(why.find("accept"), std::string::npos) << why;
  // The connection made before still works, and tells the truth.
  EXPECT_EQ(check(), grpc::health::v1::HealthCheckResponse::NOT_SERVING);
  (*server)->Shutdown(absl::ZeroDuration());
}

}  // namespace
}  // namespace shipctl
