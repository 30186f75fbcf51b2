#include "client/ship_control_client.h"

#include <algorithm>
#include <cstdint>
#include <optional>
#include <utility>

#include "absl/random/random.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "common/channel_credentials.h"
#include "common/health_check.h"
#include "common/status_mapping.h"
#include "grpcpp/create_channel.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/security/credentials.h"
#include "grpcpp/support/channel_arguments.h"

namespace shipctl {
namespace {

std::chrono::system_clock::time_point ToChrono(absl::Time t) { return absl::ToChronoTime(t); }

int ToMillis(absl::Duration d) {
  return static_cast<int>(std::clamp<int64_t>(absl::ToInt64Milliseconds(d), 1, INT32_MAX));
}

// Whether a failed call may be sent again (idempotent calls only): the server
// was unreachable (UNAVAILABLE), or it cancelled the call itself (CANCELLED;
// this client cancels only calls it does not retry). A server that is shutting
// down cancels the calls that reach it after its drain began, and these calls
// were never served.
bool IsRetriable(const absl::Status& status) {
  return status.code() == absl::StatusCode::kUnavailable ||
         status.code() == absl::StatusCode::kCancelled;
}

// The server's hint (kRetryAfterHeader) on a RESOURCE_EXHAUSTED worth
// retrying, capped at `cap`; nullopt when there is none.
std::optional<absl::Duration> RetryHint(const absl::Status& status,
                                        const grpc::ClientContext& context, absl::Duration cap) {
  if (status.code() != absl::StatusCode::kResourceExhausted) return std::nullopt;
  const auto& trailers = context.GetServerTrailingMetadata();
  auto it = trailers.find(kRetryAfterHeader);
  if (it == trailers.end()) return std::nullopt;
  int64_t ms = 0;
  if (!absl::SimpleAtoi(absl::string_view(it->second.data(), it->second.size()), &ms) || ms < 0) {
    return std::nullopt;
  }
  return std::min(absl::Milliseconds(ms), cap);
}

// Adds context to the message of a status, keeping its code.
absl::Status Annotate(const absl::Status& status, absl::string_view note) {
  return absl::Status(status.code(), absl::StrCat(status.message(), " (", note, ")"));
}

}  // namespace

absl::Status GrpcToAbslStatus(const grpc::Status& status) { return FromGrpcStatus(status); }

// ---------------------------------------------------------------------------
// ShipControlClient

absl::StatusOr<std::unique_ptr<ShipControlClient>> ShipControlClient::Connect(
    const ClientOptions& options) {
  if (options.target.empty()) return absl::InvalidArgumentError("client target is empty");
  if (options.call_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("call_timeout must be > 0");
  }
  if (options.max_retries < 0) return absl::InvalidArgumentError("max_retries must be >= 0");
  if (options.initial_backoff <= absl::ZeroDuration() ||
      options.max_backoff < options.initial_backoff) {
    return absl::InvalidArgumentError("need 0 < initial_backoff <= max_backoff");
  }
  if (options.reconnect_window < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("reconnect_window must be >= 0");
  }
  if (options.keepalive_time <= absl::ZeroDuration() ||
      options.keepalive_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("keepalive_time and keepalive_timeout must be > 0");
  }
  if (options.max_message_bytes <= 0) {
    return absl::InvalidArgumentError("max_message_bytes must be > 0");
  }
  for (char c : options.token) {
    // Metadata values must be printable ASCII.
    if (c < 0x20 || c > 0x7e) {
      return absl::InvalidArgumentError("token contains a non-printable character");
    }
  }

  grpc::ChannelArguments args;
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      MakeChannelCredentials({.ca_file = options.tls_ca_file,
                              .cert_file = options.tls_cert_file,
                              .key_file = options.tls_key_file,
                              .server_name = options.tls_server_name},
                             &args);
  if (!credentials.ok()) return credentials.status();

  // Retries are ours (only for idempotent calls, with our back-off).
  args.SetInt(GRPC_ARG_ENABLE_RETRIES, 0);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, ToMillis(options.keepalive_time));
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ToMillis(options.keepalive_timeout));
  args.SetInt(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 0);
  args.SetInt(GRPC_ARG_HTTP2_MAX_PINGS_WITHOUT_DATA, 0);
  args.SetMaxReceiveMessageSize(options.max_message_bytes);
  args.SetMaxSendMessageSize(options.max_message_bytes);
  // Reconnect quickly after a server restart: the channel's own back-off
  // would otherwise grow to minutes and outlast reconnect_window.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, ToMillis(options.initial_backoff));
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, ToMillis(options.initial_backoff));
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, ToMillis(options.max_backoff));
  // Each client owns its connection (no sharing of subchannels between
  // clients of one process), so one client's reconnects do not affect others.
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);

  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateCustomChannel(options.target, *credentials, args);
  if (channel == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot create a channel to '", options.target, "'"));
  }
  return std::unique_ptr<ShipControlClient>(new ShipControlClient(options, std::move(channel)));
}

