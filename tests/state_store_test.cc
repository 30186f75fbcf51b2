// The --state_dir file store: atomic replacement, reload, corrupt and
// misnamed files quarantined (never fatal), removal, the directory lock, and
// the periodic SnapshotWriter.
#include "server/service/state_store.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include <google/protobuf/util/message_differencer.h>

#include "server/service/session_manager.h"
#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

using ::shipctl::test_support::Exists;
using ::shipctl::test_support::TempDir;

std::vector<std::string> Files(const std::string& dir) {
  std::vector<std::string> out;
  std::unique_ptr<FILE, int (*)(FILE*)> ls(popen(absl::StrCat("ls -A '", dir, "'").c_str(), "r"),
                                           pclose);
  char line[512];
  while (ls != nullptr && fgets(line, sizeof line, ls.get()) != nullptr) {
    std::string name(line);
    if (!name.empty() && name.back() == '\n') name.pop_back();
    out.push_back(name);
  }
  return out;
}

void WriteRaw(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

v1::SessionSnapshot Snap(const std::string& id, uint64_t seq, double created = 0) {
  v1::SessionSnapshot s;
  s.set_format_version(1);
  s.set_session_id(id);
  s.set_owner("alice");
  s.set_created_unix_s(created);
  s.set_has_stepped(true);
  s.set_last_seq(seq);
  s.set_last_t_s(0.5 * static_cast<double>(seq));
  s.mutable_create_request()->set_label("ship");
  for (int i = 0; i < 100; ++i) s.add_controller_state(0.1 * i + static_cast<double>(seq));
  s.mutable_last_reply()->set_seq(seq);
  return s;
}

std::unique_ptr<StateStore> MustOpen(const std::string& dir) {
  absl::StatusOr<std::unique_ptr<StateStore>> store = StateStore::Open(dir);
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? *std::move(store) : nullptr;
}

TEST(StateStoreTest, SessionIdForm) {
  EXPECT_TRUE(IsValidSessionId(SessionManager::NewSessionId()));
  EXPECT_TRUE(IsValidSessionId("0123456789abcdef0123456789abcdef"));
  EXPECT_FALSE(IsValidSessionId(""));
  EXPECT_FALSE(IsValidSessionId("0123456789ABCDEF0123456789abcdef"));
  EXPECT_FALSE(IsValidSessionId("0123456789abcdef0123456789abcde"));
  EXPECT_FALSE(IsValidSessionId("../../../../etc/passwd0123456789a"));
}

TEST(StateStoreTest, WriteThenLoadRoundTrips) {
  TempDir tmp("state_store_test");
  const std::string dir = tmp.path() + "/state";  // created by Open
  const std::string a = SessionManager::NewSessionId(), b = SessionManager::NewSessionId();
  {
    auto store = MustOpen(dir);
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->Write({Snap(b, 7, 200), Snap(a, 3, 100)}).ok());
    EXPECT_TRUE(Exists(store->PathFor(a)));
    EXPECT_EQ(store->PathFor(a), dir + "/" + a + ".snapshot");
  }
  auto store = MustOpen(dir);
  ASSERT_NE(store, nullptr);
  StateStore::Loaded loaded = store->Load();
  EXPECT_TRUE(loaded.problems.empty());
  ASSERT_EQ(loaded.snapshots.size(), 2u);
  // Oldest session first.
  EXPECT_TRUE(MessageDifferencer::Equals(loaded.snapshots[0], Snap(a, 3, 100)));
  EXPECT_TRUE(MessageDifferencer::Equals(loaded.snapshots[1], Snap(b, 7, 200)));
  // No temporary files left behind.
  for (const std::string& f : Files(dir)) EXPECT_FALSE(absl::EndsWith(f, ".tmp")) << f;
}

TEST(StateStoreTest, RewriteReplacesAndABigBatchIsDurableToo) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  std::vector<v1::SessionSnapshot> batch;
  for (int i = 0; i < 10; ++i) batch.push_back(Snap(SessionManager::NewSessionId(), 1, i));
  ASSERT_GT(batch.size(), StateStore::kSyncfsThreshold);  // the syncfs path
  ASSERT_TRUE(store->Write(batch).ok());
  ASSERT_TRUE(store->Write(Snap(batch[4].session_id(), 99, 4)).ok());  // the fsync path
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 10u);
  EXPECT_EQ(loaded.snapshots[4].last_seq(), 99u);
  EXPECT_EQ(loaded.snapshots[5].last_seq(), 1u);
}

