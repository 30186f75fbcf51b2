#include "server/service/rpc_preamble.h"

#include <chrono>
#include <optional>

#include "absl/strings/str_cat.h"

#include "server/service/status_mapping.h"

namespace shipctl {

absl::Status RequireSessionId(const std::string& session_id) {
  if (session_id.empty()) return absl::InvalidArgumentError("session_id is required");
  return absl::OkStatus();
}

void AddRetryHint(grpc::ServerContextBase* context, const absl::Status& status) {
  if (std::optional<absl::Duration> after = RetryAfter(status)) {
    context->AddTrailingMetadata(kRetryAfterMetadata,
                                 absl::StrCat(absl::ToInt64Milliseconds(*after)));
  }
}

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

Slot::Slot(std::atomic<int>* count, int limit) : count_(count) {
  const int taken = count_->fetch_add(1, std::memory_order_acq_rel) + 1;
  if (limit > 0 && taken > limit) Release();
}

void Slot::Release() {
  if (count_ != nullptr) count_->fetch_sub(1, std::memory_order_acq_rel);
  count_ = nullptr;
}

grpc::Status RpcScope::Done(const absl::Status& status) {
  grpc::Status wire = ToGrpcStatus(status);
  const absl::Duration latency = absl::Now() - start_;
  if (metrics_ != nullptr) metrics_->RecordRpc(method_, wire.error_code(), latency);
  if (log_access_) {
    const std::string peer = context_ != nullptr ? context_->peer() : std::string();
    const absl::string_view code = StatusCodeName(wire.error_code());
    const double latency_ms = absl::ToDoubleMilliseconds(latency);
    const absl::string_view method = RpcMethodName(method_);
    if (method_ == RpcMethod::kControl) {
      LogAccess({{"method", method}, {"session", session_}, {"principal", principal_},
                 {"peer", peer}, {"code", code}, {"latency_ms", latency_ms},
                 {"steps", steps_}, {"error", wire.error_message()}});
    } else {
      LogAccess({{"method", method}, {"session", session_}, {"principal", principal_},
                 {"peer", peer}, {"code", code}, {"latency_ms", latency_ms},
                 {"error", wire.error_message()}});
    }
  }
  return wire;
}

absl::Status RpcGate::CheckDeadline(const grpc::ServerContextBase& context,
                                    RpcMethod method) const {
  const auto deadline = context.deadline();
  if (deadline == std::chrono::system_clock::time_point::max() ||
      absl::FromChrono(deadline) > clock_()) {
    return absl::OkStatus();
  }
  if (metrics_ != nullptr) metrics_->RecordShed(method, ShedReason::kDeadlineExpired);
  return absl::DeadlineExceededError(
      "deadline passed before the request was handled; not processed");
}

absl::StatusOr<Caller> RpcGate::Authenticate(const grpc::ServerContextBase& context) const {
  if (authenticator_ == nullptr) return Caller();
  return authenticator_->Authenticate(context);
}

absl::StatusOr<Caller> RpcGate::Admit(const grpc::ServerContextBase& context,
                                      RpcMethod method) const {
  if (absl::Status s = CheckDeadline(context, method); !s.ok()) return s;
  return Authenticate(context);
}

PrincipalQuota RpcGate::QuotaFor(const std::string& principal) const {
  return authenticator_ != nullptr ? authenticator_->QuotaFor(principal) : PrincipalQuota();
}

void UnaryReactor::Done(const absl::Status& status) {
  AddRetryHint(context_, status);
  grpc::Status wire = rpc_.Done(status);
  HandOff(this);
  Finish(std::move(wire));
  HandOff(this);
  Release();
}

absl::Status ExecutorBusy(const RpcExecutor& executor) {
  // No retry hint, as when gRPC's own thread pool refused a call: the
  // client library hands the refusal back instead of retrying it.
  return absl::ResourceExhaustedError(
      absl::StrCat("server overloaded: all ", executor.threads(), " RPC threads busy"));
}

}  // namespace shipctl
