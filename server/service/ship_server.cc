#include "server/service/ship_server.h"

#include <arpa/inet.h>
#include <unistd.h>

#include <chrono>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "common/log.h"
#include <grpc/grpc.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/server_builder.h>

#include "server/service/process_metrics.h"
#include "server/service/redis_session_store.h"
#include "server/service/session_limits.h"

namespace shipctl {
namespace {

int ClampedMillis(absl::Duration d) {
  const int64_t ms = absl::ToInt64Milliseconds(d);
  return ms > INT_MAX ? INT_MAX : static_cast<int>(ms < 0 ? 0 : ms);
}

std::string JoinHostPort(const std::string& host, int port) {
  return absl::StrContains(host, ':') ? absl::StrCat("[", host, "]:", port)
                                      : absl::StrCat(host, ":", port);
}

absl::Status CheckOptions(const ShipServerOptions& o) {
  if (o.max_sessions < 1) return absl::InvalidArgumentError("max_sessions must be >= 1");
  if (o.threads < 0) return absl::InvalidArgumentError("threads must be >= 0");
  if (o.max_message_bytes < 1024) {
    return absl::InvalidArgumentError("max_message_bytes must be >= 1024");
  }
  if (o.max_path_points < 2 || o.max_label_bytes < 0 || o.max_session_memory_mb < 0) {
    return absl::InvalidArgumentError(
        "max_path_points must be >= 2, max_label_bytes and max_session_memory_mb >= 0");
  }
  if (o.keepalive_time <= absl::ZeroDuration() || o.keepalive_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("keepalive time and timeout must be > 0");
  }
  if (o.max_streams < 0 || o.max_inflight_steps < 0) {
    return absl::InvalidArgumentError("max_streams and max_inflight_steps must be >= 0");
  }
  if (o.max_connections < 0 || o.max_health_watchers < 0) {
    return absl::InvalidArgumentError("max_connections and max_health_watchers must be >= 0");
  }
  if (o.step_history < 0 || o.step_history > ShipServerOptions::kMaxStepHistory) {
    return absl::InvalidArgumentError(
        absl::StrCat("step_history must be in [0, ", ShipServerOptions::kMaxStepHistory, "]"));
  }
  if (o.handshake_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("handshake_timeout must be > 0");
  }
  if (!o.state_dir.empty() && o.snapshot_interval <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("snapshot_interval must be > 0");
  }
  if (!o.state_dir.empty() && !o.session_store.empty()) {
    return absl::InvalidArgumentError(
        "--state_dir and --session_store exclude each other: with a shared store the store keeps "
        "every session's state");
  }
  if (!o.session_store.empty() && o.session_store_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("session_store_timeout must be > 0");
  }
  return absl::OkStatus();
}

// Persistence, store and listener problems are not fatal to serving; they
// are logged as warnings.
void LogLine(const std::string& line) { LogWarning(line); }

std::string DefaultReplicaId() {
  char host[256] = {};
  if (gethostname(host, sizeof(host) - 1) != 0) std::snprintf(host, sizeof(host), "unknown");
  return absl::StrCat(host, ":", getpid());
}

}  // namespace

bool IsLoopbackHost(const std::string& host) {
  if (host == "localhost") return true;
  in_addr v4;
  if (inet_pton(AF_INET, host.c_str(), &v4) == 1) {
    return (ntohl(v4.s_addr) >> 24) == 127;
  }
  in6_addr v6;
  if (inet_pton(AF_INET6, host.c_str(), &v6) == 1) {
    if (IN6_IS_ADDR_LOOPBACK(&v6)) return true;
    return IN6_IS_ADDR_V4MAPPED(&v6) && v6.s6_addr[12] == 127;
  }
  return false;
}

absl::Status SplitHostPort(const std::string& address, std::string* host, int* port) {
  std::string port_text;
  if (absl::StartsWith(address, "[")) {
    const size_t close = address.find(']');
    if (close == std::string::npos || close + 1 >= address.size() || address[close + 1] != ':') {
      return absl::InvalidArgumentError(
          absl::StrCat("bad address \"", address, "\": want [V6]:PORT"));
    }
    *host = address.substr(1, close - 1);
    port_text = address.substr(close + 2);
  } else {
    const size_t colon = address.rfind(':');
    if (colon == std::string::npos || address.find(':') != colon) {
      return absl::InvalidArgumentError(
          absl::StrCat("bad address \"", address, "\": want HOST:PORT or [V6]:PORT"));
    }
    *host = address.substr(0, colon);
    port_text = address.substr(colon + 1);
  }
  if (host->empty() || !absl::SimpleAtoi(port_text, port) || *port < 0 || *port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("bad address \"", address, "\": want HOST:PORT"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<ShipServer>> ShipServer::Start(const ShipServerOptions& options) {
  if (absl::Status s = CheckOptions(options); !s.ok()) return s;

  const bool is_unix = absl::StartsWith(options.listen, "unix:");
  std::string host;
  int requested_port = 0;
  if (!is_unix) {
    if (absl::Status s = SplitHostPort(options.listen, &host, &requested_port); !s.ok()) return s;
  }
  const bool plaintext = options.credentials == nullptr;
  const bool plaintext_remote = plaintext && !is_unix && !IsLoopbackHost(host);
  if (plaintext_remote && !options.allow_insecure_remote) {
    return absl::FailedPreconditionError(
        absl::StrCat("refusing to serve plaintext on non-loopback address ", options.listen,
                     " (use TLS, or --allow_insecure_remote on a trusted network)"));
  }

  std::unique_ptr<ShipServer> server(new ShipServer);
  server->plaintext_remote_ = plaintext_remote;
  server->metrics_ = std::make_shared<Metrics>();
  Metrics* metrics = server->metrics_.get();

  if (!options.state_dir.empty()) {
    absl::StatusOr<std::unique_ptr<StateStore>> store = StateStore::Open(options.state_dir);
    if (!store.ok()) return store.status();
    server->state_store_ = *std::move(store);
  }

  if (!options.session_store.empty()) {
    absl::StatusOr<RedisAddress> address = ParseRedisUrl(options.session_store);
    if (!address.ok()) return address.status();
    RedisStoreOptions store_options;
    store_options.address = *address;
    if (const char* password = std::getenv("SHIPCTL_SESSION_STORE_PASSWORD")) {
      store_options.password = password;
    }
    store_options.timeout = options.session_store_timeout;
    store_options.on_op = [metrics](absl::string_view op, const absl::Status& status,
                                    absl::Duration latency) {
      metrics->RecordStoreOp(op, status.ok(), latency);
    };
    absl::StatusOr<std::unique_ptr<RedisSessionStore>> store =
        RedisSessionStore::Create(std::move(store_options));
    if (!store.ok()) return store.status();
    metrics->EnableStore();
    if (absl::Status s = (*store)->Ping(); !s.ok()) {
      // Not ready (readiness NOT_SERVING) until the monitor reaches it.
      LogLine(absl::StrCat("session store not reachable yet (not ready until it is): ",
                           s.message()));
      std::lock_guard<std::mutex> health_lock(server->health_mu_);
      server->store_up_ = false;
    }
    server->shared_store_ = *std::move(store);
    server->replica_id_ = options.replica_id.empty() ? DefaultReplicaId() : options.replica_id;
    ShipServer* self = server.get();
    server->store_monitor_ = std::thread([self] {
      int failed_pings = 0;
      std::unique_lock<std::mutex> lock(self->store_monitor_mu_);
      while (!self->store_monitor_cv_.wait_for(lock, std::chrono::seconds(1),
                                               [self] { return self->stop_store_monitor_; })) {
        lock.unlock();
        // The gauge is set by on_op. Readiness: up at the first answer, down
        // only after kStoreDownPings failures in a row, so that a Redis
        // restart of a second does not take every replica out of the
        // endpoints (their return would take longer than the restart).
        failed_pings = self->shared_store_->Ping().ok() ? 0 : failed_pings + 1;
        if (failed_pings == 0 || failed_pings >= kStoreDownPings) self->SetStoreUp(failed_pings == 0);
        lock.lock();
      }
    });
  }

  SessionManagerOptions session_options;
  session_options.max_sessions = options.max_sessions;
  session_options.limits.max_path_points = options.max_path_points;
  session_options.limits.max_label_bytes = options.max_label_bytes;
  session_options.limits.max_message_bytes = options.max_message_bytes;
  session_options.max_session_memory_bytes = static_cast<size_t>(options.max_session_memory_mb)
                                             << 20;
  session_options.idle_timeout = options.idle_timeout;
  // Only the live view reads the history: without its HTTP port none is kept
  // (nor charged to the sessions' memory budget).
  session_options.step_history =
      options.metrics_listen.empty() ? 0 : static_cast<size_t>(options.step_history);
  session_options.on_active_sessions = [metrics](size_t n) { metrics->SetActiveSessions(n); };
  session_options.on_session_reaped = [metrics] { metrics->SessionReaped(); };
  if (StateStore* store = server->state_store_.get()) {
    session_options.on_session_removed = [store](const std::string& id) {
      if (absl::Status s = store->Remove(id); !s.ok()) LogLine(std::string(s.message()));
    };
  }
  if (server->shared_store_ != nullptr) {
    session_options.shared_store = server->shared_store_.get();
    session_options.replica_id = server->replica_id_;
    session_options.on_store_event = [metrics](SessionManagerOptions::StoreEvent event) {
      switch (event) {
        case SessionManagerOptions::StoreEvent::kTakeover:
          metrics->StoreTakeover();
          break;
        case SessionManagerOptions::StoreEvent::kFenced:
          metrics->StoreDroppedCopy(Metrics::DroppedCopy::kFenced);
          break;
        case SessionManagerOptions::StoreEvent::kGone:
          metrics->StoreDroppedCopy(Metrics::DroppedCopy::kGone);
          break;
        case SessionManagerOptions::StoreEvent::kStoreError:
          metrics->StoreDroppedCopy(Metrics::DroppedCopy::kStoreError);
          break;
      }
    };
  }
  server->sessions_ = std::make_unique<SessionManager>(std::move(session_options));
  if (StateStore* store = server->state_store_.get()) {
    // Restored before serving, so no client ever sees a session missing.
    StateStore::Loaded loaded = store->Load();
    server->state_problems_ = std::move(loaded.problems);
    for (const v1::SessionSnapshot& snap : loaded.snapshots) {
      absl::StatusOr<v1::SessionInfo> info = server->sessions_->Import(snap);
      if (info.ok()) {
        ++server->restored_sessions_;
        continue;
      }
      std::string problem = absl::StrCat(snap.session_id(), ".snapshot: ", info.status().message());
      if (info.status().code() == absl::StatusCode::kInvalidArgument &&
          store->Quarantine(snap.session_id()).ok()) {
        absl::StrAppend(&problem, " (quarantined as ", snap.session_id(), ".snapshot.corrupt)");
      } else {
        absl::StrAppend(&problem, " (not restored; file kept)");
      }
      server->state_problems_.push_back(std::move(problem));
    }
    for (const std::string& problem : server->state_problems_) LogLine(problem);
    // What is on disk is what was just loaded: nothing to write yet.
    server->sessions_->SnapshotsToSave(/*all=*/false);
  }
  server->service_ = std::make_unique<ShipControlService>(server->sessions_.get(), metrics);
  server->service_->set_authenticator(options.authenticator);
  OverloadLimits limits;
  limits.threads = options.threads == 0 && server->shared_store_ != nullptr
                       ? ShipServerOptions::kStoreDefaultThreads
                       : options.threads;
  limits.max_streams = options.max_streams;
  limits.max_inflight_steps = options.max_inflight_steps;
  if (options.deadline_clock) limits.clock = options.deadline_clock;
  limits.before_step = options.before_step;
  server->service_->set_overload_limits(std::move(limits));

  if (!options.metrics_listen.empty()) {
    std::string metrics_host;
    int metrics_port = 0;
    if (absl::Status s = SplitHostPort(options.metrics_listen, &metrics_host, &metrics_port);
        !s.ok()) {
      return s;
    }
    server->live_view_ = std::make_unique<LiveView>(server->sessions_.get(), options.authenticator);
    absl::StatusOr<std::unique_ptr<MetricsEndpoint>> endpoint =
        ServeMetrics(options.metrics_listen, {server->metrics_, std::make_shared<ProcessMetrics>()},
                     server->live_view_->Routes());
    if (!endpoint.ok()) return endpoint.status();
    server->metrics_endpoint_ = *std::move(endpoint);
    const std::vector<int> ports = server->metrics_endpoint_->ListeningPorts();
    server->metrics_address_ =
        JoinHostPort(metrics_host, ports.empty() ? metrics_port : ports.front());
  }

  // Protobuf resolves its descriptors' field types lazily, the first time
  // reflection asks (SessionManager::Create's reply-size check walks every
  // field of the largest reply): here, before any call, rather than inside
  // the first CreateSession on a worker thread.
  LargestExportBytes(v1::SessionSnapshot());

  // Both are process-wide switches read by ServerBuilder; idempotent.
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();

  grpc::ServerBuilder builder;
  const std::shared_ptr<grpc::ServerCredentials> credentials =
      plaintext ? grpc::InsecureServerCredentials() : options.credentials;
  int bound_port = 0;
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> connection_sink;
  if (is_unix) {
    builder.AddListeningPort(options.listen, credentials, &bound_port);
  } else {
    // Our listener, not gRPC's (connection_acceptor.h says why).
    ConnectionAcceptorOptions acceptor_options;
    server->max_connections_ = EffectiveMaxConnections(options.max_connections);
    acceptor_options.max_connections = server->max_connections_;
    acceptor_options.log = LogLine;
    ShipServer* self = server.get();
    std::function<void(const std::string&)> on_failure = options.on_listener_failure;
    acceptor_options.on_failure = [self, on_failure](const std::string& why) {
      // Nobody can connect any more: tell the orchestrator at once.
      self->MarkNotReady(/*also_liveness=*/true);
      if (on_failure) on_failure(why);
    };
    absl::StatusOr<std::unique_ptr<ConnectionAcceptor>> acceptor =
        ConnectionAcceptor::Listen(host, requested_port, std::move(acceptor_options));
    if (!acceptor.ok()) return acceptor.status();
    server->acceptor_ = *std::move(acceptor);
    bound_port = server->acceptor_->port();
    connection_sink = builder.experimental().AddExternalConnectionAcceptor(
        grpc::ServerBuilder::experimental_type::ExternalConnectionType::FROM_FD, credentials);
  }
  server->calls_ = std::make_unique<CallTracker>(options.max_health_watchers);
  {
    std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> creators;
    creators.push_back(server->calls_->MakeFactory());
    builder.experimental().SetInterceptorCreators(std::move(creators));
  }
  builder.AddChannelArgument(GRPC_ARG_SERVER_HANDSHAKE_TIMEOUT_MS,
                             ClampedMillis(options.handshake_timeout));
  if (options.max_connection_idle > absl::ZeroDuration()) {
    builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_IDLE_MS,
                               ClampedMillis(options.max_connection_idle));
  }
  builder.RegisterService(server->service_.get());
  builder.SetMaxReceiveMessageSize(options.max_message_bytes);
  builder.SetMaxSendMessageSize(options.max_message_bytes);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, ClampedMillis(options.keepalive_time));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS,
                             ClampedMillis(options.keepalive_timeout));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS,
                             ClampedMillis(options.min_client_ping_interval));
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  // gRPC sets SO_REUSEPORT by default, which would let a second server bind
  // the same port and silently split clients (and their sessions) between
  // the two. A busy port must be an error.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);

