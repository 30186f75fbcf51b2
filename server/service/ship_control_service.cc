#include "server/service/ship_control_service.h"

#include <atomic>
#include <chrono>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

#include "control/step_budget.h"
#include "server/service/status_mapping.h"

#include "server/service/tsan.h"

namespace shipctl {
namespace {

absl::Status RequireSessionId(const std::string& session_id) {
  if (session_id.empty()) return absl::InvalidArgumentError("session_id is required");
  return absl::OkStatus();
}

// A refusal the client may retry after a back-off carries the server's hint
// in the trailing metadata (quota.h kRetryAfterMetadata).
void AddRetryHint(grpc::ServerContextBase* context, const absl::Status& status) {
  if (std::optional<absl::Duration> after = RetryAfter(status)) {
    context->AddTrailingMetadata(kRetryAfterMetadata,
                                 absl::StrCat(absl::ToInt64Milliseconds(*after)));
  }
}

// The budget of a step run for a call: the call's deadline, and stop once the
// call is cancelled (the client went away, its deadline passed, or the drain
// deadline of a shutdown passed: gRPC then cancels every call left), so no
// one computes an answer nobody waits for and a drain is not held by a step.
control::StepBudget CallBudget(const grpc::ServerContextBase& context) {
  using Steady = control::StepBudget::Clock;
  const auto deadline = context.deadline();
  Steady::time_point steady_deadline = Steady::time_point::max();
  if (deadline != std::chrono::system_clock::time_point::max()) {
    const auto left = deadline - std::chrono::system_clock::now();
    // A deadline decades away is as good as none (and would overflow).
    if (left < std::chrono::hours(24 * 365)) {
      steady_deadline = Steady::now() + std::chrono::duration_cast<Steady::duration>(left);
    }
  }
  return control::StepBudget(steady_deadline, [&context] { return context.IsCancelled(); });
}

grpc::Status ShuttingDown() {
  return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down");
}

// One of `limit` counted slots (an open stream, a step in flight), held for
// the object's life; not acquired when `limit` (> 0) are taken already.
class Slot {
 public:
  Slot(std::atomic<int>* count, int limit) : count_(count) {
    const int taken = count_->fetch_add(1, std::memory_order_acq_rel) + 1;
    if (limit > 0 && taken > limit) Release();
  }
  ~Slot() { Release(); }
  Slot(const Slot&) = delete;
  Slot& operator=(const Slot&) = delete;
  bool acquired() const { return count_ != nullptr; }

 private:
  void Release() {
    if (count_ != nullptr) count_->fetch_sub(1, std::memory_order_acq_rel);
    count_ = nullptr;
  }
  std::atomic<int>* count_;
};

// Times one unary RPC and counts it by its final code.
class RpcScope {
 public:
  RpcScope(Metrics* metrics, RpcMethod method)
      : metrics_(metrics), method_(method), start_(absl::Now()) {}
  grpc::Status Done(const absl::Status& status) { return Done(ToGrpcStatus(status)); }
  grpc::Status Done(grpc::Status status) {
    if (metrics_ != nullptr)
      metrics_->RecordRpc(method_, status.error_code(), absl::Now() - start_);
    return status;
  }

 private:
  Metrics* const metrics_;
  const RpcMethod method_;
  const absl::Time start_;
};

// gRPC orders one stream's reactions inside Debian's uninstrumented libgrpc,
// where ThreadSanitizer cannot see it. A reaction calls AfterHandOff first and
// HandOff just before and again just after it starts the next operation
// (StartRead, StartWrite, Finish), after which it touches no member: that
// tells TSan about the order, with the stream as the synchronisation object
// (the second HandOff covers what gRPC's header code did in the Start call;
// the operation completes a network round trip later). No-ops in other
// builds.
inline void AfterHandOff([[maybe_unused]] const void* stream) {
#if SHIPCTL_TSAN
  __tsan_acquire(const_cast<void*>(stream));
#endif
}
inline void HandOff([[maybe_unused]] const void* stream) {
#if SHIPCTL_TSAN
  __tsan_release(const_cast<void*>(stream));
#endif
}

}  // namespace

ShipControlService::ShipControlService(SessionManager* sessions, Metrics* metrics)
    : sessions_(sessions), metrics_(metrics) {}

void ShipControlService::BeginShutdown() { shutting_down_.store(true, std::memory_order_release); }

grpc::Status ShipControlService::Admit(const grpc::ServerContextBase& context,
                                       RpcMethod method) const {
  // gRPC cancels an expired call, but a request can still reach its handler
  // after its deadline (it waited for a thread or a busy server): working on
  // it would only add load for an answer nobody waits for.
  const auto deadline = context.deadline();
  if (deadline == std::chrono::system_clock::time_point::max() ||
      absl::FromChrono(deadline) > limits_.clock()) {
    return grpc::Status::OK;
  }
  if (metrics_ != nullptr) metrics_->RecordShed(method, ShedReason::kDeadlineExpired);
  return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                      "deadline passed before the request was handled; not processed");
}

PrincipalQuota ShipControlService::QuotaFor(const std::string& principal) const {
  return authenticator_ != nullptr ? authenticator_->QuotaFor(principal) : PrincipalQuota();
}

