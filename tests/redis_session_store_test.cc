// RedisSessionStore against a real redis-server: the fencing epoch, expiry,
// listing order, and a Redis that goes away and comes back.
#include "server/service/redis_session_store.h"

#include <atomic>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "gtest/gtest.h"

#include "tests/testing/redis_server.h"

namespace shipctl {
namespace {

using test_support::RedisServer;

TEST(ParseRedisUrlTest, AcceptsTcpAndUnixForms) {
  absl::StatusOr<RedisAddress> a = ParseRedisUrl("redis://10.0.0.7:6380/3");
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->host, "10.0.0.7");
  EXPECT_EQ(a->port, 6380);
  EXPECT_EQ(a->db, 3);
  a = ParseRedisUrl("redis://redis");
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->host, "redis");
  EXPECT_EQ(a->port, 6379);
  EXPECT_EQ(a->db, 0);
  a = ParseRedisUrl("redis://[::1]:7000/");
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->host, "::1");
  EXPECT_EQ(a->port, 7000);
  a = ParseRedisUrl("unix:///run/redis/redis.sock?db=2");
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->unix_path, "/run/redis/redis.sock");
  EXPECT_EQ(a->db, 2);
}

TEST(ParseRedisUrlTest, RefusesWhatItCannotUse) {
  for (const char* url :
       {"", "http://x:1", "redis://", "redis://host:0", "redis://host:70000", "redis://host:12x",
        "redis://host/abc", "redis://:secret@host:6379", "unix://relative.sock",
        "unix:///x.sock?database=1", "redis://[::1", "redis://10.0.0.1:6379:7"}) {
    absl::StatusOr<RedisAddress> a = ParseRedisUrl(url);
    EXPECT_EQ(a.status().code(), absl::StatusCode::kInvalidArgument) << url;
  }
  EXPECT_NE(
      ParseRedisUrl("redis://:pw@h:1").status().message().find("SHIPCTL_SESSION_STORE_PASSWORD"),
      std::string::npos);
}

class RedisSessionStoreTest : public test_support::RedisTest {
 protected:
  void SetUp() override {
    test_support::RedisTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    store_ = MakeStore();
  }

  std::unique_ptr<RedisSessionStore> MakeStore(const std::string& prefix = "test:") {
    RedisStoreOptions options;
    options.address.host = "127.0.0.1";
    options.address.port = redis().port();
    options.key_prefix = prefix;
    options.on_op = [this](absl::string_view, const absl::Status& s, absl::Duration) {
      (s.ok() ? ok_ops_ : failed_ops_).fetch_add(1);
    };
    absl::StatusOr<std::unique_ptr<RedisSessionStore>> store =
        RedisSessionStore::Create(std::move(options));
    EXPECT_TRUE(store.ok()) << store.status();
    return *std::move(store);
  }

  static StoredSession Session(const std::string& id, int64_t created_ns,
                               const std::string& owner = "alice") {
    StoredSession s;
    s.id = id;
    s.owner = owner;
    s.created_unix_ns = created_ns;
    s.epoch = 1;
    s.create_request = std::string("create\0bytes", 12);  // binary-safe
    s.state = "state-0";
    s.info = "info-0";
    s.progress = "progress-0";
    return s;
  }

  std::unique_ptr<RedisSessionStore> store_;
  std::atomic<int> ok_ops_{0};
  std::atomic<int> failed_ops_{0};
};

const absl::Duration kLong = absl::Minutes(10);

StoredUpdate Upd(std::string state, std::string progress) {
  StoredUpdate u;
  u.state = std::move(state);
  u.progress = std::move(progress);
  return u;
}

TEST_F(RedisSessionStoreTest, ClaimIncrementsTheEpochAndFencesTheFormerHolder) {
  ASSERT_TRUE(store_->Insert(Session("a1", 100), kLong).ok());
  EXPECT_EQ(store_->Insert(Session("a1", 100), kLong).code(), absl::StatusCode::kAlreadyExists);

  // The creator holds epoch 1 and may write.
  ASSERT_TRUE(store_->Save("a1", 1, Upd("state-1", "info-1"), kLong).ok());
  // Another replica takes it over: epoch 2, with the latest state.
  absl::StatusOr<StoredSession> claimed = store_->Claim("a1", "r2", kLong, nullptr);
  ASSERT_TRUE(claimed.ok()) << claimed.status();
  EXPECT_EQ(claimed->epoch, 2u);
  EXPECT_EQ(claimed->state, "state-1");
  EXPECT_EQ(claimed->info, "info-0");
  EXPECT_EQ(claimed->progress, "info-1");
  EXPECT_EQ(claimed->owner, "alice");
  EXPECT_EQ(claimed->created_unix_ns, 100);
  EXPECT_EQ(claimed->create_request, std::string("create\0bytes", 12));

  // The former holder's late write is refused and changes nothing.
  absl::Status late = store_->Save("a1", 1, Upd("stale", "stale"), kLong);
  EXPECT_EQ(late.code(), absl::StatusCode::kAborted) << late;
  EXPECT_NE(late.message().find("epoch is 2"), std::string::npos) << late;
  ASSERT_TRUE(store_->Save("a1", 2, Upd("state-2", "info-2"), kLong).ok());
  absl::StatusOr<StoredSession> loaded = store_->Load("a1");
  ASSERT_TRUE(loaded.ok());
  EXPECT_EQ(loaded->state, "state-2");
  EXPECT_EQ(loaded->epoch, 2u);

  // An update can replace the request too.
  StoredUpdate with_request = Upd("s3", "i3");
  with_request.create_request = "new";
  with_request.info = "info-3";
  ASSERT_TRUE(store_->Save("a1", 2, with_request, kLong).ok());
  EXPECT_EQ(store_->Load("a1")->create_request, "new");
  EXPECT_EQ(store_->Summary("a1")->info, "info-3");
  EXPECT_EQ(store_->Summary("a1")->progress, "i3");
}

