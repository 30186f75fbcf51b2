// SessionManager with a shared store: two managers on one real redis-server
// stand for two replicas. A session continues exactly on whichever replica
// its calls reach; a replica that lost a session never answers from its copy
// again; closing, listing and expiry are cluster-wide; a store that goes
// away is an error, never a wrong answer.
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "google/protobuf/util/message_differencer.h"
#include "gtest/gtest.h"

#include "server/service/redis_session_store.h"
#include "server/service/session_manager.h"
#include "tests/testing/redis_server.h"
#include "tests/testing/replies.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;
using test_support::RedisServer;
using test_support::SameReplyButIdAndTiming;
using test_support::StepOnLine;
using test_support::StraightLineCreate;

// The pose of step k: off the line, so that the controller has work to do.
v1::StepRequest StepK(const std::string& id, uint64_t k) {
  test_support::LineStep at;
  at.y_m = 1.5 + 0.01 * static_cast<double>(k);
  at.psi_rad = 0.02;
  return StepOnLine(id, k, at);
}

struct Replica {
  std::unique_ptr<RedisSessionStore> store;
  std::unique_ptr<SessionManager> sessions;
  std::vector<SessionManagerOptions::StoreEvent> events;
  int count(SessionManagerOptions::StoreEvent e) const {
    return static_cast<int>(std::count(events.begin(), events.end(), e));
  }
};

class SharedStoreTest : public test_support::RedisTest {
 protected:
  std::unique_ptr<Replica> MakeReplica(const std::string& name,
                                       absl::Duration idle_timeout = absl::Seconds(600)) {
    auto replica = std::make_unique<Replica>();
    RedisStoreOptions store_options;
    store_options.address.host = "127.0.0.1";
    store_options.address.port = redis().port();
    replica->store = *RedisSessionStore::Create(std::move(store_options));
    SessionManagerOptions options;
    options.shared_store = replica->store.get();
    options.replica_id = name;
    options.idle_timeout = idle_timeout;
    options.start_reaper = false;
    Replica* r = replica.get();
    options.on_store_event = [r](SessionManagerOptions::StoreEvent e) { r->events.push_back(e); };
    replica->sessions = std::make_unique<SessionManager>(std::move(options));
    return replica;
  }

  // The replies of one session stepped 1..n in a memory-only manager.
  static std::vector<v1::StepReply> ReferenceReplies(int n) {
    SessionManager memory;
    absl::StatusOr<v1::CreateSessionResponse> created = memory.Create(StraightLineCreate());
    EXPECT_TRUE(created.ok());
    std::vector<v1::StepReply> replies;
    for (int k = 1; k <= n; ++k) {
      absl::StatusOr<v1::StepReply> reply = memory.Step(StepK(created->session_id(), k));
      EXPECT_TRUE(reply.ok()) << reply.status();
      replies.push_back(*reply);
    }
    return replies;
  }
};

TEST_F(SharedStoreTest, ASessionContinuesExactlyOnWhicheverReplicaItsStepsReach) {
  constexpr int kSteps = 24;
  const std::vector<v1::StepReply> reference = ReferenceReplies(kSteps);
  std::vector<std::unique_ptr<Replica>> replicas;
  for (const char* name : {"r1", "r2", "r3"}) replicas.push_back(MakeReplica(name));
  absl::StatusOr<v1::CreateSessionResponse> created =
      replicas[0]->sessions->Create(StraightLineCreate());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  // Runs of steps on one replica, then another (as a proxy's ring changes):
  // each move is a takeover; a replica that held the session before must
  // not answer from its old copy (its write is fenced) but reload it.
  const int on[kSteps] = {1, 1, 1, 2, 2, 0, 0, 0, 2, 1, 1, 1, 0, 2, 2, 2, 1, 0, 0, 1, 2, 2, 0, 0};
  for (int k = 1; k <= kSteps; ++k) {
    SessionManager& replica = *replicas[on[k - 1]]->sessions;
    absl::StatusOr<v1::StepReply> reply = replica.Step(StepK(id, k));
    if (reply.status().code() == absl::StatusCode::kUnavailable) {
      // Fenced: it dropped its copy; the client's retry continues from the store.
      EXPECT_EQ(replica.size(), 0u);
      reply = replica.Step(StepK(id, k));
    }
    ASSERT_TRUE(reply.ok()) << "step " << k << ": " << reply.status();
    EXPECT_EQ(reply->session_id(), id);
    EXPECT_TRUE(SameReplyButIdAndTiming(*reply, reference[k - 1])) << "step " << k;
  }
  int takeovers = 0;
  int fenced = 0;
  for (const auto& r : replicas) {
    takeovers += r->count(SessionManagerOptions::StoreEvent::kTakeover);
    fenced += r->count(SessionManagerOptions::StoreEvent::kFenced);
  }
  EXPECT_GE(takeovers, 10);
  EXPECT_GE(fenced, 5);
  absl::StatusOr<v1::SessionInfo> info = replicas[2]->sessions->Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->last_seq(), static_cast<uint64_t>(kSteps));
  EXPECT_EQ(info->steps(), static_cast<uint64_t>(kSteps));
}