  server->server_ = builder.BuildAndStart();
  if (server->server_ == nullptr || (!is_unix && bound_port == 0)) {
    // Nothing was started that needs a Shutdown; avoid the destructor's. The
    // store monitor is already running: stopped here, or its thread would
    // still be joinable at destruction (std::terminate).
    if (server->server_ != nullptr) server->server_->Shutdown();
    if (server->store_monitor_.joinable()) {
      {
        std::lock_guard<std::mutex> monitor_lock(server->store_monitor_mu_);
        server->stop_store_monitor_ = true;
      }
      server->store_monitor_cv_.notify_all();
      server->store_monitor_.join();
    }
    std::lock_guard<std::mutex> lock(server->shutdown_mu_);
    server->shut_down_ = true;
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen));
  }
  server->port_ = bound_port;
  server->address_ = is_unix ? options.listen : JoinHostPort(host, bound_port);

  if (grpc::HealthCheckServiceInterface* health = server->server_->GetHealthCheckService()) {
    std::lock_guard<std::mutex> health_lock(server->health_mu_);
    server->health_started_ = true;
    const bool ready = server->store_up_ && !server->draining_;
    health->SetServingStatus(kLivenessService, true);
    health->SetServingStatus("", ready);
    health->SetServingStatus(v1::ShipControl::service_full_name(), ready);
  }
  // Only now: gRPC drops a connection handed over before it has started.
  if (server->acceptor_ != nullptr) server->acceptor_->Start(std::move(connection_sink));
  if (server->state_store_ != nullptr) {
    SessionManager* sessions = server->sessions_.get();
    server->snapshot_writer_ = std::make_unique<SnapshotWriter>(
        server->state_store_.get(), options.snapshot_interval,
        [sessions](bool all) { return sessions->SnapshotsToSave(all); },
        // A session closed while its snapshot was being written stays
        // deleted: Close takes it out of the map before removing its file.
        [sessions](const std::string& id) { return sessions->Contains(id); }, LogLine);
  }
  return server;
}

