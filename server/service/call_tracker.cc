#include "server/service/call_tracker.h"

#include <cstring>
#include <utility>

#include <grpcpp/server_context.h>

#include "server/service/tsan.h"

namespace shipctl {
namespace {

constexpr char kHealthWatch[] = "/grpc.health.v1.Health/Watch";

// gRPC creates, runs and destroys an interceptor on whichever threads it
// likes, ordered inside Debian's uninstrumented libgrpc where ThreadSanitizer
// cannot see it: each hand-over is told to TSan with the interceptor as the
// synchronisation object. No-ops in other builds.
inline void Acquire([[maybe_unused]] void* self) {
#if SHIPCTL_TSAN
  __tsan_acquire(self);
#endif
}
inline void Release([[maybe_unused]] void* self) {
#if SHIPCTL_TSAN
  __tsan_release(self);
#endif
}

}  // namespace

class CallTracker::Interceptor final : public grpc::experimental::Interceptor {
 public:
  Interceptor(std::shared_ptr<Counters> counters, grpc::experimental::ServerRpcInfo* info)
      : counters_(std::move(counters)), info_(info) {
    counters_->calls.fetch_add(1, std::memory_order_acq_rel);
    if (info->method() != nullptr && std::strcmp(info->method(), kHealthWatch) == 0) {
      const int before = counters_->watchers.fetch_add(1, std::memory_order_relaxed);
      watch_ = true;
      over_cap_ = before >= counters_->max_health_watchers;
    }
    Release(this);
  }
  ~Interceptor() override {
    Acquire(this);
    if (watch_) counters_->watchers.fetch_sub(1, std::memory_order_relaxed);
    counters_->calls.fetch_sub(1, std::memory_order_acq_rel);
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    Acquire(this);
    if (over_cap_ && methods->QueryInterceptionHookPoint(
                         grpc::experimental::InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      // A server interceptor cannot answer in the handler's place; cancelling
      // ends the stream at once (the client sees CANCELLED) and the health
      // service frees it.
      over_cap_ = false;
      counters_->watchers_refused.fetch_add(1, std::memory_order_relaxed);
      info_->server_context()->TryCancel();
    }
    Release(this);
    methods->Proceed();  // touches no member after this
  }

 private:
  const std::shared_ptr<Counters> counters_;
  grpc::experimental::ServerRpcInfo* const info_;
  bool watch_ = false;
  bool over_cap_ = false;
};

class CallTracker::Factory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  // Built before the server starts and used on gRPC's threads, which a
  // previous server in the same process may have started earlier: the
  // hand-over is inside libgrpc, so it is told to TSan here as well.
  explicit Factory(std::shared_ptr<Counters> counters) : counters_(std::move(counters)) {
    Release(this);
  }
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    Acquire(this);
    return new Interceptor(counters_, info);
  }

 private:
  const std::shared_ptr<Counters> counters_;
};

CallTracker::CallTracker(int max_health_watchers)
    : counters_(std::make_shared<Counters>(max_health_watchers)) {}

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> CallTracker::MakeFactory() {
  return std::make_unique<Factory>(counters_);
}

}  // namespace shipctl
