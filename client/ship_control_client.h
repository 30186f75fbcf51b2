// C++ client of the shipctl.v1.ShipControl service: channel set-up, a deadline
// per call, retries of UNAVAILABLE (and of calls the server itself cancelled)
// for idempotent calls, and a Control stream
// that survives reconnects. Used by ship_client, ship_sim --server, ship_load
// and the tests.
#ifndef SHIPCTL_CLIENT_SHIP_CONTROL_CLIENT_H_
#define SHIPCTL_CLIENT_SHIP_CONTROL_CLIENT_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "grpcpp/channel.h"
#include "grpcpp/support/status.h"

#include "shipctl/v1/control_service.grpc.pb.h"
#include "shipctl/v1/control_service.pb.h"

namespace shipctl {

// Maps a gRPC status to the absl::Status with the same code (the two enums
// share google.rpc.Code) and message.
absl::Status GrpcToAbslStatus(const grpc::Status& status);  // = FromGrpcStatus

struct ClientOptions {
  // gRPC target, e.g. "127.0.0.1:50051" or "dns:///ship.example:443".
  std::string target;
  // Deadline of each unary attempt, and how long ControlStream::Step waits
  // for one reply.
  absl::Duration call_timeout = absl::Seconds(5);
  // Retries of an idempotent unary call that failed with UNAVAILABLE or that
  // the server cancelled (a draining server cancels late calls)
  // (so at most max_retries + 1 attempts). >= 0.
  int max_retries = 5;
  // Exponential back-off between attempts: initial_backoff, doubling, capped
  // at max_backoff, with +-20% jitter. Also the channel's reconnect back-off.
  absl::Duration initial_backoff = absl::Milliseconds(50);
  absl::Duration max_backoff = absl::Seconds(2);
  // How long ControlStream::Step keeps re-opening a broken stream before it
  // gives up with UNAVAILABLE.
  absl::Duration reconnect_window = absl::Seconds(30);
  // If set, sent as "authorization: Bearer <token>" metadata on every call.
  std::string token;
  // If set, the channel uses TLS with this PEM file of root certificates;
  // otherwise the channel is insecure (plaintext). A token sent over a
  // plaintext channel crosses the network in cleartext: use TLS off loopback.
  std::string tls_ca_file;
  // mTLS: this client's PEM certificate chain and private key, presented to
  // a server started with --tls_client_ca. Both or neither; need tls_ca_file.
  std::string tls_cert_file;
  std::string tls_key_file;
  // Expect this name in the server's certificate instead of the target's
  // host (e.g. "localhost" for a test certificate reached by IP). Needs
  // tls_ca_file.
  std::string tls_server_name;
  // HTTP/2 keepalive ping interval on the channel (the server's keepalive
  // policy must permit it); pings are only sent while calls are active.
  absl::Duration keepalive_time = absl::Seconds(60);
  absl::Duration keepalive_timeout = absl::Seconds(20);
  // Largest message sent or received.
  int max_message_bytes = 16 << 20;
};

class ControlStream;

// Metadata header naming the session a call is about (a routing hint only;
// the server goes by the request's session_id).
inline constexpr char kSessionHeader[] = "x-shipctl-session";
// Trailing metadata on a RESOURCE_EXHAUSTED that is worth retrying (the
// server shed the call or the principal is over its step rate): the server's
// hint, in milliseconds, of how long to wait. Such a refusal is retried like
// UNAVAILABLE, after max(back-off, min(hint, max_backoff)); one without it
// (the session limit, a message too large) is returned as it is.
inline constexpr char kRetryAfterHeader[] = "x-shipctl-retry-after-ms";

// Thread-safe: unary calls may be made concurrently from several threads, and
// several ControlStreams may be open at once (each used by one thread).
//
// Every call about a session (Step, GetSession, UpdateSession, CloseSession,
// and a Control stream, with the session of the request that opens it)
// carries the metadata header kSessionHeader = the session id, so that a
// proxy can route it by consistent hashing (deploy/README.md).
class ShipControlClient {
 public:
  // Validates the options and creates the channel. Does not wait for the
  // server (the channel connects lazily; see WaitForConnected).
  // InvalidArgument on bad options, NotFound if a TLS file is unreadable.
  static absl::StatusOr<std::unique_ptr<ShipControlClient>> Connect(const ClientOptions& options);

  // Blocks until the channel is connected or `timeout` elapses
  // (DEADLINE_EXCEEDED).
  absl::Status WaitForConnected(absl::Duration timeout);

