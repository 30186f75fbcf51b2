// The shipctl.v1.ShipControl gRPC service over a SessionManager: the unary
// RPCs on gRPC's sync API, the Control stream on its callback API.
#ifndef SHIPCTL_SERVER_SERVICE_SHIP_CONTROL_SERVICE_H_
#define SHIPCTL_SERVER_SERVICE_SHIP_CONTROL_SERVICE_H_

#include <atomic>
#include <functional>
#include <memory>

#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include <grpcpp/grpcpp.h>

#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/service/quota.h"
#include "server/service/session_manager.h"
#include "shipctl/v1/control_service.grpc.pb.h"

namespace shipctl {

// Load shedding: work beyond these bounds is refused at once with
// RESOURCE_EXHAUSTED instead of queueing (a client should back off and
// retry), and a request whose deadline has passed by the time its handler
// runs is dropped unprocessed with DEADLINE_EXCEEDED. Each refusal is
// counted in shipctl_requests_shed_total. (ShipServerOptions::threads caps
// the unary RPCs handled at once, in gRPC itself; Control streams hold no
// thread, so only max_streams bounds them.)
struct OverloadLimits {
  // Open Control streams; one more is refused when it starts. 0: no cap.
  int max_streams = 0;
  // Steps being computed at once, unary and stream together (a step waiting
  // for its session's lock counts). 0: no cap. A refused stream step ends
  // its stream, as any rejected step does; the session is unchanged.
  int max_inflight_steps = 0;
  // Compared with call deadlines, and the clock of the principals' step
  // rates (injectable for tests).
  std::function<absl::Time()> clock = [] { return absl::Now(); };
  // Test hook: runs in every step's in-flight slot, before the step.
  std::function<void()> before_step;
};

// Each RPC checks the request's shape (a session id where one is needed),
// delegates to the SessionManager and maps its absl::Status code for code
// (ToGrpcStatus). Control streams carry any number of steps, on any sessions;
// the first rejected step ends the stream with its status and leaves the
// session as it was.
//
// Control is a callback (reactor) method: a stream holds no thread while it
// waits for its next message, and each step runs on the gRPC thread that
// received it (gRPC runs two or more such threads). With the sync API every
// open stream held a thread blocked in Read (about 800 threads at 1,000
// streams) and each message was handed to it from a poller thread;
// docs/performance.md has the before/after figures. A step is CPU work of
// microseconds to milliseconds (the GA, long horizons) and does no I/O; while
// it runs, other streams' messages wait for the other callback threads.
class ShipControlService final
    : public v1::ShipControl::WithCallbackMethod_Control<v1::ShipControl::Service> {
 public:
  // `sessions` must outlive the service; `metrics` may be null.
  ShipControlService(SessionManager* sessions, Metrics* metrics);

  // Graceful shutdown, first half: from now on new Control streams are
  // refused and open ones end with UNAVAILABLE "server shutting down" at
  // their next message instead of processing it. Unary calls still run (they
  // are short and drained by grpc::Server::Shutdown).
  void BeginShutdown();
  bool shutting_down() const { return shutting_down_.load(std::memory_order_acquire); }

  // Who may call, and as whom (see auth.h). Set before serving; null (the
  // default): every call is the anonymous principal "", who sees every
  // session. Every ShipControl RPC authenticates first (UNAUTHENTICATED
  // otherwise) and acts for the resulting Caller: sessions are owned by
  // their creator, others get NOT_FOUND (SessionManager::Caller).
  void set_authenticator(std::shared_ptr<const Authenticator> authenticator) {
    authenticator_ = std::move(authenticator);
  }
  // Set before serving; the default sheds nothing but expired requests.
  void set_overload_limits(OverloadLimits limits) { limits_ = std::move(limits); }

  grpc::Status CreateSession(grpc::ServerContext* context, const v1::CreateSessionRequest* request,
                             v1::CreateSessionResponse* response) override;
  grpc::Status Step(grpc::ServerContext* context, const v1::StepRequest* request,
                    v1::StepReply* response) override;
  grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply>* Control(
      grpc::CallbackServerContext* context) override;
  grpc::Status GetSession(grpc::ServerContext* context, const v1::GetSessionRequest* request,
                          v1::SessionInfo* response) override;
  grpc::Status ListSessions(grpc::ServerContext* context, const v1::ListSessionsRequest* request,
                            v1::ListSessionsResponse* response) override;
  grpc::Status UpdateSession(grpc::ServerContext* context, const v1::UpdateSessionRequest* request,
                             v1::SessionInfo* response) override;
  grpc::Status CloseSession(grpc::ServerContext* context, const v1::CloseSessionRequest* request,
                            v1::CloseSessionResponse* response) override;
  grpc::Status ExportSession(grpc::ServerContext* context, const v1::ExportSessionRequest* request,
                             v1::ExportSessionResponse* response) override;
  grpc::Status ImportSession(grpc::ServerContext* context, const v1::ImportSessionRequest* request,
                             v1::ImportSessionResponse* response) override;

 private:
  class ControlReactor;  // one Control stream (ship_control_service.cc)

  // The caller of an RPC, or UNAUTHENTICATED. Call first in every RPC.
  absl::StatusOr<Caller> Authenticate(const grpc::ServerContextBase& context) const;
  // DEADLINE_EXCEEDED (counted) when the call's deadline has already passed.
  grpc::Status Admit(const grpc::ServerContextBase& context, RpcMethod method) const;

  // One control cycle, validated and counted.
  absl::StatusOr<v1::StepReply> RunStep(const v1::StepRequest& request, StepTransport transport,
                                        const Caller& caller);
  // The principal's quota (quota.h); none without an authenticator.
  PrincipalQuota QuotaFor(const std::string& principal) const;

  SessionManager* const sessions_;
  Metrics* const metrics_;
  std::shared_ptr<const Authenticator> authenticator_;
  OverloadLimits limits_;
  std::atomic<int> open_streams_{0};
  std::atomic<int> inflight_steps_{0};
  StepRateLimiter step_rate_;  // PrincipalQuota::max_steps_per_s, on limits_.clock
  std::atomic<bool> shutting_down_{false};
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SHIP_CONTROL_SERVICE_H_
