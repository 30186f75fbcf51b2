// Where the work of ShipControl's RPCs runs: a fixed pool of worker threads,
// or, with none, the gRPC callback thread that received the call.
#ifndef SHIPCTL_SERVER_SERVICE_RPC_EXECUTOR_H_
#define SHIPCTL_SERVER_SERVICE_RPC_EXECUTOR_H_

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"

namespace shipctl {

// With threads > 0, at most `threads` tasks run at once, each on one of as
// many workers, in the order they were handed over. With 0, a task runs at
// once on the thread that hands it over (no hand-off, no cap). Thread-safe.
// Tasks must not block on one another; the destructor runs what is still
// queued, then joins the workers.
class RpcExecutor {
 public:
  explicit RpcExecutor(int threads);
  ~RpcExecutor();
  RpcExecutor(const RpcExecutor&) = delete;
  RpcExecutor& operator=(const RpcExecutor&) = delete;

  int threads() const { return static_cast<int>(workers_.size()); }

  // Runs `task` now (no workers) or queues it for the next free worker.
  void Run(std::function<void()> task);
  // As Run, but refuses (false, `task` not run) instead of queueing when
  // every worker is busy or has a task waiting for it.
  bool TryRun(std::function<void()> task);

 private:
  void Work();

  std::mutex mu_;
  std::condition_variable wake_;
  std::deque<std::function<void()>> queue_ ABSL_GUARDED_BY(mu_);
  int busy_ ABSL_GUARDED_BY(mu_) = 0;  // workers running a task
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> workers_;  // fixed at construction
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_RPC_EXECUTOR_H_
