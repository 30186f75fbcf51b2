// ship_server: hosts controller sessions over gRPC (shipctl.v1.ShipControl),
// with grpc.health.v1, server reflection and Prometheus metrics.
//
//   ship_server --listen=127.0.0.1:50051 --metrics_listen=127.0.0.1:9464
//   ship_server --listen=0.0.0.0:50051 --tls_cert=server.pem --tls_key=server.key
//       [--tls_client_ca=ca.pem] [--tokens_file=tokens.txt]     (docs/security.md)
//
// SIGTERM/SIGINT: health NOT_SERVING, open streams end with UNAVAILABLE,
// in-flight calls drain for up to --drain_deadline_s (no longer than it takes
// the last call to end), exit 0. A second signal during the drain exits at
// once (status 1). If the listener ever fails, the same drain, then exit 1.
#include <pthread.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/time.h"
#include "common/command_line.h"
#include "common/log.h"
#include "common/version.h"

#include "server/service/auth.h"
#include "server/service/ship_server.h"

ABSL_FLAG(std::string, listen, "127.0.0.1:50051",
          "HOST:PORT to serve on ([V6]:PORT for IPv6, unix:PATH); port 0 picks a free port");
ABSL_FLAG(std::string, port_file, "",
          "If set, the bound HOST:PORT is written to this file once serving (removed on exit)");
ABSL_FLAG(bool, allow_insecure_remote, false,
          "Allow plaintext on a non-loopback address (no TLS; logs a warning)");
ABSL_FLAG(std::string, tls_cert, "", "PEM certificate chain: serve TLS (needs --tls_key)");
ABSL_FLAG(std::string, tls_key, "", "PEM private key of --tls_cert");
ABSL_FLAG(std::string, tls_client_ca, "",
          "PEM CA bundle: require and verify client certificates (mTLS); without "
          "--tokens_file the client certificate's CN is the caller's principal");
ABSL_FLAG(std::string, tokens_file, "",
          "Bearer tokens, one 'TOKEN PRINCIPAL [admin]' a line ('#' comments): every "
          "ShipControl call then needs 'authorization: Bearer TOKEN' (health stays open)");
ABSL_FLAG(int, max_sessions, 1000, "Maximum live sessions; beyond it CreateSession fails");
ABSL_FLAG(double, idle_timeout_s, 600,
          "Close sessions without a successful Step/Update for this long; <= 0: never");
ABSL_FLAG(int, threads, 0,
          "Worker threads for the work of every RPC, unary calls and stream steps: at most "
          "this many run at once; a unary call that finds all busy gets RESOURCE_EXHAUSTED, a "
          "stream's step waits for one (idle streams hold none; --max_streams bounds them); "
          "0: no cap (a thread per unary call as needed; stream steps on gRPC's threads), "
          "except with --session_store, where 0 means 16 (a step waits for its Redis write)");
ABSL_FLAG(int, max_message_bytes, 4 << 20,
          "Maximum request and reply size, bytes; a session whose largest Step reply or "
          "ExportSession reply would not fit is refused at CreateSession");
ABSL_FLAG(int, max_path_points, 50000,
          "Maximum segments + waypoints of one session's path (INVALID_ARGUMENT beyond)");
ABSL_FLAG(int, max_label_bytes, 1024, "Maximum bytes of a session label (INVALID_ARGUMENT beyond)");
ABSL_FLAG(int, max_session_memory_mb, 512,
          "Memory budget of all sessions together, MiB (each is charged an upper bound of what "
          "it allocates); beyond it new sessions get RESOURCE_EXHAUSTED; 0: none");
ABSL_FLAG(double, drain_deadline_s, 5, "On SIGTERM/SIGINT, wait this long for in-flight calls");
ABSL_FLAG(double, keepalive_time_s, 30, "Ping idle connections this often");
ABSL_FLAG(double, keepalive_timeout_s, 10, "Drop a connection whose ping is not acked in time");
ABSL_FLAG(std::string, metrics_listen, "",
          "HOST:PORT for Prometheus /metrics over HTTP and the live view (/live, /api; "
          "docs/live_view.md); empty: neither");
