// RpcExecutor: without a cap, Start never refuses and Queue runs inline;
// with N, at most N tasks at once, Start refused when all are taken, Queue
// in order.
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

TEST(RpcExecutorTest, WithoutACapQueueRunsInlineAndStartNeverWaits) {
  RpcExecutor executor(0);
  EXPECT_EQ(executor.threads(), 0);
  std::thread::id ran_on;
  executor.Queue([&] { ran_on = std::this_thread::get_id(); });
  EXPECT_EQ(ran_on, std::this_thread::get_id());
  Gate gate;
  // Each blocked task has a thread of its own: all are inside at once.
  for (int i = 1; i <= 3; ++i) ASSERT_TRUE(executor.Start([&gate, i] { gate.Enter(i); }));
  gate.WaitInside(3);
  gate.Open();
  gate.WaitDone(3);
  // An idle worker is reused, and a task never runs on the caller's thread.
  std::thread::id started_on;
  ASSERT_TRUE(executor.Start([&] {
    std::lock_guard<std::mutex> lock(gate.mu);
    started_on = std::this_thread::get_id();
    ++gate.done;
    gate.cv.notify_all();
  }));
  gate.WaitDone(4);
  std::lock_guard<std::mutex> lock(gate.mu);
  EXPECT_NE(started_on, std::this_thread::get_id());
}

TEST(RpcExecutorTest, StartIsRefusedWhileEveryThreadIsBusy) {
  Gate gate;
  {
    RpcExecutor executor(2);
    EXPECT_EQ(executor.threads(), 2);
    ASSERT_TRUE(executor.Start([&] { gate.Enter(1); }));
    ASSERT_TRUE(executor.Start([&] { gate.Enter(2); }));
    gate.WaitInside(2);
    bool ran = false;
    EXPECT_FALSE(executor.Start([&] { ran = true; }));
    gate.Open();
    gate.WaitDone(2);
    EXPECT_FALSE(ran);
  }
  EXPECT_EQ(gate.max_inside, 2);
}

// A task that has sent its reply (ReleaseCurrentTask) no longer fills the
// cap, so its client's next call is accepted even while the worker is still
// finishing it; that call waits for the worker and runs after it.
TEST(RpcExecutorTest, AReleasedTaskNoLongerFillsTheCap) {
  Gate gate;
  {
    RpcExecutor executor(1);
    ASSERT_TRUE(executor.Start([&] {
      RpcExecutor::ReleaseCurrentTask();
      RpcExecutor::ReleaseCurrentTask();  // a second call changes nothing
      gate.Enter(1);
    }));
    gate.WaitInside(1);
    ASSERT_TRUE(executor.Start([&] { gate.Enter(2); }));
    // The cap counts the waiting task: a third is refused.
    EXPECT_FALSE(executor.Start([] {}));
    gate.Open();
    gate.WaitDone(2);
  }
  EXPECT_EQ(gate.max_inside, 1);
  EXPECT_EQ(gate.order, (std::vector<int>{1, 2}));
  // Off a worker thread it is a no-op.
  RpcExecutor::ReleaseCurrentTask();
}

TEST(RpcExecutorTest, QueueWaitsBehindBusyThreadsInOrder) {
  Gate gate;
  {
    RpcExecutor executor(1);
    executor.Queue([&] { gate.Enter(1); });
    gate.WaitInside(1);
    executor.Queue([&] { gate.Enter(2); });
    executor.Queue([&] { gate.Enter(3); });
    // A task is waiting for the one thread: Start does not jump the queue.
    EXPECT_FALSE(executor.Start([] {}));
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
    executor.Queue([&] { gate.Enter(1); });
    gate.WaitInside(1);
    for (int i = 0; i < 5; ++i) executor.Queue([&] { ++ran; });
    gate.Open();
  }
  EXPECT_EQ(ran, 5);
}

}  // namespace
}  // namespace shipctl