TEST(StateStoreTest, FailedWriteLeavesTheOldFileIntact) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  const std::string id = SessionManager::NewSessionId();
  ASSERT_TRUE(store->Write(Snap(id, 5)).ok());
  // The temporary file cannot be created (a directory is in its way): the
  // write fails and the previous snapshot is still the one on disk.
  const std::string blocker = tmp.path() + "/" + id + ".snapshot.tmp";
  ASSERT_EQ(::mkdir(blocker.c_str(), 0700), 0);
  std::vector<std::string> failed;
  const absl::Status s = store->Write({Snap(id, 6)}, &failed);
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(failed, std::vector<std::string>{id});
  ::rmdir(blocker.c_str());
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_EQ(loaded.snapshots[0].last_seq(), 5u);
}

TEST(StateStoreTest, InvalidIdIsRejectedAndOthersStillWritten) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  const std::string good = SessionManager::NewSessionId();
  std::vector<std::string> failed;
  const absl::Status s = store->Write({Snap("../escape", 1), Snap(good, 1)}, &failed);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << s;
  EXPECT_EQ(failed, std::vector<std::string>{"../escape"});
  EXPECT_TRUE(Exists(store->PathFor(good)));
  EXPECT_FALSE(Exists(tmp.path() + "/../escape.snapshot"));
  EXPECT_EQ(store->Remove("../escape").code(), absl::StatusCode::kInvalidArgument);
}

TEST(StateStoreTest, CorruptAndMisnamedFilesAreQuarantinedNotFatal) {
  TempDir tmp("state_store_test");
  const std::string good = SessionManager::NewSessionId();
  const std::string garbage = SessionManager::NewSessionId();
  const std::string empty = SessionManager::NewSessionId();
  const std::string other = SessionManager::NewSessionId();
  {
    auto store = MustOpen(tmp.path());
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->Write(Snap(good, 2)).ok());
  }
  WriteRaw(tmp.path() + "/" + garbage + ".snapshot", std::string("\xff\xff\xff\xff garbage", 12));
  WriteRaw(tmp.path() + "/" + empty + ".snapshot", "");
  // A valid snapshot under the wrong name (a copy gone wrong).
  std::string bytes;
  ASSERT_TRUE(Snap(good, 2).SerializeToString(&bytes));
  WriteRaw(tmp.path() + "/" + other + ".snapshot", bytes);
  WriteRaw(tmp.path() + "/notes.snapshot", bytes);
  WriteRaw(tmp.path() + "/README", "not ours, ignored");
  // Left by a write interrupted by a crash.
  WriteRaw(tmp.path() + "/" + good + ".snapshot.tmp", "half a snap");

  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  EXPECT_FALSE(Exists(tmp.path() + "/" + good + ".snapshot.tmp"));
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_EQ(loaded.snapshots[0].session_id(), good);
  ASSERT_EQ(loaded.problems.size(), 4u);
  std::string all;
  for (const std::string& p : loaded.problems) absl::StrAppend(&all, p, "\n");
  EXPECT_TRUE(absl::StrContains(all, garbage + ".snapshot: not a SessionSnapshot")) << all;
  EXPECT_TRUE(absl::StrContains(all, "notes.snapshot: the name is not")) << all;
  EXPECT_TRUE(absl::StrContains(all, "not the one its name says")) << all;
  EXPECT_TRUE(absl::StrContains(all, "quarantined as")) << all;
  for (const std::string& id : {garbage, empty, other}) {
    EXPECT_FALSE(Exists(tmp.path() + "/" + id + ".snapshot")) << id;
    EXPECT_TRUE(Exists(tmp.path() + "/" + id + ".snapshot.corrupt")) << id;
  }
  EXPECT_TRUE(Exists(tmp.path() + "/README"));
  // Quarantined files are not looked at again.
  loaded = store->Load();
  EXPECT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_TRUE(loaded.problems.empty());
  // A snapshot rejected by a higher layer can be quarantined too.
  ASSERT_TRUE(store->Quarantine(good).ok());
  EXPECT_TRUE(store->Load().snapshots.empty());
}