ABSL_FLAG(std::string, metrics_port_file, "",
          "If set, the bound metrics HOST:PORT is written to this file (before --port_file; "
          "removed on exit)");
ABSL_FLAG(int, step_history, 600,
          "Steps each session keeps for the live view on --metrics_listen (/live; none are kept "
          "without it); charged to --max_session_memory_mb; 0: none");
ABSL_FLAG(int, max_streams, 2000,
          "Max open Control streams; one more is refused at once with RESOURCE_EXHAUSTED; "
          "0: no cap");
ABSL_FLAG(int, max_inflight_steps, 1024,
          "Max steps (unary + stream) being computed at once (a step waiting for its session or "
          "for a CPU counts); beyond it RESOURCE_EXHAUSTED at once instead of queueing; 0: no cap");
ABSL_FLAG(int, max_connections, 2048,
          "Max open client connections; one more is reset at once. Lowered to fit the "
          "open-file limit (raised to its hard limit at start); 0: only that bound");
ABSL_FLAG(double, handshake_timeout_s, 10,
          "Close a connection that has not finished its TLS and HTTP/2 handshake in this long");
ABSL_FLAG(double, max_connection_idle_s, 300,
          "Close (GOAWAY) a connection without any call for this long; clients reconnect "
          "on their next call; <= 0: never");
ABSL_FLAG(int, max_health_watchers, 100,
          "Max open grpc.health.v1 Watch streams (they need no token); one more is cancelled "
          "at once");
ABSL_FLAG(std::string, state_dir, "",
          "Persist sessions here, one <id>.snapshot file each (atomic write + fsync): loaded "
          "at start, written every --snapshot_interval_s and after the drain on SIGTERM, "
          "deleted on close; empty: sessions die with the process (docs/reliability.md)");
// Per-principal quotas (server/service/quota.h, docs/security.md).
ABSL_FLAG(int, principal_max_sessions, 0,
          "Live sessions one principal may own; beyond it its CreateSession/ImportSession is "
          "RESOURCE_EXHAUSTED (others unaffected); the tokens file's sessions= overrides it; "
          "needs --tokens_file or --tls_client_ca; 0: no cap");
ABSL_FLAG(double, principal_max_steps_per_s, 0,
          "Steps a second one principal may make over all its sessions (a bucket of one "
          "second's worth); beyond it its steps are RESOURCE_EXHAUSTED (others unaffected); "
          "the tokens file's steps_per_s= overrides it; needs --tokens_file or "
          "--tls_client_ca; 0: no cap");
ABSL_FLAG(std::string, session_store, "",
          "Share sessions with other replicas through this Redis: redis://HOST[:PORT][/DB] or "
          "unix:///path/redis.sock[?db=N] (password: env SHIPCTL_SESSION_STORE_PASSWORD). "
          "Every step is stored before its reply; any replica continues any session "
          "(deploy/README.md); excludes --state_dir; empty: sessions live in this process");
ABSL_FLAG(double, session_store_timeout_s, 0.25,
          "With --session_store: connect/reply timeout of each store round trip; beyond it the "
          "call is UNAVAILABLE (clients retry)");
ABSL_FLAG(std::string, replica_id, "",
          "This replica's name in the session store (who holds a session) and its logs; "
          "empty: <hostname>:<pid>");
ABSL_FLAG(std::string, log_level, "info", "Least level logged: debug, info, warn, error");
ABSL_FLAG(std::string, log_format, "auto",
          "Log records as json (one object a line), text, or auto: text when stderr is a "
          "terminal, else json (docs/logging.md)");
ABSL_FLAG(std::string, access_log, "",
          "One record per RPC (method, session, principal, peer, code, latency; never a "
          "token): '-' into the log on stderr, or a file to append to; empty: none");
ABSL_FLAG(double, snapshot_interval_s, 1,
          "With --state_dir: write the sessions that changed this often (a kill -9 loses at "
          "most about this much session state)");

