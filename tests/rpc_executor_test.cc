// RpcExecutor: inline without workers; with N, at most N tasks at once,
// TryRun refused when all are taken, Run queued in order.
#include "server/service/rpc_executor.h"

#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace shipctl {
namespace {

// Tasks that wait in Enter until Open, counting who got in.
struct Gate {
  std::mutex mu;
  std::condition_variable cv;
  bool open = false;
  int inside = 0;
  int max_inside = 0;
  int done = 0;
  std::vector<int> order;

  void Enter(int id) {
    std::unique_lock<std::mutex> lock(mu);
    ++inside;
    if (inside > max_inside) max_inside = inside;
    order.push_back(id);
    cv.notify_all();
    cv.wait(lock, [&] { return open; });
    --inside;
    ++done;
    cv.notify_all();
  }
  void WaitInside(int n) {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return inside == n; });
  }
  void WaitDone(int n) {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return done == n; });
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mu);
    open = true;
    cv.notify_all();
  }
};

TEST(RpcExecutorTest, WithoutThreadsATaskRunsOnTheCallersThread) {
  RpcExecutor executor(0);
  EXPECT_EQ(executor.threads(), 0);
  std::thread::id ran_on;
  executor.Run([&] { ran_on = std::this_thread::get_id(); });
  EXPECT_EQ(ran_on, std::this_thread::get_id());
  ran_on = std::thread::id();
  EXPECT_TRUE(executor.TryRun([&] { ran_on = std::this_thread::get_id(); }));
  EXPECT_EQ(ran_on, std::this_thread::get_id());
}

TEST(RpcExecutorTest, TryRunIsRefusedWhileEveryThreadIsBusy) {
  Gate gate;
  {
    RpcExecutor executor(2);
    EXPECT_EQ(executor.threads(), 2);
    ASSERT_TRUE(executor.TryRun([&] { gate.Enter(1); }));
    ASSERT_TRUE(executor.TryRun([&] { gate.Enter(2); }));
    gate.WaitInside(2);
    bool ran = false;
    EXPECT_FALSE(executor.TryRun([&] { ran = true; }));
    gate.Open();
    gate.WaitDone(2);
    EXPECT_FALSE(ran);
  }
  EXPECT_EQ(gate.max_inside, 2);
}

TEST(RpcExecutorTest, RunQueuesBehindBusyThreadsInOrder) {
  Gate gate;
  {
    RpcExecutor executor(1);
    executor.Run([&] { gate.Enter(1); });
    gate.WaitInside(1);
    executor.Run([&] { gate.Enter(2); });
    executor.Run([&] { gate.Enter(3); });
    // A task is waiting for the one thread: TryRun does not jump the queue.
    EXPECT_FALSE(executor.TryRun([] {}));
    gate.Open();
    gate.WaitDone(3);
  }
  EXPECT_EQ(gate.max_inside, 1);
  EXPECT_EQ(gate.order, (std::vector<int>{1, 2, 3}));
}

TEST(RpcExecutorTest, TheDestructorRunsWhatIsQueued) {
  int ran = 0;
  {
    Gate gate;
    RpcExecutor executor(1);
    executor.Run([&] { gate.Enter(1); });
    gate.WaitInside(1);
    for (int i = 0; i < 5; ++i) executor.Run([&] { ++ran; });
    gate.Open();
  }
  EXPECT_EQ(ran, 5);
}

}  // namespace
}  // namespace shipctl
