#include "server/service/rpc_executor.h"

#include <utility>

namespace shipctl {

thread_local RpcExecutor::Running* RpcExecutor::current_ = nullptr;

RpcExecutor::RpcExecutor(int threads) : cap_(threads > 0 ? threads : 0) {
  std::lock_guard<std::mutex> lock(mu_);
  workers_.reserve(cap_);
  for (int i = 0; i < cap_; ++i) workers_.emplace_back([this] { Work(); });
}

RpcExecutor::~RpcExecutor() {
  std::vector<std::thread> workers;
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
    workers = std::move(workers_);
  }
  wake_.notify_all();
  for (std::thread& worker : workers) worker.join();
}

bool RpcExecutor::Start(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    const int waiting = static_cast<int>(queue_.size());
    if (cap_ > 0 && busy_ + waiting >= cap_) return false;
    queue_.push_back(std::move(task));
    // Without a cap every task has a worker of its own to go to.
    if (cap_ == 0 && waiting + 1 > static_cast<int>(workers_.size()) - busy_) {
      workers_.emplace_back([this] { Work(); });
    }
  }
  wake_.notify_one();
  return true;
}

void RpcExecutor::Queue(std::function<void()> task) {
  if (cap_ == 0) {
    task();
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back(std::move(task));
  }
  wake_.notify_one();
}

void RpcExecutor::ReleaseCurrentTask() {
  Running* running = current_;
  if (running == nullptr || running->released) return;
  running->released = true;
  std::lock_guard<std::mutex> lock(running->executor->mu_);
  --running->executor->busy_;
}

void RpcExecutor::Work() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping, and nothing left to run
    std::function<void()> task = std::move(queue_.front());
    queue_.pop_front();
    ++busy_;
    lock.unlock();
    Running running{.executor = this};
    current_ = &running;
    task();
    task = nullptr;  // its captures go before the worker counts as free
    current_ = nullptr;
    lock.lock();
    if (!running.released) --busy_;
  }
}

}  // namespace shipctl