namespace {

absl::Duration Seconds(double s) { return absl::Seconds(s); }

// Written to a temporary file and renamed, so a reader never sees half a line.
absl::Status WritePortFile(const std::string& path, const std::string& address) {
  const std::string tmp = absl::StrCat(path, ".tmp.", getpid());
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << address << "\n";
    out.close();
    if (!out) return absl::UnavailableError(absl::StrCat("cannot write ", tmp));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    return absl::UnavailableError(
        absl::StrCat("cannot rename ", tmp, " to ", path, ": ", std::strerror(errno)));
  }
  return absl::OkStatus();
}

// Whether --tokens_file may be used, and what to warn about. Tokens are
// passwords: a file others can read is refused; one the group can read is
// allowed (a Kubernetes Secret mounted with fsGroup is 0440) with a warning.
absl::Status CheckTokensFileMode(const std::string& path, std::string* warning) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) return absl::OkStatus();  // Load reported it
  const unsigned mode = st.st_mode & 07777;
  if ((mode & S_IRWXO) != 0 || (mode & S_IWGRP) != 0) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "tokens file '%s' has mode %04o: others can read or change it; chmod 600 it "
        "(or 640 for a group that holds only the server's user)",
        path, mode));
  }
  if ((mode & S_IRGRP) != 0) {
    *warning = absl::StrFormat(
        "tokens file '%s' is readable by its group (mode %04o, gid %d); make sure "
        "that group holds only the server's user",
        path, mode, static_cast<int>(st.st_gid));
  }
  return absl::OkStatus();
}

// A flag value that is refused: logged, exit 2 (as a bad flag's parse error).
int BadFlag(const std::string& message) {
  shipctl::LogError(message);
  return shipctl::kExitUsage;
}

// A start-up failure: logged, exit 1.
int StartFailure(absl::string_view message) {
  shipctl::LogError(message);
  return shipctl::kExitFailure;
}

int WaitForSignal(const sigset_t& signals) {
  int sig = 0;
  while (sigwait(&signals, &sig) != 0) {
  }
  return sig;
}

}  // namespace

