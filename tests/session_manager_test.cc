// SessionManager without gRPC: ids, limits, lookup codes, the retry flag and
// the idle reaper (with an injected clock, and once with its real thread).
#include "server/service/session_manager.h"

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/time/time.h"
#include "gtest/gtest.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using test_support::StraightLineCreate;

v1::StepRequest StepAt(const std::string& id, uint64_t k) { return test_support::StepOnLine(id, k); }

// A clock the test moves by hand.
class FakeClock {
 public:
  absl::Time Now() {
    std::lock_guard<std::mutex> lock(mu_);
    return now_;
  }
  void Advance(absl::Duration d) {
    std::lock_guard<std::mutex> lock(mu_);
    now_ += d;
  }

 private:
  std::mutex mu_;
  absl::Time now_ = absl::FromUnixSeconds(1700000000);
};

TEST(SessionIdTest, UniqueHexOf128Bits) {
  std::set<std::string> ids;
  std::vector<std::set<char>> chars_at(32);
  for (int i = 0; i < 2000; ++i) {
    const std::string id = SessionManager::NewSessionId();
    ASSERT_EQ(id.size(), 32u) << id;
    ASSERT_EQ(id.find_first_not_of("0123456789abcdef"), std::string::npos) << id;
    ids.insert(id);
    for (size_t j = 0; j < id.size(); ++j) chars_at[j].insert(id[j]);
  }
  EXPECT_EQ(ids.size(), 2000u);
  // Every position varies (a constant prefix or counter would not).
  for (size_t j = 0; j < chars_at.size(); ++j) EXPECT_GT(chars_at[j].size(), 8u) << j;
}