ShipControlClient::ShipControlClient(ClientOptions options, std::shared_ptr<grpc::Channel> channel)
    : options_(std::move(options)),
      channel_(std::move(channel)),
      stub_(v1::ShipControl::NewStub(channel_)) {}

absl::Status ShipControlClient::WaitForConnected(absl::Duration timeout) {
  if (channel_->WaitForConnected(ToChrono(absl::Now() + timeout))) return absl::OkStatus();
  return absl::DeadlineExceededError(absl::StrCat("not connected to ", options_.target, " within ",
                                                  absl::FormatDuration(timeout)));
}

void ShipControlClient::PrepareContext(grpc::ClientContext* context, absl::Duration timeout,
                                       const std::string& session_id) const {
  if (timeout != absl::InfiniteDuration()) context->set_deadline(ToChrono(absl::Now() + timeout));
  if (!options_.token.empty()) {
    context->AddMetadata("authorization", absl::StrCat("Bearer ", options_.token));
  }
  // Ids are printable ASCII when valid; an invalid one is left out (the
  // server answers NOT_FOUND for it anyway) rather than failing the call.
  const bool printable = std::all_of(session_id.begin(), session_id.end(),
                                     [](char c) { return c >= 0x20 && c <= 0x7e; });
  if (!session_id.empty() && printable) context->AddMetadata(kSessionHeader, session_id);
}

absl::Duration ShipControlClient::Backoff(int attempt) const {
  absl::Duration backoff = options_.initial_backoff;
  for (int i = 0; i < attempt && backoff < options_.max_backoff; ++i) backoff *= 2;
  backoff = std::min(backoff, options_.max_backoff);
  // Jitter spreads the reconnects of many clients after a server restart.
  thread_local absl::InsecureBitGen gen;
  return backoff * absl::Uniform(gen, 0.8, 1.2);
}

template <typename Call>
absl::Status ShipControlClient::Invoke(bool idempotent, const std::string& session_id, Call call) {
  const int attempts = idempotent ? options_.max_retries + 1 : 1;
  absl::Status status;
  absl::Duration hint = absl::ZeroDuration();
  for (int i = 0; i < attempts; ++i) {
    if (i > 0) absl::SleepFor(std::max(Backoff(i - 1), hint));
    grpc::ClientContext context;
    PrepareContext(&context, options_.call_timeout, session_id);
    status = GrpcToAbslStatus(call(&context));
    const std::optional<absl::Duration> shed = RetryHint(status, context, options_.max_backoff);
    if (!IsRetriable(status) && !shed.has_value()) return status;
    hint = shed.value_or(absl::ZeroDuration());
  }
  if (attempts > 1) return Annotate(status, absl::StrCat("gave up after ", attempts, " attempts"));
  return status;
}

absl::StatusOr<v1::CreateSessionResponse> ShipControlClient::CreateSession(
    const v1::CreateSessionRequest& request) {
  v1::CreateSessionResponse response;
  absl::Status status = Invoke(/*idempotent=*/false, "", [&](grpc::ClientContext* context) {
    return stub_->CreateSession(context, request, &response);
  });
  if (!status.ok()) return status;
  return response;
}

absl::StatusOr<v1::StepReply> ShipControlClient::Step(const v1::StepRequest& request) {
  v1::StepReply reply;
  absl::Status status =
      Invoke(/*idempotent=*/true, request.session_id(), [&](grpc::ClientContext* context) {
        reply.Clear();
        return stub_->Step(context, request, &reply);
      });
  if (!status.ok()) return status;
  return reply;
}

absl::StatusOr<v1::SessionInfo> ShipControlClient::GetSession(const std::string& session_id) {
  v1::GetSessionRequest request;
  request.set_session_id(session_id);
  v1::SessionInfo info;
  absl::Status status = Invoke(/*idempotent=*/true, session_id, [&](grpc::ClientContext* context) {
    info.Clear();
    return stub_->GetSession(context, request, &info);
  });
  if (!status.ok()) return status;
  return info;
}

