// Test support: a real redis-server (Debian's redis-server package) on a free
// loopback port and a unix socket, in a temporary directory of its own, with AOF on
// (appendfsync always, as deploy/ runs it). Stopped at destruction.
#ifndef SHIPCTL_TESTS_TESTING_REDIS_SERVER_H_
#define SHIPCTL_TESTS_TESTING_REDIS_SERVER_H_

#include <sys/types.h>

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "gtest/gtest.h"

namespace shipctl::test_support {

class RedisServer {
 public:
  // NotFound when redis-server is not installed (tests then skip);
  // Unavailable when it does not answer PING within a few seconds.
  static absl::StatusOr<std::unique_ptr<RedisServer>> Start();
  ~RedisServer();  // SIGKILL if still running, then removes its directory
  RedisServer(const RedisServer&) = delete;
  RedisServer& operator=(const RedisServer&) = delete;

  int port() const { return port_; }
  // "redis://127.0.0.1:<port>", as --session_store takes it.
  std::string url() const;
  // "unix://<dir>/redis.sock": the same server on its unix socket.
  std::string unix_url() const;

  // SIGTERM (Redis flushes its AOF and exits) and waits for the exit.
  absl::Status Stop();
  // Starts it again on the same port and directory (it reloads the AOF).
  absl::Status Restart();
  // Starts it again on the same port with its data gone (a Redis lost with
  // its disk, replaced by an empty one).
  absl::Status RestartEmpty();
  // SIGSTOP / SIGCONT: a Redis that is there but does not answer. Pause
  // returns once every thread of it has stopped (at most 5 s).
  void Pause();
  void Resume();

 private:
  RedisServer(std::string dir, int port) : dir_(std::move(dir)), port_(port) {}
  absl::Status Launch();

  std::string dir_;
  int port_ = 0;
  pid_t pid_ = -1;
};

// A free TCP port on 127.0.0.1 (bound to port 0 and released).
int FreeLoopbackPort();

// A fixture with a fresh redis-server per test (redis()); the test is
// skipped, saying why, where redis-server is not installed.
class RedisTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<std::unique_ptr<RedisServer>> redis = RedisServer::Start();
    if (redis.status().code() == absl::StatusCode::kNotFound) GTEST_SKIP() << redis.status();
    ASSERT_TRUE(redis.ok()) << redis.status();
    redis_ = *std::move(redis);
  }
  RedisServer& redis() { return *redis_; }

 private:
  std::unique_ptr<RedisServer> redis_;
};

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_REDIS_SERVER_H_