int main(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl = shipctl::ParseCommandLineOrExit(
      "ship_server",
      "Hosts shipctl controller sessions over gRPC.\n"
      "  ship_server --listen=127.0.0.1:50051 [--metrics_listen=127.0.0.1:9464]\n"
      "      [--state_dir=DIR [--snapshot_interval_s=1]]\n"
      "      [--session_store=redis://HOST:PORT [--replica_id=NAME]]\n"
      "      [--max_streams=2000] [--max_inflight_steps=1024] [--threads=0]\n"
      "Overload: --threads caps the RPC work done at once (one more unary call is refused with\n"
      "RESOURCE_EXHAUSTED, a stream's step waits), --max_streams the open\n"
      "Control streams and --max_inflight_steps the steps being computed, each refused at once\n"
      "with RESOURCE_EXHAUSTED rather than queued; a request whose deadline has passed when\n"
      "its handler runs is dropped unprocessed (DEADLINE_EXCEEDED). All are counted in\n"
      "shipctl_requests_shed_total / shipctl_rpcs_total. Restarts: with --state_dir a graceful\n"
      "restart (SIGTERM, then the same flags) is bumpless; after kill -9 each session resumes\n"
      "from its last snapshot (docs/reliability.md).\n"
      "Connections: at most --max_connections open (one more is reset), each must finish its\n"
      "handshake within --handshake_timeout_s; the open-file limit is raised to its hard limit.\n"
      "Exit: 0 after a signal and the drain, 1 start-up error or the listener failed (health\n"
      "went NOT_SERVING first), 2 bad flags.",
      argc, argv);
  if (!cl.positional.empty()) {
    return shipctl::UsageError("ship_server",
                               absl::StrCat("unexpected argument '", cl.positional[0], "'"));
  }

  shipctl::LogOptions log_options;
  log_options.name = "ship_server";
  log_options.access_log = absl::GetFlag(FLAGS_access_log);
  {
    absl::StatusOr<shipctl::LogLevel> level = shipctl::ParseLogLevel(absl::GetFlag(FLAGS_log_level));
    if (!level.ok()) return shipctl::UsageError("ship_server", std::string(level.status().message()));
    log_options.level = *level;
    absl::StatusOr<shipctl::LogFormat> format =
        shipctl::ParseLogFormat(absl::GetFlag(FLAGS_log_format));
    if (!format.ok()) {
      return shipctl::UsageError("ship_server", std::string(format.status().message()));
    }
    log_options.format = *format;
  }
  if (absl::Status s = shipctl::InitLogging(log_options); !s.ok()) {
    return StartFailure(s.message());
  }

  // Block the shutdown signals before gRPC starts any thread (threads inherit
  // the mask), then take them synchronously with sigwait on this thread: no
  // async-signal-safety concerns.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  shipctl::ShipServerOptions options;
  options.listen = absl::GetFlag(FLAGS_listen);
  options.allow_insecure_remote = absl::GetFlag(FLAGS_allow_insecure_remote);
  options.max_sessions = absl::GetFlag(FLAGS_max_sessions);
  const double idle_timeout_s = absl::GetFlag(FLAGS_idle_timeout_s);
  options.idle_timeout = idle_timeout_s > 0 ? Seconds(idle_timeout_s) : absl::InfiniteDuration();
  options.threads = absl::GetFlag(FLAGS_threads);
  options.max_message_bytes = absl::GetFlag(FLAGS_max_message_bytes);
  options.max_path_points = absl::GetFlag(FLAGS_max_path_points);
  options.max_label_bytes = absl::GetFlag(FLAGS_max_label_bytes);
  options.max_session_memory_mb = absl::GetFlag(FLAGS_max_session_memory_mb);
  options.keepalive_time = Seconds(absl::GetFlag(FLAGS_keepalive_time_s));
  options.keepalive_timeout = Seconds(absl::GetFlag(FLAGS_keepalive_timeout_s));
  options.metrics_listen = absl::GetFlag(FLAGS_metrics_listen);
  options.step_history = absl::GetFlag(FLAGS_step_history);
  if (options.step_history < 0 ||
      options.step_history > shipctl::ShipServerOptions::kMaxStepHistory) {
    return BadFlag(absl::StrCat("--step_history must be in [0, ",
                                shipctl::ShipServerOptions::kMaxStepHistory, "]"));
  }
  const std::string metrics_port_file = absl::GetFlag(FLAGS_metrics_port_file);
  if (!metrics_port_file.empty() && options.metrics_listen.empty()) {
    return BadFlag("--metrics_port_file needs --metrics_listen");
  }
  options.max_streams = absl::GetFlag(FLAGS_max_streams);
  options.max_inflight_steps = absl::GetFlag(FLAGS_max_inflight_steps);
  options.state_dir = absl::GetFlag(FLAGS_state_dir);
  options.session_store = absl::GetFlag(FLAGS_session_store);
  options.replica_id = absl::GetFlag(FLAGS_replica_id);
  const double session_store_timeout_s = absl::GetFlag(FLAGS_session_store_timeout_s);
  if (!(session_store_timeout_s > 0) || session_store_timeout_s > 60) {
    return BadFlag("--session_store_timeout_s must be in (0, 60]");
  }
  options.session_store_timeout = Seconds(session_store_timeout_s);
  options.max_connections = absl::GetFlag(FLAGS_max_connections);
  options.max_health_watchers = absl::GetFlag(FLAGS_max_health_watchers);
  const double handshake_timeout_s = absl::GetFlag(FLAGS_handshake_timeout_s);
  if (!(handshake_timeout_s > 0)) {
    return BadFlag("--handshake_timeout_s must be > 0");
  }
  options.handshake_timeout = Seconds(handshake_timeout_s);
  const double max_connection_idle_s = absl::GetFlag(FLAGS_max_connection_idle_s);
  options.max_connection_idle =
      max_connection_idle_s > 0 ? Seconds(max_connection_idle_s) : absl::ZeroDuration();
  // The accept loop stops for nothing else; if it does, exit non-zero (after
  // draining what is connected) so that a supervisor restarts the server.
  static std::atomic<bool> listener_failed{false};
  options.on_listener_failure = [](const std::string&) {
    listener_failed.store(true);
    kill(getpid(), SIGTERM);
  };
  const double snapshot_interval_s = absl::GetFlag(FLAGS_snapshot_interval_s);
  if (!(snapshot_interval_s > 0) || snapshot_interval_s > 86400) {
    return BadFlag("--snapshot_interval_s must be in (0, 86400]");
  }
  options.snapshot_interval = Seconds(snapshot_interval_s);

  const std::string tls_cert = absl::GetFlag(FLAGS_tls_cert);
  const std::string tls_key = absl::GetFlag(FLAGS_tls_key);
  const std::string tls_client_ca = absl::GetFlag(FLAGS_tls_client_ca);
  if (tls_cert.empty() != tls_key.empty()) {
    return BadFlag("--tls_cert and --tls_key go together");
  }
  if (!tls_client_ca.empty() && tls_cert.empty()) {
    return BadFlag("--tls_client_ca needs --tls_cert and --tls_key");
  }
  if (!tls_cert.empty()) {
    absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
        shipctl::MakeServerTlsCredentials(tls_cert, tls_key, tls_client_ca);
    if (!credentials.ok()) {
      return StartFailure(credentials.status().message());
    }
    options.credentials = *std::move(credentials);
  }
  shipctl::AuthenticatorOptions auth;
  if (const std::string tokens_file = absl::GetFlag(FLAGS_tokens_file); !tokens_file.empty()) {
    absl::StatusOr<shipctl::TokenTable> tokens = shipctl::TokenTable::Load(tokens_file);
    if (!tokens.ok()) {
      return StartFailure(tokens.status().message());
    }
    std::string warning;
    if (absl::Status s = CheckTokensFileMode(tokens_file, &warning); !s.ok()) {
      return StartFailure(s.message());
    }
    if (!warning.empty()) shipctl::LogWarning(warning, {{"tokens_file", tokens_file}});
    auth.tokens = std::make_shared<const shipctl::TokenTable>(*std::move(tokens));
  }
  auth.client_cert_principal = !tls_client_ca.empty();
  auth.default_quota.max_sessions = absl::GetFlag(FLAGS_principal_max_sessions);
  auth.default_quota.max_steps_per_s = absl::GetFlag(FLAGS_principal_max_steps_per_s);
  if (auth.default_quota.max_sessions < 0 || !(auth.default_quota.max_steps_per_s >= 0) ||
      auth.default_quota.max_steps_per_s > 1e9) {
    return BadFlag("--principal_max_sessions must be >= 0 and "
                   "--principal_max_steps_per_s in [0, 1e9]");
  }
  if ((auth.default_quota.max_sessions > 0 || auth.default_quota.max_steps_per_s > 0) &&
      auth.tokens == nullptr && !auth.client_cert_principal) {
    return BadFlag("per-principal quotas need principals (--tokens_file or "
                   "--tls_client_ca); without them use --max_sessions / --max_inflight_steps");
  }
  if (auth.tokens != nullptr || auth.client_cert_principal) {
    options.authenticator = std::make_shared<const shipctl::Authenticator>(std::move(auth));
  }

  const double drain_s = absl::GetFlag(FLAGS_drain_deadline_s);
  if (!(drain_s >= 0)) {
    return BadFlag("--drain_deadline_s must be >= 0");
  }

  // Every connection is a descriptor: take all the system allows, so that the
  // connection cap, not the default soft limit (often 1024), decides.
  const uint64_t nofile = shipctl::RaiseOpenFileLimit();

  absl::StatusOr<std::unique_ptr<shipctl::ShipServer>> server = shipctl::ShipServer::Start(options);
  if (!server.ok()) {
    return StartFailure(server.status().message());
  }
  if ((*server)->plaintext_remote()) {
    shipctl::LogWarning(
        absl::StrCat("serving plaintext (no TLS) on a non-loopback address: ",
                     options.authenticator != nullptr
                         ? "bearer tokens and control data cross the network in cleartext"
                         : "no authentication either: anyone who can reach it can steer every "
                           "session"),
        {{"address", (*server)->address()}});
  }
  if (!metrics_port_file.empty()) {
    if (absl::Status s = WritePortFile(metrics_port_file, (*server)->metrics_address()); !s.ok()) {
      return StartFailure(s.message());
    }
  }
  const std::string port_file = absl::GetFlag(FLAGS_port_file);
  if (!port_file.empty()) {
    if (absl::Status s = WritePortFile(port_file, (*server)->address()); !s.ok()) {
      return StartFailure(s.message());
    }
  }
  if (!options.state_dir.empty()) {
    shipctl::LogInfo("sessions restored",
                     {{"state_dir", options.state_dir},
                      {"restored", (*server)->restored_sessions()},
                      {"files_skipped", (*server)->state_problems().size()}});
  }
  if (!(*server)->metrics_address().empty()) {
    shipctl::LogInfo("metrics endpoint",
                     {{"url", absl::StrCat("http://", (*server)->metrics_address(), "/metrics")}});
    shipctl::LogInfo("live view",
                     {{"url", absl::StrCat("http://", (*server)->metrics_address(), "/live")}});
    std::string metrics_host;
    int metrics_port = 0;
    if (shipctl::SplitHostPort(options.metrics_listen, &metrics_host, &metrics_port).ok() &&
        !shipctl::IsLoopbackHost(metrics_host)) {
      shipctl::LogWarning(
          absl::StrCat(
              "/metrics is plain HTTP without authentication on a non-loopback address: anyone "
              "who can reach it reads session counts and load; keep it on a private network or "
              "bind 127.0.0.1. The live view (/live, /api) shares it: ",
              options.authenticator == nullptr
                  ? "without --tokens_file every session's track and inputs are open too"
              : options.authenticator->requires_token()
                  ? "its bearer tokens cross the network in cleartext"
                  : "its /api answers 401 (plain HTTP carries no client certificate)"),
          {{"address", (*server)->metrics_address()}});
    }
  }
  if ((*server)->acceptor() != nullptr) {
    shipctl::LogInfo("connection cap", {{"max_connections", (*server)->max_connections()},
                                        {"open_file_limit", nofile}});
  }
  shipctl::LogInfo(
      "listening",
      {{"address", (*server)->address()},
       {"transport", options.credentials == nullptr ? "plaintext"
                     : tls_client_ca.empty()        ? "TLS"
                                                    : "mTLS"},
       {"authentication", options.authenticator == nullptr ? "none"
                          : options.authenticator->requires_token() ? "bearer tokens"
                                                                    : "client certificate"},
       {"version", shipctl::ProjectVersion()},
       {"git", shipctl::GitDescribe()}});

  const int sig = WaitForSignal(signals);
  shipctl::LogInfo("draining", {{"signal", strsignal(sig)}, {"deadline_s", drain_s}});
  // A second signal means "stop now"; the watcher is left running and dies
  // with the process.
  std::thread([signals] {
    WaitForSignal(signals);
    shipctl::LogWarning("second signal, exiting without drain");
    shipctl::FlushLogs();
    _exit(1);
  }).detach();

  (*server)->Shutdown(Seconds(drain_s));
  server->reset();
  if (!port_file.empty()) std::remove(port_file.c_str());
  if (!metrics_port_file.empty()) std::remove(metrics_port_file.c_str());
  if (listener_failed.load()) {
    shipctl::LogError("stopped: the listener failed");
    return shipctl::kExitFailure;
  }
  shipctl::LogInfo("stopped");
  return shipctl::kExitOk;
}