TEST_F(SharedStoreTest, AReplicaThatLostTheSessionNeverAnswersFromItsCopy) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1)).ok());
  ASSERT_TRUE(a->sessions->Step(StepK(id, 2)).ok());
  // b takes over and advances it.
  absl::StatusOr<v1::StepReply> on_b = b->sessions->Step(StepK(id, 3));
  ASSERT_TRUE(on_b.ok());
  ASSERT_TRUE(b->sessions->Step(StepK(id, 4)).ok());
  // a's copy is at seq 2: its late step 3 (as a partitioned replica would
  // send it) is refused, not answered.
  absl::StatusOr<v1::StepReply> late = a->sessions->Step(StepK(id, 3));
  EXPECT_EQ(late.status().code(), absl::StatusCode::kUnavailable) << late.status();
  EXPECT_NE(late.status().message().find("moved to another replica"), std::string::npos);
  EXPECT_EQ(a->count(SessionManagerOptions::StoreEvent::kFenced), 1);
  EXPECT_FALSE(a->sessions->Contains(id));
  // Asked again, a reloads it: seq 3 is now behind the session (b answered
  // 4), which is the session's own answer. b, whose copy a's reload made
  // stale, checks before refusing (UNAVAILABLE, copy dropped), and on the
  // retry gives the same answer.
  EXPECT_EQ(a->sessions->Step(StepK(id, 3)).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(b->sessions->Step(StepK(id, 3)).status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(b->sessions->Step(StepK(id, 3)).status().code(), absl::StatusCode::kFailedPrecondition);
  // A retry of the last step gets the cached reply wherever it lands.
  absl::StatusOr<v1::StepReply> retry_on_a = a->sessions->Step(StepK(id, 4));
  absl::StatusOr<v1::StepReply> retry_on_b = b->sessions->Step(StepK(id, 4));
  ASSERT_TRUE(retry_on_a.ok() && retry_on_b.ok());
  EXPECT_TRUE(SameReplyButIdAndTiming(*retry_on_a, *retry_on_b));
}

TEST_F(SharedStoreTest, ARefusalIsNeverJudgedAgainstAStaleCopy) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  // Steps 25 s apart (max_step_gap_s is 60 by default).
  test_support::LineStep at;
  at.sample_time_s = 25;
  ASSERT_TRUE(a->sessions->Step(StepOnLine(id, 1, at)).ok());  // t = 25 on a
  ASSERT_TRUE(b->sessions->Step(StepOnLine(id, 2, at)).ok());  // t = 50 on b
  ASSERT_TRUE(b->sessions->Step(StepOnLine(id, 3, at)).ok());  // t = 75
  // On a's copy (last t = 25) the step at t = 100 would "jump 75 s ahead";
  // for the session (last t = 75) it is 25 s. a must not refuse it from
  // its copy: it finds the copy stale and has the client retry.
  absl::StatusOr<v1::StepReply> stale = a->sessions->Step(StepOnLine(id, 4, at));
  EXPECT_EQ(stale.status().code(), absl::StatusCode::kUnavailable) << stale.status();
  EXPECT_EQ(a->count(SessionManagerOptions::StoreEvent::kFenced), 1);
  absl::StatusOr<v1::StepReply> retried = a->sessions->Step(StepOnLine(id, 4, at));
  ASSERT_TRUE(retried.ok()) << retried.status();
  EXPECT_EQ(retried->seq(), 4u);
  // A refusal by the holder itself stands (and costs the copy nothing).
  EXPECT_EQ(a->sessions->Step(StepOnLine(id, 3, at)).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(a->sessions->Contains(id));
}

TEST_F(SharedStoreTest, ARetryOfTheLastStepOnANewReplicaGetsTheCachedReply) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  absl::StatusOr<v1::StepReply> first = a->sessions->Step(StepK(id, 1));
  ASSERT_TRUE(first.ok());
  // a "crashed" after replying; the client's retry reaches b.
  bool replayed = false;
  absl::StatusOr<v1::StepReply> retried = b->sessions->Step(StepK(id, 1), &replayed);
  ASSERT_TRUE(retried.ok());
  EXPECT_TRUE(replayed);
  EXPECT_TRUE(MessageDifferencer::Equals(*first, *retried));
}

