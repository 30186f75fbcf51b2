// The TCP listener in front of ship_server's gRPC server: our own socket and
// accept loop, handing each connection to gRPC (ExternalConnectionAcceptor,
// so TLS, the handshake timeout and every channel argument still apply).
//
// Why not gRPC's own listener: in gRPC 1.51 a failed accept4 (EMFILE when the
// process runs out of file descriptors, e.g. under a flood of idle
// connections) stops the listener for good while the process keeps running.
// Here:
//  - at most max_connections connections are open at once; one more is
//    accepted and closed at once (the client sees the connection reset);
//  - EMFILE/ENFILE/ENOBUFS/ENOMEM never stop the loop: it closes a spare
//    descriptor to accept and drop the pending connection, backs off
//    briefly and goes on;
//  - an error that cannot be retried (the listening socket itself broke)
//    calls on_failure once, so the owner can turn NOT_SERVING and exit
//    non-zero instead of living on with a dead listener.
#ifndef SHIPCTL_SERVER_SERVICE_CONNECTION_ACCEPTOR_H_
#define SHIPCTL_SERVER_SERVICE_CONNECTION_ACCEPTOR_H_

#include <sys/types.h>

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include <grpcpp/server_builder.h>

namespace shipctl {

struct ConnectionAcceptorOptions {
  // >= 1: connections handed to gRPC and not yet closed by it.
  int max_connections = 2048;
  int backlog = 1024;
  // Rate-limited log lines (refusals, accept errors); null: logged as warnings (common/log.h).
  std::function<void(const std::string&)> log;
  // Called once, from the accept thread, if accepting cannot go on.
  std::function<void(const std::string&)> on_failure;
};

class ConnectionAcceptor {
 public:
  // Binds and listens on host:port (a numeric address or a name; port 0
  // picks a free one). SO_REUSEADDR, never SO_REUSEPORT (a second server on
  // the same port must fail). Unavailable if it cannot bind.
  static absl::StatusOr<std::unique_ptr<ConnectionAcceptor>> Listen(
      const std::string& host, int port, ConnectionAcceptorOptions options);
  ~ConnectionAcceptor();  // Stop()
  ConnectionAcceptor(const ConnectionAcceptor&) = delete;
  ConnectionAcceptor& operator=(const ConnectionAcceptor&) = delete;

  int port() const { return port_; }

  // Starts the accept thread; `sink` gets every admitted connection. Call
  // once, after the gRPC server that owns `sink` has started.
  void Start(std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> sink);
  // Stops accepting and closes the listening socket (new connections are
  // refused by the kernel); connections already handed over stay with gRPC.
  // Idempotent; call before the gRPC server shuts down.
  void Stop();

  // Connections handed over and still open (as of the last sweep).
  int open_connections() const { return open_.load(std::memory_order_relaxed); }
  // Connections closed at once because max_connections were open, and those
  // dropped because no descriptor was left to serve them.
  uint64_t refused_at_cap() const { return refused_at_cap_.load(std::memory_order_relaxed); }
  uint64_t dropped_no_fd() const { return dropped_no_fd_.load(std::memory_order_relaxed); }

 private:
  ConnectionAcceptor() = default;
  void Loop();
  // Forgets the connections gRPC has closed: a descriptor that no longer
  // names the socket it named when handed over.
  void Sweep();
  void Log(const std::string& line);

  ConnectionAcceptorOptions options_;
  int listen_fd_ = -1;
  int wake_fd_ = -1;   // eventfd: Stop() wakes the loop
  int spare_fd_ = -1;  // /dev/null, given up to drop a connection on EMFILE
  int port_ = 0;
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> sink_;
  std::thread thread_;
  std::atomic<bool> stopping_{false};
  bool stopped_ = false;  // Stop() ran (owner's thread only)

  // Accept thread only: fd -> socket inode when handed over.
  absl::flat_hash_map<int, ino_t> handed_;
  int64_t last_sweep_ns_ = 0;
  int64_t last_log_ns_ = 0;
  std::atomic<int> open_{0};
  std::atomic<uint64_t> refused_at_cap_{0};
  std::atomic<uint64_t> dropped_no_fd_{0};
};

// Raises the soft RLIMIT_NOFILE to the hard limit; the soft limit after it.
uint64_t RaiseOpenFileLimit();

// The connection cap that fits under the current RLIMIT_NOFILE: `requested`
// (0: none requested) or less, keeping descriptors in reserve for gRPC's
// own, the metrics endpoint, state files and the spare; at least 1.
int EffectiveMaxConnections(int requested);

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_CONNECTION_ACCEPTOR_H_
