// State files carry a CRC-32C of their payload: any flipped bit or a
// truncation is detected at load and the file quarantined, not loaded; files
// written before the checksum existed still load; and a checksummed file is
// still a SessionSnapshot to a plain protobuf parser (older servers, tools).
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

#include "server/service/session_manager.h"
#include "server/service/state_store.h"
#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

using ::shipctl::test_support::Exists;
using ::shipctl::test_support::TempDir;

std::string ReadRaw(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

void WriteRaw(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

v1::SessionSnapshot Snap(const std::string& id) {
  v1::SessionSnapshot s;
  s.set_format_version(1);
  s.set_session_id(id);
  s.set_owner("alice");
  s.set_has_stepped(true);
  s.set_last_seq(7);
  s.set_last_t_s(3.5);
  s.mutable_create_request()->set_label("ship");
  for (int i = 0; i < 50; ++i) s.add_controller_state(0.25 * i);
  s.mutable_last_reply()->set_seq(7);
  return s;
}

std::unique_ptr<StateStore> MustOpen(const std::string& dir) {
  absl::StatusOr<std::unique_ptr<StateStore>> store = StateStore::Open(dir);
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? *std::move(store) : nullptr;
}

TEST(StateStoreChecksumTest, EveryFlippedBitIsDetectedAndQuarantined) {
  TempDir tmp("state_store_checksum_test");
  const std::string id = SessionManager::NewSessionId();
  const std::string path = tmp.path() + "/" + id + ".snapshot";
  std::string good;
  {
    auto store = MustOpen(tmp.path());
    ASSERT_NE(store, nullptr);
    ASSERT_TRUE(store->Write(Snap(id)).ok());
    good = ReadRaw(path);
  }
  ASSERT_FALSE(good.empty());
  // One flipped bit in each byte in turn (a different bit each time):
  // values (doubles of the controller state), lengths, tags, the trailer.
  int loaded_damaged = 0;
  for (size_t i = 0; i < good.size(); ++i) {
    std::string bad = good;
    bad[i] = static_cast<char>(bad[i] ^ (1 << (i % 8)));
    WriteRaw(path, bad);
    auto store = MustOpen(tmp.path());
    ASSERT_NE(store, nullptr);
    StateStore::Loaded loaded = store->Load();
    if (!loaded.snapshots.empty()) {
      // Only acceptable when what loads is exactly what was written (the
      // flip hit the checksum tag: the file then reads as unchecked).
      if (loaded.snapshots[0].SerializeAsString() != Snap(id).SerializeAsString()) {
        ++loaded_damaged;
        ADD_FAILURE() << "byte " << i << ": a damaged snapshot was loaded";
      }
    } else {
      ASSERT_EQ(loaded.problems.size(), 1u) << "byte " << i;
      EXPECT_TRUE(Exists(path + ".corrupt")) << "byte " << i;
      std::remove((path + ".corrupt").c_str());
    }
  }
  EXPECT_EQ(loaded_damaged, 0);
}

TEST(StateStoreChecksumTest, AValueFlipIsReportedAsAChecksumMismatch) {
  TempDir tmp("state_store_checksum_test");
  const std::string id = SessionManager::NewSessionId();
  const std::string path = tmp.path() + "/" + id + ".snapshot";
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->Write(Snap(id)).ok());
  std::string bytes = ReadRaw(path);
  // Inside the packed controller state: still parses as a SessionSnapshot.
  const size_t at = bytes.size() / 2;
  bytes[at] = static_cast<char>(bytes[at] ^ 0x10);
  v1::SessionSnapshot parsed;
  ASSERT_TRUE(parsed.ParseFromString(bytes)) << "the flip should keep the protobuf valid";
  WriteRaw(path, bytes);
  StateStore::Loaded loaded = store->Load();
  EXPECT_TRUE(loaded.snapshots.empty());
  ASSERT_EQ(loaded.problems.size(), 1u);
  EXPECT_TRUE(absl::StrContains(loaded.problems[0], "checksum mismatch")) << loaded.problems[0];
  EXPECT_TRUE(absl::StrContains(loaded.problems[0], "quarantined as")) << loaded.problems[0];
  EXPECT_FALSE(Exists(path));
  EXPECT_TRUE(Exists(path + ".corrupt"));
  // A truncated file too.
  ASSERT_TRUE(store->Write(Snap(id)).ok());
  const std::string whole = ReadRaw(path);
  WriteRaw(path, whole.substr(0, whole.size() - 3));
  loaded = store->Load();
  EXPECT_TRUE(loaded.snapshots.empty());
  EXPECT_EQ(loaded.problems.size(), 1u);
}

TEST(StateStoreChecksumTest, OldFilesWithoutAChecksumStillLoad) {
  TempDir tmp("state_store_checksum_test");
  const std::string id = SessionManager::NewSessionId();
  const std::string path = tmp.path() + "/" + id + ".snapshot";
  WriteRaw(path, Snap(id).SerializeAsString());  // the format before the checksum
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_TRUE(loaded.problems.empty());
  EXPECT_EQ(loaded.snapshots[0].SerializeAsString(), Snap(id).SerializeAsString());
}

TEST(StateStoreChecksumTest, AChecksummedFileIsStillASessionSnapshot) {
  TempDir tmp("state_store_checksum_test");
  const std::string id = SessionManager::NewSessionId();
  auto store = MustOpen(tmp.path());
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->Write(Snap(id)).ok());
  const std::string bytes = ReadRaw(tmp.path() + "/" + id + ".snapshot");
  v1::SessionSnapshot plain;
  ASSERT_TRUE(plain.ParseFromString(bytes));
  EXPECT_EQ(plain.session_id(), id);
  EXPECT_EQ(plain.last_seq(), 7u);
  // What Load returns carries no trace of the trailer.
  StateStore::Loaded loaded = store->Load();
  ASSERT_EQ(loaded.snapshots.size(), 1u);
  EXPECT_EQ(loaded.snapshots[0].SerializeAsString(), Snap(id).SerializeAsString());
}

TEST(StateStoreChecksumTest, Crc32cKnownAnswer) {
  EXPECT_EQ(Crc32c("123456789"), 0xE3069283u);  // the CRC-32C check value
  EXPECT_EQ(Crc32c(""), 0u);
}

}  // namespace
}  // namespace shipctl
