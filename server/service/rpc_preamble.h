// What every ShipControl RPC does around its own logic, written once: the
// deadline admission and authentication it passes first, the session-id
// check, the timing and counting of the call by its final code, the retry
// hint of a refusal, and the mapping to grpc::Status. ServeUnary runs a
// unary method's body on the RpcExecutor; the Control stream's reactor
// (ship_control_service.cc) uses the same pieces for each of its steps.
#ifndef SHIPCTL_SERVER_SERVICE_RPC_PREAMBLE_H_
#define SHIPCTL_SERVER_SERVICE_RPC_PREAMBLE_H_

#include <atomic>
#include <functional>
#include <memory>
#include <type_traits>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/log.h"
#include "control/step_budget.h"
#include <grpcpp/grpcpp.h>

#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/service/quota.h"
#include "server/service/rpc_executor.h"
#include "server/service/session_manager.h"
#include "server/service/tsan.h"

namespace shipctl {

// INVALID_ARGUMENT when `session_id` is empty.
absl::Status RequireSessionId(const std::string& session_id);

// A refusal the client may retry after a back-off carries the server's hint
// in the trailing metadata (quota.h kRetryAfterMetadata); other statuses add
// nothing.
void AddRetryHint(grpc::ServerContextBase* context, const absl::Status& status);

// The budget of a step run for a call: the call's deadline, and stop once the
// call is cancelled (the client went away, its deadline passed, or the drain
// deadline of a shutdown passed: gRPC then cancels every call left), so no
// one computes an answer nobody waits for and a drain is not held by a step.
// `context` must outlive the budget.
control::StepBudget CallBudget(const grpc::ServerContextBase& context);

// Stores `value` in `*out`, or returns its error.
template <typename T>
absl::Status SetOr(absl::StatusOr<T> value, T* out) {
  if (!value.ok()) return value.status();
  *out = *std::move(value);
  return absl::OkStatus();
}

// One of `limit` counted slots (an open stream, a step in flight), held for
// the object's life; not acquired when `limit` (> 0) are taken already.
class Slot {
 public:
  Slot(std::atomic<int>* count, int limit);
  ~Slot() { Release(); }
  Slot(const Slot&) = delete;
  Slot& operator=(const Slot&) = delete;
  bool acquired() const { return count_ != nullptr; }

 private:
  void Release();
  std::atomic<int>* count_;
};

// Times one RPC from its construction, counts it by its final code, and
// writes its access-log record (common/log.h) when an access log is on:
// method, session, principal, peer, code, latency, and for a stream its
// steps; an error's message too (messages never quote a token).
class RpcScope {
 public:
  // `context` (may be null) gives the peer; it must outlive Done.
  RpcScope(Metrics* metrics, RpcMethod method, const grpc::ServerContextBase* context = nullptr)
      : metrics_(metrics), method_(method), context_(context), start_(absl::Now()) {}
  // What the access record says of the call, once known (the session of a
  // stream is that of its last step).
  // (A session id is cut at kMaxLoggedIdBytes: the record is written before
  // the id is checked, and a client's id must not make a huge log line.)
  static constexpr size_t kMaxLoggedIdBytes = 256;
  void set_session(const std::string& session_id) {
    if (log_access_) session_ = session_id.substr(0, kMaxLoggedIdBytes);
  }
  void set_principal(const std::string& principal) {
    if (log_access_) principal_ = principal;
  }
  void count_step() { ++steps_; }
  // Records the call once, and returns its status for the wire.
  grpc::Status Done(const absl::Status& status);

 private:
  Metrics* const metrics_;
  const RpcMethod method_;
  const grpc::ServerContextBase* const context_;
  const absl::Time start_;
  const bool log_access_ = AccessLogEnabled();
  std::string session_;
  std::string principal_;
  int64_t steps_ = 0;
};

// The checks every ShipControl call passes before any work, and who it is
// for. Configure before serving; const (thread-safe) afterwards.
class RpcGate {
 public:
  explicit RpcGate(Metrics* metrics) : metrics_(metrics) {}

  // Null (the default): every call is the anonymous principal "".
  void set_authenticator(std::shared_ptr<const Authenticator> authenticator) {
    authenticator_ = std::move(authenticator);
  }
  void set_clock(std::function<absl::Time()> clock) { clock_ = std::move(clock); }

  Metrics* metrics() const { return metrics_; }
  absl::Time Now() const { return clock_(); }

