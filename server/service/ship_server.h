// ship_server's gRPC server, assembled: the ShipControl service, the
// grpc.health.v1 service, server reflection, keepalive policy, limits,
// metrics, and graceful shutdown. The binary (server/ship_server_main.cc) is
// flags + signals around this class; tests start it in-process on port 0.
#ifndef SHIPCTL_SERVER_SERVICE_SHIP_SERVER_H_
#define SHIPCTL_SERVER_SERVICE_SHIP_SERVER_H_

#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include <grpcpp/grpcpp.h>

#include "server/service/auth.h"
#include "server/service/call_tracker.h"
#include "server/service/connection_acceptor.h"
#include "server/service/live_view.h"
#include "server/service/metrics.h"
#include "server/service/session_manager.h"
#include "server/service/ship_control_service.h"
#include "server/service/state_store.h"

namespace shipctl {

struct ShipServerOptions {
  // HOST:PORT ("[::1]:PORT" for IPv6) or unix:PATH. Port 0 picks a free port.
  std::string listen = "127.0.0.1:50051";
  // Transport credentials; null means plaintext, which is only allowed on a
  // loopback or unix address unless allow_insecure_remote is set.
  // (auth.h MakeServerTlsCredentials builds TLS / mTLS ones.)
  std::shared_ptr<grpc::ServerCredentials> credentials;
  bool allow_insecure_remote = false;
  // Authentication of ShipControl calls (auth.h); null: everyone is the
  // anonymous principal. Health and reflection are never authenticated.
  std::shared_ptr<const Authenticator> authenticator;

  int max_sessions = 1000;
  absl::Duration idle_timeout = absl::Seconds(600);  // <= 0: sessions never expire
  // The worker threads that do the work of every ShipControl RPC, unary
  // calls and stream steps alike (OverloadLimits::threads): a unary call
  // that finds them all busy gets RESOURCE_EXHAUSTED at once, a stream's
  // step waits for one. No call holds a thread while it waits for the
  // network, so max_streams bounds the streams. 0: no cap (a unary call's
  // work gets a thread of its own, a stream's step runs on the gRPC callback
  // thread that received it). With a session_store, 0 means
  // kStoreDefaultThreads workers: a step then waits for its write to Redis,
  // and on gRPC's few callback threads that wait would cap a replica at
  // about one step per store round trip per thread.
  int threads = 0;
  static constexpr int kStoreDefaultThreads = 16;
  int max_message_bytes = 4 << 20;
  // Per-session caps (SessionLimits): segments + waypoints of a path and
  // bytes of a label; beyond them INVALID_ARGUMENT. A session whose largest
  // reply or export would exceed max_message_bytes is refused the same way.
  int max_path_points = 50000;
  int max_label_bytes = 1024;
  // Memory budget of all sessions together (SessionMemoryCharge each), MiB;
  // a session beyond it is refused with RESOURCE_EXHAUSTED. 0: none.
  int max_session_memory_mb = 512;

  // Load shedding (OverloadLimits): at most max_streams open Control streams
  // and max_inflight_steps steps being computed at once; beyond them
  // RESOURCE_EXHAUSTED at once, not queueing. 0: no cap. Requests whose
  // deadline has passed when their handler runs are dropped unprocessed
  // (DEADLINE_EXCEEDED).
  // The default in-flight bound is about what two cores finish in a quarter
  // of a 0.5 s sample (~0.25 ms a step): a step queued behind more would
  // come back too late to be applied.
  int max_streams = 2000;
  int max_inflight_steps = 1024;
  // Test hooks (OverloadLimits::clock, ::before_step); null: the defaults.
  std::function<absl::Time()> deadline_clock;
  std::function<void()> before_step;

  // Persistence (state_store.h); empty: none. One file per session in this
  // directory: loaded at Start (a bad file is logged and quarantined, never
  // fatal), written every snapshot_interval for the sessions that changed
  // and for all of them at Shutdown once drained, deleted when a session is
  // closed, reaped or exported with close_after_export. The directory is
  // locked: a second server on it fails to start (FailedPrecondition).
  std::string state_dir;
  absl::Duration snapshot_interval = absl::Seconds(1);