TEST(SessionManagerTest, CreateGetListClose) {
  SessionManager manager;
  absl::StatusOr<v1::CreateSessionResponse> a = manager.Create(StraightLineCreate("a"));
  ASSERT_TRUE(a.ok()) << a.status();
  absl::StatusOr<v1::CreateSessionResponse> b = manager.Create(StraightLineCreate("b"));
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_NE(a->session_id(), b->session_id());
  EXPECT_EQ(manager.size(), 2u);

  absl::StatusOr<v1::SessionInfo> info = manager.Get(a->session_id());
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->label(), "a");
  EXPECT_EQ(info->effective_config().mpc().horizon(), a->effective_config().mpc().horizon());

  const std::vector<v1::SessionInfo> list = manager.List();
  ASSERT_EQ(list.size(), 2u);

  ASSERT_TRUE(manager.Close(a->session_id()).ok());
  EXPECT_EQ(manager.Get(a->session_id()).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(manager.Close(a->session_id()).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(manager.Step(StepAt(a->session_id(), 1)).status().code(), absl::StatusCode::kNotFound);
  v1::UpdateSessionRequest update;
  update.set_session_id(a->session_id());
  update.set_update_bounds(true);
  EXPECT_EQ(manager.Update(update).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(manager.size(), 1u);
  ASSERT_EQ(manager.List().size(), 1u);
  EXPECT_EQ(manager.List()[0].session_id(), b->session_id());
}

TEST(SessionManagerTest, NotFoundMessageIsBoundedAndEscaped) {
  SessionManager manager;
  const std::string weird = std::string(500, 'z') + "\n";
  absl::Status s = manager.Get(weird).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_LT(s.message().size(), 120u) << s.message();
  EXPECT_EQ(s.message().find('\n'), absl::string_view::npos);
}

TEST(SessionManagerTest, LimitIsResourceExhaustedAndInvalidCreatesTakeNoSlot) {
  SessionManagerOptions options;
  options.max_sessions = 2;
  std::vector<size_t> counts;
  options.on_active_sessions = [&counts](size_t n) { counts.push_back(n); };
  SessionManager manager(options);

  v1::CreateSessionRequest bad = StraightLineCreate();
  bad.mutable_config()->mutable_mpc()->set_horizon(1000);
  EXPECT_EQ(manager.Create(bad).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(manager.size(), 0u);

  absl::StatusOr<v1::CreateSessionResponse> first = manager.Create(StraightLineCreate());
  ASSERT_TRUE(first.ok()) << first.status();
  ASSERT_TRUE(manager.Create(StraightLineCreate()).ok());
  EXPECT_EQ(manager.Create(StraightLineCreate()).status().code(), absl::StatusCode::kResourceExhausted);
  // At the limit the answer is RESOURCE_EXHAUSTED whatever the config.
  EXPECT_EQ(manager.Create(bad).status().code(), absl::StatusCode::kResourceExhausted);
  ASSERT_TRUE(manager.Close(first->session_id()).ok());
  EXPECT_TRUE(manager.Create(StraightLineCreate()).ok());
  EXPECT_EQ(counts, (std::vector<size_t>{1, 2, 1, 2}));
}

TEST(SessionManagerTest, StepSetsSessionIdAndReportsReplays) {
  SessionManager manager;
  absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(StraightLineCreate());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string& id = created->session_id();
  bool replayed = true;
  absl::StatusOr<v1::StepReply> reply = manager.Step(StepAt(id, 1), &replayed);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_FALSE(replayed);
  EXPECT_EQ(reply->session_id(), id);
  reply = manager.Step(StepAt(id, 1), &replayed);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_TRUE(replayed);
  EXPECT_EQ(manager.Step(StepAt(id, 0)).status().code(), absl::StatusCode::kFailedPrecondition);
  reply = manager.Step(StepAt(id, 2), &replayed);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_FALSE(replayed);
  EXPECT_EQ(manager.Get(id)->steps(), 2u);
}

TEST(SessionManagerTest, ReaperClosesOnlyIdleSessions) {
  FakeClock clock;
  SessionManagerOptions options;
  options.idle_timeout = absl::Seconds(10);
  options.start_reaper = false;
  options.clock = [&clock] { return clock.Now(); };
  int reaped = 0;
  options.on_session_reaped = [&reaped] { ++reaped; };
  SessionManager manager(options);

  const absl::Time t0 = clock.Now();
  const std::string busy = manager.Create(StraightLineCreate())->session_id();
  const std::string idle = manager.Create(StraightLineCreate())->session_id();
  const std::string updated = manager.Create(StraightLineCreate())->session_id();
  EXPECT_EQ(manager.Get(busy)->created_unix_s(), absl::ToUnixSeconds(t0));

  clock.Advance(absl::Seconds(6));
  ASSERT_TRUE(manager.Step(StepAt(busy, 1)).ok());
  v1::UpdateSessionRequest update;
  update.set_session_id(updated);
  update.set_update_bounds(true);  // unset bounds: back to the defaults
  ASSERT_TRUE(manager.Update(update).ok());
  EXPECT_EQ(manager.ReapIdle(), 0);  // nobody idle for > 10 s yet

  clock.Advance(absl::Seconds(6));  // t0 + 12: `idle` has been idle for 12 s
  EXPECT_EQ(manager.ReapIdle(), 1);
  EXPECT_EQ(reaped, 1);
  EXPECT_EQ(manager.Get(idle).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(manager.Step(StepAt(idle, 1)).status().code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(manager.Get(busy).ok());
  EXPECT_DOUBLE_EQ(manager.Get(busy)->last_active_unix_s(),
                   absl::ToDoubleSeconds(t0 + absl::Seconds(6) - absl::UnixEpoch()));
  ASSERT_TRUE(manager.Get(updated).ok());

  clock.Advance(absl::Seconds(5));  // t0 + 17: both touched at t0 + 6
  EXPECT_EQ(manager.ReapIdle(), 2);
  EXPECT_EQ(manager.size(), 0u);
  EXPECT_EQ(reaped, 3);
}

TEST(SessionManagerTest, ReaperDisabledWithInfiniteTimeout) {
  FakeClock clock;
  SessionManagerOptions options;
  options.idle_timeout = absl::InfiniteDuration();
  options.clock = [&clock] { return clock.Now(); };
  SessionManager manager(options);
  ASSERT_TRUE(manager.Create(StraightLineCreate()).ok());
  clock.Advance(absl::Hours(1e6));
  EXPECT_EQ(manager.ReapIdle(), 0);
  EXPECT_EQ(manager.size(), 1u);
}

TEST(SessionManagerTest, ReaperThreadRemovesIdleSessionsAndStops) {
  SessionManagerOptions options;
  options.idle_timeout = absl::Milliseconds(20);
  options.reap_interval = absl::Milliseconds(5);
  std::atomic<int> reaped{0};
  options.on_session_reaped = [&reaped] { reaped.fetch_add(1); };
  SessionManager manager(options);
  ASSERT_TRUE(manager.Create(StraightLineCreate()).ok());
  ASSERT_TRUE(manager.Create(StraightLineCreate()).ok());
  // Poll (bounded) rather than assume how fast the reaper runs.
  for (int i = 0; i < 1000 && manager.size() > 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(manager.size(), 0u);
  EXPECT_EQ(reaped.load(), 2);
  manager.StopReaper();
  manager.StopReaper();  // idempotent
  // Stopped: a new session is no longer reaped.
  ASSERT_TRUE(manager.Create(StraightLineCreate()).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(60));
  EXPECT_EQ(manager.size(), 1u);
}

TEST(SessionManagerTest, StepsOnOneSessionAreSerialised) {
  // Many threads race to step one session with increasing seqs; each seq is
  // either applied, a retry of the last one, or rejected as older, but the
  // session's step count must equal the number of distinct applied seqs.
  SessionManager manager;
  const std::string id = manager.Create(StraightLineCreate())->session_id();
  std::atomic<int> applied{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (uint64_t k = 1 + t; k <= 40; k += 4) {
        bool replayed = false;
        absl::StatusOr<v1::StepReply> reply = manager.Step(StepAt(id, k), &replayed);
        if (reply.ok() && !replayed) {
          EXPECT_EQ(reply->seq(), k);
          applied.fetch_add(1);
        } else if (!reply.ok()) {
          EXPECT_EQ(reply.status().code(), absl::StatusCode::kFailedPrecondition) << reply.status();
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  absl::StatusOr<v1::SessionInfo> info = manager.Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), static_cast<uint64_t>(applied.load()));
  EXPECT_EQ(info->last_seq(), 40u);  // nothing is higher than 40
}

}  // namespace
}  // namespace shipctl