ShipServer::~ShipServer() { Shutdown(absl::ZeroDuration()); }

void ShipServer::SetStoreUp(bool up) {
  std::lock_guard<std::mutex> lock(health_mu_);
  if (up == store_up_) return;
  store_up_ = up;
  if (up) {
    LogInfo("session store reachable again: ready");
  } else {
    LogWarning("session store unreachable: not ready");
  }
  if (draining_ || !health_started_) return;
  if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
    health->SetServingStatus("", up);
    health->SetServingStatus(v1::ShipControl::service_full_name(), up);
  }
}

void ShipServer::MarkNotReady(bool also_liveness) {
  std::lock_guard<std::mutex> lock(health_mu_);
  draining_ = true;
  if (!health_started_) return;
  if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
    health->SetServingStatus("", false);
    health->SetServingStatus(v1::ShipControl::service_full_name(), false);
    if (also_liveness) health->SetServingStatus(kLivenessService, false);
  }
}

void ShipServer::Shutdown(absl::Duration drain_deadline) {
  std::lock_guard<std::mutex> lock(shutdown_mu_);
  if (shut_down_) return;
  shut_down_ = true;
  if (server_ != nullptr) {
    // Streams learn first, so anyone who sees NOT_SERVING can rely on open
    // streams refusing further steps.
    service_->BeginShutdown();
    MarkNotReady(/*also_liveness=*/false);
    // gRPC's listener stopped here; ours must stop before gRPC's
    // Shutdown, which drops connections handed over after it.
    if (acceptor_ != nullptr) acceptor_->Stop();
    // gRPC's Shutdown waits for the calls in flight and also for every
    // connection to close, which an idle client never does: it would hold
    // the process for the whole deadline. So it runs on a helper while this
    // thread watches the calls; once none is left, the connections are
    // closed (what gRPC itself does at the deadline).
    std::thread drain([this, drain_deadline] {
      server_->Shutdown(absl::ToChronoTime(absl::Now() + drain_deadline));
    });
    const absl::Time deadline = absl::Now() + drain_deadline;
    // Two looks in a row, the first after gRPC has had time to stop taking
    // new calls.
    int idle_looks = 0;
    for (absl::Duration pause = absl::Milliseconds(10); absl::Now() + pause < deadline;
         pause = absl::Milliseconds(5)) {
      absl::SleepFor(pause);
      idle_looks = calls_->calls_in_flight() - calls_->health_watchers() <= 0 ? idle_looks + 1 : 0;
      if (idle_looks >= 2) {
        grpc_server_cancel_all_calls(server_->c_server());
        break;
      }
    }
    drain.join();
    server_->Wait();
  }
  if (sessions_ != nullptr) sessions_->StopReaper();
  if (store_monitor_.joinable()) {
    {
      std::lock_guard<std::mutex> monitor_lock(store_monitor_mu_);
      stop_store_monitor_ = true;
    }
    store_monitor_cv_.notify_all();
    store_monitor_.join();
  }
  if (snapshot_writer_ != nullptr) {
    // After the drain: every step that was answered is in the files.
    snapshot_writer_->Stop();
    snapshot_writer_->Flush().IgnoreError();  // logged
  }
  metrics_endpoint_.reset();
}

}  // namespace shipctl