  // "Retried" below: on UNAVAILABLE, CANCELLED by the server, or a
  // RESOURCE_EXHAUSTED with kRetryAfterHeader, up to max_retries times with
  // back-off (see ClientOptions).
  // Not retried (a retry could create a second session).
  absl::StatusOr<v1::CreateSessionResponse> CreateSession(const v1::CreateSessionRequest& request);
  // Retried: the server treats a repeat of the last seq as a retry and
  // returns the cached reply.
  absl::StatusOr<v1::StepReply> Step(const v1::StepRequest& request);
  // Retried.
  absl::StatusOr<v1::SessionInfo> GetSession(const std::string& session_id);
  // Retried. Follows next_page_token: returns every page's sessions in one
  // response (next_page_token empty).
  absl::StatusOr<v1::ListSessionsResponse> ListSessions();
  // Not retried.
  absl::StatusOr<v1::SessionInfo> UpdateSession(const v1::UpdateSessionRequest& request);
  // Not retried (a second close would be NOT_FOUND).
  absl::Status CloseSession(const std::string& session_id);
  // The session's complete state (ExportSession). Retried unless
  // close_after_export: a retry of an export that closed the session
  // but lost its reply would find nothing (NOT_FOUND), so that one is tried
  // once.
  absl::StatusOr<v1::SessionSnapshot> ExportSession(const std::string& session_id,
                                                    bool close_after_export = false);
  // Installs a snapshot under its id (ImportSession); returns its info. Not
  // retried (a second import would be ALREADY_EXISTS).
  absl::StatusOr<v1::SessionInfo> ImportSession(const v1::SessionSnapshot& snapshot);

  // grpc.health.v1.Health/Check of `service` ("" = the whole server).
  // Returns "SERVING", "NOT_SERVING", "SERVICE_UNKNOWN" or "UNKNOWN"; RPC
  // errors (NOT_FOUND for a service the server does not know, UNIMPLEMENTED
  // without a health service) as a status. Retried.
  absl::StatusOr<std::string> HealthCheck(const std::string& service = "");

  // A Control stream; opened lazily by its first Step. The client must
  // outlive it.
  std::unique_ptr<ControlStream> OpenStream();

  const ClientOptions& options() const { return options_; }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }

 private:
  friend class ControlStream;

  ShipControlClient(ClientOptions options, std::shared_ptr<grpc::Channel> channel);

  // Deadline and metadata of one call; `session_id` (if not empty) goes in
  // kSessionHeader.
  void PrepareContext(grpc::ClientContext* context, absl::Duration timeout,
                      const std::string& session_id) const;
  // Back-off before attempt `attempt` + 1 (attempt 0 is the first retry).
  absl::Duration Backoff(int attempt) const;

  // Runs `call(context)` once, or up to max_retries + 1 times while it
  // returns UNAVAILABLE if `idempotent`. `session_id`: see PrepareContext.
  template <typename Call>
  absl::Status Invoke(bool idempotent, const std::string& session_id, Call call);

  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

// A Control bidirectional stream that survives reconnects. Requests and
// replies alternate: Step sends one request and waits for its reply. Not
// thread-safe (one caller at a time).
class ControlStream {
 public:
  ~ControlStream();  // cancels an open stream
  ControlStream(const ControlStream&) = delete;
  ControlStream& operator=(const ControlStream&) = delete;

  // Sends one request and waits (up to call_timeout) for its reply.
  //  - On a broken stream (UNAVAILABLE, connection lost, server restart, a
  //    call the server cancelled (CANCELLED), a step or stream the server
  //    shed (RESOURCE_EXHAUSTED with kRetryAfterHeader: overload, the
  //    principal's step rate; waiting at least the server's hint), the
  //    server ending the stream without a reply, or without a status
  //    (UNKNOWN: a proxy whose replica died mid-stream)) re-opens the stream with
  //    back-off and re-sends the same request (Step is idempotent on seq)
  //    until reconnect_window elapses (an attempt under way then finishes:
  //    up to call_timeout + 1 s later); then the last error.
  //  - No reply within call_timeout: the stream is cancelled and
  //    DEADLINE_EXCEEDED returned.
  //  - Other errors (INVALID_ARGUMENT, NOT_FOUND, FAILED_PRECONDITION...)
  //    end the stream on the server and are returned as they are.
  // After any error the next Step opens a new stream.
  absl::StatusOr<v1::StepReply> Step(const v1::StepRequest& request);

  // Half-closes the stream (WritesDone) and returns the server's final
  // status (waiting up to call_timeout). OK when no stream is open.
  absl::Status Close();

  // Streams opened so far (1 after the first Step without reconnects).
  int streams_opened() const { return streams_opened_; }

 private:
  friend class ShipControlClient;
  struct Call;
  explicit ControlStream(ShipControlClient* client);

  // One attempt on the current stream (opening it if needed). On failure the
  // stream is finished and `*broken` says whether re-opening may help.
  absl::StatusOr<v1::StepReply> Attempt(const v1::StepRequest& request, bool* broken);
  // Cancels and finishes the current stream, if any.
  void Abandon();

  ShipControlClient* client_;
  std::unique_ptr<Call> call_;
  int streams_opened_ = 0;
  // The server's retry hint from the last failed attempt (kRetryAfterHeader).
  absl::Duration retry_hint_ = absl::ZeroDuration();
};

}  // namespace shipctl

#endif  // SHIPCTL_CLIENT_SHIP_CONTROL_CLIENT_H_
