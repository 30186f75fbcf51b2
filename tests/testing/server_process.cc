#include "tests/testing/server_process.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"

extern char** environ;

namespace shipctl::test_support {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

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

// fork + exec rather than posix_spawn, so that the child can set its own
// RLIMIT_NOFILE before it runs; between the two only async-signal-safe calls.
pid_t Spawn(const std::vector<std::string>& argv, const std::string& log, rlim_t nofile) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int log_fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log_fd < 0) return -1;
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(log_fd, 1);
    dup2(log_fd, 2);
    if (nofile > 0) {
      const rlimit lim{nofile, nofile};
      if (setrlimit(RLIMIT_NOFILE, &lim) != 0) _exit(126);
    }
    execve(args[0], args.data(), environ);
    _exit(127);
  }
  close(log_fd);
  return pid;
}

int WaitFor(pid_t pid, milliseconds limit) {
  const auto end = Clock::now() + limit;
  for (;;) {
    int status = 0;
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) return status;
    if (r < 0 || Clock::now() >= end) return -1;
    std::this_thread::sleep_for(milliseconds(10));
  }
}

int RunToExit(const std::vector<std::string>& argv, const std::string& log, milliseconds limit) {
  const pid_t pid = Spawn(argv, log);
  if (pid < 0) return -1;
  const int status = WaitFor(pid, limit);
  if (status == -1) {
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

ServerProcess::ServerProcess(const std::string& binary, const std::string& name,
                             std::vector<std::string> extra, rlim_t nofile)
    : port_file_(TempPath(name + ".port")), log_(TempPath(name + ".log")) {
  std::remove(port_file_.c_str());
  std::remove(log_.c_str());
  std::vector<std::string> argv = {binary, "--listen=127.0.0.1:0", "--port_file=" + port_file_};
  argv.insert(argv.end(), extra.begin(), extra.end());
  pid_ = Spawn(argv, log_, nofile);
}

ServerProcess::~ServerProcess() {
  if (pid_ > 0 && !reaped_) {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  std::remove(port_file_.c_str());
  std::remove(log_.c_str());
}

std::string ServerProcess::WaitForAddress() {
  for (int i = 0; i < 3000 && pid_ > 0; ++i) {
    std::string text = ReadFile(port_file_);
    if (absl::EndsWith(text, "\n")) return std::string(absl::StripTrailingAsciiWhitespace(text));
    if (Exited()) return "";
    std::this_thread::sleep_for(milliseconds(10));
  }
  return "";
}

int ServerProcess::port() {
  const std::string address = WaitForAddress();
  int port = 0;
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || !absl::SimpleAtoi(address.substr(colon + 1), &port)) return 0;
  return port;
}

void ServerProcess::Signal(int sig) { kill(pid_, sig); }

int ServerProcess::Wait(milliseconds limit) {
  if (reaped_) return status_;
  const int status = WaitFor(pid_, limit);
  if (status != -1) {
    reaped_ = true;
    status_ = status;
  }
  return status;
}

}  // namespace shipctl::test_support
