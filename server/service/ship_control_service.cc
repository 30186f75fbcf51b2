#include "server/service/ship_control_service.h"

#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "control/step_budget.h"

#include "server/service/status_mapping.h"

namespace shipctl {
namespace {

absl::Status ShuttingDown() { return absl::UnavailableError("server shutting down"); }

}  // namespace

ShipControlService::ShipControlService(SessionManager* sessions, Metrics* metrics)
    : sessions_(sessions),
      metrics_(metrics),
      gate_(metrics),
      executor_(std::make_unique<RpcExecutor>(0)) {}

// The workers are joined here, after the server has finished every call.
ShipControlService::~ShipControlService() = default;

void ShipControlService::set_overload_limits(OverloadLimits limits) {
  limits_ = std::move(limits);
  gate_.set_clock(limits_.clock);
  executor_ = std::make_unique<RpcExecutor>(limits_.threads);
}

void ShipControlService::BeginShutdown() { shutting_down_.store(true, std::memory_order_release); }

grpc::ServerUnaryReactor* ShipControlService::CreateSession(grpc::CallbackServerContext* context,
                                                            const v1::CreateSessionRequest* request,
                                                            v1::CreateSessionResponse* response) {
  return Serve(context, RpcMethod::kCreateSession, nullptr,
               [this, request, response](const Caller& caller, RpcScope& rpc) {
                 absl::StatusOr<v1::CreateSessionResponse> created = sessions_->Create(
                     *request, caller.principal, gate_.QuotaFor(caller.principal).max_sessions);
                 if (metrics_ != nullptr && IsQuotaExceeded(created.status())) {
                   metrics_->RecordShed(RpcMethod::kCreateSession, ShedReason::kPrincipalSessions);
                 }
                 if (created.ok()) rpc.set_session(created->session_id());
                 return SetOr(std::move(created), response);
               });
}

absl::StatusOr<v1::StepReply> ShipControlService::RunStep(const v1::StepRequest& request,
                                                          StepTransport transport,
                                                          const Caller& caller) {
  const absl::Time start = absl::Now();
  absl::StatusOr<v1::StepReply> reply;
  bool replayed = false;
  absl::Duration rate_wait;
  // Shed rather than queue: a step that cannot start now would only be late.
  Slot inflight(&inflight_steps_, limits_.max_inflight_steps);
  if (!inflight.acquired()) {
    if (metrics_ != nullptr) {
      metrics_->RecordShed(
          transport == StepTransport::kUnary ? RpcMethod::kStep : RpcMethod::kControl,
          ShedReason::kMaxInflightSteps);
    }
    reply = WithRetryAfter(
        absl::ResourceExhaustedError(absl::StrCat("server overloaded: ", limits_.max_inflight_steps,
                                                  " steps in flight; retry later")),
        absl::ZeroDuration());
  } else if (const double rate = gate_.QuotaFor(caller.principal).max_steps_per_s;
             !step_rate_.TryAcquire(caller.principal, rate, limits_.clock(), &rate_wait)) {
    // This principal only: others' steps go on.
    if (metrics_ != nullptr) {
      metrics_->RecordShed(
          transport == StepTransport::kUnary ? RpcMethod::kStep : RpcMethod::kControl,
          ShedReason::kPrincipalStepRate);
    }
    reply = WithRetryAfter(
        QuotaExceededError(absl::StrCat("principal \"", caller.principal,
                                        "\" is over its quota of ", rate, " steps/s; retry later")),
        rate_wait);
  } else if (absl::Status s = RequireSessionId(request.session_id()); !s.ok()) {
    reply = s;
  } else {
    if (limits_.before_step) limits_.before_step();
    reply = sessions_->Step(request, &replayed, &caller);
  }
  if (metrics_ != nullptr) {
    metrics_->RecordStep(transport, ToGrpcStatus(reply.status()).error_code(), absl::Now() - start);
    if (reply.ok() && !replayed) metrics_->RecordStepReply(*reply);
  }
  return reply;
}

grpc::ServerUnaryReactor* ShipControlService::Step(grpc::CallbackServerContext* context,
                                                   const v1::StepRequest* request,
                                                   v1::StepReply* response) {
  // The session id is checked in RunStep, after the step's shedding.
  return Serve(context, RpcMethod::kStep, nullptr,
               [this, context, request, response](const Caller& caller, RpcScope& rpc) {
                 rpc.set_session(request->session_id());
                 const control::StepBudget budget = CallBudget(*context);
                 const control::ScopedStepBudget scoped(&budget);
                 return SetOr(RunStep(*request, StepTransport::kUnary, caller), response);
               });
}

// One Control stream, from the call's start to OnDone (End and OnDone share
// its deletion: Release).
// At most one operation is outstanding at a time (a read, the step that
// follows it on the executor, or the write of its reply; the next read
// starts when the write is done), so these reactions run one after another,
// though not always on the same thread, and the members need no lock (the
// executor's hand-over orders the step after its read). OnCancel is not
// overridden: a cancellation completes the outstanding read or write with
// ok = false (a step running meanwhile sees it through its budget), and the
// stream finishes there.
class ShipControlService::ControlReactor final
    : public grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply> {
 public:
  ControlReactor(ShipControlService* service, grpc::CallbackServerContext* context)
      : service_(service),
        context_(context),
        rpc_(service->metrics_, RpcMethod::kControl, context) {
    // Once per stream: every step on it acts for this caller.
    absl::StatusOr<Caller> caller = service_->gate_.Admit(*context_, RpcMethod::kControl);
    if (!caller.ok()) {
      End(caller.status());
      return;
    }
    caller_ = *std::move(caller);
    rpc_.set_principal(caller_.principal);
    stream_slot_.emplace(&service_->open_streams_, service_->limits_.max_streams);
    if (!stream_slot_->acquired()) {
      if (Metrics* metrics = service_->metrics_) {
        metrics->RecordShed(RpcMethod::kControl, ShedReason::kMaxStreams);
      }
      End(WithRetryAfter(
          absl::ResourceExhaustedError(absl::StrCat(
              "server overloaded: ", service_->limits_.max_streams, " Control streams open")),
          absl::ZeroDuration()));
      return;
    }
    counted_open_ = true;
    if (service_->metrics_ != nullptr) service_->metrics_->StreamOpened();
    ReadNextOrEnd();
  }

  void OnReadDone(bool ok) override {
    AfterHandOff(this);
    if (!ok) {
      // Half-close by the client ends the stream normally; a cancelled or
      // broken call has no one left to read the status.
      End(context_->IsCancelled() ? Cancelled() : absl::OkStatus());
      return;
    }
    if (context_->IsCancelled()) {
      End(Cancelled());
      return;
    }
    // Checked again after the (possibly long) wait for this message: a
    // message that arrives during shutdown is not processed, so UNAVAILABLE
    // means "not applied" and the client may retry the same seq elsewhere.
    if (service_->shutting_down()) {
      End(ShuttingDown());
      return;
    }
    if (absl::Status s = service_->gate_.CheckDeadline(*context_, RpcMethod::kControl); !s.ok()) {
      End(std::move(s));
      return;
    }
    // Waits for a worker rather than being refused: a stream has at most
    // one step queued, and max_streams bounds the streams.
    service_->executor_->Queue([this] { StepAndReply(); });
  }

  void OnWriteDone(bool ok) override {
    AfterHandOff(this);
    if (!ok) {
      End(absl::CancelledError("client went away"));
      return;
    }
    ReadNextOrEnd();
  }

  void OnDone() override {
    AfterHandOff(this);
    Release();
  }

 private:
  static absl::Status Cancelled() { return absl::CancelledError("cancelled"); }

  // The step of the message just read, then its reply (or the stream's end).
  void StepAndReply() {
    absl::StatusOr<v1::StepReply> reply;
    {
      const control::StepBudget budget = CallBudget(*context_);
      const control::ScopedStepBudget scoped(&budget);
      reply = service_->RunStep(request_, StepTransport::kStream, caller_);
    }
    rpc_.set_session(request_.session_id());
    if (reply.ok()) rpc_.count_step();
    // The client may send its next call as soon as it has this reply.
    RpcExecutor::ReleaseCurrentTask();
    if (!reply.ok()) {
      End(reply.status());
      return;
    }
    reply_ = *std::move(reply);
    HandOff(this);
    StartWrite(&reply_);
    HandOff(this);
  }

  void ReadNextOrEnd() {
    if (service_->shutting_down()) {
      End(ShuttingDown());
      return;
    }
    HandOff(this);
    StartRead(&request_);
    HandOff(this);
  }

  // Called once. The stream's slot and metrics are settled before Finish, so
  // that a client which has its status can count on them (a new stream in
  // the freed slot, the gauges and counters already updated).
  void End(const absl::Status& status) {
    AddRetryHint(context_, status);
    stream_slot_.reset();
    if (counted_open_ && service_->metrics_ != nullptr) service_->metrics_->StreamClosed();
    grpc::Status recorded = rpc_.Done(status);
    HandOff(this);
    Finish(std::move(recorded));
    HandOff(this);
    Release();
  }

  // End and OnDone each drop one reference; the last deletes the reactor
  // (OnDone may run as soon as Finish is called, before End's last HandOff).
  void Release() {
    if (refs_.fetch_sub(1, std::memory_order_acq_rel) == 1) delete this;
  }

  ShipControlService* const service_;
  grpc::CallbackServerContext* const context_;
  RpcScope rpc_;  // times the stream, counts it by its final code
  Caller caller_;
  std::optional<Slot> stream_slot_;  // held until End
  bool counted_open_ = false;
  v1::StepRequest request_;
  v1::StepReply reply_;
  std::atomic<int> refs_{2};  // End's and OnDone's
};

grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply>* ShipControlService::Control(
    grpc::CallbackServerContext* context) {
  return new ControlReactor(this, context);
}

grpc::ServerUnaryReactor* ShipControlService::GetSession(grpc::CallbackServerContext* context,
                                                         const v1::GetSessionRequest* request,
                                                         v1::SessionInfo* response) {
  return Serve(context, RpcMethod::kGetSession, &request->session_id(),
               [this, request, response](const Caller& caller) {
                 return SetOr(sessions_->Get(request->session_id(), &caller), response);
               });
}

grpc::ServerUnaryReactor* ShipControlService::ListSessions(grpc::CallbackServerContext* context,
                                                           const v1::ListSessionsRequest* request,
                                                           v1::ListSessionsResponse* response) {
  return Serve(context, RpcMethod::kListSessions, nullptr,
               [this, request, response](const Caller& caller) {
                 return SetOr(sessions_->ListPage(*request, &caller), response);
               });
}

grpc::ServerUnaryReactor* ShipControlService::UpdateSession(grpc::CallbackServerContext* context,
                                                            const v1::UpdateSessionRequest* request,
                                                            v1::SessionInfo* response) {
  return Serve(context, RpcMethod::kUpdateSession, &request->session_id(),
               [this, request, response](const Caller& caller) {
                 return SetOr(sessions_->Update(*request, &caller), response);
               });
}

grpc::ServerUnaryReactor* ShipControlService::CloseSession(grpc::CallbackServerContext* context,
                                                           const v1::CloseSessionRequest* request,
                                                           v1::CloseSessionResponse* /*response*/) {
  return Serve(context, RpcMethod::kCloseSession, &request->session_id(),
               [this, request](const Caller& caller) {
                 return sessions_->Close(request->session_id(), &caller);
               });
}

grpc::ServerUnaryReactor* ShipControlService::ExportSession(grpc::CallbackServerContext* context,
                                                            const v1::ExportSessionRequest* request,
                                                            v1::ExportSessionResponse* response) {
  return Serve(context, RpcMethod::kExportSession, &request->session_id(),
               [this, request, response](const Caller& caller) {
                 return SetOr(sessions_->Export(request->session_id(),
                                                request->close_after_export(), &caller),
                              response->mutable_snapshot());
               });
}

grpc::ServerUnaryReactor* ShipControlService::ImportSession(grpc::CallbackServerContext* context,
                                                            const v1::ImportSessionRequest* request,
                                                            v1::ImportSessionResponse* response) {
  return Serve(context, RpcMethod::kImportSession, nullptr,
               [this, request, response](const Caller& caller, RpcScope& rpc) -> absl::Status {
                 rpc.set_session(request->snapshot().session_id());
                 if (!request->has_snapshot()) {
                   return absl::InvalidArgumentError("snapshot is required");
                 }
                 // The quota of the owner, who may not be the (admin) caller.
                 absl::StatusOr<v1::SessionInfo> info =
                     sessions_->Import(request->snapshot(), &caller,
                                       gate_.QuotaFor(request->snapshot().owner()).max_sessions);
                 if (metrics_ != nullptr && IsQuotaExceeded(info.status())) {
                   metrics_->RecordShed(RpcMethod::kImportSession, ShedReason::kPrincipalSessions);
                 }
                 return SetOr(std::move(info), response->mutable_session());
               });
}

}  // namespace shipctl