  // DEADLINE_EXCEEDED (counted as shed for `method`) when the call's
  // deadline has passed by now: a request can reach its handler after its
  // deadline (it waited for a thread or a busy server), and working on it
  // would only add load for an answer nobody waits for.
  absl::Status CheckDeadline(const grpc::ServerContextBase& context, RpcMethod method) const;
  // The caller, or UNAUTHENTICATED.
  absl::StatusOr<Caller> Authenticate(const grpc::ServerContextBase& context) const;
  // CheckDeadline, then Authenticate: the first thing every RPC does.
  absl::StatusOr<Caller> Admit(const grpc::ServerContextBase& context, RpcMethod method) const;
  // The principal's quota (quota.h); none without an authenticator.
  PrincipalQuota QuotaFor(const std::string& principal) const;

 private:
  Metrics* const metrics_;
  std::shared_ptr<const Authenticator> authenticator_;
  std::function<absl::Time()> clock_ = [] { return absl::Now(); };
};

// gRPC orders one call's reactions inside Debian's uninstrumented libgrpc,
// where ThreadSanitizer cannot see it. A reaction calls AfterHandOff first and
// HandOff just before and again just after it starts the next operation
// (StartRead, StartWrite, Finish), after which it touches no member: that
// tells TSan about the order, with the reactor as the synchronisation object
// (the second HandOff covers what gRPC's header code did in the Start call;
// the operation completes a network round trip later). No-ops in other
// builds.
inline void AfterHandOff([[maybe_unused]] const void* reactor) {
#if SHIPCTL_TSAN
  __tsan_acquire(const_cast<void*>(reactor));
#endif
}
inline void HandOff([[maybe_unused]] const void* reactor) {
#if SHIPCTL_TSAN
  __tsan_release(const_cast<void*>(reactor));
#endif
}

// One unary call, from its handler to OnDone. Finish is called once, by
// Done, from whichever thread ran the call's work; gRPC frees the request and
// response after OnDone. Done and OnDone each drop one of two references and
// the last one deletes the reactor: OnDone may run on another thread as soon
// as Finish is called, and Done still hands off after Finish (a HandOff on a
// deleted reactor is a use after free inside TSan's runtime).
class UnaryReactor final : public grpc::ServerUnaryReactor {
 public:
  UnaryReactor(grpc::CallbackServerContext* context, Metrics* metrics, RpcMethod method)
      : context_(context), rpc_(metrics, method, context) {}
  RpcScope& rpc() { return rpc_; }
  // The retry hint of `status`, its metrics, then Finish. Touches nothing of
  // the call afterwards.
  void Done(const absl::Status& status);
  void OnDone() override {
    AfterHandOff(this);
    Release();
  }

 private:
  void Release() {
    if (refs_.fetch_sub(1, std::memory_order_acq_rel) == 1) delete this;
  }
  grpc::CallbackServerContext* const context_;
  RpcScope rpc_;
  std::atomic<int> refs_{2};  // Done's and OnDone's
};

// RESOURCE_EXHAUSTED without a retry hint: every one of the executor's
// threads is busy.
absl::Status ExecutorBusy(const RpcExecutor& executor);

// A unary method's handler: admission (RpcGate::Admit), then the session-id
// check when `session_id` is not null, on the gRPC thread; then
// `body(const Caller&) -> absl::Status`, which fills the response, on
// `executor` (refused at once when its threads are busy); then Done. The
// body may use the request, the response and `context` (the call is not
// finished while it runs). A body may take the call's RpcScope as a second
// argument, to name the session for the access log (a Step's, a created one).
template <typename Body>
grpc::ServerUnaryReactor* ServeUnary(const RpcGate& gate, RpcExecutor& executor,
                                     grpc::CallbackServerContext* context, RpcMethod method,
                                     const std::string* session_id, Body body) {
  auto* reactor = new UnaryReactor(context, gate.metrics(), method);
  if (session_id != nullptr) reactor->rpc().set_session(*session_id);
  absl::StatusOr<Caller> caller = gate.Admit(*context, method);
  if (!caller.ok()) {
    reactor->Done(caller.status());
    return reactor;
  }
  reactor->rpc().set_principal(caller->principal);
  if (session_id != nullptr) {
    if (absl::Status s = RequireSessionId(*session_id); !s.ok()) {
      reactor->Done(s);
      return reactor;
    }
  }
  const bool started =
      executor.Start([reactor, caller = *std::move(caller), body = std::move(body)]() mutable {
        absl::Status status;
        if constexpr (std::is_invocable_v<Body&, const Caller&, RpcScope&>) {
          status = body(static_cast<const Caller&>(caller), reactor->rpc());
        } else {
          status = body(static_cast<const Caller&>(caller));
        }
        // The client may send its next call as soon as it has this reply.
        RpcExecutor::ReleaseCurrentTask();
        reactor->Done(status);
      });
  if (!started) reactor->Done(ExecutorBusy(executor));
  return reactor;
}

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_RPC_PREAMBLE_H_