TEST(StateStoreTest, RemoveDeletesTheFile) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  const std::string a = SessionManager::NewSessionId(), b = SessionManager::NewSessionId();
  ASSERT_TRUE(store->Write({Snap(a, 1), Snap(b, 1)}).ok());
  ASSERT_TRUE(store->Remove(a).ok());
  EXPECT_FALSE(Exists(store->PathFor(a)));
  EXPECT_TRUE(Exists(store->PathFor(b)));
  EXPECT_TRUE(store->Remove(a).ok()) << "removing a missing file is not an error";
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_EQ(loaded.snapshots[0].session_id(), b);
}

TEST(StateStoreTest, ASessionGoneBeforeTheRenameIsNotWritten) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  const std::string live = SessionManager::NewSessionId(), gone = SessionManager::NewSessionId();
  std::vector<std::string> asked;
  ASSERT_TRUE(store
                  ->Write({Snap(live, 1), Snap(gone, 1)}, nullptr,
                          [&](const std::string& id) {
                            asked.push_back(id);
                            return id != gone;
                          })
                  .ok());
  EXPECT_EQ(asked.size(), 2u);
  EXPECT_TRUE(Exists(store->PathFor(live)));
  EXPECT_FALSE(Exists(store->PathFor(gone)));
  for (const std::string& f : Files(tmp.path())) EXPECT_FALSE(absl::EndsWith(f, ".tmp")) << f;
}

TEST(StateStoreTest, OneProcessPerDirectory) {
  TempDir tmp("state_store_test");
  auto first = MustOpen(tmp.path());
  ASSERT_NE(first, nullptr);
  absl::StatusOr<std::unique_ptr<StateStore>> second = StateStore::Open(tmp.path());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition) << second.status();
  first.reset();
  EXPECT_TRUE(StateStore::Open(tmp.path()).ok());
  EXPECT_EQ(StateStore::Open("").status().code(), absl::StatusCode::kInvalidArgument);
  WriteRaw(tmp.path() + "/plain", "x");
  EXPECT_EQ(StateStore::Open(tmp.path() + "/plain").status().code(),
            absl::StatusCode::kUnavailable);
}

TEST(StateStoreTest, SnapshotWriterWritesPeriodicallyAndRewritesAllAfterAFailure) {
  TempDir tmp("state_store_test");
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  const std::string id = SessionManager::NewSessionId();
  std::mutex mu;
  std::vector<bool> calls;  // the `all` argument of each collect
  std::atomic<uint64_t> seq{0};
  std::vector<std::string> logged;
  SnapshotWriter writer(
      store.get(), absl::Milliseconds(5),
      [&](bool all) {
        std::lock_guard<std::mutex> lock(mu);
        calls.push_back(all);
        // Round 2 hands over a snapshot that cannot be written.
        if (calls.size() == 2) return std::vector<v1::SessionSnapshot>{Snap("bad", 1)};
        return std::vector<v1::SessionSnapshot>{Snap(id, ++seq)};
      },
      /*keep=*/nullptr,
      [&](const std::string& line) {
        std::lock_guard<std::mutex> lock(mu);
        logged.push_back(line);
      });
  for (int i = 0; i < 2000 && writer.rounds() < 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  writer.Stop();
  const int rounds = writer.rounds();
  writer.Stop();  // idempotent
  ASSERT_GE(rounds, 4);
  std::lock_guard<std::mutex> lock(mu);
  EXPECT_FALSE(calls[0]);
  EXPECT_FALSE(calls[1]);
  EXPECT_TRUE(calls[2]) << "the round after a failed write rewrites everything";
  EXPECT_FALSE(calls[3]);
  // (Rounds slower than the 5 ms interval are logged too; only failures count here.)
  std::vector<std::string> failures;
  for (const std::string& line : logged) {
    if (absl::StrContains(line, "cannot write")) failures.push_back(line);
  }
  ASSERT_EQ(failures.size(), 1u);
  EXPECT_TRUE(absl::StrContains(failures[0], "invalid session_id")) << failures[0];
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_EQ(loaded.snapshots[0].last_seq(), seq.load());
}

}  // namespace
}  // namespace shipctl
