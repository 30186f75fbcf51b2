#include "tests/testing/redis_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"

namespace shipctl::test_support {
namespace {

// Whether something on 127.0.0.1:port answers PING with +PONG.
bool Pong(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return false;
  timeval tv{0, 200000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bool ok = false;
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
    constexpr char kPing[] = "PING\r\n";
    char buf[16] = {};
    ok = write(fd, kPing, sizeof(kPing) - 1) == sizeof(kPing) - 1 && read(fd, buf, 5) == 5 &&
         std::strncmp(buf, "+PONG", 5) == 0;
  }
  close(fd);
  return ok;
}

std::string FindRedisServer() {
  for (const char* candidate : {"/usr/bin/redis-server", "/usr/local/bin/redis-server"}) {
    if (access(candidate, X_OK) == 0) return candidate;
  }
  return "";
}

}  // namespace

int FreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  int port = 0;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  close(fd);
  return port;
}

absl::StatusOr<std::unique_ptr<RedisServer>> RedisServer::Start() {
  if (FindRedisServer().empty()) return absl::NotFoundError("redis-server is not installed");
  const char* base = std::getenv("TMPDIR");
  std::string tmpl = absl::StrCat(base != nullptr ? base : "/tmp", "/shipctl_redis.XXXXXX");
  if (mkdtemp(tmpl.data()) == nullptr) return absl::InternalError("mkdtemp failed");
  std::unique_ptr<RedisServer> server(new RedisServer(tmpl, FreeLoopbackPort()));
  if (absl::Status s = server->Launch(); !s.ok()) return s;
  return server;
}

absl::Status RedisServer::Launch() {
  const std::string binary = FindRedisServer();
  const std::vector<std::string> args = {binary,
                                         "--port",
                                         absl::StrCat(port_),
                                         "--bind",
                                         "127.0.0.1",
                                         "--dir",
                                         dir_,
                                         "--unixsocket",
                                         absl::StrCat(dir_, "/redis.sock"),
                                         "--unixsocketperm",
                                         "700",
                                         "--save",
                                         "",
                                         "--appendonly",
                                         "yes",
                                         "--appendfsync",
                                         "always",
                                         "--daemonize",
                                         "no",
                                         "--logfile",
                                         absl::StrCat(dir_, "/redis.log")};
  pid_ = fork();
  if (pid_ < 0) return absl::InternalError("fork failed");
  if (pid_ == 0) {
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  for (int i = 0; i < 100; ++i) {
    if (Pong(port_)) return absl::OkStatus();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return absl::UnavailableError(absl::StrCat("redis-server on port ", port_, " did not answer"));
}

std::string RedisServer::url() const { return absl::StrCat("redis://127.0.0.1:", port_); }

std::string RedisServer::unix_url() const { return absl::StrCat("unix://", dir_, "/redis.sock"); }

absl::Status RedisServer::Stop() {
  if (pid_ <= 0) return absl::OkStatus();
  kill(pid_, SIGCONT);
  kill(pid_, SIGTERM);
  int status = 0;
  waitpid(pid_, &status, 0);
  pid_ = -1;
  return absl::OkStatus();
}

absl::Status RedisServer::Restart() {
  if (absl::Status s = Stop(); !s.ok()) return s;
  return Launch();
}

absl::Status RedisServer::RestartEmpty() {
  if (absl::Status s = Stop(); !s.ok()) return s;
  // Redis 7 keeps its AOF in a directory of its own.
  std::system(
      absl::StrCat("rm -rf '", dir_, "/appendonlydir' '", dir_, "'/*.aof '", dir_, "'/*.rdb")
          .c_str());
  return Launch();
}

namespace {

// True when every thread of `pid` is stopped (stat(5) state T or t; X and Z
// for threads that are exiting).
bool AllThreadsStopped(pid_t pid) {
  std::error_code error;
  std::filesystem::directory_iterator tasks(absl::StrCat("/proc/", pid, "/task"), error);
  if (error) return false;
  bool any = false;
  for (; !error && tasks != std::filesystem::directory_iterator(); tasks.increment(error)) {
    const std::filesystem::directory_entry& task = *tasks;
    std::ifstream stat(task.path() / "stat");
    std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
    const size_t paren = text.rfind(')');
    if (paren == std::string::npos || paren + 2 >= text.size()) continue;  // it ended meanwhile
    if (std::strchr("TtXZ", text[paren + 2]) == nullptr) return false;
    any = true;
  }
  return any;
}

}  // namespace

void RedisServer::Pause() {
  if (pid_ <= 0) return;
  kill(pid_, SIGSTOP);
  // kill() returns before the group stop: until every thread has stopped,
  // Redis may still answer a command sent now.
  for (int i = 0; i < 1000 && !AllThreadsStopped(pid_); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}
void RedisServer::Resume() {
  if (pid_ > 0) kill(pid_, SIGCONT);
}

RedisServer::~RedisServer() {
  if (pid_ > 0) {
    kill(pid_, SIGKILL);
    int status = 0;
    waitpid(pid_, &status, 0);
  }
  std::system(absl::StrCat("rm -rf '", dir_, "'").c_str());
}

}  // namespace shipctl::test_support