absl::StatusOr<Caller> ShipControlService::Authenticate(
    const grpc::ServerContextBase& context) const {
  if (authenticator_ == nullptr) return Caller();
  return authenticator_->Authenticate(context);
}

grpc::Status ShipControlService::CreateSession(grpc::ServerContext* context,
                                               const v1::CreateSessionRequest* request,
                                               v1::CreateSessionResponse* response) {
  RpcScope rpc(metrics_, RpcMethod::kCreateSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kCreateSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  absl::StatusOr<v1::CreateSessionResponse> created =
      sessions_->Create(*request, caller->principal, QuotaFor(caller->principal).max_sessions);
  if (!created.ok()) {
    if (metrics_ != nullptr && IsQuotaExceeded(created.status())) {
      metrics_->RecordShed(RpcMethod::kCreateSession, ShedReason::kPrincipalSessions);
    }
    return rpc.Done(created.status());
  }
  *response = *std::move(created);
  return rpc.Done(absl::OkStatus());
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
    reply = WithRetryAfter(absl::ResourceExhaustedError(absl::StrCat(
                               "server overloaded: ", limits_.max_inflight_steps,
                               " steps in flight; retry later")),
                           absl::ZeroDuration());
  } else if (const double rate = QuotaFor(caller.principal).max_steps_per_s;
             !step_rate_.TryAcquire(caller.principal, rate, limits_.clock(), &rate_wait)) {
    // This principal only: others' steps go on.
    if (metrics_ != nullptr) {
      metrics_->RecordShed(
          transport == StepTransport::kUnary ? RpcMethod::kStep : RpcMethod::kControl,
          ShedReason::kPrincipalStepRate);
    }
    reply = WithRetryAfter(QuotaExceededError(absl::StrCat("principal \"", caller.principal,
                                                           "\" is over its quota of ", rate,
                                                           " steps/s; retry later")),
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

grpc::Status ShipControlService::Step(grpc::ServerContext* context, const v1::StepRequest* request,
                                      v1::StepReply* response) {
  RpcScope rpc(metrics_, RpcMethod::kStep);
  if (grpc::Status s = Admit(*context, RpcMethod::kStep); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  const control::StepBudget budget = CallBudget(*context);
  const control::ScopedStepBudget scoped(&budget);
  absl::StatusOr<v1::StepReply> reply = RunStep(*request, StepTransport::kUnary, *caller);
  if (!reply.ok()) {
    AddRetryHint(context, reply.status());
    return rpc.Done(reply.status());
  }
  *response = *std::move(reply);
  return rpc.Done(absl::OkStatus());
}

// One Control stream, from the call's start to OnDone, which deletes it.
// At most one operation is outstanding at a time (a read, or the write of its
// reply; the next read starts when the write is done), so gRPC runs these
// reactions one after another, though not always on the same thread, and the
// members need no lock. OnCancel is not overridden: a cancellation completes
// the outstanding read or write with ok = false, and the stream finishes
// there.
class ShipControlService::ControlReactor final
    : public grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply> {
 public:
  ControlReactor(ShipControlService* service, grpc::CallbackServerContext* context)
      : service_(service), context_(context), rpc_(service->metrics_, RpcMethod::kControl) {
    if (grpc::Status s = service_->Admit(*context_, RpcMethod::kControl); !s.ok()) {
      End(std::move(s));
      return;
    }
    // Once per stream: every step on it acts for this caller.
    absl::StatusOr<Caller> caller = service_->Authenticate(*context_);
    if (!caller.ok()) {
      End(ToGrpcStatus(caller.status()));
      return;
    }
    caller_ = *std::move(caller);
    stream_slot_.emplace(&service_->open_streams_, service_->limits_.max_streams);
    if (!stream_slot_->acquired()) {
      if (Metrics* metrics = service_->metrics_) {
        metrics->RecordShed(RpcMethod::kControl, ShedReason::kMaxStreams);
      }
      context_->AddTrailingMetadata(kRetryAfterMetadata, "0");
      End(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                       absl::StrCat("server overloaded: ", service_->limits_.max_streams,
                                    " Control streams open")));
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
      End(context_->IsCancelled() ? Cancelled() : grpc::Status::OK);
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
    if (grpc::Status s = service_->Admit(*context_, RpcMethod::kControl); !s.ok()) {
      End(std::move(s));
      return;
    }
    const control::StepBudget budget = CallBudget(*context_);
    const control::ScopedStepBudget scoped(&budget);
    absl::StatusOr<v1::StepReply> reply =
        service_->RunStep(request_, StepTransport::kStream, caller_);
    if (!reply.ok()) {
      AddRetryHint(context_, reply.status());
      End(ToGrpcStatus(reply.status()));
      return;
    }
    reply_ = *std::move(reply);
    HandOff(this);
    StartWrite(&reply_);
    HandOff(this);
  }

  void OnWriteDone(bool ok) override {
    AfterHandOff(this);
    if (!ok) {
      End(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
      return;
    }
    ReadNextOrEnd();
  }

  void OnDone() override {
    AfterHandOff(this);
    delete this;
  }

 private:
  static grpc::Status Cancelled() { return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled"); }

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
  void End(grpc::Status status) {
    stream_slot_.reset();
    if (counted_open_ && service_->metrics_ != nullptr) service_->metrics_->StreamClosed();
    grpc::Status recorded = rpc_.Done(std::move(status));
    HandOff(this);
    Finish(std::move(recorded));
  }

  ShipControlService* const service_;
  grpc::CallbackServerContext* const context_;
  RpcScope rpc_;  // times the stream, counts it by its final code
  Caller caller_;
  std::optional<Slot> stream_slot_;  // held until End
  bool counted_open_ = false;
  v1::StepRequest request_;
  v1::StepReply reply_;
};

grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply>* ShipControlService::Control(
    grpc::CallbackServerContext* context) {
  return new ControlReactor(this, context);
}

grpc::Status ShipControlService::GetSession(grpc::ServerContext* context,
                                            const v1::GetSessionRequest* request,
                                            v1::SessionInfo* response) {
  RpcScope rpc(metrics_, RpcMethod::kGetSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kGetSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  if (absl::Status s = RequireSessionId(request->session_id()); !s.ok()) return rpc.Done(s);
  absl::StatusOr<v1::SessionInfo> info = sessions_->Get(request->session_id(), &*caller);
  if (!info.ok()) return rpc.Done(info.status());
  *response = *std::move(info);
  return rpc.Done(absl::OkStatus());
}

grpc::Status ShipControlService::ListSessions(grpc::ServerContext* context,
                                              const v1::ListSessionsRequest* request,
                                              v1::ListSessionsResponse* response) {
  RpcScope rpc(metrics_, RpcMethod::kListSessions);
  if (grpc::Status s = Admit(*context, RpcMethod::kListSessions); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  absl::StatusOr<v1::ListSessionsResponse> page = sessions_->ListPage(*request, &*caller);
  if (!page.ok()) return rpc.Done(page.status());
  *response = *std::move(page);
  return rpc.Done(absl::OkStatus());
}

grpc::Status ShipControlService::UpdateSession(grpc::ServerContext* context,
                                               const v1::UpdateSessionRequest* request,
                                               v1::SessionInfo* response) {
  RpcScope rpc(metrics_, RpcMethod::kUpdateSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kUpdateSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  if (absl::Status s = RequireSessionId(request->session_id()); !s.ok()) return rpc.Done(s);
  absl::StatusOr<v1::SessionInfo> info = sessions_->Update(*request, &*caller);
  if (!info.ok()) return rpc.Done(info.status());
  *response = *std::move(info);
  return rpc.Done(absl::OkStatus());
}

grpc::Status ShipControlService::CloseSession(grpc::ServerContext* context,
                                              const v1::CloseSessionRequest* request,
                                              v1::CloseSessionResponse* response) {
  RpcScope rpc(metrics_, RpcMethod::kCloseSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kCloseSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  if (absl::Status s = RequireSessionId(request->session_id()); !s.ok()) return rpc.Done(s);
  return rpc.Done(sessions_->Close(request->session_id(), &*caller));
}

grpc::Status ShipControlService::ExportSession(grpc::ServerContext* context,
                                               const v1::ExportSessionRequest* request,
                                               v1::ExportSessionResponse* response) {
  RpcScope rpc(metrics_, RpcMethod::kExportSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kExportSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  if (absl::Status s = RequireSessionId(request->session_id()); !s.ok()) return rpc.Done(s);
  absl::StatusOr<v1::SessionSnapshot> snapshot =
      sessions_->Export(request->session_id(), request->close_after_export(), &*caller);
  if (!snapshot.ok()) return rpc.Done(snapshot.status());
  *response->mutable_snapshot() = *std::move(snapshot);
  return rpc.Done(absl::OkStatus());
}

grpc::Status ShipControlService::ImportSession(grpc::ServerContext* context,
                                               const v1::ImportSessionRequest* request,
                                               v1::ImportSessionResponse* response) {
  RpcScope rpc(metrics_, RpcMethod::kImportSession);
  if (grpc::Status s = Admit(*context, RpcMethod::kImportSession); !s.ok()) return rpc.Done(s);
  absl::StatusOr<Caller> caller = Authenticate(*context);
  if (!caller.ok()) return rpc.Done(caller.status());
  if (!request->has_snapshot()) {
    return rpc.Done(absl::InvalidArgumentError("snapshot is required"));
  }
  // The quota of the owner, who may not be the (admin) caller.
  absl::StatusOr<v1::SessionInfo> info = sessions_->Import(
      request->snapshot(), &*caller, QuotaFor(request->snapshot().owner()).max_sessions);
  if (!info.ok()) {
    if (metrics_ != nullptr && IsQuotaExceeded(info.status())) {
      metrics_->RecordShed(RpcMethod::kImportSession, ShedReason::kPrincipalSessions);
    }
    return rpc.Done(info.status());
  }
  *response->mutable_session() = *std::move(info);
  return rpc.Done(absl::OkStatus());
}

}  // namespace shipctl
