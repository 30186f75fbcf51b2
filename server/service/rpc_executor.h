// Where the work of ShipControl's RPCs runs: worker threads of its own, so
// that a long step does not hold one of gRPC's few callback threads.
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

// With threads > 0: that many workers, started at construction; at most
// that many tasks run at once, in the order they were handed over. With 0
// (no cap): Start never refuses, a task that finds no idle worker gets a new
// one (the workers grow to the peak of tasks at once), and Queue runs its
// task on the calling thread. Thread-safe. The destructor runs what is still
// queued, then joins the workers.
class RpcExecutor {
 public:
  explicit RpcExecutor(int threads);
  ~RpcExecutor();
  RpcExecutor(const RpcExecutor&) = delete;
  RpcExecutor& operator=(const RpcExecutor&) = delete;

  // The cap; 0: none.
  int threads() const { return cap_; }

  // Starts `task` on a worker now, or refuses (false, `task` not run) when
  // all `threads` are busy or have a task waiting for them.
  bool Start(std::function<void()> task);
  // Queues `task` for the next free worker (never refused); without a cap,
  // runs it at once on the calling thread.
  void Queue(std::function<void()> task);

  // Called by a running task just before it sends its reply: from here on
  // the task no longer counts against the cap, though its worker finishes
  // it before taking the next. Without this, a client that sends its next
  // call as soon as it has the reply could find the worker still "busy" and
  // be refused by Start. A no-op off a worker thread, and after the first
  // call in a task.
  static void ReleaseCurrentTask();

 private:
  // What ReleaseCurrentTask needs of the task running on this thread.
  struct Running {
    RpcExecutor* executor = nullptr;
    bool released = false;
  };
  static thread_local Running* current_;

  void Work();

  const int cap_;
  std::mutex mu_;
  std::condition_variable wake_;
  std::deque<std::function<void()>> queue_ ABSL_GUARDED_BY(mu_);
  int busy_ ABSL_GUARDED_BY(mu_) = 0;  // workers running a task
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> workers_ ABSL_GUARDED_BY(mu_);
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_RPC_EXECUTOR_H_