TEST_F(SharedStoreTest, CloseListAndGetAreClusterWide) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  std::vector<std::string> ids;
  for (int i = 0; i < 3; ++i) {
    ids.push_back(a->sessions->Create(StraightLineCreate(absl::StrCat("a", i)))->session_id());
    ids.push_back(b->sessions->Create(StraightLineCreate(absl::StrCat("b", i)))->session_id());
  }
  // Paged from either replica: all six, oldest first, each once.
  for (Replica* r : {a.get(), b.get()}) {
    std::vector<std::string> listed;
    v1::ListSessionsRequest request;
    request.set_page_size(4);
    int pages = 0;
    do {
      absl::StatusOr<v1::ListSessionsResponse> page = r->sessions->ListPage(request);
      ASSERT_TRUE(page.ok()) << page.status();
      for (const v1::SessionInfo& info : page->sessions()) listed.push_back(info.session_id());
      request.set_page_token(page->next_page_token());
      ++pages;
    } while (!request.page_token().empty());
    EXPECT_EQ(listed, ids);
    EXPECT_EQ(pages, 2);
  }
  // a steps ids[1] (b's); b closes it: a's next step finds it gone.
  ASSERT_TRUE(a->sessions->Step(StepK(ids[1], 1)).ok());
  ASSERT_TRUE(b->sessions->Close(ids[1]).ok());
  EXPECT_EQ(a->sessions->Step(StepK(ids[1], 2)).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(a->sessions->Get(ids[1]).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(b->sessions->Close(ids[1]).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(a->sessions->List().size(), 5u);
  // Get from a replica that never held it.
  absl::StatusOr<v1::SessionInfo> info = b->sessions->Get(ids[0]);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->label(), "a0");
}

TEST_F(SharedStoreTest, OwnershipHoldsAcrossReplicas) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const Caller alice{"alice", false};
  const Caller bob{"bob", false};
  const Caller admin{"ops", true};
  const std::string id = a->sessions->Create(StraightLineCreate(), "alice")->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1), nullptr, &alice).ok());
  // bob cannot steer it from another replica, nor see it; nothing is taken
  // from alice's replica.
  EXPECT_EQ(b->sessions->Step(StepK(id, 2), nullptr, &bob).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(b->sessions->Get(id, &bob).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(b->sessions->Close(id, &bob).code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(b->sessions->List(&bob).empty());
  EXPECT_EQ(b->count(SessionManagerOptions::StoreEvent::kTakeover), 0);
  ASSERT_TRUE(a->sessions->Step(StepK(id, 2), nullptr, &alice).ok());
  EXPECT_EQ(a->count(SessionManagerOptions::StoreEvent::kFenced), 0);
  // An admin may see it anywhere, but not steer it.
  EXPECT_TRUE(b->sessions->Get(id, &admin).ok());
  EXPECT_EQ(b->sessions->Step(StepK(id, 3), nullptr, &admin).status().code(),
            absl::StatusCode::kNotFound);
}

TEST_F(SharedStoreTest, ExportWithCloseAndImportMoveASessionThroughTheStore) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const std::vector<v1::StepReply> reference = ReferenceReplies(4);
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1)).ok());
  ASSERT_TRUE(a->sessions->Step(StepK(id, 2)).ok());
  absl::StatusOr<v1::SessionSnapshot> exported = b->sessions->Export(id, /*close_after=*/true);
  ASSERT_TRUE(exported.ok()) << exported.status();
  EXPECT_EQ(exported->last_seq(), 2u);
  // Closed everywhere: a's copy cannot step any more.
  EXPECT_EQ(a->sessions->Step(StepK(id, 3)).status().code(), absl::StatusCode::kNotFound);
  // Imported (into the store), it continues exactly on any replica.
  ASSERT_TRUE(a->sessions->Import(*exported).ok());
  EXPECT_EQ(b->sessions->Import(*exported).status().code(), absl::StatusCode::kAlreadyExists);
  absl::StatusOr<v1::StepReply> third = b->sessions->Step(StepK(id, 3));
  ASSERT_TRUE(third.ok()) << third.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*third, reference[2]));
  absl::StatusOr<v1::StepReply> fourth = a->sessions->Step(StepK(id, 4));
  ASSERT_TRUE(fourth.ok()) << fourth.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*fourth, reference[3]));
}

