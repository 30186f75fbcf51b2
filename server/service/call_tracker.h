// Counts the server's calls in flight, of every service (ShipControl, health,
// reflection), and bounds the health Watch streams, which are open to anyone
// (health needs no token) and hold memory for their lifetime.
//
// It is a gRPC server interceptor: one per call, created when the call
// arrives and destroyed when gRPC is done with it, so "in flight" is exact
// whatever the service and whatever API (sync or callback) it uses.
#ifndef SHIPCTL_SERVER_SERVICE_CALL_TRACKER_H_
#define SHIPCTL_SERVER_SERVICE_CALL_TRACKER_H_

#include <atomic>
#include <cstdint>
#include <memory>

#include <grpcpp/support/server_interceptor.h>

namespace shipctl {

class CallTracker {
 public:
  // max_health_watchers >= 0; 0: no Watch stream is allowed.
  explicit CallTracker(int max_health_watchers);
  CallTracker(const CallTracker&) = delete;
  CallTracker& operator=(const CallTracker&) = delete;

  // For ServerBuilder::experimental().SetInterceptorCreators. The factory
  // and its interceptors share the counters with *this, so neither has to
  // outlive the other (gRPC destroys a call's interceptor on its own threads,
  // ordered before the server's destruction only by its own, uninstrumented,
  // locks).
  std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface> MakeFactory();

  int64_t calls_in_flight() const { return counters_->calls.load(std::memory_order_acquire); }
  int health_watchers() const { return counters_->watchers.load(std::memory_order_relaxed); }
  // Watch streams cancelled at once because max_health_watchers were open.
  uint64_t watchers_refused() const {
    return counters_->watchers_refused.load(std::memory_order_relaxed);
  }

 private:
  class Interceptor;
  class Factory;
  struct Counters {
    explicit Counters(int max) : max_health_watchers(max) {}
    const int max_health_watchers;
    std::atomic<int64_t> calls{0};
    std::atomic<int> watchers{0};
    std::atomic<uint64_t> watchers_refused{0};
  };

  std::shared_ptr<Counters> counters_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_CALL_TRACKER_H_
