// A program run as a child process for the tests that drive the real
// binaries (ship_server above all): started with its output in a log file,
// waited for with a bound, killed if still running at the end.
#ifndef SHIPCTL_TESTS_TESTING_SERVER_PROCESS_H_
#define SHIPCTL_TESTS_TESTING_SERVER_PROCESS_H_

#include <sys/resource.h>
#include <sys/types.h>

#include <chrono>
#include <string>
#include <vector>

namespace shipctl::test_support {

// $TMPDIR (or /tmp)/shipctl_<pid>_<name>: unique to this test process.
std::string TempPath(const std::string& name);
// The file's contents; "" when it cannot be read.
std::string ReadFile(const std::string& path);

// fork + exec of argv[0] with stdout and stderr appended to `log`; with
// `nofile` > 0 the child gets that RLIMIT_NOFILE (soft and hard) before it
// runs. The pid, or -1.
pid_t Spawn(const std::vector<std::string>& argv, const std::string& log, rlim_t nofile = 0);
// Waits up to `limit` (looks once for a zero limit); the wait status, or -1
// while it runs.
int WaitFor(pid_t pid, std::chrono::milliseconds limit);
// Runs `argv` to its end (killed after `limit`); its exit code, or -1.
int RunToExit(const std::vector<std::string>& argv, const std::string& log,
              std::chrono::milliseconds limit = std::chrono::seconds(30));

// A ship_server child on a free loopback port: `binary` with
// --listen=127.0.0.1:0 --port_file=... and `extra` flags; its stderr and
// stdout in a log file. Killed (SIGKILL) in the destructor if still running.
class ServerProcess {
 public:
  ServerProcess(const std::string& binary, const std::string& name,
                std::vector<std::string> extra = {}, rlim_t nofile = 0);
  ~ServerProcess();
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  // Waits (up to 30 s) for the port file; the bound HOST:PORT, or "" when
  // the server exited first or never wrote it.
  std::string WaitForAddress();
  // The bound port, or 0.
  int port();
  void Signal(int sig);
  // The wait status, or -1 when still running after `limit`.
  int Wait(std::chrono::milliseconds limit);
  bool Exited() { return Wait(std::chrono::milliseconds(0)) != -1; }
  std::string Log() const { return ReadFile(log_); }
  const std::string& port_file() const { return port_file_; }
  pid_t pid() const { return pid_; }

 private:
  const std::string port_file_;
  const std::string log_;
  pid_t pid_ = -1;
  bool reaped_ = false;
  int status_ = -1;
};

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_SERVER_PROCESS_H_