TEST_F(SharedStoreTest, UpdatesAreStoredAndReachTheNextReplica) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  std::unique_ptr<Replica> b = MakeReplica("b");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1)).ok());
  v1::UpdateSessionRequest update;
  update.set_session_id(id);
  update.set_update_path(true);
  *update.mutable_path() = StraightLineCreate("", 500, 3).path();
  ASSERT_TRUE(a->sessions->Update(update).ok());
  absl::StatusOr<v1::SessionSnapshot> snap = b->sessions->Export(id, false);
  ASSERT_TRUE(snap.ok());
  EXPECT_TRUE(MessageDifferencer::Equals(snap->create_request().path(), update.path()));
  ASSERT_TRUE(b->sessions->Step(StepK(id, 2)).ok());
}

TEST_F(SharedStoreTest, AStoreThatIsGoneIsAnErrorAndNothingIsAnsweredWrong) {
  const std::vector<v1::StepReply> reference = ReferenceReplies(3);
  std::unique_ptr<Replica> a = MakeReplica("a");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1)).ok());
  ASSERT_TRUE(redis().Stop().ok());
  // The step is computed but cannot be stored: not answered, not kept.
  absl::StatusOr<v1::StepReply> down = a->sessions->Step(StepK(id, 2));
  EXPECT_EQ(down.status().code(), absl::StatusCode::kUnavailable) << down.status();
  EXPECT_EQ(a->count(SessionManagerOptions::StoreEvent::kStoreError), 1);
  EXPECT_EQ(a->sessions->Create(StraightLineCreate()).status().code(),
            absl::StatusCode::kUnavailable);
  EXPECT_EQ(a->sessions->Get(id).status().code(), absl::StatusCode::kUnavailable);
  // Redis back (AOF): the retried step continues from the acknowledged one.
  ASSERT_TRUE(redis().Restart().ok());
  absl::StatusOr<v1::StepReply> second = a->sessions->Step(StepK(id, 2));
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_TRUE(SameReplyButIdAndTiming(*second, reference[1]));
  absl::StatusOr<v1::StepReply> third = a->sessions->Step(StepK(id, 3));
  ASSERT_TRUE(third.ok());
  EXPECT_TRUE(SameReplyButIdAndTiming(*third, reference[2]));
}

TEST_F(SharedStoreTest, AStoreThatLostItsDataAnswersNotFoundAndNewSessionsWork) {
  std::unique_ptr<Replica> a = MakeReplica("a");
  const std::string id = a->sessions->Create(StraightLineCreate())->session_id();
  ASSERT_TRUE(a->sessions->Step(StepK(id, 1)).ok());
  ASSERT_TRUE(redis().RestartEmpty().ok());
  // a's copy cannot be written: the session is gone (the client creates it
  // again), not silently continued from memory.
  EXPECT_EQ(a->sessions->Step(StepK(id, 2)).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(a->count(SessionManagerOptions::StoreEvent::kGone), 1);
  EXPECT_FALSE(a->sessions->Contains(id));
  absl::StatusOr<v1::CreateSessionResponse> again = a->sessions->Create(StraightLineCreate());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_TRUE(a->sessions->Step(StepK(again->session_id(), 1)).ok());
}

TEST_F(SharedStoreTest, IdleSessionsExpireInTheStoreAndCopiesAreForgotten) {
  std::unique_ptr<Replica> a = MakeReplica("a", absl::Milliseconds(400));
  std::unique_ptr<Replica> b = MakeReplica("b", absl::Milliseconds(400));
  const std::string idle = a->sessions->Create(StraightLineCreate())->session_id();
  const std::string busy = a->sessions->Create(StraightLineCreate())->session_id();
  for (int k = 1; k <= 4; ++k) {
    absl::SleepFor(absl::Milliseconds(200));
    ASSERT_TRUE(b->sessions->Step(StepK(busy, k)).ok()) << k;
  }
  EXPECT_EQ(b->sessions->Get(idle).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(b->sessions->Get(busy).ok());
  // a's copies are idle here (b steps `busy`); the reaper forgets them
  // without touching the store.
  EXPECT_EQ(a->sessions->ReapIdle(), 0);  // forgetting is not reaping
  EXPECT_EQ(a->sessions->size(), 0u);
  EXPECT_TRUE(b->sessions->Get(busy).ok());
}

}  // namespace
}  // namespace shipctl