TEST_F(RedisSessionStoreTest, AStrangersClaimIsNotFoundAndTakesNothing) {
  ASSERT_TRUE(store_->Insert(Session("b1", 1, "alice"), kLong).ok());
  const std::string bob = "bob";
  EXPECT_EQ(store_->Claim("b1", "r2", kLong, &bob).status().code(), absl::StatusCode::kNotFound);
  // Still epoch 1: alice's holder was not fenced.
  EXPECT_TRUE(store_->Save("b1", 1, Upd("s", "i"), kLong).ok());
  const std::string alice = "alice";
  EXPECT_EQ(store_->Claim("b1", "r2", kLong, &alice)->epoch, 2u);
}

TEST_F(RedisSessionStoreTest, MissingSessionsAreNotFound) {
  EXPECT_EQ(store_->Claim("nope", "r", kLong, nullptr).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Save("nope", 1, {}, kLong).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Load("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Summary("nope").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->Remove("nope", std::nullopt).code(), absl::StatusCode::kNotFound);
}

TEST_F(RedisSessionStoreTest, RemoveAtAnEpochRefusesAfterATakeover) {
  ASSERT_TRUE(store_->Insert(Session("c1", 1), kLong).ok());
  ASSERT_TRUE(store_->Claim("c1", "r2", kLong, nullptr).ok());  // epoch 2
  EXPECT_EQ(store_->Remove("c1", 1).code(), absl::StatusCode::kAborted);
  EXPECT_TRUE(store_->Load("c1").ok());
  EXPECT_TRUE(store_->Remove("c1", 2).ok());
  EXPECT_EQ(store_->Load("c1").status().code(), absl::StatusCode::kNotFound);
  absl::StatusOr<std::vector<StoredSummary>> listed = store_->List(0, "", 10);
  ASSERT_TRUE(listed.ok());
  EXPECT_TRUE(listed->empty());
}

TEST_F(RedisSessionStoreTest, ListsInCreationOrderPageByPage) {
  // Inserted out of order; two share a creation time (then by id).
  const std::vector<std::pair<std::string, int64_t>> sessions = {
      {"e", 500}, {"a", 100}, {"c", 300}, {"b", 300}, {"d", 1'700'000'000'000'000'000}};
  for (const auto& [id, t] : sessions) ASSERT_TRUE(store_->Insert(Session(id, t), kLong).ok());
  std::vector<std::string> order;
  int64_t after_ns = 0;
  std::string after_id;
  for (int page = 0; page < 10; ++page) {
    absl::StatusOr<std::vector<StoredSummary>> listed = store_->List(after_ns, after_id, 2);
    ASSERT_TRUE(listed.ok()) << listed.status();
    if (listed->empty()) break;
    EXPECT_LE(listed->size(), 2u);
    for (const StoredSummary& s : *listed) {
      order.push_back(s.id);
      EXPECT_EQ(s.owner, "alice");
      EXPECT_EQ(s.info, "info-0");
      EXPECT_EQ(s.progress, "progress-0");
    }
    after_ns = listed->back().created_unix_ns;
    after_id = listed->back().id;
  }
  EXPECT_EQ(order, (std::vector<std::string>{"a", "b", "c", "e", "d"}));
}

TEST_F(RedisSessionStoreTest, ASessionNobodyWritesExpiresEverywhere) {
  ASSERT_TRUE(store_->Insert(Session("x", 1), absl::Milliseconds(300)).ok());
  ASSERT_TRUE(store_->Insert(Session("y", 2), kLong).ok());
  // Writes renew the time to live.
  for (int i = 0; i < 3; ++i) {
    absl::SleepFor(absl::Milliseconds(150));
    ASSERT_TRUE(store_->Save("x", 1, Upd("s", "i"), absl::Milliseconds(300)).ok());
  }
  EXPECT_TRUE(store_->Load("x").ok());
  absl::SleepFor(absl::Milliseconds(600));
  EXPECT_EQ(store_->Load("x").status().code(), absl::StatusCode::kNotFound);
  // The listing skips it (and drops its index entry).
  absl::StatusOr<std::vector<StoredSummary>> listed = store_->List(0, "", 10);
  ASSERT_TRUE(listed.ok());
  ASSERT_EQ(listed->size(), 1u);
  EXPECT_EQ(listed->front().id, "y");
}

TEST_F(RedisSessionStoreTest, ARedisThatIsGoneIsUnavailableAndARestartLosesNothing) {
  ASSERT_TRUE(store_->Insert(Session("r1", 1), kLong).ok());
  ASSERT_TRUE(store_->Save("r1", 1, Upd("acknowledged", "i"), kLong).ok());
  ASSERT_TRUE(redis().Stop().ok());
  const int failed_before = failed_ops_.load();
  absl::Status down = store_->Save("r1", 1, Upd("lost", "i"), kLong);
  EXPECT_EQ(down.code(), absl::StatusCode::kUnavailable) << down;
  EXPECT_EQ(store_->Ping().code(), absl::StatusCode::kUnavailable);
  EXPECT_GT(failed_ops_.load(), failed_before);

  // Back (AOF reloaded): the acknowledged write is there; the pool
  // reconnects by itself.
  ASSERT_TRUE(redis().Restart().ok());
  EXPECT_TRUE(store_->Ping().ok());
  absl::StatusOr<StoredSession> loaded = store_->Load("r1");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->state, "acknowledged");
}

TEST_F(RedisSessionStoreTest, AnIdleRestartCostsNoCall) {
  // The pool holds connections to the Redis that is about to go away.
  ASSERT_TRUE(store_->Insert(Session("i1", 1), kLong).ok());
  ASSERT_TRUE(redis().Restart().ok());
  // The first calls after it find those connections closed and open fresh
  // ones instead of failing.
  const int failed_before = failed_ops_.load();
  EXPECT_TRUE(store_->Load("i1").ok());
  EXPECT_TRUE(store_->Save("i1", 1, Upd("s", "p"), kLong).ok());
  EXPECT_EQ(failed_ops_.load(), failed_before);
}

TEST_F(RedisSessionStoreTest, ARedisThatHangsTimesOut) {
  ASSERT_TRUE(store_->Insert(Session("h1", 1), kLong).ok());
  redis().Pause();
  absl::Status hung = store_->Save("h1", 1, Upd("s", "i"), kLong);
  redis().Resume();
  EXPECT_EQ(hung.code(), absl::StatusCode::kUnavailable) << hung;
  EXPECT_TRUE(store_->Ping().ok());
}

// unix:///path/redis.sock reaches the same Redis (TCP keepalive, which a
// unix socket refuses, is only set on TCP connections).
TEST_F(RedisSessionStoreTest, AUnixSocketReachesTheSameStore) {
  ASSERT_TRUE(store_->Insert(Session("u1", 100), kLong).ok());
  absl::StatusOr<RedisAddress> address = ParseRedisUrl(redis().unix_url());
  ASSERT_TRUE(address.ok()) << address.status();
  RedisStoreOptions options;
  options.address = *address;
  options.key_prefix = "test:";
  absl::StatusOr<std::unique_ptr<RedisSessionStore>> over_unix =
      RedisSessionStore::Create(std::move(options));
  ASSERT_TRUE(over_unix.ok()) << over_unix.status();
  EXPECT_TRUE((*over_unix)->Ping().ok()) << (*over_unix)->Ping();
  absl::StatusOr<StoredSession> loaded = (*over_unix)->Load("u1");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->state, "state-0");
}

TEST_F(RedisSessionStoreTest, PrefixesSeparateTwoDeployments) {
  std::unique_ptr<RedisSessionStore> other = MakeStore("other:");
  ASSERT_TRUE(store_->Insert(Session("p", 1), kLong).ok());
  EXPECT_EQ(other->Load("p").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(other->List(0, "", 10)->empty());
}

TEST_F(RedisSessionStoreTest, ConcurrentCallersShareThePool) {
  constexpr int kThreads = 8;
  constexpr int kWrites = 50;
  for (int t = 0; t < kThreads; ++t) {
    ASSERT_TRUE(store_->Insert(Session(absl::StrCat("t", t), t), kLong).ok());
  }
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      const std::string id = absl::StrCat("t", t);
      for (int i = 0; i < kWrites; ++i) {
        if (!store_->Save(id, 1, Upd(absl::StrCat(i), "i"), kLong).ok()) {
          failures.fetch_add(1);
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  for (int t = 0; t < kThreads; ++t) {
    EXPECT_EQ(store_->Load(absl::StrCat("t", t))->state, absl::StrCat(kWrites - 1));
  }
}

}  // namespace
}  // namespace shipctl
