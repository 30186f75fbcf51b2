// SessionManager readers never wait for a step in progress: Get, List and
// SnapshotsToSave answer from the state published after the last committed
// change while a step holds its session (here: held inside the GA, whose
// step budget hook blocks until released). And a step whose budget is gone
// by the time it holds its session is not run.
#include <condition_variable>
#include <future>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

#include "control/step_budget.h"
#include "server/service/session_manager.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using control::ScopedStepBudget;
using control::StepBudget;

v1::CreateSessionRequest GaSession() {
  v1::CreateSessionRequest req;
  v1::MpcConfig* m = req.mutable_config()->mutable_mpc();
  m->set_solver(v1::SOLVER_KIND_GA);
  m->set_horizon(10);
  m->set_control_horizon(2);
  m->mutable_ga()->set_population(40);  // > 16: the budget is looked at inside a generation
  m->mutable_ga()->set_generations(5);
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(1000);
  line->set_speed_mps(4);
  req.mutable_initial_pose();
  req.set_label("held");
  return req;
}

v1::StepRequest StepAt(const std::string& id, uint64_t k) { return test_support::StepOnLine(id, k); }

// A gate the step's budget hook blocks on.
class Gate {
 public:
  // Called from inside the step: reports that it is held, waits for Open.
  bool Hold() {
    std::unique_lock<std::mutex> lock(mu_);
    held_ = true;
    cv_.notify_all();
    cv_.wait(lock, [this] { return open_; });
    return false;  // not cancelled
  }
  void WaitHeld() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return held_; });
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = true;
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool held_ = false;
  bool open_ = false;
};

TEST(SessionManagerLongStepTest, ReadersDoNotWaitForAStepInProgress) {
  SessionManagerOptions options;
  options.start_reaper = false;
  SessionManager manager(options);
  absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(GaSession(), "alice");
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  ASSERT_TRUE(manager.Step(StepAt(id, 1)).ok());
  ASSERT_EQ(manager.SnapshotsToSave(/*all=*/false).size(), 1u);

  Gate gate;
  std::thread stepper([&] {
    const StepBudget budget(StepBudget::Clock::time_point::max(), [&] { return gate.Hold(); });
    const ScopedStepBudget scoped(&budget);
    absl::StatusOr<v1::StepReply> reply = manager.Step(StepAt(id, 2));
    EXPECT_TRUE(reply.ok()) << reply.status();
  });
  gate.WaitHeld();  // the step now holds the session's lock, inside the GA

  // Each reader runs on its own thread so that a wait shows as a timeout,
  // not a hung test; the gate opens either way.
  auto readers = std::async(std::launch::async, [&] {
    absl::StatusOr<v1::SessionInfo> info = manager.Get(id);
    std::vector<v1::SessionInfo> list = manager.List();
    std::vector<v1::SessionSnapshot> changed = manager.SnapshotsToSave(/*all=*/false);
    std::vector<v1::SessionSnapshot> all = manager.SnapshotsToSave(/*all=*/true);
    return std::make_tuple(info, list, changed, all);
  });
  const bool answered = readers.wait_for(std::chrono::seconds(10)) == std::future_status::ready;
  gate.Open();
  stepper.join();
  ASSERT_TRUE(answered) << "a reader waited for the step in progress";
  auto [info, list, changed, all] = readers.get();
  // The state of the last committed step (seq 1), not of the one running.
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->last_seq(), 1u);
  EXPECT_EQ(info->steps(), 1u);
  EXPECT_EQ(info->owner(), "alice");
  EXPECT_EQ(info->label(), "held");
  EXPECT_EQ(info->effective_config().mpc().ga().population(), 40u);
  ASSERT_EQ(list.size(), 1u);
  EXPECT_EQ(list[0].steps(), 1u);
  EXPECT_TRUE(changed.empty());  // nothing committed since the last round
  ASSERT_EQ(all.size(), 1u);
  EXPECT_EQ(all[0].session_id(), id);
  EXPECT_EQ(all[0].owner(), "alice");
  EXPECT_EQ(all[0].last_seq(), 1u);
  EXPECT_EQ(all[0].create_request().label(), "held");

  // Once committed, the step is what readers see, and a restore of the
  // published snapshot continues exactly like the session.
  info = manager.Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 2u);
  changed = manager.SnapshotsToSave(/*all=*/false);
  ASSERT_EQ(changed.size(), 1u);
  EXPECT_EQ(changed[0].last_seq(), 2u);
  absl::StatusOr<v1::SessionSnapshot> exported = manager.Export(id, /*close_after=*/false);
  ASSERT_TRUE(exported.ok());
  EXPECT_EQ(exported->SerializeAsString(), changed[0].SerializeAsString());
  EXPECT_TRUE(manager.SnapshotsToSave(/*all=*/false).empty());
}

TEST(SessionManagerLongStepTest, AStepWhoseBudgetIsGoneBeforeItStartsIsNotRun) {
  SessionManagerOptions options;
  options.start_reaper = false;
  SessionManager manager(options);
  absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(GaSession());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  {
    const StepBudget gone(StepBudget::Clock::now() - std::chrono::seconds(1));
    const ScopedStepBudget scoped(&gone);
    EXPECT_EQ(manager.Step(StepAt(id, 1)).status().code(), absl::StatusCode::kDeadlineExceeded);
  }
  absl::StatusOr<v1::SessionInfo> info = manager.Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 0u);  // nothing changed
  // The same seq then runs normally.
  absl::StatusOr<v1::StepReply> reply = manager.Step(StepAt(id, 1));
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->solver_iterations(), 5u);
}

TEST(SessionManagerLongStepTest, AClosedSessionIsGoneForReaders) {
  SessionManagerOptions options;
  options.start_reaper = false;
  SessionManager manager(options);
  absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(GaSession());
  ASSERT_TRUE(created.ok());
  const std::string id = created->session_id();
  ASSERT_TRUE(manager.Close(id).ok());
  EXPECT_EQ(manager.Get(id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(manager.List().empty());
  EXPECT_TRUE(manager.SnapshotsToSave(/*all=*/true).empty());
}

}  // namespace
}  // namespace shipctl
