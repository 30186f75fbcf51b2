#include "server/service/rpc_executor.h"

#include <utility>

namespace shipctl {

RpcExecutor::RpcExecutor(int threads) {
  workers_.reserve(threads > 0 ? threads : 0);
  for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { Work(); });
}

RpcExecutor::~RpcExecutor() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  wake_.notify_all();
  for (std::thread& worker : workers_) worker.join();
}

void RpcExecutor::Run(std::function<void()> task) {
  if (workers_.empty()) {
    task();
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back(std::move(task));
  }
  wake_.notify_one();
}

bool RpcExecutor::TryRun(std::function<void()> task) {
  if (workers_.empty()) {
    task();
    return true;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (busy_ + static_cast<int>(queue_.size()) >= threads()) return false;
    queue_.push_back(std::move(task));
  }
  wake_.notify_one();
  return true;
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
    task();
    task = nullptr;  // its captures go before the worker counts as free
    lock.lock();
    --busy_;
  }
}

}  // namespace shipctl