  // A session store shared with other replicas (SessionManagerOptions::
  // shared_store; redis_session_store.h): "redis://HOST[:PORT][/DB]" or
  // "unix:///path/redis.sock[?db=N]"; the password, if Redis wants one, from
  // the environment variable SHIPCTL_SESSION_STORE_PASSWORD. Empty: sessions
  // live in this process only. Exclusive with state_dir. The server starts
  // whether or not Redis answers (calls that need it are UNAVAILABLE until
  // it does; shipctl_store_up says which).
  std::string session_store;
  absl::Duration session_store_timeout = absl::Milliseconds(250);
  // This replica's name in the store and its logs; empty: "<hostname>:<pid>".
  std::string replica_id;

  // Keepalive: the server pings an idle connection every keepalive_time and
  // drops it if no ack arrives within keepalive_timeout (so a vanished
  // client's streams end). Clients may ping while idle, but not more often
  // than min_client_ping_interval (more often -> GOAWAY too_many_pings).
  absl::Duration keepalive_time = absl::Seconds(30);
  absl::Duration keepalive_timeout = absl::Seconds(10);
  absl::Duration min_client_ping_interval = absl::Seconds(10);

  // HOST:PORT for Prometheus /metrics over HTTP, and the live view
  // (live_view.h: /live, /api/...); empty: off.
  std::string metrics_listen;
  // Steps each session keeps for the live view (SessionManagerOptions::
  // step_history, charged to max_session_memory_mb); 0: none.
  int step_history = 600;
  static constexpr int kMaxStepHistory = 100000;

  // Connections (TCP listeners; a unix: address is gRPC's own listener and
  // has none of these). At most max_connections are open at once, fewer if
  // the open-file limit leaves no room (EffectiveMaxConnections); one more
  // is reset at once. 0: only the open-file limit's bound.
  int max_connections = 2048;
  // A connection must finish its TLS and HTTP/2 handshake (the client's
  // preface and SETTINGS) within handshake_timeout, and one without any call
  // for max_connection_idle is closed (GOAWAY; a client reconnects on its
  // next call). <= 0: never (max_connection_idle only).
  absl::Duration handshake_timeout = absl::Seconds(10);
  absl::Duration max_connection_idle = absl::Seconds(300);
  // At most this many open grpc.health.v1 Watch streams (unauthenticated);
  // one more is cancelled at once. 0: no Watch stream.
  int max_health_watchers = 100;
  // Called once, from the listener's thread, if accepting connections
  // cannot go on (health has turned NOT_SERVING by then): the owner should
  // shut down and exit non-zero so that it is restarted. Null: logged only.
  std::function<void(const std::string& why)> on_listener_failure;
};

// Whether `host` (no port, no brackets) is a loopback name or address:
// "localhost", 127.0.0.0/8, ::1, ::ffff:127.x.y.z.
bool IsLoopbackHost(const std::string& host);

// Splits "HOST:PORT" or "[V6]:PORT"; the host comes back without brackets.
// InvalidArgument when malformed.
absl::Status SplitHostPort(const std::string& address, std::string* host, int* port);

class ShipServer {
 public:
  // grpc.health.v1 service names (deploy/README.md, "Health").
  // Readiness, "send me calls": "" (the default a plain probe asks) and
  // shipctl.v1.ShipControl. SERVING from Start until a drain or a listener
  // failure; with a session_store also NOT_SERVING once kStoreDownPings of
  // the store monitor's pings (one a second) have failed in a row, or from
  // Start while the store does not answer, SERVING again at its first answer.
  // Liveness, "the process runs and its gRPC threads answer":
  // kLivenessService, SERVING from Start until the server is destroyed or
  // its listener fails; a drain or a store outage leaves it SERVING, so a
  // liveness probe does not restart a replica that is draining or waiting
  // for its store.
  static constexpr char kLivenessService[] = "shipctl.liveness";
  static constexpr int kStoreDownPings = 3;

  // Validates the options, binds and starts serving (health SERVING).
  // InvalidArgument for bad options, FailedPrecondition for plaintext on a
  // non-loopback address without allow_insecure_remote, Unavailable when the
  // address or the metrics address cannot be bound.
  static absl::StatusOr<std::unique_ptr<ShipServer>> Start(const ShipServerOptions& options);

