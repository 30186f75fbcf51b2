// The shipctl.v1.ShipControl gRPC service over a SessionManager, every
// method on gRPC's callback API.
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
#include "server/service/rpc_executor.h"
#include "server/service/rpc_preamble.h"
#include "server/service/session_manager.h"
#include "shipctl/v1/control_service.grpc.pb.h"

namespace shipctl {

// Load shedding: work beyond these bounds is refused at once with
// RESOURCE_EXHAUSTED instead of queueing (a client should back off and
// retry), and a request whose deadline has passed by the time its handler
// runs is dropped unprocessed with DEADLINE_EXCEEDED. Each refusal is
// counted in shipctl_rpcs_total by its code, and all but the threads' one in
// shipctl_requests_shed_total.
struct OverloadLimits {
  // The threads that do the work of every RPC (RpcExecutor): at most this
  // many unary calls and stream steps run at once. A unary call that finds
  // all of them busy is refused; a stream's next step waits for one (a
  // stream has one step at a time, and max_streams bounds the streams).
  // 0: no cap; each unary call's work gets a worker of its own (added as
  // needed, as gRPC's sync server did) and a stream's step runs on the gRPC
  // callback thread that received its message.
  int threads = 0;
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
// Every method is on gRPC's callback API: no call holds a thread while it
// waits for the network (a stream between its messages). What every call
// does first (deadline admission, authentication, the session-id check) runs
// on the gRPC thread that received it, and is cheap; the call's own work (a
// step: microseconds to seconds for the GA) goes to the RpcExecutor of
// OverloadLimits::threads, unary and stream alike (rpc_preamble.h).
class ShipControlService final : public v1::ShipControl::CallbackService {
 public:
  // `sessions` must outlive the service; `metrics` may be null.
  ShipControlService(SessionManager* sessions, Metrics* metrics);
  ~ShipControlService() override;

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
    gate_.set_authenticator(std::move(authenticator));
  }
  // Set before serving (it starts the threads); the default sheds nothing
  // but expired requests and caps no threads.
  void set_overload_limits(OverloadLimits limits);

  grpc::ServerUnaryReactor* CreateSession(grpc::CallbackServerContext* context,
                                          const v1::CreateSessionRequest* request,
                                          v1::CreateSessionResponse* response) override;
  grpc::ServerUnaryReactor* Step(grpc::CallbackServerContext* context,
                                 const v1::StepRequest* request, v1::StepReply* response) override;
  grpc::ServerBidiReactor<v1::StepRequest, v1::StepReply>* Control(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* GetSession(grpc::CallbackServerContext* context,
                                       const v1::GetSessionRequest* request,
                                       v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* context,
                                         const v1::ListSessionsRequest* request,
                                         v1::ListSessionsResponse* response) override;
  grpc::ServerUnaryReactor* UpdateSession(grpc::CallbackServerContext* context,
                                          const v1::UpdateSessionRequest* request,
                                          v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* CloseSession(grpc::CallbackServerContext* context,
                                         const v1::CloseSessionRequest* request,
                                         v1::CloseSessionResponse* response) override;
  grpc::ServerUnaryReactor* ExportSession(grpc::CallbackServerContext* context,
                                          const v1::ExportSessionRequest* request,
                                          v1::ExportSessionResponse* response) override;
  grpc::ServerUnaryReactor* ImportSession(grpc::CallbackServerContext* context,
                                          const v1::ImportSessionRequest* request,
                                          v1::ImportSessionResponse* response) override;

 private:
  class ControlReactor;  // one Control stream (ship_control_service.cc)

  // ServeUnary (rpc_preamble.h) with this service's gate and executor.
  template <typename Body>
  grpc::ServerUnaryReactor* Serve(grpc::CallbackServerContext* context, RpcMethod method,
                                  const std::string* session_id, Body body) {
    return ServeUnary(gate_, *executor_, context, method, session_id, std::move(body));
  }

  // One control cycle, validated and counted.
  absl::StatusOr<v1::StepReply> RunStep(const v1::StepRequest& request, StepTransport transport,
                                        const Caller& caller);

  SessionManager* const sessions_;
  Metrics* const metrics_;
  RpcGate gate_;
  OverloadLimits limits_;
  std::unique_ptr<RpcExecutor> executor_;
  std::atomic<int> open_streams_{0};
  std::atomic<int> inflight_steps_{0};
  StepRateLimiter step_rate_;  // PrincipalQuota::max_steps_per_s, on limits_.clock
  std::atomic<bool> shutting_down_{false};
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SHIP_CONTROL_SERVICE_H_