absl::StatusOr<v1::ListSessionsResponse> ShipControlClient::ListSessions() {
  // Every page, merged (the server pages when the sessions would not fit
  // one message); each page is retried on its own.
  v1::ListSessionsResponse all;
  v1::ListSessionsRequest request;
  do {
    v1::ListSessionsResponse page;
    absl::Status status = Invoke(/*idempotent=*/true, "", [&](grpc::ClientContext* context) {
      page.Clear();
      return stub_->ListSessions(context, request, &page);
    });
    if (!status.ok()) return status;
    for (v1::SessionInfo& info : *page.mutable_sessions()) *all.add_sessions() = std::move(info);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  return all;
}

absl::StatusOr<v1::SessionInfo> ShipControlClient::UpdateSession(
    const v1::UpdateSessionRequest& request) {
  v1::SessionInfo info;
  absl::Status status = Invoke(
      /*idempotent=*/false, request.session_id(),
      [&](grpc::ClientContext* context) { return stub_->UpdateSession(context, request, &info); });
  if (!status.ok()) return status;
  return info;
}

absl::Status ShipControlClient::CloseSession(const std::string& session_id) {
  v1::CloseSessionRequest request;
  request.set_session_id(session_id);
  v1::CloseSessionResponse response;
  return Invoke(/*idempotent=*/false, session_id, [&](grpc::ClientContext* context) {
    return stub_->CloseSession(context, request, &response);
  });
}

absl::StatusOr<v1::SessionSnapshot> ShipControlClient::ExportSession(const std::string& session_id,
                                                                     bool close_after_export) {
  v1::ExportSessionRequest request;
  request.set_session_id(session_id);
  request.set_close_after_export(close_after_export);
  v1::ExportSessionResponse response;
  absl::Status status =
      Invoke(/*idempotent=*/!close_after_export, session_id, [&](grpc::ClientContext* context) {
        response.Clear();
        return stub_->ExportSession(context, request, &response);
      });
  if (!status.ok()) return status;
  return std::move(*response.mutable_snapshot());
}

absl::StatusOr<v1::SessionInfo> ShipControlClient::ImportSession(
    const v1::SessionSnapshot& snapshot) {
  v1::ImportSessionRequest request;
  *request.mutable_snapshot() = snapshot;
  v1::ImportSessionResponse response;
  absl::Status status = Invoke(
      /*idempotent=*/false, snapshot.session_id(), [&](grpc::ClientContext* context) {
        return stub_->ImportSession(context, request, &response);
      });
  if (!status.ok()) return status;
  return std::move(*response.mutable_session());
}

absl::StatusOr<std::string> ShipControlClient::HealthCheck(const std::string& service) {
  std::string serving;
  absl::Status status = Invoke(/*idempotent=*/true, "", [&](grpc::ClientContext* context) {
    absl::StatusOr<std::string> checked = CheckHealth(channel_, service, context);
    if (!checked.ok()) return ToGrpcStatus(checked.status());
    serving = *std::move(checked);
    return grpc::Status::OK;
  });
  if (!status.ok()) return status;
  return serving;
}

std::unique_ptr<ControlStream> ShipControlClient::OpenStream() {
  return std::unique_ptr<ControlStream>(new ControlStream(this));
}

// ---------------------------------------------------------------------------
// ControlStream
//
// Built on the async API so that every wait has a deadline: the synchronous
// stream's Read cannot time out. One operation is outstanding at a time.

struct ControlStream::Call {
  // Declared first: destroyed last, after the call that uses it.
  grpc::CompletionQueue cq;
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientAsyncReaderWriter<v1::StepRequest, v1::StepReply>> stream;

  enum class Result { kOk, kFailed, kTimeout };

  // Waits for the one outstanding operation.
  Result Wait(absl::Time deadline) {
    void* tag = nullptr;
    bool ok = false;
    switch (cq.AsyncNext(&tag, &ok, ToChrono(deadline))) {
      case grpc::CompletionQueue::GOT_EVENT:
        return ok ? Result::kOk : Result::kFailed;
      case grpc::CompletionQueue::TIMEOUT:
        return Result::kTimeout;
      case grpc::CompletionQueue::SHUTDOWN:
        break;
    }
    return Result::kFailed;
  }

  // After a timeout: cancels the call and waits for the pending operation,
  // which then completes promptly.
  void CancelPending() {
    context.TryCancel();
    Wait(absl::InfiniteFuture());
  }

  // Finishes the call (no operation may be pending) and shuts the queue
  // down. Cancels the call if the server does not end it by `deadline`; then
  // the status is the local CANCELLED and `*cancelled_here` (if given) is set.
  grpc::Status Finish(absl::Time deadline, bool* cancelled_here = nullptr) {
    grpc::Status status;
    stream->Finish(&status, /*tag=*/this);
    const bool timed_out = Wait(deadline) == Result::kTimeout;
    if (timed_out) CancelPending();
    // The server's status may still have won the race with the cancel.
    if (cancelled_here != nullptr) {
      *cancelled_here = timed_out && status.error_code() == grpc::StatusCode::CANCELLED;
    }
    cq.Shutdown();
    void* tag = nullptr;
    bool ok = false;
    while (cq.Next(&tag, &ok)) {
    }
    return status;
  }
};

ControlStream::ControlStream(ShipControlClient* client) : client_(client) {}

ControlStream::~ControlStream() { Abandon(); }

void ControlStream::Abandon() {
  if (call_ == nullptr) return;
  call_->context.TryCancel();
  call_->Finish(absl::InfiniteFuture());
  call_.reset();
}

absl::StatusOr<v1::StepReply> ControlStream::Attempt(const v1::StepRequest& request, bool* broken) {
  using Result = Call::Result;
  *broken = false;
  const absl::Duration timeout = client_->options_.call_timeout;
  const absl::Time deadline = absl::Now() + timeout;
  Result result = Result::kOk;
  v1::StepReply reply;

  if (call_ == nullptr) {
    call_ = std::make_unique<Call>();
    // The stream itself has no deadline; each reply has one. Routed by the
    // session of the request that opens it.
    client_->PrepareContext(&call_->context, absl::InfiniteDuration(), request.session_id());
    call_->stream = client_->stub_->PrepareAsyncControl(&call_->context, &call_->cq);
    ++streams_opened_;
    call_->stream->StartCall(/*tag=*/call_.get());
    result = call_->Wait(deadline);
  }
  if (result == Result::kOk) {
    call_->stream->Write(request, /*tag=*/call_.get());
    result = call_->Wait(deadline);
  }
  if (result == Result::kOk) {
    call_->stream->Read(&reply, /*tag=*/call_.get());
    result = call_->Wait(deadline);
  }
  if (result == Result::kOk) return reply;

  if (result == Result::kTimeout) {
    call_->CancelPending();
    call_->Finish(absl::InfiniteFuture());
    call_.reset();
    return absl::DeadlineExceededError(absl::StrCat("no reply to Control seq ", request.seq(),
                                                    " within ", absl::FormatDuration(timeout)));
  }
  // The stream is over: its status says why. The status normally follows
  // the failed operation at once, but the operation may have failed just
  // before the reply's deadline (a stream opened while the channel was still
  // connecting to a restarting server), so the wait for it is at least
  // kStatusGrace, not only what is left of the reply's deadline. If even then
  // no status comes, the stream is as good as broken: nothing was answered,
  // and a re-sent seq is replayed, not applied twice.
  constexpr absl::Duration kStatusGrace = absl::Seconds(1);
  bool cancelled_here = false;
  absl::Status status = GrpcToAbslStatus(call_->Finish(
      std::max(deadline, absl::Now() + std::min(timeout, kStatusGrace)), &cancelled_here));
  const std::optional<absl::Duration> shed =
      RetryHint(status, call_->context, client_->options_.max_backoff);
  call_.reset();
  if (cancelled_here) {
    *broken = true;
    return absl::UnavailableError(absl::StrCat("the Control stream failed at seq ", request.seq(),
                                               " and the server sent no status within ",
                                               absl::FormatDuration(timeout)));
  }
  if (status.ok()) {
    *broken = true;
    return absl::UnavailableError("the server ended the Control stream without a reply");
  }
  // Shed (overload, the principal's step rate): nothing was applied, and
  // the same seq may be sent again once the server has room. UNKNOWN: the
  // stream ended without a gRPC status, which ship_server never does; a
  // proxy (HAProxy) ends the client's stream so when the replica behind it
  // dies or drains mid-stream. Re-sending the seq is safe (Step is idempotent).
  *broken = IsRetriable(status) || shed.has_value() ||
            status.code() == absl::StatusCode::kUnknown;
  retry_hint_ = shed.value_or(absl::ZeroDuration());
  return status;
}

absl::StatusOr<v1::StepReply> ControlStream::Step(const v1::StepRequest& request) {
  const absl::Duration window = client_->options_.reconnect_window;
  const absl::Time give_up = absl::Now() + window;
  for (int attempt = 0;; ++attempt) {
    bool broken = false;
    retry_hint_ = absl::ZeroDuration();
    absl::StatusOr<v1::StepReply> reply = Attempt(request, &broken);
    if (reply.ok() || !broken) return reply;
    const absl::Duration backoff = std::max(client_->Backoff(attempt), retry_hint_);
    if (absl::Now() + backoff > give_up) {
      return Annotate(reply.status(),
                      absl::StrCat("Control stream not re-established within ",
                                   absl::FormatDuration(window), ", ", attempt + 1, " attempts"));
    }
    absl::SleepFor(backoff);
  }
}

absl::Status ControlStream::Close() {
  if (call_ == nullptr) return absl::OkStatus();
  const absl::Time deadline = absl::Now() + client_->options_.call_timeout;
  call_->stream->WritesDone(/*tag=*/call_.get());
  if (call_->Wait(deadline) == Call::Result::kTimeout) call_->CancelPending();
  absl::Status status = GrpcToAbslStatus(call_->Finish(deadline));
  call_.reset();
  return status;
}

}  // namespace shipctl