  ~ShipServer();  // Shutdown(zero deadline) unless already shut down.

  // The bound address, "HOST:PORT" with the actual port (or the unix: URI).
  const std::string& address() const { return address_; }
  int port() const { return port_; }
  // The bound metrics address "HOST:PORT" (also the live view's), empty
  // when metrics are off.
  const std::string& metrics_address() const { return metrics_address_; }

  // Serving plaintext on a non-loopback address (allowed by
  // allow_insecure_remote): the caller should warn loudly.
  bool plaintext_remote() const { return plaintext_remote_; }

  SessionManager& sessions() { return *sessions_; }
  // Sessions restored from state_dir at Start, and one line per snapshot
  // file that was not (also logged on stderr).
  int restored_sessions() const { return restored_sessions_; }
  const std::vector<std::string>& state_problems() const { return state_problems_; }
  Metrics& metrics() { return *metrics_; }
  grpc::Server& grpc_server() { return *server_; }
  // The connection cap in force (after the open-file limit), and the
  // listener's counters; null for a unix: address.
  int max_connections() const { return max_connections_; }
  const ConnectionAcceptor* acceptor() const { return acceptor_.get(); }
  const CallTracker& calls() const { return *calls_; }
  // The shared session store (null without --session_store) and this
  // replica's name in it.
  SharedSessionStore* shared_store() { return shared_store_.get(); }
  const std::string& replica_id() const { return replica_id_; }

  // Readiness -> NOT_SERVING (liveness stays SERVING), open Control streams end with UNAVAILABLE at their
  // next message, stops accepting connections and waits for in-flight calls
  // up to `drain_deadline`, after which gRPC cancels what is left. As soon as
  // no call is in flight (health Watch streams do not count) the remaining
  // connections are closed, idle or not, without waiting for the deadline.
  // Then stops
  // the reaper, writes every session to state_dir (if set), and stops the
  // metrics endpoint. Idempotent; blocks until done.
  void Shutdown(absl::Duration drain_deadline);

 private:
  ShipServer() = default;

  std::string address_;
  int port_ = 0;
  std::string metrics_address_;
  bool plaintext_remote_ = false;
  std::shared_ptr<Metrics> metrics_;  // shared with the MetricsEndpoint
  // Before sessions_: the manager's on_session_removed uses it.
  std::unique_ptr<StateStore> state_store_;
  std::unique_ptr<SharedSessionStore> shared_store_;
  std::string replica_id_;
  // Pings the shared store every second, so that shipctl_store_up is true
  // of now even when no call has used the store lately.
  std::thread store_monitor_;
  std::mutex store_monitor_mu_;
  std::condition_variable store_monitor_cv_;
  bool stop_store_monitor_ ABSL_GUARDED_BY(store_monitor_mu_) = false;
  int restored_sessions_ = 0;
  std::vector<std::string> state_problems_;
  std::unique_ptr<SessionManager> sessions_;
  std::unique_ptr<ShipControlService> service_;
  // Before server_: its interceptors use it.
  std::unique_ptr<CallTracker> calls_;
  std::unique_ptr<ConnectionAcceptor> acceptor_;
  int max_connections_ = 0;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<SnapshotWriter> snapshot_writer_;
  std::unique_ptr<LiveView> live_view_;  // before metrics_endpoint_, which calls it
  std::unique_ptr<MetricsEndpoint> metrics_endpoint_;

  // Readiness = started && !draining && store up; every change under
  // health_mu_, so that the store monitor cannot turn a draining server
  // SERVING again.
  void SetStoreUp(bool up);
  void MarkNotReady(bool also_liveness);
  std::mutex health_mu_;
  bool draining_ ABSL_GUARDED_BY(health_mu_) = false;
  bool store_up_ ABSL_GUARDED_BY(health_mu_) = true;
  // Set once server_ serves health (the monitor starts before it exists).
  bool health_started_ ABSL_GUARDED_BY(health_mu_) = false;

  std::mutex shutdown_mu_;
  bool shut_down_ ABSL_GUARDED_BY(shutdown_mu_) = false;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SHIP_SERVER_H_
